#pragma once
// `cohort run-tool` for ScaleTool setups, as OpenSim's ScaleTool (opensim-core Tools/ScaleTool.cpp,
// GenericModelMaker.cpp, ModelScaler.cpp, MarkerPlacer.cpp):
//   1. GenericModelMaker: the model_file, its markers replaced/extended by marker_set_file;
//   2. ModelScaler (apply): a scale set of every body at 1 1 1, changed in scaling_order by the
//      measurements (each: the mean over its marker pairs of experimental distance — averaged
//      over the time_range rows — over model distance at the default pose, put on the axes of
//      its bodies) and the manual ScaleSet; then Model::scale with preserve_mass_distribution
//      and the subject mass; writes output_model_file and output_scale_file;
//   3. MarkerPlacer (apply): markers absent from the static trial are deleted; the static pose by
//      IK on the averaged frame with the IK task set (coordinate tasks included); every non-fixed
//      marker moved onto its averaged experimental position; writes output_model_file,
//      output_motion_file (the static pose as 4.x states) and output_marker_file.
// Stricter than OpenSim (which warns and carries on): a measurement marker missing from the
// static trial or the model, a time range outside the data, a manual scale for a body the model
// lacks, and preserve_mass_distribution without a subject mass are InputErrors.
#include <Eigen/Core>
#include <string>
#include <utility>
#include <vector>

#include "model/model.hpp"
#include "model/scaling.hpp"
#include "pipeline/run_tool.hpp"
#include "pipeline/setup.hpp"
#include "solvers/inverse_kinematics.hpp"

namespace cohort {

/// Everything a ScaleTool run made (the files it wrote are listed in report.outputs).
struct ScaleToolOutcome {
  RunToolReport report;
  ScaleSet applied;              ///< ground and every body, as applied (1 1 1 when unscaled)
  std::vector<std::pair<std::string, double>> measured;  ///< each applied measurement's factor
  Model scaled;                  ///< after the ModelScaler (the generic model when it is off)
  Model placed;                  ///< after the MarkerPlacer (= scaled when it is off)
  bool scaled_applied = false, placed_applied = false;
  Eigen::VectorXd static_pose;   ///< the MarkerPlacer's pose (radians / metres)
  double static_time = 0;        ///< its time (the start of the clamped time range)
  IKFrameStatus pose;            ///< marker errors of the static pose
};

/// Runs a ScaleTool setup and returns its products as well as writing them.
ScaleToolOutcome scale_tool(const SetupFile& setup, const RunToolOptions& options);

/// Runs a ScaleTool setup; throws InputError on bad input.
RunToolReport run_scale_tool(const SetupFile& setup, const RunToolOptions& options);

}  // namespace cohort
