// Issue 7 benchmark (a plain timing program): the reference walking trial repeated with
// jittered markers, run by `cohort run` with 1 and 2 workers; wall time, speed-up, peak
// memory at 20 and 100 trials, and the share of time spent in the store. Prints Markdown.
//   batch_bench COHORT_BINARY [TRIALS]
#include <sys/resource.h>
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

struct Result {
  double wall = 0, store = 0;
  long rss_kb = 0;
};

Result run(const std::string& bin, const fs::path& manifest, int workers) {
  const fs::path log = manifest.parent_path() / "log.txt";
  const auto t0 = std::chrono::steady_clock::now();
  const pid_t pid = fork();
  if (pid == 0) {
    std::freopen(log.c_str(), "w", stdout);
    std::freopen("/dev/null", "w", stderr);
    const std::string w = std::to_string(workers);
    execl(bin.c_str(), bin.c_str(), "run", manifest.c_str(), "--workers", w.c_str(), static_cast<char*>(nullptr));
    _exit(127);
  }
  int status = 0;
  rusage ru{};
  wait4(pid, &status, 0, &ru);
  Result r;
  r.wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  r.rss_kb = ru.ru_maxrss;
  std::ifstream in(log);
  std::string text((std::istreambuf_iterator<char>(in)), {});
  const auto p = text.find(" s in the store");
  if (p != std::string::npos) {
    auto b = text.rfind('(', p);
    r.store = std::atof(text.c_str() + b + 1);
  }
  return r;
}

fs::path experiment(const fs::path& dir, int trials) {
  const fs::path R = fs::path(COHORT_SHARED_DIR) / "reference/opensim/gait10dof18musc_walk";
  fs::remove_all(dir);
  fs::create_directories(dir / "data");
  const MarkerTable base = read_trc((R / "subject01_walk.trc").string());
  std::mt19937 rng(7);
  std::normal_distribution<double> noise(0, 0.001);  // 1 mm
  std::ostringstream m;
  m << "[experiment]\nname = \"bench\"\nmodel = \"" << (R / "subject01.osim").string() << "\"\noutput = \"out\"\n";
  m << "[parameters.ik]\ntask_set = \"" << (R / "IK/walk_Setup_IK.xml").string() << "\"\n";
  m << "[[subject]]\nid = \"S01\"\nmass_kg = 72.6\n";
  for (int i = 0; i < trials; ++i) {
    MarkerTable t = base;
    for (Eigen::Index r = 0; r < t.xyz.rows(); ++r)
      for (Eigen::Index c = 0; c < t.xyz.cols(); ++c) t.xyz(r, c) += noise(rng);
    const std::string name = "walk" + std::to_string(i);
    write_trc(t, (dir / "data" / (name + ".trc")).string());
    m << "[[trial]]\nsubject = \"S01\"\nid = \"" << name << "\"\nmarkers = \"data/" << name << ".trc\"\nexternal_loads = \""
      << (R / "subject01_walk_grf.xml").string() << "\"\ntime = [0.5, 2.0]\n";
  }
  std::ofstream(dir / "manifest.toml") << m.str();
  return dir / "manifest.toml";
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: batch_bench COHORT_BINARY [TRIALS]\n");
    return 2;
  }
  const std::string bin = argv[1];
  const int trials = argc > 2 ? std::atoi(argv[2]) : 100;
  const fs::path tmp = fs::temp_directory_path() / "cohort-batch-bench";
  const fs::path m20 = experiment(tmp / "t20", 20);
  const fs::path m100 = experiment(tmp / "tN", trials);
  auto fresh = [&](const fs::path& m) { fs::remove_all(m.parent_path() / "out"); };
  fresh(m100);
  const Result w1 = run(bin, m100, 1);
  fresh(m100);
  const Result w2 = run(bin, m100, 2);
  fresh(m20);
  const Result s20 = run(bin, m20, 2);
  std::printf("| measure | value | target |\n|---|---|---|\n");
  std::printf("| %d trials, 1 worker | %.2f s (%.1f ms per trial) | – |\n", trials, w1.wall, 1e3 * w1.wall / trials);
  std::printf("| %d trials, 2 workers | %.2f s (%.1f ms per trial) | – |\n", trials, w2.wall, 1e3 * w2.wall / trials);
  std::printf("| speed-up 1 → 2 workers | %.2f× | ≥ 1.8× |\n", w1.wall / w2.wall);
  std::printf("| peak memory, 20 trials / %d trials (2 workers) | %.1f MB / %.1f MB (%+.0f%%) | within 20%% |\n", trials,
              s20.rss_kb / 1024.0, w2.rss_kb / 1024.0, 100.0 * (w2.rss_kb - s20.rss_kb) / s20.rss_kb);
  std::printf("| time in the store (%d trials, 1 worker) | %.3f s = %.1f%% of the run | ≤ 5%% |\n", trials, w1.store,
              100 * w1.store / w1.wall);
  return 0;
}
