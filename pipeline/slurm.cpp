#include "pipeline/slurm.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <array>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>

#include "model/error.hpp"
#include "pipeline/batch.hpp"
#include "pipeline/manifest.hpp"
#include "pipeline/store.hpp"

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

// one shell word
std::string sh_quote(const std::string& s) {
  std::string o = "'";
  for (char c : s) o += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return o + "'";
}

std::vector<std::string> failed_in(const Manifest& m, const std::string& db) {
  if (!fs::exists(db)) throw InputError(db, 0, "the results database does not exist (give the merged database with --db)");
  Store store(db, false);
  std::vector<std::string> cols;
  std::vector<std::vector<std::string>> rows;
  store.query("SELECT id FROM parameter_set WHERE sha256 = '" + m.parameters.sha256() + "'", cols, rows);
  std::vector<std::string> out;
  if (rows.empty()) return out;  // nothing ran under this parameter set yet: nothing failed
  std::map<std::string, std::string> latest;
  for (const auto& st : store.status(std::stoll(rows[0][0]))) latest[st.subject + "/" + st.trial] = st.status;
  for (const auto& t : m.trials)
    if (const auto it = latest.find(t.key()); it != latest.end() && it->second == "failed") out.push_back(t.key());
  return out;
}

// --failed: the failed trials spread round-robin over at most `array` tasks, each rerunning its
// share into <db>.rerun-I-of-N; the merge job joins those into <db>
SlurmScripts write_rerun_scripts(const Manifest& m, const fs::path& manifest, const fs::path& dir, const SlurmOptions& o) {
  const std::string db = fs::absolute(o.db.empty() ? database_path(m, BatchOptions{}) : o.db).string();
  SlurmScripts s;
  s.trials = failed_in(m, db);
  if (s.trials.empty()) return s;
  const int n = std::min<int>(o.array, static_cast<int>(s.trials.size()));
  s.tasks = n;
  s.array_script = (dir / "cohort-rerun-array.sh").string();
  s.merge_script = (dir / "cohort-rerun-merge.sh").string();
  {
    std::ofstream f(dir / "failed-trials.txt");
    for (const auto& t : s.trials) f << t << "\n";
  }
  auto task_db = [&](const std::string& index) { return db + ".rerun-" + index + "-of-" + std::to_string(n); };
  {
    std::ofstream f(s.array_script);
    f << "#!/bin/bash\n"
      << "# cohort: " << m.name << ", rerun of the " << s.trials.size() << " trials that failed in " << db << " (listed in\n"
      << "# failed-trials.txt), over " << n << " tasks; each task reruns its share into its own database,\n"
      << "# cohort-rerun-merge.sh joins them into " << db << ".\n"
      << "#SBATCH --job-name=cohort-" << m.name << "-rerun\n"
      << "#SBATCH --array=0-" << n - 1 << "\n"
      << "#SBATCH --cpus-per-task=" << o.cpus << "\n"
      << "#SBATCH --time=" << o.time << "\n"
      << (o.partition.empty() ? "" : "#SBATCH --partition=" + o.partition + "\n")
      << "#SBATCH --output=" << (dir / "cohort-rerun-%A_%a.log").string() << "\n"
      << "set -euo pipefail\n"
      << "case \"${SLURM_ARRAY_TASK_ID}\" in\n";
    for (int i = 0; i < n; ++i) {
      f << "  " << i << ") trials=(";
      for (std::size_t k = i; k < s.trials.size(); k += n) f << (k == static_cast<std::size_t>(i) ? "" : " ") << "--trial " << sh_quote(s.trials[k]);
      f << ") ;;\n";
    }
    f << "  *) echo \"no trials for array task ${SLURM_ARRAY_TASK_ID}\" >&2; exit 2 ;;\n"
      << "esac\n"
      << o.cohort << " rerun " << manifest.string() << " \"${trials[@]}\" --workers \"${SLURM_CPUS_PER_TASK:-" << o.cpus
      << "}\" --db " << task_db("${SLURM_ARRAY_TASK_ID}") << " || [ $? -eq 1 ]\n";
  }
  {
    std::ofstream f(s.merge_script);
    f << "#!/bin/bash\n"
      << "#SBATCH --job-name=cohort-" << m.name << "-rerun-merge\n"
      << "#SBATCH --time=00:30:00\n"
      << (o.partition.empty() ? "" : "#SBATCH --partition=" + o.partition + "\n")
      << "#SBATCH --output=" << (dir / "cohort-rerun-merge-%j.log").string() << "\n"
      << "set -euo pipefail\n"
      << o.cohort << " merge " << db;
    for (int i = 0; i < n; ++i) f << " " << task_db(std::to_string(i));
    f << "\n" << o.cohort << " status " << db << "\n";
  }
  return s;
}

// the whole experiment as `array` shards into <db>.shard-I-of-N, and the merge job
SlurmScripts write_run_scripts(const Manifest& m, const fs::path& manifest, const fs::path& dir, const SlurmOptions& o) {
  const std::string db = fs::absolute(database_path(m, BatchOptions{})).string();
  SlurmScripts s;
  s.tasks = o.array;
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
  return s;
}

}  // namespace

std::vector<std::string> failed_trials(const std::string& manifest, const std::string& db) {
  return failed_in(load_manifest(manifest), db);
}

SlurmScripts write_slurm_scripts(const std::string& manifest_path, const SlurmOptions& o) {
  if (o.array < 1) throw InputError(manifest_path, 0, "--array must be at least 1");
  const Manifest m = load_manifest(manifest_path);
  const fs::path manifest = fs::absolute(manifest_path);
  const fs::path dir = fs::absolute(m.output) / "slurm";
  fs::create_directories(dir);
  if (!o.failed && !o.db.empty()) throw InputError(manifest_path, 0, "--db goes with --failed (the merged database to rerun from)");
  SlurmScripts s;
  if (o.failed) {
    s = write_rerun_scripts(m, manifest, dir, o);
    if (s.trials.empty()) return s;
  } else {
    s = write_run_scripts(m, manifest, dir, o);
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
