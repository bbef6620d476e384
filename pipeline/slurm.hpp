#pragma once
// `cohort slurm MANIFEST --array N`: the job-array script that runs the experiment as N shards
// on a Slurm cluster (each task `cohort run --shard I/N` into its own database) and the merge
// job that depends on it. With `submit`, both are submitted with sbatch.
#include <string>

namespace cohort {

struct SlurmOptions {
  int array = 1;              ///< number of array tasks (shards)
  std::string partition;      ///< --partition ("" = the cluster's default)
  std::string time = "02:00:00";  ///< --time per task
  int cpus = 2;               ///< --cpus-per-task (= --workers of each task)
  std::string cohort = "cohort";  ///< the cohort command on the cluster's nodes
  bool submit = false;
};

struct SlurmScripts {
  std::string array_script, merge_script;  ///< paths written
  std::string array_job, merge_job;        ///< job ids when submitted
};

SlurmScripts write_slurm_scripts(const std::string& manifest, const SlurmOptions& options);

/// --shard auto: the array task's index and count from SLURM_ARRAY_TASK_ID and
/// SLURM_ARRAY_TASK_COUNT (or SLURM_ARRAY_TASK_MIN/MAX); false outside an array task.
bool slurm_shard(int& index, int& count);

}  // namespace cohort
