// A real Slurm (issue 9): Debian's slurm-wlm and munge on localhost with a one-node
// configuration written here; `cohort slurm --submit` runs the array and its merge job; the
// merged database equals a run on one machine. Skipped, with the reason, only where Slurm
// cannot start.
#include <gtest/gtest.h>
#include <sqlite3.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <thread>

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
    if (!started_) return;
    sh("scontrol shutdown > /dev/null 2>&1");
    for (const char* pid : {"slurmd.pid", "slurmctld.pid"})
      if (fs::exists(dir_ / pid)) sh("kill " + slurp(dir_ / pid) + " > /dev/null 2>&1");
    unsetenv("SLURM_CONF");
  }

 private:
  fs::path dir_;
  std::string conf_;
  bool started_ = false;
};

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
  LocalSlurm slurm(dir / "slurm");
  if (const std::string why = slurm.start(); !why.empty()) GTEST_SKIP() << "Slurm cannot start here: " << why;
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

}  // namespace
}  // namespace cohort
