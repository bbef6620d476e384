// Process start-up benchmark (issues 3 and 5; a plain timing program): where the whole-process
// time of `cohort run-tool` goes before and around the tool itself.
//   - exec of /bin/true (the kernel's fork + exec, the floor of any process);
//   - `cohort --version` (dynamic loading, relocation and static initialisers of the program
//     and its shared libraries, nothing else);
//   - read_osim on OpenSim's gait2354 and gait10dof18musc models: the first read in a fresh
//     process (what run-tool pays: cold heap, first use of the parser) and in-process repeats;
//   - whole-process `cohort run-tool` on the three setups of BENCHMARKS.md (IK gait2354 core
//     test, ID gait10dof18musc walk, ScaleTool gait2354), the median of REPEATS runs.
// Each figure is the median of its runs (fork + execv + waitpid timed with steady_clock).
//   startup_bench COHORT_BINARY [REPEATS]
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <utility>
#include <vector>

#include "model/osim_reader.hpp"

namespace fs = std::filesystem;

namespace {

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

// one run of argv (output to /dev/null), wall seconds; a failed run aborts the benchmark
double spawn_seconds(const std::vector<std::string>& args) {
  std::vector<char*> argv;
  for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  std::fflush(stdout);  // else the child's copy of the buffer is written twice
  std::fflush(stderr);
  const auto t0 = std::chrono::steady_clock::now();
  const pid_t pid = fork();
  if (pid == 0) {
    if (std::freopen("/dev/null", "w", stdout) == nullptr || std::freopen("/dev/null", "w", stderr) == nullptr) _exit(127);
    execv(argv[0], argv.data());
    _exit(127);
  }
  int status = 0;
  waitpid(pid, &status, 0);
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (!WIFEXITED(status) || WEXITSTATUS(status) != 0) {
    std::string cmd;
    for (const auto& a : args) cmd += a + " ";
    std::fprintf(stderr, "failed (status %d): %s\n", status, cmd.c_str());
    std::exit(1);
  }
  return s;
}

double process_median(const std::vector<std::string>& args, int repeats) {
  spawn_seconds(args);  // warm the page cache
  std::vector<double> t;
  for (int r = 0; r < repeats; ++r) t.push_back(spawn_seconds(args));
  return median(t);
}

}  // namespace

double cpu_seconds() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

// the child of the first-read measurement: one read_osim, its wall and CPU time in ms on stdout
// (on a loaded machine the wall time mostly measures waiting for a core)
int read_once(const char* model) {
  const double c0 = cpu_seconds();
  const auto t0 = std::chrono::steady_clock::now();
  const cohort::Model m = cohort::read_osim(model);
  std::printf("%.6f %.6f\n", 1e3 * std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(),
              1e3 * (cpu_seconds() - c0));
  return m.bodies.empty() ? 1 : 0;
}

std::pair<double, double> first_read_ms(const std::string& self, const std::string& model, int repeats) {
  std::vector<double> wall, cpu;
  for (int r = 0; r < repeats; ++r) {
    FILE* p = popen(("'" + self + "' --read-once '" + model + "'").c_str(), "r");
    double w = 0, c = 0;
    if (!p || std::fscanf(p, "%lf %lf", &w, &c) != 2) {
      std::fprintf(stderr, "the first-read child failed for %s\n", model.c_str());
      std::exit(1);
    }
    pclose(p);
    wall.push_back(w);
    cpu.push_back(c);
  }
  return {median(wall), median(cpu)};
}

int main(int argc, char** argv) {
  if (argc == 3 && std::string(argv[1]) == "--read-once") return read_once(argv[2]);
  if (argc < 2) {
    std::fprintf(stderr, "usage: startup_bench COHORT_BINARY [REPEATS]\n");
    return 2;
  }
  const std::string bin = fs::absolute(argv[1]).string();
  const int repeats = argc > 2 ? std::max(1, std::atoi(argv[2])) : 21;
  const fs::path R = fs::path(COHORT_SHARED_DIR) / "reference/opensim";
  const fs::path out = fs::temp_directory_path() / "cohort-startup-bench";
  fs::create_directories(out);

  std::printf("| what | median wall |\n|---|---|\n");
  std::printf("| exec of /bin/true | %.2f ms |\n", 1e3 * process_median({"/bin/true"}, repeats));
  std::printf("| `cohort --version` (process start) | %.2f ms |\n", 1e3 * process_median({bin, "--version"}, repeats));

  // model reading: the first read in a fresh process, then repeats in this one
  const std::string self = fs::canonical("/proc/self/exe").string();
  for (const fs::path& model : {R / "gait2354_walk/gait2354_simbody.osim", R / "gait10dof18musc_walk/subject01.osim"}) {
    const auto [wall, cpu] = first_read_ms(self, model.string(), repeats);
    std::printf("| read_osim %s, first read in a fresh process | %.2f ms (CPU %.2f ms) |\n", model.filename().c_str(), wall, cpu);
  }
  for (const fs::path& model : {R / "gait2354_walk/gait2354_simbody.osim", R / "gait10dof18musc_walk/subject01.osim"}) {
    std::vector<double> t;
    for (int r = 0; r < std::max(repeats, 21); ++r) {
      const auto t0 = std::chrono::steady_clock::now();
      const cohort::Model m = cohort::read_osim(model.string());
      t.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
      if (m.bodies.empty()) return 1;
    }
    std::printf("| read_osim %s (%.0f kB), in-process repeats | %.2f ms |\n", model.filename().c_str(),
                fs::file_size(model) / 1024.0, 1e3 * median(t));
  }

  struct Case {
    const char* label;
    std::vector<std::string> extra;
  };
  const std::vector<Case> cases{
      {"IK gait2354_core_tests", {(R / "gait2354_core_tests/ik/subject01_Setup_InverseKinematics.xml").string()}},
      {"ID gait10dof18musc_walk",
       {(R / "gait10dof18musc_walk/ID/walk_Setup_ID.xml").string(), "--model", (R / "gait10dof18musc_walk/subject01.osim").string()}},
      {"ScaleTool gait2354_walk", {(R / "gait2354_walk/subject01_Setup_Scale.xml").string()}},
  };
  for (const auto& c : cases) {
    std::vector<std::string> args{bin, "run-tool", c.extra[0], "--out", out.string()};
    args.insert(args.end(), c.extra.begin() + 1, c.extra.end());
    std::printf("| `cohort run-tool` %s, whole process | %.2f ms |\n", c.label, 1e3 * process_median(args, repeats));
  }
  return 0;
}
