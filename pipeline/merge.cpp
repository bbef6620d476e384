#include "pipeline/merge.hpp"

#include <fmt/format.h>
#include <sqlite3.h>

#include <filesystem>

#include "model/error.hpp"
#include "pipeline/store.hpp"

namespace cohort {

namespace {

void exec(sqlite3* db, const std::string& sql) {
  char* err = nullptr;
  if (sqlite3_exec(db, sql.c_str(), nullptr, nullptr, &err) != SQLITE_OK) {
    const std::string msg = err ? err : "unknown error";
    sqlite3_free(err);
    throw std::runtime_error("SQLite: " + msg);
  }
}

std::string one(sqlite3* db, const std::string& sql) {
  sqlite3_stmt* s = nullptr;
  std::string out;
  if (sqlite3_prepare_v2(db, sql.c_str(), -1, &s, nullptr) != SQLITE_OK)
    throw std::runtime_error(std::string("SQLite: ") + sqlite3_errmsg(db));
  if (sqlite3_step(s) == SQLITE_ROW && sqlite3_column_text(s, 0))
    out = reinterpret_cast<const char*>(sqlite3_column_text(s, 0));
  sqlite3_finalize(s);
  return out;
}

std::string quote(const std::string& s) {
  std::string o = "'";
  for (char c : s) {
    if (c == '\'') o += '\'';
    o += c;
  }
  return o + "'";
}

}  // namespace

MergeSummary merge_databases(const std::string& db_path, const std::vector<std::string>& shards) {
  MergeSummary sum;
  { Store create(db_path, true); }  // the schema
  sqlite3* db = nullptr;
  if (sqlite3_open_v2(db_path.c_str(), &db, SQLITE_OPEN_READWRITE, nullptr) != SQLITE_OK)
    throw InputError(db_path, 0, "cannot open the target database");
  sqlite3_busy_timeout(db, 10000);
  try {
    for (const auto& shard : shards) {
      if (!std::filesystem::exists(shard)) throw InputError(shard, 0, "the shard database does not exist");
      exec(db, "ATTACH DATABASE " + quote(shard) + " AS s");
      try {
        // one experiment, one parameter set: the shard's must match the target's
        const std::string s_pairs = one(db, "SELECT COUNT(DISTINCT p.sha256 || r.manifest_sha256) FROM s.run r JOIN s.parameter_set p ON p.id = r.parameter_set_id");
        const std::string s_key = one(db, "SELECT p.sha256 || ' ' || r.manifest_sha256 FROM s.run r JOIN s.parameter_set p ON p.id = r.parameter_set_id ORDER BY r.id LIMIT 1");
        const std::string t_key = one(db, "SELECT p.sha256 || ' ' || r.manifest_sha256 FROM run r JOIN parameter_set p ON p.id = r.parameter_set_id ORDER BY r.id LIMIT 1");
        if (s_key.empty()) throw InputError(shard, 0, "the shard holds no run");
        if (s_pairs != "1")
          throw InputError(shard, 0, "the shard holds runs under several parameter sets or manifests; merge shards of one experiment run");
        if (!t_key.empty() && t_key != s_key)
          throw InputError(shard, 0, fmt::format("the shard was made under another parameter set or manifest than {} "
                                                 "(shard: {}; target: {}); merge only shards of the same run",
                                                 db_path, s_key, t_key));
        exec(db, "BEGIN IMMEDIATE");
        exec(db, "INSERT OR IGNORE INTO parameter_set(sha256, toml) SELECT sha256, toml FROM s.parameter_set");
        // runs: the same run (started, host, command) is copied once
        exec(db, "INSERT INTO run(parameter_set_id, manifest_sha256, version, started, finished, host, workers, command) "
                 "SELECT (SELECT id FROM parameter_set WHERE sha256 = sp.sha256), r.manifest_sha256, r.version, r.started, "
                 "r.finished, r.host, r.workers, r.command FROM s.run r JOIN s.parameter_set sp ON sp.id = r.parameter_set_id "
                 "WHERE NOT EXISTS (SELECT 1 FROM run t WHERE t.started = r.started AND t.host IS r.host AND t.command IS r.command "
                 "AND t.manifest_sha256 = r.manifest_sha256)");
        exec(db, "INSERT INTO subject(name, mass_kg, height_m, model) SELECT name, mass_kg, height_m, model FROM s.subject WHERE true "
                 "ON CONFLICT(name) DO UPDATE SET mass_kg = excluded.mass_kg, height_m = excluded.height_m, model = excluded.model");
        exec(db, "INSERT INTO trial(subject_id, name, inputs_sha256) SELECT (SELECT id FROM subject WHERE name = ss.name), st.name, "
                 "st.inputs_sha256 FROM s.trial st JOIN s.subject ss ON ss.id = st.subject_id WHERE true "
                 "ON CONFLICT(subject_id, name) DO UPDATE SET inputs_sha256 = excluded.inputs_sha256");
        exec(db, "INSERT OR REPLACE INTO trial_condition(trial_id, key, value) SELECT (SELECT t.id FROM trial t JOIN subject u ON "
                 "u.id = t.subject_id WHERE u.name = ss.name AND t.name = st.name), c.key, c.value FROM s.trial_condition c "
                 "JOIN s.trial st ON st.id = c.trial_id JOIN s.subject ss ON ss.id = st.subject_id");
        // finished trial runs not yet in the target, with a map from shard ids to new ids
        exec(db, "CREATE TEMP TABLE IF NOT EXISTS idmap(old INTEGER PRIMARY KEY, new INTEGER)");
        exec(db, "DELETE FROM idmap");
        sqlite3_stmt* q = nullptr;
        sqlite3_prepare_v2(db,
                           "SELECT tr.id, (SELECT t.id FROM trial t JOIN subject u ON u.id = t.subject_id WHERE u.name = ss.name AND t.name = st.name), "
                           "(SELECT id FROM run x WHERE x.started = r.started AND x.host IS r.host AND x.command IS r.command AND x.manifest_sha256 = r.manifest_sha256), "
                           "(SELECT id FROM parameter_set WHERE sha256 = sp.sha256), tr.inputs_sha256, tr.status, tr.stage, tr.error, tr.wall_s, tr.finished "
                           "FROM s.trial_run tr JOIN s.trial st ON st.id = tr.trial_id JOIN s.subject ss ON ss.id = st.subject_id "
                           "JOIN s.run r ON r.id = tr.run_id JOIN s.parameter_set sp ON sp.id = tr.parameter_set_id WHERE tr.status IN ('done', 'failed')",
                           -1, &q, nullptr);
        while (sqlite3_step(q) == SQLITE_ROW) {
          const long long old = sqlite3_column_int64(q, 0), trial = sqlite3_column_int64(q, 1), run = sqlite3_column_int64(q, 2),
                          ps = sqlite3_column_int64(q, 3);
          auto txt = [&](int c) { return sqlite3_column_text(q, c) ? quote(reinterpret_cast<const char*>(sqlite3_column_text(q, c))) : std::string("NULL"); };
          const std::string inputs = txt(4), status = txt(5);
          // already there (the same trial, set, inputs and outcome): skip
          if (one(db, fmt::format("SELECT COUNT(*) FROM trial_run WHERE trial_id = {} AND parameter_set_id = {} AND inputs_sha256 = {} "
                                  "AND status = {} AND finished IS {}", trial, ps, inputs, status, txt(9))) != "0") {
            ++sum.trial_runs_skipped;
            continue;
          }
          // a trial has one result per parameter set. For the same inputs a done result replaces a
          // failed one (the rerun of a failed trial) and a failure never replaces a done result
          // (an older shard merged again after the rerun's); otherwise the newer result wins
          {
            const std::string t_status = one(db, fmt::format("SELECT status FROM trial_run WHERE trial_id = {} AND parameter_set_id = {} "
                                                             "ORDER BY id DESC LIMIT 1", trial, ps));
            if (!t_status.empty()) {
              const std::string cond = fmt::format("trial_id = {} AND parameter_set_id = {}", trial, ps);
              const std::string t_inputs = one(db, "SELECT inputs_sha256 FROM trial_run WHERE " + cond + " ORDER BY id DESC LIMIT 1");
              const std::string t_finished = one(db, "SELECT finished FROM trial_run WHERE " + cond + " ORDER BY id DESC LIMIT 1");
              auto col = [&](int c) { return sqlite3_column_text(q, c) ? std::string(reinterpret_cast<const char*>(sqlite3_column_text(q, c))) : std::string(); };
              const std::string s_status = col(5), s_inputs = col(4), s_finished = col(9);
              bool take;
              if (s_inputs == t_inputs && t_status == "done" && s_status == "failed") take = false;
              else if (s_inputs == t_inputs && t_status == "failed" && s_status == "done") take = true;
              // finished times have a resolution of one second: on a tie, a done result wins
              else take = s_finished > t_finished || (s_finished == t_finished && s_status == "done" && t_status != "done");
              if (!take) {
                ++sum.trial_runs_skipped;
                continue;
              }
            }
          }
          exec(db, fmt::format("DELETE FROM series WHERE trial_run_id IN (SELECT id FROM trial_run WHERE trial_id = {0} AND parameter_set_id = {1});"
                               "DELETE FROM quality WHERE trial_run_id IN (SELECT id FROM trial_run WHERE trial_id = {0} AND parameter_set_id = {1});"
                               "DELETE FROM stage_result WHERE trial_run_id IN (SELECT id FROM trial_run WHERE trial_id = {0} AND parameter_set_id = {1});"
                               "DELETE FROM emg_validation WHERE trial_run_id IN (SELECT id FROM trial_run WHERE trial_id = {0} AND parameter_set_id = {1});"
                               "DELETE FROM choice WHERE trial_run_id IN (SELECT id FROM trial_run WHERE trial_id = {0} AND parameter_set_id = {1});"
                               "DELETE FROM trial_run WHERE trial_id = {0} AND parameter_set_id = {1}",
                               trial, ps));
          exec(db, fmt::format("INSERT INTO trial_run(trial_id, run_id, parameter_set_id, inputs_sha256, status, stage, error, wall_s, finished) "
                               "VALUES({}, {}, {}, {}, {}, {}, {}, {}, {})",
                               trial, run, ps, inputs, status, txt(6), txt(7),
                               sqlite3_column_type(q, 8) == SQLITE_NULL ? std::string("NULL")
                                                                         : fmt::format("{:.17g}", sqlite3_column_double(q, 8)),
                               txt(9)));
          exec(db, fmt::format("INSERT INTO idmap(old, new) VALUES({}, {})", old, sqlite3_last_insert_rowid(db)));
          ++sum.trial_runs_added;
        }
        sqlite3_finalize(q);
        for (const char* t : {"stage_result", "quality", "emg_validation", "choice", "series"}) {
          const std::string cols = std::string(t) == "stage_result" ? "stage, status, iterations, wall_s, message"
                                   : std::string(t) == "quality"    ? "metric, value, threshold, pass"
                                   : std::string(t) == "emg_validation"
                                       ? "muscle, channel, r, rmse, xcorr_max, lag_s, n, delay_s, onset_diff_s, offset_diff_s"
                                   : std::string(t) == "choice" ? "name, value, note"
                                                                : "stage, file, name, in_degrees, labels, header, rows, cols, time, data";
          exec(db, fmt::format("INSERT INTO {0}(trial_run_id, {1}) SELECT m.new, {1} FROM s.{0} x JOIN idmap m ON m.old = x.trial_run_id", t, cols));
        }
        exec(db, "COMMIT");
      } catch (...) {
        sqlite3_exec(db, "ROLLBACK", nullptr, nullptr, nullptr);
        sqlite3_exec(db, "DETACH DATABASE s", nullptr, nullptr, nullptr);
        throw;
      }
      exec(db, "DETACH DATABASE s");
      ++sum.shards;
    }
  } catch (const InputError&) {
    sqlite3_close(db);
    throw;
  } catch (const std::exception& e) {
    sqlite3_close(db);
    throw InputError(db_path, 0, e.what());
  }
  sqlite3_close(db);
  return sum;
}

}  // namespace cohort
