#include "pipeline/table.hpp"

#include <algorithm>
#include <array>
#include <cassert>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include "model/error.hpp"
#include "model/xml.hpp"

namespace cohort {

int Table::column(std::string_view label) const {
  for (std::size_t j = 0; j < labels.size(); ++j)
    if (labels[j] == label) return static_cast<int>(j);
  return -1;
}

int Table::require_column(std::string_view label) const {
  const int j = column(label);
  if (j < 0)
    throw InputError(file, 0,
                     "no column labelled '" + std::string(label) + "' (the table has " +
                         std::to_string(labels.size()) + " data columns)");
  return j;
}

Eigen::VectorXd Table::column_values(std::string_view label) const {
  return data.col(require_column(label));
}

int Table::find(std::string_view name, std::string_view quantity) const {
  for (std::size_t j = 0; j < labels.size(); ++j) {
    const std::string& label = labels[j];
    if (quantity.empty()) {
      if (label == name) return static_cast<int>(j);
      continue;
    }
    // 3.x coordinate forms: the bare name is the value, <name>_u the speed
    if (quantity == "value" && label == name) return static_cast<int>(j);
    if (quantity == "speed" && label.size() == name.size() + 2 &&
        label.compare(0, name.size(), name) == 0 && label.ends_with("_u"))
      return static_cast<int>(j);
    const LabelKey key = canonical_label(label);
    if (key.name == name && key.quantity == quantity) return static_cast<int>(j);
  }
  return -1;
}

void Table::add_column(const std::string& label, const Eigen::VectorXd& values) {
  assert(values.size() == rows() && "add_column: size differs from the number of rows");
  Eigen::MatrixXd grown(rows(), cols() + 1);
  grown.leftCols(cols()) = data;
  grown.col(cols()) = values;
  data.swap(grown);
  labels.push_back(label);
}

void Table::check_shape() const {
  assert(data.rows() == time.size() && "Table: data rows differ from time points");
  assert(data.cols() == static_cast<Eigen::Index>(labels.size()) &&
         "Table: data columns differ from labels");
}

LabelKey canonical_label(std::string_view label) {
  // a 4.x component path: its last two segments are (component, quantity)
  if (!label.empty() && label.front() == '/') {
    std::vector<std::string_view> parts;
    std::size_t start = 1;
    while (start <= label.size()) {
      const std::size_t slash = label.find('/', start);
      const std::size_t end = slash == std::string_view::npos ? label.size() : slash;
      if (end > start) parts.push_back(label.substr(start, end - start));
      if (slash == std::string_view::npos) break;
      start = slash + 1;
    }
    if (parts.empty()) return {std::string(label), ""};
    if (parts.size() == 1) return {std::string(parts[0]), ""};
    return {std::string(parts[parts.size() - 2]), std::string(parts.back())};
  }
  // a 3.x "<component>.<quantity>" label, split only on a known quantity
  static constexpr std::array<std::string_view, 12> kQuantities = {
      "activation",  "fiber_length", "fiber_velocity",          "excitation",
      "control",     "value",        "speed",                   "tendon_force",
      "fiber_force", "pennation_angle", "normalized_fiber_length", "normalized_tendon_force"};
  const std::size_t dot = label.rfind('.');
  if (dot != std::string_view::npos && dot > 0) {
    const std::string_view suffix = label.substr(dot + 1);
    if (std::find(kQuantities.begin(), kQuantities.end(), suffix) != kQuantities.end())
      return {std::string(label.substr(0, dot)), std::string(suffix)};
  }
  return {std::string(label), ""};
}

}  // namespace cohort

// ---------------------------------------------------------------------------------------
// helpers shared by the readers and writers
// ---------------------------------------------------------------------------------------
namespace cohort::table_io {

std::string read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path, 0, "cannot open the file for reading (missing or unreadable)");
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

void write_file(const std::string& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary);
  if (!out) throw InputError(path, 0, "cannot open the file for writing");
  out << text;
  out.close();
  if (!out) throw InputError(path, 0, "writing the file failed");
}

std::vector<std::string_view> split_lines(std::string_view text) {
  std::vector<std::string_view> lines;
  if (text.substr(0, 3) == "\xEF\xBB\xBF") text.remove_prefix(3);  // a UTF-8 byte-order mark
  std::size_t start = 0;
  for (std::size_t i = 0; i < text.size(); ++i) {
    if (text[i] == '\n' || text[i] == '\r') {
      lines.push_back(text.substr(start, i - start));
      if (text[i] == '\r' && i + 1 < text.size() && text[i + 1] == '\n') ++i;
      start = i + 1;
    }
  }
  if (start < text.size()) lines.push_back(text.substr(start));
  return lines;
}

static bool is_blank(char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\v' || c == '\f'; }

std::string_view trim(std::string_view s) {
  std::size_t b = 0, e = s.size();
  while (b < e && is_blank(s[b])) ++b;
  while (e > b && is_blank(s[e - 1])) --e;
  return s.substr(b, e - b);
}

static void split_spaces(std::string_view s, std::vector<std::string_view>& out) {
  std::size_t i = 0;
  while (i < s.size()) {
    while (i < s.size() && is_blank(s[i])) ++i;
    const std::size_t b = i;
    while (i < s.size() && !is_blank(s[i])) ++i;
    if (i > b) out.push_back(s.substr(b, i - b));
  }
}

std::vector<std::string_view> split_cells(std::string_view line) {
  std::vector<std::string_view> cells;
  if (line.find('\t') == std::string_view::npos) {
    split_spaces(line, cells);
    return cells;
  }
  std::size_t start = 0;
  while (true) {
    const std::size_t tab = line.find('\t', start);
    const std::string_view cell =
        trim(line.substr(start, tab == std::string_view::npos ? std::string_view::npos : tab - start));
    // spaces inside a tab-separated cell: a writer that mixed separators
    if (cell.find(' ') != std::string_view::npos) split_spaces(cell, cells);
    else cells.push_back(cell);
    if (tab == std::string_view::npos) break;
    start = tab + 1;
  }
  return cells;
}

std::vector<std::string_view> split_label_cells(std::string_view line) {
  std::vector<std::string_view> cells;
  if (line.find('\t') == std::string_view::npos) {
    split_spaces(line, cells);
    return cells;
  }
  std::size_t start = 0;
  while (true) {
    const std::size_t tab = line.find('\t', start);
    cells.push_back(
        trim(line.substr(start, tab == std::string_view::npos ? std::string_view::npos : tab - start)));
    if (tab == std::string_view::npos) break;
    start = tab + 1;
  }
  return cells;
}

bool parse_number(std::string_view cell, double& out) {
  if (cell.empty()) return false;
  std::string_view s = cell;
  if (s.front() == '+') s.remove_prefix(1);
  if (s.empty()) return false;
  const auto r = std::from_chars(s.data(), s.data() + s.size(), out);
  if (r.ec == std::errc() && r.ptr == s.data() + s.size()) return true;
  if (r.ec == std::errc::result_out_of_range && r.ptr == s.data() + s.size()) {
    // under/overflow: keep strtod's answer (0 or +-inf), as OpenSim's readers do
    out = std::strtod(std::string(s).c_str(), nullptr);
    return true;
  }
  // the spellings from_chars does not know (1.#QNAN, -1.#IND, ...)
  return xml::parse_double(std::string(cell), out);
}

std::string format_number(double v) {
  if (std::isnan(v)) return "NaN";
  if (std::isinf(v)) return v > 0 ? "Inf" : "-Inf";
  char buf[64];
  const auto r = std::to_chars(buf, buf + sizeof buf, v);
  return std::string(buf, r.ptr);
}

std::string lower(std::string_view s) {
  std::string out(s);
  for (char& c : out) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return out;
}

}  // namespace cohort::table_io
