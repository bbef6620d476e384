#pragma once
// Population statistics from a results database: quality pass rates and metric summaries
// (mean, sd, median, n) per metric, grouped by subject, trial, condition or muscle. When the
// emg_validation table has rows, the same summary of r, rmse, xcorr_max and lag_s (metrics
// emg_r, emg_rmse, emg_xcorr_max, emg_lag_s; pass and threshold empty) follows in the same
// table, grouped the same way (by muscle: the muscle).
#include <iosfwd>
#include <string>
#include <vector>

namespace cohort {

class Store;

/// Writes the statistics table; `by` is "", "subject", "trial", "condition" or "muscle".
/// Returns false (with a message in `err`) when the grouping is unknown or has no data.
/// `pass_only` leaves out the trials that fail any quality flag.
bool write_stats(Store& store, const std::string& by, bool csv, std::ostream& out, std::ostream& err,
                 bool pass_only = false);

/// Writes query results as an aligned table or CSV.
void write_rows(const std::vector<std::string>& columns, const std::vector<std::vector<std::string>>& rows, bool csv,
                std::ostream& out);

}  // namespace cohort
