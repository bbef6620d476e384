#pragma once
// Rigid-body dynamics on the tree: RNEA, CRBA, nonlinear effects and ABA (Featherstone).
// Gravity is the model's; external forces are spatial forces per body, in the body frame about
// the body origin ([moment; force]), as spatial_force_on_body() builds them.
#include <vector>

#include "model/kinematics.hpp"

namespace cohort {

/// Inverse dynamics: τ = M(q) q̈ + C(q, q̇) + G(q) − Σ Jᵀ f_ext. Fills and returns ws.tau.
const Eigen::VectorXd& rnea(const Model& model, Workspace& ws, const Eigen::VectorXd& q,
                            const Eigen::VectorXd& qd, const Eigen::VectorXd& qdd,
                            const std::vector<Vec6>* f_ext = nullptr);

/// C(q, q̇) + G(q) (RNEA with q̈ = 0).
const Eigen::VectorXd& nonlinear_effects(const Model& model, Workspace& ws,
                                         const Eigen::VectorXd& q, const Eigen::VectorXd& qd);

/// The joint-space mass matrix M(q) (ws.M, both triangles).
const Eigen::MatrixXd& crba(const Model& model, Workspace& ws, const Eigen::VectorXd& q);

/// Forward dynamics: q̈ = M⁻¹ (τ − C − G + Σ Jᵀ f_ext). Fills and returns ws.qdd.
const Eigen::VectorXd& aba(const Model& model, Workspace& ws, const Eigen::VectorXd& q,
                           const Eigen::VectorXd& qd, const Eigen::VectorXd& tau,
                           const std::vector<Vec6>* f_ext = nullptr);

/// A force (and torque) given in ground, applied at a point given in ground, as the spatial
/// force on body b in its frame about its origin. Needs the poses in ws.
Vec6 spatial_force_on_body(const Workspace& ws, int b, const Vec3& force_G, const Vec3& point_G,
                           const Vec3& torque_G = Vec3::Zero());

/// Kinetic energy ½ q̇ᵀ M q̇ from the body velocities (needs forward_kinematics with speeds).
double kinetic_energy(const Model& model, const Workspace& ws);
/// Gravitational potential energy −Σ m g·c (needs the poses).
double potential_energy(const Model& model, const Workspace& ws);

}  // namespace cohort
