#pragma once
// Inverse kinematics: per frame, the coordinates q that minimise
//   Σ_markers w_i |p_i(q) − x_i|² + Σ_coordinate tasks w_j (q_j − r_j)²
// subject to the model's constraints, within the ranges of clamped coordinates, with locked
// coordinates held at their default values (OpenSim's InverseKinematicsSolver). Couplers are
// eliminated (the dependent coordinate follows its function) when the constraint weight is
// infinite, else penalised with that weight; point constraints are penalised with the weight
// (a stiff penalty when infinite). Each frame is warm started from the last and solved by
// Levenberg-Marquardt on the normal equations (Ceres' TinySolver algorithm, JᵀJ accumulated
// per marker over its chain's coordinates); a frame that does not converge there or leaves a
// coordinate range is solved again by Ceres with bounds (analytic Jacobians), as is the first
// frame, from the better of two starts (see solve()). (A start extrapolated from the last two
// frames takes 10-35% fewer iterations, but moves weakly observed coordinates, such as
// gait2354's lumbar joint, by up to 0.3 deg within the accuracy: not used.)
#include <Eigen/Core>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include "model/model.hpp"

namespace cohort {

struct InverseKinematicsOptions {
  /// Convergence: relative change of the cost and of the coordinates below this (OpenSim's
  /// `accuracy`, default 1e-5).
  double accuracy = 1e-5;
  /// Weight of the constraint errors; +infinity enforces them (OpenSim's `constraint_weight`).
  double constraint_weight = std::numeric_limits<double>::infinity();
  /// Iteration cap per frame (Levenberg-Marquardt iterations).
  int max_iterations = 200;
  /// Solve the first frame twice — from the default pose, and after first fitting the root
  /// joint alone — and keep the better, so a poor default pose does not end in a wrong minimum.
  bool robust_first_frame = true;
  /// "" when valid, else what is wrong.
  std::string validate() const;
};

/// A marker task: which model marker, its weight (markers without a task are not used).
struct IKMarkerTask {
  int marker = -1;  ///< index into Model::markers
  double weight = 1;
};

/// A coordinate task: keep coordinate `coordinate` near a reference value with a weight. The
/// reference is per frame (`values`, radians/metres) or, when `values` is empty, `value`.
struct IKCoordinateTask {
  int coordinate = -1;
  double weight = 1;
  double value = 0;
  Eigen::VectorXd values;
};

struct IKFrameStatus {
  int iterations = 0;
  bool converged = false;
  double cost = 0;               ///< weighted objective at the solution
  double total_squared_error = 0;  ///< Σ |p_i − x_i|² over the markers present (unweighted), m²
  double rms_error = 0;          ///< sqrt(total / markers present), m
  double max_error = 0;          ///< m
  int max_error_marker = -1;     ///< model marker index of the largest error
  int markers_used = 0;
  double constraint_error = 0;   ///< largest point-constraint or coupler violation
};

struct InverseKinematicsResult {
  enum class Status { Success, PartialFailure, Failure };
  Status status = Status::Success;
  std::string message;
  Eigen::MatrixXd q;  ///< frames x nq, radians/metres, in model coordinate order
  std::vector<IKFrameStatus> frames;
  double solve_seconds = 0;
};

class InverseKinematicsSolver {
 public:
  InverseKinematicsSolver(const Model& model, std::vector<IKMarkerTask> markers,
                          std::vector<IKCoordinateTask> coordinates, InverseKinematicsOptions options);
  ~InverseKinematicsSolver();
  InverseKinematicsSolver(const InverseKinematicsSolver&) = delete;
  InverseKinematicsSolver& operator=(const InverseKinematicsSolver&) = delete;

  /// Solves every frame of `marker_xyz` (frames x 3·markers of the model, ground frame, m;
  /// NaN where a marker is missing: it is left out of that frame). `q_start` seeds frame 0
  /// (model defaults when empty).
  InverseKinematicsResult solve(const Eigen::MatrixXd& marker_xyz, const Eigen::VectorXd& q_start = {});

  /// One frame from `q` (in/out). `targets` is 3·markers of the model (NaN when missing).
  IKFrameStatus solve_frame(Eigen::VectorXd& q, const Eigen::VectorXd& targets, int frame);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace cohort
