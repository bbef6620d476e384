// Scaling + marker placement benchmark (issue 5): OpenSim's gait2354 ScaleTool setup
// (gait2354_walk/subject01_Setup_Scale.xml: generic model + marker set, five measurements over
// 61 static frames, manual scales, preserve mass distribution, marker placement on one averaged
// frame), whole process as `opensim-cmd run-tool` does it: read the model, marker set and static
// trial, scale, place the markers, write the scaled-only model, the scale set, the placed model
// and the static pose. Outputs go to a temporary folder. OpenSim 4.6 on this machine: 0.20 s.
// Also the parts: scale_model alone, place_markers alone (on the scaled model).
#include <benchmark/benchmark.h>

#include <filesystem>
#include <string>

#include "model/kinematics.hpp"
#include "model/osim_reader.hpp"
#include "model/scaling.hpp"
#include "model/workspace.hpp"
#include "pipeline/run_scale.hpp"
#include "solvers/marker_placement.hpp"

namespace cohort {
namespace {

namespace fs = std::filesystem;

std::string case_dir() { return std::string(COHORT_SHARED_DIR) + "/reference/opensim/gait2354_walk"; }

fs::path out_dir() {
  const fs::path p = fs::temp_directory_path() / "cohort_scale_bench";
  fs::create_directories(p);
  return p;
}

void BM_ScaleToolWholeProcess(benchmark::State& state) {
  const std::string setup = case_dir() + "/subject01_Setup_Scale.xml";
  if (!fs::exists(setup)) {
    state.SkipWithError(("missing " + setup).c_str());
    return;
  }
  RunToolOptions o;
  o.out_dir = out_dir().string();
  for (auto _ : state) {
    const SetupFile s(setup);
    RunToolReport r = run_scale_tool(s, o);
    benchmark::DoNotOptimize(r);
  }
}
BENCHMARK(BM_ScaleToolWholeProcess)->Unit(benchmark::kMillisecond);

// the two computations without any file: the outcome of one run gives their inputs
struct Fixture {
  ScaleToolOutcome outcome;
  Model generic;
  Fixture() {
    RunToolOptions o;
    o.out_dir = out_dir().string();
    outcome = scale_tool(SetupFile(case_dir() + "/subject01_Setup_Scale.xml"), o);
    generic = read_osim(case_dir() + "/gait2354_simbody.osim");
  }
};
Fixture& fixture() {
  static Fixture f;
  return f;
}

void BM_ScaleModel(benchmark::State& state) {
  Fixture& f = fixture();
  ScalingOptions so;
  so.preserve_mass_distribution = true;
  so.final_mass = 72.6;
  for (auto _ : state) {
    Model m = scale_model(f.generic, f.outcome.applied, so);
    benchmark::DoNotOptimize(m);
  }
}
BENCHMARK(BM_ScaleModel)->Unit(benchmark::kMillisecond);

void BM_StaticPoseAssembler(benchmark::State& state) {
  Fixture& f = fixture();
  const Model& m = f.outcome.scaled;
  // targets: the placed model's markers at OpenSim's pose are where the data were
  std::vector<IKMarkerTask> tasks;
  for (int k = 0; k < static_cast<int>(m.markers.size()); ++k) tasks.push_back({k, 1.0 / m.markers.size()});
  Workspace ws(f.outcome.placed);
  forward_kinematics(f.outcome.placed, ws, f.outcome.static_pose);
  compute_markers(f.outcome.placed, ws);
  Eigen::VectorXd targets(3 * m.markers.size());
  for (std::size_t k = 0; k < m.markers.size(); ++k) targets.segment<3>(3 * k) = ws.p_G_markers[k];
  MarkerPlacementOptions po;
  for (auto _ : state) {
    MarkerPlacementResult r = place_markers(m, tasks, {}, targets, targets, po);
    benchmark::DoNotOptimize(r);
  }
}
BENCHMARK(BM_StaticPoseAssembler)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace cohort

BENCHMARK_MAIN();
