// Shards and merge (issue 9): the experiment run as 1 shard and as 3 shards merged gives the
// same rows (apart from timings and hosts); merging twice changes nothing; a shard of another
// parameter set is refused; the Slurm scripts name every shard; `cohort slurm --failed` on a
// merged database writes a rerun array over exactly the failed trials, whose tasks (run here by
// hand, as Slurm would) and merge job complete the experiment.
#include <gtest/gtest.h>
#include <sqlite3.h>
#include <sys/wait.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "tests/test_support.hpp"

namespace cohort {
namespace {

namespace fs = std::filesystem;

using test::slurp;

int sh(const std::string& cmd) { return test::shell(cmd); }

std::string cohort(const std::string& args, const fs::path& log) {
  return std::string(COHORT_BINARY) + " " + args + " > " + log.string() + " 2>&1";
}

// the rows that must agree: trials, statuses, stage statuses, quality, tables
std::string rows(const fs::path& db) {
  sqlite3* h = nullptr;
  sqlite3_open_v2(db.c_str(), &h, SQLITE_OPEN_READONLY, nullptr);
  std::string out;
  for (const char* sql :
       {"SELECT s.name || '/' || t.name || ' ' || tr.status || ' ' || COALESCE(tr.stage, '') FROM trial_run tr JOIN trial t ON "
        "t.id = tr.trial_id JOIN subject s ON s.id = t.subject_id ORDER BY 1",
        "SELECT s.name || '/' || t.name || ' ' || q.metric || ' ' || quote(q.value) || ' ' || q.pass FROM quality q JOIN trial_run tr "
        "ON tr.id = q.trial_run_id JOIN trial t ON t.id = tr.trial_id JOIN subject s ON s.id = t.subject_id ORDER BY 1",
        "SELECT s.name || '/' || t.name || ' ' || se.file || ' ' || hex(se.data) FROM series se JOIN trial_run tr ON tr.id = "
        "se.trial_run_id JOIN trial t ON t.id = tr.trial_id JOIN subject s ON s.id = t.subject_id ORDER BY 1",
        "SELECT s.name || '/' || t.name || ' ' || c.key || '=' || c.value FROM trial_condition c JOIN trial t ON t.id = c.trial_id "
        "JOIN subject s ON s.id = t.subject_id ORDER BY 1"}) {
    sqlite3_stmt* st = nullptr;
    sqlite3_prepare_v2(h, sql, -1, &st, nullptr);
    while (sqlite3_step(st) == SQLITE_ROW) out += std::string(reinterpret_cast<const char*>(sqlite3_column_text(st, 0))) + "\n";
    sqlite3_finalize(st);
  }
  sqlite3_close(h);
  return out;
}

fs::path manifest(const fs::path& dir, const std::string& extra = "") {
  const auto R = test::reference_dir() / "gait10dof18musc_walk";
  std::ostringstream m;
  m << "[experiment]\nname = \"shards\"\nmodel = \"" << (R / "subject01.osim").string() << "\"\noutput = \"out\"\n"
    << "[parameters.ik]\ntask_set = \"" << (R / "IK/walk_Setup_IK.xml").string() << "\"\n" << extra;
  for (const char* s : {"S01", "S02", "S03", "S04", "S05"}) m << "[[subject]]\nid = \"" << s << "\"\nmass_kg = 70\n";
  for (const char* s : {"S01", "S02", "S03", "S04", "S05"})
    for (const char* t : {"a", "b"})
      m << "[[trial]]\nsubject = \"" << s << "\"\nid = \"" << t << "\"\nmarkers = \"" << (R / "subject01_walk.trc").string()
        << "\"\nexternal_loads = \"" << (R / "subject01_walk_grf.xml").string() << "\"\ntime = [0.5, 0.8]\n"
        << "condition = { side = \"" << t << "\" }\n";
  fs::create_directories(dir);
  std::ofstream(dir / "manifest.toml") << m.str();
  return dir / "manifest.toml";
}

TEST(Shards, ThreeShardsMergedEqualOneRun) {
  REQUIRE_REFERENCE();
  const auto one = test::temp_dir("shard1"), three = test::temp_dir("shard3");
  ASSERT_EQ(sh(cohort("run " + manifest(one).string(), one / "log.txt")), 0) << slurp(one / "log.txt");
  const fs::path m3 = manifest(three);
  const fs::path db = three / "out/results.db";
  std::string shards;
  int total = 0;
  for (int i = 0; i < 3; ++i) {
    ASSERT_EQ(sh(cohort("run " + m3.string() + " --shard " + std::to_string(i) + "/3", three / "log.txt")), 0)
        << slurp(three / "log.txt");
    fs::path s = db;
    s += ".shard-" + std::to_string(i) + "-of-3";
    ASSERT_TRUE(fs::exists(s));
    shards += " " + s.string();
    total += std::stoi(rows(s).empty() ? "0" : "1");
  }
  EXPECT_GE(total, 2);  // the subjects spread over more than one shard
  ASSERT_EQ(sh(cohort("merge " + db.string() + shards, three / "merge.txt")), 0) << slurp(three / "merge.txt");
  const std::string merged = rows(db);
  EXPECT_EQ(merged, rows(one / "out/results.db"));
  // merging again changes nothing
  ASSERT_EQ(sh(cohort("merge " + db.string() + shards, three / "merge2.txt")), 0);
  EXPECT_EQ(rows(db), merged);
  EXPECT_NE(slurp(three / "merge2.txt").find("0 trial results added"), std::string::npos) << slurp(three / "merge2.txt");
  // a shard made under another parameter set is refused
  const auto other = test::temp_dir("shardother");
  ASSERT_EQ(sh(cohort("run " + manifest(other, "[parameters.id]\nlowpass_cutoff_hz = 8.0\n").string() + " --shard 0/3",
                      other / "log.txt")),
            0);
  EXPECT_EQ(sh(cohort("merge " + db.string() + " " + (other / "out/results.db.shard-0-of-3").string(), three / "merge3.txt")), 2);
  EXPECT_NE(slurp(three / "merge3.txt").find("another parameter set or manifest"), std::string::npos) << slurp(three / "merge3.txt");
  EXPECT_EQ(rows(db), merged);
}

TEST(Shards, SlurmScriptsAndShardAuto) {
  REQUIRE_REFERENCE();
  const auto dir = test::temp_dir("slurm");
  const fs::path m = manifest(dir);
  ASSERT_EQ(sh(cohort("slurm " + m.string() + " --array 3 --partition short --cpus 4", dir / "log.txt")), 0) << slurp(dir / "log.txt");
  const std::string array = slurp(dir / "out/slurm/cohort-array.sh"), merge = slurp(dir / "out/slurm/cohort-merge.sh");
  EXPECT_NE(array.find("#SBATCH --array=0-2"), std::string::npos) << array;
  EXPECT_NE(array.find("#SBATCH --partition=short"), std::string::npos);
  EXPECT_NE(array.find("--shard \"${SLURM_ARRAY_TASK_ID}/3\""), std::string::npos);
  for (int i = 0; i < 3; ++i) EXPECT_NE(merge.find(".shard-" + std::to_string(i) + "-of-3"), std::string::npos) << merge;
  // --shard auto reads the array task's variables, and refuses outside an array task
  ASSERT_EQ(sh("SLURM_ARRAY_TASK_ID=4 SLURM_ARRAY_TASK_MIN=3 SLURM_ARRAY_TASK_MAX=5 " + cohort("run " + m.string() + " --shard auto", dir / "a.txt")), 0)
      << slurp(dir / "a.txt");
  EXPECT_TRUE(fs::exists(dir / "out/results.db.shard-1-of-3"));
  EXPECT_EQ(sh("env -u SLURM_ARRAY_TASK_ID " + cohort("run " + m.string() + " --shard auto", dir / "b.txt")), 2);
}

// an experiment whose trials S02/b and S04/a read a truncated copy of the marker file (they fail
// at IK); fix_inputs() puts the whole file there
struct BrokenExperiment {
  fs::path dir, manifest;
  std::vector<fs::path> broken;
  explicit BrokenExperiment(const fs::path& d) : dir(d) {
    const auto R = test::reference_dir() / "gait10dof18musc_walk";
    fs::create_directories(dir / "data");
    const std::string trc = slurp(R / "subject01_walk.trc");
    std::ostringstream m;
    m << "[experiment]\nname = \"rerun\"\nmodel = \"" << (R / "subject01.osim").string() << "\"\noutput = \"out\"\n"
      << "[parameters.ik]\ntask_set = \"" << (R / "IK/walk_Setup_IK.xml").string() << "\"\n";
    for (const char* s : {"S01", "S02", "S03", "S04", "S05"}) m << "[[subject]]\nid = \"" << s << "\"\nmass_kg = 70\n";
    for (const char* s : {"S01", "S02", "S03", "S04", "S05"})
      for (const char* t : {"a", "b"}) {
        const std::string key = std::string(s) + "_" + t;
        const fs::path markers = dir / "data" / (key + ".trc");
        const bool broken_here = key == "S02_b" || key == "S04_a";
        std::ofstream(markers) << (broken_here ? trc.substr(0, 3000) : trc);  // 3000 bytes: the header and a frame
        if (broken_here) broken.push_back(markers);
        m << "[[trial]]\nsubject = \"" << s << "\"\nid = \"" << t << "\"\nmarkers = \"" << markers.string()
          << "\"\nexternal_loads = \"" << (R / "subject01_walk_grf.xml").string() << "\"\ntime = [0.5, 0.8]\n"
          << "condition = { side = \"" << t << "\" }\n";
      }
    std::ofstream(dir / "manifest.toml") << m.str();
    manifest = dir / "manifest.toml";
  }
  void fix_inputs() const {
    const std::string trc = slurp(test::reference_dir() / "gait10dof18musc_walk/subject01_walk.trc");
    for (const auto& b : broken) std::ofstream(b) << trc;
  }
};

// every --trial of a script
std::vector<std::string> trials_named(const std::string& script) {
  std::vector<std::string> out;
  for (std::size_t p = script.find("--trial '"); p != std::string::npos; p = script.find("--trial '", p + 1)) {
    const std::size_t b = p + 9, e = script.find('\'', b);
    out.push_back(script.substr(b, e - b));
  }
  std::sort(out.begin(), out.end());
  return out;
}

TEST(Shards, FailedTrialsOfAMergedDatabaseRerunByASlurmArray) {
  REQUIRE_REFERENCE();
  const auto dir = test::temp_dir("rerun-failed");
  const BrokenExperiment x(dir / "exp");
  // the experiment as 3 shards, merged: two trials failed
  const fs::path db = dir / "exp/out/results.db";
  std::string shards;
  for (int i = 0; i < 3; ++i) {
    const int rc = sh(cohort("run " + x.manifest.string() + " --shard " + std::to_string(i) + "/3", dir / "run.txt"));
    ASSERT_TRUE(rc == 0 || rc == 1) << slurp(dir / "run.txt");
    shards += " " + db.string() + ".shard-" + std::to_string(i) + "-of-3";
  }
  ASSERT_EQ(sh(cohort("merge " + db.string() + shards, dir / "merge.txt")), 0) << slurp(dir / "merge.txt");
  const std::string before = rows(db);
  EXPECT_NE(before.find("S02/b failed ik"), std::string::npos) << before;
  EXPECT_NE(before.find("S04/a failed ik"), std::string::npos) << before;
  // nothing failed: no scripts
  const auto clean = test::temp_dir("rerun-clean");
  ASSERT_EQ(sh(cohort("run " + manifest(clean).string(), clean / "log.txt")), 0) << slurp(clean / "log.txt");
  ASSERT_EQ(sh(cohort("slurm " + manifest(clean).string() + " --failed --array 2", clean / "slurm.txt")), 0) << slurp(clean / "slurm.txt");
  EXPECT_NE(slurp(clean / "slurm.txt").find("nothing to rerun"), std::string::npos) << slurp(clean / "slurm.txt");
  EXPECT_FALSE(fs::exists(clean / "out/slurm/cohort-rerun-array.sh"));
  // the inputs fixed, the rerun scripts name exactly the failed trials, over 2 tasks (not 3)
  x.fix_inputs();
  ASSERT_EQ(sh(cohort("slurm " + x.manifest.string() + " --failed --db " + db.string() + " --array 3 --cpus 1 --cohort " +
                          COHORT_BINARY,
                      dir / "slurm.txt")),
            0)
      << slurp(dir / "slurm.txt");
  EXPECT_NE(slurp(dir / "slurm.txt").find("2 failed trials over 2 array tasks"), std::string::npos) << slurp(dir / "slurm.txt");
  const fs::path sdir = dir / "exp/out/slurm";
  const std::string array = slurp(sdir / "cohort-rerun-array.sh"), merge = slurp(sdir / "cohort-rerun-merge.sh");
  EXPECT_EQ(trials_named(array), (std::vector<std::string>{"S02/b", "S04/a"})) << array;
  EXPECT_EQ(slurp(sdir / "failed-trials.txt"), "S02/b\nS04/a\n");
  EXPECT_NE(array.find("#SBATCH --array=0-1"), std::string::npos) << array;
  EXPECT_EQ(array.find("--shard"), std::string::npos) << array;
  for (int i = 0; i < 2; ++i) EXPECT_NE(merge.find(db.string() + ".rerun-" + std::to_string(i) + "-of-2"), std::string::npos) << merge;
  // the tasks as Slurm runs them, then the merge job
  for (int i = 0; i < 2; ++i)
    ASSERT_EQ(sh("SLURM_ARRAY_TASK_ID=" + std::to_string(i) + " SLURM_CPUS_PER_TASK=1 bash " + (sdir / "cohort-rerun-array.sh").string() +
                 " > " + (dir / "task.txt").string() + " 2>&1"),
              0)
        << slurp(dir / "task.txt");
  ASSERT_EQ(sh("bash " + (sdir / "cohort-rerun-merge.sh").string() + " > " + (dir / "merge2.txt").string() + " 2>&1"), 0)
      << slurp(dir / "merge2.txt");
  const std::string status = slurp(dir / "merge2.txt");
  EXPECT_NE(status.find("10 trials: 10 done"), std::string::npos) << status;
  // every trial done, one result each, the same rows as the experiment run with whole files
  const auto ref = test::temp_dir("rerun-ref");
  const BrokenExperiment good(ref / "exp");
  good.fix_inputs();
  ASSERT_EQ(sh(cohort("run " + good.manifest.string(), ref / "log.txt")), 0) << slurp(ref / "log.txt");
  const std::string after = rows(db);
  EXPECT_EQ(after, rows(ref / "exp/out/results.db"));
  // an old shard (with a failure) merged again does not displace the rerun's result
  ASSERT_EQ(sh(cohort("merge " + db.string() + shards, dir / "merge3.txt")), 0) << slurp(dir / "merge3.txt");
  EXPECT_EQ(rows(db), after);
  EXPECT_NE(slurp(dir / "merge3.txt").find("0 trial results added"), std::string::npos) << slurp(dir / "merge3.txt");
  // and nothing is left to rerun
  ASSERT_EQ(sh(cohort("slurm " + x.manifest.string() + " --failed --db " + db.string() + " --array 3", dir / "slurm2.txt")), 0);
  EXPECT_NE(slurp(dir / "slurm2.txt").find("nothing to rerun"), std::string::npos) << slurp(dir / "slurm2.txt");
}

}  // namespace
}  // namespace cohort
