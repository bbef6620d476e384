// `cohort run-tool` for InverseDynamicsTool setups, as OpenSim 4.x's InverseDynamicsTool::run:
// coordinates (degrees -> radians), padding + 3rd-order Butterworth when a cutoff is given,
// quintic interpolating splines for q, q̇, q̈, external loads through cubic interpolating
// splines, forces_to_exclude, and the generalized forces in multibody-tree order.
#include <fmt/format.h>

#include <cctype>
#include <cmath>

#include "model/error.hpp"
#include "model/kinematics.hpp"
#include "pipeline/external_loads.hpp"
#include "pipeline/sto.hpp"
#include "pipeline/tool_common.hpp"
#include "pipeline/trial_loads.hpp"
#include "solvers/filter.hpp"
#include "solvers/inverse_dynamics.hpp"

namespace cohort {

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

RunToolReport run_inverse_dynamics_tool(const SetupFile& setup, const RunToolOptions& opt) {
  RunToolReport rep;
  rep.tool = setup.tool();
  const InverseDynamicsSetup s = read_inverse_dynamics_setup(setup);
  ToolContext ctx(setup, opt, rep);
  const Model model = ctx.load_model(s.model_file);

  // forces that stay: actuators without a controller produce nothing; anything else that
  // would act is not modelled by inverse dynamics yet and must not be dropped silently
  std::vector<std::string> warnings;
  const std::vector<bool> off = forces_excluded(model, s.forces_to_exclude, &warnings);
  for (const auto& w : warnings) ctx.warn(w);
  for (std::size_t i = 0; i < model.forces.size(); ++i) {
    const Force& f = model.forces[i];
    if (off[i] || !f.enabled || f.category == Force::Category::Actuator) continue;
    throw InputError(model.file, f.line,
                     fmt::format("{} '{}' is not excluded from inverse dynamics (forces_to_exclude), and cohort "
                                 "computes inverse dynamics without {} forces; exclude it or use static optimization",
                                 f.type, f.name, f.category == Force::Category::Muscle ? "muscle" : "passive"));
  }

  // coordinates in model units; a coordinate the file lacks keeps its default (as OpenSim)
  const Table file = read_sto(s.coordinates_file);
  Table coords;
  coords.file = file.file;
  coords.time = file.time;
  coords.data.resize(file.rows(), 0);
  std::vector<int> model_of_col;
  for (int i = 0; i < model.nq(); ++i) {
    const int col = file.find(model.coordinates[i].name, "value");
    if (col < 0) {
      ctx.warn(fmt::format("{}: the coordinates file has no column for coordinate '{}'; its default value {} is used",
                           s.coordinates_file, model.coordinates[i].name, model.coordinates[i].default_value));
      continue;
    }
    coords.add_column(model.coordinates[i].name, file.data.col(col) * to_model_units(model, i, file.in_degrees));
    model_of_col.push_back(i);
  }
  if (model_of_col.empty())
    throw InputError(s.coordinates_file, 0, "the coordinates file has no column for any coordinate of " + model.file);
  if (s.time_range && (s.time_range->first > file.time[file.rows() - 1] || s.time_range->second < file.time[0]))
    throw setup.error(setup.node().child("time_range"),
                      fmt::format("time_range {} {} lies outside the coordinates ({} to {} s in {})", s.time_range->first,
                                  s.time_range->second, file.time[0], file.time[file.rows() - 1], s.coordinates_file));

  CoordinateFilterOptions fo;
  fo.lowpass_cutoff_hz = s.lowpass_cutoff;
  if (s.time_range) {
    fo.start_time = s.time_range->first;
    fo.end_time = s.time_range->second;
  }
  fo.scheme = DerivativeScheme::inverse_dynamics;
  const SmoothedCoordinates sm = prepare_coordinates(coords, fo);
  if (!sm.ok()) throw InputError(s.coordinates_file, 0, "cannot prepare the coordinates: " + sm.message);
  for (const auto& w : sm.warnings) ctx.warn(w);
  const Eigen::Index frames = sm.time.size();
  Eigen::MatrixXd q(frames, model.nq()), qd = Eigen::MatrixXd::Zero(frames, model.nq()),
      qdd = Eigen::MatrixXd::Zero(frames, model.nq());
  for (int i = 0; i < model.nq(); ++i) q.col(i).setConstant(model.coordinates[i].default_value);
  for (std::size_t c = 0; c < model_of_col.size(); ++c) {
    q.col(model_of_col[c]) = sm.q.col(c);
    qd.col(model_of_col[c]) = sm.qd.col(c);
    qdd.col(model_of_col[c]) = sm.qdd.col(c);
  }

  // external loads
  std::vector<ExternalLoadSeries> loads;
  if (!s.external_loads_file.empty()) {
    const ExternalLoads el = read_external_loads(s.external_loads_file);
    if (!el.model_kinematics_file.empty())
      ctx.warn("external_loads_model_kinematics_file is ignored, as OpenSim 4.2 and later do");
    loads = external_load_series(model, el, sm.time, q);
  }

  ctx.log(fmt::format("inverse dynamics: {} frames ({} to {} s), {} external loads{}", frames, sm.time[0],
                      sm.time[frames - 1], loads.size(),
                      s.lowpass_cutoff > 0 ? fmt::format(", coordinates low-passed at {} Hz", s.lowpass_cutoff) : ""));
  const InverseDynamicsResult res = solve_inverse_dynamics(model, q, qd, qdd, loads);
  rep.seconds = res.solve_seconds;
  if (res.status != InverseDynamicsResult::Status::Success) ctx.warn(res.message);

  Table out;
  out.name = "Inverse Dynamics Generalized Forces";
  out.time = sm.time;
  out.data = res.tau;
  for (int i = 0; i < model.nq(); ++i) out.labels.push_back(generalized_force_label(model, i));
  std::string name = s.output_gen_force_file.empty() ? "inverse_dynamics.sto" : s.output_gen_force_file;
  if (name.find('.') == std::string::npos) name += ".sto";
  const std::string path = ctx.output_path(name, s.results_directory);
  write_sto(out, path);
  rep.outputs.push_back(path);
  ctx.log(fmt::format("inverse dynamics done: {:.1f} us per frame", 1e6 * res.solve_seconds / std::max<Eigen::Index>(frames, 1)));
  return rep;
}

}  // namespace cohort
