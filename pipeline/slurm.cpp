#include "pipeline/slurm.hpp"

#include <fmt/format.h>

#include <array>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>

#include "model/error.hpp"
#include "pipeline/batch.hpp"
#include "pipeline/manifest.hpp"

namespace cohort {

namespace fs = std::filesystem;

bool slurm_shard(int& index, int& count) {
  const char* id = std::getenv("SLURM_ARRAY_TASK_ID");
  if (!id) return false;
  const char* cnt = std::getenv("SLURM_ARRAY_TASK_COUNT");
  const char* mn = std::getenv("SLURM_ARRAY_TASK_MIN");
  const char* mx = std::getenv("SLURM_ARRAY_TASK_MAX");
  const int i = std::atoi(id);
  const int lo = mn ? std::atoi(mn) : 0;
  if (cnt) count = std::atoi(cnt);
  else if (mx) count = std::atoi(mx) - lo + 1;
  else return false;
  index = i - lo;
  return count > 0 && index >= 0 && index < count;
}

namespace {

std::string run_capture(const std::string& cmd) {
  std::array<char, 512> buf{};
  std::string out;
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) throw InputError("sbatch", 0, "cannot run: " + cmd);
  while (fgets(buf.data(), buf.size(), p)) out += buf.data();
  const int rc = pclose(p);
  if (rc != 0) throw InputError("sbatch", 0, "'" + cmd + "' failed: " + out);
  while (!out.empty() && (out.back() == '\n' || out.back() == ' ')) out.pop_back();
  return out;
}

}  // namespace

SlurmScripts write_slurm_scripts(const std::string& manifest_path, const SlurmOptions& o) {
  if (o.array < 1) throw InputError(manifest_path, 0, "--array must be at least 1");
  const Manifest m = load_manifest(manifest_path);
  const fs::path manifest = fs::absolute(manifest_path);
  const fs::path dir = fs::absolute(m.output) / "slurm";
  fs::create_directories(dir);
  BatchOptions bo;
  const std::string db = fs::absolute(database_path(m, bo)).string();
  SlurmScripts s;
  s.array_script = (dir / "cohort-array.sh").string();
  s.merge_script = (dir / "cohort-merge.sh").string();
  {
    std::ofstream f(s.array_script);
    f << "#!/bin/bash\n"
      << "# cohort: " << m.name << ", " << o.array << " shards; each task runs its share of the subjects into\n"
      << "# its own database (SQLite over NFS is not safe for concurrent writers); cohort-merge.sh joins them.\n"
      << "#SBATCH --job-name=cohort-" << m.name << "\n"
      << "#SBATCH --array=0-" << o.array - 1 << "\n"
      << "#SBATCH --cpus-per-task=" << o.cpus << "\n"
      << "#SBATCH --time=" << o.time << "\n"
      << (o.partition.empty() ? "" : "#SBATCH --partition=" + o.partition + "\n")
      << "#SBATCH --output=" << (dir / "cohort-%A_%a.log").string() << "\n"
      << "set -euo pipefail\n"
      << o.cohort << " run " << manifest.string() << " --shard \"${SLURM_ARRAY_TASK_ID}/" << o.array
      << "\" --workers \"${SLURM_CPUS_PER_TASK:-" << o.cpus << "}\" --db " << db << " || [ $? -eq 1 ]\n";
  }
  {
    std::ofstream f(s.merge_script);
    f << "#!/bin/bash\n"
      << "#SBATCH --job-name=cohort-" << m.name << "-merge\n"
      << "#SBATCH --time=00:30:00\n"
      << (o.partition.empty() ? "" : "#SBATCH --partition=" + o.partition + "\n")
      << "#SBATCH --output=" << (dir / "cohort-merge-%j.log").string() << "\n"
      << "set -euo pipefail\n"
      << o.cohort << " merge " << db;
    for (int i = 0; i < o.array; ++i) f << " " << db << fmt::format(".shard-{}-of-{}", i, o.array);
    f << "\n" << o.cohort << " status " << db << "\n";
  }
  fs::permissions(s.array_script, fs::perms::owner_exec | fs::perms::group_exec, fs::perm_options::add);
  fs::permissions(s.merge_script, fs::perms::owner_exec | fs::perms::group_exec, fs::perm_options::add);
  if (o.submit) {
    s.array_job = run_capture("sbatch --parsable " + s.array_script);
    s.merge_job = run_capture("sbatch --parsable --dependency=afterany:" + s.array_job + " " + s.merge_script);
  }
  return s;
}

}  // namespace cohort
