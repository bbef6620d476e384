// EMG processing and validation benchmarks (issue 8), one thread:
//   emg_process/raw_2kHz        process_emg on raw EMG (Gaussian noise) at 2 kHz, 8 channels x 10 s:
//                               band-pass 20-450 Hz + rectification + 6 Hz envelope, zero phase.
//                               items = channel-seconds of EMG (items_per_second: channel-seconds
//                               processed per second of CPU)
//   emg_process/envelope_2kHz   the same size of already-processed envelopes, detected as such by
//                               the automatic rule (the 20 Hz high-pass energy test)
//   emg_metrics/<n>             compare_emg (r, rmse, xcorr over ±0.2 s, onset/offset) on n samples
//                               at 100 Hz
//   emg_validate/<mode>         validate_emg of one trial: 8 channels, a 2 kHz envelope, 118 SO frames
//                               (Moco's walk: 0.83-2.0 s at 100 Hz); delay fixed, or estimated over
//                               0-150 ms in 0.5 ms steps
#include <benchmark/benchmark.h>

#include <cmath>
#include <random>

#include "solvers/emg.hpp"

namespace cohort {
namespace {

Table noise_table(double rate_hz, double seconds, int channels, bool envelope) {
  const Eigen::Index n = static_cast<Eigen::Index>(std::llround(rate_hz * seconds));
  Table t;
  t.time.resize(n);
  for (Eigen::Index i = 0; i < n; ++i) t.time[i] = static_cast<double>(i) / rate_hz;
  t.data.resize(n, channels);
  std::mt19937_64 gen(3);
  std::normal_distribution<double> g;
  for (int c = 0; c < channels; ++c) {
    std::string label = "ch";
    label += std::to_string(c);
    t.labels.push_back(label);
    for (Eigen::Index i = 0; i < n; ++i) {
      const double s = t.time[i];
      t.data(i, c) = envelope ? 0.5 + 0.5 * std::sin(2 * M_PI * (1 + 0.1 * c) * s) : g(gen);
    }
  }
  return t;
}

void process(benchmark::State& st, bool envelope) {
  const Table t = noise_table(2000, 10, 8, envelope);
  for (auto _ : st) benchmark::DoNotOptimize(process_emg(t));
  st.SetItemsProcessed(st.iterations() * 8 * 10);  // channel-seconds
  st.counters["us_per_channel_s"] =
      benchmark::Counter(static_cast<double>(st.iterations()) * 80 * 1e-6, benchmark::Counter::kIsRate |
                                                                              benchmark::Counter::kInvert);
}
void process_raw(benchmark::State& st) { process(st, false); }
void process_env(benchmark::State& st) { process(st, true); }
BENCHMARK(process_raw)->Name("emg_process/raw_2kHz")->Unit(benchmark::kMillisecond);
BENCHMARK(process_env)->Name("emg_process/envelope_2kHz")->Unit(benchmark::kMillisecond);

void metrics(benchmark::State& st) {
  const Eigen::Index n = st.range(0);
  Eigen::VectorXd t(n), x(n), y(n);
  for (Eigen::Index i = 0; i < n; ++i) {
    t[i] = 0.01 * static_cast<double>(i);
    x[i] = 0.5 + 0.5 * std::sin(2 * M_PI * t[i]);
    y[i] = 0.5 + 0.5 * std::sin(2 * M_PI * (t[i] - 0.05));
  }
  for (auto _ : st) benchmark::DoNotOptimize(compare_emg(t, x, y));
}
BENCHMARK(metrics)->Name("emg_metrics")->Arg(118)->Arg(1000)->Unit(benchmark::kMicrosecond);

void validate(benchmark::State& st, EmgDelayMode mode) {
  Table env;
  const Eigen::Index ne = 2341;  // 0.83-2.0 s at 2 kHz
  env.time.resize(ne);
  for (Eigen::Index i = 0; i < ne; ++i) env.time[i] = 0.83 + static_cast<double>(i) / 2000;
  env.data.resize(ne, 8);
  Table act;
  act.time.resize(118);
  for (Eigen::Index i = 0; i < 118; ++i) act.time[i] = 0.83 + 0.01 * static_cast<double>(i);
  act.data.resize(118, 8);
  std::vector<EmgChannelMapping> mapping;
  for (int c = 0; c < 8; ++c) {
    std::string channel = "ch", muscle = "m";
    channel += std::to_string(c);
    muscle += std::to_string(c);
    env.labels.push_back(channel);
    act.labels.push_back(muscle);
    mapping.push_back({env.labels.back(), {act.labels.back()}});
    for (Eigen::Index i = 0; i < ne; ++i) env.data(i, c) = 0.5 + 0.5 * std::sin(2 * M_PI * (1 + 0.1 * c) * env.time[i]);
    for (Eigen::Index i = 0; i < 118; ++i)
      act.data(i, c) = 0.5 + 0.5 * std::sin(2 * M_PI * (1 + 0.1 * c) * (act.time[i] - 0.04));
  }
  const EmgNormaliser nz = emg_normaliser(env);
  EmgValidationOptions o;
  o.delay.mode = mode;
  for (auto _ : st) benchmark::DoNotOptimize(validate_emg(env, nz, act, mapping, o));
}
void validate_fixed(benchmark::State& st) { validate(st, EmgDelayMode::fixed); }
void validate_estimate(benchmark::State& st) { validate(st, EmgDelayMode::estimate); }
BENCHMARK(validate_fixed)->Name("emg_validate/fixed_delay")->Unit(benchmark::kMicrosecond);
BENCHMARK(validate_estimate)->Name("emg_validate/estimated_delay")->Unit(benchmark::kMicrosecond);

}  // namespace
}  // namespace cohort

BENCHMARK_MAIN();
