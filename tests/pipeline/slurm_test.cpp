// A real Slurm (issue 9): Debian's slurm-wlm and munge on localhost with a one-node
// configuration written here; `cohort slurm --submit` runs the array and its merge job; the
// merged database equals a run on one machine. Then the rerun of a merged database's failed
// trials (`cohort slurm --failed --submit`), and a rerun task whose cohort is killed with
// SIGKILL mid-trial and resubmitted. Skipped, with the reason, only where Slurm cannot start.
#include <gtest/gtest.h>
#include <fcntl.h>
#include <sqlite3.h>
#include <sys/file.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <thread>
#include <vector>

#include "tests/test_support.hpp"

namespace cohort {
namespace {

namespace fs = std::filesystem;

using test::slurp;

int sh(const std::string& cmd) { return test::shell(cmd); }

std::string out_of(const std::string& cmd) {
  std::string out;
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) return out;
  char buf[512];
  while (fgets(buf, sizeof buf, p)) out += buf;
  pclose(p);
  return out;
}

std::string rows(const fs::path& db) {
  sqlite3* h = nullptr;
  sqlite3_open_v2(db.c_str(), &h, SQLITE_OPEN_READONLY, nullptr);
  std::string out;
  for (const char* sql : {"SELECT s.name || '/' || t.name || ' ' || tr.status FROM trial_run tr JOIN trial t ON t.id = tr.trial_id "
                          "JOIN subject s ON s.id = t.subject_id ORDER BY 1",
                          "SELECT s.name || '/' || t.name || ' ' || se.file || ' ' || hex(se.data) FROM series se JOIN trial_run tr "
                          "ON tr.id = se.trial_run_id JOIN trial t ON t.id = tr.trial_id JOIN subject s ON s.id = t.subject_id ORDER BY 1"}) {
    sqlite3_stmt* st = nullptr;
    sqlite3_prepare_v2(h, sql, -1, &st, nullptr);
    while (sqlite3_step(st) == SQLITE_ROW) out += std::string(reinterpret_cast<const char*>(sqlite3_column_text(st, 0))) + "\n";
    sqlite3_finalize(st);
  }
  sqlite3_close(h);
  return out;
}

class LocalSlurm {
 public:
  explicit LocalSlurm(const fs::path& dir) : dir_(dir) {}
  // "" when running, else why not
  std::string start() {
    for (const char* b : {"/usr/sbin/slurmctld", "/usr/sbin/slurmd", "/usr/sbin/munged", "/usr/bin/sbatch", "/usr/bin/squeue"})
      if (!fs::exists(b)) return std::string(b) + " is not installed (Debian packages slurm-wlm and munge)";
    if (geteuid() != 0) return "starting slurmctld, slurmd and munged needs root";
    // one local Slurm on this machine at a time: ctest runs the tests of this file in parallel
    // processes, and their daemons would share the ports; the lock is held until this
    // process's Slurm is shut down at exit
    // O_CLOEXEC: the daemons started below must not inherit (and so hold) the lock
    lock_fd_ = ::open("/tmp/cohort-test-slurm.lock", O_RDWR | O_CREAT | O_CLOEXEC, 0644);
    if (lock_fd_ < 0) return "cannot open /tmp/cohort-test-slurm.lock";
    bool locked = false;  // waited for, but never for ever: a holder that does not let go is named
    for (int i = 0; i < 3000 && !locked; ++i) {
      locked = flock(lock_fd_, LOCK_EX | LOCK_NB) == 0;
      if (!locked) std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    if (!locked) {
      ADD_FAILURE() << "another process held /tmp/cohort-test-slurm.lock for 300 s: " << out_of("fuser -v /tmp/cohort-test-slurm.lock 2>&1 | tail -n 5");
      return "the lock was not released";
    }
    char host[256] = {0};
    gethostname(host, sizeof host - 1);
    std::string h = host;
    if (const auto dot = h.find('.'); dot != std::string::npos) h = h.substr(0, dot);
    fs::create_directories(dir_ / "state");
    fs::create_directories(dir_ / "spool");
    const long cpus = sysconf(_SC_NPROCESSORS_ONLN);
    std::ofstream(dir_ / "slurm.conf")
        << "ClusterName=cohorttest\nSlurmctldHost=" << h << "\nSlurmUser=root\nSlurmdUser=root\nAuthType=auth/munge\n"
        << "StateSaveLocation=" << (dir_ / "state").string() << "\nSlurmdSpoolDir=" << (dir_ / "spool").string() << "\n"
        << "SlurmctldPidFile=" << (dir_ / "slurmctld.pid").string() << "\nSlurmdPidFile=" << (dir_ / "slurmd.pid").string() << "\n"
        << "SlurmctldLogFile=" << (dir_ / "slurmctld.log").string() << "\nSlurmdLogFile=" << (dir_ / "slurmd.log").string() << "\n"
        << "SlurmctldPort=" << 16817 << "\nSlurmdPort=" << 16818 << "\n"
        << "ProctrackType=proctrack/linuxproc\nTaskPlugin=task/none\nSchedulerType=sched/builtin\nSelectType=select/cons_tres\n"
        << "SelectTypeParameters=CR_Core\nReturnToService=2\nMpiDefault=none\nJobAcctGatherType=jobacct_gather/none\n"
        << "NodeName=" << h << " CPUs=" << cpus << " State=UNKNOWN\nPartitionName=debug Nodes=" << h
        << " Default=YES MaxTime=INFINITE State=UP\n";
    conf_ = (dir_ / "slurm.conf").string();
    setenv("SLURM_CONF", conf_.c_str(), 1);
    // munge: reuse a running daemon, else start one
    if (sh("munge -n 2>/dev/null | unmunge > /dev/null 2>&1") != 0) {
      sh("mkdir -p /run/munge /var/log/munge /var/lib/munge; chown -R munge:munge /run/munge /var/log/munge /var/lib/munge "
         "/etc/munge 2>/dev/null");
      if (!fs::exists("/etc/munge/munge.key")) sh("mungekey -c > /dev/null 2>&1 || /usr/sbin/create-munge-key -f > /dev/null 2>&1");
      sh("chown munge:munge /etc/munge/munge.key 2>/dev/null; chmod 400 /etc/munge/munge.key");
      sh("/usr/sbin/munged --force > " + (dir_ / "munged.log").string() + " 2>&1");
      for (int i = 0; i < 50 && sh("munge -n 2>/dev/null | unmunge > /dev/null 2>&1") != 0; ++i)
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
      if (sh("munge -n 2>/dev/null | unmunge > /dev/null 2>&1") != 0) return "munged did not start: " + slurp(dir_ / "munged.log");
    }
    if (sh("/usr/sbin/slurmctld -f " + conf_ + " > /dev/null 2>&1") != 0) return "slurmctld did not start: " + slurp(dir_ / "slurmctld.log");
    started_ = true;
    if (sh("/usr/sbin/slurmd -f " + conf_ + " > /dev/null 2>&1") != 0) return "slurmd did not start: " + slurp(dir_ / "slurmd.log");
    for (int i = 0; i < 100; ++i) {
      const std::string s = out_of("sinfo -h -o %t 2>/dev/null");
      if (s.find("idle") != std::string::npos) return "";
      std::this_thread::sleep_for(std::chrono::milliseconds(200));
    }
    return "the node did not become idle: " + out_of("sinfo 2>&1") + slurp(dir_ / "slurmd.log");
  }
  bool wait_empty(int seconds) {
    for (int i = 0; i < seconds * 5; ++i) {
      if (out_of("squeue -h 2>/dev/null").empty()) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(200));
    }
    return false;
  }
  ~LocalSlurm() {
    if (!started_) {
      if (lock_fd_ >= 0) ::close(lock_fd_);
      return;
    }
    sh("scontrol shutdown > /dev/null 2>&1");
    for (const char* pid : {"slurmd.pid", "slurmctld.pid"})
      if (fs::exists(dir_ / pid)) sh("kill " + slurp(dir_ / pid) + " > /dev/null 2>&1");
    // wait (up to 10 s) until the daemons have exited before the next process may start its own
    for (int i = 0; i < 50; ++i) {
      bool alive = false;
      for (const char* pid : {"slurmd.pid", "slurmctld.pid"})
        if (fs::exists(dir_ / pid)) alive = alive || sh("kill -0 " + slurp(dir_ / pid) + " > /dev/null 2>&1") == 0;
      if (!alive) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(200));
    }
    unsetenv("SLURM_CONF");
    if (lock_fd_ >= 0) ::close(lock_fd_);  // after the daemons are gone
  }

 private:
  int lock_fd_ = -1;
  fs::path dir_;
  std::string conf_;
  bool started_ = false;
};

// one Slurm for the tests of this program (started at first use, stopped at exit)
LocalSlurm& local_slurm(std::string& why) {
  static const fs::path dir = test::temp_dir("slurm-daemons");
  static LocalSlurm slurm(dir);
  static const std::string started = slurm.start();
  why = started;
  return slurm;
}

fs::path manifest(const fs::path& dir) {
  const auto R = test::reference_dir() / "gait10dof18musc_walk";
  std::ostringstream m;
  m << "[experiment]\nname = \"slurm\"\nmodel = \"" << (R / "subject01.osim").string() << "\"\noutput = \"out\"\n"
    << "[parameters.ik]\ntask_set = \"" << (R / "IK/walk_Setup_IK.xml").string() << "\"\n";
  for (const char* s : {"S01", "S02", "S03", "S04", "S05", "S06"}) m << "[[subject]]\nid = \"" << s << "\"\nmass_kg = 70\n";
  for (const char* s : {"S01", "S02", "S03", "S04", "S05", "S06"})
    for (const char* t : {"a", "b"})
      m << "[[trial]]\nsubject = \"" << s << "\"\nid = \"" << t << "\"\nmarkers = \"" << (R / "subject01_walk.trc").string()
        << "\"\nexternal_loads = \"" << (R / "subject01_walk_grf.xml").string() << "\"\ntime = [0.5, 0.8]\n";
  fs::create_directories(dir);
  std::ofstream(dir / "manifest.toml") << m.str();
  return dir / "manifest.toml";
}

TEST(Slurm, JobArrayAndMergeOnARealSlurm) {
  REQUIRE_REFERENCE();
  const auto dir = test::temp_dir("slurm-real");
  std::string why;
  LocalSlurm& slurm = local_slurm(why);
  if (!why.empty()) GTEST_SKIP() << "Slurm cannot start here: " << why;
  // the same experiment on one machine
  const auto ref = test::temp_dir("slurm-ref");
  ASSERT_EQ(sh(std::string(COHORT_BINARY) + " run " + manifest(ref).string() + " > " + (ref / "log.txt").string() + " 2>&1"), 0);
  const fs::path m = manifest(dir / "exp");
  const std::string cmd = std::string(COHORT_BINARY) + " slurm " + m.string() + " --array 3 --cpus 1 --submit --cohort " +
                          COHORT_BINARY + " > " + (dir / "submit.txt").string() + " 2>&1";
  ASSERT_EQ(sh(cmd), 0) << slurp(dir / "submit.txt");
  ASSERT_TRUE(slurm.wait_empty(180)) << "the jobs did not finish: " << out_of("squeue 2>&1");
  const fs::path db = dir / "exp/out/results.db";
  ASSERT_TRUE(fs::exists(db)) << slurp(dir / "submit.txt");
  EXPECT_EQ(rows(db), rows(ref / "out/results.db"));
  // one array task cancelled (as a killed task) and resubmitted alone: the merge completes
  // the experiment with nothing lost or duplicated
  const fs::path m2 = manifest(dir / "exp2");
  ASSERT_EQ(sh(std::string(COHORT_BINARY) + " slurm " + m2.string() + " --array 3 --cpus 1 --cohort " + COHORT_BINARY + " > /dev/null"), 0);
  const fs::path script = dir / "exp2/out/slurm/cohort-array.sh";
  const std::string job = out_of("sbatch --parsable --hold " + script.string());
  ASSERT_FALSE(job.empty());
  const std::string id = job.substr(0, job.find_first_of("\n;"));
  sh("scancel " + id + "_1 > /dev/null 2>&1");
  sh("scontrol release " + id + " > /dev/null 2>&1");
  ASSERT_TRUE(slurm.wait_empty(180));
  ASSERT_EQ(sh("sbatch --parsable --array=1 " + script.string() + " > /dev/null"), 0);
  ASSERT_TRUE(slurm.wait_empty(180));
  ASSERT_EQ(sh("bash " + (dir / "exp2/out/slurm/cohort-merge.sh").string() + " > " + (dir / "merge2.txt").string() + " 2>&1"), 0)
      << slurp(dir / "merge2.txt");
  EXPECT_EQ(rows(dir / "exp2/out/results.db"), rows(ref / "out/results.db"));
}

// an experiment whose `broken` trials read a truncated copy of the marker file (3000 bytes: the
// header and a frame; they fail at IK); fix() puts the whole file there
fs::path broken_experiment(const fs::path& dir, const std::vector<std::string>& broken, std::vector<fs::path>* files) {
  const auto R = test::reference_dir() / "gait10dof18musc_walk";
  fs::create_directories(dir / "data");
  const std::string trc = slurp(R / "subject01_walk.trc");
  std::ostringstream m;
  m << "[experiment]\nname = \"rerun\"\nmodel = \"" << (R / "subject01.osim").string() << "\"\noutput = \"out\"\n"
    << "[parameters.ik]\ntask_set = \"" << (R / "IK/walk_Setup_IK.xml").string() << "\"\n";
  for (const char* s : {"S01", "S02", "S03", "S04"}) m << "[[subject]]\nid = \"" << s << "\"\nmass_kg = 70\n";
  for (const char* s : {"S01", "S02", "S03", "S04"})
    for (const char* t : {"a", "b"}) {
      const std::string key = std::string(s) + "/" + t;
      const fs::path markers = dir / "data" / (std::string(s) + "_" + t + ".trc");
      const bool bad = std::find(broken.begin(), broken.end(), key) != broken.end();
      std::ofstream(markers) << (bad ? trc.substr(0, 3000) : trc);
      if (bad && files) files->push_back(markers);
      m << "[[trial]]\nsubject = \"" << s << "\"\nid = \"" << t << "\"\nmarkers = \"" << markers.string()
        << "\"\nexternal_loads = \"" << (R / "subject01_walk_grf.xml").string() << "\"\ntime = [0.5, 0.8]\n";
    }
  std::ofstream(dir / "manifest.toml") << m.str();
  return dir / "manifest.toml";
}

void fix(const std::vector<fs::path>& files) {
  const std::string trc = slurp(test::reference_dir() / "gait10dof18musc_walk/subject01_walk.trc");
  for (const auto& f : files) std::ofstream(f) << trc;
}

// the experiment as 3 shards merged into <output>/results.db (on this machine)
fs::path merged(const fs::path& manifest, const fs::path& log) {
  const fs::path db = manifest.parent_path() / "out/results.db";
  std::string shards;
  for (int i = 0; i < 3; ++i) {
    const int rc = sh(std::string(COHORT_BINARY) + " run " + manifest.string() + " --shard " + std::to_string(i) + "/3 > " + log.string() + " 2>&1");
    if (rc != 0 && rc != 1) return {};
    shards += " " + db.string() + ".shard-" + std::to_string(i) + "-of-3";
  }
  if (sh(std::string(COHORT_BINARY) + " merge " + db.string() + shards + " > " + log.string() + " 2>&1") != 0) return {};
  return db;
}

long long count(const fs::path& db, const std::string& sql) {
  sqlite3* h = nullptr;
  if (sqlite3_open_v2(db.c_str(), &h, SQLITE_OPEN_READONLY, nullptr) != SQLITE_OK) {
    sqlite3_close(h);
    return -1;
  }
  sqlite3_busy_timeout(h, 2000);
  sqlite3_stmt* st = nullptr;
  long long n = -1;
  if (sqlite3_prepare_v2(h, sql.c_str(), -1, &st, nullptr) == SQLITE_OK && sqlite3_step(st) == SQLITE_ROW) n = sqlite3_column_int64(st, 0);
  sqlite3_finalize(st);
  sqlite3_close(h);
  return n;
}

TEST(Slurm, FailedTrialsRerunOnARealSlurmAndAKilledTaskResubmitted) {
  REQUIRE_REFERENCE();
  const auto dir = test::temp_dir("slurm-rerun");
  std::string why;
  LocalSlurm& slurm = local_slurm(why);
  if (!why.empty()) GTEST_SKIP() << "Slurm cannot start here: " << why;
  // the reference: the experiment with whole files on one machine
  const auto ref = test::temp_dir("slurm-rerun-ref");
  ASSERT_EQ(sh(std::string(COHORT_BINARY) + " run " + broken_experiment(ref, {}, nullptr).string() + " > " + (ref / "log.txt").string() +
               " 2>&1"),
            0)
      << slurp(ref / "log.txt");
  const std::string want = rows(ref / "out/results.db");

  // 1. a merged database with two failed trials; inputs fixed; the rerun array submitted
  std::vector<fs::path> files;
  const fs::path m = broken_experiment(dir / "exp", {"S02/b", "S03/a"}, &files);
  const fs::path db = merged(m, dir / "log.txt");
  ASSERT_FALSE(db.empty()) << slurp(dir / "log.txt");
  ASSERT_EQ(count(db, "SELECT COUNT(*) FROM trial_run WHERE status = 'failed'"), 2);
  fix(files);
  ASSERT_EQ(sh(std::string(COHORT_BINARY) + " slurm " + m.string() + " --failed --db " + db.string() + " --array 4 --cpus 1 --submit --cohort " +
               COHORT_BINARY + " > " + (dir / "submit.txt").string() + " 2>&1"),
            0)
      << slurp(dir / "submit.txt");
  EXPECT_NE(slurp(dir / "submit.txt").find("2 failed trials over 2 array tasks"), std::string::npos) << slurp(dir / "submit.txt");
  ASSERT_TRUE(slurm.wait_empty(180)) << "the jobs did not finish: " << out_of("squeue 2>&1");
  EXPECT_EQ(count(db, "SELECT COUNT(*) FROM trial_run WHERE status <> 'done'"), 0);
  EXPECT_EQ(rows(db), want);

  // 2. a rerun task whose cohort is killed (SIGKILL) while a trial runs, then resubmitted: the
  // wrapper starts the first rerun's cohort in the background and tells the test its pid
  std::vector<fs::path> files2;
  const fs::path m2 = broken_experiment(dir / "exp2", {"S01/a", "S02/b", "S03/a", "S04/b"}, &files2);
  const fs::path db2 = merged(m2, dir / "log2.txt");
  ASSERT_FALSE(db2.empty()) << slurp(dir / "log2.txt");
  fix(files2);
  const fs::path wrapper = dir / "cohort-wrapper.sh", pid_file = dir / "cohort.pid", killed = dir / "killed";
  std::ofstream(wrapper) << "#!/bin/bash\nif [ \"$1\" = rerun ] && [ ! -e " << killed.string() << " ]; then\n  " << COHORT_BINARY
                         << " \"$@\" &\n  echo $! > " << pid_file.string() << ".tmp; mv " << pid_file.string() << ".tmp " << pid_file.string()
                         << "\n  wait $!\n  exit $?\nfi\nexec " << COHORT_BINARY << " \"$@\"\n";
  fs::permissions(wrapper, fs::perms::owner_all);
  ASSERT_EQ(sh(std::string(COHORT_BINARY) + " slurm " + m2.string() + " --failed --db " + db2.string() + " --array 2 --cpus 1 --cohort " +
               wrapper.string() + " > " + (dir / "slurm2.txt").string() + " 2>&1"),
            0)
      << slurp(dir / "slurm2.txt");
  const fs::path sdir = dir / "exp2/out/slurm";
  const std::string script = (sdir / "cohort-rerun-array.sh").string();
  const fs::path task_db = db2.string() + ".rerun-0-of-2";
  ASSERT_EQ(sh("sbatch --parsable --array=0 " + script + " > /dev/null"), 0);
  // wait for a running trial in the task's database, then kill its cohort
  bool running = false;
  for (int i = 0; i < 6000 && !running; ++i) {
    running = fs::exists(pid_file) && count(task_db, "SELECT COUNT(*) FROM trial_run WHERE status = 'running'") > 0;
    if (!running) std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  ASSERT_TRUE(running) << "the rerun task did not start a trial: " << out_of("squeue 2>&1");
  std::ofstream(killed) << "";
  std::string pid = slurp(pid_file);
  while (!pid.empty() && (pid.back() == '\n' || pid.back() == ' ')) pid.pop_back();
  ASSERT_EQ(sh("kill -9 " + pid + " 2> /dev/null"), 0) << "the task's cohort had already finished";
  ASSERT_TRUE(slurm.wait_empty(180));
  // no half result: the interrupted trial has no rows beyond its 'running' mark
  EXPECT_LT(count(task_db, "SELECT COUNT(*) FROM trial_run WHERE status = 'done'"), 2);
  EXPECT_EQ(count(task_db, "SELECT (SELECT COUNT(*) FROM series WHERE trial_run_id IN (SELECT id FROM trial_run WHERE status = 'running')) + "
                           "(SELECT COUNT(*) FROM stage_result WHERE trial_run_id IN (SELECT id FROM trial_run WHERE status = 'running')) + "
                           "(SELECT COUNT(*) FROM quality WHERE trial_run_id IN (SELECT id FROM trial_run WHERE status = 'running'))"),
            0);
  // resubmitted (task 0 again, task 1 for the first time), then the merge job
  ASSERT_EQ(sh("sbatch --parsable --array=0-1 " + script + " > /dev/null"), 0);
  ASSERT_TRUE(slurm.wait_empty(180)) << out_of("squeue 2>&1");
  ASSERT_EQ(sh("sbatch --parsable --wait " + (sdir / "cohort-rerun-merge.sh").string() + " > " + (dir / "merge2.txt").string() + " 2>&1"), 0)
      << slurp(dir / "merge2.txt");
  EXPECT_EQ(count(task_db, "SELECT COUNT(*) FROM trial_run WHERE status <> 'done'"), 0);
  EXPECT_EQ(count(db2, "SELECT COUNT(*) FROM trial_run WHERE status <> 'done'"), 0);
  EXPECT_EQ(rows(db2), want);
}

}  // namespace
}  // namespace cohort
