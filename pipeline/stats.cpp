#include "pipeline/stats.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <ostream>

#include "pipeline/store.hpp"

namespace cohort {

namespace {

std::string csv_cell(const std::string& s) {
  if (s.find_first_of(",\"\n") == std::string::npos) return s;
  std::string o = "\"";
  for (char c : s) {
    if (c == '"') o += '"';
    o += c;
  }
  return o + "\"";
}

struct Summary {
  std::vector<double> values;
  int pass = 0;
};

}  // namespace

void write_rows(const std::vector<std::string>& columns, const std::vector<std::vector<std::string>>& rows, bool csv,
                std::ostream& out) {
  if (csv) {
    for (std::size_t i = 0; i < columns.size(); ++i) out << (i ? "," : "") << csv_cell(columns[i]);
    out << "\n";
    for (const auto& r : rows) {
      for (std::size_t i = 0; i < r.size(); ++i) out << (i ? "," : "") << csv_cell(r[i]);
      out << "\n";
    }
    return;
  }
  std::vector<std::size_t> w(columns.size());
  for (std::size_t i = 0; i < columns.size(); ++i) w[i] = columns[i].size();
  for (const auto& r : rows)
    for (std::size_t i = 0; i < r.size() && i < w.size(); ++i) w[i] = std::max(w[i], std::min<std::size_t>(r[i].size(), 60));
  for (std::size_t i = 0; i < columns.size(); ++i) out << (i ? "  " : "") << fmt::format("{:<{}}", columns[i], w[i]);
  out << "\n";
  for (const auto& r : rows) {
    for (std::size_t i = 0; i < r.size(); ++i) out << (i ? "  " : "") << fmt::format("{:<{}}", r[i], w[i]);
    out << "\n";
  }
}

namespace {

// a group's keys: its subject, trial, every condition key=value, or "all"
std::vector<std::string> group_keys(const std::string& by, const std::string& subject, const std::string& trial,
                                    const std::string& conditions, const std::string& muscle) {
  if (by == "subject") return {subject};
  if (by == "trial") return {subject + "/" + trial};
  if (by == "muscle" && !muscle.empty()) return {muscle};
  if (by == "condition") {
    std::vector<std::string> keys;
    std::size_t b = 0;
    while (!conditions.empty()) {
      const std::size_t e = conditions.find(';', b);
      keys.push_back(conditions.substr(b, e == std::string::npos ? std::string::npos : e - b));
      if (e == std::string::npos) break;
      b = e + 1;
    }
    if (keys.empty()) keys = {"(none)"};
    return keys;
  }
  return {"all"};
}

std::vector<std::string> summary_row(const std::string& group, const std::string& metric, Summary& s, bool with_pass,
                                     double threshold) {
  const int n = static_cast<int>(s.values.size());
  double mean = 0;
  for (double v : s.values) mean += v;
  mean /= n;
  double var = 0;
  for (double v : s.values) var += (v - mean) * (v - mean);
  const double sd = n > 1 ? std::sqrt(var / (n - 1)) : 0;
  std::sort(s.values.begin(), s.values.end());
  const double med = n % 2 ? s.values[n / 2] : 0.5 * (s.values[n / 2 - 1] + s.values[n / 2]);
  return {group,
          metric,
          std::to_string(n),
          with_pass ? std::to_string(s.pass) : "",
          with_pass ? fmt::format("{:.3f}", double(s.pass) / n) : "",
          fmt::format("{:.6g}", mean),
          fmt::format("{:.6g}", sd),
          fmt::format("{:.6g}", med),
          with_pass ? fmt::format("{:.6g}", threshold) : ""};
}

}  // namespace

bool write_stats(Store& store, const std::string& by, bool csv, std::ostream& out, std::ostream& err, bool pass_only) {
  std::vector<std::string> cols;
  std::vector<std::vector<std::string>> rows;
  store.query("SELECT COUNT(*) FROM emg_validation", cols, rows);
  const bool have_emg = !rows.empty() && rows[0][0] != "0";
  if (by == "muscle" && !have_emg) {
    err << "no EMG validation results in " << store.path() << " (the emg stage has not run)\n";
    return false;
  }
  if (!by.empty() && by != "subject" && by != "trial" && by != "condition" && by != "muscle") {
    err << "--by must be muscle, subject, condition or trial, not '" << by << "'\n";
    return false;
  }
  // the latest done result of every trial (and, with pass_only, only those passing every flag)
  const std::string latest_done =
      std::string("tr.status = 'done' AND tr.id = (SELECT MAX(id) FROM trial_run WHERE trial_id = t.id AND status = 'done')") +
      (pass_only ? " AND NOT EXISTS (SELECT 1 FROM quality qf WHERE qf.trial_run_id = tr.id AND qf.pass = 0)" : "");
  // trial states
  rows.clear();
  store.query(
      "SELECT COALESCE(tr.status, 'pending'), COUNT(*) FROM trial t LEFT JOIN trial_run tr ON tr.id = "
      "(SELECT MAX(id) FROM trial_run WHERE trial_id = t.id) GROUP BY 1 ORDER BY 1",
      cols, rows);
  if (!csv) {
    std::string line = "trials:";
    for (const auto& r : rows) line += " " + r[1] + " " + r[0];
    if (pass_only) {
      std::vector<std::vector<std::string>> np;
      store.query("SELECT COUNT(*) FROM trial_run tr JOIN trial t ON t.id = tr.trial_id WHERE " + latest_done, cols, np);
      line += "; " + (np.empty() ? std::string("0") : np[0][0]) + " done trials pass every quality flag (--pass-only)";
    }
    out << line << "\n\n";
  }
  const std::string conds =
      "(SELECT group_concat(key || '=' || value, ';') FROM trial_condition c WHERE c.trial_id = t.id)";
  const std::string joins =
      " JOIN trial_run tr ON tr.id = X.trial_run_id JOIN trial t ON t.id = tr.trial_id JOIN subject s ON s.id = t.subject_id WHERE ";
  // quality metrics
  rows.clear();
  std::string jq = joins;
  jq.replace(jq.find("X."), 2, "q.");
  store.query("SELECT s.name, t.name, q.metric, q.value, q.threshold, q.pass, " + conds + " FROM quality q" + jq +
                  latest_done + " ORDER BY s.name, t.name, q.metric",
              cols, rows);
  if (rows.empty()) {
    err << "no quality records in " << store.path() << (pass_only ? " (no done trial passes every quality flag)\n" : " (no trial is done)\n");
    return false;
  }
  std::map<std::pair<std::string, std::string>, Summary> groups;  // (group, metric)
  std::map<std::string, double> thresholds;
  for (const auto& r : rows) {
    for (const auto& k : group_keys(by == "muscle" ? "" : by, r[0], r[1], r[6], "")) {
      Summary& s = groups[{k, r[2]}];
      s.values.push_back(std::stod(r[3]));
      s.pass += r[5] == "1";
    }
    thresholds[r[2]] = std::stod(r[4]);
  }
  std::vector<std::string> head{by.empty() ? "group" : by, "metric", "n", "pass", "pass_rate", "mean", "sd", "median",
                                "threshold"};
  std::vector<std::vector<std::string>> table;
  for (auto& [k, s] : groups) table.push_back(summary_row(k.first, k.second, s, true, thresholds[k.second]));
  // EMG validation: r, rmse, xcorr_max, lag_s per group
  if (have_emg) {
    rows.clear();
    std::string je = joins;
    je.replace(je.find("X."), 2, "e.");
    store.query("SELECT s.name, t.name, e.muscle, e.r, e.rmse, e.xcorr_max, e.lag_s, " + conds + " FROM emg_validation e" +
                    je + latest_done + " ORDER BY s.name, t.name, e.muscle",
                cols, rows);
    std::map<std::pair<std::string, std::string>, Summary> emg;
    static const char* metrics[] = {"emg_r", "emg_rmse", "emg_xcorr_max", "emg_lag_s"};
    for (const auto& r : rows)
      for (const auto& k : group_keys(by, r[0], r[1], r[7], r[2]))
        for (int m = 0; m < 4; ++m)
          if (!r[3 + m].empty()) emg[{k, metrics[m]}].values.push_back(std::stod(r[3 + m]));
    for (auto& [k, s] : emg) table.push_back(summary_row(k.first, k.second, s, false, 0));
  }
  write_rows(head, table, csv, out);
  return true;
}

}  // namespace cohort
