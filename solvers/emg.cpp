// EMG processing and validation metrics; see emg.hpp for the definitions and their sources.
#include "solvers/emg.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "model/error.hpp"
#include "solvers/filter.hpp"

namespace cohort {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

std::string where(const Table& t) { return t.file.empty() ? std::string("EMG table") : t.file; }

// Pearson r of the pairs where both are finite; NaN when fewer than 3 or a series is constant.
double pearson(const Eigen::VectorXd& x, const Eigen::VectorXd& y, int* pairs = nullptr) {
  double sx = 0, sy = 0;
  int n = 0;
  for (Eigen::Index i = 0; i < x.size(); ++i)
    if (std::isfinite(x[i]) && std::isfinite(y[i])) {
      sx += x[i];
      sy += y[i];
      ++n;
    }
  if (pairs) *pairs = n;
  if (n < 3) return kNaN;
  const double mx = sx / n, my = sy / n;
  double sxy = 0, sxx = 0, syy = 0;
  for (Eigen::Index i = 0; i < x.size(); ++i)
    if (std::isfinite(x[i]) && std::isfinite(y[i])) {
      const double dx = x[i] - mx, dy = y[i] - my;
      sxy += dx * dy;
      sxx += dx * dx;
      syy += dy * dy;
    }
  if (!(sxx > 0) || !(syy > 0)) return kNaN;
  return sxy / std::sqrt(sxx * syy);
}

Butterworth design(FilterBand band, int order, double fs, double cutoff, double low = 0, double high = 0) {
  ButterworthOptions o;
  o.order = order;
  o.band = band;
  o.sample_rate_hz = fs;
  o.cutoff_hz = cutoff;
  o.low_hz = low;
  o.high_hz = high;
  return Butterworth(o);
}

// Share of the mean-removed energy above `edge_hz` (2nd-order zero-phase high-pass).
double hf_fraction(const Eigen::VectorXd& x, double fs, double edge_hz) {
  const Eigen::VectorXd centred = x.array() - x.mean();
  const double total = centred.squaredNorm();
  if (!(total > 0)) return 0;
  const Butterworth hp = design(FilterBand::highpass, 2, fs, edge_hz);
  return hp.filtfilt(centred).squaredNorm() / total;
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// options

std::string EmgProcessingOptions::validate() const {
  if (!(bandpass_low_hz > 0)) return fmt::format("EMG band-pass lower edge must be > 0 Hz (is {})", bandpass_low_hz);
  if (!(bandpass_high_hz > bandpass_low_hz))
    return fmt::format("EMG band-pass upper edge ({} Hz) must be above the lower edge ({} Hz)", bandpass_high_hz,
                       bandpass_low_hz);
  if (bandpass_order < 1 || bandpass_order > 12)
    return fmt::format("EMG band-pass order must be 1..12 (is {})", bandpass_order);
  if (!(max_bandpass_fraction > 0 && max_bandpass_fraction < 0.5))
    return fmt::format("EMG max_bandpass_fraction must be in (0, 0.5) (is {})", max_bandpass_fraction);
  if (!(envelope_cutoff_hz > 0)) return fmt::format("EMG envelope cutoff must be > 0 Hz (is {})", envelope_cutoff_hz);
  if (envelope_order < 1 || envelope_order > 12)
    return fmt::format("EMG envelope order must be 1..12 (is {})", envelope_order);
  if (!(negative_tolerance >= 0 && negative_tolerance < 1))
    return fmt::format("EMG negative_tolerance must be in [0, 1) (is {})", negative_tolerance);
  if (!(max_envelope_hf_fraction > 0 && max_envelope_hf_fraction < 1))
    return fmt::format("EMG max_envelope_hf_fraction must be in (0, 1) (is {})", max_envelope_hf_fraction);
  if (!(min_raw_rate_hz > 2 * bandpass_low_hz))
    return fmt::format("EMG min_raw_rate_hz ({} Hz) must exceed twice the band-pass lower edge ({} Hz)",
                       min_raw_rate_hz, bandpass_low_hz);
  if (!(declared_rate_hz >= 0)) return fmt::format("EMG declared rate must be >= 0 Hz (is {})", declared_rate_hz);
  if (!(rate_tolerance > 0 && rate_tolerance < 0.5))
    return fmt::format("EMG rate_tolerance must be in (0, 0.5) (is {})", rate_tolerance);
  return {};
}

std::string EmgDelayOptions::validate() const {
  if (!(delay_s >= 0) || !std::isfinite(delay_s)) return fmt::format("EMG delay must be >= 0 s (is {})", delay_s);
  if (!(max_delay_s >= 0) || !std::isfinite(max_delay_s))
    return fmt::format("EMG max_delay_s must be >= 0 s (is {})", max_delay_s);
  if (!(step_s >= 0)) return fmt::format("EMG delay step must be >= 0 s (is {})", step_s);
  return {};
}

std::string EmgMetricOptions::validate() const {
  if (!(max_lag_s >= 0) || !std::isfinite(max_lag_s)) return fmt::format("EMG max_lag_s must be >= 0 s (is {})", max_lag_s);
  if (!(onset_threshold > 0 && onset_threshold < 1))
    return fmt::format("EMG onset threshold must be in (0, 1) (is {})", onset_threshold);
  if (!(min_burst_s >= 0)) return fmt::format("EMG min_burst_s must be >= 0 s (is {})", min_burst_s);
  return {};
}

std::string EmgValidationOptions::validate() const {
  std::string m = delay.validate();
  return m.empty() ? metrics.validate() : m;
}

// ---------------------------------------------------------------------------------------------
// steps

Eigen::VectorXd emg_bandpass(const Eigen::VectorXd& x, double fs, double low_hz, double high_hz, int order) {
  return design(FilterBand::bandpass, order, fs, 0, low_hz, high_hz).filtfilt(x);
}

Eigen::VectorXd rectify(const Eigen::VectorXd& x) { return x.cwiseAbs(); }

Eigen::VectorXd emg_lowpass(const Eigen::VectorXd& x, double fs, double cutoff_hz, int order) {
  return design(FilterBand::lowpass, order, fs, cutoff_hz).filtfilt(x);
}

double sample_rate(const Eigen::VectorXd& time, double* step_spread) {
  if (step_spread) *step_spread = 0;
  const Eigen::Index n = time.size();
  if (n < 2) return 0;
  const double mean_dt = (time[n - 1] - time[0]) / static_cast<double>(n - 1);
  if (!(mean_dt > 0)) return 0;
  if (step_spread) {
    double worst = 0;
    for (Eigen::Index i = 1; i < n; ++i) worst = std::max(worst, std::abs(time[i] - time[i - 1] - mean_dt));
    *step_spread = worst / mean_dt;
  }
  return 1.0 / mean_dt;
}

// ---------------------------------------------------------------------------------------------
// processing

EmgProcessingResult process_emg(const Table& emg, const EmgProcessingOptions& options) {
  if (std::string m = options.validate(); !m.empty()) throw InputError(where(emg), 0, m);
  emg.check_shape();
  const Eigen::Index n = emg.rows();
  if (n < 2) throw InputError(where(emg), 0, fmt::format("EMG needs at least 2 rows (has {})", n));
  for (Eigen::Index i = 0; i < n; ++i) {
    if (!std::isfinite(emg.time[i]))
      throw InputError(where(emg), 0, fmt::format("EMG time of row {} is not finite", i + 1));
    if (i > 0 && !(emg.time[i] > emg.time[i - 1]))
      throw InputError(where(emg), 0,
                       fmt::format("EMG times must increase: row {} has t = {} after t = {}", i + 1, emg.time[i],
                                   emg.time[i - 1]));
  }

  EmgProcessingResult out;
  double spread = 0;
  const double fs = sample_rate(emg.time, &spread);
  out.sample_rate_hz = fs;
  if (options.declared_rate_hz > 0 && std::abs(fs / options.declared_rate_hz - 1) > options.rate_tolerance)
    throw InputError(where(emg), 0,
                     fmt::format("EMG rate {} Hz disagrees with the time column ({:.6g} Hz from {} rows over {} s)",
                                 options.declared_rate_hz, fs, n, emg.time[n - 1] - emg.time[0]));

  out.envelope = emg;
  out.envelope.warnings.clear();
  out.bandpass_low_hz = options.bandpass_low_hz;
  out.bandpass_high_hz = std::min(options.bandpass_high_hz, options.max_bandpass_fraction * fs);
  out.bandpass_clipped = out.bandpass_high_hz < options.bandpass_high_hz;

  // per channel: NaN check and the raw/envelope decision
  int raw_count = 0, env_count = 0;
  for (Eigen::Index j = 0; j < emg.cols(); ++j) {
    EmgChannelProcessing ch;
    ch.channel = emg.labels[static_cast<std::size_t>(j)];
    const auto col = emg.data.col(j);
    Eigen::Index bad = 0, first_bad = -1;
    for (Eigen::Index i = 0; i < n; ++i)
      if (!std::isfinite(col[i])) {
        if (first_bad < 0) first_bad = i;
        ++bad;
      }
    if (bad > 0) {
      ch.status = fmt::format("{} of {} samples are NaN or infinite (first at t = {} s)", bad, n, emg.time[first_bad]);
      out.channels.push_back(ch);
      continue;
    }
    if (options.input == EmgInputKind::raw) {
      ch.raw = true;
    } else if (options.input == EmgInputKind::envelope) {
      ch.raw = false;
    } else {
      const double peak = col.cwiseAbs().maxCoeff();
      if (col.minCoeff() < -options.negative_tolerance * peak) {
        ch.raw = true;
      } else if (fs < options.min_raw_rate_hz) {
        ch.raw = false;
      } else {
        ch.hf_fraction = hf_fraction(col, fs, options.bandpass_low_hz);
        ch.raw = ch.hf_fraction >= options.max_envelope_hf_fraction;
        if (ch.raw)
          out.warnings.push_back(fmt::format(
              "channel {} is non-negative but broadband ({:.0f} % of its energy above {} Hz): it looks rectified but "
              "not smoothed, and is processed as raw EMG",
              ch.channel, 100 * ch.hf_fraction, options.bandpass_low_hz));
      }
    }
    (ch.raw ? raw_count : env_count) += 1;
    out.channels.push_back(ch);
  }
  if (raw_count > 0 && env_count > 0)
    out.warnings.push_back(fmt::format("{} channels are raw EMG and {} already envelopes (taken as they are)",
                                       raw_count, env_count));

  // raw channels need a uniform rate high enough for the band-pass
  if (raw_count > 0) {
    if (spread > options.rate_tolerance)
      throw InputError(where(emg), 0,
                       fmt::format("raw EMG needs uniform time steps: steps differ from their mean {} s by up to "
                                   "{:.3g} %",
                                   1 / fs, 100 * spread));
    if (!(out.bandpass_high_hz > options.bandpass_low_hz))
      throw InputError(where(emg), 0,
                       fmt::format("EMG sampled at {:.6g} Hz is too slow for the {}-{} Hz band-pass (the upper edge "
                                   "must stay below {} x the rate)",
                                   fs, options.bandpass_low_hz, options.bandpass_high_hz,
                                   options.max_bandpass_fraction));
    if (!(options.envelope_cutoff_hz < 0.5 * fs))
      throw InputError(where(emg), 0,
                       fmt::format("EMG envelope cutoff {} Hz is not below half the rate ({:.6g} Hz)",
                                   options.envelope_cutoff_hz, fs));
    if (out.bandpass_clipped)
      out.warnings.push_back(fmt::format("band-pass upper edge lowered from {} Hz to {:.6g} Hz ({} x the rate "
                                         "{:.6g} Hz)",
                                         options.bandpass_high_hz, out.bandpass_high_hz,
                                         options.max_bandpass_fraction, fs));
  } else {
    out.bandpass_clipped = false;
    out.bandpass_high_hz = options.bandpass_high_hz;
  }

  // filters designed once for the table
  if (raw_count > 0) {
    const Butterworth bp = design(FilterBand::bandpass, options.bandpass_order, fs, 0, out.bandpass_low_hz,
                                  out.bandpass_high_hz);
    const Butterworth lp = design(FilterBand::lowpass, options.envelope_order, fs, options.envelope_cutoff_hz);
    for (Eigen::Index j = 0; j < emg.cols(); ++j) {
      const EmgChannelProcessing& ch = out.channels[static_cast<std::size_t>(j)];
      if (!ch.ok() || !ch.raw) continue;
      out.envelope.data.col(j) = lp.filtfilt(bp.filtfilt(emg.data.col(j)).cwiseAbs());
    }
  }
  for (Eigen::Index j = 0; j < emg.cols(); ++j)
    if (!out.channels[static_cast<std::size_t>(j)].ok()) out.envelope.data.col(j).setConstant(kNaN);
  return out;
}

// ---------------------------------------------------------------------------------------------
// normalisation

double EmgNormaliser::of(const std::string& label) const {
  for (std::size_t j = 0; j < labels.size(); ++j)
    if (labels[j] == label) return peak[static_cast<Eigen::Index>(j)];
  return kNaN;
}

EmgNormaliser emg_normaliser(const std::vector<const Table*>& envelopes) {
  EmgNormaliser out;
  std::vector<double> peaks;
  for (const Table* t : envelopes) {
    for (Eigen::Index j = 0; j < t->cols(); ++j) {
      const std::string& label = t->labels[static_cast<std::size_t>(j)];
      auto it = std::find(out.labels.begin(), out.labels.end(), label);
      std::size_t k = static_cast<std::size_t>(it - out.labels.begin());
      if (it == out.labels.end()) {
        out.labels.push_back(label);
        peaks.push_back(-std::numeric_limits<double>::infinity());
      }
      for (Eigen::Index i = 0; i < t->rows(); ++i) {
        const double v = t->data(i, j);
        if (std::isfinite(v)) peaks[k] = std::max(peaks[k], v);
      }
    }
  }
  out.peak.resize(static_cast<Eigen::Index>(peaks.size()));
  for (std::size_t k = 0; k < peaks.size(); ++k) {
    if (peaks[k] > 0) {
      out.peak[static_cast<Eigen::Index>(k)] = peaks[k];
      out.status.emplace_back();
    } else {
      out.peak[static_cast<Eigen::Index>(k)] = kNaN;
      out.status.push_back(std::isfinite(peaks[k])
                               ? fmt::format("channel {} never rises above 0 (peak {}): no normaliser", out.labels[k],
                                             peaks[k])
                               : fmt::format("channel {} has no finite sample: no normaliser", out.labels[k]));
    }
  }
  return out;
}

EmgNormaliser emg_normaliser(const Table& envelope) { return emg_normaliser(std::vector<const Table*>{&envelope}); }

Table normalise_emg(const Table& envelope, const EmgNormaliser& normaliser) {
  Table out = envelope;
  for (Eigen::Index j = 0; j < out.cols(); ++j) out.data.col(j) /= normaliser.of(out.labels[static_cast<std::size_t>(j)]);
  return out;
}

// ---------------------------------------------------------------------------------------------
// resampling and delay

Eigen::VectorXd resample_column(const Table& table, int col, const Eigen::VectorXd& times, double delay_s) {
  Eigen::VectorXd out(times.size());
  const Eigen::Index n = table.rows();
  const double* t = table.time.data();
  for (Eigen::Index i = 0; i < times.size(); ++i) {
    const double ti = times[i] - delay_s;
    if (n == 0 || !(ti >= t[0] && ti <= t[n - 1])) {
      out[i] = kNaN;
      continue;
    }
    // the interval [t[k], t[k+1]] holding ti
    Eigen::Index k = std::upper_bound(t, t + n, ti) - t - 1;
    k = std::clamp<Eigen::Index>(k, 0, std::max<Eigen::Index>(n - 2, 0));
    if (n == 1) {
      out[i] = table.data(0, col);
      continue;
    }
    const double w = (ti - t[k]) / (t[k + 1] - t[k]);
    const double a = table.data(k, col), b = table.data(k + 1, col);
    out[i] = w == 0 ? a : (w == 1 ? b : a + w * (b - a));
  }
  return out;
}

double estimate_delay(const Table& envelope, int col, const Eigen::VectorXd& times, const Eigen::VectorXd& activation,
                      const EmgDelayOptions& options, double* r_at_best) {
  double step = options.step_s;
  if (!(step > 0)) step = 1.0 / sample_rate(envelope.time);
  double best_d = kNaN, best_r = -std::numeric_limits<double>::infinity();
  if (std::isfinite(step) && step > 0 && envelope.rows() > 0) {
    const long steps = static_cast<long>(std::floor(options.max_delay_s / step + 1e-9));
    const double max_d = static_cast<double>(steps) * step;
    // the same times for every d: those where e(t - d) exists for all d in [0, max_d] (so that no
    // d wins by dropping frames at an end), unless that leaves fewer than 3
    Eigen::VectorXd a = activation;
    int common = 0;
    for (Eigen::Index i = 0; i < times.size(); ++i) {
      const bool inside = times[i] - max_d >= envelope.time[0] && times[i] <= envelope.time[envelope.rows() - 1];
      if (inside && std::isfinite(a[i])) ++common;
    }
    if (common >= 3)
      for (Eigen::Index i = 0; i < times.size(); ++i)
        if (!(times[i] - max_d >= envelope.time[0] && times[i] <= envelope.time[envelope.rows() - 1]))
          a[i] = kNaN;
    for (long k = 0; k <= steps; ++k) {
      const double d = static_cast<double>(k) * step;
      const double r = pearson(resample_column(envelope, col, times, d), a);
      if (std::isfinite(r) && r > best_r) {
        best_r = r;
        best_d = d;
      }
    }
  }
  if (r_at_best) *r_at_best = std::isfinite(best_d) ? best_r : kNaN;
  return best_d;
}

// ---------------------------------------------------------------------------------------------
// metrics

void first_burst(const Eigen::VectorXd& time, const Eigen::VectorXd& x, double threshold, double min_burst_s,
                 double& onset_s, double& offset_s) {
  onset_s = offset_s = kNaN;
  double peak = -std::numeric_limits<double>::infinity();
  for (Eigen::Index i = 0; i < x.size(); ++i)
    if (std::isfinite(x[i])) peak = std::max(peak, x[i]);
  if (!(peak > 0)) return;
  const double level = threshold * peak;
  Eigen::Index i = 0;
  const Eigen::Index n = x.size();
  while (i < n) {
    if (!(x[i] >= level)) {
      ++i;
      continue;
    }
    Eigen::Index j = i;
    while (j + 1 < n && x[j + 1] >= level) ++j;
    if (time[j] - time[i] >= min_burst_s * (1 - 1e-9)) {
      onset_s = time[i];
      offset_s = time[j];
      return;
    }
    i = j + 1;
  }
}

EmgMetrics compare_emg(const Eigen::VectorXd& time, const Eigen::VectorXd& emg, const Eigen::VectorXd& sim,
                       const EmgMetricOptions& options) {
  EmgMetrics m;
  if (time.size() != emg.size() || time.size() != sim.size()) {
    m.status = fmt::format("series of different lengths (time {}, EMG {}, activation {})", time.size(), emg.size(),
                           sim.size());
    return m;
  }
  // the common range where both are finite
  auto both = [&](Eigen::Index i) { return std::isfinite(emg[i]) && std::isfinite(sim[i]) && std::isfinite(time[i]); };
  Eigen::Index first = 0, last = time.size() - 1;
  while (first < time.size() && !both(first)) ++first;
  while (last >= first && !both(last)) --last;
  const Eigen::Index n = last - first + 1;
  if (n < 3) {
    m.status = fmt::format("only {} time(s) where both the EMG and the activation are defined (3 needed)",
                           std::max<Eigen::Index>(n, 0));
    return m;
  }
  for (Eigen::Index i = first; i <= last; ++i)
    if (!both(i)) {
      m.status = fmt::format("a NaN inside the compared range at t = {} s", time[i]);
      return m;
    }
  const Eigen::VectorXd t = time.segment(first, n), x = emg.segment(first, n), y = sim.segment(first, n);
  double spread = 0;
  const double rate = sample_rate(t, &spread);
  if (!(rate > 0) || spread > 0.01) {
    m.status = fmt::format("times are not uniformly spaced (steps differ from their mean by {:.3g} %)", 100 * spread);
    return m;
  }
  const double dt = 1 / rate;
  m.n = static_cast<int>(n);
  m.rmse = std::sqrt((y - x).squaredNorm() / static_cast<double>(n));

  const Eigen::VectorXd xc = x.array() - x.mean(), yc = y.array() - y.mean();
  const double norm = std::sqrt(xc.squaredNorm() * yc.squaredNorm());
  if (!(norm > 0)) {
    m.status = xc.squaredNorm() > 0 ? "the activation is constant: no correlation" : "the EMG is constant: no correlation";
  } else {
    m.r = xc.dot(yc) / norm;
    const Eigen::Index max_k = std::min<Eigen::Index>(
        n - 1, static_cast<Eigen::Index>(std::floor(options.max_lag_s / dt + 1e-9)));
    double best = -std::numeric_limits<double>::infinity();
    Eigen::Index best_k = 0;
    for (Eigen::Index k = -max_k; k <= max_k; ++k) {
      // c(k) = Σ_i xc_i yc_{i+k}
      const Eigen::Index len = n - std::abs(k);
      const double c = k >= 0 ? xc.head(len).dot(yc.tail(len)) : xc.tail(len).dot(yc.head(len));
      // the smallest |k| wins a tie
      if (c / norm > best + 1e-15 || (std::abs(c / norm - best) <= 1e-15 && std::abs(k) < std::abs(best_k))) {
        best = c / norm;
        best_k = k;
      }
    }
    m.xcorr_max = best;
    m.lag_s = static_cast<double>(best_k) * dt;
  }
  first_burst(t, x, options.onset_threshold, options.min_burst_s, m.emg_onset_s, m.emg_offset_s);
  first_burst(t, y, options.onset_threshold, options.min_burst_s, m.sim_onset_s, m.sim_offset_s);
  m.onset_diff_s = m.sim_onset_s - m.emg_onset_s;
  m.offset_diff_s = m.sim_offset_s - m.emg_offset_s;
  return m;
}

// ---------------------------------------------------------------------------------------------
// mapping and the validation of a trial

Eigen::VectorXd group_activation(const Table& activations, const std::vector<std::string>& muscles,
                                 std::string* status) {
  std::vector<int> cols;
  std::vector<std::string> missing;
  for (const std::string& m : muscles) {
    int c = activations.find(m, "activation");
    if (c < 0) c = activations.column(m);
    if (c < 0)
      missing.push_back(m);
    else
      cols.push_back(c);
  }
  std::string why;
  if (muscles.empty()) why = "no muscle named for the channel";
  if (!missing.empty()) {
    why = "no activation for muscle";
    why += missing.size() > 1 ? "s " : " ";
    for (std::size_t i = 0; i < missing.size(); ++i) why += (i ? ", " : "") + missing[i];
    if (!activations.file.empty()) why += " in " + activations.file;
  }
  if (status) *status = why;
  if (!why.empty()) return {};
  Eigen::VectorXd mean = Eigen::VectorXd::Zero(activations.rows());
  for (int c : cols) mean += activations.data.col(c);
  return mean / static_cast<double>(cols.size());
}

EmgValidationResult validate_emg(const Table& envelope, const EmgNormaliser& normaliser, const Table& activations,
                                 const std::vector<EmgChannelMapping>& mapping, const EmgValidationOptions& options) {
  if (std::string m = options.validate(); !m.empty()) throw InputError(where(envelope), 0, m);
  EmgValidationResult out;
  out.envelope.name = "emg_envelope";
  out.envelope.time = activations.time;
  out.envelope.data.resize(activations.rows(), 0);
  for (const EmgChannelMapping& entry : mapping) {
    EmgChannelValidation v;
    v.channel = entry.channel;
    for (std::size_t i = 0; i < entry.muscles.size(); ++i) v.muscle += (i ? "+" : "") + entry.muscles[i];
    Eigen::VectorXd e = Eigen::VectorXd::Constant(activations.rows(), kNaN);
    const int col = envelope.column(entry.channel);
    std::string muscle_status;
    const Eigen::VectorXd a = group_activation(activations, entry.muscles, &muscle_status);
    if (col < 0) {
      v.status = fmt::format("channel {} is not in the EMG data{}", entry.channel,
                             envelope.file.empty() ? std::string() : " (" + envelope.file + ")");
    } else if (!envelope.data.col(col).array().isFinite().any()) {
      v.status = fmt::format("channel {} has no valid sample (see its processing status)", entry.channel);
    } else if (const double peak = normaliser.of(entry.channel); !std::isfinite(peak)) {
      v.status = fmt::format("channel {} has no normaliser", entry.channel);
      for (std::size_t k = 0; k < normaliser.labels.size(); ++k)
        if (normaliser.labels[k] == entry.channel && !normaliser.status[k].empty()) v.status = normaliser.status[k];
    } else {
      v.delay_s = options.delay.delay_s;
      if (options.delay.mode == EmgDelayMode::estimate && muscle_status.empty()) {
        v.delay_s = estimate_delay(envelope, col, activations.time, a, options.delay);
        if (!std::isfinite(v.delay_s)) {
          v.status = "no delay could be estimated (the EMG and the activation hardly overlap or are constant)";
          v.delay_s = 0;
        }
      }
      e = resample_column(envelope, col, activations.time, v.delay_s) / peak;
    }
    if (v.status.empty()) v.status = muscle_status;
    if (v.status.empty()) {
      v.metrics = compare_emg(activations.time, e, a, options.metrics);
      v.status = v.metrics.status;
    }
    out.envelope.add_column(entry.channel, e);
    out.channels.push_back(std::move(v));
  }
  return out;
}

}  // namespace cohort
