#pragma once
// `cohort slurm MANIFEST --array N`: the job-array script that runs the experiment as N shards
// on a Slurm cluster (each task `cohort run --shard I/N` into its own database) and the merge
// job that depends on it. With `submit`, both are submitted with sbatch.
// With `failed`: the scripts that rerun only the trials whose latest result in the (merged)
// database failed, spread over the array tasks (each `cohort rerun --trial ...` into its own
// database), and the merge job that joins those into the merged database.
#include <string>
#include <vector>

namespace cohort {

struct SlurmOptions {
  int array = 1;              ///< number of array tasks (shards)
  std::string partition;      ///< --partition ("" = the cluster's default)
  std::string time = "02:00:00";  ///< --time per task
  int cpus = 2;               ///< --cpus-per-task (= --workers of each task)
  std::string cohort = "cohort";  ///< the cohort command on the cluster's nodes
  bool submit = false;
  bool failed = false;        ///< rerun only the failed trials of `db`
  std::string db;             ///< with `failed`: the merged database ("" = the manifest's results.db)
};

struct SlurmScripts {
  std::string array_script, merge_script;  ///< paths written
  std::string array_job, merge_job;        ///< job ids when submitted
  std::vector<std::string> trials;         ///< with `failed`: SUBJECT/TRIAL of every trial rerun
  int tasks = 0;                           ///< array tasks written (with `failed`: at most one per trial)
};

/// Writes the scripts under <output>/slurm/ (and submits them with `submit`). With `failed` and
/// no failed trial in the database, writes nothing and returns no trials.
SlurmScripts write_slurm_scripts(const std::string& manifest, const SlurmOptions& options);

/// The trials of the manifest whose latest result in `db`, under the manifest's parameter set,
/// failed (SUBJECT/TRIAL, in manifest order).
std::vector<std::string> failed_trials(const std::string& manifest, const std::string& db);

/// --shard auto: the array task's index and count from SLURM_ARRAY_TASK_ID and
/// SLURM_ARRAY_TASK_COUNT (or SLURM_ARRAY_TASK_MIN/MAX); false outside an array task.
bool slurm_shard(int& index, int& count);

}  // namespace cohort
