// EMG processing and validation metrics (solvers/emg.hpp).
//
// Expected values come from analytic cases and hand computation:
//   - band-limited Gaussian noise of unit variance times a known envelope e(t): the mean of |n|
//     is sqrt(2/pi), so the processed envelope is sqrt(2/pi) e(t) up to the ripple of the 6 Hz
//     low-pass;
//   - a sinusoid of amplitude A comes out of the zero-phase band-pass with amplitude A |H(f)|²,
//     |H|² = 1 / (1 + ((W² - W1 W2) / (W (W2 - W1)))^(2N)) with W = tan(pi f / fs) (the analog
//     Butterworth band-pass after the bilinear transform with prewarping), and its envelope is
//     the mean of |A |H|² sin|, (2/pi) A |H|²;
//   - Pearson r, RMSE and the normalised cross-correlation on 5- and 6-sample vectors, worked by
//     hand in the comments;
//   - onsets/offsets of steps at known samples; a delayed copy's delay.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <numbers>
#include <random>

#include "model/error.hpp"
#include "solvers/emg.hpp"

namespace cohort {
namespace {

constexpr double kPi = std::numbers::pi;

Eigen::VectorXd vec(std::initializer_list<double> v) {
  Eigen::VectorXd out(static_cast<Eigen::Index>(v.size()));
  Eigen::Index i = 0;
  for (double x : v) out[i++] = x;
  return out;
}

Eigen::VectorXd grid(double t0, double rate_hz, Eigen::Index n) {
  Eigen::VectorXd t(n);
  for (Eigen::Index i = 0; i < n; ++i) t[i] = t0 + static_cast<double>(i) / rate_hz;
  return t;
}

// Gaussian noise from a fixed seed (Box-Muller on mt19937_64, the same on every platform).
Eigen::VectorXd gaussian(Eigen::Index n, std::uint64_t seed) {
  std::mt19937_64 gen(seed);
  auto uniform = [&] { return (static_cast<double>(gen() >> 11) + 0.5) * 0x1.0p-53; };
  Eigen::VectorXd out(n);
  for (Eigen::Index i = 0; i < n; i += 2) {
    const double r = std::sqrt(-2 * std::log(uniform())), phi = 2 * kPi * uniform();
    out[i] = r * std::cos(phi);
    if (i + 1 < n) out[i + 1] = r * std::sin(phi);
  }
  return out;
}

// |H(f)|² of one pass of the digital Butterworth band-pass (analytic, see the top comment).
double bandpass_gain2(double f, double fs, double f1, double f2, int order) {
  const double w = std::tan(kPi * f / fs), w1 = std::tan(kPi * f1 / fs), w2 = std::tan(kPi * f2 / fs);
  const double eps = (w * w - w1 * w2) / (w * (w2 - w1));
  return 1 / (1 + std::pow(eps * eps, order));
}

Table make_table(const Eigen::VectorXd& time, const std::vector<std::pair<std::string, Eigen::VectorXd>>& cols) {
  Table t;
  t.time = time;
  t.data.resize(time.size(), 0);
  for (const auto& [label, values] : cols) t.add_column(label, values);
  return t;
}

double burst(double t) { return 0.1 + std::exp(-std::pow((t - 1.5) / 0.15, 2)); }

// ---------------------------------------------------------------------------------------------
// processing

TEST(EmgProcessing, NoiseTimesKnownEnvelopeGivesTheEnvelope) {
  const double fs = 2000;
  const Eigen::Index n = 6000;  // 3 s
  const Eigen::VectorXd t = grid(0, fs, n);
  // sixteen channels: independent noise, band-limited well inside 20-450 Hz (50-250 Hz, where
  // the processing band-pass has |H|² > 0.998; another filter than the one processing uses) and
  // scaled to unit RMS, times e(t)
  std::vector<std::pair<std::string, Eigen::VectorXd>> cols;
  Eigen::VectorXd truth(n);
  for (Eigen::Index i = 0; i < n; ++i) truth[i] = burst(t[i]);
  for (int c = 0; c < 16; ++c) {
    Eigen::VectorXd noise = emg_bandpass(gaussian(n, 1000 + c), fs, 50, 250, 6);
    noise /= std::sqrt(noise.squaredNorm() / static_cast<double>(n));
    std::string label = "ch";
    label += std::to_string(c);
    cols.emplace_back(label, noise.cwiseProduct(truth));
  }
  const EmgProcessingResult res = process_emg(make_table(t, cols));
  ASSERT_EQ(res.channels.size(), 16u);
  EXPECT_NEAR(res.sample_rate_hz, fs, 1e-9);
  EXPECT_FALSE(res.bandpass_clipped);
  const double scale = std::sqrt(2 / kPi);  // E|n| of unit Gaussian noise
  Eigen::VectorXd mean = Eigen::VectorXd::Zero(n);
  for (int c = 0; c < 16; ++c) {
    EXPECT_TRUE(res.channels[c].ok()) << res.channels[c].status;
    EXPECT_TRUE(res.channels[c].raw);
    const Eigen::VectorXd env = res.envelope.data.col(c) / scale;
    const Eigen::VectorXd a = env.array() - env.mean(), b = truth.array() - truth.mean();
    const double r = a.dot(b) / std::sqrt(a.squaredNorm() * b.squaredNorm());
    EXPECT_GT(r, 0.9) << "channel " << c;
    EXPECT_NEAR(env.maxCoeff(), 1.1, 0.2) << "channel " << c;  // one channel: ripple of ~10 %
    std::printf("channel %d: r %.4f, peak %.4f\n", c, r, env.maxCoeff());
    mean += env / 16;
  }
  // the mean of sixteen channels: ripple / 4; its peak within 3 % of e's peak 1.1
  EXPECT_NEAR(mean.maxCoeff() / 1.1, 1.0, 0.03);
  Eigen::Index at;
  mean.maxCoeff(&at);
  EXPECT_NEAR(t[at], 1.5, 0.05);
}

TEST(EmgProcessing, SinusoidsComeOutWithTheButterworthGains) {
  const double fs = 2000;
  const Eigen::Index n = 8000;  // 4 s
  const Eigen::VectorXd t = grid(0, fs, n);
  std::vector<std::pair<std::string, Eigen::VectorXd>> cols;
  // frequencies whose rectified harmonics do not alias onto 0 Hz (the envelope is then the
  // continuous-time mean of |sin|)
  const std::vector<double> freqs{5, 20, 97.3, 301.7, 450, 700};
  for (double f : freqs) {
    Eigen::VectorXd x(n);
    for (Eigen::Index i = 0; i < n; ++i) x[i] = 2.0 * std::sin(2 * kPi * f * t[i] + 0.3);
    std::string label = "f";
    label += std::to_string(f);
    cols.emplace_back(label, x);
  }
  const Table raw = make_table(t, cols);
  EmgProcessingOptions o;
  o.input = EmgInputKind::raw;
  const EmgProcessingResult res = process_emg(raw, o);
  for (std::size_t k = 0; k < freqs.size(); ++k) {
    const double g = bandpass_gain2(freqs[k], fs, 20, 450, 4);  // |H|² of one pass = forward and backward
    // band-pass alone: amplitude 2 g over the middle second (edge transients gone)
    const Eigen::VectorXd bp = emg_bandpass(raw.data.col(static_cast<Eigen::Index>(k)), fs, 20, 450, 4);
    const double amp = bp.segment(3000, 2000).cwiseAbs().maxCoeff();
    EXPECT_NEAR(amp, 2 * g, 2e-3 * 2 * g + 1e-9) << freqs[k] << " Hz";
    // whole chain: the envelope is the mean of |2 g sin|, (2/pi) 2 g
    const double env = res.envelope.data.col(static_cast<Eigen::Index>(k)).segment(3000, 2000).mean();
    EXPECT_NEAR(env, 2 / kPi * 2 * g, 5e-3 * 2 * g + 1e-9) << freqs[k] << " Hz";
  }
  // the -3 dB edges per pass: 20 and 450 Hz come out at half the amplitude
  EXPECT_NEAR(bandpass_gain2(20, fs, 20, 450, 4), 0.5, 1e-12);
}

TEST(EmgProcessing, UpperEdgeAboveTheRateIsClippedAndReported) {
  const double fs = 800;
  const Eigen::VectorXd t = grid(0, fs, 1600);
  const Table raw = make_table(t, {{"m", gaussian(1600, 7)}});
  const EmgProcessingResult res = process_emg(raw);
  EXPECT_TRUE(res.bandpass_clipped);
  EXPECT_NEAR(res.bandpass_high_hz, 0.45 * fs, 1e-9);
  ASSERT_FALSE(res.warnings.empty());
  EXPECT_NE(res.warnings[0].find("lowered"), std::string::npos) << res.warnings[0];
  // the envelope is that of the clipped band: a 290.7 Hz sine (inside 20-360; its rectified
  // harmonics alias away from 0 Hz) passes with the gain of the 20-360 Hz filter
  Eigen::VectorXd s(1600);
  for (Eigen::Index i = 0; i < s.size(); ++i) s[i] = std::sin(2 * kPi * 290.7 * t[i]);
  const EmgProcessingResult res2 = process_emg(make_table(t, {{"s", s}}));
  const double g2 = bandpass_gain2(290.7, fs, 20, 360, 4);
  EXPECT_NEAR(res2.envelope.data.col(0).segment(600, 400).mean(), 2 / kPi * g2, 5e-3);
  // too slow for any band-pass of a raw channel: an error naming the rate
  const Table slow = make_table(grid(0, 40, 200), {{"m", gaussian(200, 3)}});
  EmgProcessingOptions o;
  o.input = EmgInputKind::raw;
  try {
    process_emg(slow, o);
    FAIL() << "no error for raw EMG at 40 Hz";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("too slow"), std::string::npos) << e.what();
  }
}

TEST(EmgProcessing, DetectsEnvelopesByTheDocumentedRule) {
  const double fs = 2000;
  const Eigen::Index n = 4000;
  const Eigen::VectorXd t = grid(0, fs, n);
  Eigen::VectorXd env(n), undershoot(n), noise = gaussian(n, 11);
  for (Eigen::Index i = 0; i < n; ++i) {
    env[i] = burst(t[i] + 0.5);
    // an envelope dipping 2 % of its peak below zero (filter undershoot, as in Moco's emg.sto)
    undershoot[i] = burst(t[i] + 0.5) - 0.12;
  }
  const Eigen::VectorXd rectified = noise.cwiseAbs();
  const EmgProcessingResult res =
      process_emg(make_table(t, {{"env", env}, {"under", undershoot}, {"raw", noise}, {"rect", rectified}}));
  EXPECT_FALSE(res.channels[0].raw);
  EXPECT_LT(res.channels[0].hf_fraction, 1e-3);
  EXPECT_FALSE(res.channels[1].raw);
  EXPECT_TRUE(res.channels[2].raw);                           // bipolar
  EXPECT_TRUE(res.channels[3].raw);                           // non-negative but broadband
  EXPECT_GT(res.channels[3].hf_fraction, 0.5);
  // envelopes pass unchanged
  EXPECT_EQ(res.envelope.data.col(0), env);
  EXPECT_EQ(res.envelope.data.col(1), undershoot);
  // the rectified channel and the mix are reported
  ASSERT_EQ(res.warnings.size(), 2u);
  EXPECT_NE(res.warnings[0].find("rect"), std::string::npos);
  // a slow non-negative signal is an envelope whatever its spectrum
  const EmgProcessingResult slow = process_emg(make_table(grid(0, 50, 100), {{"c", gaussian(100, 5).cwiseAbs()}}));
  EXPECT_FALSE(slow.channels[0].raw);
}

TEST(EmgProcessing, BadInputGivesReasons) {
  const Eigen::VectorXd t = grid(0, 1000, 2000);
  Eigen::VectorXd with_nan = gaussian(2000, 1);
  with_nan[700] = std::numeric_limits<double>::quiet_NaN();
  Table table = make_table(t, {{"good", gaussian(2000, 2)}, {"bad", with_nan}});
  table.file = "trial.sto";
  const EmgProcessingResult res = process_emg(table);
  EXPECT_TRUE(res.channels[0].ok());
  ASSERT_FALSE(res.channels[1].ok());
  EXPECT_NE(res.channels[1].status.find("NaN"), std::string::npos) << res.channels[1].status;
  EXPECT_NE(res.channels[1].status.find("0.7"), std::string::npos) << res.channels[1].status;
  EXPECT_TRUE(res.envelope.data.col(1).array().isNaN().all());
  EXPECT_TRUE(res.envelope.data.col(0).array().isFinite().all());

  auto message = [](const Table& tab, const EmgProcessingOptions& o) -> std::string {
    try {
      process_emg(tab, o);
    } catch (const InputError& e) {
      return e.what();
    }
    return "";
  };
  // a declared rate that the time column contradicts
  EmgProcessingOptions declared;
  declared.declared_rate_hz = 2000;
  std::string m = message(table, declared);
  EXPECT_NE(m.find("trial.sto"), std::string::npos) << m;
  EXPECT_NE(m.find("disagrees"), std::string::npos) << m;
  // times that go back
  Table back = table;
  back.time[10] = back.time[9];
  m = message(back, {});
  EXPECT_NE(m.find("row 11"), std::string::npos) << m;
  // raw EMG with uneven steps
  Table uneven = table;
  for (Eigen::Index i = 1000; i < uneven.rows(); ++i) uneven.time[i] += 0.0005;
  m = message(uneven, {});
  EXPECT_NE(m.find("uniform"), std::string::npos) << m;
  // invalid options
  EmgProcessingOptions bad;
  bad.bandpass_high_hz = 10;
  EXPECT_FALSE(bad.validate().empty());
  EXPECT_NE(message(table, bad).find("upper edge"), std::string::npos);
  EXPECT_TRUE(EmgProcessingOptions{}.validate().empty());
}

// ---------------------------------------------------------------------------------------------
// rectification, normalisation, resampling

TEST(EmgNormalisation, RectificationAndPeaksAreExact) {
  EXPECT_EQ(rectify(vec({-2, 1, -0.5, 0})), vec({2, 1, 0.5, 0}));
  const Table a = make_table(vec({0, 1, 2}), {{"x", vec({0.5, 2, 1})}, {"y", vec({0, 0, 0})}});
  const Table b = make_table(vec({0, 1}), {{"x", vec({4, std::nan("")})}, {"z", vec({0.25, 0.5})}});
  const EmgNormaliser nz = emg_normaliser({&a, &b});
  ASSERT_EQ(nz.labels, (std::vector<std::string>{"x", "y", "z"}));
  EXPECT_EQ(nz.of("x"), 4.0);
  EXPECT_TRUE(std::isnan(nz.of("y")));
  EXPECT_NE(nz.status[1].find("never rises"), std::string::npos);
  EXPECT_EQ(nz.of("z"), 0.5);
  EXPECT_TRUE(std::isnan(nz.of("absent")));
  const Table na = normalise_emg(a, nz);
  EXPECT_EQ(na.data.col(0), vec({0.125, 0.5, 0.25}));
  EXPECT_EQ(emg_normaliser(b).of("x"), 4.0);  // one table: an MVC trial
}

TEST(EmgResampling, LinearInterpolationAndDelay) {
  const Table t = make_table(vec({0, 0.1, 0.2, 0.3}), {{"x", vec({0, 1, 3, 2})}});
  const Eigen::VectorXd r = resample_column(t, 0, vec({-0.05, 0, 0.05, 0.15, 0.3, 0.31}));
  EXPECT_TRUE(std::isnan(r[0]));
  EXPECT_EQ(r[1], 0);
  EXPECT_NEAR(r[2], 0.5, 1e-12);
  EXPECT_NEAR(r[3], 2.0, 1e-12);
  EXPECT_EQ(r[4], 2);
  EXPECT_TRUE(std::isnan(r[5]));
  // e(t - d): with d = 0.1, the value at 0.25 is e(0.15) = 2
  EXPECT_NEAR(resample_column(t, 0, vec({0.25}), 0.1)[0], 2.0, 1e-12);
}

TEST(EmgDelay, DelayedCopyFoundWithinOneSample) {
  const double fs = 1000, d_true = 0.047;
  const Eigen::VectorXd te = grid(0, fs, 3000);
  Eigen::VectorXd e(te.size());
  for (Eigen::Index i = 0; i < e.size(); ++i) e[i] = burst(te[i]) + 0.5 * burst(te[i] + 0.8);
  const Table env = make_table(te, {{"m", e}});
  // the activation on a 100 Hz simulation grid is e(t - d)
  const Eigen::VectorXd ts = grid(0.5, 100, 201);
  Eigen::VectorXd a(ts.size());
  for (Eigen::Index i = 0; i < a.size(); ++i) a[i] = burst(ts[i] - d_true) + 0.5 * burst(ts[i] - d_true + 0.8);
  EmgDelayOptions o;
  o.mode = EmgDelayMode::estimate;
  double r = 0;
  const double d = estimate_delay(env, 0, ts, a, o, &r);
  EXPECT_NEAR(d, d_true, 1.0 / fs);
  EXPECT_GT(r, 0.999);
  // through the trial validation, which applies it
  EmgValidationOptions vo;
  vo.delay = o;
  const Table act = make_table(ts, {{"m_r", a}});
  const EmgValidationResult v = validate_emg(env, emg_normaliser(env), act, {{"m", {"m_r"}}}, vo);
  ASSERT_EQ(v.channels.size(), 1u);
  EXPECT_TRUE(v.channels[0].ok()) << v.channels[0].status;
  EXPECT_NEAR(v.channels[0].delay_s, d_true, 1.0 / fs);
  EXPECT_GT(v.channels[0].metrics.r, 0.999);
  EXPECT_NEAR(v.channels[0].metrics.lag_s, 0, 1e-12);
}

// ---------------------------------------------------------------------------------------------
// metrics

TEST(EmgMetrics, HandComputedValues) {
  // x = 1..5, y = {2,1,4,3,6}: x̄ = 3, ȳ = 3.2, Σdxdy = 10, Σdx² = 10, Σdy² = 14.8,
  // r = 10/sqrt(148); y - x = ±1 everywhere: rmse = 1;
  // c(1) = Σ dx_i dy_{i+1} = 4.4 - 0.8 + 0 + 2.8 = 6.4, c(-1) = 1.2 + 0 + 0.8 - 0.4 = 1.6
  const Eigen::VectorXd t = vec({0, 0.1, 0.2, 0.3, 0.4});
  EmgMetricOptions o;
  o.max_lag_s = 0.1;
  const EmgMetrics m = compare_emg(t, vec({1, 2, 3, 4, 5}), vec({2, 1, 4, 3, 6}), o);
  EXPECT_TRUE(m.ok()) << m.status;
  EXPECT_EQ(m.n, 5);
  EXPECT_NEAR(m.r, 10 / std::sqrt(148.0), 1e-14);
  EXPECT_NEAR(m.rmse, 1.0, 1e-14);
  EXPECT_NEAR(m.xcorr_max, 10 / std::sqrt(148.0), 1e-14);  // c(0) beats 6.4 and 1.6
  EXPECT_EQ(m.lag_s, 0);

  // x = {0,1,3,1,0,0}, y = x one sample later: x̄ = ȳ = 5/6, Σdx² = Σdy² = 246/36,
  // c(1) = (25 + 1 + 169 + 1 + 25)/36 = 221/36: xcorr = 221/246 at +dt (the activation lags)
  const Eigen::VectorXd t6 = vec({0, 0.01, 0.02, 0.03, 0.04, 0.05});
  const EmgMetrics s = compare_emg(t6, vec({0, 1, 3, 1, 0, 0}), vec({0, 0, 1, 3, 1, 0}));
  EXPECT_NEAR(s.xcorr_max, 221.0 / 246.0, 1e-14);
  EXPECT_NEAR(s.lag_s, 0.01, 1e-15);
  // r = c(0) = (25 - 5 + 13 + 13 - 5 + 25)/36 / (246/36) = 66/246
  EXPECT_NEAR(s.r, 66.0 / 246.0, 1e-14);
  // swapped: the activation leads, lag -dt
  EXPECT_NEAR(compare_emg(t6, vec({0, 0, 1, 3, 1, 0}), vec({0, 1, 3, 1, 0, 0})).lag_s, -0.01, 1e-15);

  // NaN at the ends are dropped, inside they are a status; too short is a status
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const EmgMetrics e = compare_emg(vec({0, 1, 2, 3, 4, 5}), vec({nan, 1, 2, 3, 5, nan}), vec({0, 1, 3, 2, 5, 5}));
  EXPECT_TRUE(e.ok()) << e.status;
  EXPECT_EQ(e.n, 4);
  EXPECT_FALSE(compare_emg(vec({0, 1, 2, 3}), vec({1, nan, 2, 3}), vec({1, 2, 3, 4})).ok());
  EXPECT_FALSE(compare_emg(vec({0, 1}), vec({1, 2}), vec({1, 2})).ok());
  const EmgMetrics flat = compare_emg(vec({0, 1, 2}), vec({1, 1, 1}), vec({1, 2, 3}));
  EXPECT_NE(flat.status.find("constant"), std::string::npos);
  EXPECT_NEAR(flat.rmse, std::sqrt(5.0 / 3), 1e-14);
}

TEST(EmgMetrics, OnsetAndOffsetOfSteps) {
  // 100 Hz, 0..1 s; EMG on at samples 30..69 (0.30-0.69 s) with a 2-sample spike at 0.10 s
  // (shorter than 0.03 s: ignored); activation on at 35..79
  const Eigen::VectorXd t = grid(0, 100, 101);
  Eigen::VectorXd x = Eigen::VectorXd::Zero(101), y = Eigen::VectorXd::Zero(101);
  x.segment(30, 40).setOnes();
  x.segment(10, 2).setConstant(0.9);
  y.segment(35, 45).setConstant(0.5);
  const EmgMetrics m = compare_emg(t, x, y);
  EXPECT_NEAR(m.emg_onset_s, 0.30, 1e-12);
  EXPECT_NEAR(m.emg_offset_s, 0.69, 1e-12);
  EXPECT_NEAR(m.sim_onset_s, 0.35, 1e-12);
  EXPECT_NEAR(m.sim_offset_s, 0.79, 1e-12);
  EXPECT_NEAR(m.onset_diff_s, 0.05, 1e-12);
  EXPECT_NEAR(m.offset_diff_s, 0.10, 1e-12);
  // a threshold is a fraction of each series' own peak: a step to 0.15 of a peak of 1 is below 0.2
  double on, off;
  Eigen::VectorXd z = Eigen::VectorXd::Zero(101);
  z.segment(20, 10).setConstant(0.15);
  z.segment(50, 10).setConstant(1.0);
  first_burst(t, z, 0.2, 0.03, on, off);
  EXPECT_NEAR(on, 0.50, 1e-12);
  EXPECT_NEAR(off, 0.59, 1e-12);
  first_burst(t, Eigen::VectorXd::Zero(101), 0.2, 0.03, on, off);
  EXPECT_TRUE(std::isnan(on) && std::isnan(off));
}

// ---------------------------------------------------------------------------------------------
// mapping and the validation of a trial

TEST(EmgValidation, GroupsMissingChannelsAndMuscles) {
  const Eigen::VectorXd ts = grid(0, 100, 101);
  Eigen::VectorXd a1(101), a2(101), e(101);
  for (Eigen::Index i = 0; i < 101; ++i) {
    a1[i] = 0.2 + 0.1 * std::sin(2 * kPi * ts[i]);
    a2[i] = 0.4 + 0.3 * std::sin(2 * kPi * ts[i]);
    e[i] = 2 * (1 + std::sin(2 * kPi * ts[i]));  // peak 4
  }
  Table act = make_table(ts, {{"vas_r", a1}, {"/forceset/rf_r/activation", a2}});
  act.file = "so_activation.sto";
  std::string status;
  const Eigen::VectorXd g = group_activation(act, {"vas_r", "rf_r"}, &status);
  EXPECT_TRUE(status.empty()) << status;
  EXPECT_NEAR((g - (a1 + a2) / 2).cwiseAbs().maxCoeff(), 0, 1e-15);
  group_activation(act, {"vas_r", "nope", "gone"}, &status);
  EXPECT_NE(status.find("nope, gone"), std::string::npos) << status;

  Table env = make_table(ts, {{"quads", e}});
  env.file = "emg.csv";
  const std::vector<EmgChannelMapping> mapping{{"quads", {"vas_r", "rf_r"}}, {"hams", {"vas_r"}}, {"quads", {"x"}}};
  const EmgValidationResult v = validate_emg(env, emg_normaliser(env), act, mapping);
  ASSERT_EQ(v.channels.size(), 3u);
  EXPECT_TRUE(v.channels[0].ok()) << v.channels[0].status;
  EXPECT_EQ(v.channels[0].muscle, "vas_r+rf_r");
  EXPECT_NEAR(v.channels[0].metrics.r, 1.0, 1e-12);  // both are affine in the same sine
  EXPECT_EQ(v.channels[0].metrics.n, 101);
  // the envelope table: normalised by the peak 4, on the activations' times
  ASSERT_EQ(v.envelope.labels, (std::vector<std::string>{"quads", "hams", "quads"}));
  EXPECT_EQ(v.envelope.time, ts);
  EXPECT_NEAR((v.envelope.data.col(0) - e / 4).cwiseAbs().maxCoeff(), 0, 1e-15);
  EXPECT_NE(v.channels[1].status.find("hams is not in the EMG data (emg.csv)"), std::string::npos)
      << v.channels[1].status;
  EXPECT_TRUE(v.envelope.data.col(1).array().isNaN().all());
  EXPECT_NE(v.channels[2].status.find("no activation for muscle x"), std::string::npos) << v.channels[2].status;
  EXPECT_TRUE(std::isnan(v.channels[2].metrics.r));
}

}  // namespace
}  // namespace cohort
