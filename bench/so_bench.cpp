// Static optimization benchmarks (issue 4), one thread:
//   geometry/gait2354            every muscle's length and moment arms of gait2354 at one state
//   so_frame/<case>              one frame: building the problem (paths, muscles, inverse
//                                dynamics) and solving it to the optimum, cycling through the
//                                frames of the case
//   so_frame_opensim/<case>      the same, then moved to where OpenSim's Ipopt stops
//                                (opensim_convergence_criterion 1e-4, as the AnalyzeTool path)
//   so_tool/<case>               the whole run_static_optimization_tool (read, filter, solve,
//                                write) by the central path (SoSolve::CentralPath)
//   so_tool_opensim_ipopt/<case> the same with OpenSim's Ipopt problem and settings
//                                (SoSolve::OpenSimIpopt, its iterations in process), the work of
//                                `cohort run-tool` and the trial chain without process start
// Cases: arm26 (arm26_core_tests/so, 6 muscles), so_spring (gait10dof18musc, 18 muscles + 10
// reserves/residuals, external loads), gait2354 (54 muscles; the frame's right-hand side is made
// feasible as A·0.1 since the model has no residual actuators).
#include <benchmark/benchmark.h>

#include <filesystem>
#include <memory>
#include <random>

#include "model/geometry_path.hpp"
#include "model/kinematics.hpp"
#include "model/osim_reader.hpp"
#include "pipeline/run_so.hpp"
#include "solvers/static_optimization.hpp"

namespace cohort {
namespace {

namespace fs = std::filesystem;
const fs::path kRef = fs::path(COHORT_SHARED_DIR) / "reference/opensim";

struct Case {
  Model model;
  std::vector<Eigen::VectorXd> q, qd, qdd;
  Case(const fs::path& osim, const std::string& force_set = "") : model(read_osim(osim.string())) {
    if (!force_set.empty()) model = with_force_set(model, force_set, false);
    std::mt19937 rng(4);
    std::uniform_real_distribution<double> u(0.2, 0.8);
    for (int s = 0; s < 16; ++s) {
      Eigen::VectorXd qi = model.default_q();
      for (int i = 0; i < model.nq(); ++i) {
        const Coordinate& c = model.coordinates[i];
        if (c.locked) continue;
        const double lo = std::max(c.range_min, c.default_value - 0.5), hi = std::min(c.range_max, c.default_value + 0.5);
        qi[i] = lo + u(rng) * (hi - lo);
      }
      q.push_back(qi);
      qd.push_back(Eigen::VectorXd::Zero(model.nq()));
      qdd.push_back(Eigen::VectorXd::Zero(model.nq()));
    }
  }
};

void geometry(benchmark::State& st) {
  static Case c(kRef / "gait2354_walk/gait2354_simbody.osim");
  Workspace ws(c.model);
  Eigen::VectorXd r(c.model.nq());
  PathState path;
  int k = 0;
  for (auto _ : st) {
    const Eigen::VectorXd& q = c.q[k++ % 16];
    forward_kinematics(c.model, ws, q);
    compute_ground_subspaces(c.model, ws, q);
    for (const Force& f : c.model.forces) {
      if (f.category != Force::Category::Muscle) continue;
      compute_path(c.model, ws, q, f.path, path);
      path_length_gradient(c.model, ws, q, f.path, path, r);
      benchmark::DoNotOptimize(path.length);
    }
  }
}
BENCHMARK(geometry)->Name("geometry/gait2354")->Unit(benchmark::kMicrosecond);

void frame(benchmark::State& st, Case* c, bool make_feasible, double opensim_criterion = 0) {
  const StaticOptimizationModel so = make_static_optimization_model(c->model, true);
  StaticOptimizationOptions options;
  options.opensim_convergence_criterion = opensim_criterion;
  StaticOptimizationSolver solver(options);
  Workspace ws(c->model);
  StaticOptimizationFrame fr;
  Eigen::VectorXd x;
  int k = 0;
  double iterations = 0;
  for (auto _ : st) {
    const int i = k++ % 16;
    build_static_optimization_frame(so, ws, c->q[i], c->qd[i], c->qdd[i], nullptr, fr);
    if (make_feasible) fr.problem.b = fr.problem.A * Eigen::VectorXd::Constant(fr.problem.A.cols(), 0.1);
    const auto r = solver.solve(fr.problem, x);
    x = r.x;
    iterations += r.iterations;
    benchmark::DoNotOptimize(r.objective);
  }
  st.counters["iterations"] = iterations / std::max<double>(k, 1);
}
void so_frame_arm26(benchmark::State& st) {
  static Case c(kRef / "arm26_core_tests/so/arm26.osim");
  frame(st, &c, true);
}
void so_frame_spring(benchmark::State& st) {
  static Case c(kRef / "gait10dof18musc_core_tests/so_spring/subject01_adjusted_spring.osim");
  frame(st, &c, true);
}
void so_frame_gait2354(benchmark::State& st) {
  static Case c(kRef / "gait2354_walk/gait2354_simbody.osim");
  frame(st, &c, true);
}
BENCHMARK(so_frame_arm26)->Name("so_frame/arm26")->Unit(benchmark::kMicrosecond);
BENCHMARK(so_frame_spring)->Name("so_frame/so_spring")->Unit(benchmark::kMicrosecond);
BENCHMARK(so_frame_gait2354)->Name("so_frame/gait2354")->Unit(benchmark::kMicrosecond);
void so_frame_opensim_arm26(benchmark::State& st) {
  static Case c(kRef / "arm26_core_tests/so/arm26.osim");
  frame(st, &c, true, 1e-4);
}
void so_frame_opensim_spring(benchmark::State& st) {
  static Case c(kRef / "gait10dof18musc_core_tests/so_spring/subject01_adjusted_spring.osim");
  frame(st, &c, true, 1e-4);
}
void so_frame_opensim_gait2354(benchmark::State& st) {
  static Case c(kRef / "gait2354_walk/gait2354_simbody.osim");
  frame(st, &c, true, 1e-4);
}
BENCHMARK(so_frame_opensim_arm26)->Name("so_frame_opensim/arm26")->Unit(benchmark::kMicrosecond);
BENCHMARK(so_frame_opensim_spring)->Name("so_frame_opensim/so_spring")->Unit(benchmark::kMicrosecond);
BENCHMARK(so_frame_opensim_gait2354)->Name("so_frame_opensim/gait2354")->Unit(benchmark::kMicrosecond);

void tool(benchmark::State& st, const fs::path& setup, SoSolve how = SoSolve::CentralPath) {
  const fs::path out = fs::temp_directory_path() / "cohort_so_bench";
  fs::create_directories(out);
  RunToolOptions o;
  o.out_dir = out.string();
  StaticOptimizationRunSummary sum;
  for (auto _ : st) {
    const SetupFile s(setup.string());
    benchmark::DoNotOptimize(run_static_optimization_tool(s, o, nullptr, &sum, how));
  }
  st.counters["frames"] = sum.frames;
  st.counters["max_iter"] = sum.max_iterations;
  st.counters["us_per_frame"] = 1e6 * sum.solve_seconds / std::max(sum.frames, 1);
}
void so_tool_arm26(benchmark::State& st) { tool(st, kRef / "arm26_core_tests/so/arm26_Setup_StaticOptimization.xml"); }
void so_tool_spring(benchmark::State& st) {
  tool(st, kRef / "gait10dof18musc_core_tests/so_spring/staticoptimization_spring_Setup.xml");
}
BENCHMARK(so_tool_arm26)->Name("so_tool/arm26")->Unit(benchmark::kMillisecond);
BENCHMARK(so_tool_spring)->Name("so_tool/so_spring")->Unit(benchmark::kMillisecond);
void so_tool_opensim_arm26(benchmark::State& st) {
  tool(st, kRef / "arm26_core_tests/so/arm26_Setup_StaticOptimization.xml", SoSolve::OpenSimIpopt);
}
void so_tool_opensim_spring(benchmark::State& st) {
  tool(st, kRef / "gait10dof18musc_core_tests/so_spring/staticoptimization_spring_Setup.xml", SoSolve::OpenSimIpopt);
}
BENCHMARK(so_tool_opensim_arm26)->Name("so_tool_opensim_ipopt/arm26")->Unit(benchmark::kMillisecond);
BENCHMARK(so_tool_opensim_spring)->Name("so_tool_opensim_ipopt/so_spring")->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace cohort

BENCHMARK_MAIN();
