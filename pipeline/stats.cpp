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

bool write_stats(Store& store, const std::string& by, bool csv, std::ostream& out, std::ostream& err) {
  if (by == "muscle") {
    std::vector<std::string> cols;
    std::vector<std::vector<std::string>> rows;
    store.query("SELECT COUNT(*) FROM emg_validation", cols, rows);
    if (rows.empty() || rows[0][0] == "0") {
      err << "no EMG validation results in " << store.path() << " (the emg stage has not run)\n";
      return false;
    }
  }
  if (!by.empty() && by != "subject" && by != "trial" && by != "condition" && by != "muscle") {
    err << "--by must be muscle, subject, condition or trial, not '" << by << "'\n";
    return false;
  }
  // trial states
  std::vector<std::string> cols;
  std::vector<std::vector<std::string>> rows;
  store.query(
      "SELECT COALESCE(tr.status, 'pending'), COUNT(*) FROM trial t LEFT JOIN trial_run tr ON tr.id = "
      "(SELECT MAX(id) FROM trial_run WHERE trial_id = t.id) GROUP BY 1 ORDER BY 1",
      cols, rows);
  if (!csv) {
    std::string line = "trials:";
    for (const auto& r : rows) line += " " + r[1] + " " + r[0];
    out << line << "\n\n";
  }
  // quality metrics of every trial's latest done result
  rows.clear();
  store.query(
      "SELECT s.name, t.name, q.metric, q.value, q.threshold, q.pass, "
      "(SELECT group_concat(key || '=' || value, ';') FROM trial_condition c WHERE c.trial_id = t.id) "
      "FROM quality q JOIN trial_run tr ON tr.id = q.trial_run_id JOIN trial t ON t.id = tr.trial_id "
      "JOIN subject s ON s.id = t.subject_id WHERE tr.status = 'done' AND tr.id = "
      "(SELECT MAX(id) FROM trial_run WHERE trial_id = t.id AND status = 'done') ORDER BY s.name, t.name, q.metric",
      cols, rows);
  if (rows.empty()) {
    err << "no quality records in " << store.path() << " (no trial is done)\n";
    return false;
  }
  std::map<std::pair<std::string, std::string>, Summary> groups;  // (group, metric)
  std::map<std::string, double> thresholds;
  for (const auto& r : rows) {
    std::vector<std::string> keys;
    if (by == "subject") keys = {r[0]};
    else if (by == "trial") keys = {r[0] + "/" + r[1]};
    else if (by == "condition") {
      std::string c = r[6];
      std::size_t b = 0;
      while (b <= c.size() && !c.empty()) {
        const std::size_t e = c.find(';', b);
        keys.push_back(c.substr(b, e == std::string::npos ? std::string::npos : e - b));
        if (e == std::string::npos) break;
        b = e + 1;
      }
      if (keys.empty()) keys = {"(none)"};
    } else keys = {"all"};
    for (const auto& k : keys) {
      Summary& s = groups[{k, r[2]}];
      s.values.push_back(std::stod(r[3]));
      s.pass += r[5] == "1";
    }
    thresholds[r[2]] = std::stod(r[4]);
  }
  std::vector<std::string> head{by.empty() ? "group" : by, "metric", "n", "pass", "pass_rate", "mean", "sd", "median",
                                "threshold"};
  std::vector<std::vector<std::string>> table;
  for (auto& [k, s] : groups) {
    const int n = static_cast<int>(s.values.size());
    double mean = 0;
    for (double v : s.values) mean += v;
    mean /= n;
    double var = 0;
    for (double v : s.values) var += (v - mean) * (v - mean);
    const double sd = n > 1 ? std::sqrt(var / (n - 1)) : 0;
    std::sort(s.values.begin(), s.values.end());
    const double med = n % 2 ? s.values[n / 2] : 0.5 * (s.values[n / 2 - 1] + s.values[n / 2]);
    table.push_back({k.first, k.second, std::to_string(n), std::to_string(s.pass), fmt::format("{:.3f}", double(s.pass) / n),
                     fmt::format("{:.6g}", mean), fmt::format("{:.6g}", sd), fmt::format("{:.6g}", med),
                     fmt::format("{:.6g}", thresholds[k.second])});
  }
  write_rows(head, table, csv, out);
  return true;
}

}  // namespace cohort
