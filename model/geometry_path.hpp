#pragma once
// Muscle paths as OpenSim 4.x computes them (OpenSim/Simulation/Model/GeometryPath.cpp,
// OpenSim/Simulation/Wrap/*): the active path points in ground at a state (a
// ConditionalPathPoint is active while its coordinate lies within [range_min, range_max]; a
// MovingPathPoint's x, y, z are functions of coordinates), the wrap objects applied in their
// PathWrap order over their 1-based point range (GeometryPath::applyWrapObjects: a mandatory
// wrap wins, else the wrap that lengthens the path least; up to 8 passes when a path has more
// than one wrap), the musculotendon length, its lengthening speed and the moment arms.
//
// Wrapping: WrapCylinder follows WrapCylinder::wrapLine (quadrant constraint, tangent points,
// far-side / long wraps, the spiral path and, for paths with more than one wrap, the 0.1-degree
// tangency adjustment of _make_spiral_path, as OpenSim runs without visualization).
// WrapEllipsoid follows WrapEllipsoid::wrapLine (normalization by 3/Σradii, the hybrid / axial /
// midpoint methods with the fan blend, the quadrant flip, calcTangentPoint's damped Gauss-Newton,
// the 1 mm polyline of CalcDistanceOnEllipsoid and its far-side retry). WrapSphere follows
// WrapSphere::wrapLine (a wrap only when the straight segment enters the sphere; the quadrant
// picks the side; a far-side wrap reports OpenSim's negative surface length -(2 pi - angle) r).
// WrapTorus follows WrapTorus::wrapLine (the closest point of the tube's centre circle to the
// line, from OpenSim's residual, then a 10000-long "+x" cylinder of the inner radius tangent to
// the circle there; the residual's root is converged to round-off where OpenSim's lmdif stops at
// 1e-4, and where the cylinder does not wrap, OpenSim's stale previous-wrap result is replaced by
// no wrap). PathState::unsupported_wraps counts wraps over any other type.
//
// Moment arms follow OpenSim's sign convention r = -dL/dq and are the exact derivative of the
// length as computed. On straight segments that is dL/dq = sum over segments of
// e_i . (J(p_{i+1}) - J(p_i)). Over a wrap object, the tangent points also move with the points
// the path runs between, and OpenSim's wrap algorithms are heuristics (planar constructions, a
// 1 mm polyline, tangency to 0.1 degree), not exact shortest paths. So tension along the
// segments with the tangent points fixed in the wrap body (OpenSim's MomentArmSolver) is not
// -dL/dq there: on arm26 they differ by up to 0.6 mm. cohort differentiates the wrap algorithms
// themselves, in forward-mode dual numbers (ceres::Jet) seeded with the bodies' motion per
// coordinate. Branches compare values only, and the Newton roots of the closest-point problems
// get their implicit derivative. The moment arms are then -dL/dq to round-off.
//
// OpenSim's dynamics do not use -dL/dq over a wrap: the lengthening speed a muscle sees and the
// forces its tension applies both come from the segments' directions with the tangent points
// moving with the wrap body (path_tension_jacobian), the force system of a cable lying along the
// computed path. Static optimization, CMC and forward simulation use that Jacobian J, as OpenSim
// does (speed J q̇, forces -T J^T: the tension's power is what the muscle sees through that
// speed). With -dL/dq instead, the arm26 standards of static optimization were 3 times further
// off (worst activation RMS 0.0020 against 0.00056), and CMC's too.
//
// The coupled-coordinate variant adds, for an independent coordinate of a
// CoordinateCouplerConstraint, the dependent coordinate's partial times the coupling derivative
// (OpenSim's MomentArmSolver projects the unit speed onto the constraints).
#include <Eigen/Core>
#include <vector>

#include "model/workspace.hpp"

namespace cohort {

/// One point of a path at a state.
struct PathPointAtState {
  int body = 0;                  ///< the body it moves with
  Vec3 p_B = Vec3::Zero();       ///< in that body's frame
  Vec3 p_G = Vec3::Zero();       ///< in ground
  int path_point = -1;           ///< index into GeometryPath::points, -1 for a wrap tangent point
  int wrap = -1;                 ///< index into GeometryPath::wraps for a tangent point
};

/// The wrapped path at one state.
struct PathState {
  /// Active path points and wrap tangent points, in path order.
  std::vector<PathPointAtState> points;
  /// Per segment i (points[i] -> points[i+1]): the length over a wrap surface, or -1 for a
  /// straight segment.
  std::vector<double> surface_length;
  double length = 0;          ///< musculotendon length (m)
  int unsupported_wraps = 0;  ///< active wraps over objects that are not implemented (skipped)
};

/// Computes the path at q; ws holds the poses for q (forward_kinematics(model, ws, q)).
void compute_path(const Model& model, const Workspace& ws, const Eigen::VectorXd& q,
                  const GeometryPath& path, PathState& state);

/// The musculotendon length (m) at q; ws holds the poses for q.
double geometry_path_length(const Model& model, const Workspace& ws, const Eigen::VectorXd& q,
                            const GeometryPath& path);

/// dL/dq (1 x nq) of a computed path state; ws needs the poses and ws.S_G
/// (compute_ground_subspaces or forward_kinematics with speeds). Partial derivatives: every
/// coordinate independent. Exact for wrapped paths too (the wrap algorithms are differentiated).
void path_length_gradient(const Model& model, const Workspace& ws, const Eigen::VectorXd& q,
                          const GeometryPath& path, const PathState& state,
                          Eigen::Ref<Eigen::VectorXd> dL_dq);

/// The path's tension Jacobian J (1 x nq) as OpenSim's dynamics use it: its lengthening speed
/// J . q̇ (GeometryPath::calcLengthTimeDerivative) and the generalized forces -T J^T of a tension
/// T (GeometryPath::addInEquivalentForces), from the straight segments' directions, a wrap's
/// tangent points moving with the wrap body. J = dL/dq on a path without wraps; over a wrap it
/// is not (see the top of this file), and this is the one that reproduces OpenSim's static
/// optimization and CMC. Muscle dynamics (static optimization, CMC, forward simulation) use it;
/// moment arms are -dL/dq. ws needs the poses and ws.S_G.
void path_tension_jacobian(const Model& model, const Workspace& ws, const Eigen::VectorXd& q,
                           const GeometryPath& path, const PathState& state, Eigen::Ref<Eigen::VectorXd> J);

/// OpenSim's moment arms r = -dL/dq about every coordinate (partials), for the path at q.
/// ws needs the poses and ws.S_G.
void geometry_path_moment_arms(const Model& model, const Workspace& ws, const Eigen::VectorXd& q,
                               const GeometryPath& path, Eigen::Ref<Eigen::VectorXd> r);

/// Moment arms with the model's enabled CoordinateCouplerConstraints taken into account, as
/// OpenSim's MomentArmSolver reports them: r_i = -(dL/dq_i + sum_dep dL/dq_dep dq_dep/dq_i)
/// for independent coordinates; a dependent coordinate reports its partial.
void coupled_moment_arms(const Model& model, const Eigen::VectorXd& q,
                         const Eigen::VectorXd& partial_moment_arms, Eigen::Ref<Eigen::VectorXd> r);

/// Lengthening speed dL/dt = dL/dq . q̇ (m/s).
double geometry_path_lengthening_speed(const Model& model, const Workspace& ws,
                                       const Eigen::VectorXd& q, const Eigen::VectorXd& qd,
                                       const GeometryPath& path);

}  // namespace cohort
