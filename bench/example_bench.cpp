// Issue 8 benchmark (a plain timing program): the bundled example experiment end to end —
// generating it (cohort synth: forward simulations) and running the whole chain on it
// (cohort run) — with the time per trial and per stage from the results database.
// Prints Markdown.
//   example_bench MODEL [SUBJECTS] [WORKERS]
#include <sqlite3.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <string>

#include "pipeline/batch.hpp"
#include "pipeline/manifest.hpp"
#include "pipeline/synth.hpp"

namespace fs = std::filesystem;
using namespace cohort;

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: example_bench MODEL [SUBJECTS] [WORKERS]\n");
    return 2;
  }
  const int subjects = argc > 2 ? std::atoi(argv[2]) : 4;
  const int workers = argc > 3 ? std::atoi(argv[3]) : 2;
  const fs::path dir = fs::temp_directory_path() / ("cohort_example_bench_" + std::to_string(::getpid()));
  SynthOptions so;
  so.model = argv[1];
  so.folder = dir.string();
  so.subjects = subjects;
  const auto t0 = std::chrono::steady_clock::now();
  const SynthSummary s = synthesize_example(so);
  const double synth_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

  const Manifest m = load_manifest(s.manifest);
  BatchOptions bo;
  bo.workers = workers;
  const BatchSummary b = run_experiment(m, bo);

  std::printf("| what | figure |\n|---|---|\n");
  std::printf("| experiment | %d subjects, %d trials (%.1f s of motion each; markers 100 Hz, EMG 1 kHz x 8 channels) |\n",
              s.subjects, s.trials, so.duration_s);
  std::printf("| `cohort synth` (forward simulations, trials in parallel) | %.2f s (%.0f ms per trial) |\n", synth_s,
              1000 * synth_s / s.trials);
  std::printf("| `cohort run`, %d workers, whole chain | %.2f s (%d done, %d failed; store %.3f s) |\n", workers, b.wall_s,
              b.done, b.failed, b.store_s);
  sqlite3* db = nullptr;
  sqlite3_open_v2(b.db.c_str(), &db, SQLITE_OPEN_READONLY, nullptr);
  sqlite3_stmt* st = nullptr;
  sqlite3_prepare_v2(db,
                     "SELECT stage, COUNT(*), AVG(wall_s), MAX(wall_s) FROM stage_result GROUP BY stage ORDER BY "
                     "CASE stage WHEN 'scale' THEN 0 WHEN 'ik' THEN 1 WHEN 'id' THEN 2 WHEN 'so' THEN 3 ELSE 4 END",
                     -1, &st, nullptr);
  while (sqlite3_step(st) == SQLITE_ROW)
    std::printf("| stage %s, per trial | mean %.1f ms, max %.1f ms (n = %d) |\n", sqlite3_column_text(st, 0),
                1000 * sqlite3_column_double(st, 2), 1000 * sqlite3_column_double(st, 3), sqlite3_column_int(st, 1));
  sqlite3_finalize(st);
  sqlite3_prepare_v2(db, "SELECT AVG(wall_s), MAX(wall_s) FROM trial_run WHERE status = 'done'", -1, &st, nullptr);
  if (sqlite3_step(st) == SQLITE_ROW)
    std::printf("| a trial, all its stages | mean %.1f ms, max %.1f ms |\n", 1000 * sqlite3_column_double(st, 0),
                1000 * sqlite3_column_double(st, 1));
  sqlite3_finalize(st);
  sqlite3_close(db);
  fs::remove_all(dir);
  return b.failed == 0 ? 0 : 1;
}
