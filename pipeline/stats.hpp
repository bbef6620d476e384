#pragma once
// Population statistics from a results database: quality pass rates and metric summaries
// (mean, sd, median, n) per metric, grouped by subject, trial, condition or muscle.
#include <iosfwd>
#include <string>
#include <vector>

namespace cohort {

class Store;

/// Writes the statistics table; `by` is "", "subject", "trial", "condition" or "muscle".
/// Returns false (with a message in `err`) when the grouping is unknown or has no data.
bool write_stats(Store& store, const std::string& by, bool csv, std::ostream& out, std::ostream& err);

/// Writes query results as an aligned table or CSV.
void write_rows(const std::vector<std::string>& columns, const std::vector<std::vector<std::string>>& rows, bool csv,
                std::ostream& out);

}  // namespace cohort
