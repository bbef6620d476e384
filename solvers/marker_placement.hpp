#pragma once
// Marker placement, as OpenSim's MarkerPlacer (opensim-core Tools/MarkerPlacer.cpp): the static
// pose q* solves inverse kinematics on one averaged frame of the static trial (marker tasks and
// coordinate tasks, constraints enforced); then every marker that is not `fixed` and has a
// target is moved onto it, in its body frame: p_BM = X_GB(q*)^-1 x_G. The caller averages the
// trial (the pipeline knows the files): OpenSim averages the rows inside [t0, t1] for the pose,
// and the rows from the last at or before t0 to the first at or after t1 for the moved markers.
#include <Eigen/Core>
#include <string>
#include <vector>

#include "model/model.hpp"
#include "solvers/inverse_kinematics.hpp"

namespace cohort {

struct MarkerPlacementOptions {
  /// How the static pose is solved.
  enum class Method {
    /// The converged least-squares optimum (InverseKinematicsSolver, Levenberg-Marquardt).
    converged,
    /// As OpenSim's MarkerPlacer does it: Simbody's Assembler, i.e. limited-memory BFGS (history
    /// 50, Moré-Thuente line search) from `q_start`, stopped when every |∂f/∂q_i|·max(1,|q_i|) /
    /// max(0.1, f) <= `assembler_accuracy`. It stops before the optimum in weakly weighted
    /// directions, as OpenSim does. When any free coordinate is clamped, Simbody's bounded
    /// L-BFGS-B instead (history 50, bounds = the clamped ranges, factr 1e7, the same scaled
    /// projected-gradient test at `assembler_accuracy`). Models with constraints fall back to
    /// `converged`.
    opensim_assembler,
  };
  /// Default: opensim_assembler (reproduces OpenSim's placed markers).
  Method method = Method::opensim_assembler;
  /// OpenSim's AssemblySolver accuracy (default 1e-4, dimensionless).
  double assembler_accuracy = 1e-4;
  /// The static-pose IK of the converged method (accuracy, iterations); constraints are always
  /// enforced.
  InverseKinematicsOptions ik;
  /// Move the markers (MarkerPlacer's move_model_markers, default true); false only solves the pose.
  bool move_markers = true;
  /// "" when valid, else why not.
  std::string validate() const { return ik.validate(); }
};

struct MarkerPlacementResult {
  enum class Status { Success, NotConverged };
  Status status = Status::Success;
  std::string message;
  Model model;                 ///< the model with its markers moved (finalized)
  Eigen::VectorXd q;           ///< the static pose (radians / metres, model order)
  IKFrameStatus pose;          ///< errors of the pose fit (before the markers moved)
  std::vector<int> moved;      ///< indices of the markers moved
  std::vector<int> not_moved;  ///< non-fixed markers left in place (no target: NaN)
  double seconds = 0;
};

/// The objective is Σ w_i |p_i(q) - x_i|² + Σ w_j (q_j - r_j)² with the weights as given (OpenSim
/// divides its marker weights by their sum; the caller does that).
/// `pose_targets` and `marker_targets`: 3·markers of the model, ground frame (m), NaN where a
/// marker has no data. The pose is solved from `q_start` (the model's defaults when empty).
/// std::invalid_argument on wrong sizes or invalid options.
MarkerPlacementResult place_markers(const Model& model, const std::vector<IKMarkerTask>& marker_tasks,
                                    const std::vector<IKCoordinateTask>& coordinate_tasks,
                                    const Eigen::VectorXd& pose_targets, const Eigen::VectorXd& marker_targets,
                                    const MarkerPlacementOptions& options, const Eigen::VectorXd& q_start = {});

}  // namespace cohort
