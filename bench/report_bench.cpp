// Issue 12 benchmark (a plain timing program): `cohort report` on a database of 1,000 trials.
// Four real trials (OpenSim's gait10dof walking trial with jittered markers, two speeds, stages
// ik, id, so) are run by `cohort run`; their rows (trial run, stages, flags, every series) are
// then copied under new subjects and trials until the database holds TRIALS trials, and
// `cohort report` is timed on it. Prints Markdown.
//   report_bench COHORT_BINARY [TRIALS]
#include <sqlite3.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>
#include <string>

#include "pipeline/trc.hpp"

namespace fs = std::filesystem;
using namespace cohort;

namespace {

int run(const std::vector<std::string>& args, const fs::path& log) {
  const pid_t pid = fork();
  if (pid == 0) {
    std::freopen(log.c_str(), "w", stdout);
    std::freopen(log.c_str(), "a", stderr);
    std::vector<char*> argv;
    for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    execv(argv[0], argv.data());
    _exit(127);
  }
  int status = 0;
  waitpid(pid, &status, 0);
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

fs::path experiment(const fs::path& dir) {
  const fs::path R = fs::path(COHORT_SHARED_DIR) / "reference/opensim/gait10dof18musc_walk";
  fs::remove_all(dir);
  fs::create_directories(dir / "data");
  const MarkerTable base = read_trc((R / "subject01_walk.trc").string());
  std::mt19937 rng(7);
  std::normal_distribution<double> noise(0, 0.001);  // 1 mm
  std::ostringstream m;
  m << "[experiment]\nname = \"report-bench\"\nmodel = \"" << (R / "subject01.osim").string()
    << "\"\noutput = \"out\"\nstages = [\"ik\", \"id\", \"so\"]\n";
  m << "[parameters.ik]\ntask_set = \"" << (R / "IK/walk_Setup_IK.xml").string() << "\"\n";
  m << "[parameters.so]\nforce_set = \"" << (R / "CMC/gait10dof_Reserve_Actuators.xml").string() << "\"\n";
  m << "[[subject]]\nid = \"S01\"\nmass_kg = 72.6\n";
  for (int i = 0; i < 4; ++i) {
    MarkerTable t = base;
    for (Eigen::Index r = 0; r < t.xyz.rows(); ++r)
      for (Eigen::Index c = 0; c < t.xyz.cols(); ++c) t.xyz(r, c) += noise(rng);
    const std::string name = "walk" + std::to_string(i);
    write_trc(t, (dir / "data" / (name + ".trc")).string());
    m << "[[trial]]\nsubject = \"S01\"\nid = \"" << name << "\"\nmarkers = \"data/" << name << ".trc\"\nexternal_loads = \""
      << (R / "subject01_walk_grf.xml").string() << "\"\ntime = [0.5, 2.0]\ncondition = { speed = \""
      << (i % 2 ? "fast" : "slow") << "\" }\n";
  }
  std::ofstream(dir / "manifest.toml") << m.str();
  return dir / "manifest.toml";
}

// copies the done trials' rows until the database holds `trials` trials
void replicate(const fs::path& db, int trials) {
  sqlite3* h = nullptr;
  sqlite3_open(db.c_str(), &h);
  std::ostringstream sql;
  sql << "BEGIN;";
  for (int i = 4; i < trials; ++i) {
    const std::string subj = "B" + std::to_string(i / 10), trial = "copy" + std::to_string(i);
    const std::string tmpl = "(SELECT id FROM trial_run WHERE status = 'done' AND inputs_sha256 <> 'copy' ORDER BY id LIMIT 1 OFFSET " +
                             std::to_string(i % 4) + ")";
    sql << "INSERT OR IGNORE INTO subject(name, mass_kg, height_m, model) VALUES('" << subj << "', 72.6, 1.8, '');"
        << "INSERT INTO trial(subject_id, name, inputs_sha256) SELECT id, '" << trial << "', 'copy' FROM subject WHERE name = '"
        << subj << "';"
        << "INSERT INTO trial_condition SELECT last_insert_rowid(), key, value FROM trial_condition WHERE trial_id = "
        << "(SELECT trial_id FROM trial_run WHERE id = " << tmpl << ");"
        << "INSERT INTO trial_run(trial_id, run_id, parameter_set_id, inputs_sha256, status, stage, error, wall_s, finished) "
        << "SELECT (SELECT MAX(id) FROM trial), run_id, parameter_set_id, 'copy', status, stage, error, wall_s, finished "
           "FROM trial_run WHERE id = "
        << tmpl << ";";
    for (const char* t : {"stage_result", "quality", "series"})
      sql << "CREATE TEMP TABLE IF NOT EXISTS c_" << t << " AS SELECT * FROM " << t << " WHERE 0;"
          << "DELETE FROM c_" << t << "; INSERT INTO c_" << t << " SELECT * FROM " << t << " WHERE trial_run_id = " << tmpl << ";"
          << "UPDATE c_" << t << " SET trial_run_id = (SELECT MAX(id) FROM trial_run);"
          << "INSERT INTO " << t << " SELECT * FROM c_" << t << ";";
  }
  sql << "COMMIT;";
  char* err = nullptr;
  if (sqlite3_exec(h, sql.str().c_str(), nullptr, nullptr, &err) != SQLITE_OK) {
    std::fprintf(stderr, "replicating the rows failed: %s\n", err ? err : "?");
    std::exit(1);
  }
  sqlite3_close(h);
}

double folder_mb(const fs::path& d) {
  std::uintmax_t n = 0;
  for (const auto& f : fs::recursive_directory_iterator(d))
    if (f.is_regular_file()) n += f.file_size();
  return n / 1048576.0;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: report_bench COHORT_BINARY [TRIALS]\n");
    return 2;
  }
  const std::string bin = argv[1];
  const int trials = argc > 2 ? std::atoi(argv[2]) : 1000;
  const fs::path tmp = fs::temp_directory_path() / "cohort-report-bench";
  const fs::path manifest = experiment(tmp);
  if (run({bin, "run", manifest.string(), "--workers", "2"}, tmp / "run.txt") != 0) {
    std::fprintf(stderr, "cohort run failed; see %s\n", (tmp / "run.txt").c_str());
    return 1;
  }
  const fs::path db = tmp / "out/results.db";
  replicate(db, trials);
  const fs::path out = tmp / "report";
  fs::remove_all(out);
  const auto t0 = std::chrono::steady_clock::now();
  const int rc = run({bin, "report", db.string(), "--out", out.string()}, tmp / "report.txt");
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (rc != 0) {
    std::fprintf(stderr, "cohort report failed; see %s\n", (tmp / "report.txt").c_str());
    return 1;
  }
  std::ifstream in(tmp / "report.txt");
  std::string line;
  std::getline(in, line);
  std::printf("| measure | value | target |\n|---|---|---|\n");
  std::printf("| `cohort report`, %d trials (1.5 s of gait each: ik, id, so series) | %.2f s | < 30 s |\n", trials, wall);
  std::printf("| report size | %.1f MB in %s | – |\n", folder_mb(out), out.c_str());
  std::printf("| database size | %.1f MB | – |\n", fs::file_size(db) / 1048576.0);
  std::printf("\n%s\n", line.c_str());
  return 0;
}
