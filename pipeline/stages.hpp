#pragma once
// The stages of a trial as functions of in-memory inputs, shared by `cohort run-tool` (one
// OpenSim setup) and `cohort run` (every trial of a manifest), so both write the same numbers.
// Bad input throws InputError; numerical outcomes are statuses in the results.
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "model/model.hpp"
#include "pipeline/external_loads.hpp"
#include "pipeline/setup.hpp"
#include "pipeline/trc.hpp"
#include "solvers/inverse_dynamics.hpp"
#include "solvers/inverse_kinematics.hpp"
#include "solvers/table.hpp"

namespace cohort {

using WarningSink = std::function<void(const std::string&)>;

struct IkStageInput {
  const Model* model = nullptr;
  const MarkerTable* markers = nullptr;
  std::vector<IKTaskSpec> tasks;         ///< from an IKTaskSet; empty: every data marker, weight 1
  std::string task_source;               ///< the file the tasks came from (messages)
  std::string coordinate_file;           ///< for from_file coordinate tasks
  std::optional<std::pair<double, double>> time_range;
  InverseKinematicsOptions options;
  bool marker_locations = false;         ///< also the model marker locations table
};

struct IkStageOutput {
  Table motion;     ///< "Coordinates", every coordinate, rotational ones in degrees
  Table errors;     ///< "Model Marker Errors from IK"
  Table locations;  ///< "Model Marker Locations from IK" (when asked)
  InverseKinematicsResult result;
  int tracked_markers = 0;
  double worst_rms = 0, worst_max = 0;  ///< m, over the frames
  std::string worst_marker;
};

IkStageOutput run_ik_stage(const IkStageInput& in, const WarningSink& warn);

/// The applied IKCoordinateTasks of a task set as solver tasks (OpenSim's value types:
/// default_value, manual_value, or from_file — the coordinate file splined at `times`); locked
/// coordinates and zero weights left out. InputError naming `source` and the task's line.
std::vector<IKCoordinateTask> ik_coordinate_tasks(const Model& model, const std::vector<IKTaskSpec>& tasks,
                                                  const std::string& source, const std::string& coordinate_file,
                                                  const Eigen::VectorXd& times);

struct IdStageInput {
  const Model* model = nullptr;
  const Table* coordinates = nullptr;  ///< a motion as read from file (degrees as its header says)
  const ExternalLoads* loads = nullptr;
  double lowpass_cutoff_hz = -1;
  std::optional<std::pair<double, double>> time_range;
  std::vector<std::string> forces_to_exclude{"Muscles"};
};

struct IdStageOutput {
  Table generalized_forces;  ///< "Inverse Dynamics Generalized Forces"
  InverseDynamicsResult result;
  Eigen::VectorXd time;
  Eigen::MatrixXd q;                      ///< the smoothed coordinates used (model units)
  std::vector<ExternalLoadSeries> loads;  ///< at `time`
};

IdStageOutput run_id_stage(const IdStageInput& in, const WarningSink& warn);

/// Residual loads of an ID result: the largest norm over time of the generalized forces of the
/// root joint's translational coordinates (N) and of its rotational coordinates (N·m); NaN
/// when the root joint has no translations (a fixed-base model has no residuals).
struct Residuals {
  double force = std::numeric_limits<double>::quiet_NaN();
  double moment = std::numeric_limits<double>::quiet_NaN();
  double peak_external_force = 0;  ///< largest norm of the summed external forces (N)
  double com_height = 0;           ///< mean whole-body COM height over the trial (m, along -gravity)
};
Residuals root_residuals(const Model& model, const IdStageOutput& id);

}  // namespace cohort
