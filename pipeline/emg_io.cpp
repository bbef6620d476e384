// EMG files into a Table; see emg_io.hpp for the formats and the checks.
#include "pipeline/emg_io.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <set>

#include "model/error.hpp"
#include "pipeline/sto.hpp"

namespace cohort {
namespace {

using table_io::lower;
using table_io::trim;

bool is_time_label(std::string_view label) {
  const std::string l = lower(label);
  return l == "time" || l == "t" || l == "time_s" || l == "time (s)" || l == "time [s]" || l == "time(s)" ||
         l == "time[s]";
}

std::string_view unquote(std::string_view s) {
  s = trim(s);
  if (s.size() >= 2 && s.front() == '"' && s.back() == '"') s = s.substr(1, s.size() - 2);
  return trim(s);
}

std::vector<std::string_view> split_at(std::string_view line, char sep) {
  std::vector<std::string_view> out;
  std::size_t start = 0;
  while (true) {
    const std::size_t p = line.find(sep, start);
    out.push_back(unquote(line.substr(start, p == std::string_view::npos ? std::string_view::npos : p - start)));
    if (p == std::string_view::npos) break;
    start = p + 1;
  }
  return out;
}

// The time column's rate against a given rate (1 %).
void check_rate(const Table& t, double rate_hz, const std::string& source) {
  const Eigen::Index n = t.rows();
  if (n < 2 || !(rate_hz > 0)) return;
  const double from_time = static_cast<double>(n - 1) / (t.time[n - 1] - t.time[0]);
  if (std::abs(from_time / rate_hz - 1) > 0.01)
    throw InputError(t.file, 0,
                     fmt::format("{} says {} Hz but the time column has {:.6g} Hz ({} rows from {} s to {} s)", source,
                                 rate_hz, from_time, n, t.time[0], t.time[n - 1]));
}

// Times must increase; `line_of(i)` gives the file line of row i.
template <class LineOf>
void check_times(const Table& t, LineOf line_of) {
  for (Eigen::Index i = 1; i < t.rows(); ++i)
    if (!(t.time[i] > t.time[i - 1]))
      throw InputError(t.file, line_of(i),
                       fmt::format("time {} does not increase (previous row: {})", t.time[i], t.time[i - 1]));
}

}  // namespace

double declared_emg_rate(const Table& table) {
  for (const auto& [key, value] : table.metadata) {
    const std::string k = lower(key);
    if (k == "datarate" || k == "rate" || k == "samplerate" || k == "sample_rate" || k == "sampling_rate" ||
        k == "samplingrate" || k == "analograte") {
      double v;
      if (!table_io::parse_number(trim(value), v) || !(v > 0) || !std::isfinite(v))
        throw InputError(table.file, 0, fmt::format("header key {}='{}' is not a positive rate in Hz", key, value));
      return v;
    }
  }
  return 0;
}

Table parse_emg_csv(const std::string& text, const std::string& path, const EmgReadOptions& options) {
  const std::vector<std::string_view> lines = table_io::split_lines(text);
  std::size_t i = 0;
  while (i < lines.size() && (trim(lines[i]).empty() || trim(lines[i]).front() == '#')) ++i;
  if (i >= lines.size()) throw InputError(path, 0, "the file is empty (expected a header row naming the columns)");
  const int header_line = static_cast<int>(i) + 1;
  const std::string_view header = lines[i];

  // separator: the most frequent of ',', ';', tab in the header
  char sep = ',';
  std::size_t most = static_cast<std::size_t>(std::count(header.begin(), header.end(), ','));
  for (char c : {';', '\t'}) {
    const std::size_t k = static_cast<std::size_t>(std::count(header.begin(), header.end(), c));
    if (k > most) most = k, sep = c;
  }
  std::vector<std::string_view> labels = split_at(header, sep);
  while (labels.size() > 1 && labels.back().empty()) labels.pop_back();
  {
    bool all_numbers = true;
    for (std::string_view l : labels) {
      double v;
      all_numbers = all_numbers && table_io::parse_number(l, v);
    }
    if (all_numbers)
      throw InputError(path, header_line,
                       "no header row: the first line must name the columns (time first, or the channels with a rate "
                       "given)");
  }
  for (std::size_t j = 0; j < labels.size(); ++j)
    if (labels[j].empty()) throw InputError(path, header_line, fmt::format("column {} has no label", j + 1));

  Table t;
  t.file = path;
  t.name = std::filesystem::path(path).stem().string();
  const bool has_time = is_time_label(labels[0]);
  if (!has_time && !(options.rate_hz > 0))
    throw InputError(path, header_line,
                     fmt::format("the first column '{}' is not time (time, t, time_s, 'time (s)') and no sample rate "
                                 "is given",
                                 labels[0]));
  if (has_time) t.time_label = std::string(labels[0]);
  for (std::size_t j = has_time ? 1 : 0; j < labels.size(); ++j) t.labels.emplace_back(labels[j]);
  if (t.labels.empty()) throw InputError(path, header_line, "no channel columns after the time column");
  {
    std::set<std::string> seen;
    for (const std::string& l : t.labels)
      if (!seen.insert(l).second) throw InputError(path, header_line, fmt::format("channel '{}' appears twice", l));
  }

  // rows
  const std::size_t ncells = labels.size();
  std::vector<double> values;
  std::vector<double> times;
  std::vector<int> line_of_row;
  for (++i; i < lines.size(); ++i) {
    if (trim(lines[i]).empty()) continue;
    const int line_no = static_cast<int>(i) + 1;
    std::vector<std::string_view> cells = split_at(lines[i], sep);
    while (cells.size() > ncells && cells.back().empty()) cells.pop_back();
    if (cells.size() != ncells)
      throw InputError(path, line_no, fmt::format("expected {} cells as the header names, found {}", ncells, cells.size()));
    for (std::size_t j = 0; j < ncells; ++j) {
      double v = std::numeric_limits<double>::quiet_NaN();
      if (cells[j].empty()) {
        if (has_time && j == 0) throw InputError(path, line_no, "empty time cell");
      } else if (!table_io::parse_number(cells[j], v)) {
        throw InputError(path, line_no,
                         fmt::format("column {} ('{}'): '{}' is not a number", j + 1, labels[j], cells[j]));
      }
      if (has_time && j == 0) {
        if (!std::isfinite(v)) throw InputError(path, line_no, fmt::format("time '{}' is not finite", cells[j]));
        times.push_back(v);
      } else {
        values.push_back(v);
      }
    }
    line_of_row.push_back(line_no);
  }
  const Eigen::Index n = static_cast<Eigen::Index>(line_of_row.size());
  if (n == 0) throw InputError(path, header_line, "no data rows after the header");
  t.time.resize(n);
  for (Eigen::Index r = 0; r < n; ++r)
    t.time[r] = has_time ? times[static_cast<std::size_t>(r)] : options.start_time_s + static_cast<double>(r) / options.rate_hz;
  t.data = Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(values.data(), n,
                                                                                                     t.cols());
  check_times(t, [&](Eigen::Index r) { return line_of_row[static_cast<std::size_t>(r)]; });
  if (options.rate_hz > 0) {
    if (has_time) check_rate(t, options.rate_hz, "the given rate");
    t.metadata["DataRate"] = table_io::format_number(options.rate_hz);
  }
  return t;
}

Table read_emg(const std::string& path, const EmgReadOptions& options) {
  const std::string ext = lower(std::filesystem::path(path).extension().string());
  if (ext == ".csv" || ext == ".txt") return parse_emg_csv(table_io::read_file(path), path, options);
  if (ext != ".sto" && ext != ".mot")
    throw InputError(path, 0, fmt::format("EMG file type '{}' not known (expected .sto, .mot, .csv or .txt)", ext));
  const std::string text = table_io::read_file(path);
  Table t = parse_sto(text, path);
  if (t.rows() == 0) throw InputError(path, 0, "no data rows");
  // file line of each row: after 'endheader', blank lines, the labels; rows skip blank lines
  std::vector<int> line_of_row;
  {
    const std::vector<std::string_view> lines = table_io::split_lines(text);
    std::size_t i = 0;
    while (i < lines.size() && trim(lines[i]) != "endheader") ++i;
    ++i;
    while (i < lines.size() && trim(lines[i]).empty()) ++i;
    for (++i; i < lines.size(); ++i)
      if (!trim(lines[i]).empty()) line_of_row.push_back(static_cast<int>(i) + 1);
  }
  check_times(t, [&](Eigen::Index r) {
    return static_cast<std::size_t>(r) < line_of_row.size() ? line_of_row[static_cast<std::size_t>(r)] : 0;
  });
  const double header_rate = declared_emg_rate(t);
  if (header_rate > 0) check_rate(t, header_rate, "the header's rate");
  if (options.rate_hz > 0) {
    check_rate(t, options.rate_hz, "the given rate");
    t.metadata["DataRate"] = table_io::format_number(options.rate_hz);
  }
  return t;
}

}  // namespace cohort
