#pragma once
// Forward kinematics of a Model: joint transforms, body poses, velocities, markers, Jacobians.
// Free functions on (const Model&, Workspace&, ...), as in Pinocchio.
#include "model/workspace.hpp"

namespace cohort {

/// The transform X_FM of body b's joint at the coordinates q (whole-model vector).
Transform joint_transform(const Model& model, int b, const Eigen::VectorXd& q);

/// X_FM, the motion subspace S_M (columns in the child frame M, one per joint coordinate) and
/// the velocity-product term c_M = Ṡ q̇ of body b's joint.
void joint_motion(const Model& model, int b, const Eigen::VectorXd& q, const Eigen::VectorXd& qd,
                  Transform& X_FM, Eigen::Ref<Matrix6X> S_M, Vec6& c_M);

/// The same through hyper-dual numbers on the transform alone (every joint kind); used for the
/// joints without a hand-written form and by the tests as an independent check.
void joint_motion_by_differentiation(const Model& model, int b, const Eigen::VectorXd& q,
                                     const Eigen::VectorXd& qd, Transform& X_FM,
                                     Eigen::Ref<Matrix6X> S_M, Vec6& c_M);

/// Poses of every body (X_PB, X_GB).
void forward_kinematics(const Model& model, Workspace& ws, const Eigen::VectorXd& q);
/// Poses, motion subspaces (S, S_G), velocities v and velocity-product terms c.
void forward_kinematics(const Model& model, Workspace& ws, const Eigen::VectorXd& q,
                        const Eigen::VectorXd& qd);

/// Every marker in ground (ws.p_G_markers); needs the poses.
void compute_markers(const Model& model, Workspace& ws);
/// A point fixed in body b, in ground.
inline Vec3 point_in_ground(const Workspace& ws, int b, const Vec3& p_B) { return ws.X_GB[b].apply(p_B); }

/// Motion subspaces in ground coordinates (ws.S_G) from the poses; forward_kinematics with
/// speeds does it too.
void compute_ground_subspaces(const Model& model, Workspace& ws, const Eigen::VectorXd& q);

/// d p_G / dq of a point fixed in body b (3 x nq), from ws.S_G.
void point_jacobian(const Model& model, const Workspace& ws, int b, const Vec3& p_G,
                    Eigen::Ref<Eigen::MatrixXd> J);
/// Jacobians of every marker (ws.J_markers, 3 rows each) from ws.S_G and ws.p_G_markers.
void marker_jacobians(const Model& model, Workspace& ws);
/// Spatial Jacobian of body b: [angular velocity; velocity of the point at ground's origin] in
/// ground coordinates per unit q̇ (6 x nq).
void frame_jacobian(const Model& model, const Workspace& ws, int b, Eigen::Ref<Matrix6X> J);

/// true when body `ancestor` is on the path from body b to ground (b included).
bool is_ancestor(const Model& model, int ancestor, int b);

}  // namespace cohort
