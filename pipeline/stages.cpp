#include "pipeline/stages.hpp"

#include <fmt/format.h>

#include <cmath>

#include "model/error.hpp"
#include "model/kinematics.hpp"
#include "model/passive_forces.hpp"
#include "pipeline/sto.hpp"
#include "pipeline/tool_common.hpp"
#include "pipeline/trial_loads.hpp"
#include "solvers/filter.hpp"

namespace cohort {

// ---- inverse kinematics ----------------------------------------------------------------------

IkStageOutput run_ik_stage(const IkStageInput& in, const WarningSink& warn) {
  const Model& model = *in.model;
  const MarkerTable& trc = *in.markers;
  if (model.markers.empty()) throw InputError(model.file, 0, "the model has no markers, so IK has nothing to track");
  if (trc.num_frames() == 0) throw InputError(trc.file, 0, "the marker file holds no frame");

  // frames: nearest rows to the clamped start and end, inclusive (OpenSim's IK tool)
  double t0 = trc.time[0], t1 = trc.time[trc.num_frames() - 1];
  if (in.time_range) {
    if (in.time_range->first > t1 || in.time_range->second < t0)
      throw InputError(trc.file, 0, fmt::format("the time range {} to {} s lies outside the marker data ({} to {} s)",
                                                in.time_range->first, in.time_range->second, t0, t1));
    t0 = std::max(t0, in.time_range->first);
    t1 = std::min(t1, in.time_range->second);
  }
  const Eigen::Index i0 = nearest_row(trc.time, t0), i1 = nearest_row(trc.time, t1);
  const Eigen::Index frames = i1 - i0 + 1;

  // marker tasks: applied tasks whose marker is in the data and in the model
  std::vector<IKMarkerTask> tasks;
  std::vector<int> data_col;
  bool any_marker_task = false;
  for (const auto& t : in.tasks) {
    if (!t.marker || !t.apply) continue;
    any_marker_task = true;
    const int im = model.marker_index(t.name);
    const int ic = trc.marker(t.name);
    if (im < 0) {
      warn(fmt::format("{}:{}: IK task marker '{}' is not in the model {}; left out", in.task_source, t.line, t.name,
                       model.file));
      continue;
    }
    if (ic < 0) {
      warn(fmt::format("{}:{}: IK task marker '{}' is not in the marker data {}; left out", in.task_source, t.line,
                       t.name, trc.file));
      continue;
    }
    tasks.push_back({im, t.weight});
    data_col.push_back(ic);
  }
  if (!any_marker_task) {
    // no applied marker task: every data marker the model has, with weight 1 (as OpenSim)
    for (int k = 0; k < trc.num_markers(); ++k) {
      const int im = model.marker_index(trc.names[k]);
      if (im < 0) continue;
      tasks.push_back({im, 1.0});
      data_col.push_back(k);
    }
  }
  if (tasks.empty())
    throw InputError(trc.file, 0, "no marker of the data corresponds to a marker of the model " + model.file);
  if (tasks.size() < 4) warn(fmt::format("IK tracks only {} markers", tasks.size()));

  const std::vector<IKCoordinateTask> ctasks =
      ik_coordinate_tasks(model, in.tasks, in.task_source, in.coordinate_file, trc.time.segment(i0, frames));
  if (const std::string e = in.options.validate(); !e.empty()) throw InputError(in.task_source, 0, e);

  Eigen::MatrixXd xyz = Eigen::MatrixXd::Constant(frames, 3 * model.markers.size(), std::nan(""));
  for (std::size_t k = 0; k < tasks.size(); ++k)
    xyz.middleCols(3 * tasks[k].marker, 3) = trc.xyz.block(i0, 3 * data_col[k], frames, 3);

  InverseKinematicsSolver solver(model, tasks, ctasks, in.options);
  IkStageOutput out;
  out.result = solver.solve(xyz);
  out.tracked_markers = static_cast<int>(tasks.size());
  const Eigen::VectorXd times = trc.time.segment(i0, frames);
  out.motion = motion_table(model, times, out.result.q);

  out.errors.name = "Model Marker Errors from IK";
  out.errors.labels = {"total_squared_error", "marker_error_RMS", "marker_error_max"};
  out.errors.time = times;
  out.errors.data.resize(frames, 3);
  for (Eigen::Index f = 0; f < frames; ++f) {
    // OpenSim divides by every tracked marker, missing ones included (their error counts 0)
    const auto& st = out.result.frames[f];
    out.errors.data(f, 0) = st.total_squared_error;
    out.errors.data(f, 1) = std::sqrt(st.total_squared_error / static_cast<double>(tasks.size()));
    out.errors.data(f, 2) = st.max_error;
    out.worst_rms = std::max(out.worst_rms, st.rms_error);
    if (st.max_error > out.worst_max) {
      out.worst_max = st.max_error;
      out.worst_marker = st.max_error_marker >= 0 ? model.markers[st.max_error_marker].name : "";
    }
  }
  if (in.marker_locations) {
    Table& loc = out.locations;
    loc.name = "Model Marker Locations from IK";
    for (const auto& t : tasks)
      for (const char* ax : {"_tx", "_ty", "_tz"}) loc.labels.push_back(model.markers[t.marker].name + ax);
    loc.time = times;
    loc.data.resize(frames, 3 * tasks.size());
    Workspace ws(model);
    for (Eigen::Index f = 0; f < frames; ++f) {
      forward_kinematics(model, ws, out.result.q.row(f).transpose());
      compute_markers(model, ws);
      for (std::size_t k = 0; k < tasks.size(); ++k)
        loc.data.block<1, 3>(f, 3 * k) = ws.p_G_markers[tasks[k].marker].transpose();
    }
  }
  if (out.result.status != InverseKinematicsResult::Status::Success) warn(out.result.message);
  return out;
}

std::vector<IKCoordinateTask> ik_coordinate_tasks(const Model& model, const std::vector<IKTaskSpec>& tasks,
                                                  const std::string& source, const std::string& coordinate_file,
                                                  const Eigen::VectorXd& times) {
  std::vector<IKCoordinateTask> ctasks;
  Table coord_file;
  bool have_coord_file = false;
  for (const auto& t : tasks) {
    if (t.marker || !t.apply) continue;
    const int ic = model.coordinate_index(t.name);
    if (ic < 0)
      throw InputError(source, t.line, fmt::format("IK coordinate task '{}' names a coordinate the model does not have", t.name));
    if (model.coordinates[ic].locked) continue;  // held at its default anyway
    IKCoordinateTask ct;
    ct.coordinate = ic;
    ct.weight = t.weight;
    if (t.value_type == "default_value") {
      ct.value = model.coordinates[ic].default_value;
    } else if (t.value_type == "manual_value") {
      ct.value = t.value;
    } else {
      if (coordinate_file.empty())
        throw InputError(source, t.line,
                         fmt::format("IK coordinate task '{}' takes its value from_file, but no coordinate_file is given",
                                     t.name));
      if (!have_coord_file) {
        coord_file = read_sto(coordinate_file);
        have_coord_file = true;
      }
      ct.values = coordinate_reference(model, coord_file, ic, times);
    }
    if (ct.weight > 0) ctasks.push_back(ct);
  }
  return ctasks;
}

// ---- inverse dynamics ------------------------------------------------------------------------

IdStageOutput run_id_stage(const IdStageInput& in, const WarningSink& warn) {
  const Model& model = *in.model;
  const Table& file = *in.coordinates;

  // forces that stay: actuators without a controller produce nothing; passive elements act
  // (OpenSim's generalized forces are what the motion needs beyond them); anything else that
  // would act is not modelled by inverse dynamics yet and must not be dropped silently
  std::vector<std::string> warnings;
  const std::vector<bool> off = forces_excluded(model, in.forces_to_exclude, &warnings);
  for (const auto& w : warnings) warn(w);
  std::vector<int> passive;
  for (std::size_t i = 0; i < model.forces.size(); ++i) {
    const Force& f = model.forces[i];
    if (off[i] || !f.enabled || f.category == Force::Category::Actuator) continue;
    if (f.category == Force::Category::Passive && is_modelled_passive_force(f)) {
      passive.push_back(static_cast<int>(i));
      continue;
    }
    throw InputError(model.file, f.line,
                     fmt::format("{} '{}' is not excluded from inverse dynamics (forces_to_exclude), and cohort "
                                 "computes inverse dynamics without {} forces; exclude it",
                                 f.type, f.name, f.category == Force::Category::Muscle ? "muscle" : "passive"));
  }

  // coordinates in model units; a coordinate the file lacks keeps its default (as OpenSim)
  std::vector<int> model_of_col, missing;
  const Table coords = coordinates_in_model_units(model, file, model_of_col, missing);
  for (int i : missing)
    warn(fmt::format("{}: the coordinates have no column for coordinate '{}'; its default value {} is used", file.file,
                     model.coordinates[i].name, model.coordinates[i].default_value));
  if (in.time_range && (in.time_range->first > file.time[file.rows() - 1] || in.time_range->second < file.time[0]))
    throw InputError(file.file, 0,
                     fmt::format("the time range {} to {} s lies outside the coordinates ({} to {} s)",
                                 in.time_range->first, in.time_range->second, file.time[0], file.time[file.rows() - 1]));

  CoordinateFilterOptions fo;
  fo.lowpass_cutoff_hz = in.lowpass_cutoff_hz;
  if (in.time_range) {
    fo.start_time = in.time_range->first;
    fo.end_time = in.time_range->second;
  }
  fo.scheme = DerivativeScheme::inverse_dynamics;
  const SmoothedCoordinates sm = prepare_coordinates(coords, fo);
  if (!sm.ok()) throw InputError(file.file, 0, "cannot prepare the coordinates: " + sm.message);
  for (const auto& w : sm.warnings) warn(w);
  const Eigen::Index frames = sm.time.size();
  IdStageOutput out;
  out.time = sm.time;
  out.q.resize(frames, model.nq());
  Eigen::MatrixXd qd = Eigen::MatrixXd::Zero(frames, model.nq()), qdd = Eigen::MatrixXd::Zero(frames, model.nq());
  for (int i = 0; i < model.nq(); ++i) out.q.col(i).setConstant(model.coordinates[i].default_value);
  for (std::size_t c = 0; c < model_of_col.size(); ++c) {
    out.q.col(model_of_col[c]) = sm.q.col(c);
    qd.col(model_of_col[c]) = sm.qd.col(c);
    qdd.col(model_of_col[c]) = sm.qdd.col(c);
  }
  if (in.loads) {
    if (!in.loads->model_kinematics_file.empty())
      warn("external_loads_model_kinematics_file is ignored, as OpenSim 4.2 and later do");
    out.loads = external_load_series(model, *in.loads, sm.time, out.q);
  }
  out.result = solve_inverse_dynamics(model, out.q, qd, qdd, out.loads);
  if (!passive.empty() && out.result.tau.rows() == frames) {
    Workspace ws(model);
    Eigen::VectorXd tp(model.nq());
    for (Eigen::Index f = 0; f < frames; ++f) {
      const Eigen::VectorXd qf = out.q.row(f).transpose(), qdf = qd.row(f).transpose();
      forward_kinematics(model, ws, qf, qdf);
      tp.setZero();
      for (int i : passive) add_passive_generalized_force(model, ws, model.forces[i], qf, qdf, tp);
      out.result.tau.row(f) -= tp.transpose();
    }
  }
  if (out.result.status != InverseDynamicsResult::Status::Success) warn(out.result.message);

  Table& g = out.generalized_forces;
  g.name = "Inverse Dynamics Generalized Forces";
  g.time = sm.time;
  g.data = out.result.tau;
  for (int i = 0; i < model.nq(); ++i) g.labels.push_back(generalized_force_label(model, i));
  return out;
}

Residuals root_residuals(const Model& model, const IdStageOutput& id) {
  Residuals r;
  // the root: the joint of the first body whose parent is ground and that has coordinates
  int root = -1;
  for (int b = 1; b < model.nbodies(); ++b)
    if (model.joints[b].parent == 0 && model.joints[b].nq > 0) {
      root = b;
      break;
    }
  if (root < 0) return r;
  std::vector<int> trans, rot;
  for (int k : model.joints[root].coordinates)
    (model.coordinates[k].motion == MotionType::Rotational ? rot : trans).push_back(k);
  if (trans.empty()) return r;
  r.force = 0;
  r.moment = 0;
  for (Eigen::Index f = 0; f < id.result.tau.rows(); ++f) {
    double fs = 0, ms = 0;
    for (int k : trans) fs += id.result.tau(f, k) * id.result.tau(f, k);
    for (int k : rot) ms += id.result.tau(f, k) * id.result.tau(f, k);
    r.force = std::max(r.force, std::sqrt(fs));
    r.moment = std::max(r.moment, std::sqrt(ms));
    Vec3 total = Vec3::Zero();
    for (const auto& L : id.loads) total += L.force.row(f).transpose();
    r.peak_external_force = std::max(r.peak_external_force, total.norm());
  }
  // mean COM height along -gravity
  Workspace ws(model);
  const Vec3 up = -model.gravity.normalized();
  double h = 0;
  for (Eigen::Index f = 0; f < id.q.rows(); ++f) {
    forward_kinematics(model, ws, id.q.row(f).transpose());
    Vec3 c = Vec3::Zero();
    for (int b = 1; b < model.nbodies(); ++b) c += model.bodies[b].mass * ws.X_GB[b].apply(model.bodies[b].com);
    h += up.dot(c / model.total_mass());
  }
  r.com_height = id.q.rows() ? h / id.q.rows() : 0;
  return r;
}

}  // namespace cohort
