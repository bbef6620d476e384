#include "pipeline/tool_common.hpp"

#include <fmt/format.h>

#include <cmath>
#include <filesystem>
#include <ostream>
#include <set>

#include "model/error.hpp"
#include "model/function.hpp"
#include "model/osim_reader.hpp"

namespace cohort {

namespace fs = std::filesystem;

Model ToolContext::load_model(const std::string& model_file) {
  std::string path = opt_.model.empty() ? model_file : opt_.model;
  if (path.empty())
    throw setup_.error(setup_.node().child("model_file") ? setup_.node().child("model_file") : setup_.node(),
                       "the setup names no model (<model_file/> is empty); give one with --model FILE");
  if (!fs::exists(path)) {
    const pugi::xml_node at = setup_.node().child("model_file");
    if (opt_.model.empty()) throw setup_.error(at ? at : setup_.node(), "the model file '" + path + "' does not exist");
    throw InputError(path, 0, "the model file given with --model does not exist");
  }
  std::vector<std::string> warnings;
  ReadOptions ro;
  ro.warnings = &warnings;
  Model m = read_osim(path, ro);
  for (const auto& w : warnings) warn(w);
  return m;
}

std::string ToolContext::output_path(const std::string& file, const std::string& folder) const {
  fs::path p;
  std::string f = file;
  for (auto& c : f)
    if (c == '\\') c = '/';
  if (!opt_.out_dir.empty()) {
    p = fs::path(opt_.out_dir) / fs::path(f).filename();
  } else if (fs::path(f).is_absolute()) {
    p = f;
  } else {
    p = fs::path(folder.empty() ? setup_.folder() : folder) / f;
  }
  p = p.lexically_normal();
  std::error_code ec;
  if (p.has_parent_path()) fs::create_directories(p.parent_path(), ec);
  if (ec) throw InputError(p.parent_path().string(), 0, "cannot create the output folder: " + ec.message());
  return p.string();
}

void ToolContext::warn(const std::string& w) {
  report_.warnings.push_back(w);
  if (opt_.log) *opt_.log << "warning: " << w << "\n";
}

void ToolContext::log(const std::string& line) const {
  if (opt_.log) *opt_.log << line << "\n";
}

Eigen::Index nearest_row(const Eigen::VectorXd& time, double t) {
  Eigen::Index best = 0;
  double bd = std::abs(time[0] - t);
  for (Eigen::Index i = 1; i < time.size(); ++i) {
    const double d = std::abs(time[i] - t);
    if (d <= bd) {
      bd = d;
      best = i;
    }
    if (time[i] > t && d > bd) break;
  }
  return best;
}

Table motion_table(const Model& model, const Eigen::VectorXd& time, const Eigen::MatrixXd& q) {
  Table t;
  t.name = "Coordinates";
  t.in_degrees = true;
  t.in_degrees_stated = true;
  t.header_text = {"Units are S.I. units (second, meters, Newtons, ...)",
                   "If the header above contains a line with 'inDegrees', this indicates whether rotational values "
                   "are in degrees (yes) or radians (no)."};
  t.time = time;
  t.data.resize(time.size(), model.nq());
  for (int i = 0; i < model.nq(); ++i) {
    t.labels.push_back(model.coordinates[i].name);
    const double k = model.coordinates[i].motion == MotionType::Rotational ? 180.0 / M_PI : 1.0;
    t.data.col(i) = q.col(i) * k;
  }
  return t;
}

double to_model_units(const Model& model, int coordinate, bool file_in_degrees) {
  return file_in_degrees && model.coordinates[coordinate].motion == MotionType::Rotational ? M_PI / 180.0 : 1.0;
}

Table coordinates_in_model_units(const Model& model, const Table& file, std::vector<int>& columns,
                                 std::vector<int>& missing) {
  Table coords;
  coords.file = file.file;
  coords.time = file.time;
  coords.data.resize(file.rows(), 0);
  columns.clear();
  missing.clear();
  for (int i = 0; i < model.nq(); ++i) {
    const int col = file.find(model.coordinates[i].name, "value");
    if (col < 0) {
      missing.push_back(i);
      continue;
    }
    coords.add_column(model.coordinates[i].name, file.data.col(col) * to_model_units(model, i, file.in_degrees));
    columns.push_back(i);
  }
  if (columns.empty())
    throw InputError(file.file, 0, "the coordinates have no column for any coordinate of " + model.file);
  return coords;
}

Eigen::VectorXd coordinate_reference(const Model& model, const Table& file, int coordinate,
                                     const Eigen::VectorXd& times) {
  const std::string& name = model.coordinates[coordinate].name;
  const int col = file.find(name, "value");
  if (col < 0) throw InputError(file.file, 0, "the coordinates file has no column for coordinate '" + name + "'");
  const double k = to_model_units(model, coordinate, file.in_degrees);
  std::vector<double> x(file.time.data(), file.time.data() + file.rows());
  std::vector<double> y(file.rows());
  for (Eigen::Index r = 0; r < file.rows(); ++r) y[r] = file.data(r, col) * k;
  const FunctionPtr f = make_gcv_spline(3, x, y, 0.0);
  Eigen::VectorXd out(times.size());
  for (Eigen::Index i = 0; i < times.size(); ++i) out[i] = f->value(times[i]);
  return out;
}

Model ToolContext::load_model(const std::string& model_file, const std::vector<std::string>& force_set_files,
                              bool replace) {
  Model model = load_model(model_file);
  for (std::size_t k = 0; k < force_set_files.size(); ++k)
    model = with_force_set(model, force_set_files[k], replace && k == 0);
  std::vector<std::string> w;
  model = without_duplicate_forces(model, w);
  for (const auto& x : w) warn(x);
  return model;
}

Model without_duplicate_forces(const Model& in, std::vector<std::string>& warnings) {
  Model m = in;
  std::set<std::string> seen;
  std::vector<Force> kept;
  for (const Force& f : in.forces) {
    if (!seen.insert(f.name).second) {
      warnings.push_back("force '" + f.name + "' appears twice after force_set_files; the first is used");
      continue;
    }
    kept.push_back(f);
  }
  if (kept.size() == in.forces.size()) return m;
  m.forces = std::move(kept);
  m.finalize();
  return m;
}

}  // namespace cohort
