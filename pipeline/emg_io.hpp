#pragma once
// EMG files into a Table (solvers/table.hpp), for solvers/emg.hpp.
//
// Formats, chosen by extension:
//   .sto / .mot   OpenSim tables (pipeline/sto.hpp): time first, one column per channel
//                 (raw EMG, or envelopes such as Moco's emg.sto).
//   .csv / .txt   a header row naming the columns, then one row per sample. The separator is
//                 the one of ',', ';' and tab that the header holds most (',' on a tie). When the
//                 first label is time ("time", "t", "time_s", "time (s)", "time [s]", any case)
//                 that column is the time in seconds; otherwise every column is a channel and
//                 the rate must be given (EmgReadOptions::rate_hz): t = start_time_s + i / rate.
//                 Labels may be quoted ("..."); lines starting with '#' before the header are
//                 comments; an empty cell is NaN (the channel's status says so later).
// Checks, each an InputError naming the file and, where there is one, the line: no header row
// (the first line is all numbers), an empty or repeated label, a row with the wrong number of
// cells, a cell that is not a number, an empty time cell, times that do not increase, no rows,
// and a given rate (rate_hz, or a header key DataRate / rate / SampleRate / sample_rate /
// sampling_rate / AnalogRate of a .sto) that disagrees with the time column by more than 1 %.
#include <string>

#include "pipeline/table.hpp"

namespace cohort {

struct EmgReadOptions {
  /// Sample rate (Hz) of the file's rows; 0: not given. Needed by a CSV without a time column;
  /// checked against the time column otherwise.
  double rate_hz = 0;
  /// Time of the first row (s) when the time comes from rate_hz. Default 0.
  double start_time_s = 0;
};

/// Reads an EMG file (.sto, .mot, .csv, .txt). The table's `file` is `path`; a rate given or
/// read from the header is kept in metadata["DataRate"].
Table read_emg(const std::string& path, const EmgReadOptions& options = {});

/// Parses CSV text (see above); `path` names it in errors.
Table parse_emg_csv(const std::string& text, const std::string& path, const EmgReadOptions& options = {});

/// The rate a table's header states (metadata keys above, case-insensitive), 0 when none.
/// InputError when the value is not a positive number.
double declared_emg_rate(const Table& table);

}  // namespace cohort
