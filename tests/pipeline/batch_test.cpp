// The batch service (issue 7): a manifest over OpenSim's reference walking trials, run by the
// real command line; kill -9 in the middle and resume; failing trials isolated; rerun;
// readers beside a writer; workers do not change the numbers.
#include <gtest/gtest.h>
#include <pugixml.hpp>
#include <signal.h>
#include <sqlite3.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <thread>

#include "pipeline/manifest.hpp"
#include "pipeline/run_tool.hpp"
#include "pipeline/sto.hpp"
#include "tests/test_support.hpp"

namespace cohort {
namespace {

namespace fs = std::filesystem;

using test::slurp;

int sh(const std::string& cmd) { return test::shell(cmd); }

std::string cohort_cmd(const std::string& args, const fs::path& log) {
  return std::string(COHORT_BINARY) + " " + args + " > " + log.string() + " 2>&1";
}

// one value from the database
std::string scalar(const fs::path& db, const std::string& sql) {
  sqlite3* h = nullptr;
  sqlite3_open_v2(db.c_str(), &h, SQLITE_OPEN_READONLY, nullptr);
  sqlite3_stmt* s = nullptr;
  std::string out;
  if (sqlite3_prepare_v2(h, sql.c_str(), -1, &s, nullptr) == SQLITE_OK && sqlite3_step(s) == SQLITE_ROW) {
    const unsigned char* t = sqlite3_column_text(s, 0);
    out = t ? reinterpret_cast<const char*>(t) : "";
  }
  sqlite3_finalize(s);
  sqlite3_close(h);
  return out;
}

// every stored table of every done trial, as one comparable string
std::string all_series(const fs::path& db) {
  sqlite3* h = nullptr;
  sqlite3_open_v2(db.c_str(), &h, SQLITE_OPEN_READONLY, nullptr);
  sqlite3_stmt* s = nullptr;
  sqlite3_prepare_v2(h,
                     "SELECT su.name, t.name, se.file, se.labels, se.time, se.data FROM series se JOIN trial_run tr ON "
                     "tr.id = se.trial_run_id JOIN trial t ON t.id = tr.trial_id JOIN subject su ON su.id = t.subject_id "
                     "WHERE tr.status = 'done' ORDER BY su.name, t.name, se.file",
                     -1, &s, nullptr);
  std::string out;
  while (sqlite3_step(s) == SQLITE_ROW) {
    for (int c = 0; c < 4; ++c) out += std::string(reinterpret_cast<const char*>(sqlite3_column_text(s, c))) + "|";
    for (int c = 4; c < 6; ++c)
      out.append(static_cast<const char*>(sqlite3_column_blob(s, c)), sqlite3_column_bytes(s, c));
    out += "\n";
  }
  sqlite3_finalize(s);
  sqlite3_close(h);
  return out;
}

struct Walk {
  fs::path dir, model, trc, grf, tasks;
  double t0, t1;
};

Walk gait10dof() {
  const auto d = test::reference_dir() / "gait10dof18musc_walk";
  return {d, d / "subject01.osim", d / "subject01_walk.trc", d / "subject01_walk_grf.xml", d / "IK/walk_Setup_IK.xml", 0.5, 1.0};
}
Walk gait2354() {
  const auto d = test::reference_dir() / "gait2354_walk";
  return {d, d / "OutputReference/subject01_simbody.osim", d / "subject01_walk1.trc", d / "subject01_walk1_grf.xml",
          d / "subject01_Setup_IK.xml", 0.4, 1.6};
}

// a manifest of `n` trials of one subject, all the same walking trial (ids walk00..)
fs::path write_manifest(const fs::path& dir, const Walk& w, int n, const std::string& extra_trials = "",
                        const std::string& extra_params = "") {
  std::ostringstream m;
  m << "[experiment]\nname = \"test\"\nmodel = \"" << w.model.string() << "\"\noutput = \"out\"\n\n";
  // the cutoff OpenSim's setups use, so that trial files equal run-tool's
  m << "[parameters.filter]\ncutoff = \"fixed\"\n";
  m << "[parameters.ik]\ntask_set = \"" << w.tasks.string() << "\"\nclean_markers = false\n" << extra_params << "\n";
  m << "[[subject]]\nid = \"S01\"\nmass_kg = 72.6\nmodel = \"" << w.model.string() << "\"\n\n";
  for (int i = 0; i < n; ++i) {
    char id[16];
    std::snprintf(id, sizeof id, "walk%02d", i);
    m << "[[trial]]\nsubject = \"S01\"\nid = \"" << id << "\"\nmarkers = \"" << w.trc.string()
      << "\"\nexternal_loads = \"" << w.grf.string() << "\"\ntime = [" << w.t0 << ", " << w.t1 << "]\n"
      << "condition = { speed = \"" << (i % 2 ? "fast" : "slow") << "\" }\n\n";
  }
  m << extra_trials;
  fs::create_directories(dir);
  std::ofstream(dir / "manifest.toml") << m.str();
  return dir / "manifest.toml";
}

// ---- the trial files equal run-tool's for the same inputs ------------------------------------

void check_equals_run_tool(const Walk& w, const char* tag) {
  const auto dir = test::temp_dir(tag);
  const fs::path manifest = write_manifest(dir, w, 1);
  ASSERT_EQ(sh(cohort_cmd("run " + manifest.string(), dir / "log.txt")), 0) << slurp(dir / "log.txt");
  const fs::path trial = dir / "out/S01/walk00";
  // run-tool on the same inputs: the IK setup with this trial's markers and time range
  {
    std::string x = slurp(w.tasks);
    const auto set = [&](const std::string& tag_, const std::string& v) {
      const auto a = x.find("<" + tag_ + ">"), b = x.find("</" + tag_ + ">");
      if (a != std::string::npos && b != std::string::npos) x.replace(a, b - a, "<" + tag_ + ">" + v);
      else {
        const auto c = x.find("<IKTaskSet");
        x.insert(c, "<" + tag_ + ">" + v + "</" + tag_ + ">\n");
      }
    };
    set("model_file", w.model.string());
    set("marker_file", w.trc.string());
    set("time_range", std::to_string(w.t0) + " " + std::to_string(w.t1));
    set("output_motion_file", "rt_ik.mot");
    std::ofstream(dir / "ik_setup.xml") << x;
  }
  RunToolOptions o;
  o.out_dir = (dir / "rt").string();
  o.model = w.model.string();  // also fills an empty <model_file/>
  run_tool((dir / "ik_setup.xml").string(), o);
  EXPECT_EQ(slurp(trial / "ik.mot"), slurp(dir / "rt/rt_ik.mot")) << "ik.mot differs from run-tool's";
  // ID from run-tool's motion, with the parameter set's cutoff (6 Hz) and the trial's range
  std::ofstream(dir / "id_setup.xml") << "<OpenSimDocument Version=\"40000\"><InverseDynamicsTool name=\"t\">"
                                      << "<model_file>" << w.model.string() << "</model_file>"
                                      << "<time_range>" << w.t0 << " " << w.t1 << "</time_range>"
                                      << "<forces_to_exclude>Muscles</forces_to_exclude>"
                                      << "<external_loads_file>" << w.grf.string() << "</external_loads_file>"
                                      << "<coordinates_file>" << (dir / "rt/rt_ik.mot").string() << "</coordinates_file>"
                                      << "<lowpass_cutoff_frequency_for_coordinates>6</lowpass_cutoff_frequency_for_coordinates>"
                                      << "<output_gen_force_file>rt_id.sto</output_gen_force_file>"
                                      << "</InverseDynamicsTool></OpenSimDocument>\n";
  run_tool((dir / "id_setup.xml").string(), o);
  EXPECT_EQ(slurp(trial / "id.sto"), slurp(dir / "rt/rt_id.sto")) << "id.sto differs from run-tool's";
  // export gives the same files back from the database
  ASSERT_EQ(sh(cohort_cmd("export " + (dir / "out/results.db").string() + " S01/walk00 --out " + (dir / "exp").string(),
                          dir / "log2.txt")),
            0);
  for (const char* f : {"ik.mot", "ik_marker_errors.sto", "id.sto"})
    EXPECT_EQ(slurp(trial / f), slurp(dir / "exp" / f)) << f << " from export differs";
}

TEST(Batch, Gait10dofTrialFilesEqualRunToolOutputs) {
  REQUIRE_REFERENCE();
  check_equals_run_tool(gait10dof(), "batch10");
}

TEST(Batch, Gait2354TrialFilesEqualRunToolOutputs) {
  REQUIRE_REFERENCE();
  check_equals_run_tool(gait2354(), "batch2354");
}

// ---- kill -9 and resume -----------------------------------------------------------------------

TEST(Batch, KilledRunResumesWithEveryTrialDoneOnce) {
  REQUIRE_REFERENCE();
  const Walk w = gait10dof();
  const auto ref = test::temp_dir("kill-ref");
  const auto dir = test::temp_dir("kill");
  const fs::path mref = write_manifest(ref, w, 40), mk = write_manifest(dir, w, 40);
  ASSERT_EQ(sh(cohort_cmd("run " + mref.string() + " --workers 2", ref / "log.txt")), 0) << slurp(ref / "log.txt");
  // start, wait until some trials are done, kill -9
  const pid_t pid = fork();
  if (pid == 0) {
    execl(COHORT_BINARY, COHORT_BINARY, "run", mk.c_str(), "--workers", "2", static_cast<char*>(nullptr));
    _exit(127);
  }
  const fs::path db = dir / "out/results.db";
  bool killed = false;
  for (int i = 0; i < 3000; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
    if (fs::exists(db) && std::atoi(scalar(db, "SELECT COUNT(*) FROM trial_run WHERE status = 'done'").c_str()) >= 3) {
      kill(pid, SIGKILL);
      killed = true;
      break;
    }
  }
  int status = 0;
  waitpid(pid, &status, 0);
  ASSERT_TRUE(killed) << "the run finished before it could be killed";
  const int done_before = std::atoi(scalar(db, "SELECT COUNT(*) FROM trial_run WHERE status = 'done'").c_str());
  EXPECT_LT(done_before, 40);
  // a killed trial holds no rows: only finished trial runs have results
  EXPECT_EQ(scalar(db, "SELECT COUNT(*) FROM series s JOIN trial_run tr ON tr.id = s.trial_run_id WHERE tr.status <> 'done'"), "0");
  ASSERT_EQ(sh(cohort_cmd("run " + mk.string() + " --workers 2", dir / "log2.txt")), 0) << slurp(dir / "log2.txt");
  EXPECT_EQ(scalar(db, "SELECT COUNT(*) FROM trial_run WHERE status = 'done'"), "40");
  EXPECT_EQ(scalar(db, "SELECT COUNT(*) FROM trial_run"), "40");
  EXPECT_EQ(scalar(db, "SELECT MAX(n) FROM (SELECT COUNT(*) n FROM trial_run GROUP BY trial_id)"), "1");
  EXPECT_EQ(all_series(db), all_series(ref / "out/results.db")) << "numbers differ from the uninterrupted run";
}

// ---- failures are isolated; rerun --failed --------------------------------------------------------

TEST(Batch, BadTrialsFailAloneAndRerunFailedCompletesThem) {
  REQUIRE_REFERENCE();
  const Walk w = gait10dof();
  const auto dir = test::temp_dir("fail");
  // a truncated copy of the markers, and loads whose data file is missing
  const std::string trc = slurp(w.trc);
  std::ofstream(dir / "truncated.trc") << trc.substr(0, trc.size() / 2);
  std::string grf = slurp(w.grf);
  const auto a = grf.find("<datafile>"), b = grf.find("</datafile>");
  grf.replace(a, b - a, "<datafile>" + (dir / "grf.mot").string());
  std::ofstream(dir / "grf.xml") << grf;
  std::ostringstream extra;
  extra << "[[trial]]\nsubject = \"S01\"\nid = \"truncated\"\nmarkers = \"" << (dir / "truncated.trc").string()
        << "\"\nexternal_loads = \"" << w.grf.string() << "\"\ntime = [0.5, 1.0]\n\n";
  extra << "[[trial]]\nsubject = \"S01\"\nid = \"noforces\"\nmarkers = \"" << w.trc.string()
        << "\"\nexternal_loads = \"" << (dir / "grf.xml").string() << "\"\ntime = [0.5, 1.0]\n\n";
  const fs::path m = write_manifest(dir, w, 3, extra.str());
  EXPECT_EQ(sh(cohort_cmd("run " + m.string(), dir / "log.txt")), 1) << slurp(dir / "log.txt");
  const fs::path db = dir / "out/results.db";
  EXPECT_EQ(scalar(db, "SELECT COUNT(*) FROM trial_run WHERE status = 'done'"), "3");
  EXPECT_EQ(scalar(db, "SELECT tr.stage FROM trial_run tr JOIN trial t ON t.id = tr.trial_id WHERE t.name = 'truncated'"), "ik");
  EXPECT_NE(scalar(db, "SELECT tr.error FROM trial_run tr JOIN trial t ON t.id = tr.trial_id WHERE t.name = 'truncated'")
                .find("truncated.trc"),
            std::string::npos);
  EXPECT_EQ(scalar(db, "SELECT tr.stage FROM trial_run tr JOIN trial t ON t.id = tr.trial_id WHERE t.name = 'noforces'"), "id");
  EXPECT_NE(scalar(db, "SELECT tr.error FROM trial_run tr JOIN trial t ON t.id = tr.trial_id WHERE t.name = 'noforces'")
                .find("grf.mot"),
            std::string::npos);
  // status says so, one line per trial
  ASSERT_EQ(sh(cohort_cmd("status " + m.string(), dir / "status.txt")), 0);
  EXPECT_NE(slurp(dir / "status.txt").find("S01/truncated  failed"), std::string::npos) << slurp(dir / "status.txt");
  // fix the files, rerun the failed ones
  std::ofstream(dir / "truncated.trc") << trc;
  fs::copy_file(w.dir / "subject01_walk_grf.mot", dir / "grf.mot");
  EXPECT_EQ(sh(cohort_cmd("rerun " + m.string() + " --failed", dir / "log2.txt")), 0) << slurp(dir / "log2.txt");
  EXPECT_EQ(scalar(db, "SELECT COUNT(*) FROM trial_run WHERE status = 'done'"), "5");
  EXPECT_NE(slurp(dir / "log2.txt").find("2 run (2 done"), std::string::npos) << slurp(dir / "log2.txt");
}

// ---- workers, readers, parameter sets -------------------------------------------------------------------

TEST(Batch, OneAndTwoWorkersGiveTheSameNumbersBitForBit) {
  REQUIRE_REFERENCE();
  const Walk w = gait10dof();
  const auto d1 = test::temp_dir("w1"), d2 = test::temp_dir("w2");
  ASSERT_EQ(sh(cohort_cmd("run " + write_manifest(d1, w, 6).string() + " --workers 1", d1 / "log.txt")), 0);
  ASSERT_EQ(sh(cohort_cmd("run " + write_manifest(d2, w, 6).string() + " --workers 2", d2 / "log.txt")), 0);
  const std::string a = all_series(d1 / "out/results.db");
  EXPECT_FALSE(a.empty());
  EXPECT_EQ(a, all_series(d2 / "out/results.db"));
}

TEST(Batch, StatusAndQueryFromASecondProcessWhileARunWrites) {
  REQUIRE_REFERENCE();
  const Walk w = gait10dof();
  const auto dir = test::temp_dir("readers");
  const fs::path m = write_manifest(dir, w, 20);
  const pid_t pid = fork();
  if (pid == 0) {
    execl(COHORT_BINARY, COHORT_BINARY, "run", m.c_str(), "--workers", "1", static_cast<char*>(nullptr));
    _exit(127);
  }
  const fs::path db = dir / "out/results.db";
  int reads = 0;
  for (int i = 0; i < 2000 && reads < 5; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
    if (!fs::exists(db)) continue;
    EXPECT_EQ(sh(cohort_cmd("status " + db.string(), dir / "s.txt")), 0) << slurp(dir / "s.txt");
    EXPECT_EQ(sh(cohort_cmd("query " + db.string() + " \"SELECT COUNT(*) FROM trial_run\"", dir / "q.txt")), 0)
        << slurp(dir / "q.txt");
    ++reads;
  }
  int status = 0;
  waitpid(pid, &status, 0);
  EXPECT_EQ(WEXITSTATUS(status), 0);
  EXPECT_GE(reads, 1);
  // query is read-only: a write is refused
  EXPECT_EQ(sh(cohort_cmd("query " + db.string() + " \"DELETE FROM trial_run\"", dir / "w.txt")), 2);
  EXPECT_NE(slurp(dir / "w.txt").find("read-only"), std::string::npos) << slurp(dir / "w.txt");
  EXPECT_EQ(scalar(db, "SELECT COUNT(*) FROM trial_run WHERE status = 'done'"), "20");
}

TEST(Batch, ANewParameterSetMakesANewRunAndKeepsTheOldResults) {
  REQUIRE_REFERENCE();
  const Walk w = gait10dof();
  const auto dir = test::temp_dir("params");
  ASSERT_EQ(sh(cohort_cmd("run " + write_manifest(dir, w, 2).string(), dir / "log.txt")), 0);
  ASSERT_EQ(sh(cohort_cmd("run " + write_manifest(dir, w, 2, "", "accuracy = 1e-6\n").string(), dir / "log2.txt")), 0);
  const fs::path db = dir / "out/results.db";
  EXPECT_EQ(scalar(db, "SELECT COUNT(*) FROM parameter_set"), "2");
  EXPECT_EQ(scalar(db, "SELECT COUNT(*) FROM trial_run WHERE status = 'done'"), "4");
  EXPECT_EQ(scalar(db, "SELECT COUNT(DISTINCT parameter_set_id) FROM trial_run"), "2");
  // and running the second set again does nothing
  ASSERT_EQ(sh(cohort_cmd("run " + (dir / "manifest.toml").string(), dir / "log3.txt")), 0);
  EXPECT_NE(slurp(dir / "log3.txt").find("0 run"), std::string::npos) << slurp(dir / "log3.txt");
}

TEST(Batch, AnUnwritableOutputFolderIsAClearError) {
  REQUIRE_REFERENCE();
  const Walk w = gait10dof();
  const auto dir = test::temp_dir("rofs");
  std::string m = slurp(write_manifest(dir, w, 1));
  // /proc refuses new folders even to root
  m.replace(m.find("output = \"out\""), 14, "output = \"/proc/cohort-no-such-folder/out\"");
  std::ofstream(dir / "manifest.toml") << m;
  EXPECT_EQ(sh(cohort_cmd("run " + (dir / "manifest.toml").string(), dir / "log.txt")), 2);
  EXPECT_NE(slurp(dir / "log.txt").find("cannot create the output folder"), std::string::npos) << slurp(dir / "log.txt");
}

// ---- manifest validation -------------------------------------------------------------------------

TEST(Manifest, ReportsEveryProblemAtOnceWithFileKeyAndLine) {
  const auto dir = test::temp_dir("badmanifest");
  std::ofstream(dir / "model.osim") << "<OpenSimDocument Version=\"40000\"><Model name=\"m\"><BodySet/></Model></OpenSimDocument>";
  std::ofstream(dir / "a.trc") << "x";
  std::ofstream(dir / "manifest.toml") << "[experiment]\n"
                                          "name = \"bad\"\n"
                                          "model = \"model.osim\"\n"
                                          "stages = [\"ik\", \"rra\"]\n"
                                          "colour = \"blue\"\n"
                                          "[parameters.ik]\n"
                                          "acuracy = 1e-6\n"
                                          "[[subject]]\n"
                                          "id = \"S01\"\n"
                                          "[[trial]]\n"
                                          "subject = \"S01\"\n"
                                          "id = \"t1\"\n"
                                          "markers = \"a.trc\"\n"
                                          "[[trial]]\n"
                                          "subject = \"S01\"\n"
                                          "id = \"t1\"\n"
                                          "markers = \"missing.trc\"\n"
                                          "[[trial]]\n"
                                          "subject = \"S02\"\n"
                                          "id = \"t2\"\n"
                                          "markers = \"a.trc\"\n";
  try {
    load_manifest((dir / "manifest.toml").string());
    FAIL() << "no error";
  } catch (const ManifestError& e) {
    const std::string w = e.what();
    EXPECT_NE(w.find(":4: experiment.stages: unknown stage 'rra'"), std::string::npos) << w;
    EXPECT_NE(w.find(":5: experiment.colour: unknown key"), std::string::npos) << w;
    EXPECT_NE(w.find(":7: parameters.ik.acuracy: unknown key"), std::string::npos) << w;
    EXPECT_NE(w.find("missing.trc' does not exist"), std::string::npos) << w;
    EXPECT_NE(w.find("a second trial with this subject and id"), std::string::npos) << w;
    EXPECT_NE(w.find("subject 'S02' is not defined"), std::string::npos) << w;
    EXPECT_GE(e.problems().size(), 6u);
  }
  // and the command line exits with 2
  EXPECT_EQ(sh(cohort_cmd("run " + (dir / "manifest.toml").string(), dir / "log.txt")), 2);
}

TEST(Manifest, PatternTrialsAndTheParameterHash) {
  const auto dir = test::temp_dir("pattern");
  for (const char* s : {"S01", "S02"})
    for (const char* t : {"reach-01", "reach-02"}) {
      fs::create_directories(dir / "data" / s);
      std::ofstream(dir / "data" / s / (std::string(t) + ".trc")) << "x";
      std::ofstream(dir / "data" / s / (std::string(t) + "_grf.xml")) << "x";
    }
  std::ofstream(dir / "m.osim") << "x";
  const std::string base = "[experiment]\nmodel = \"m.osim\"\n[[subject]]\nid = \"S01\"\n[[subject]]\nid = \"S02\"\n"
                           "[[trials]]\nmarkers = \"data/{subject}/{trial}.trc\"\nexternal_loads = \"data/{subject}/{trial}_grf.xml\"\n"
                           "condition = { target = \"{trial}\" }\n";
  std::ofstream(dir / "manifest.toml") << base;
  const Manifest m = load_manifest((dir / "manifest.toml").string());
  ASSERT_EQ(m.trials.size(), 4u);
  EXPECT_EQ(m.trials[0].key(), "S01/reach-01");
  EXPECT_EQ(m.trials[3].key(), "S02/reach-02");
  EXPECT_EQ(m.trials[1].condition.at("target"), "reach-02");
  EXPECT_TRUE(fs::exists(m.trials[2].external_loads));
  // one changed key changes the set's hash; the same keys give the same hash
  std::ofstream(dir / "manifest2.toml") << base << "[parameters.id]\nlowpass_cutoff_hz = 8.0\n";
  const Manifest m2 = load_manifest((dir / "manifest2.toml").string());
  EXPECT_NE(m.parameters.sha256(), m2.parameters.sha256());
  EXPECT_EQ(m2.parameters.number("id", "lowpass_cutoff_hz"), 8.0);
  EXPECT_EQ(m.parameters.sha256(), load_manifest((dir / "manifest.toml").string()).parameters.sha256());
  // values out of their range are named with their key, all at once
  std::ofstream(dir / "manifest3.toml") << base
                                        << "[parameters.so]\nconvergence_criterion = -1e-4\nactivation_exponent = 0.5\n"
                                           "[parameters.cmc]\ntime_window_s = -0.01\nfast_target_solver = \"ipopt\"\n";
  try {
    load_manifest((dir / "manifest3.toml").string());
    FAIL() << "no error";
  } catch (const ManifestError& e) {
    const std::string w = e.what();
    EXPECT_NE(w.find("parameters.so.convergence_criterion: must be >= 0 (0: the exact optimum)"), std::string::npos) << w;
    EXPECT_NE(w.find("parameters.so.activation_exponent: must be at least 1"), std::string::npos) << w;
    EXPECT_NE(w.find("parameters.cmc.time_window_s: must be positive"), std::string::npos) << w;
    EXPECT_NE(w.find("parameters.cmc.fast_target_solver: expected \"opensim_ipopt\" or \"exact\", got \"ipopt\""),
              std::string::npos)
        << w;
    EXPECT_EQ(e.problems().size(), 4u);
  }
}

}  // namespace
}  // namespace cohort

namespace cohort {
namespace {

TEST(Batch, ScalesEachSubjectOnceFromItsStaticTrialAndUsesTheScaledModel) {
  // the subject's static trial, mass and height with the tutorial's ScaleTool setup: the
  // scaled model's markers equal OpenSim 4.6's (../shared/reference/opensim46/gait2354_walk/scale)
  REQUIRE_REFERENCE();
  const auto R = test::reference_dir() / "gait2354_walk";
  const auto dir = test::temp_dir("batchscale");
  std::ostringstream m;
  m << "[experiment]\nmodel = \"" << (R / "gait2354_simbody.osim").string() << "\"\noutput = \"out\"\n"
    << "[parameters.scale]\nsetup = \"" << (R / "subject01_Setup_Scale.xml").string() << "\"\n"
    << "[parameters.ik]\ntask_set = \"" << (R / "subject01_Setup_IK.xml").string() << "\"\n"
    << "[[subject]]\nid = \"subject01\"\nmass_kg = 72.6\nheight_m = 1.8034\nstatic = \""
    << (R / "subject01_static.trc").string() << "\"\n";
  for (const char* id : {"walk1", "walk1b"})
    m << "[[trial]]\nsubject = \"subject01\"\nid = \"" << id << "\"\nmarkers = \"" << (R / "subject01_walk1.trc").string()
      << "\"\nexternal_loads = \"" << (R / "subject01_walk1_grf.xml").string() << "\"\ntime = [0.4, 0.8]\n";
  std::ofstream(dir / "manifest.toml") << m.str();
  ASSERT_EQ(sh(cohort_cmd("run " + (dir / "manifest.toml").string(), dir / "log.txt")), 0) << slurp(dir / "log.txt");
  const fs::path scaled = dir / "out/subject01/scaled_model.osim";
  ASSERT_TRUE(fs::exists(scaled));
  const fs::path db = dir / "out/results.db";
  EXPECT_EQ(scalar(db, "SELECT COUNT(*) FROM stage_result WHERE stage = 'scale' AND status = 'done'"), "2");
  // scaled once: both trials carry the same scale record
  EXPECT_EQ(scalar(db, "SELECT COUNT(DISTINCT wall_s) FROM stage_result WHERE stage = 'scale'"), "1");
  // markers of the model the trials used vs OpenSim 4.6's marker-placed model
  pugi::xml_document a, b;
  ASSERT_TRUE(a.load_file(scaled.c_str()));
  ASSERT_TRUE(b.load_file((test::reference46_dir() / "gait2354_walk/scale/subject01_simbody.osim").c_str()));
  int compared = 0;
  for (const auto& n : b.select_nodes("//MarkerSet/objects/Marker")) {
    const std::string name = n.node().attribute("name").value();
    const auto other = a.select_node(("//MarkerSet/objects/Marker[@name='" + name + "']").c_str());
    ASSERT_TRUE(other) << name;
    std::istringstream pa(other.node().child("location").text().get()), pb(n.node().child("location").text().get());
    for (int k = 0; k < 3; ++k) {
      double x, y;
      pa >> x;
      pb >> y;
      EXPECT_NEAR(x, y, 1e-4) << name;
    }
    ++compared;
  }
  EXPECT_GE(compared, 39);
}

}  // namespace
}  // namespace cohort

namespace cohort {
namespace {

TEST(Batch, StaticOptimizationStageInParallelWorkers) {
  // stage so with the tutorial's reserves, 2 workers (Ipopt's MUMPS is not thread-safe: the
  // solver serialises it); each trial's so files equal run-tool on the setup it leaves behind
  REQUIRE_REFERENCE();
  const Walk w = gait10dof();
  const auto dir = test::temp_dir("batchso");
  const fs::path m = write_manifest(dir, w, 4, "",
                                    "[parameters.so]\nforce_set = \"" + (w.dir / "CMC/gait10dof_Reserve_Actuators.xml").string() + "\"\n");
  std::string text = slurp(m);
  text.replace(text.find("output = \"out\""), 14, "output = \"out\"\nstages = [\"ik\", \"id\", \"so\"]");
  std::ofstream(m) << text;
  ASSERT_EQ(sh(cohort_cmd("run " + m.string() + " --workers 2", dir / "log.txt")), 0) << slurp(dir / "log.txt");
  const fs::path db = dir / "out/results.db";
  EXPECT_EQ(scalar(db, "SELECT COUNT(*) FROM stage_result WHERE stage = 'so' AND status = 'done'"), "4");
  // the reserves on muscle-spanned coordinates carry a small share of the joint moments
  // (lumbar_extension, which no muscle spans, is left out of the share)
  EXPECT_EQ(scalar(db, "SELECT COUNT(*) FROM quality WHERE metric = 'so_reserve_share' AND pass = 1"), "4");
  const fs::path t = dir / "out/S01/walk01";
  const Table act = read_sto((t / "so_activation.sto").string());
  EXPECT_GT(act.cols(), 18);
  for (const char* muscle : {"soleus_r", "hamstrings_l", "vasti_r"}) {
    const int c = act.column(muscle);
    ASSERT_GE(c, 0) << muscle;
    EXPECT_GE(act.data.col(c).minCoeff(), 0.0);
    EXPECT_LE(act.data.col(c).maxCoeff(), 1.0 + 1e-9);
  }
  ASSERT_EQ(sh(cohort_cmd("run-tool " + (t / "so_setup.xml").string() + " --out " + (dir / "rt").string(), dir / "rt.txt")), 0)
      << slurp(dir / "rt.txt");
  EXPECT_EQ(slurp(t / "so_activation.sto"), slurp(dir / "rt/so_StaticOptimization_activation.sto"));
  EXPECT_EQ(slurp(t / "so_force.sto"), slurp(dir / "rt/so_StaticOptimization_force.sto"));
}

}  // namespace
}  // namespace cohort
