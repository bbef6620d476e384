#pragma once
// Filters and spline derivatives of time series, in two families:
//
// 1. OpenSim's own coordinate processing, reproduced step by step (opensim-core 4.x), so that
//    our inverse dynamics and static optimization see the very q, q̇, q̈ OpenSim's tools see:
//
//    InverseDynamicsTool::run (OpenSim/Tools/InverseDynamicsTool.cpp), when
//    lowpass_cutoff_frequency_for_coordinates >= 0:
//        storage.pad(storage.getSize()/2);       // Storage::pad -> Signal::Pad, time included
//        storage.lowpassIIR(cutoff);             // resamples first when the steps are uneven
//    then (always) GCVSplineSet(5, storage): one interpolating quintic GCVSpline per column
//    (error variance 0), and q, q̇, q̈ are the spline's value, 1st and 2nd derivative at the
//    times of the storage's rows from findIndex(start) to findIndex(end) (see below).
//
//    AnalyzeTool::loadStatesFromFile (OpenSim/Tools/AnalyzeTool.cpp, used by static
//    optimization) pads and filters the same way; SimbodyEngine::formCompleteStorages then
//    takes q at the rows as they are and u = d/dt of GCVSplineSet(5, q) at the rows, and
//    StaticOptimization::begin fits GCVSplineSet(5, states) again, so the target acceleration
//    is d/dt of a quintic spline through the u samples (not the 2nd derivative of the q spline).
//
//    Storage::lowpassIIR (OpenSim/Common/Storage.cpp): dt_min = smallest time step; when the
//    average step exceeds dt_min by more than machine epsilon, Storage::resample(dt_min, 5)
//    replaces the rows by a quintic GCVSplineSet evaluated at t = t_first, t_first + dt, ...
//    (accumulated in double, while t <= t_last). Then Signal::LowpassIIR on every column.
//
// 2. General-purpose Butterworth filters (EMG envelopes, marker or force smoothing): low-pass,
//    high-pass, band-pass and band-stop of any order, designed by the bilinear transform with
//    prewarped edges, run as second-order sections, once (causal) or forward and backward
//    (zero phase).
//
// Every function here is pure: no state, safe from any thread.
#include <Eigen/Core>
#include <complex>
#include <limits>
#include <string>
#include <vector>

#include "model/function.hpp"
#include "solvers/table.hpp"

namespace cohort {

// ---------------------------------------------------------------------------------------------
// OpenSim's signal primitives (OpenSim/Common/Signal.cpp)

/// Signal::Pad(int, Array<double>&): prepends and appends `n_pad` points by point reflection
/// about each end sample (keeps value and slope there):
///   y[i]           = 2 x[0]   - x[n_pad - i]      i = 0 .. n_pad-1
///   y[n_pad+n+k]   = 2 x[n-1] - x[n-2-k]          k = 0 .. n_pad-1
/// When n_pad >= n, it pads by n-1 and repeats on the padded signal until 2*n_pad points are
/// added, as OpenSim does. n_pad <= 0 returns x. Throws std::invalid_argument when n < 2 and
/// n_pad > 0 (OpenSim would loop forever there).
Eigen::VectorXd pad_signal(const Eigen::VectorXd& x, int n_pad);

/// Signal::LowpassIIR: OpenSim's 3rd-order Butterworth low-pass (bilinear transform with
/// prewarping, w_a = tan(pi*fc*dt)) run forward and then backward. Its initial conditions are
/// OpenSim's: each pass copies its first three input samples unfiltered and starts the
/// recursion at the fourth. `dt` is the sample interval (s), `cutoff_hz` the -3 dB frequency
/// of one pass (Hz); a cutoff at or above half the sample rate is lowered to 0.49/dt as OpenSim
/// does. 2*pi*fc is formed in long double, as OpenSim's SimTK_PI (a long double literal) makes
/// it on Linux. Signals shorter than 4 samples, dt <= 0 or a non-positive cutoff return x
/// unchanged (OpenSim refuses the first two; a cutoff of exactly 0 would make OpenSim's
/// recursion a quadratic extrapolation of the first three samples).
Eigen::VectorXd lowpass_iir(const Eigen::VectorXd& x, double dt, double cutoff_hz);

/// Signal::LowpassFIR (used by CMCTool/RRATool after Storage::pad(60)): a windowed-sinc FIR
/// low-pass of order `order` (2*order+1 taps, Hamming window, taps normalized to unit DC gain)
/// on the signal padded by `order` points (pad_signal). dt in s, cutoff in Hz. Returns x
/// unchanged when 2*order > x.size() (OpenSim refuses that too).
Eigen::VectorXd lowpass_fir(const Eigen::VectorXd& x, int order, double dt, double cutoff_hz);

// ---------------------------------------------------------------------------------------------
// OpenSim's Storage operations on a Table (OpenSim/Common/Storage.cpp, GCVSplineSet.cpp)

/// What a Storage-level operation did.
struct StorageFilterReport {
  enum class Status { Success, Failure };
  Status status = Status::Success;
  /// Why it failed (empty on success).
  std::string message;
  /// What OpenSim would have logged as a warning (cutoff lowered, resampling step clamped).
  std::vector<std::string> warnings;
  /// true when the rows were first resampled to a uniform step (Storage::resample).
  bool resampled = false;
  /// The sample interval the filter used (s): the smallest time step, or the clamped
  /// resampling step.
  double dt = 0;
  /// The cutoff the filter used (Hz), after OpenSim's 0.49*fs clamp.
  double cutoff_hz = 0;
  bool ok() const { return status == Status::Success; }
};

/// Storage::pad: pad_signal applied to the time column and to every data column. Everything
/// else of the table (labels, metadata) is kept.
Table pad_table(const Table& table, int n_pad);

/// Storage::resample(dt, degree): fits a GCVSplineSet(degree, error variance 0) to every
/// column and evaluates it at t = t_first, t_first + dt, t_first + 2 dt, ... (t accumulated
/// by repeated addition, as OpenSim does) while t <= t_last. When (t_last - t_first)/dt would
/// exceed 100000 samples, dt is raised to (t_last - t_first)/100000 (OpenSim's
/// MAX_RESAMPLE_SIZE). Returns the dt used (`dt_used`, when not null). The table needs at
/// least 2*half_order rows (6 for degree 5), strictly increasing times and finite values;
/// std::invalid_argument otherwise. A table of 0 or 1 rows is returned as is.
Table resample_table(const Table& table, double dt, int degree = 5, double* dt_used = nullptr);

/// Storage::lowpassIIR(cutoff) in place: resample_table(dt_min, 5) when the time steps are
/// uneven by more than machine epsilon, then lowpass_iir on every column with dt = dt_min.
/// Fails (table untouched) when dt_min < machine epsilon, fewer than 4 rows, or a resampling
/// that cannot be done.
StorageFilterReport lowpass_iir_table(Table& table, double cutoff_hz);

/// Storage::lowpassFIR(order, cutoff) in place: the same resampling rule, then lowpass_fir.
/// Fails when fewer than 2*order rows.
StorageFilterReport lowpass_fir_table(Table& table, int order, double cutoff_hz);

/// GCVSplineSet(degree, storage, error_variance): one OpenSim GCVSpline per column of `data`
/// (rows = time). degree odd 1..7 (OpenSim clamps half orders outside 1..4); error variance 0
/// is what every OpenSim tool uses: the splines interpolate. Throws std::invalid_argument on
/// too few rows, times not increasing, or values not finite.
std::vector<FunctionPtr> gcv_spline_set(const Eigen::VectorXd& time, const Eigen::MatrixXd& data,
                                        int degree = 5, double error_variance = 0);

/// Storage::findIndex(t): the last row whose time is <= t, or 0 when t precedes every row;
/// -1 for an empty time vector. (A NaN t gives the last row, as OpenSim's loop does.)
Eigen::Index find_index(const Eigen::VectorXd& time, double t);

// ---------------------------------------------------------------------------------------------
// Coordinates for inverse dynamics and static optimization, as OpenSim prepares them

/// How q̇ and q̈ come out of the splines.
enum class DerivativeScheme {
  /// InverseDynamicsTool: q, q̇, q̈ = value, 1st, 2nd derivative of the quintic spline of q.
  inverse_dynamics,
  /// AnalyzeTool + StaticOptimization: q = the (filtered) samples, q̇ = derivative of the
  /// quintic spline of q at the rows, q̈ = derivative of the quintic spline through those q̇
  /// samples. (OpenSim also assembles q and u against the model's constraints between the two
  /// fits; that needs the model and is the caller's step.)
  analyze_tool,
};

struct CoordinateFilterOptions {
  /// Low-pass cutoff of OpenSim's coordinate filter (Hz), the setup files'
  /// lowpass_cutoff_frequency_for_coordinates. Negative: no padding and no filtering (OpenSim's
  /// default, -1). 0 is refused: OpenSim filters at 0 too, with a degenerate filter whose
  /// output is the quadratic extrapolation of the first three samples.
  double lowpass_cutoff_hz = -1;
  /// Requested time range (s); the rows used are find_index(start) .. find_index(end) of the
  /// padded/filtered rows, which is what both tools do (InverseDynamicsTool's time_range,
  /// AnalyzeTool's initial_time/final_time). Default: the whole table. Note that OpenSim's
  /// default range (-inf, inf) with filtering then includes the padded rows; `clip_to_input`
  /// avoids that.
  double start_time = -std::numeric_limits<double>::infinity();
  double end_time = std::numeric_limits<double>::infinity();
  /// true: the range is first intersected with the input's own first..last time, so padded rows
  /// never appear. Default false (OpenSim's behaviour).
  bool clip_to_input = false;
  /// false (default, as OpenSim): evaluate at the times of the processed (padded, maybe
  /// resampled) rows in range — OpenSim's output times, e.g. -2.0000000500175e-07, 0.00833313,
  /// ... for a 120 Hz .mot filtered at 6 Hz. true: evaluate at the input table's own times
  /// within [start_time, end_time] instead.
  bool evaluate_at_input_times = false;
  /// Which tool's derivative path to reproduce. Default: inverse dynamics.
  DerivativeScheme scheme = DerivativeScheme::inverse_dynamics;
  /// Empty when the options make sense, else why not.
  std::string validate() const;
};

/// Coordinates and their derivatives at the evaluation times, in the input's units
/// (radians/metres in, rad, rad/s, rad/s² out).
struct SmoothedCoordinates {
  enum class Status { Success, Failure };
  Status status = Status::Success;
  /// Why it failed (empty on success).
  std::string message;
  /// What OpenSim would have warned about, and rows merged for repeated times.
  std::vector<std::string> warnings;
  /// The input's column labels, in order (every column is processed, as OpenSim does).
  std::vector<std::string> labels;
  /// Evaluation times (s), one per row of q, qd, qdd.
  Eigen::VectorXd time;
  /// rows x labels: value, first and second time derivative.
  Eigen::MatrixXd q, qd, qdd;

  // diagnostics
  /// Points added at each end by the padding (input rows / 2), 0 without filtering.
  int pad_rows = 0;
  /// Whether the padded rows were resampled to a uniform step before filtering.
  bool resampled = false;
  /// Sample interval (s) and cutoff (Hz) the filter used; 0 without filtering.
  double filter_dt = 0;
  double filter_cutoff_hz = 0;
  /// Rows of the processed storage the splines were fitted to.
  Eigen::Index fitted_rows = 0;
  bool ok() const { return status == Status::Success; }
};

/// OpenSim's coordinate pipeline on `coordinates` (values in radians/metres; every column is a
/// coordinate): drop rows that repeat the previous row's time (the later one wins, as
/// Storage::append does when reading a file), pad by rows/2 and low-pass when the cutoff is
/// positive (opensim_filtered_coordinates), fit quintic interpolating GCV splines to every
/// column, and evaluate them per `options.scheme`. Bad options, bad values (NaN, times not
/// increasing) or too few rows (a quintic spline needs 6) give a Failure status, never a throw.
SmoothedCoordinates prepare_coordinates(const Table& coordinates,
                                        const CoordinateFilterOptions& options = {});

/// The storage OpenSim fits its splines to: after the repeated-time merge, pad_table(rows/2)
/// and lowpass_iir_table(cutoff) when cutoff > 0, the merged input as is when cutoff <= 0.
/// The report says what was done; on failure the returned table is the merged input.
Table opensim_filtered_coordinates(const Table& coordinates, double lowpass_cutoff_hz,
                                   StorageFilterReport* report = nullptr);

// ---------------------------------------------------------------------------------------------
// Butterworth filters

enum class FilterBand { lowpass, highpass, bandpass, bandstop };

struct ButterworthOptions {
  /// Order N of the analog prototype (>= 1), as MATLAB's and SciPy's butter() count it: a
  /// low-/high-pass has N poles, a band-pass/band-stop 2N. Default 2.
  int order = 2;
  /// Which band passes. Default low-pass.
  FilterBand band = FilterBand::lowpass;
  /// Sample rate (Hz), > 0. No default: 0 is invalid.
  double sample_rate_hz = 0;
  /// Low-/high-pass: the cutoff (Hz), where one pass has gain 1/sqrt(2) (-3 dB);
  /// 0 < cutoff < sample_rate/2.
  double cutoff_hz = 0;
  /// Band-pass/band-stop: the lower and upper edge (Hz), each at gain 1/sqrt(2) per pass;
  /// 0 < low < high < sample_rate/2.
  double low_hz = 0, high_hz = 0;
  /// Empty when the options make sense, else why not.
  std::string validate() const;
};

/// One second-order section H(z) = (b0 + b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2).
struct Biquad {
  double b0 = 1, b1 = 0, b2 = 0, a1 = 0, a2 = 0;
};

/// A digital Butterworth filter. Design: analog prototype poles exp(i*pi*(2k+N+1)/(2N)),
/// edges prewarped (W = tan(pi*f/fs)), band transformation, bilinear map z = (1+s)/(1-s);
/// sections paired from conjugate poles, each scaled to unit gain at the pass-band reference
/// (DC, Nyquist, the band-pass centre 2*atan(sqrt(W1*W2)), DC for band-stop).
class Butterworth {
 public:
  /// Throws std::invalid_argument with options.validate()'s message when they are invalid.
  explicit Butterworth(const ButterworthOptions& options);

  const ButterworthOptions& options() const { return options_; }
  const std::vector<Biquad>& sections() const { return sections_; }
  /// The whole filter as one transfer function: b[0] + b[1] z^-1 + ..., a[0] = 1.
  Eigen::VectorXd numerator() const;
  Eigen::VectorXd denominator() const;
  /// H(e^{i 2 pi f / fs}) of one pass at frequency f (Hz).
  std::complex<double> response(double f_hz) const;
  /// |H| of one pass; filtfilt applies it squared.
  double magnitude(double f_hz) const;

  /// One causal pass from rest (zero initial state), sample by sample.
  Eigen::VectorXd filter(const Eigen::VectorXd& x) const;
  /// Zero-phase forward-backward filtering, as SciPy's sosfiltfilt does it: the signal is
  /// extended at each end by point reflection (pad_signal) of `pad` samples (negative: the
  /// default 3*(2*sections+1), less one per first-order section; clamped to x.size()-1), each
  /// pass starts from the sections' steady state for the first sample, and the extension is
  /// cut off again. Magnitude |H|², no phase shift.
  Eigen::VectorXd filtfilt(const Eigen::VectorXd& x, int pad = -1) const;

 private:
  ButterworthOptions options_;
  std::vector<Biquad> sections_;
};

}  // namespace cohort
