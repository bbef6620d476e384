#pragma once
// `cohort merge DB SHARD_DB...`: joins shard databases (one per Slurm array task) into one.
// Idempotent: a shard merged twice changes nothing. Shards made under another parameter set or
// manifest than the target's are refused.
#include <string>
#include <vector>

namespace cohort {

struct MergeSummary {
  int shards = 0;
  int trial_runs_added = 0;
  int trial_runs_skipped = 0;  ///< already in the target, or superseded by the target's result
};

/// Merges the shards into `db` (created when absent); throws InputError naming the shard that
/// cannot be merged.
MergeSummary merge_databases(const std::string& db, const std::vector<std::string>& shards);

}  // namespace cohort
