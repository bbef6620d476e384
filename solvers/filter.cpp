// Filters and spline derivatives; see filter.hpp for what each function reproduces.
//
// The OpenSim steps follow opensim-core 4.x (OpenSim/Common/Signal.cpp, Storage.cpp,
// GCVSplineSet.cpp; OpenSim/Tools/InverseDynamicsTool.cpp, AnalyzeTool.cpp;
// OpenSim/Simulation/SimbodyEngine/SimbodyEngine.cpp; OpenSim/Analyses/StaticOptimization.cpp)
// operation by operation, including the order of floating-point operations where it decides
// the last bits (the resampling grid is a running sum, the padded times are 2*t0 - t[j]).
// The code is written from those equations; none was copied.
#include "solvers/filter.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cassert>
#include <cmath>
#include <stdexcept>
#include <utility>

namespace cohort {
namespace {

// SimTK::Eps: machine epsilon of double.
constexpr double kEps = std::numeric_limits<double>::epsilon();
// OpenSim uses SimTK_PI, a long double literal, so 2*pi*fc is formed in long double.
constexpr long double kPiLong = 3.141592653589793238462643383279502884197169399375105820974944592L;
constexpr double kPi = 3.141592653589793238462643383279502884;
// Storage::MAX_RESAMPLE_SIZE.
constexpr double kMaxResampleSize = 100000;

// One reflection pad by `pad` < x.size() points (the body of Signal::Pad).
Eigen::VectorXd pad_once(const Eigen::VectorXd& x, Eigen::Index pad) {
  const Eigen::Index n = x.size();
  assert(pad >= 0 && pad < n);
  Eigen::VectorXd s(n + 2 * pad);
  // prepend: point reflection about x[0]
  for (Eigen::Index i = 0; i < pad; ++i) s[i] = 2.0 * x[0] - x[pad - i];
  s.segment(pad, n) = x;
  // append: point reflection about x[n-1]
  for (Eigen::Index k = 0; k < pad; ++k) s[pad + n + k] = 2.0 * x[n - 1] - x[n - 2 - k];
  return s;
}

// Half order of OpenSim's GCVSpline for a degree (GCVSpline::setDegree clamps it to 1..4).
int half_order_of(int degree) { return std::clamp((degree + 1) / 2, 1, 4); }

std::vector<double> to_std(const Eigen::VectorXd& v) { return std::vector<double>(v.data(), v.data() + v.size()); }

// Storage::getMinTimeStep: +inf for fewer than two rows.
double min_time_step(const Eigen::VectorXd& t) {
  double dtmin = std::numeric_limits<double>::infinity();
  for (Eigen::Index i = 1; i < t.size(); ++i) dtmin = std::min(dtmin, t[i] - t[i - 1]);
  return dtmin;
}

// The rule Storage::lowpassIIR/lowpassFIR share: the smallest step, resampled to it when the
// average step is larger by more than machine epsilon. Fills report.dt/resampled; false (and
// report.message) on failure.
bool uniform_rows(Table& table, StorageFilterReport& report, const char* who) {
  const Eigen::Index size = table.rows();
  if (size < 1) {
    report.message = fmt::format("{}: the table has no rows", who);
    return false;
  }
  double dtmin = min_time_step(table.time);
  const double avg_dt = (table.time[size - 1] - table.time[0]) / static_cast<double>(size - 1);
  if (dtmin < kEps) {
    report.message = fmt::format("{}: storage cannot be resampled (smallest time step {})", who, dtmin);
    return false;
  }
  if (avg_dt - dtmin > kEps) {
    double used = dtmin;
    try {
      table = resample_table(table, dtmin, 5, &used);
    } catch (const std::invalid_argument& e) {
      report.message = fmt::format("{}: resampling failed: {}", who, e.what());
      return false;
    }
    if (used != dtmin)
      report.warnings.push_back(fmt::format(
          "Storage.resample: resampling at time step {} (but minimum time step is {})", used, dtmin));
    dtmin = used;
    report.resampled = true;
  }
  report.dt = dtmin;
  return true;
}

// OpenSim's Storage::append rule on reading: a row with the same time as the previous one
// replaces it. Returns the number of rows dropped.
Eigen::Index merge_repeated_times(Table& t) {
  const Eigen::Index n = t.rows();
  if (n < 2) return 0;
  Eigen::Index kept = 0;
  for (Eigen::Index i = 1; i < n; ++i) {
    if (t.time[i] == t.time[kept]) {
      t.data.row(kept) = t.data.row(i);
    } else {
      ++kept;
      if (kept != i) {
        t.time[kept] = t.time[i];
        t.data.row(kept) = t.data.row(i);
      }
    }
  }
  const Eigen::Index dropped = n - (kept + 1);
  if (dropped > 0) {
    t.time.conservativeResize(kept + 1);
    t.data.conservativeResize(kept + 1, Eigen::NoChange);
  }
  return dropped;
}

// Empty when time is finite and strictly increasing and every value finite, else what is not.
std::string check_values(const Table& t) {
  for (Eigen::Index i = 0; i < t.rows(); ++i) {
    if (!std::isfinite(t.time[i])) return fmt::format("time of row {} is not finite", i);
    if (i > 0 && !(t.time[i] > t.time[i - 1]))
      return fmt::format("times must increase: row {} has time {} after {}", i, t.time[i], t.time[i - 1]);
  }
  for (Eigen::Index j = 0; j < t.data.cols(); ++j)
    for (Eigen::Index i = 0; i < t.rows(); ++i)
      if (!std::isfinite(t.data(i, j)))
        return fmt::format("column '{}' has a value that is not finite at time {}",
                           j < t.cols() ? t.labels[j] : std::to_string(j), t.time[i]);
  return {};
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// Signal primitives

Eigen::VectorXd pad_signal(const Eigen::VectorXd& x, int n_pad) {
  if (n_pad <= 0) return x;
  const Eigen::Index n = x.size();
  if (n < 2)
    throw std::invalid_argument(fmt::format("pad_signal: need at least 2 samples to pad, got {}", n));
  if (n_pad < n) return pad_once(x, n_pad);
  // Signal::Pad for a pad at least as long as the signal: pad by size-1, again and again
  const Eigen::Index target = n + 2 * static_cast<Eigen::Index>(n_pad);
  Eigen::VectorXd s = x;
  Eigen::Index pad = n - 1;
  while (s.size() < target) {
    s = pad_once(s, pad);
    pad = (target - s.size()) / 2;
    if (pad >= s.size()) pad = s.size() - 1;
  }
  return s;
}

Eigen::VectorXd lowpass_iir(const Eigen::VectorXd& x, double dt, double cutoff_hz) {
  const Eigen::Index n = x.size();
  if (n < 4 || !(dt > 0) || !(cutoff_hz > 0)) return x;
  const double fs = 1 / dt;
  double fc = cutoff_hz;
  if (fc >= 0.5 * fs) fc = 0.49 * fs;

  // 3rd-order Butterworth by the bilinear transform, prewarped: w_a = tan(w_c T / 2)
  const double wc = static_cast<double>(2 * kPiLong * fc);
  const double wa = std::tan(wc * dt / 2.0);
  const double wa2 = wa * wa;
  const double wa3 = wa * wa * wa;
  const double denom = (wa + 1) * (wa * wa + wa + 1.0);
  const double a0 = wa3 / denom, a1 = 3 * wa3 / denom, a2 = 3 * wa3 / denom, a3 = wa3 / denom;
  const double b1 = (3 * wa3 + 2 * wa2 - 2 * wa - 3) / denom;
  const double b2 = (3 * wa3 - 2 * wa2 - 2 * wa + 3) / denom;
  const double b3 = (wa - 1) * (wa2 - wa + 1) / denom;

  // one pass: the first three samples are copied, the recursion starts at the fourth
  auto pass = [&](const Eigen::VectorXd& in) {
    Eigen::VectorXd out(n);
    for (Eigen::Index i = 0; i < 3; ++i) out[i] = in[i];
    for (Eigen::Index i = 3; i < n; ++i)
      out[i] = a0 * in[i] + a1 * in[i - 1] + a2 * in[i - 2] + a3 * in[i - 3] - b1 * out[i - 1] -
               b2 * out[i - 2] - b3 * out[i - 3];
    return out;
  };
  // forward, then backward on the reversed output
  const Eigen::VectorXd forward = pass(x);
  const Eigen::VectorXd backward = pass(forward.reverse().eval());
  return backward.reverse();
}

Eigen::VectorXd lowpass_fir(const Eigen::VectorXd& x, int order, double dt, double cutoff_hz) {
  const Eigen::Index n = x.size();
  if (order < 1 || 2 * static_cast<Eigen::Index>(order) > n || !(dt > 0)) return x;
  const int M = order;
  // the vector form of Signal::Pad refuses a pad longer than the signal; 2M <= n rules it out
  const Eigen::VectorXd s = pad_once(x, M);
  const double w = static_cast<double>(2.0L * kPiLong * cutoff_hz);
  // tap k of the Hamming-windowed sinc, in OpenSim's mixed double/long double arithmetic
  std::vector<double> coef(2 * M + 1);
  for (int k = -M; k <= M; ++k) {
    const double arg = static_cast<double>(k) * w * dt;
    const double sinc = (arg < 1.0e-8 && arg > -1.0e-8) ? 1.0 : std::sin(arg) / arg;
    const double h_arg = static_cast<double>(static_cast<double>(k) * kPiLong / static_cast<double>(M));
    const double hamming = 0.54 + 0.46 * std::cos(h_arg);
    coef[k + M] = static_cast<double>((sinc * dt * w / kPiLong) * hamming);
  }
  Eigen::VectorXd out(n);
  for (Eigen::Index i = 0; i < n; ++i) {
    double sum_coef = 0.0, acc = 0.0;
    for (int k = -M; k <= M; ++k) {
      acc = acc + coef[k + M] * s[M + i - k];
      sum_coef = sum_coef + coef[k + M];
    }
    out[i] = acc / sum_coef;  // unit gain at DC
  }
  return out;
}

// ---------------------------------------------------------------------------------------------
// Storage operations

Table pad_table(const Table& table, int n_pad) {
  table.check_shape();
  if (n_pad <= 0) return table;
  Table out = table;
  out.time = pad_signal(table.time, n_pad);
  out.data.resize(out.time.size(), table.data.cols());
  for (Eigen::Index j = 0; j < table.data.cols(); ++j) out.data.col(j) = pad_signal(table.data.col(j), n_pad);
  return out;
}

Table resample_table(const Table& table, double dt, int degree, double* dt_used) {
  table.check_shape();
  if (table.rows() <= 1) {
    if (dt_used) *dt_used = dt;
    return table;
  }
  if (!(dt > 0)) throw std::invalid_argument(fmt::format("resample_table: the step must be > 0, got {}", dt));
  const double t_first = table.time[0];
  const double t_last = table.time[table.rows() - 1];
  if ((t_last - t_first) / dt > kMaxResampleSize) dt = (t_last - t_first) / kMaxResampleSize;
  if (dt_used) *dt_used = dt;

  const std::vector<FunctionPtr> splines = gcv_spline_set(table.time, table.data, degree, 0.0);
  // GCVSplineSet::constructStorage(0, dt): x from the first knot by repeated addition
  std::vector<double> grid;
  grid.reserve(static_cast<std::size_t>(10 + (t_last - t_first) / dt));
  for (double t = t_first; t <= t_last; t += dt) grid.push_back(t);

  Table out = table;
  out.time = Eigen::Map<const Eigen::VectorXd>(grid.data(), static_cast<Eigen::Index>(grid.size()));
  out.data.resize(out.time.size(), table.data.cols());
  for (Eigen::Index j = 0; j < table.data.cols(); ++j)
    for (Eigen::Index i = 0; i < out.time.size(); ++i) out.data(i, j) = splines[j]->value(out.time[i]);
  return out;
}

StorageFilterReport lowpass_iir_table(Table& table, double cutoff_hz) {
  table.check_shape();
  StorageFilterReport report;
  Table work = table;
  if (!uniform_rows(work, report, "Storage.lowpassIIR")) {
    report.status = StorageFilterReport::Status::Failure;
    return report;
  }
  if (work.rows() < 4) {
    report.status = StorageFilterReport::Status::Failure;
    report.message = fmt::format("Storage.lowpassIIR: too few data points to filter ({} < 4)", work.rows());
    return report;
  }
  report.cutoff_hz = cutoff_hz;
  if (cutoff_hz >= 0.5 * (1 / report.dt)) {
    report.cutoff_hz = 0.49 * (1 / report.dt);
    report.warnings.push_back(fmt::format(
        "Cutoff frequency should be less than half sample frequency. Changing the cutoff frequency "
        "to 0.49*(Sample Frequency)...cutoff = {}", report.cutoff_hz));
  }
  for (Eigen::Index j = 0; j < work.data.cols(); ++j)
    work.data.col(j) = lowpass_iir(work.data.col(j), report.dt, cutoff_hz);
  table = std::move(work);
  return report;
}

StorageFilterReport lowpass_fir_table(Table& table, int order, double cutoff_hz) {
  table.check_shape();
  StorageFilterReport report;
  Table work = table;
  if (!uniform_rows(work, report, "Storage.lowpassFIR")) {
    report.status = StorageFilterReport::Status::Failure;
    return report;
  }
  if (order < 1 || work.rows() < 2 * static_cast<Eigen::Index>(order)) {
    report.status = StorageFilterReport::Status::Failure;
    report.message = fmt::format("Storage.lowpassFIR: too few data points to filter ({} rows, order {})",
                                 work.rows(), order);
    return report;
  }
  report.cutoff_hz = cutoff_hz;
  for (Eigen::Index j = 0; j < work.data.cols(); ++j)
    work.data.col(j) = lowpass_fir(work.data.col(j), order, report.dt, cutoff_hz);
  table = std::move(work);
  return report;
}

std::vector<FunctionPtr> gcv_spline_set(const Eigen::VectorXd& time, const Eigen::MatrixXd& data,
                                        int degree, double error_variance) {
  if (data.rows() != time.size())
    throw std::invalid_argument(fmt::format("gcv_spline_set: {} times but {} rows of data", time.size(), data.rows()));
  const int m = half_order_of(degree);
  const std::vector<double> x = to_std(time);
  std::vector<FunctionPtr> out;
  out.reserve(static_cast<std::size_t>(data.cols()));
  for (Eigen::Index j = 0; j < data.cols(); ++j)
    out.push_back(make_gcv_spline(m, x, to_std(data.col(j)), error_variance));
  return out;
}

Eigen::Index find_index(const Eigen::VectorXd& time, double t) {
  if (time.size() <= 0) return -1;
  Eigen::Index i = 0;
  for (; i < time.size(); ++i)
    if (t < time[i]) break;
  return std::max<Eigen::Index>(i - 1, 0);
}

// ---------------------------------------------------------------------------------------------
// Coordinates as OpenSim's tools prepare them

std::string CoordinateFilterOptions::validate() const {
  if (std::isnan(lowpass_cutoff_hz) || std::isinf(lowpass_cutoff_hz))
    return fmt::format("lowpass_cutoff_hz must be a finite number (negative: no filter), got {}", lowpass_cutoff_hz);
  if (lowpass_cutoff_hz == 0)
    return "lowpass_cutoff_hz = 0: OpenSim would run its filter with a zero cutoff, whose output is a "
           "quadratic extrapolation of the first three samples; use a negative value for no filtering";
  if (std::isnan(start_time) || std::isnan(end_time))
    return "start_time and end_time must not be NaN";
  if (start_time > end_time)
    return fmt::format("start_time ({}) is after end_time ({})", start_time, end_time);
  return {};
}

Table opensim_filtered_coordinates(const Table& coordinates, double lowpass_cutoff_hz,
                                   StorageFilterReport* report) {
  coordinates.check_shape();
  StorageFilterReport local;
  StorageFilterReport& rep = report ? *report : local;
  rep = StorageFilterReport{};
  Table merged = coordinates;
  if (const Eigen::Index dropped = merge_repeated_times(merged))
    rep.warnings.push_back(fmt::format("{} row(s) repeated the previous row's time; the later row was kept", dropped));
  if (!(lowpass_cutoff_hz > 0)) return merged;
  if (merged.rows() < 2) {
    rep.status = StorageFilterReport::Status::Failure;
    rep.message = fmt::format("too few rows to pad and filter ({})", merged.rows());
    return merged;
  }
  // InverseDynamicsTool / AnalyzeTool: pad(getSize()/2), then lowpassIIR(cutoff)
  Table padded = pad_table(merged, static_cast<int>(merged.rows() / 2));
  std::vector<std::string> warnings = std::move(rep.warnings);
  rep = lowpass_iir_table(padded, lowpass_cutoff_hz);
  warnings.insert(warnings.end(), rep.warnings.begin(), rep.warnings.end());
  rep.warnings = std::move(warnings);
  if (!rep.ok()) return merged;
  return padded;
}

SmoothedCoordinates prepare_coordinates(const Table& coordinates, const CoordinateFilterOptions& options) {
  SmoothedCoordinates out;
  auto fail = [&out](std::string why) {
    out.status = SmoothedCoordinates::Status::Failure;
    out.message = std::move(why);
    return out;
  };
  if (std::string why = options.validate(); !why.empty()) return fail("prepare_coordinates: " + why);
  coordinates.check_shape();
  out.labels = coordinates.labels;
  if (coordinates.rows() == 0) return fail("prepare_coordinates: the coordinates table has no rows");

  // the rows as OpenSim's Storage holds them after reading
  Table input = coordinates;
  if (const Eigen::Index dropped = merge_repeated_times(input))
    out.warnings.push_back(fmt::format("{} row(s) repeated the previous row's time; the later row was kept", dropped));
  if (std::string why = check_values(input); !why.empty())
    return fail(fmt::format("prepare_coordinates: {}{}", input.file.empty() ? "" : input.file + ": ", why));

  // pad + low-pass (InverseDynamicsTool::run / AnalyzeTool::loadStatesFromFile)
  StorageFilterReport rep;
  const Table storage = opensim_filtered_coordinates(input, options.lowpass_cutoff_hz, &rep);
  for (auto& w : rep.warnings)
    if (std::find(out.warnings.begin(), out.warnings.end(), w) == out.warnings.end()) out.warnings.push_back(w);
  if (!rep.ok()) return fail("prepare_coordinates: " + rep.message);
  if (options.lowpass_cutoff_hz > 0) {
    out.pad_rows = static_cast<int>(input.rows() / 2);
    out.resampled = rep.resampled;
    out.filter_dt = rep.dt;
    out.filter_cutoff_hz = rep.cutoff_hz;
  }
  out.fitted_rows = storage.rows();
  if (storage.rows() < 6)
    return fail(fmt::format("prepare_coordinates: {} rows, a quintic spline needs at least 6", storage.rows()));

  // GCVSplineSet(5, storage): interpolating quintic splines of every column
  std::vector<FunctionPtr> q_splines;
  try {
    q_splines = gcv_spline_set(storage.time, storage.data, 5, 0.0);
  } catch (const std::invalid_argument& e) {
    return fail(fmt::format("prepare_coordinates: spline fit failed: {}", e.what()));
  }

  // the rows in range: findIndex(start) .. findIndex(end) of the processed storage
  double start = options.start_time, end = options.end_time;
  if (options.clip_to_input) {
    start = std::max(start, input.time[0]);
    end = std::min(end, input.time[input.rows() - 1]);
    if (start > end) return fail("prepare_coordinates: the time range does not overlap the input's times");
  }
  std::vector<Eigen::Index> rows;  // storage rows evaluated (empty when at input times)
  std::vector<double> times;
  if (!options.evaluate_at_input_times) {
    const Eigen::Index i0 = find_index(storage.time, std::max(start, storage.time[0]));
    const Eigen::Index i1 = find_index(storage.time, std::min(end, storage.time[storage.rows() - 1]));
    for (Eigen::Index i = i0; i <= i1; ++i) {
      rows.push_back(i);
      times.push_back(storage.time[i]);
    }
  } else {
    for (Eigen::Index i = 0; i < input.rows(); ++i)
      if (input.time[i] >= start && input.time[i] <= end) times.push_back(input.time[i]);
  }
  if (times.empty())
    return fail(fmt::format("prepare_coordinates: no time in the range [{}, {}]", start, end));

  const Eigen::Index nt = static_cast<Eigen::Index>(times.size());
  const Eigen::Index nc = storage.data.cols();
  out.time = Eigen::Map<const Eigen::VectorXd>(times.data(), nt);
  out.q.resize(nt, nc);
  out.qd.resize(nt, nc);
  out.qdd.resize(nt, nc);

  if (options.scheme == DerivativeScheme::inverse_dynamics) {
    // InverseDynamicsSolver::solve: q, u, udot = the spline's value, 1st and 2nd derivative
    for (Eigen::Index j = 0; j < nc; ++j)
      for (Eigen::Index i = 0; i < nt; ++i) {
        const FunctionValue v = q_splines[j]->eval(times[i]);
        out.q(i, j) = v.f;
        out.qd(i, j) = v.df;
        out.qdd(i, j) = v.ddf;
      }
    return out;
  }

  // AnalyzeTool: u = d/dt of the q splines at every row (SimbodyEngine::formCompleteStorages),
  // then StaticOptimization fits the u samples again: udot = d/dt of that spline
  Eigen::MatrixXd u(storage.rows(), nc);
  for (Eigen::Index j = 0; j < nc; ++j)
    for (Eigen::Index i = 0; i < storage.rows(); ++i) u(i, j) = q_splines[j]->eval(storage.time[i]).df;
  std::vector<FunctionPtr> u_splines;
  try {
    u_splines = gcv_spline_set(storage.time, u, 5, 0.0);
  } catch (const std::invalid_argument& e) {
    return fail(fmt::format("prepare_coordinates: spline fit of the speeds failed: {}", e.what()));
  }
  for (Eigen::Index j = 0; j < nc; ++j)
    for (Eigen::Index i = 0; i < nt; ++i) {
      if (!rows.empty()) {
        out.q(i, j) = storage.data(rows[i], j);
        out.qd(i, j) = u(rows[i], j);
      } else {
        const FunctionValue v = q_splines[j]->eval(times[i]);
        out.q(i, j) = v.f;
        out.qd(i, j) = v.df;
      }
      out.qdd(i, j) = u_splines[j]->eval(times[i]).df;
    }
  return out;
}

// ---------------------------------------------------------------------------------------------
// Butterworth

std::string ButterworthOptions::validate() const {
  if (order < 1) return fmt::format("Butterworth: order must be >= 1, got {}", order);
  if (order > 32) return fmt::format("Butterworth: order {} is beyond what double precision designs well (<= 32)", order);
  if (!(sample_rate_hz > 0) || !std::isfinite(sample_rate_hz))
    return fmt::format("Butterworth: sample_rate_hz must be > 0, got {}", sample_rate_hz);
  const double nyquist = sample_rate_hz / 2;
  if (band == FilterBand::lowpass || band == FilterBand::highpass) {
    if (!(cutoff_hz > 0 && cutoff_hz < nyquist))
      return fmt::format("Butterworth: cutoff_hz must lie in (0, {}) (half the sample rate), got {}", nyquist, cutoff_hz);
  } else {
    if (!(low_hz > 0 && low_hz < high_hz && high_hz < nyquist))
      return fmt::format("Butterworth: the band edges must satisfy 0 < low_hz < high_hz < {} (half the sample "
                         "rate), got low_hz = {}, high_hz = {}", nyquist, low_hz, high_hz);
  }
  return {};
}

Butterworth::Butterworth(const ButterworthOptions& options) : options_(options) {
  if (std::string why = options.validate(); !why.empty()) throw std::invalid_argument(why);
  using cd = std::complex<double>;
  const int N = options.order;
  const double fs = options.sample_rate_hz;
  // prewarped analog frequencies for the bilinear map s = (z - 1) / (z + 1)
  auto warp = [fs](double f) { return std::tan(kPi * f / fs); };

  // analog prototype poles, left half plane; the real one (odd N) exactly -1
  std::vector<cd> proto;
  for (int k = 0; k < N; ++k) {
    if (2 * k + N + 1 == 2 * N)
      proto.emplace_back(-1.0, 0.0);
    else
      proto.push_back(std::polar(1.0, kPi * (2 * k + N + 1) / (2.0 * N)));
  }

  // analog poles of the band, then their digital images z = (1 + s) / (1 - s)
  std::vector<cd> poles;
  double w_ref = 0;  // digital reference frequency (rad/sample) for unit gain
  double w0_digital = 0;
  switch (options.band) {
    case FilterBand::lowpass: {
      const double W = warp(options.cutoff_hz);
      for (const cd& p : proto) poles.push_back(W * p);
      w_ref = 0;
      break;
    }
    case FilterBand::highpass: {
      const double W = warp(options.cutoff_hz);
      for (const cd& p : proto) poles.push_back(W / p);
      w_ref = kPi;
      break;
    }
    case FilterBand::bandpass:
    case FilterBand::bandstop: {
      const double W1 = warp(options.low_hz), W2 = warp(options.high_hz);
      const double W0 = std::sqrt(W1 * W2), BW = W2 - W1;
      w0_digital = 2 * std::atan(W0);
      for (const cd& p : proto) {
        // s^2 - c s + W0^2 = 0 with c = p*BW (band-pass) or BW/p (band-stop)
        const cd c = options.band == FilterBand::bandpass ? p * BW : BW / p;
        const cd root = std::sqrt(c * c - 4.0 * W0 * W0);
        poles.push_back((c + root) / 2.0);
        poles.push_back((c - root) / 2.0);
      }
      w_ref = options.band == FilterBand::bandpass ? w0_digital : 0;
      break;
    }
  }
  std::vector<cd> zpoles;
  for (const cd& s : poles) zpoles.push_back((1.0 + s) / (1.0 - s));

  // sections: one per conjugate pair, real poles two by two, a last real pole alone
  std::vector<cd> upper;
  std::vector<double> reals;
  for (const cd& z : zpoles) {
    if (std::abs(z.imag()) <= 1e-12 * std::max(1.0, std::abs(z)))
      reals.push_back(z.real());
    else if (z.imag() > 0)
      upper.push_back(z);
  }
  std::sort(reals.begin(), reals.end());
  // numerator of a second-order section: its two zeros
  Biquad zeros2;
  switch (options.band) {
    case FilterBand::lowpass: zeros2 = {1, 2, 1, 0, 0}; break;     // (1 + z^-1)^2
    case FilterBand::highpass: zeros2 = {1, -2, 1, 0, 0}; break;   // (1 - z^-1)^2
    case FilterBand::bandpass: zeros2 = {1, 0, -1, 0, 0}; break;   // (1 - z^-1)(1 + z^-1)
    case FilterBand::bandstop: zeros2 = {1, -2 * std::cos(w0_digital), 1, 0, 0}; break;
  }
  for (const cd& z : upper) {
    Biquad s = zeros2;
    s.a1 = -2 * z.real();
    s.a2 = std::norm(z);
    sections_.push_back(s);
  }
  std::size_t r = 0;
  for (; r + 1 < reals.size(); r += 2) {
    Biquad s = zeros2;
    s.a1 = -(reals[r] + reals[r + 1]);
    s.a2 = reals[r] * reals[r + 1];
    sections_.push_back(s);
  }
  if (r < reals.size()) {
    // first order (odd low-/high-pass): one zero at z = -1 or z = 1
    Biquad s;
    s.b0 = 1;
    s.b1 = options.band == FilterBand::highpass ? -1 : 1;
    s.b2 = 0;
    s.a1 = -reals[r];
    s.a2 = 0;
    sections_.push_back(s);
  }
  assert(2 * sections_.size() >= zpoles.size());

  // unit gain of every section at the reference frequency
  const cd z1 = std::polar(1.0, -w_ref);  // z^-1
  for (Biquad& s : sections_) {
    const cd num = s.b0 + s.b1 * z1 + s.b2 * z1 * z1;
    const cd den = 1.0 + s.a1 * z1 + s.a2 * z1 * z1;
    const double g = std::abs(den) / std::abs(num);
    s.b0 *= g;
    s.b1 *= g;
    s.b2 *= g;
  }
}

namespace {
Eigen::VectorXd poly_mul(const Eigen::VectorXd& p, const double* q, int nq) {
  Eigen::VectorXd out = Eigen::VectorXd::Zero(p.size() + nq - 1);
  for (Eigen::Index i = 0; i < p.size(); ++i)
    for (int k = 0; k < nq; ++k) out[i + k] += p[i] * q[k];
  return out;
}
}  // namespace

Eigen::VectorXd Butterworth::numerator() const {
  Eigen::VectorXd p = Eigen::VectorXd::Ones(1);
  for (const Biquad& s : sections_) {
    const bool first_order = s.a2 == 0 && s.b2 == 0;
    const double b[3] = {s.b0, s.b1, s.b2};
    p = poly_mul(p, b, first_order ? 2 : 3);
  }
  return p;
}

Eigen::VectorXd Butterworth::denominator() const {
  Eigen::VectorXd p = Eigen::VectorXd::Ones(1);
  for (const Biquad& s : sections_) {
    const bool first_order = s.a2 == 0 && s.b2 == 0;
    const double a[3] = {1, s.a1, s.a2};
    p = poly_mul(p, a, first_order ? 2 : 3);
  }
  return p;
}

std::complex<double> Butterworth::response(double f_hz) const {
  const std::complex<double> z1 = std::polar(1.0, -2 * kPi * f_hz / options_.sample_rate_hz);
  std::complex<double> h = 1.0;
  for (const Biquad& s : sections_)
    h *= (s.b0 + s.b1 * z1 + s.b2 * z1 * z1) / (1.0 + s.a1 * z1 + s.a2 * z1 * z1);
  return h;
}

double Butterworth::magnitude(double f_hz) const { return std::abs(response(f_hz)); }

namespace {
// One section in transposed direct form II over the whole signal, from state (z0, z1).
void run_section(const Biquad& s, Eigen::VectorXd& x, double z0, double z1) {
  for (Eigen::Index i = 0; i < x.size(); ++i) {
    const double in = x[i];
    const double y = s.b0 * in + z0;
    z0 = s.b1 * in - s.a1 * y + z1;
    z1 = s.b2 * in - s.a2 * y;
    x[i] = y;
  }
}

// Every section from its steady state for a constant input `level` (SciPy's sosfilt_zi * level).
void run_steady(const std::vector<Biquad>& sections, Eigen::VectorXd& x, double level) {
  for (const Biquad& s : sections) {
    const double dc = (s.b0 + s.b1 + s.b2) / (1 + s.a1 + s.a2);
    const double out = dc * level;
    const double z1 = s.b2 * level - s.a2 * out;
    const double z0 = s.b1 * level - s.a1 * out + z1;
    run_section(s, x, z0, z1);
    level = out;
  }
}
}  // namespace

Eigen::VectorXd Butterworth::filter(const Eigen::VectorXd& x) const {
  Eigen::VectorXd y = x;
  for (const Biquad& s : sections_) run_section(s, y, 0, 0);
  return y;
}

Eigen::VectorXd Butterworth::filtfilt(const Eigen::VectorXd& x, int pad) const {
  const Eigen::Index n = x.size();
  if (n == 0) return x;
  if (pad < 0) {
    int first_order = 0;
    for (const Biquad& s : sections_) first_order += (s.a2 == 0 && s.b2 == 0) ? 1 : 0;
    pad = 3 * (2 * static_cast<int>(sections_.size()) + 1 - first_order);
  }
  pad = static_cast<int>(std::min<Eigen::Index>(pad, n - 1));
  Eigen::VectorXd ext = pad_signal(x, pad);
  // forward from the steady state of the first sample, backward likewise
  run_steady(sections_, ext, ext[0]);
  ext.reverseInPlace();
  run_steady(sections_, ext, ext[0]);
  ext.reverseInPlace();
  return ext.segment(pad, n);
}

}  // namespace cohort
