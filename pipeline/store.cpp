#include "pipeline/store.hpp"

#include <fmt/format.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstring>
#include <ctime>
#include <map>
#include <mutex>

#include "model/error.hpp"

namespace cohort {

const char* store_schema() {
  return R"sql(
CREATE TABLE IF NOT EXISTS meta(key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS parameter_set(
  id INTEGER PRIMARY KEY, sha256 TEXT NOT NULL UNIQUE, toml TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS run(
  id INTEGER PRIMARY KEY, parameter_set_id INTEGER NOT NULL REFERENCES parameter_set(id),
  manifest_sha256 TEXT NOT NULL, version TEXT NOT NULL, started TEXT NOT NULL, finished TEXT,
  host TEXT, workers INTEGER, command TEXT);
CREATE TABLE IF NOT EXISTS subject(
  id INTEGER PRIMARY KEY, name TEXT NOT NULL UNIQUE, mass_kg REAL, height_m REAL, model TEXT);
CREATE TABLE IF NOT EXISTS trial(
  id INTEGER PRIMARY KEY, subject_id INTEGER NOT NULL REFERENCES subject(id), name TEXT NOT NULL,
  inputs_sha256 TEXT NOT NULL, UNIQUE(subject_id, name));
CREATE TABLE IF NOT EXISTS trial_condition(
  trial_id INTEGER NOT NULL REFERENCES trial(id), key TEXT NOT NULL, value TEXT NOT NULL,
  PRIMARY KEY(trial_id, key));
CREATE TABLE IF NOT EXISTS trial_run(
  id INTEGER PRIMARY KEY, trial_id INTEGER NOT NULL REFERENCES trial(id),
  run_id INTEGER NOT NULL REFERENCES run(id), parameter_set_id INTEGER NOT NULL REFERENCES parameter_set(id),
  inputs_sha256 TEXT NOT NULL,
  status TEXT NOT NULL CHECK(status IN ('pending','running','done','failed')),
  stage TEXT, error TEXT, wall_s REAL, finished TEXT);
CREATE INDEX IF NOT EXISTS trial_run_by_trial ON trial_run(trial_id, parameter_set_id);
CREATE TABLE IF NOT EXISTS stage_result(
  trial_run_id INTEGER NOT NULL REFERENCES trial_run(id), stage TEXT NOT NULL, status TEXT NOT NULL,
  iterations INTEGER, wall_s REAL, message TEXT, PRIMARY KEY(trial_run_id, stage));
CREATE TABLE IF NOT EXISTS quality(
  trial_run_id INTEGER NOT NULL REFERENCES trial_run(id), metric TEXT NOT NULL, value REAL,
  threshold REAL, pass INTEGER, PRIMARY KEY(trial_run_id, metric));
CREATE TABLE IF NOT EXISTS emg_validation(
  trial_run_id INTEGER NOT NULL REFERENCES trial_run(id), muscle TEXT NOT NULL, channel TEXT NOT NULL,
  r REAL, rmse REAL, xcorr_max REAL, lag_s REAL, n INTEGER, delay_s REAL, onset_diff_s REAL, offset_diff_s REAL,
  PRIMARY KEY(trial_run_id, channel));
CREATE TABLE IF NOT EXISTS choice(
  trial_run_id INTEGER NOT NULL REFERENCES trial_run(id), name TEXT NOT NULL, value REAL, note TEXT,
  PRIMARY KEY(trial_run_id, name));
CREATE TABLE IF NOT EXISTS series(
  trial_run_id INTEGER NOT NULL REFERENCES trial_run(id), stage TEXT NOT NULL, file TEXT NOT NULL,
  name TEXT NOT NULL, in_degrees INTEGER NOT NULL, labels TEXT NOT NULL, header TEXT NOT NULL,
  rows INTEGER NOT NULL, cols INTEGER NOT NULL, time BLOB NOT NULL, data BLOB NOT NULL,
  PRIMARY KEY(trial_run_id, file));
)sql";
}

namespace {

std::string now_iso() {
  const std::time_t t = std::time(nullptr);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&t));
  return buf;
}

// RAII statement
// prepared statements, kept per connection and reused (the writer runs the same few
// statements for every trial)
std::map<std::pair<sqlite3*, std::string>, sqlite3_stmt*>& statement_cache() {
  static std::map<std::pair<sqlite3*, std::string>, sqlite3_stmt*> cache;
  return cache;
}
std::mutex& statement_cache_mutex() {
  static std::mutex m;
  return m;
}

class Stmt {
 public:
  Stmt(sqlite3* db, const char* sql) : db_(db) {
    {
      std::lock_guard<std::mutex> lock(statement_cache_mutex());
      auto& cache = statement_cache();
      auto it = cache.find({db, sql});
      if (it != cache.end()) {
        s_ = it->second;
        cache.erase(it);  // checked out: nobody else uses it meanwhile
      }
    }
    if (!s_ && sqlite3_prepare_v2(db, sql, -1, &s_, nullptr) != SQLITE_OK)
      throw std::runtime_error(std::string("SQLite: ") + sqlite3_errmsg(db) + " in: " + sql);
    sql_ = sql;
  }
  ~Stmt() {
    sqlite3_reset(s_);
    sqlite3_clear_bindings(s_);
    std::lock_guard<std::mutex> lock(statement_cache_mutex());
    auto& cache = statement_cache();
    if (!cache.emplace(std::make_pair(db_, sql_), s_).second) sqlite3_finalize(s_);
  }
  Stmt& bind(int i, long long v) { sqlite3_bind_int64(s_, i, v); return *this; }
  Stmt& bind(int i, int v) { sqlite3_bind_int64(s_, i, v); return *this; }
  Stmt& bind(int i, double v) {
    if (std::isnan(v)) sqlite3_bind_null(s_, i);
    else sqlite3_bind_double(s_, i, v);
    return *this;
  }
  Stmt& bind(int i, const std::string& v) { sqlite3_bind_text(s_, i, v.c_str(), static_cast<int>(v.size()), SQLITE_TRANSIENT); return *this; }
  Stmt& blob(int i, const void* p, std::size_t n) { sqlite3_bind_blob(s_, i, p, static_cast<int>(n), SQLITE_TRANSIENT); return *this; }
  bool step() {
    const int rc = sqlite3_step(s_);
    if (rc == SQLITE_ROW) return true;
    if (rc == SQLITE_DONE) return false;
    throw std::runtime_error(std::string("SQLite: ") + sqlite3_errmsg(db_));
  }
  void run() {
    step();
    sqlite3_reset(s_);
  }
  long long i64(int c) { return sqlite3_column_int64(s_, c); }
  double f64(int c) { return sqlite3_column_double(s_, c); }
  std::string text(int c) {
    const unsigned char* t = sqlite3_column_text(s_, c);
    return t ? reinterpret_cast<const char*>(t) : "";
  }
  const void* blob_data(int c) { return sqlite3_column_blob(s_, c); }
  int blob_size(int c) { return sqlite3_column_bytes(s_, c); }
  sqlite3_stmt* raw() { return s_; }

 private:
  sqlite3* db_;
  sqlite3_stmt* s_ = nullptr;
  std::string sql_;
};

void forget_statements(sqlite3* db) {
  std::lock_guard<std::mutex> lock(statement_cache_mutex());
  auto& cache = statement_cache();
  for (auto it = cache.begin(); it != cache.end();) {
    if (it->first.first == db) {
      sqlite3_finalize(it->second);
      it = cache.erase(it);
    } else {
      ++it;
    }
  }
}

class Timer {
 public:
  explicit Timer(double& acc) : acc_(acc), t0_(std::chrono::steady_clock::now()) {}
  ~Timer() { acc_ += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0_).count(); }

 private:
  double& acc_;
  std::chrono::steady_clock::time_point t0_;
};

std::string join(const std::vector<std::string>& v, char sep) {
  std::string s;
  for (std::size_t i = 0; i < v.size(); ++i) {
    if (i) s.push_back(sep);
    s += v[i];
  }
  return s;
}

std::vector<std::string> split(const std::string& s, char sep) {
  std::vector<std::string> out;
  if (s.empty()) return out;
  std::size_t b = 0;
  for (std::size_t i = 0; i <= s.size(); ++i)
    if (i == s.size() || s[i] == sep) {
      out.push_back(s.substr(b, i - b));
      b = i + 1;
    }
  return out;
}

}  // namespace

Store::Store(const std::string& path, bool writable) : path_(path), writable_(writable) {
  const int flags = writable ? (SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE) : SQLITE_OPEN_READONLY;
  if (sqlite3_open_v2(path.c_str(), &db_, flags | SQLITE_OPEN_FULLMUTEX, nullptr) != SQLITE_OK) {
    const std::string msg = db_ ? sqlite3_errmsg(db_) : "out of memory";
    sqlite3_close(db_);
    db_ = nullptr;
    throw InputError(path, 0, std::string("cannot open the results database ") +
                                  (writable ? "for writing" : "for reading") + ": " + msg);
  }
  sqlite3_busy_timeout(db_, 10000);
  try {
    if (writable) {
      exec("PRAGMA journal_mode=WAL");
      exec("PRAGMA synchronous=NORMAL");
      exec("PRAGMA foreign_keys=ON");
      exec(std::string("BEGIN IMMEDIATE;") + store_schema() +
           "INSERT OR IGNORE INTO meta(key, value) VALUES('schema_version', '1'); COMMIT;");
    } else {
      // a database whose writer has created the file but not yet committed the schema reads
      // as empty: the schema is made in the connection's temp database (it shadows nothing
      // that exists)
      std::vector<std::string> cols;
      std::vector<std::vector<std::string>> rows;
      query("SELECT COUNT(*) FROM sqlite_master WHERE type = 'table' AND name = 'trial_run'", cols, rows);
      if (rows.empty() || rows[0][0] == "0") {
        std::string schema = store_schema();
        for (std::size_t at = 0; (at = schema.find("CREATE TABLE ", at)) != std::string::npos; at += 18)
          schema.replace(at, 13, "CREATE TEMP TABLE ");
        exec(schema);
      }
      exec("PRAGMA query_only=ON");
    }
  } catch (const std::exception& e) {
    forget_statements(db_);
    sqlite3_close(db_);
    db_ = nullptr;
    throw InputError(path, 0, std::string("cannot use the results database: ") + e.what());
  }
}

Store::~Store() {
  if (db_) {
    forget_statements(db_);
    sqlite3_close(db_);
  }
}

void Store::exec(const std::string& sql) {
  char* err = nullptr;
  if (sqlite3_exec(db_, sql.c_str(), nullptr, nullptr, &err) != SQLITE_OK) {
    const std::string msg = err ? err : "unknown error";
    sqlite3_free(err);
    throw std::runtime_error("SQLite: " + msg);
  }
}

long long Store::parameter_set(const std::string& sha, const std::string& toml) {
  std::lock_guard<std::recursive_mutex> lock(mutex_);
  Timer t(busy_);
  Stmt(db_, "INSERT OR IGNORE INTO parameter_set(sha256, toml) VALUES(?, ?)").bind(1, sha).bind(2, toml).run();
  Stmt q(db_, "SELECT id FROM parameter_set WHERE sha256 = ?");
  q.bind(1, sha);
  q.step();
  return q.i64(0);
}

long long Store::begin_run(long long ps, const std::string& manifest_sha, int workers, const std::string& command) {
  std::lock_guard<std::recursive_mutex> lock(mutex_);
  Timer t(busy_);
  char host[256] = {0};
  gethostname(host, sizeof host - 1);
  Stmt(db_, "INSERT INTO run(parameter_set_id, manifest_sha256, version, started, host, workers, command) "
            "VALUES(?, ?, ?, ?, ?, ?, ?)")
      .bind(1, ps).bind(2, manifest_sha).bind(3, std::string(COHORT_VERSION)).bind(4, now_iso())
      .bind(5, std::string(host)).bind(6, workers).bind(7, command).run();
  return sqlite3_last_insert_rowid(db_);
}

void Store::finish_run(long long run_id) {
  std::lock_guard<std::recursive_mutex> lock(mutex_);
  Timer t(busy_);
  Stmt(db_, "UPDATE run SET finished = ? WHERE id = ?").bind(1, now_iso()).bind(2, run_id).run();
}

long long Store::subject(const std::string& name, double mass, double height, const std::string& model) {
  std::lock_guard<std::recursive_mutex> lock(mutex_);
  Timer t(busy_);
  Stmt(db_, "INSERT INTO subject(name, mass_kg, height_m, model) VALUES(?, ?, ?, ?) "
            "ON CONFLICT(name) DO UPDATE SET mass_kg = excluded.mass_kg, height_m = excluded.height_m, model = excluded.model")
      .bind(1, name).bind(2, mass).bind(3, height).bind(4, model).run();
  Stmt q(db_, "SELECT id FROM subject WHERE name = ?");
  q.bind(1, name);
  q.step();
  return q.i64(0);
}

long long Store::trial(long long subject_id, const std::string& name, const std::string& inputs,
                       const std::map<std::string, std::string>& condition) {
  std::lock_guard<std::recursive_mutex> lock(mutex_);
  Timer t(busy_);
  exec("SAVEPOINT trial_upsert");
  try {
    Stmt(db_, "INSERT INTO trial(subject_id, name, inputs_sha256) VALUES(?, ?, ?) "
              "ON CONFLICT(subject_id, name) DO UPDATE SET inputs_sha256 = excluded.inputs_sha256")
        .bind(1, subject_id).bind(2, name).bind(3, inputs).run();
    Stmt q(db_, "SELECT id FROM trial WHERE subject_id = ? AND name = ?");
    q.bind(1, subject_id).bind(2, name);
    q.step();
    const long long id = q.i64(0);
    Stmt(db_, "DELETE FROM trial_condition WHERE trial_id = ?").bind(1, id).run();
    Stmt ins(db_, "INSERT INTO trial_condition(trial_id, key, value) VALUES(?, ?, ?)");
    for (const auto& [k, v] : condition) ins.bind(1, id).bind(2, k).bind(3, v).run();
    exec("RELEASE trial_upsert");
    return id;
  } catch (...) {
    exec("ROLLBACK TO trial_upsert; RELEASE trial_upsert");
    throw;
  }
}

int Store::clear_stale_running() {
  std::lock_guard<std::recursive_mutex> lock(mutex_);
  Timer t(busy_);
  exec("BEGIN IMMEDIATE");
  try {
    // a 'running' row holds no results (they come with the final status), so removing it
    // loses nothing
    exec("DELETE FROM stage_result WHERE trial_run_id IN (SELECT id FROM trial_run WHERE status = 'running')");
    exec("DELETE FROM trial_run WHERE status = 'running'");
    const int n = sqlite3_changes(db_);
    exec("COMMIT");
    return n;
  } catch (...) {
    exec("ROLLBACK");
    throw;
  }
}

long long Store::start_trial(long long trial_id, long long run_id, long long ps, const std::string& inputs) {
  std::lock_guard<std::recursive_mutex> lock(mutex_);
  Timer t(busy_);
  Stmt(db_, "INSERT INTO trial_run(trial_id, run_id, parameter_set_id, inputs_sha256, status) VALUES(?, ?, ?, ?, 'running')")
      .bind(1, trial_id).bind(2, run_id).bind(3, ps).bind(4, inputs).run();
  return sqlite3_last_insert_rowid(db_);
}

void Store::finish_trial(long long trial_run_id, const TrialOutcome& o) {
  std::lock_guard<std::recursive_mutex> lock(mutex_);
  Timer t(busy_);
  exec("BEGIN IMMEDIATE");
  try {
    // earlier results of this trial under the same parameter set are superseded
    const char* old =
        "SELECT id FROM trial_run WHERE id <> ?1 AND trial_id = (SELECT trial_id FROM trial_run WHERE id = ?1) "
        "AND parameter_set_id = (SELECT parameter_set_id FROM trial_run WHERE id = ?1)";
    for (const char* table : {"stage_result", "quality", "emg_validation", "choice", "series"}) {
      const std::string sql = fmt::format("DELETE FROM {} WHERE trial_run_id IN ({})", table, old);
      Stmt(db_, sql.c_str()).bind(1, trial_run_id).run();
    }
    Stmt(db_, (std::string("DELETE FROM trial_run WHERE id IN (") + old + ")").c_str()).bind(1, trial_run_id).run();
    Stmt(db_, "UPDATE trial_run SET status = ?, stage = ?, error = ?, wall_s = ?, finished = ? WHERE id = ?")
        .bind(1, std::string(o.ok ? "done" : "failed")).bind(2, o.stage).bind(3, o.error).bind(4, o.wall_s)
        .bind(5, now_iso()).bind(6, trial_run_id).run();
    Stmt st(db_, "INSERT OR REPLACE INTO stage_result(trial_run_id, stage, status, iterations, wall_s, message) VALUES(?, ?, ?, ?, ?, ?)");
    for (const auto& s : o.stages)
      st.bind(1, trial_run_id).bind(2, s.stage).bind(3, s.status).bind(4, s.iterations).bind(5, s.wall_s).bind(6, s.message).run();
    Stmt qu(db_, "INSERT OR REPLACE INTO quality(trial_run_id, metric, value, threshold, pass) VALUES(?, ?, ?, ?, ?)");
    for (const auto& q : o.quality)
      qu.bind(1, trial_run_id).bind(2, q.metric).bind(3, q.value).bind(4, q.threshold).bind(5, q.pass ? 1 : 0).run();
    Stmt ev(db_, "INSERT OR REPLACE INTO emg_validation(trial_run_id, muscle, channel, r, rmse, xcorr_max, lag_s, n, "
                 "delay_s, onset_diff_s, offset_diff_s) VALUES(?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)");
    for (const auto& e : o.emg)
      ev.bind(1, trial_run_id).bind(2, e.muscle).bind(3, e.channel).bind(4, e.r).bind(5, e.rmse).bind(6, e.xcorr_max)
          .bind(7, e.lag_s).bind(8, static_cast<long long>(e.n)).bind(9, e.delay_s).bind(10, e.onset_diff_s)
          .bind(11, e.offset_diff_s).run();
    Stmt ch(db_, "INSERT OR REPLACE INTO choice(trial_run_id, name, value, note) VALUES(?, ?, ?, ?)");
    for (const auto& c : o.choices) ch.bind(1, trial_run_id).bind(2, c.name).bind(3, c.value).bind(4, c.note).run();
    Stmt se(db_, "INSERT OR REPLACE INTO series(trial_run_id, stage, file, name, in_degrees, labels, header, rows, cols, time, data) "
                 "VALUES(?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)");
    for (const auto& s : o.series) {
      const Table& tb = s.table;
      // data row-major float64, little-endian (the machine's order on x86-64 and arm64)
      std::vector<double> rowmajor(static_cast<std::size_t>(tb.rows() * tb.cols()));
      for (Eigen::Index r = 0; r < tb.rows(); ++r)
        for (Eigen::Index c = 0; c < tb.cols(); ++c) rowmajor[r * tb.cols() + c] = tb.data(r, c);
      se.bind(1, trial_run_id).bind(2, s.stage).bind(3, s.file).bind(4, tb.name).bind(5, tb.in_degrees ? 1 : 0)
          .bind(6, join(tb.labels, '\t')).bind(7, join(tb.header_text, '\n')).bind(8, static_cast<long long>(tb.rows()))
          .bind(9, static_cast<long long>(tb.cols()))
          .blob(10, tb.time.data(), sizeof(double) * tb.rows())
          .blob(11, rowmajor.data(), sizeof(double) * rowmajor.size())
          .run();
    }
    exec("COMMIT");
  } catch (...) {
    exec("ROLLBACK");
    throw;
  }
}

bool Store::is_done(long long trial_id, long long ps, const std::string& inputs) {
  std::lock_guard<std::recursive_mutex> lock(mutex_);
  Timer t(busy_);
  Stmt q(db_, "SELECT 1 FROM trial_run WHERE trial_id = ? AND parameter_set_id = ? AND inputs_sha256 = ? AND status = 'done'");
  q.bind(1, trial_id).bind(2, ps).bind(3, inputs);
  return q.step();
}

std::vector<TrialStatus> Store::status(std::optional<long long> ps) {
  std::lock_guard<std::recursive_mutex> lock(mutex_);
  Timer t(busy_);
  std::string sql =
      "SELECT s.name, t.name, tr.status, tr.stage, tr.error, tr.wall_s, tr.id, p.sha256 FROM trial t "
      "JOIN subject s ON s.id = t.subject_id "
      "LEFT JOIN trial_run tr ON tr.id = (SELECT MAX(id) FROM trial_run WHERE trial_id = t.id" +
      std::string(ps ? " AND parameter_set_id = ?1" : "") +
      ") LEFT JOIN parameter_set p ON p.id = tr.parameter_set_id ORDER BY s.name, t.name";
  Stmt q(db_, sql.c_str());
  if (ps) q.bind(1, *ps);
  std::vector<TrialStatus> out;
  while (q.step()) {
    TrialStatus s;
    s.subject = q.text(0);
    s.trial = q.text(1);
    s.status = q.text(2).empty() ? "pending" : q.text(2);
    s.stage = q.text(3);
    s.error = q.text(4);
    s.wall_s = q.f64(5);
    s.trial_run_id = q.i64(6);
    s.parameter_sha256 = q.text(7);
    out.push_back(s);
  }
  return out;
}

std::vector<SeriesRecord> Store::series(const std::string& subject, const std::string& trial) {
  std::lock_guard<std::recursive_mutex> lock(mutex_);
  Timer t(busy_);
  Stmt q(db_,
         "SELECT se.stage, se.file, se.name, se.in_degrees, se.labels, se.header, se.rows, se.cols, se.time, se.data "
         "FROM series se WHERE se.trial_run_id = (SELECT MAX(tr.id) FROM trial_run tr JOIN trial t ON t.id = tr.trial_id "
         "JOIN subject s ON s.id = t.subject_id WHERE s.name = ? AND t.name = ? AND tr.status = 'done') ORDER BY se.rowid");
  q.bind(1, subject).bind(2, trial);
  std::vector<SeriesRecord> out;
  while (q.step()) {
    SeriesRecord r;
    r.stage = q.text(0);
    r.file = q.text(1);
    Table& tb = r.table;
    tb.name = q.text(2);
    tb.in_degrees = q.i64(3) != 0;
    tb.in_degrees_stated = true;
    tb.labels = split(q.text(4), '\t');
    tb.header_text = split(q.text(5), '\n');
    const long long rows = q.i64(6), cols = q.i64(7);
    tb.time.resize(rows);
    if (rows) std::memcpy(tb.time.data(), q.blob_data(8), sizeof(double) * rows);
    tb.data.resize(rows, cols);
    const double* d = static_cast<const double*>(q.blob_data(9));
    for (long long i = 0; i < rows; ++i)
      for (long long c = 0; c < cols; ++c) tb.data(i, c) = d[i * cols + c];
    out.push_back(std::move(r));
  }
  return out;
}

void Store::query(const std::string& sql, std::vector<std::string>& columns, std::vector<std::vector<std::string>>& rows) {
  std::lock_guard<std::recursive_mutex> lock(mutex_);
  Stmt q(db_, sql.c_str());
  if (writable_ == false && !sqlite3_stmt_readonly(q.raw()))
    throw InputError(path_, 0, "the query would change the database; cohort query is read-only");
  const int n = sqlite3_column_count(q.raw());
  columns.clear();
  for (int i = 0; i < n; ++i) columns.push_back(sqlite3_column_name(q.raw(), i));
  while (q.step()) {
    std::vector<std::string> row;
    for (int i = 0; i < n; ++i) {
      if (sqlite3_column_type(q.raw(), i) == SQLITE_BLOB) row.push_back(fmt::format("<blob {} bytes>", q.blob_size(i)));
      else row.push_back(q.text(i));
    }
    rows.push_back(std::move(row));
  }
}

}  // namespace cohort
