#include "pipeline/sto.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <set>

#include "model/error.hpp"

namespace cohort {

using table_io::format_number;
using table_io::lower;
using table_io::parse_number;
using table_io::split_cells;
using table_io::trim;

namespace {

// OpenSim's SIMM keywords written as "key value" (Storage::parseHeaders and simmReservedKeys)
constexpr std::array<std::string_view, 13> kLegacyKeys = {
    "name", "datacolumns", "datarows", "range", "otherdata", "units", "nr", "nc",
    "wrap", "event", "enforce_loops", "enforce_constraints", "calc_derivatives"};

bool is_legacy_key(std::string_view key) {
  return std::find(kLegacyKeys.begin(), kLegacyKeys.end(), key) != kLegacyKeys.end();
}

bool ends_with_mot(const std::string& path) {
  const std::string l = lower(path);
  return l.size() >= 4 && l.compare(l.size() - 4, 4, ".mot") == 0;
}

// A whole-number header value; false when it is not one.
bool parse_count(const std::string& s, long& out) {
  double v;
  if (!parse_number(trim(s), v) || !std::isfinite(v) || v != std::floor(v)) return false;
  out = static_cast<long>(v);
  return true;
}

// Compares a header count with what the data holds and records a warning when they differ.
void check_count(Table& t, const char* key, long actual, const char* what) {
  const auto it = t.metadata.find(key);
  if (it == t.metadata.end()) return;
  long declared;
  if (!parse_count(it->second, declared)) {
    t.warnings.push_back(std::string("header ") + key + " '" + it->second +
                         "' is not a whole number; ignored");
    return;
  }
  if (declared != actual)
    t.warnings.push_back(std::string("header says ") + key + "=" + std::to_string(declared) +
                         " but the file holds " + std::to_string(actual) + " " + what +
                         "; following the data");
}

}  // namespace

Table parse_sto(const std::string& text, const std::string& path) {
  Table t;
  t.file = path;
  const std::vector<std::string_view> lines = table_io::split_lines(text);
  if (lines.empty()) throw InputError(path, 0, "the file is empty (expected an OpenSim .sto/.mot header)");

  // header, up to "endheader"
  std::size_t i = 0;
  bool found_end = false;
  bool angles_degrees = false, angles_stated = false;
  for (; i < lines.size(); ++i) {
    const std::string line(trim(lines[i]));
    if (line == "endheader") {
      found_end = true;
      ++i;
      break;
    }
    const std::size_t eq = line.find('=');
    const std::size_t ws = line.find_first_of(" \t");
    const bool key_value = eq != std::string::npos && eq > 0 && (ws == std::string::npos || ws > eq);
    if (i == 0 && !key_value) {
      // the name line; legacy files may write "name <name>"
      if (line.rfind("name ", 0) == 0 || line.rfind("name\t", 0) == 0) {
        t.name = std::string(trim(std::string_view(line).substr(5)));
        t.metadata["name"] = t.name;
      } else {
        t.name = line;
      }
      continue;
    }
    if (line.empty()) continue;
    if (key_value) {
      const std::string key(trim(std::string_view(line).substr(0, eq)));
      const std::string value(trim(std::string_view(line).substr(eq + 1)));
      t.metadata[key] = value;
      continue;
    }
    const std::string key = line.substr(0, ws);
    if (is_legacy_key(key)) {
      t.metadata[key] = ws == std::string::npos ? "" : std::string(trim(std::string_view(line).substr(ws)));
      continue;
    }
    if (line == "Angles are in degrees.") angles_degrees = angles_stated = true;
    if (line == "Angles are in radians.") angles_degrees = false, angles_stated = true;
    t.header_text.push_back(line);
  }
  if (!found_end)
    throw InputError(path, static_cast<int>(lines.size()),
                     "no 'endheader' line: not an OpenSim .sto/.mot file, or its header is cut short");

  // version and degrees
  if (const auto it = t.metadata.find("version"); it != t.metadata.end()) {
    long v;
    if (!parse_count(it->second, v))
      throw InputError(path, 0, "header version '" + it->second + "' is not a whole number");
    t.version = static_cast<int>(v);
  }
  if (const auto it = t.metadata.find("inDegrees"); it != t.metadata.end()) {
    const std::string v = lower(it->second);
    t.in_degrees = v == "yes" || v == "y";
    t.in_degrees_stated = true;
  } else if (t.version < 1 && angles_stated) {
    t.in_degrees = angles_degrees;
    t.in_degrees_stated = true;
  } else {
    // OpenSim's Storage: "Motion files from SIMM are in degrees"
    t.in_degrees = t.version < 1 && ends_with_mot(path);
  }

  // column labels
  while (i < lines.size() && trim(lines[i]).empty()) ++i;
  if (i >= lines.size())
    throw InputError(path, static_cast<int>(lines.size()), "no column labels after 'endheader'");
  const int label_line = static_cast<int>(i) + 1;
  std::vector<std::string_view> label_cells = table_io::split_label_cells(lines[i]);
  while (!label_cells.empty() && label_cells.back().empty()) label_cells.pop_back();
  if (label_cells.empty()) throw InputError(path, label_line, "the column-label line is empty");
  for (std::size_t j = 0; j < label_cells.size(); ++j)
    if (label_cells[j].empty())
      throw InputError(path, label_line,
                       "column " + std::to_string(j + 1) + " has no label (two tabs in a row)");
  t.time_label = std::string(label_cells[0]);
  const std::string tl = lower(t.time_label);
  if (tl != "time" && tl != "range")
    t.warnings.push_back("first column '" + t.time_label + "' taken as the time column");
  for (std::size_t j = 1; j < label_cells.size(); ++j) t.labels.emplace_back(label_cells[j]);
  {
    std::set<std::string_view> seen;
    for (const auto& l : t.labels)
      if (!seen.insert(l).second) t.warnings.push_back("duplicate column label '" + l + "'");
  }
  ++i;

  // data rows
  const std::size_t ncells = label_cells.size();
  std::vector<double> values;
  values.reserve((lines.size() - i) * ncells);
  std::size_t nrows = 0;
  for (; i < lines.size(); ++i) {
    if (trim(lines[i]).empty()) continue;
    const int line_no = static_cast<int>(i) + 1;
    std::vector<std::string_view> cells = split_cells(lines[i]);
    while (cells.size() > ncells && cells.back().empty()) cells.pop_back();
    if (cells.size() != ncells)
      throw InputError(path, line_no,
                       "expected " + std::to_string(ncells) + " cells (time and " +
                           std::to_string(ncells - 1) + " data columns, as the labels say), found " +
                           std::to_string(cells.size()) +
                           (cells.size() < ncells ? " (truncated row?)" : ""));
    for (std::size_t j = 0; j < ncells; ++j) {
      double v;
      if (cells[j].empty()) {
        if (j == 0) throw InputError(path, line_no, "column 1 ('" + t.time_label + "'): empty time cell");
        v = std::numeric_limits<double>::quiet_NaN();
      } else if (!parse_number(cells[j], v)) {
        const std::string& label = j == 0 ? t.time_label : t.labels[j - 1];
        throw InputError(path, line_no,
                         "column " + std::to_string(j + 1) + " ('" + label + "'): '" +
                             std::string(cells[j]) + "' is not a number");
      }
      values.push_back(v);
    }
    ++nrows;
  }

  t.time.resize(static_cast<Eigen::Index>(nrows));
  t.data.resize(static_cast<Eigen::Index>(nrows), static_cast<Eigen::Index>(ncells - 1));
  for (std::size_t r = 0; r < nrows; ++r) {
    const double* row = values.data() + r * ncells;
    t.time(static_cast<Eigen::Index>(r)) = row[0];
    for (std::size_t j = 1; j < ncells; ++j)
      t.data(static_cast<Eigen::Index>(r), static_cast<Eigen::Index>(j - 1)) = row[j];
  }
  for (Eigen::Index r = 1; r < t.time.size(); ++r)
    if (!(t.time(r) > t.time(r - 1))) {
      // e.g. OpenSim's RRA output repeats its last row
      t.warnings.push_back(std::string("time ") + (t.time(r) == t.time(r - 1) ? "repeats" : "decreases") +
                           " at row " + std::to_string(r + 1) + " (" + format_number(t.time(r - 1)) +
                           " then " + format_number(t.time(r)) + ")");
      break;
    }

  // header counts against the data
  const long rows = static_cast<long>(nrows), cols = static_cast<long>(ncells);
  check_count(t, "nRows", rows, "rows");
  check_count(t, "datarows", rows, "rows");
  check_count(t, "nr", rows, "rows");
  check_count(t, "nColumns", cols, "columns (time included)");
  check_count(t, "datacolumns", cols, "columns (time included)");
  check_count(t, "nc", cols, "columns (time included)");
  return t;
}

Table read_sto(const std::string& path) { return parse_sto(table_io::read_file(path), path); }

std::string format_sto(const Table& table) {
  table.check_shape();
  static const std::set<std::string> kRegenerated = {"version", "nRows", "nColumns", "inDegrees",
                                                     "DataType", "OpenSimVersion"};
  std::string out;
  auto one_line = [](std::string s) {
    std::replace(s.begin(), s.end(), '\n', ' ');
    std::replace(s.begin(), s.end(), '\r', ' ');
    return s;
  };
  out += one_line(table.name) + "\n";
  out += "version=1\n";
  out += "nRows=" + std::to_string(table.rows()) + "\n";
  out += "nColumns=" + std::to_string(table.cols() + 1) + "\n";
  out += std::string("inDegrees=") + (table.in_degrees ? "yes" : "no") + "\n";
  for (const auto& [key, value] : table.metadata) {
    if (kRegenerated.count(key) || is_legacy_key(key)) continue;
    if (key.empty() || key.find_first_of(" \t=\n\r") != std::string::npos) continue;
    out += key + "=" + one_line(value) + "\n";
  }
  for (const auto& line : table.header_text) out += one_line(line) + "\n";
  out += "endheader\n";
  out += table.time_label.empty() ? std::string("time") : table.time_label;
  for (const auto& l : table.labels) out += "\t" + l;
  out += "\n";
  for (Eigen::Index r = 0; r < table.rows(); ++r) {
    out += format_number(table.time(r));
    for (Eigen::Index j = 0; j < table.cols(); ++j) {
      out += '\t';
      out += format_number(table.data(r, j));
    }
    out += '\n';
  }
  return out;
}

void write_sto(const Table& table, const std::string& path) {
  table_io::write_file(path, format_sto(table));
}

}  // namespace cohort
