// Filters and spline derivatives (solvers/filter.hpp).
//
// Expected values come from definitions and analytic cases: OpenSim's padding rule applied by
// hand, Butterworth coefficients from the closed-form bilinear-transform formulas, magnitude
// 1/sqrt(2) at the -3 dB edges, exact derivatives of sin(2*pi*t). The reference tests check
// OpenSim's own time grid (InverseDynamicsTool and StaticOptimization outputs, whose rows are
// the padded and resampled rows) and that the filtered arm26 motion stays near the raw one.
#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <numbers>

#include "model/dynamics.hpp"
#include "model/osim_reader.hpp"
#include "model/workspace.hpp"
#include "pipeline/sto.hpp"
#include "solvers/filter.hpp"
#include "tests/test_support.hpp"

namespace cohort {
namespace {

constexpr double kPi = std::numbers::pi;

Eigen::VectorXd vec(std::initializer_list<double> v) {
  Eigen::VectorXd out(static_cast<Eigen::Index>(v.size()));
  Eigen::Index i = 0;
  for (double x : v) out[i++] = x;
  return out;
}

// A table with one column per function of t, sampled at `rate_hz` from t0 to t1 inclusive.
template <class... F>
Table sampled(double t0, double t1, double rate_hz, F... f) {
  Table t;
  const Eigen::Index n = static_cast<Eigen::Index>(std::llround((t1 - t0) * rate_hz)) + 1;
  t.time.resize(n);
  for (Eigen::Index i = 0; i < n; ++i) t.time[i] = t0 + static_cast<double>(i) / rate_hz;
  const std::vector<std::function<double(double)>> fs{f...};
  t.data.resize(n, static_cast<Eigen::Index>(fs.size()));
  for (std::size_t j = 0; j < fs.size(); ++j) {
    std::string label = "c";
    label += std::to_string(j);
    t.labels.push_back(label);
    for (Eigen::Index i = 0; i < n; ++i) t.data(i, static_cast<Eigen::Index>(j)) = fs[j](t.time[i]);
  }
  return t;
}

// ---------------------------------------------------------------------------------------------
// Signal::Pad

TEST(PadSignal, ReflectsAndNegatesAboutEachEndSample) {
  // y[i] = 2 x0 - x[pad - i] before, y = 2 x[n-1] - x[n-2-k] after (Signal::Pad)
  const Eigen::VectorXd x = vec({1, 2, 4, 7, 11});
  const Eigen::VectorXd y = pad_signal(x, 2);
  const Eigen::VectorXd expected = vec({2 - 4, 2 - 2, 1, 2, 4, 7, 11, 22 - 7, 22 - 4});
  ASSERT_EQ(y.size(), expected.size());
  for (Eigen::Index i = 0; i < y.size(); ++i) EXPECT_DOUBLE_EQ(y[i], expected[i]) << i;
  EXPECT_EQ(pad_signal(x, 0), x);
}

TEST(PadSignal, PadAsLongAsTheSignalRepeatsThePadding) {
  // Signal::Pad with pad >= size: pad by size-1 = 2 -> [-3 -1 0 1 3 5 6], then by 1 more
  const Eigen::VectorXd y = pad_signal(vec({0, 1, 3}), 3);
  const Eigen::VectorXd expected = vec({-5, -3, -1, 0, 1, 3, 5, 6, 7});
  ASSERT_EQ(y.size(), expected.size());
  for (Eigen::Index i = 0; i < y.size(); ++i) EXPECT_DOUBLE_EQ(y[i], expected[i]) << i;
  EXPECT_THROW(pad_signal(vec({1}), 1), std::invalid_argument);
}

TEST(PadTable, PadsTheTimeColumnTheSameWay) {
  Table t = sampled(0.0, 0.04, 100, [](double s) { return s * s; });
  const Table p = pad_table(t, 2);
  ASSERT_EQ(p.rows(), 9);
  EXPECT_DOUBLE_EQ(p.time[0], -0.02);
  EXPECT_DOUBLE_EQ(p.time[1], -0.01);
  EXPECT_DOUBLE_EQ(p.time[7], 0.05);
  EXPECT_DOUBLE_EQ(p.time[8], 0.06);
  // data: 2*x0 - x[2] = -0.0004 first, 2*x4 - x[2] = 0.0032 - 0.0004 last
  EXPECT_DOUBLE_EQ(p.data(0, 0), -0.0004);
  EXPECT_DOUBLE_EQ(p.data(8, 0), 2 * 0.0016 - 0.0004);
  EXPECT_EQ(p.labels, t.labels);
}

// ---------------------------------------------------------------------------------------------
// Signal::LowpassIIR and LowpassFIR

TEST(LowpassIir, IsTheThirdOrderButterworthOfTheBilinearFormulas) {
  // OpenSim's coefficients: w = tan(pi fc T); b = w^3/d [1 3 3 1], d = (w+1)(w^2+w+1)
  const double fs = 100, fc = 6, w = std::tan(kPi * fc / fs);
  const double d = (w + 1) * (w * w + w + 1);
  const Butterworth bw({.order = 3, .band = FilterBand::lowpass, .sample_rate_hz = fs, .cutoff_hz = fc});
  const Eigen::VectorXd b = bw.numerator(), a = bw.denominator();
  ASSERT_EQ(b.size(), 4);
  ASSERT_EQ(a.size(), 4);
  const double w3 = w * w * w, w2 = w * w;
  const double eb[4] = {w3 / d, 3 * w3 / d, 3 * w3 / d, w3 / d};
  const double ea[4] = {1, (3 * w3 + 2 * w2 - 2 * w - 3) / d, (3 * w3 - 2 * w2 - 2 * w + 3) / d,
                        (w - 1) * (w2 - w + 1) / d};
  for (int k = 0; k < 4; ++k) {
    EXPECT_NEAR(b[k], eb[k], 1e-14) << k;
    EXPECT_NEAR(a[k], ea[k], 1e-14) << k;
  }
}

TEST(LowpassIir, KeepsAConstantAndASlowSine) {
  // DC gain 1, and OpenSim's start (the first three samples copied) is exact for a constant
  const Eigen::VectorXd c = Eigen::VectorXd::Constant(200, 3.5);
  EXPECT_LT((lowpass_iir(c, 0.01, 6) - c).cwiseAbs().maxCoeff(), 1e-12);
  // 1 Hz at 100 Hz through 6 Hz twice: |H|^2 = 1 / (1 + (tan(pi/100)/tan(6 pi/100))^6) ~ 1 - 2e-5
  const int n = 1000;
  Eigen::VectorXd x(n);
  for (int i = 0; i < n; ++i) x[i] = std::sin(2 * kPi * i / 100.0);
  const Eigen::VectorXd y = lowpass_iir(x, 0.01, 6);
  // interior, away from the start-up transients: no amplitude change beyond 1%, no lag
  double worst = 0;
  for (int i = 200; i < n - 200; ++i) worst = std::max(worst, std::abs(y[i] - x[i]));
  EXPECT_LT(worst, 0.01);
}

TEST(LowpassIir, ShortSignalsAndBadArgumentsPassUnchanged) {
  const Eigen::VectorXd x = vec({1, 5, 2});
  EXPECT_EQ(lowpass_iir(x, 0.01, 6), x);
  const Eigen::VectorXd y = vec({1, 5, 2, 7, 3});
  EXPECT_EQ(lowpass_iir(y, 0.0, 6), y);
  EXPECT_EQ(lowpass_iir(y, 0.01, -1), y);
}

TEST(LowpassFir, UnitDcGainAndPassesASlowSine) {
  const Eigen::VectorXd c = Eigen::VectorXd::Constant(300, -2.0);
  EXPECT_LT((lowpass_fir(c, 50, 0.01, 6) - c).cwiseAbs().maxCoeff(), 1e-12);
  const int n = 600;
  Eigen::VectorXd x(n);
  for (int i = 0; i < n; ++i) x[i] = std::sin(2 * kPi * i / 100.0);
  const Eigen::VectorXd y = lowpass_fir(x, 50, 0.01, 6);
  double worst = 0;
  for (int i = 100; i < n - 100; ++i) worst = std::max(worst, std::abs(y[i] - x[i]));
  EXPECT_LT(worst, 0.01);
  // 2*order > n: refused, returned as is
  EXPECT_EQ(lowpass_fir(x.head(60), 50, 0.01, 6), x.head(60));
}

// ---------------------------------------------------------------------------------------------
// Storage: resample, lowpassIIR, findIndex

TEST(ResampleTable, UniformGridFromTheFirstTimeAndExactForQuadratics) {
  // uneven times; the natural quintic spline reproduces polynomials of degree <= 2 exactly
  Table t;
  t.labels = {"q"};
  t.time = vec({0.0, 0.011, 0.019, 0.031, 0.04, 0.052, 0.06, 0.071, 0.08});
  t.data.resize(t.rows(), 1);
  for (Eigen::Index i = 0; i < t.rows(); ++i) t.data(i, 0) = 1 + 2 * t.time[i] - 30 * t.time[i] * t.time[i];
  double used = 0;
  const Table r = resample_table(t, 0.008, 5, &used);
  EXPECT_EQ(used, 0.008);
  // t = 0, 0.008, ... while t <= 0.08, by repeated addition
  std::vector<double> grid;
  for (double s = 0.0; s <= 0.08; s += 0.008) grid.push_back(s);
  ASSERT_EQ(r.rows(), static_cast<Eigen::Index>(grid.size()));
  for (Eigen::Index i = 0; i < r.rows(); ++i) {
    EXPECT_EQ(r.time[i], grid[i]);
    EXPECT_NEAR(r.data(i, 0), 1 + 2 * r.time[i] - 30 * r.time[i] * r.time[i], 1e-10);
  }
}

TEST(LowpassIirTable, ResamplesOnlyWhenTheStepsAreUneven) {
  // one step shortened to 0.008 s: the rows are resampled at that step
  Table uneven = sampled(0.0, 1.0, 100, [](double s) { return std::sin(2 * kPi * s); });
  uneven.time[10] -= 0.002;
  StorageFilterReport r1 = lowpass_iir_table(uneven, 6);
  ASSERT_TRUE(r1.ok()) << r1.message;
  EXPECT_TRUE(r1.resampled);
  EXPECT_NEAR(r1.dt, 0.008, 1e-12);  // the smallest step (0.01 - 0.002) becomes the grid step
  EXPECT_EQ(uneven.time[0], 0.0);
  EXPECT_EQ(uneven.time[1], r1.dt);

  // a cutoff above Nyquist is lowered to 0.49 fs, with a warning
  Table t = sampled(0.0, 1.0, 64, [](double s) { return s; });
  StorageFilterReport r2 = lowpass_iir_table(t, 40);
  ASSERT_TRUE(r2.ok());
  EXPECT_FALSE(r2.resampled);  // k/64 is exact: steps all equal
  EXPECT_DOUBLE_EQ(r2.cutoff_hz, 0.49 * 64);
  EXPECT_EQ(r2.warnings.size(), 1u);

  // repeated times cannot be resampled: Failure, table untouched
  Table dup = sampled(0.0, 0.1, 100, [](double s) { return s; });
  dup.time[3] = dup.time[2];
  const Table before = dup;
  StorageFilterReport r3 = lowpass_iir_table(dup, 6);
  EXPECT_FALSE(r3.ok());
  EXPECT_EQ(dup.time, before.time);
}

TEST(FindIndex, LastRowAtOrBeforeTheTime) {
  const Eigen::VectorXd t = vec({0.0, 0.1, 0.2, 0.3});
  EXPECT_EQ(find_index(t, -1.0), 0);
  EXPECT_EQ(find_index(t, 0.0), 0);
  EXPECT_EQ(find_index(t, 0.15), 1);
  EXPECT_EQ(find_index(t, 0.2), 2);
  EXPECT_EQ(find_index(t, 5.0), 3);
  EXPECT_EQ(find_index(Eigen::VectorXd(), 1.0), -1);
}

// ---------------------------------------------------------------------------------------------
// Coordinates for ID and SO

TEST(PrepareCoordinates, SplineDerivativesOfASineWithoutFilter) {
  // sin(2 pi t) at 100 Hz: quintic interpolating spline, derivatives within 1e-3 relative
  const double w = 2 * kPi;
  const Table t = sampled(0.0, 2.0, 100, [w](double s) { return std::sin(w * s); });
  for (DerivativeScheme scheme : {DerivativeScheme::inverse_dynamics, DerivativeScheme::analyze_tool}) {
    CoordinateFilterOptions o;
    o.scheme = scheme;
    const SmoothedCoordinates c = prepare_coordinates(t, o);
    ASSERT_TRUE(c.ok()) << c.message;
    ASSERT_EQ(c.time.size(), t.rows());  // no padding without a filter: the input rows
    EXPECT_EQ(c.pad_rows, 0);
    EXPECT_FALSE(c.resampled);
    for (Eigen::Index i = 0; i < c.time.size(); ++i) {
      const double s = c.time[i];
      EXPECT_NEAR(c.q(i, 0), std::sin(w * s), 1e-12);
      if (s < 0.1 || s > 1.9) continue;  // interior
      EXPECT_NEAR(c.qd(i, 0), w * std::cos(w * s), 1e-3 * w) << s;
      EXPECT_NEAR(c.qdd(i, 0), -w * w * std::sin(w * s), 1e-3 * w * w) << s;
    }
  }
}

TEST(PrepareCoordinates, FilteredSineKeepsItsDerivativesAndOpenSimsRows) {
  // 6 Hz filter on a 1 Hz sine: amplitude change ~2e-5, no phase; rows are the padded ones
  const double w = 2 * kPi;
  const Table t = sampled(0.0, 2.0, 100, [w](double s) { return std::sin(w * s); });
  CoordinateFilterOptions o;
  o.lowpass_cutoff_hz = 6;
  o.start_time = 0.0;
  o.end_time = 2.0;
  const SmoothedCoordinates c = prepare_coordinates(t, o);
  ASSERT_TRUE(c.ok()) << c.message;
  EXPECT_EQ(c.pad_rows, 100);
  EXPECT_GT(c.fitted_rows, t.rows());
  EXPECT_DOUBLE_EQ(c.filter_cutoff_hz, 6);
  // rows from find_index(0) to find_index(2) of the processed rows
  ASSERT_GE(c.time.size(), 200);
  EXPECT_LE(c.time[0], 0.0);
  EXPECT_GT(c.time[0], -0.01);
  EXPECT_LE(c.time[c.time.size() - 1], 2.0);
  for (Eigen::Index i = 0; i < c.time.size(); ++i) {
    const double s = c.time[i];
    EXPECT_NEAR(c.q(i, 0), std::sin(w * s), 1e-2);
    if (s < 0.1 || s > 1.9) continue;
    EXPECT_NEAR(c.qd(i, 0), w * std::cos(w * s), 1e-2 * w) << s;
    EXPECT_NEAR(c.qdd(i, 0), -w * w * std::sin(w * s), 1e-2 * w * w) << s;
  }
  // OpenSim's open default range includes the padded rows; clip_to_input removes them
  CoordinateFilterOptions open;
  open.lowpass_cutoff_hz = 6;
  const SmoothedCoordinates all = prepare_coordinates(t, open);
  ASSERT_TRUE(all.ok());
  EXPECT_LT(all.time[0], -0.9);
  open.clip_to_input = true;
  const SmoothedCoordinates clipped = prepare_coordinates(t, open);
  ASSERT_TRUE(clipped.ok());
  EXPECT_EQ(clipped.time.size(), c.time.size());
}

TEST(PrepareCoordinates, AnalyzeSchemeSharesQAndQdWithInverseDynamics) {
  const Table t = sampled(0.0, 1.0, 120, [](double s) { return 0.3 * std::sin(3 * s) + s * s; },
                          [](double s) { return std::cos(5 * s); });
  CoordinateFilterOptions o;
  o.lowpass_cutoff_hz = 6;
  o.start_time = 0;
  o.end_time = 1;
  const SmoothedCoordinates id = prepare_coordinates(t, o);
  o.scheme = DerivativeScheme::analyze_tool;
  const SmoothedCoordinates so = prepare_coordinates(t, o);
  ASSERT_TRUE(id.ok() && so.ok());
  ASSERT_EQ(id.time, so.time);
  EXPECT_LT((id.q - so.q).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_LT((id.qd - so.qd).cwiseAbs().maxCoeff(), 1e-12);
  // q̈ differs only by the second spline fit: small for smooth data
  double worst = 0;
  for (Eigen::Index i = 0; i < id.time.size(); ++i)
    if (id.time[i] > 0.1 && id.time[i] < 0.9)
      worst = std::max(worst, (id.qdd.row(i) - so.qdd.row(i)).cwiseAbs().maxCoeff());
  EXPECT_LT(worst, 1e-3 * 25);
}

TEST(PrepareCoordinates, EvaluatesAtInputTimesWhenAsked) {
  const Table t = sampled(0.0, 1.0, 100, [](double s) { return s * s; });
  CoordinateFilterOptions o;
  o.lowpass_cutoff_hz = 10;
  o.evaluate_at_input_times = true;
  o.start_time = 0.2;
  o.end_time = 0.5;
  const SmoothedCoordinates c = prepare_coordinates(t, o);
  ASSERT_TRUE(c.ok()) << c.message;
  ASSERT_EQ(c.time.size(), 31);
  EXPECT_DOUBLE_EQ(c.time[0], t.time[20]);
  EXPECT_DOUBLE_EQ(c.time[30], t.time[50]);
}

TEST(PrepareCoordinates, BadInputIsAStatusNotAThrow) {
  const Table t = sampled(0.0, 1.0, 100, [](double s) { return s; });
  CoordinateFilterOptions o;
  o.lowpass_cutoff_hz = 0;
  EXPECT_FALSE(o.validate().empty());
  EXPECT_FALSE(prepare_coordinates(t, o).ok());
  o.lowpass_cutoff_hz = 6;
  o.start_time = 2;
  o.end_time = 1;
  EXPECT_FALSE(prepare_coordinates(t, o).ok());

  Table nan = t;
  nan.data(5, 0) = std::nan("");
  const SmoothedCoordinates c = prepare_coordinates(nan, {});
  EXPECT_FALSE(c.ok());
  EXPECT_NE(c.message.find("c0"), std::string::npos) << c.message;

  const Table few = sampled(0.0, 0.04, 100, [](double s) { return s; });  // 5 rows, no filter
  EXPECT_FALSE(prepare_coordinates(few, {}).ok());
}

TEST(PrepareCoordinates, RepeatedTimesKeepTheLaterRow) {
  Table t = sampled(0.0, 0.1, 100, [](double s) { return s; });
  // row 4 repeats row 3's time with another value: OpenSim's Storage keeps the later row
  t.time[4] = t.time[3];
  t.data(4, 0) = 7;
  const SmoothedCoordinates c = prepare_coordinates(t, {});
  ASSERT_TRUE(c.ok()) << c.message;
  EXPECT_EQ(c.time.size(), t.rows() - 1);
  EXPECT_NEAR(c.q(3, 0), 7, 1e-12);
  EXPECT_EQ(c.warnings.size(), 1u);
}

// ---------------------------------------------------------------------------------------------
// Butterworth

TEST(Butterworth, SecondOrderLowpassMatchesTheClosedForm) {
  // K = tan(pi fc/fs); b = K^2/D [1 2 1], a = [1, 2(K^2-1)/D, (1 - sqrt2 K + K^2)/D],
  // D = 1 + sqrt2 K + K^2 (bilinear transform of 1/(s^2 + sqrt2 s + 1) with s -> (z-1)/(K(z+1)))
  const double fs = 100, fc = 6, K = std::tan(kPi * fc / fs), D = 1 + std::sqrt(2.0) * K + K * K;
  const Butterworth bw({.order = 2, .band = FilterBand::lowpass, .sample_rate_hz = fs, .cutoff_hz = fc});
  ASSERT_EQ(bw.sections().size(), 1u);
  const Biquad& s = bw.sections()[0];
  EXPECT_NEAR(s.b0, K * K / D, 1e-15);
  EXPECT_NEAR(s.b1, 2 * K * K / D, 1e-15);
  EXPECT_NEAR(s.b2, K * K / D, 1e-15);
  EXPECT_NEAR(s.a1, 2 * (K * K - 1) / D, 1e-15);
  EXPECT_NEAR(s.a2, (1 - std::sqrt(2.0) * K + K * K) / D, 1e-15);
  // numerically: b0 = 0.02785976611713597, a1 = -1.475480443592646, a2 = 0.5869195080611900
  EXPECT_NEAR(s.b0, 0.02785976611713597, 1e-12);
  EXPECT_NEAR(s.a1, -1.475480443592646, 1e-12);
  EXPECT_NEAR(s.a2, 0.5869195080611900, 1e-12);
}

TEST(Butterworth, SecondOrderHighpassMatchesTheClosedForm) {
  // b = 1/D [1 -2 1], same a as the low-pass
  const double fs = 1000, fc = 20, K = std::tan(kPi * fc / fs), D = 1 + std::sqrt(2.0) * K + K * K;
  const Butterworth bw({.order = 2, .band = FilterBand::highpass, .sample_rate_hz = fs, .cutoff_hz = fc});
  const Biquad& s = bw.sections()[0];
  EXPECT_NEAR(s.b0, 1 / D, 1e-14);
  EXPECT_NEAR(s.b1, -2 / D, 1e-14);
  EXPECT_NEAR(s.b2, 1 / D, 1e-14);
  EXPECT_NEAR(s.a1, 2 * (K * K - 1) / D, 1e-14);
  EXPECT_NEAR(s.a2, (1 - std::sqrt(2.0) * K + K * K) / D, 1e-14);
}

TEST(Butterworth, MinusThreeDecibelsAtEveryEdgeAndUnitPassband) {
  const double h = 1 / std::sqrt(2.0);
  for (int order = 1; order <= 8; ++order) {
    const Butterworth lp({.order = order, .band = FilterBand::lowpass, .sample_rate_hz = 100, .cutoff_hz = 6});
    EXPECT_NEAR(lp.magnitude(6), h, 1e-12) << order;
    EXPECT_NEAR(lp.magnitude(0), 1, 1e-12) << order;
    EXPECT_NEAR(lp.magnitude(50), 0, 1e-9) << order;
    const Butterworth hp({.order = order, .band = FilterBand::highpass, .sample_rate_hz = 1000, .cutoff_hz = 20});
    EXPECT_NEAR(hp.magnitude(20), h, 1e-12) << order;
    EXPECT_NEAR(hp.magnitude(500), 1, 1e-12) << order;
    EXPECT_NEAR(hp.magnitude(0), 0, 1e-9) << order;
    // EMG: 20-450 Hz at 2000 Hz
    const Butterworth bp({.order = order, .band = FilterBand::bandpass, .sample_rate_hz = 2000, .low_hz = 20,
                          .high_hz = 450});
    EXPECT_NEAR(bp.magnitude(20), h, 1e-10) << order;
    EXPECT_NEAR(bp.magnitude(450), h, 1e-10) << order;
    const double centre = 2000 / kPi * std::atan(std::sqrt(std::tan(kPi * 20 / 2000) * std::tan(kPi * 450 / 2000)));
    EXPECT_NEAR(bp.magnitude(centre), 1, 1e-10) << order;
    EXPECT_NEAR(bp.magnitude(0), 0, 1e-9) << order;
    EXPECT_EQ(bp.denominator().size(), 2 * order + 1) << order;
    const Butterworth bs({.order = order, .band = FilterBand::bandstop, .sample_rate_hz = 1000, .low_hz = 45,
                          .high_hz = 55});
    EXPECT_NEAR(bs.magnitude(45), h, 1e-9) << order;
    EXPECT_NEAR(bs.magnitude(55), h, 1e-9) << order;
    EXPECT_NEAR(bs.magnitude(0), 1, 1e-12) << order;
  }
}

TEST(Butterworth, ZeroPhaseKeepsASymmetricPulseSymmetric) {
  const int n = 801;
  Eigen::VectorXd x(n);
  for (int i = 0; i < n; ++i) x[i] = std::exp(-std::pow((i - 400) / 15.0, 2));
  const Butterworth bw({.order = 4, .band = FilterBand::lowpass, .sample_rate_hz = 100, .cutoff_hz = 6});
  const Eigen::VectorXd y = bw.filtfilt(x);
  Eigen::Index peak = 0;
  y.maxCoeff(&peak);
  EXPECT_EQ(peak, 400);
  for (int i = 0; i < n; ++i) EXPECT_NEAR(y[i], y[n - 1 - i], 1e-9) << i;
  // one causal pass delays the pulse: the test can tell
  Eigen::Index causal_peak = 0;
  bw.filter(x).maxCoeff(&causal_peak);
  EXPECT_GT(causal_peak, 402);
}

TEST(Butterworth, FiltfiltHalvesASineAtTheCutoffAndKeepsASlowOne) {
  const double fs = 1000;
  const Butterworth bw({.order = 2, .band = FilterBand::lowpass, .sample_rate_hz = fs, .cutoff_hz = 50});
  const int n = 4000;
  Eigen::VectorXd at(n), slow(n);
  for (int i = 0; i < n; ++i) {
    at[i] = std::sin(2 * kPi * 50 * i / fs);
    slow[i] = std::sin(2 * kPi * 2 * i / fs);
  }
  const Eigen::VectorXd ya = bw.filtfilt(at), ys = bw.filtfilt(slow);
  double amp = 0, worst = 0;
  for (int i = 1000; i < 3000; ++i) {
    amp = std::max(amp, std::abs(ya[i]));
    worst = std::max(worst, std::abs(ys[i] - slow[i]));
  }
  EXPECT_NEAR(amp, 0.5, 0.005);  // |H|^2 = 1/2, zero phase
  EXPECT_LT(worst, 0.01);
  // a constant passes unchanged, edges included (steady-state start)
  const Eigen::VectorXd c = Eigen::VectorXd::Constant(100, 4.2);
  EXPECT_LT((bw.filtfilt(c) - c).cwiseAbs().maxCoeff(), 1e-10);
}

TEST(Butterworth, BadOptionsThrowWithTheReason) {
  EXPECT_THROW((Butterworth({.order = 2, .sample_rate_hz = 100, .cutoff_hz = 60})), std::invalid_argument);
  EXPECT_THROW((Butterworth({.order = 0, .sample_rate_hz = 100, .cutoff_hz = 6})), std::invalid_argument);
  ButterworthOptions o{.order = 4, .band = FilterBand::bandpass, .sample_rate_hz = 1000, .low_hz = 450, .high_hz = 20};
  EXPECT_NE(o.validate().find("low_hz"), std::string::npos);
}

// ---------------------------------------------------------------------------------------------
// OpenSim reference data

// The arm26 motion (degrees in the file) in radians, every column rotational.
Table arm26_motion(const std::string& sub) {
  Table t = read_sto((test::reference_dir() / sub).string());
  EXPECT_TRUE(t.in_degrees);
  t.data *= kPi / 180;
  return t;
}

// Time column of an OpenSim output file.
Eigen::VectorXd times_of(const std::string& sub) { return read_sto((test::reference_dir() / sub).string()).time; }

TEST(FilterReference, InverseDynamicsRowsAreOpenSimsPaddedResampledRows) {
  REQUIRE_REFERENCE();
  // arm26_core_tests/id: 121 rows at 120 Hz, 6 Hz filter, time_range 0 1. OpenSim's std output
  // prints its times with 20 decimals (-2.0000000500175e-07, 0.00833312999999491490, ...): the
  // resampling grid t_first + k*dt_min as a running sum from the first padded time.
  const Table q = arm26_motion("arm26_core_tests/id/arm26_InverseKinematics.mot");
  CoordinateFilterOptions o;
  o.lowpass_cutoff_hz = 6;
  o.start_time = 0;
  o.end_time = 1;
  const SmoothedCoordinates c = prepare_coordinates(q, o);
  ASSERT_TRUE(c.ok()) << c.message;
  EXPECT_TRUE(c.resampled);
  EXPECT_EQ(c.pad_rows, 60);
  const Eigen::VectorXd ref = times_of("arm26_core_tests/id/std_arm26_InverseDynamics.sto");
  ASSERT_EQ(c.time.size(), ref.size());
  EXPECT_LT((c.time - ref).cwiseAbs().maxCoeff(), 1e-15);
  // static optimization uses the same rows (AnalyzeTool: findIndex on the same storage)
  o.scheme = DerivativeScheme::analyze_tool;
  const SmoothedCoordinates so = prepare_coordinates(q, o);
  const Eigen::VectorXd so_ref =
      times_of("arm26_core_tests/so/std_Thelen2003Muscle_arm26_StaticOptimization_activation.sto");
  ASSERT_EQ(so.time.size(), so_ref.size());
  EXPECT_LT((so.time - so_ref).cwiseAbs().maxCoeff(), 1e-15);
}

TEST(FilterReference, GaitInverseDynamicsRowsToPrintedPrecision) {
  REQUIRE_REFERENCE();
  struct Case {
    const char *motion, *id;
    double start, end;
  };
  // gait10dof18musc: 60 Hz, time_range 0 2.5 -> first row -5e-07; gait2354: 0.4 .. 1.6
  for (const Case& k : {Case{"gait10dof18musc_walk/IK/subject01_walk_IK.mot",
                             "gait10dof18musc_walk/ID/ResultsID/subject01_walk_ID.sto", 0, 2.5},
                        Case{"gait2354_walk/subject01_walk1_ik.mot",
                             "gait2354_walk/OutputReference/ResultsInverseDynamics/inverse_dynamics.sto", 0.4, 1.6}}) {
    const Table q = read_sto((test::reference_dir() / k.motion).string());
    CoordinateFilterOptions o;
    o.lowpass_cutoff_hz = 6;
    o.start_time = k.start;
    o.end_time = k.end;
    const SmoothedCoordinates c = prepare_coordinates(q, o);
    ASSERT_TRUE(c.ok()) << c.message;
    const Eigen::VectorXd ref = times_of(k.id);
    ASSERT_EQ(c.time.size(), ref.size()) << k.id;
    EXPECT_LT((c.time - ref).cwiseAbs().maxCoeff(), 5.1e-9) << k.id;  // printed with 8 decimals
  }
}

TEST(FilterReference, Arm26FilteredMotionStaysNearTheRawMotion) {
  REQUIRE_REFERENCE();
  // consistency: at the file's own times, the 6 Hz filtered angles stay within 0.2 degree of
  // IK's, and speeds and accelerations stay in a plausible range for a one-second elbow flexion
  const Table q = arm26_motion("arm26_elbow_flex/OutputReference/InverseKinematics/arm26_InverseKinematics.mot");
  CoordinateFilterOptions o;
  o.lowpass_cutoff_hz = 6;
  o.evaluate_at_input_times = true;
  const SmoothedCoordinates c = prepare_coordinates(q, o);
  ASSERT_TRUE(c.ok()) << c.message;
  ASSERT_EQ(c.time.size(), q.rows());
  const double worst_deg = (c.q - q.data).cwiseAbs().maxCoeff() * 180 / kPi;
  EXPECT_LT(worst_deg, 0.2);  // 0.033 degree in fact
  EXPECT_LT(c.qd.cwiseAbs().maxCoeff(), 5.0);    // 2.5 rad/s in fact
  EXPECT_LT(c.qdd.cwiseAbs().maxCoeff(), 30.0);  // 8.5 rad/s² in fact
}

TEST(FilterReference, Arm26InverseDynamicsOfTheFilteredMotionMatchOpenSim) {
  REQUIRE_REFERENCE();
  // The whole coordinate path end to end: OpenSim's ID of arm26 (opensim-models
  // OutputReference, 6 Hz filter, time_range 0 1, muscles excluded, no external loads) is
  // M(q) q̈ + C + G of OpenSim's q, q̇, q̈; with ours it must agree to the file's printed
  // precision (8 decimals), which needs the same padding, resampling grid, IIR filter and
  // quintic spline derivatives. (The older core-test standard std_arm26_InverseDynamics.sto,
  // from 2011, differs by up to 1.4e-3 N·m in its first rows; OpenSim's own test allows 1e-2.)
  const std::string dir = "arm26_elbow_flex/OutputReference/";
  const Model m = read_osim((test::reference_dir() / (dir + "arm26.osim")).string());
  const Table q = arm26_motion(dir + "InverseKinematics/arm26_InverseKinematics.mot");
  CoordinateFilterOptions o;
  o.lowpass_cutoff_hz = 6;
  o.start_time = 0;
  o.end_time = 1;
  const SmoothedCoordinates c = prepare_coordinates(q, o);
  ASSERT_TRUE(c.ok()) << c.message;
  const Table ref = read_sto((test::reference_dir() / (dir + "InverseDynamics/FilteredResults/arm26_InverseDynamics.sto")).string());
  ASSERT_EQ(c.time.size(), ref.rows());
  EXPECT_LT((c.time - ref.time).cwiseAbs().maxCoeff(), 5.1e-9);
  std::vector<int> from(m.nq()), to(m.nq());
  for (int i = 0; i < m.nq(); ++i) {
    from[i] = -1;
    for (std::size_t j = 0; j < c.labels.size(); ++j)
      if (c.labels[j] == m.coordinates[i].name) from[i] = static_cast<int>(j);
    to[i] = ref.column(m.coordinates[i].name + "_moment");
    ASSERT_GE(from[i], 0) << m.coordinates[i].name;
    ASSERT_GE(to[i], 0) << m.coordinates[i].name;
  }
  Workspace ws(m);
  Eigen::VectorXd qq(m.nq()), qd(m.nq()), qdd(m.nq());
  double worst = 0;
  for (Eigen::Index r = 0; r < c.time.size(); ++r) {
    for (int i = 0; i < m.nq(); ++i) {
      qq[i] = c.q(r, from[i]);
      qd[i] = c.qd(r, from[i]);
      qdd[i] = c.qdd(r, from[i]);
    }
    const Eigen::VectorXd& tau = rnea(m, ws, qq, qd, qdd);
    for (int i = 0; i < m.nq(); ++i) worst = std::max(worst, std::abs(tau[i] - ref.data(r, to[i])));
  }
  EXPECT_LT(worst, 1e-6);  // N·m; the moments reach 2.8 N·m
}

}  // namespace
}  // namespace cohort
