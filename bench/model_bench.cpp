// Model core benchmarks (issue 2): forward kinematics with every marker, marker Jacobians, RNEA,
// CRBA and ABA on gait2354 and gait10dof18musc, one call per iteration, one thread.
//
// Each model is read once (a shared fixture, as Pinocchio's benchmarks do); each benchmark cycles
// through a fixed set of random states inside the coordinate ranges, so the timings do not depend
// on one lucky configuration and are the same from run to run. Names are "<algorithm>/<model>";
// bench/update_benchmarks.sh turns the results into the table of BENCHMARKS.md.
#include <benchmark/benchmark.h>

#include <memory>
#include <random>
#include <string>
#include <vector>

#include "model/dynamics.hpp"
#include "model/osim_reader.hpp"

namespace cohort {
namespace {

constexpr int kStates = 16;  // states cycled through by every benchmark

struct State {
  Eigen::VectorXd q, qd, qdd, tau;
};

/// One model, its workspace and fixed random states (q within the coordinate ranges).
struct ModelFixture {
  std::string label;
  Model model;
  std::unique_ptr<Workspace> ws;
  std::vector<State> states;

  ModelFixture(std::string label_, const std::string& path)
      : label(std::move(label_)), model(read_osim(path)) {
    ws = std::make_unique<Workspace>(model);
    std::mt19937 rng(20240602);
    std::uniform_real_distribution<double> u(-1, 1);
    for (int s = 0; s < kStates; ++s) {
      State st{model.default_q(), Eigen::VectorXd(model.nq()), Eigen::VectorXd(model.nq()),
               Eigen::VectorXd(model.nq())};
      for (int i = 0; i < model.nq(); ++i) {
        const Coordinate& c = model.coordinates[i];
        // inside the range, at most ±1 rad / ±0.2 m around the default (as the tests do)
        const double span = c.motion == MotionType::Translational ? 0.2 : 1.0;
        double lo = std::max(c.range_min, c.default_value - span);
        double hi = std::min(c.range_max, c.default_value + span);
        if (lo > hi) std::swap(lo, hi);
        st.q[i] = lo + (hi - lo) * 0.5 * (u(rng) + 1);
        st.qd[i] = 2 * u(rng);
        st.qdd[i] = 5 * u(rng);
      }
      // torques that give those accelerations, for ABA
      st.tau = rnea(model, *ws, st.q, st.qd, st.qdd);
      states.push_back(std::move(st));
    }
  }
};

/// The shared fixtures, read once on first use.
const std::vector<std::unique_ptr<ModelFixture>>& fixtures() {
  static const std::vector<std::unique_ptr<ModelFixture>> all = [] {
    const std::string dir = COHORT_SHARED_DIR "/reference/opensim/";
    std::vector<std::unique_ptr<ModelFixture>> v;
    v.push_back(std::make_unique<ModelFixture>(
        "gait2354", dir + "gait2354_core_tests/ik/subject01_simbody.osim"));
    v.push_back(std::make_unique<ModelFixture>(
        "gait10dof18musc", dir + "gait10dof18musc_walk/subject01.osim"));
    return v;
  }();
  return all;
}

void forward_kinematics_markers(benchmark::State& bs, ModelFixture* fx) {
  Workspace& ws = *fx->ws;
  int s = 0;
  for (auto _ : bs) {
    forward_kinematics(fx->model, ws, fx->states[s].q);
    compute_markers(fx->model, ws);
    benchmark::DoNotOptimize(ws.p_G_markers.data());
    benchmark::ClobberMemory();
    s = (s + 1) % kStates;
  }
}

void marker_jacobians_all(benchmark::State& bs, ModelFixture* fx) {
  Workspace& ws = *fx->ws;
  int s = 0;
  for (auto _ : bs) {
    const Eigen::VectorXd& q = fx->states[s].q;
    forward_kinematics(fx->model, ws, q);
    compute_ground_subspaces(fx->model, ws, q);
    compute_markers(fx->model, ws);
    marker_jacobians(fx->model, ws);
    benchmark::DoNotOptimize(ws.J_markers.data());
    benchmark::ClobberMemory();
    s = (s + 1) % kStates;
  }
}

void rnea_bench(benchmark::State& bs, ModelFixture* fx) {
  Workspace& ws = *fx->ws;
  int s = 0;
  for (auto _ : bs) {
    const State& st = fx->states[s];
    benchmark::DoNotOptimize(rnea(fx->model, ws, st.q, st.qd, st.qdd).data());
    benchmark::ClobberMemory();
    s = (s + 1) % kStates;
  }
}

void crba_bench(benchmark::State& bs, ModelFixture* fx) {
  Workspace& ws = *fx->ws;
  int s = 0;
  for (auto _ : bs) {
    benchmark::DoNotOptimize(crba(fx->model, ws, fx->states[s].q).data());
    benchmark::ClobberMemory();
    s = (s + 1) % kStates;
  }
}

void aba_bench(benchmark::State& bs, ModelFixture* fx) {
  Workspace& ws = *fx->ws;
  int s = 0;
  for (auto _ : bs) {
    const State& st = fx->states[s];
    benchmark::DoNotOptimize(aba(fx->model, ws, st.q, st.qd, st.tau).data());
    benchmark::ClobberMemory();
    s = (s + 1) % kStates;
  }
}

void register_all() {
  struct Algorithm {
    const char* name;
    void (*fn)(benchmark::State&, ModelFixture*);
  };
  const Algorithm algorithms[] = {{"forward_kinematics_markers", forward_kinematics_markers},
                                  {"marker_jacobians", marker_jacobians_all},
                                  {"rnea", rnea_bench},
                                  {"crba", crba_bench},
                                  {"aba", aba_bench}};
  for (const Algorithm& a : algorithms)
    for (const auto& fx : fixtures())
      benchmark::RegisterBenchmark((std::string(a.name) + "/" + fx->label).c_str(), a.fn, fx.get())
          ->Unit(benchmark::kMicrosecond);
}

}  // namespace
}  // namespace cohort

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  cohort::register_all();
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
