// Issues 3 and 4 benchmark (a plain timing program): inverse kinematics, inverse dynamics and
// static optimization per frame inside the tools, and whole-process `cohort run-tool` wall
// time on OpenSim's setup files. Prints a Markdown section for BENCHMARKS.md.
//   tools_bench COHORT_BINARY [REPEATS]
#include <sys/wait.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "model/error.hpp"
#include "pipeline/run_tool.hpp"

namespace fs = std::filesystem;
using namespace cohort;

namespace {

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

struct Case {
  const char* label;
  std::string setup, model;
  const char* unit;  // what "per" means
  double opensim_inside_ms;   // OpenSim 4.6 here, per frame (issue 3), <0 unknown
  double opensim_process_s;   // OpenSim 4.6 whole process, <0 unknown
};

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: tools_bench COHORT_BINARY [REPEATS]\n");
    return 2;
  }
  const std::string bin = argv[1];
  const int repeats = argc > 2 ? std::atoi(argv[2]) : 5;
  const fs::path R = fs::path(COHORT_SHARED_DIR) / "reference/opensim";
  const fs::path tmp = fs::temp_directory_path() / "cohort-tools-bench";
  fs::create_directories(tmp);
  // gait2354_walk IK needs the reference scaled model beside the setup: a patched copy
  {
    std::ifstream in(R / "gait2354_walk/subject01_Setup_IK.xml");
    std::string x((std::istreambuf_iterator<char>(in)), {});
    auto rep = [&](const std::string& tag, const std::string& v) {
      const auto a = x.find("<" + tag + ">"), b = x.find("</" + tag + ">");
      x.replace(a, b - a, "<" + tag + ">" + v);
    };
    rep("model_file", (R / "gait2354_walk/OutputReference/subject01_simbody.osim").string());
    rep("marker_file", (R / "gait2354_walk/subject01_walk1.trc").string());
    std::ofstream(tmp / "ik2354.xml") << x;
  }
  const std::vector<Case> cases{
      {"IK gait2354_core_tests (73 frames, 31 markers)", (R / "gait2354_core_tests/ik/subject01_Setup_InverseKinematics.xml").string(), "",
       "frame", 1.1, 0.19},
      {"IK gait2354_walk subject01_walk1 (73 frames)", (tmp / "ik2354.xml").string(), "", "frame", -1, -1},
      {"IK shoulder_abdbonepin (1901 frames, ScapulothoracicJoint)", (R / "shoulder_abdbonepin_ik/setup_ik_abdbonepin.xml").string(), "",
       "frame", -1, -1},
      {"ID gait10dof18musc_walk (151 frames, 6 Hz filter, 2 GRF)", (R / "gait10dof18musc_walk/ID/walk_Setup_ID.xml").string(),
       (R / "gait10dof18musc_walk/subject01.osim").string(), "frame", 7.0, 0.74},
      {"SO arm26_core_tests (61 frames, 6 muscles, wrapping)", (R / "arm26_core_tests/so/arm26_Setup_StaticOptimization.xml").string(),
       "", "frame", 6.4, 0.39},
      {"SO gait10dof18musc_core_tests so_spring (18 muscles, reserves, ankle spring)",
       (R / "gait10dof18musc_core_tests/so_spring/staticoptimization_spring_Setup.xml").string(), "", "frame", 29.0, 2.44},
  };
  std::printf("| case | inside the tool (per %s) | whole process `cohort run-tool` | OpenSim 4.6 here | speed-up (process) |\n",
              "frame");
  std::printf("|---|---|---|---|---|\n");
  for (const auto& c : cases) {
    std::vector<double> inside, process;
    int frames = 0;
    for (int r = 0; r < repeats; ++r) {
      RunToolOptions o;
      o.out_dir = (tmp / "out").string();
      o.model = c.model;
      const RunToolReport rep = run_tool(c.setup, o);
      // frames: rows of the first output
      std::ifstream f(rep.outputs.at(0));
      std::string line;
      int n = 0;
      bool data = false;
      while (std::getline(f, line)) {
        if (data) ++n;
        if (line == "endheader") data = true;
      }
      frames = n - 1;
      inside.push_back(rep.seconds / std::max(frames, 1));
      const std::string cmd = bin + " run-tool " + c.setup + " --out " + (tmp / "out").string() +
                              (c.model.empty() ? "" : " --model " + c.model) + " > /dev/null 2>&1";
      const auto t0 = std::chrono::steady_clock::now();
      if (std::system(cmd.c_str()) != 0) std::fprintf(stderr, "failed: %s\n", cmd.c_str());
      process.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    }
    const double in_ms = 1e3 * median(inside), proc_s = median(process);
    std::string os = "–", sp = "–";
    if (c.opensim_inside_ms > 0) {
      char b[128];
      std::snprintf(b, sizeof b, "%.2f ms/frame, %.2f s whole", c.opensim_inside_ms, c.opensim_process_s);
      os = b;
      std::snprintf(b, sizeof b, "%.1f×", c.opensim_process_s / proc_s);
      sp = b;
    }
    std::printf("| %s | %.3f ms (%.1f µs) | %.3f s | %s | %s |\n", c.label, in_ms, 1e3 * in_ms, proc_s, os.c_str(), sp.c_str());
  }
  return 0;
}
