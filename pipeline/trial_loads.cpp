#include "pipeline/trial_loads.hpp"

#include <fmt/format.h>

#include <cctype>

#include "model/error.hpp"
#include "model/function.hpp"
#include "model/kinematics.hpp"

namespace cohort {

namespace {

// the body a frame name refers to ("ground", "calcn_r", "/bodyset/calcn_r")
int body_of(const Model& model, const std::string& name, const std::string& file, int line, bool required) {
  std::string n = name;
  if (const auto slash = n.find_last_of('/'); slash != std::string::npos) n = n.substr(slash + 1);
  if (n.empty() || n == "ground") return 0;
  const int b = model.body_index(n);
  if (b < 0 && required)
    throw InputError(file, line, "ExternalForce applied to body '" + name + "', which the model " + model.file + " lacks");
  return b < 0 ? 0 : b;
}

FunctionPtr column_function(const Table& data, int col) {
  std::vector<double> x(data.time.data(), data.time.data() + data.rows()), y(data.rows());
  for (Eigen::Index r = 0; r < data.rows(); ++r) y[r] = data.data(r, col);
  if (data.rows() >= 4) return make_gcv_spline(2, x, y, 0.0);
  if (data.rows() >= 2) return make_piecewise_linear(x, y);
  return make_constant(y[0]);
}

}  // namespace

namespace {

std::string lower(std::string s) {
  for (auto& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

}  // namespace

std::vector<bool> forces_excluded(const Model& model, const std::vector<std::string>& exclude,
                                  std::vector<std::string>* warnings) {
  std::vector<bool> off(model.forces.size(), false);
  for (const auto& e : exclude) {
    const std::string k = lower(e);
    bool matched = false;
    for (std::size_t i = 0; i < model.forces.size(); ++i) {
      const Force& f = model.forces[i];
      const bool hit = k == "all" || (k == "actuators" && f.category != Force::Category::Passive) ||
                       (k == "muscles" && f.category == Force::Category::Muscle) || f.name == e;
      if (hit) off[i] = true;
      matched = matched || hit;
    }
    if (!matched && k != "all" && k != "actuators" && k != "muscles" && warnings)
      warnings->push_back("forces_to_exclude names '" + e + "', which is no force or group of the model");
  }
  return off;
}

std::vector<ExternalLoadSeries> external_load_series(const Model& model, const ExternalLoads& loads,
                                                     const Eigen::VectorXd& times, const Eigen::MatrixXd& q) {
  const Table data = read_external_loads_data(loads);
  const auto cols = resolve_external_load_columns(loads, data);
  // a column with a NaN cannot be splined; OpenSim's data files hold none
  std::vector<ExternalLoadSeries> out;
  Workspace ws(model);
  const Eigen::Index frames = times.size();
  for (std::size_t k = 0; k < loads.forces.size(); ++k) {
    const ExternalForce& ef = loads.forces[k];
    if (!ef.enabled) continue;
    ExternalLoadSeries s;
    s.name = ef.name;
    s.body = body_of(model, ef.applied_to_body, loads.file, ef.line, true);
    if (s.body == 0) continue;  // a load on ground moves nothing
    const int fb = body_of(model, ef.force_expressed_in_body, loads.file, ef.line, false);
    const int pb = body_of(model, ef.point_expressed_in_body, loads.file, ef.line, false);
    auto series = [&](const std::array<int, 3>& c) {
      Eigen::MatrixXd m = Eigen::MatrixXd::Zero(frames, 3);
      if (c[0] < 0) return m;
      for (int a = 0; a < 3; ++a) {
        for (Eigen::Index r = 0; r < data.rows(); ++r)
          if (!std::isfinite(data.data(r, c[a])))
            throw InputError(data.file, 0, fmt::format("column '{}' holds a missing or non-finite value at t = {}",
                                                       data.labels[c[a]], data.time[r]));
        const FunctionPtr f = column_function(data, c[a]);
        for (Eigen::Index i = 0; i < frames; ++i) m(i, a) = f->value(times[i]);
      }
      return m;
    };
    s.force = series(cols[k].force);
    s.torque = series(cols[k].torque);
    Eigen::MatrixXd p = series(cols[k].point);
    s.point = Eigen::MatrixXd::Zero(frames, 3);
    for (Eigen::Index i = 0; i < frames; ++i) {
      if (fb != 0 || pb != 0 || !cols[k].has_point()) {
        forward_kinematics(model, ws, q.row(i).transpose());
        const Mat3& R = ws.X_GB[fb].R;
        s.force.row(i) = (R * s.force.row(i).transpose()).transpose();
        s.torque.row(i) = (R * s.torque.row(i).transpose()).transpose();
        // no point given: the body's origin
        s.point.row(i) = cols[k].has_point() ? ws.X_GB[pb].apply(p.row(i).transpose()).transpose()
                                             : ws.X_GB[s.body].p.transpose();
      } else {
        s.point.row(i) = p.row(i);
      }
    }
    out.push_back(std::move(s));
  }
  return out;
}

}  // namespace cohort
