#pragma once
// `cohort report DB --out DIR`: a self-contained HTML report of a results database — one
// folder of static pages that open from disk (no script, no network, no server), every plot an
// inline SVG drawn by pipeline/svg.hpp.
//
//   index.html                 overview: trials by status, trust flags (the quality table's
//                              pass/fail per metric), run time per stage (stage_result),
//                              failed trials with their stage and reason, every trial
//   trials/<n>_<S>_<T>.html    one trial: its stages, flags (and failure); joint angles (ik.mot),
//                              joint moments and root residuals (id.sto), muscle activations of
//                              SO (so_activation.sto) and CMC (series of stage "cmc") against
//                              the EMG envelopes (emg_envelope.sto) with r and lag from
//                              emg_validation, marker errors over time (ik_marker_errors.sto)
//   population_<key>.html      per condition key: mean ± sd curves over the trials of each value
//                              of the key, time-normalised to 0–100 % of the trial (linear
//                              interpolation at 101 points; trials, not subject means); heat
//                              maps muscles × conditions of the mean SO activation and of EMG r
//
// Every trial's latest result is shown (a failed one with its reason); plotted series are
// those of its latest done result, as `cohort export` writes them.
#include <string>

namespace cohort {

class Store;

struct ReportOptions {
  std::string out_dir;  ///< created when absent; existing report pages are overwritten
};

struct ReportSummary {
  int trials = 0, failed = 0;
  int pages = 0, plots = 0;
  double wall_s = 0;
  std::string index;  ///< path of index.html
};

/// Writes the report. InputError when the folder cannot be written.
ReportSummary write_report(Store& store, const ReportOptions& options);

}  // namespace cohort
