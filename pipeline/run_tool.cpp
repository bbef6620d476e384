#include "pipeline/run_tool.hpp"

#include <fmt/format.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <ostream>

#include "model/error.hpp"
#include "model/kinematics.hpp"
#include "model/osim_reader.hpp"
#include "pipeline/setup.hpp"
#include "pipeline/sto.hpp"
#include "pipeline/tool_common.hpp"
#include "pipeline/trc.hpp"
#include "solvers/inverse_kinematics.hpp"

namespace cohort {

namespace fs = std::filesystem;

namespace {

// ---- InverseKinematicsTool -----------------------------------------------------------------

RunToolReport run_ik(const SetupFile& setup, const RunToolOptions& opt) {
  RunToolReport rep;
  rep.tool = setup.tool();
  const InverseKinematicsSetup s = read_inverse_kinematics_setup(setup);
  ToolContext ctx(setup, opt, rep);
  const Model model = ctx.load_model(s.model_file);
  const MarkerTable trc = read_trc(s.marker_file);
  if (model.markers.empty()) throw InputError(model.file, 0, "the model has no markers, so IK has nothing to track");

  // frames: nearest rows to the clamped start and end, inclusive (OpenSim's IK tool)
  double t0 = trc.time[0], t1 = trc.time[trc.num_frames() - 1];
  if (s.time_range) {
    if (s.time_range->first > t1 || s.time_range->second < t0)
      throw setup.error(setup.node().child("time_range"),
                        fmt::format("time_range {} {} lies outside the marker data ({} to {} s in {})",
                                    s.time_range->first, s.time_range->second, t0, t1, s.marker_file));
    t0 = std::max(t0, s.time_range->first);
    t1 = std::min(t1, s.time_range->second);
  }
  const Eigen::Index i0 = nearest_row(trc.time, t0), i1 = nearest_row(trc.time, t1);
  const Eigen::Index frames = i1 - i0 + 1;

  // marker tasks: applied tasks whose marker is in the data and in the model
  std::vector<IKMarkerTask> tasks;
  std::vector<int> data_col;  // per task, its marker column in the trc
  bool any_marker_task = false;
  for (const auto& t : s.tasks) {
    if (!t.marker || !t.apply) continue;
    any_marker_task = true;
    const int im = model.marker_index(t.name);
    const int ic = trc.marker(t.name);
    if (im < 0) {
      ctx.warn(fmt::format("{}:{}: IK task marker '{}' is not in the model {}; left out", setup.path(), t.line, t.name,
                           model.file));
      continue;
    }
    if (ic < 0) {
      ctx.warn(fmt::format("{}:{}: IK task marker '{}' is not in the marker data {}; left out", setup.path(), t.line,
                           t.name, s.marker_file));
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
    throw InputError(s.marker_file, 0, "no marker of the data corresponds to a marker of the model " + model.file);
  if (tasks.size() < 4) ctx.warn(fmt::format("only {} markers to track", tasks.size()));

  // coordinate tasks
  std::vector<IKCoordinateTask> ctasks;
  Table coord_file;
  bool have_coord_file = false;
  for (const auto& t : s.tasks) {
    if (t.marker || !t.apply) continue;
    const int ic = model.coordinate_index(t.name);
    if (ic < 0)
      throw setup.error(setup.node(), fmt::format("line {}: IK coordinate task '{}' names a coordinate the model "
                                                  "does not have", t.line, t.name));
    if (model.coordinates[ic].locked) continue;  // held at its default anyway
    IKCoordinateTask ct;
    ct.coordinate = ic;
    ct.weight = t.weight;
    if (t.value_type == "default_value") {
      ct.value = model.coordinates[ic].default_value;
    } else if (t.value_type == "manual_value") {
      ct.value = t.value;
    } else {
      if (s.coordinate_file.empty())
        throw setup.error(setup.node(), fmt::format("line {}: IK coordinate task '{}' takes its value from_file but the "
                                                    "setup names no coordinate_file", t.line, t.name));
      if (!have_coord_file) {
        coord_file = read_sto(s.coordinate_file);
        have_coord_file = true;
      }
      ct.values = coordinate_reference(model, coord_file, ic, trc.time.segment(i0, frames));
    }
    if (ct.weight > 0) ctasks.push_back(ct);
  }

  if (std::isfinite(s.constraint_weight) && (!model.couplers.empty() || !model.point_constraints.empty()))
    ctx.warn(fmt::format("constraint_weight {} is ignored and the model's constraints are enforced, as OpenSim 4.1 "
                         "and later do", s.constraint_weight));
  InverseKinematicsOptions io;
  io.accuracy = s.accuracy;
  io.constraint_weight = std::numeric_limits<double>::infinity();
  if (const std::string e = io.validate(); !e.empty()) throw setup.error(setup.node(), e);

  // targets in the model's marker order
  Eigen::MatrixXd xyz = Eigen::MatrixXd::Constant(frames, 3 * model.markers.size(), std::nan(""));
  for (std::size_t k = 0; k < tasks.size(); ++k)
    xyz.middleCols(3 * tasks[k].marker, 3) = trc.xyz.block(i0, 3 * data_col[k], frames, 3);

  ctx.log(fmt::format("inverse kinematics: {} frames ({} to {} s), {} markers, {} coordinate tasks", frames,
                      trc.time[i0], trc.time[i1], tasks.size(), ctasks.size()));
  InverseKinematicsSolver solver(model, tasks, ctasks, io);
  const InverseKinematicsResult res = solver.solve(xyz);
  rep.seconds = res.solve_seconds;
  if (res.status != InverseKinematicsResult::Status::Success) ctx.warn(res.message);

  const Eigen::VectorXd times = trc.time.segment(i0, frames);
  // the motion: every coordinate in model order, rotational ones in degrees
  if (!s.output_motion_file.empty()) {
    const std::string path = ctx.output_path(s.output_motion_file, setup.folder());
    write_sto(motion_table(model, times, res.q), path);
    rep.outputs.push_back(path);
  }
  const std::string& name = s.name;  // OpenSim names the files after the tool, even unnamed
  if (s.report_errors) {
    Table err;
    err.name = "Model Marker Errors from IK";
    err.labels = {"total_squared_error", "marker_error_RMS", "marker_error_max"};
    err.time = times;
    err.data.resize(frames, 3);
    for (Eigen::Index f = 0; f < frames; ++f) {
      // OpenSim divides by every tracked marker, missing ones included (their error counts 0)
      const auto& st = res.frames[f];
      err.data(f, 0) = st.total_squared_error;
      err.data(f, 1) = std::sqrt(st.total_squared_error / static_cast<double>(tasks.size()));
      err.data(f, 2) = st.max_error;
    }
    const std::string path = ctx.output_path(name + "_ik_marker_errors.sto", s.results_directory);
    write_sto(err, path);
    rep.outputs.push_back(path);
  }
  if (s.report_marker_locations) {
    Table loc;
    loc.name = "Model Marker Locations from IK";
    for (const auto& t : tasks)
      for (const char* ax : {"_tx", "_ty", "_tz"}) loc.labels.push_back(model.markers[t.marker].name + ax);
    loc.time = times;
    loc.data.resize(frames, 3 * tasks.size());
    Workspace ws(model);
    for (Eigen::Index f = 0; f < frames; ++f) {
      forward_kinematics(model, ws, res.q.row(f).transpose());
      compute_markers(model, ws);
      for (std::size_t k = 0; k < tasks.size(); ++k)
        loc.data.block<1, 3>(f, 3 * k) = ws.p_G_markers[tasks[k].marker].transpose();
    }
    const std::string path = ctx.output_path(name + "_ik_model_marker_locations.sto", s.results_directory);
    write_sto(loc, path);
    rep.outputs.push_back(path);
  }
  double worst_rms = 0, worst_max = 0;
  for (const auto& st : res.frames) {
    worst_rms = std::max(worst_rms, st.rms_error);
    worst_max = std::max(worst_max, st.max_error);
  }
  ctx.log(fmt::format("inverse kinematics done: {:.3f} ms per frame; marker RMS error up to {:.2f} mm, largest {:.2f} mm",
                      1e3 * res.solve_seconds / std::max<Eigen::Index>(frames, 1), 1e3 * worst_rms, 1e3 * worst_max));
  return rep;
}

}  // namespace

RunToolReport run_tool(const std::string& setup_path, const RunToolOptions& options) {
  if (!fs::exists(setup_path)) throw InputError(setup_path, 0, "the setup file does not exist");
  const SetupFile setup(setup_path);
  const std::string& tool = setup.tool();
  if (tool == "InverseKinematicsTool") return run_ik(setup, options);
  if (tool == "InverseDynamicsTool") return run_inverse_dynamics_tool(setup, options);
  throw setup.error(setup.node(), "cohort run-tool does not run <" + tool +
                                      "> setups yet (it runs InverseKinematicsTool and InverseDynamicsTool)");
}

}  // namespace cohort
