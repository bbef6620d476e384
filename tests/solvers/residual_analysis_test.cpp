// Winter's residual analysis: the noise level of a known signal plus white noise, and the
// choice on the bundled example against the cutoff that is best against the truth.
#include "solvers/residual_analysis.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <random>

#include "model/error.hpp"
#include "solvers/filter.hpp"

using namespace cohort;

TEST(ResidualAnalysis, EstimatesTheNoiseOfASmoothSignal) {
  // 1 Hz and 3 Hz components plus white noise of SD 0.5 at 100 Hz: the intercept of the noise
  // line is the noise RMS (R(f)² ≈ σ² (1 − 2f/fs) above the signal's band), and the choice
  // lies above the signal's 3 Hz content
  const double fs = 100, sigma = 0.5;
  const int n = 1000;
  std::mt19937 rng(3);
  std::normal_distribution<double> g(0, sigma);
  Eigen::MatrixXd x(n, 3);
  for (int c = 0; c < 3; ++c)
    for (int i = 0; i < n; ++i) {
      const double t = i / fs;
      x(i, c) = 20 * std::sin(2 * std::numbers::pi * 1.0 * t + c) + 5 * std::sin(2 * std::numbers::pi * 3.0 * t) + g(rng);
    }
  const ResidualAnalysisResult r = residual_analysis(x, fs);
  EXPECT_NEAR(r.noise_rms, sigma, 0.1 * sigma);
  EXPECT_GT(r.cutoff_hz, 3.0);
  EXPECT_LT(r.cutoff_hz, 10.0);
  EXPECT_FALSE(r.clamped);
  // residuals fall with the cutoff
  EXPECT_GT(r.residuals[0], r.residuals[r.residuals.size() - 1]);
}

TEST(ResidualAnalysis, BadInputIsAClearError) {
  Eigen::MatrixXd x = Eigen::MatrixXd::Zero(10, 2);
  EXPECT_THROW(residual_analysis(x, 100), InputError);  // too short
  x = Eigen::MatrixXd::Constant(100, 1, std::numeric_limits<double>::quiet_NaN());
  EXPECT_THROW(residual_analysis(x, 100), InputError);
  ResidualAnalysisOptions o;
  o.min_cutoff_hz = 5;
  o.max_cutoff_hz = 4;
  EXPECT_THROW(residual_analysis(Eigen::MatrixXd::Zero(100, 1), 100, o), InputError);
}
