#pragma once
// The passive force elements of a model, as OpenSim applies them, in generalized forces:
// - CoordinateLimitForce (model/muscle.hpp: coordinate_limit_force);
// - SpringGeneralizedForce (OpenSim/Actuators/SpringGeneralizedForce.cpp):
//   τ = −stiffness (q − rest_length) − viscosity q̇ on its coordinate;
// - PointToPointSpring (OpenSim/Simulation/Model/PointToPointSpring.cpp, Simbody's
//   Force::TwoPointLinearSpring): a tension k (d − d0) between point1 on body1 and point2 on
//   body2, d their distance, pulling them together when stretched: τ = −k (d − d0) ∂d/∂q.
// Static optimization, inverse dynamics and forward dynamics take them from here.
#include <Eigen/Core>

#include "model/model.hpp"
#include "model/workspace.hpp"

namespace cohort {

/// Whether cohort applies this passive element (the types above).
bool is_modelled_passive_force(const Force& f);

/// Adds the generalized forces (nq) of passive element `f` at (q, q̇) to `tau`; ws must hold
/// the poses and ground subspaces of q (forward_kinematics with speeds, or
/// compute_ground_subspaces). Returns its scalar output as OpenSim records it: the
/// generalized force of a coordinate element, the tension of a point-to-point spring.
double add_passive_generalized_force(const Model& model, const Workspace& ws, const Force& f, const Eigen::VectorXd& q,
                                     const Eigen::VectorXd& qd, Eigen::Ref<Eigen::VectorXd> tau);

/// Its potential energy at q (J): CoordinateLimitForce's is computed where it is reported;
/// here the springs': ½ k (q − q0)² and ½ k (d − d0)².
double spring_potential_energy(const Model& model, const Workspace& ws, const Force& f, const Eigen::VectorXd& q);

}  // namespace cohort
