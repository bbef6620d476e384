#include "solvers/table.hpp"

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
#include "model/function.hpp"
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

std::vector<ColumnRms> compare_columns(const Table& result, const Table& standard) {
  std::vector<ColumnRms> out;
  const double t0 = std::max(result.time[0], standard.time[0]);
  const double t1 = std::min(result.time[result.rows() - 1], standard.time[standard.rows() - 1]);
  std::vector<double> x(standard.time.data(), standard.time.data() + standard.rows());
  for (int c = 0; c < standard.cols(); ++c) {
    const int rc = result.column(standard.labels[c]);
    if (rc < 0) continue;
    std::vector<double> y(standard.rows());
    for (Eigen::Index r = 0; r < standard.rows(); ++r) y[r] = standard.data(r, c);
    const FunctionPtr f = make_gcv_spline(2, x, y, 0.0);
    ColumnRms cr;
    cr.label = standard.labels[c];
    cr.range = standard.data.col(c).maxCoeff() - standard.data.col(c).minCoeff();
    double s = 0;
    for (Eigen::Index r = 0; r < result.rows(); ++r) {
      const double t = result.time[r];
      if (t < t0 - 1e-9 || t > t1 + 1e-9) continue;
      const double d = result.data(r, rc) - f->value(t);
      s += d * d;
      ++cr.n;
    }
    cr.rms = std::sqrt(s / std::max(cr.n - 1, 1));
    out.push_back(cr);
  }
  return out;
}

}  // namespace cohort

