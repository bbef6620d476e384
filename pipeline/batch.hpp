#pragma once
// `cohort run` / `cohort rerun`: every selected trial of a manifest through the chain, in
// parallel workers (OpenMP threads over the trials, a dynamic schedule), each finished trial
// handed to the single store writer in one transaction. One failing trial never stops the
// others; results do not depend on the number of workers.
#include <iosfwd>
#include <optional>
#include <string>
#include <vector>

#include "pipeline/manifest.hpp"

namespace cohort {

struct BatchOptions {
  int workers = 0;    ///< 0: the number of cores
  std::string db;     ///< "" : <output>/results.db
  enum class Select { Pending, Failed, Named } select = Select::Pending;
  std::vector<std::string> trials;  ///< SUBJECT/TRIAL, for Select::Named
  std::optional<std::pair<int, int>> shard;  ///< I/N: this process's deterministic share of the subjects
  std::ostream* progress = nullptr;  ///< progress lines (nullptr: silent)
  bool terminal = false;             ///< one updating status line instead of plain lines
  std::string command;               ///< the command line, stored with the run
};

struct BatchSummary {
  int total = 0;    ///< trials in the manifest (this shard)
  int selected = 0; ///< trials run now
  int skipped = 0;  ///< already done under the same parameter set and inputs
  int done = 0, failed = 0;
  double wall_s = 0;
  double store_s = 0;  ///< time inside the store
  long long run_id = 0;
  std::string db;
  std::vector<std::string> failures;  ///< "S/T: stage: reason"
};

/// The database a manifest's run writes (`--db`, or <output>/results.db; with a shard,
/// <db>.shard-I-of-N).
std::string database_path(const Manifest& manifest, const BatchOptions& options);

/// Runs the selected trials; throws InputError when the output folder or the database cannot
/// be used (nothing is written then).
BatchSummary run_experiment(const Manifest& manifest, const BatchOptions& options);

/// The shard (0-based) a subject belongs to among `n` (a stable hash of its id).
int shard_of(const std::string& subject, int n);

}  // namespace cohort
