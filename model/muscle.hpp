#pragma once
// Muscle mechanics and the other force elements that act in static optimization, as OpenSim 4.x
// computes them:
//
// - Thelen2003Muscle (OpenSim/Actuators/Thelen2003Muscle.cpp): Gaussian active force-length
//   exp(-(l-1)²/KshapeActive), exponential passive force-length, the Thelen 2003 force-velocity
//   relation inverted by Newton's method (calcfvInv, tolerance 1e-6, 100 iterations), fixed-width
//   pennation (MuscleFixedWidthPennationModel) with its maximum pennation angle.
// - Millard2012EquilibriumMuscle (Millard2012EquilibriumMuscle.cpp): the ActiveForceLengthCurve
//   and ForceVelocityCurve as OpenSim's SmoothSegmentedFunction (quintic Bezier segments from
//   SmoothSegmentedFunctionFactory, linear outside their domain), with their property defaults.
//   Its calcActiveFiberForceAlongTendon evaluates the pennation angle at the *normalized* fiber
//   length (an OpenSim quirk that only matters for pennated muscles); reproduced.
// - DeGrooteFregly2016Muscle (DeGrooteFregly2016Muscle.cpp): the analytic curves of De Groote
//   et al. 2016; its rigid-tendon "active fiber force" is not projected on the tendon, as
//   OpenSim's calcInextensibleTendonActiveFiberForce returns it.
// - Schutte1993 / Delp1990 and the *_Deprecated types are read as Thelen2003Muscle (the reader
//   warns).
//
// Static optimization uses a muscle's rigid-tendon active force along the tendon at full
// activation (calcInextensibleTendonActiveFiberForce(s, 1)); with use_muscle_physiology false it
// uses the maximum isometric force instead.
//
// Passive elements: CoordinateLimitForce (Simbody Step stiffness transitions, damping within
// the transitions). Actuators: CoordinateActuator, PointActuator, TorqueActuator — their
// generalized forces per unit control (optimal force included).
#include <Eigen/Core>
#include <array>
#include <string>
#include <vector>

#include "model/workspace.hpp"

namespace cohort {

/// OpenSim's SmoothSegmentedFunction: C2 quintic Bezier segments in (x(u), y(u)) form,
/// evaluated by solving x(u) = x on the segment that holds x, linear beyond [x_min, x_max].
struct SmoothSegmentedCurve {
  std::vector<std::array<double, 6>> ctrl_x, ctrl_y;  ///< per segment
  double x_min = 0, x_max = 0, y_min = 0, y_max = 0, dydx_min = 0, dydx_max = 0;
  double value(double x) const;
};

/// SmoothSegmentedFunctionFactory::createFiberActiveForceLengthCurve.
SmoothSegmentedCurve make_fiber_active_force_length_curve(double x0, double x1, double x2, double x3,
                                                          double ylow, double dydx, double curviness);
/// SmoothSegmentedFunctionFactory::createFiberForceVelocityCurve.
SmoothSegmentedCurve make_fiber_force_velocity_curve(double fmax_e, double dydx_c, double dydx_near_c,
                                                     double dydx_iso, double dydx_e, double dydx_near_e,
                                                     double conc_curviness, double ecc_curviness);

enum class MuscleKind { Thelen2003, Millard2012, DeGrooteFregly2016 };

/// A muscle's constants, built once from its Force (every property with OpenSim's default).
struct MuscleModel {
  MuscleKind kind = MuscleKind::Thelen2003;
  double max_isometric_force = 0, optimal_fiber_length = 0, tendon_slack_length = 0;
  double pennation_at_optimal = 0, max_contraction_velocity = 10;
  // fixed-width pennation
  double maximum_pennation_angle = 0;
  double parallelogram_height = 0, maximum_sin_pennation = 0;
  double minimum_fiber_length = 0, minimum_fiber_length_along_tendon = 0;
  double muscle_minimum_fiber_length = 0;  ///< Millard: max(pennation minimum, min active length)
  // Thelen2003Muscle
  double kshape_active = 0.45, kshape_passive = 5.0, fmax_muscle_strain = 0.6, fmax_tendon_strain = 0.04;
  double af = 0.25, flen = 1.4, fv_linear_extrap_threshold = 0.95, minimum_activation = 0.01;
  // Millard2012EquilibriumMuscle
  SmoothSegmentedCurve active_force_length, force_velocity;
};

/// Builds the model of a muscle Force. `as` forces a kind (OpenSim's testStaticOptimization
/// re-types arm26's Thelen2003Muscle as Millard2012EquilibriumMuscle: the common properties
/// stay, the rest take Millard's defaults). Throws InputError on a property that does not parse.
MuscleModel muscle_model(const Force& force);
MuscleModel muscle_model(const Force& force, MuscleKind as);

/// Rigid-tendon fiber kinematics and force at activation `a` from the musculotendon length
/// (m) and lengthening speed (m/s).
struct RigidTendonFiber {
  double fiber_length = 0, pennation = 0, fiber_velocity = 0;
  double norm_fiber_length = 0, norm_fiber_velocity = 0;
  double active_force_length = 0, force_velocity = 0;
  /// calcInextensibleTendonActiveFiberForce (N).
  double active_force = 0;
};
RigidTendonFiber rigid_tendon_fiber(const MuscleModel& m, double mt_length, double mt_speed, double a = 1.0);

/// Thelen2003Muscle's force-velocity multiplier by inversion of its dlceN(a, fal, Fm) (calcfvInv).
double thelen_fv_inverse(const MuscleModel& m, double a, double fal, double dlceN);

/// The generalized force of a CoordinateLimitForce at (q, q̇) of its coordinate (N·m or N),
/// `properties` the Force's (upper/lower stiffness and limit, damping, transition: OpenSim's
/// units, degrees for rotational coordinates).
double coordinate_limit_force(const Model& model, const Force& force, double q, double qd);

/// Generalized forces (nq) of one actuator at unit control: optimal_force times its unit
/// effect (CoordinateActuator: e_coordinate; PointActuator: Jᵀ of its point and direction;
/// TorqueActuator: J_ωᵀ axis on body A minus the same on body B). Needs poses and ws.S_G.
void actuator_generalized_force(const Model& model, const Workspace& ws, const Force& force,
                                Eigen::Ref<Eigen::VectorXd> tau);

/// Angular-velocity Jacobian of body b (3 x nq, ground coordinates), from ws.S_G.
void angular_jacobian(const Model& model, const Workspace& ws, int b, Eigen::Ref<Eigen::MatrixXd> J);

}  // namespace cohort
