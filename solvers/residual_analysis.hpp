#pragma once
// Winter's residual analysis for the cutoff of a low-pass filter (Winter, Biomechanics and Motor
// Control of Human Movement, 4th ed. 2009, section 3.4.4.3; Wells & Winter 1980).
//
// For cutoffs f on a grid, the signals are filtered with a zero-lag Butterworth low-pass (a
// 2nd-order filter run forward and backward, Winter's "fourth-order zero-lag" filter) and the
// residual R(f) = sqrt(mean over samples and signals of (x − x̂_f)²) is computed. Above the
// signal's bandwidth the residual is the noise the filter removes: for white noise of variance
// σ², R(f)² = σ² (1 − c f/fs), linear in f. A straight line fitted to R(f)² over the noise
// region [noise_from·fs, noise_to·fs] and extended to f = 0 gives σ² at its intercept (Winter
// fits R itself; R is concave in f, and its line overestimates σ by about 10 % — measured on
// the bundled example, whose noise is known — which pushes the choice low). The chosen
// cutoff is where the residual curve comes down to a = σ: the smallest f with R(f) <= a —
// signal distortion and passed noise are then balanced. The choice is clamped to
// [min_cutoff_hz, max_cutoff_hz] (the bounds of the parameter set), and says when it was.
//
// Several signals (a group: the coordinates of a trial, the markers) are pooled: one residual
// curve, the RMS over all of them, so the group gets one cutoff.
#include <Eigen/Core>
#include <string>

namespace cohort {

struct ResidualAnalysisOptions {
  double min_cutoff_hz = 2;    ///< lower bound of the choice (Hz). Default 2.
  double max_cutoff_hz = 15;   ///< upper bound of the choice (Hz). Default 15.
  double step_hz = 0.1;        ///< grid step (Hz). Default 0.1.
  /// The noise region for the line fit, as fractions of the sample rate. Defaults 0.15..0.35
  /// (for 100 Hz data: 15-35 Hz, above human movement's content and below the band where the
  /// bilinear transform bends the filter).
  double noise_from = 0.15, noise_to = 0.35;
  /// Empty when valid, else why not.
  std::string validate() const;
};

struct ResidualAnalysisResult {
  double cutoff_hz = 0;      ///< the choice, within the bounds
  double noise_rms = 0;      ///< the intercept a: the estimated noise RMS (units of the signals)
  bool clamped = false;      ///< the residual curve met a outside the bounds
  Eigen::VectorXd cutoffs;   ///< the grid (Hz)
  Eigen::VectorXd residuals; ///< R(f) on it
};

/// `signals`: samples x signals, uniformly sampled at `sample_rate_hz`, no NaN (columns with
/// NaN are left out; InputError when none is left, or when there are fewer than 16 samples).
ResidualAnalysisResult residual_analysis(const Eigen::MatrixXd& signals, double sample_rate_hz,
                                         const ResidualAnalysisOptions& options = {});

}  // namespace cohort
