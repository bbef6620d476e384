// C3D reading speed (issue 10; target >= 200 MB/s). One file as labs record a long trial:
// 10 minutes, 100 markers at 100 Hz, 16 analog channels at 2 kHz (60 000 frames), written by the
// test writer (tests/pipeline/c3d_writer.hpp) in integer and float format (Intel):
//   c3d_parse/<format>   parse_c3d on the bytes in memory (header, parameters, every frame decoded
//                        into points, residuals and scaled analog samples)
//   c3d_read/<format>    read_c3d from the file (the file read included)
// The rate is the file's size over the time (bytes_per_second).
#include <benchmark/benchmark.h>

#include <filesystem>
#include <fstream>
#include <random>

#include "pipeline/c3d.hpp"
#include "tests/pipeline/c3d_writer.hpp"

namespace cohort {
namespace {

namespace fs = std::filesystem;

const std::string& trial_bytes(bool float_data) {
  static std::string bytes[2];
  std::string& b = bytes[float_data ? 1 : 0];
  if (!b.empty()) return b;
  test::C3dWriteSpec s;
  s.float_data = float_data;
  s.point_scale = 0.1;
  s.point_rate = 100;
  const int frames = 60000, markers = 100, channels = 16;
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> u(-1, 1);
  for (int k = 0; k < markers; ++k) s.point_labels.push_back("M" + std::to_string(k));
  s.points.resize(frames, 3 * markers);
  for (int f = 0; f < frames; ++f)
    for (int c = 0; c < 3 * markers; ++c) s.points(f, c) = 1000 * std::sin(0.001 * f + c) + u(rng);
  s.samples_per_frame = 20;  // 2 kHz
  for (int c = 0; c < channels; ++c) s.analog_labels.push_back("EMG" + std::to_string(c + 1));
  s.analog_scale.assign(channels, 0.001);
  s.analog.resize(frames * 20, channels);
  for (Eigen::Index r = 0; r < s.analog.rows(); ++r)
    for (int c = 0; c < channels; ++c) s.analog(r, c) = 10 * u(rng);
  b = test::c3d_bytes(s);
  return b;
}

std::string trial_file(bool float_data) {
  const fs::path p = fs::temp_directory_path() / (float_data ? "cohort_c3d_bench_float.c3d" : "cohort_c3d_bench_int.c3d");
  if (!fs::exists(p) || fs::file_size(p) != trial_bytes(float_data).size()) {
    std::ofstream f(p, std::ios::binary);
    const std::string& b = trial_bytes(float_data);
    f.write(b.data(), static_cast<std::streamsize>(b.size()));
  }
  return p.string();
}

void BM_Parse(benchmark::State& st) {
  const bool fl = st.range(0) != 0;
  const std::string& b = trial_bytes(fl);
  for (auto _ : st) {
    const C3dFile f = parse_c3d(b, "bench.c3d");
    benchmark::DoNotOptimize(f.points.data());
  }
  st.SetBytesProcessed(static_cast<int64_t>(st.iterations()) * static_cast<int64_t>(b.size()));
  st.SetLabel(fl ? "float" : "integer");
}

void BM_Read(benchmark::State& st) {
  const bool fl = st.range(0) != 0;
  const std::string path = trial_file(fl);
  const auto size = static_cast<int64_t>(fs::file_size(path));
  for (auto _ : st) {
    const C3dFile f = read_c3d(path);
    benchmark::DoNotOptimize(f.analog.data());
  }
  st.SetBytesProcessed(static_cast<int64_t>(st.iterations()) * size);
  st.SetLabel(fl ? "float" : "integer");
}

BENCHMARK(BM_Parse)->Name("c3d_parse")->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_Read)->Name("c3d_read")->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace
}  // namespace cohort

BENCHMARK_MAIN();
