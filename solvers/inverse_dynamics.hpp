#pragma once
// Inverse dynamics over a trial: τ(t) = M(q) q̈ + C(q, q̇) + G(q) − Σ Jᵀ f_ext, frame by frame,
// with external loads given as forces and torques in ground applied at points in ground on
// named bodies. Also the residual loads of the root: what the root joint's generalized forces
// mean as a force and moment on the root body (quality metrics).
#include <Eigen/Core>
#include <string>
#include <vector>

#include "model/model.hpp"
#include "model/workspace.hpp"

namespace cohort {

/// One external load over time: on `body`, force (N) and torque (N·m) in ground, applied at a
/// point in ground (m); rows are the frames of the trial.
struct ExternalLoadSeries {
  std::string name;
  int body = -1;
  Eigen::MatrixXd force;   ///< frames x 3
  Eigen::MatrixXd point;   ///< frames x 3
  Eigen::MatrixXd torque;  ///< frames x 3
};

struct InverseDynamicsResult {
  enum class Status { Success, Failure };
  Status status = Status::Success;
  std::string message;
  Eigen::MatrixXd tau;  ///< frames x nq (N·m for rotational, N for translational coordinates)
  double solve_seconds = 0;
};

/// τ for every frame of q, q̇, q̈ (frames x nq, radians/metres) under the external loads.
InverseDynamicsResult solve_inverse_dynamics(const Model& model, const Eigen::MatrixXd& q,
                                             const Eigen::MatrixXd& qd, const Eigen::MatrixXd& qdd,
                                             const std::vector<ExternalLoadSeries>& loads);

/// The loads of frame `frame` as spatial forces on the bodies (body frame, about the origin);
/// `ws` holds the poses of that frame. `fext` is resized to the bodies and overwritten.
void external_forces_at(const Model& model, const Workspace& ws, const std::vector<ExternalLoadSeries>& loads,
                        Eigen::Index frame, std::vector<Vec6>& fext);

/// OpenSim's name of a coordinate's generalized force column: `<name>_moment` for rotational
/// coordinates, `<name>_force` for translational ones (coupled: by the joint axis it drives).
std::string generalized_force_label(const Model& model, int coordinate);

}  // namespace cohort
