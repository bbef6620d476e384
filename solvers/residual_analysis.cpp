// Winter's residual analysis. See residual_analysis.hpp.
#include "solvers/residual_analysis.hpp"

#include <fmt/format.h>

#include <cmath>
#include <vector>

#include "model/error.hpp"
#include "solvers/filter.hpp"

namespace cohort {

std::string ResidualAnalysisOptions::validate() const {
  if (!(min_cutoff_hz > 0 && max_cutoff_hz > min_cutoff_hz))
    return fmt::format("cutoff bounds must satisfy 0 < min < max, not {} and {} Hz", min_cutoff_hz, max_cutoff_hz);
  if (!(step_hz > 0)) return fmt::format("the grid step must be > 0, not {} Hz", step_hz);
  if (!(noise_from > 0 && noise_to > noise_from && noise_to < 0.5))
    return fmt::format("the noise region must satisfy 0 < from < to < 0.5 (of the sample rate), not {} and {}",
                       noise_from, noise_to);
  return {};
}

ResidualAnalysisResult residual_analysis(const Eigen::MatrixXd& signals, double fs, const ResidualAnalysisOptions& o) {
  if (const std::string e = o.validate(); !e.empty()) throw InputError("residual analysis", 0, e);
  if (!(fs > 0)) throw InputError("residual analysis", 0, fmt::format("the sample rate must be > 0, not {} Hz", fs));
  if (signals.rows() < 16)
    throw InputError("residual analysis", 0, fmt::format("{} samples: at least 16 are needed", signals.rows()));
  std::vector<Eigen::Index> cols;
  for (Eigen::Index c = 0; c < signals.cols(); ++c)
    if (signals.col(c).allFinite()) cols.push_back(c);
  if (cols.empty()) throw InputError("residual analysis", 0, "every signal has NaN samples");

  const double f_top = o.noise_to * fs;
  const int n = static_cast<int>(std::floor(f_top / o.step_hz));
  ResidualAnalysisResult r;
  r.cutoffs.resize(n);
  r.residuals.resize(n);
  const double count = static_cast<double>(signals.rows() * static_cast<Eigen::Index>(cols.size()));
  for (int k = 0; k < n; ++k) {
    const double f = (k + 1) * o.step_hz;
    ButterworthOptions bo;
    bo.order = 2;
    bo.sample_rate_hz = fs;
    bo.cutoff_hz = f;
    const Butterworth filter(bo);
    double sum = 0;
    for (Eigen::Index c : cols) sum += (signals.col(c) - filter.filtfilt(signals.col(c))).squaredNorm();
    r.cutoffs[k] = f;
    r.residuals[k] = std::sqrt(sum / count);
  }
  // the noise line, fitted to R² (white noise of variance σ² leaves R(f)² = σ² (1 − 2f/fs c)
  // above the signal's band: linear in f, where R itself is not), least squares over the
  // noise region; its intercept is σ²
  double sf = 0, sr = 0, sff = 0, sfr = 0;
  int m = 0;
  for (int k = 0; k < n; ++k) {
    if (r.cutoffs[k] < o.noise_from * fs) continue;
    const double r2 = r.residuals[k] * r.residuals[k];
    sf += r.cutoffs[k];
    sr += r2;
    sff += r.cutoffs[k] * r.cutoffs[k];
    sfr += r.cutoffs[k] * r2;
    ++m;
  }
  const double b = m > 1 ? (m * sfr - sf * sr) / (m * sff - sf * sf) : 0;
  r.noise_rms = std::sqrt(std::max(0.0, m > 0 ? (sr - b * sf) / m : r.residuals[n - 1] * r.residuals[n - 1]));
  r.cutoff_hz = o.max_cutoff_hz;
  r.clamped = true;
  for (int k = 0; k < n; ++k)
    if (r.residuals[k] <= r.noise_rms) {
      r.cutoff_hz = r.cutoffs[k];
      r.clamped = false;
      break;
    }
  if (r.cutoff_hz < o.min_cutoff_hz) {
    r.cutoff_hz = o.min_cutoff_hz;
    r.clamped = true;
  } else if (r.cutoff_hz > o.max_cutoff_hz) {
    r.cutoff_hz = o.max_cutoff_hz;
    r.clamped = true;
  }
  return r;
}

}  // namespace cohort
