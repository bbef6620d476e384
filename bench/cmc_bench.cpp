// Issue 6 benchmark (a plain timing program): computed muscle control on OpenSim's CMC setups —
// arm26 (Thelen), gait10dof18musc core (Millard, elastic tendons; 0.3 s of motion), the
// gait2354 walk tutorial (Thelen, 0.4 s) and the gait10dof18musc walk tutorial (Millard, 1.3 s)
// — the solve inside the tool and the whole process `cohort run-tool` (reading the model, the
// kinematics, filtering, CMC, writing the five files), by the default fast target (OpenSim's
// Ipopt and settings, warm started window to window, its iterations in process) and with
// `--exact-optimum` (each window's exact optimum; at most 3 repeats). The gait2354 walk is staged in a
// temporary folder as ../shared/reference/opensim46/README.md says. Prints a Markdown section
// for BENCHMARKS.md.
//   cmc_bench COHORT_BINARY [REPEATS]
#include <sys/resource.h>
#include <sys/wait.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include "pipeline/run_tool.hpp"

namespace fs = std::filesystem;
using namespace cohort;

namespace {

// user + system CPU time of the children that have ended so far (s)
double children_cpu_s() {
  rusage u{};
  getrusage(RUSAGE_CHILDREN, &u);
  return static_cast<double>(u.ru_utime.tv_sec + u.ru_stime.tv_sec) +
         1e-6 * static_cast<double>(u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

struct Case {
  const char* label;
  std::string setup;
  double opensim_process_s;  // OpenSim 4.6 here, whole process; < 0 unknown
  std::string model = "";    // --model (the setup's model_file is empty)
};

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: cmc_bench COHORT_BINARY [REPEATS]\n");
    return 2;
  }
  const std::string bin = argv[1];
  const int repeats = argc > 2 ? std::max(1, std::atoi(argv[2])) : 5;
  const fs::path ref = fs::path(COHORT_SHARED_DIR) / "reference/opensim";
  const fs::path R = ref / "arm26_core_tests/cmc";
  const fs::path G = ref / "gait10dof18musc_core_tests/cmc";
  const fs::path W = ref / "gait10dof18musc_walk";
  const fs::path out = fs::temp_directory_path() / "cohort-cmc-bench";
  fs::create_directories(out);
  // gait2354_walk staged: the setup names the RRA-adjusted model and kinematics beside it
  const fs::path src = ref / "gait2354_walk", stage = out / "gait2354_walk";
  fs::create_directories(stage / "ResultsRRA");
  for (const char* f : {"subject01_Setup_CMC.xml", "gait2354_CMC_Actuators.xml", "gait2354_CMC_Tasks.xml",
                        "gait2354_CMC_ControlConstraints.xml", "subject01_walk1_grf.xml", "subject01_walk1_grf.mot"})
    fs::copy_file(src / f, stage / f, fs::copy_options::overwrite_existing);
  fs::copy_file(src / "OutputReference/subject01_simbody_adjusted.osim", stage / "subject01_simbody_adjusted.osim",
                fs::copy_options::overwrite_existing);
  fs::copy_file(src / "OutputReference/ResultsRRA/subject01_walk1_RRA_Kinematics_q.sto",
                stage / "ResultsRRA/subject01_walk1_RRA_Kinematics_q.sto", fs::copy_options::overwrite_existing);
  const std::vector<Case> cases{
      {"CMC arm26_core_tests (0.4–0.65 s, 6 muscles, 2 reserves)", (R / "arm26_Setup_CMC.xml").string(), 3.6},
      {"CMC arm26_core_tests EMG-driven", (R / "arm26_Setup_ComputedMuscleControl_EMG.xml").string(), -1},
      {"CMC gait10dof18musc_core_tests (0.6–0.9 s, 18 Millard muscles, 10 reserves)",
       (G / "gait10dof18musc_Setup_CMC.xml").string(), 13.0},
      {"CMC gait2354_walk (0.8–1.2 s, 54 Thelen muscles, 23 residuals and reserves)", (stage / "subject01_Setup_CMC.xml").string(),
       35.0},
      {"CMC gait10dof18musc_walk (0.6–1.9 s, 18 Millard muscles, 10 reserves)", (W / "walk_Setup_CMC.xml").string(), 38.0,
       (W / "subject01.osim").string()},
  };
  std::printf("| case | CMC inside the tool | whole process `cohort run-tool` (wall; CPU) | OpenSim 4.6 here | speed-up (process wall) "
              "| `--exact-optimum` (process wall) | its speed-up |\n");
  std::printf("|---|---|---|---|---|---|---|\n");
  for (const auto& c : cases) {
    std::vector<double> inside, process, cpu, exact;
    auto cmd_for = [&](const char* flag) {
      return bin + " run-tool " + c.setup + (c.model.empty() ? "" : " --model " + c.model) + " --out " + out.string() +
             flag + " > /dev/null 2>&1";
    };
    for (int r = 0; r < repeats; ++r) {
      RunToolOptions o;
      o.out_dir = out.string();
      o.model = c.model;
      inside.push_back(run_tool(c.setup, o).seconds);
      const std::string cmd = cmd_for("");
      const double c0 = children_cpu_s();
      const auto t0 = std::chrono::steady_clock::now();
      if (std::system(cmd.c_str()) != 0) std::fprintf(stderr, "failed: %s\n", cmd.c_str());
      process.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
      cpu.push_back(children_cpu_s() - c0);
      if (r < 3) {
        const std::string cmd_exact = cmd_for(" --exact-optimum");
        const auto t1 = std::chrono::steady_clock::now();
        if (std::system(cmd_exact.c_str()) != 0) std::fprintf(stderr, "failed: %s\n", cmd_exact.c_str());
        exact.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - t1).count());
      }
    }
    const double in_s = median(inside), proc_s = median(process), exact_s = median(exact);
    char os[64] = "–", sp[64] = "–", spi[64] = "–";
    if (c.opensim_process_s > 0) {
      std::snprintf(os, sizeof os, "%.1f s", c.opensim_process_s);
      std::snprintf(sp, sizeof sp, "%.1f×", c.opensim_process_s / proc_s);
      std::snprintf(spi, sizeof spi, "%.1f×", c.opensim_process_s / exact_s);
    }
    std::printf("| %s | %.3f s | %.3f s; %.3f s | %s | %s | %.2f s | %s |\n", c.label, in_s, proc_s, median(cpu), os, sp,
                exact_s, spi);
  }
  return 0;
}
