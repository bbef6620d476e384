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
#include "pipeline/run_scale.hpp"
#include "pipeline/run_so.hpp"
#include "pipeline/run_cmc.hpp"
#include "pipeline/stages.hpp"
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
  if (!std::filesystem::exists(s.marker_file))
    throw setup.error(setup.node().child("marker_file"), "the marker file '" + s.marker_file + "' does not exist");
  const MarkerTable trc = read_trc(s.marker_file);
  for (const auto& w : trc.warnings) ctx.warn(trc.file + ": " + w);
  if (s.time_range) {
    const double t0 = trc.time[0], t1 = trc.time[trc.num_frames() - 1];
    if (s.time_range->first > t1 || s.time_range->second < t0)
      throw setup.error(setup.node().child("time_range"),
                        fmt::format("time_range {} {} lies outside the marker data ({} to {} s in {})",
                                    s.time_range->first, s.time_range->second, t0, t1, s.marker_file));
  }
  if (std::isfinite(s.constraint_weight) && (!model.couplers.empty() || !model.point_constraints.empty()))
    ctx.warn(fmt::format("constraint_weight {} is ignored and the model's constraints are enforced, as OpenSim 4.1 "
                         "and later do", s.constraint_weight));
  IkStageInput in;
  in.model = &model;
  in.markers = &trc;
  in.tasks = s.tasks;
  in.task_source = setup.path();
  in.coordinate_file = s.coordinate_file;
  in.time_range = s.time_range;
  in.options.accuracy = s.accuracy;
  in.options.constraint_weight = std::numeric_limits<double>::infinity();
  in.marker_locations = s.report_marker_locations;
  const Eigen::Index frames_guess = trc.num_frames();
  ctx.log(fmt::format("inverse kinematics: {} ({} frames in the file)", s.marker_file, frames_guess));
  const IkStageOutput out = run_ik_stage(in, [&](const std::string& w) { ctx.warn(w); });
  rep.seconds = out.result.solve_seconds;
  const Eigen::Index frames = out.motion.rows();
  if (!s.output_motion_file.empty()) {
    const std::string path = ctx.output_path(s.output_motion_file, setup.folder());
    write_sto(out.motion, path);
    rep.outputs.push_back(path);
  }
  const std::string& name = s.name;  // OpenSim names the files after the tool, even unnamed
  if (s.report_errors) {
    const std::string path = ctx.output_path(name + "_ik_marker_errors.sto", s.results_directory);
    write_sto(out.errors, path);
    rep.outputs.push_back(path);
  }
  if (s.report_marker_locations) {
    const std::string path = ctx.output_path(name + "_ik_model_marker_locations.sto", s.results_directory);
    write_sto(out.locations, path);
    rep.outputs.push_back(path);
  }
  ctx.log(fmt::format("inverse kinematics done: {} frames, {} markers, {:.3f} ms per frame; marker RMS error up to "
                      "{:.2f} mm, largest {:.2f} mm ({})",
                      frames, out.tracked_markers, 1e3 * out.result.solve_seconds / std::max<Eigen::Index>(frames, 1),
                      1e3 * out.worst_rms, 1e3 * out.worst_max, out.worst_marker));
  return rep;
}

}  // namespace

RunToolReport run_tool(const std::string& setup_path, const RunToolOptions& options) {
  if (!fs::exists(setup_path)) throw InputError(setup_path, 0, "the setup file does not exist");
  const SetupFile setup(setup_path);
  const std::string& tool = setup.tool();
  if (tool == "InverseKinematicsTool") return run_ik(setup, options);
  if (tool == "InverseDynamicsTool") return run_inverse_dynamics_tool(setup, options);
  if (tool == "ScaleTool") return run_scale_tool(setup, options);
  if (tool == "AnalyzeTool") return run_static_optimization_tool(setup, options);
  if (tool == "CMCTool") return run_cmc_tool(setup, options);
  throw setup.error(setup.node(), "cohort run-tool does not run <" + tool +
                                      "> setups yet (it runs ScaleTool, InverseKinematicsTool, InverseDynamicsTool and "
                                      "AnalyzeTool with StaticOptimization, CMCTool)");
}

}  // namespace cohort
