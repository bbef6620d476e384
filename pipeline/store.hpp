#pragma once
// The results store (DESIGN.md §6): one SQLite database per experiment, WAL mode, one writer.
// A trial's status and every row of its results are written in one transaction, so a killed
// run leaves each trial either complete or absent. The schema is documented in README.md.
#include <sqlite3.h>

#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "solvers/table.hpp"

namespace cohort {

struct StageRecord {
  std::string stage;
  std::string status;  ///< done | failed | skipped
  int iterations = 0;
  double wall_s = 0;
  std::string message;
};

struct QualityRecord {
  std::string metric;
  double value = 0;
  double threshold = 0;
  bool pass = true;
};

struct SeriesRecord {
  std::string stage;
  std::string file;  ///< the file name the table is written as (ik.mot, id.sto, ...)
  Table table;
};

/// One row of emg_validation: a channel compared with its muscle (or muscles, joined by '+').
struct EmgValidationRecord {
  std::string muscle, channel;
  double r = 0, rmse = 0, xcorr_max = 0, lag_s = 0;
  int n = 0;
  /// the delay applied to the EMG, and the onset/offset differences (activation − EMG) of the
  /// first burst after it (s; NaN when a series has no burst)
  double delay_s = 0, onset_diff_s = 0, offset_diff_s = 0;
};

/// An automatic choice made for the trial (issue 11): what was chosen, its value, how.
struct ChoiceRecord {
  std::string name;  ///< e.g. filter.cutoff_hz
  double value = 0;
  std::string note;
};

/// Everything a finished (or failed) trial hands to the store.
struct TrialOutcome {
  bool ok = true;
  std::string stage;  ///< the stage that failed, or the last stage run
  std::string error;
  double wall_s = 0;
  std::vector<StageRecord> stages;
  std::vector<QualityRecord> quality;
  std::vector<SeriesRecord> series;
  std::vector<EmgValidationRecord> emg;
  std::vector<ChoiceRecord> choices;
  std::vector<std::string> warnings;
};

/// One line of `cohort status`.
struct TrialStatus {
  std::string subject, trial;
  std::string status;  ///< done | failed | running | pending
  std::string stage, error;
  double wall_s = 0;
  long long trial_run_id = 0;
  std::string parameter_sha256;
};

class Store {
 public:
  /// Opens (creating when `writable`) the database. Read-only opens refuse every write.
  Store(const std::string& path, bool writable);
  ~Store();
  Store(const Store&) = delete;
  Store& operator=(const Store&) = delete;
  const std::string& path() const { return path_; }

  // ---- writing (one writer; every call is serialized) ----
  long long parameter_set(const std::string& sha256, const std::string& toml);
  long long begin_run(long long parameter_set_id, const std::string& manifest_sha256, int workers,
                      const std::string& command);
  void finish_run(long long run_id);
  long long subject(const std::string& name, double mass_kg, double height_m, const std::string& model);
  long long trial(long long subject_id, const std::string& name, const std::string& inputs_sha256,
                  const std::map<std::string, std::string>& condition);
  /// Removes trial runs left 'running' by a process that died (they hold no result rows).
  int clear_stale_running();
  /// A 'running' row for a trial starting now.
  long long start_trial(long long trial_id, long long run_id, long long parameter_set_id,
                        const std::string& inputs_sha256);
  /// The trial's status and all its rows, in one transaction; earlier results of the same trial
  /// under the same parameter set are replaced (a trial is done exactly once per set).
  void finish_trial(long long trial_run_id, const TrialOutcome& outcome);

  // ---- reading ----
  /// Whether the trial is done under this parameter set with these inputs.
  bool is_done(long long trial_id, long long parameter_set_id, const std::string& inputs_sha256);
  /// The latest trial run of every trial (optionally only under one parameter set).
  std::vector<TrialStatus> status(std::optional<long long> parameter_set_id = std::nullopt);
  /// The tables of a trial's latest done run.
  std::vector<SeriesRecord> series(const std::string& subject, const std::string& trial);
  /// Runs a read-only query; column names and rows as text (NULL as "").
  void query(const std::string& sql, std::vector<std::string>& columns, std::vector<std::vector<std::string>>& rows);
  /// Seconds spent inside store calls since opening (for the benchmark's store share).
  double busy_seconds() const { return busy_; }

  sqlite3* handle() { return db_; }

 private:
  void exec(const std::string& sql);
  std::string path_;
  sqlite3* db_ = nullptr;
  bool writable_;
  std::recursive_mutex mutex_;
  double busy_ = 0;
};

/// The schema's CREATE statements (README documents them).
const char* store_schema();

}  // namespace cohort
