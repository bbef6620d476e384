#pragma once
// EMG processing and the validation of simulated muscle activations against EMG (issue 8).
//
// Processing of raw EMG, per channel (the usual surface-EMG chain; SENIAM recommendations,
// Merletti & Di Torino 1999 "Standards for reporting EMG data"; De Luca 1997, J Appl Biomech
// 13:135, for the 20-450 Hz band):
//   1. band-pass 20-450 Hz, Butterworth (order 4 as butter() counts it, i.e. 8 poles), run
//      forward and backward (zero phase, magnitude |H|²; Butterworth::filtfilt);
//   2. full-wave rectification |x|;
//   3. low-pass 6 Hz, Butterworth order 4, zero phase: the linear envelope.
// When the upper band edge is above max_bandpass_fraction (0.45) x the sample rate it is lowered
// to that and the result says so (EmgProcessingResult::bandpass_clipped, a warning).
//
// Already-processed envelopes (OpenSim/Moco's emg.sto, normalised to 1) are taken as they are.
// The input kind is declared (EmgInputKind::raw / envelope) or, with EmgInputKind::automatic,
// decided per channel by this rule:
//   - a channel whose minimum is below -negative_tolerance x its peak |value| is raw EMG
//     (raw EMG is bipolar, min ≈ -max; an envelope dips below 0 only by filter undershoot);
//   - otherwise, when the sample rate is below min_raw_rate_hz (100 Hz) it is an envelope (raw
//     EMG cannot be sampled that slowly);
//   - otherwise it is an envelope when the energy of its mean-removed signal above the band-pass
//     lower edge (20 Hz; measured as the energy left after a 2nd-order zero-phase Butterworth
//     high-pass there) is below max_envelope_hf_fraction (10 %) of the total, else raw (a
//     rectified but unsmoothed signal is non-negative and broadband: it is processed as raw and a
//     warning says so).
//
// Normalisation: the envelope of each channel divided by a per-channel normaliser, the peak of
// the envelope of an MVC trial when one is named, else the subject's peak over all its trials
// (emg_normaliser over one or several envelope tables).
//
// Electromechanical delay d: the EMG precedes the activation it drives, so the EMG envelope is
// compared as e(t - d). d is fixed (default 0 s) or estimated per channel as the d in
// [0, max_delay_s = 0.15 s] (steps of the EMG sample interval) that maximises the Pearson
// correlation between the simulated activation a(t) and e(t - d) on the simulation's times
// (every d scored on the same times, those where e(t - d) exists for the whole range). The
// metrics are then computed with that d on every time where e(t - d) exists.
//
// Metrics per channel (compare_emg, on common uniformly spaced times, both series finite):
//   r        Pearson correlation Σ(x-x̄)(y-ȳ) / sqrt(Σ(x-x̄)² Σ(y-ȳ)²), x = EMG, y = activation
//   rmse     sqrt(Σ(y-x)²/n)
//   xcorr    c(k) = Σ_i (x_i-x̄)(y_{i+k}-ȳ) / sqrt(Σ(x-x̄)² Σ(y-ȳ)²) over |k dt| <= max_lag_s
//            (MATLAB's xcorr(...,'coeff') of the mean-removed series, the "biased" form: the
//            sum runs over the overlap, the normaliser over the whole series; c(0) = r);
//            xcorr_max = max_k c(k), lag_s = k* dt: positive when the activation lags the EMG
//   onset/offset: on each series divided by its own peak, the first burst = the first run of
//            samples >= onset_threshold (0.2) lasting at least min_burst_s (0.03 s); onset =
//            time of its first sample, offset = time of its last; differences activation - EMG
//   n        the number of sample pairs.
//
// Every function here is pure (no state, safe from any thread). Bad input (a wrong sample rate,
// non-increasing times, an invalid option) is an InputError naming the table's file; per-channel
// trouble (NaN samples, a channel or muscle the mapping names but the data lacks, a channel
// without a positive peak) is a status string on that channel, and the other channels go on.
#include <Eigen/Core>
#include <limits>
#include <string>
#include <vector>

#include "solvers/table.hpp"

namespace cohort {

/// What an EMG table holds.
enum class EmgInputKind {
  automatic,  ///< decide per channel by the rule in the header comment (default)
  raw,        ///< raw EMG (volts or millivolts, bipolar): band-pass, rectify, low-pass
  envelope,   ///< already an envelope: taken as it is
};

struct EmgProcessingOptions {
  /// Raw, envelope or decided per channel. Default automatic.
  EmgInputKind input = EmgInputKind::automatic;
  /// Band-pass edges (Hz). Default 20 and 450.
  double bandpass_low_hz = 20, bandpass_high_hz = 450;
  /// Band-pass order as butter() counts it (2N poles). Default 4.
  int bandpass_order = 4;
  /// The upper edge is lowered to this fraction of the sample rate when above it (reported).
  /// Default 0.45; (0, 0.5).
  double max_bandpass_fraction = 0.45;
  /// Envelope low-pass cutoff (Hz) and order. Default 6 Hz, order 4.
  double envelope_cutoff_hz = 6;
  int envelope_order = 4;
  /// Detection rule (automatic input): the tolerated negative dip of an envelope, as a fraction
  /// of its peak (default 0.05); the largest fraction of energy above bandpass_low_hz an
  /// envelope has (default 0.1); the rate below which a non-negative channel is an envelope
  /// (Hz, default 100).
  double negative_tolerance = 0.05;
  double max_envelope_hf_fraction = 0.1;
  double min_raw_rate_hz = 100;
  /// The rate the data is said to have (Hz; a CSV's given rate, a header's); 0: none said. When
  /// given, the time column's rate must agree within rate_tolerance (relative, default 1 %).
  double declared_rate_hz = 0;
  /// Relative spread of time steps accepted as uniform, and agreement with declared_rate_hz.
  /// Default 0.01.
  double rate_tolerance = 0.01;
  /// Empty when the options make sense, else why not.
  std::string validate() const;
};

/// One channel's processing.
struct EmgChannelProcessing {
  std::string channel;
  /// "" when processed, else why not (NaN samples, ...); the envelope column is NaN then.
  std::string status;
  /// true: processed as raw EMG; false: taken as an envelope.
  bool raw = false;
  /// Share of the mean-removed energy above bandpass_low_hz (the detection statistic; NaN when
  /// not measured).
  double hf_fraction = std::numeric_limits<double>::quiet_NaN();
  bool ok() const { return status.empty(); }
};

struct EmgProcessingResult {
  /// The envelopes: the input's times and channel labels, not normalised. A channel that could
  /// not be processed is all NaN (its status says why).
  Table envelope;
  std::vector<EmgChannelProcessing> channels;
  /// Sample rate from the time column (Hz).
  double sample_rate_hz = 0;
  /// Band-pass edges used (Hz) and whether the upper edge was lowered (see the options).
  double bandpass_low_hz = 0, bandpass_high_hz = 0;
  bool bandpass_clipped = false;
  /// Clipped band, channels processed as raw that looked rectified, mixed raw/envelope channels.
  std::vector<std::string> warnings;
};

/// Processes every channel of `emg` (rows: time in s; columns: channels). InputError (naming
/// emg.file) when the options are invalid, the table has fewer than 2 rows, times do not
/// increase, a raw channel's time steps are not uniform, the time column disagrees with
/// declared_rate_hz, or the rate is too low for the band-pass of a raw channel.
EmgProcessingResult process_emg(const Table& emg, const EmgProcessingOptions& options = {});

// ---------------------------------------------------------------------------------------------
// The steps, for callers and tests (x sampled at sample_rate_hz)

/// Zero-phase Butterworth band-pass [low_hz, high_hz] of order `order` (butter() count).
Eigen::VectorXd emg_bandpass(const Eigen::VectorXd& x, double sample_rate_hz, double low_hz, double high_hz,
                             int order = 4);
/// |x| element-wise.
Eigen::VectorXd rectify(const Eigen::VectorXd& x);
/// Zero-phase Butterworth low-pass of order `order`.
Eigen::VectorXd emg_lowpass(const Eigen::VectorXd& x, double sample_rate_hz, double cutoff_hz, int order = 4);
/// The sample rate of a time column (1 / mean step, Hz) and the relative spread of its steps
/// max|dt - mean dt| / mean dt; rate 0 with fewer than 2 rows.
double sample_rate(const Eigen::VectorXd& time, double* step_spread = nullptr);

// ---------------------------------------------------------------------------------------------
// Normalisation

/// Per-channel normalisers: for each label (the union of the tables' labels, first-seen order)
/// the largest finite value over all tables that have it. A channel whose peak is not > 0 gets
/// NaN and a status.
struct EmgNormaliser {
  std::vector<std::string> labels;
  Eigen::VectorXd peak;
  /// One per label: "" or why there is no usable peak.
  std::vector<std::string> status;
  /// The peak of `label`, NaN when absent or unusable.
  double of(const std::string& label) const;
};
/// From an MVC trial's envelope (one table) or a subject's trials (several).
EmgNormaliser emg_normaliser(const std::vector<const Table*>& envelopes);
EmgNormaliser emg_normaliser(const Table& envelope);
/// The envelope with each column divided by its normaliser (NaN for channels it lacks).
Table normalise_emg(const Table& envelope, const EmgNormaliser& normaliser);

// ---------------------------------------------------------------------------------------------
// Resampling and delay

/// Linear interpolation of column `col` of `table` at each of `times` minus `delay_s`; NaN where
/// t - delay_s is outside the table's time range (or between NaN samples).
Eigen::VectorXd resample_column(const Table& table, int col, const Eigen::VectorXd& times, double delay_s = 0);

enum class EmgDelayMode { fixed, estimate };

struct EmgDelayOptions {
  /// Fixed (default) or estimated per channel.
  EmgDelayMode mode = EmgDelayMode::fixed;
  /// The fixed delay (s), >= 0. Default 0.
  double delay_s = 0;
  /// Estimation range [0, max_delay_s] (s). Default 0.15.
  double max_delay_s = 0.15;
  /// Estimation step (s); 0: the EMG table's sample interval. Default 0.
  double step_s = 0;
  std::string validate() const;
};

/// The d in [0, max_delay_s] maximising Pearson r between `activation` (at `times`) and column
/// `col` of `envelope` sampled at times - d. Every d is scored on the same times: those where
/// e(t - d) exists for all d of the range (when at least 3; else each d on its own pairs where
/// both are finite). NaN when fewer than 3 pairs at every d. `r_at_best`, when given, receives
/// that correlation (on those common times).
double estimate_delay(const Table& envelope, int col, const Eigen::VectorXd& times, const Eigen::VectorXd& activation,
                      const EmgDelayOptions& options, double* r_at_best = nullptr);

// ---------------------------------------------------------------------------------------------
// Metrics

struct EmgMetricOptions {
  /// Cross-correlation lags searched: |lag| <= max_lag_s (s). Default 0.2.
  double max_lag_s = 0.2;
  /// Onset/offset: fraction of each series' own peak (default 0.2) and the shortest burst (s,
  /// default 0.03).
  double onset_threshold = 0.2;
  double min_burst_s = 0.03;
  std::string validate() const;
};

struct EmgMetrics {
  /// "" when computed, else why not (too few samples, a constant series, ...).
  std::string status;
  int n = 0;
  double r = std::numeric_limits<double>::quiet_NaN();
  double rmse = std::numeric_limits<double>::quiet_NaN();
  double xcorr_max = std::numeric_limits<double>::quiet_NaN();
  double lag_s = std::numeric_limits<double>::quiet_NaN();
  /// First burst of each series (s; NaN when none) and the differences activation - EMG.
  double emg_onset_s = std::numeric_limits<double>::quiet_NaN();
  double emg_offset_s = std::numeric_limits<double>::quiet_NaN();
  double sim_onset_s = std::numeric_limits<double>::quiet_NaN();
  double sim_offset_s = std::numeric_limits<double>::quiet_NaN();
  double onset_diff_s = std::numeric_limits<double>::quiet_NaN();
  double offset_diff_s = std::numeric_limits<double>::quiet_NaN();
  bool ok() const { return status.empty(); }
};

/// Metrics between an EMG envelope `emg` and an activation `sim` at `time` (uniformly spaced
/// within 1 %). Pairs where either is not finite are dropped from the ends; a non-finite value
/// inside the common range is a status. Needs at least 3 pairs.
EmgMetrics compare_emg(const Eigen::VectorXd& time, const Eigen::VectorXd& emg, const Eigen::VectorXd& sim,
                       const EmgMetricOptions& options = {});

/// The first burst of `x` at `time` (see the header comment): onset and offset times, NaN when
/// there is none. The threshold is a fraction of x's own finite peak.
void first_burst(const Eigen::VectorXd& time, const Eigen::VectorXd& x, double threshold, double min_burst_s,
                 double& onset_s, double& offset_s);

// ---------------------------------------------------------------------------------------------
// Channels to muscles, and the whole validation of one trial

/// One EMG channel and the muscles it is compared with (their activations averaged).
struct EmgChannelMapping {
  std::string channel;
  std::vector<std::string> muscles;
};

/// The mean of the activations of `muscles` in `activations` (columns found by
/// Table::find(name, "activation"), else the bare label, as SO writes them). `status` gets ""
/// or the muscles that are missing (then the result is empty).
Eigen::VectorXd group_activation(const Table& activations, const std::vector<std::string>& muscles,
                                 std::string* status);

struct EmgValidationOptions {
  EmgDelayOptions delay;
  EmgMetricOptions metrics;
  std::string validate() const;
};

struct EmgChannelValidation {
  std::string channel;
  /// The muscles joined by '+' (the emg_validation table's `muscle`).
  std::string muscle;
  /// "" when the metrics were computed, else why not (the metrics are NaN then).
  std::string status;
  /// The delay applied (s).
  double delay_s = 0;
  EmgMetrics metrics;
  bool ok() const { return status.empty(); }
};

struct EmgValidationResult {
  /// The normalised, delayed envelopes of the mapped channels on the activations' times
  /// (emg_envelope.sto): one column per mapping entry, named by its channel (NaN where the EMG
  /// does not cover a time or the channel failed).
  Table envelope;
  std::vector<EmgChannelValidation> channels;
};

/// Validates one trial: for each mapping entry, the channel's envelope (from process_emg,
/// not normalised) divided by the normaliser, delayed, sampled at the activations' times, and
/// compared with the mean activation of its muscles. Missing channels/muscles, failed channels
/// and unusable normalisers are per-channel statuses. InputError for invalid options.
EmgValidationResult validate_emg(const Table& envelope, const EmgNormaliser& normaliser, const Table& activations,
                                 const std::vector<EmgChannelMapping>& mapping,
                                 const EmgValidationOptions& options = {});

}  // namespace cohort
