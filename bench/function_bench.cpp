// GCVSpline benchmarks: fitting Woltring's natural splines (interpolating and smoothed) and
// evaluating them (value and two derivatives), one call per iteration, one thread.
//
// The data are sampled at 1 kHz (as ground reaction forces and marker-derived coordinates are):
// a smooth signal plus a little noise, from a fixed seed, so the timings are the same from run to
// run. Names are "<what>/<half_order>/<points>"; fitting one interpolating quintic (half order 3)
// to 1000 points and one cubic (half order 2) to 1500 points are the figures the tools depend on
// (inverse dynamics splines every external-load column as a cubic, coordinates as quintics).
#include <benchmark/benchmark.h>

#include <cmath>
#include <random>
#include <vector>

#include "model/function.hpp"

namespace cohort {
namespace {

struct Samples {
  std::vector<double> x, y;
};

// n samples at 1 kHz of a smooth signal plus noise (`column` varies the signal).
Samples samples(int n, int column = 0) {
  std::mt19937 rng(20240611u + static_cast<unsigned>(column));
  std::normal_distribution<double> noise(0, 0.01);
  Samples s;
  s.x.resize(n);
  s.y.resize(n);
  for (int i = 0; i < n; ++i) {
    const double t = 1e-3 * i;
    s.x[i] = t;
    s.y[i] = std::sin(2 * M_PI * (0.8 + 0.1 * column) * t) + 0.3 * std::cos(2 * M_PI * 3.1 * t) +
             noise(rng);
  }
  return s;
}

// Fitting one spline: args half_order, points; error variance 0 (interpolating).
void BM_GcvFitInterpolating(benchmark::State& state) {
  const int m = static_cast<int>(state.range(0));
  const Samples s = samples(static_cast<int>(state.range(1)));
  for (auto _ : state) {
    FunctionPtr f = make_gcv_spline(m, s.x, s.y, 0.0);
    benchmark::DoNotOptimize(f);
  }
  state.SetItemsProcessed(state.iterations() * state.range(1));
}
BENCHMARK(BM_GcvFitInterpolating)
    ->ArgNames({"half_order", "points"})
    ->Args({1, 1000})
    ->Args({2, 1500})
    ->Args({3, 1000})
    ->Args({4, 1000})
    ->Args({8, 1000})
    ->Unit(benchmark::kMicrosecond);

// Fitting one smoothed spline: args half_order, points, mode (0: GCV, error_variance < 0;
// 1: prescribed error variance 1e-4, the noise variance of the samples).
void BM_GcvFitSmoothing(benchmark::State& state) {
  const int m = static_cast<int>(state.range(0));
  const Samples s = samples(static_cast<int>(state.range(1)));
  const double error_variance = state.range(2) == 0 ? -1.0 : 1e-4;
  for (auto _ : state) {
    FunctionPtr f = make_gcv_spline(m, s.x, s.y, error_variance);
    benchmark::DoNotOptimize(f);
  }
  state.SetItemsProcessed(state.iterations() * state.range(1));
}
BENCHMARK(BM_GcvFitSmoothing)
    ->ArgNames({"half_order", "points", "variance"})
    ->Args({2, 1500, 0})
    ->Args({2, 1500, 1})
    ->Args({3, 1000, 0})
    ->Unit(benchmark::kMicrosecond);

// A 10 s trial at 1 kHz with 30 columns, each splined (args half_order): what filtering a whole
// table through GCVSplines costs.
void BM_GcvFitTrial30Columns(benchmark::State& state) {
  const int m = static_cast<int>(state.range(0));
  std::vector<Samples> columns;
  for (int c = 0; c < 30; ++c) columns.push_back(samples(10001, c));
  for (auto _ : state) {
    for (const Samples& s : columns) {
      FunctionPtr f = make_gcv_spline(m, s.x, s.y, 0.0);
      benchmark::DoNotOptimize(f);
    }
  }
  state.SetItemsProcessed(state.iterations() * 30 * 10001);
}
BENCHMARK(BM_GcvFitTrial30Columns)
    ->ArgNames({"half_order"})
    ->Arg(2)
    ->Arg(3)
    ->Unit(benchmark::kMillisecond);

// One evaluation (value, first and second derivatives) at an argument cycled through 4096 random
// ones inside the knots: args half_order, points.
void BM_GcvEval(benchmark::State& state) {
  const int m = static_cast<int>(state.range(0));
  const Samples s = samples(static_cast<int>(state.range(1)));
  const FunctionPtr f = make_gcv_spline(m, s.x, s.y, 0.0);
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(s.x.front(), s.x.back());
  std::vector<double> t(4096);
  for (double& v : t) v = u(rng);
  std::size_t k = 0;
  for (auto _ : state) {
    const FunctionValue v = f->eval(t[k]);
    benchmark::DoNotOptimize(v);
    k = (k + 1) & 4095;
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_GcvEval)
    ->ArgNames({"half_order", "points"})
    ->Args({2, 1500})
    ->Args({3, 1000})
    ->Args({8, 1000});

// Evaluating at increasing arguments (what a tool does over a trial's time column).
void BM_GcvEvalSequential(benchmark::State& state) {
  const int m = static_cast<int>(state.range(0));
  const Samples s = samples(static_cast<int>(state.range(1)));
  const FunctionPtr f = make_gcv_spline(m, s.x, s.y, 0.0);
  const double t0 = s.x.front(), span = s.x.back() - s.x.front();
  std::size_t k = 0;
  for (auto _ : state) {
    const FunctionValue v = f->eval(t0 + span * static_cast<double>(k) / 4096.0);
    benchmark::DoNotOptimize(v);
    k = (k + 1) & 4095;
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_GcvEvalSequential)->ArgNames({"half_order", "points"})->Args({2, 1500})->Args({3, 1000});

}  // namespace
}  // namespace cohort

BENCHMARK_MAIN();
