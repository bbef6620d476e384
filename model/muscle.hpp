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
  // first-order activation dynamics (Thelen2003Muscle, MuscleFirstOrderActivationDynamicModel;
  // Millard2012: 0.01 / 0.04; DeGrooteFregly2016: 0.015 / 0.06)
  double activation_time_constant = 0.015, deactivation_time_constant = 0.050;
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

/// da/dt of the first-order activation dynamics OpenSim's Thelen2003Muscle and
/// Millard2012EquilibriumMuscle use (MuscleFirstOrderActivationDynamicModel::calcDerivative):
/// a clamped to [minimum_activation, 1]; τ = τ_act (0.5 + 1.5 a) when u > a, else
/// τ_deact / (0.5 + 1.5 a); da/dt = (u − a) / τ.
double activation_rate(const MuscleModel& m, double excitation, double activation);

/// The passive fiber force multiplier at a normalized fiber length: Thelen2003Muscle::calcfpe,
/// (exp(k_PE (l̃ − 1)/ε₀) − 1) / (exp(k_PE) − 1) above l̃ = 1, else 0. Thelen muscles only
/// (0 for the other kinds, whose passive curves are not modelled here).
double passive_force_multiplier(const MuscleModel& m, double norm_fiber_length);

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

// ---------------------------------------------------------------------------------------------
// Thelen2003Muscle with an elastic tendon (computed muscle control, forward simulation)
//
// State: activation a and fiber length l (m). From OpenSim's Thelen2003Muscle:
//   calcMuscleLengthInfo: l clamped to the pennation model's minimum, α(l) fixed-width,
//     tendon length l_T = l_MT − l cos α, f_AL = exp(−(l̃−1)²/K_shapeActive), f_PE (calcfpe);
//   calcfse: the tendon's toe region (Ftoe/(e^kToe − 1))(e^(kToe ε/εtoe) − 1) for 0 < ε ≤ εtoe,
//     linear klin(ε − εtoe) + Ftoe beyond, εtoe = 99 ε0 e³/(166 e³ − 67), klin = 0.67/(ε0 − εtoe);
//   calcFiberVelocityInfo: a f_AL f_V = f_SE/cos α − f_PE, l̇̃ = calcdlceN(a, f_AL, a f_AL f_V),
//     l̇ = l̇̃ v_max l_opt, clamped to 0 when l sits at its minimum and would shorten;
//   the muscle's actuation is the tendon force f_SE F_max.

/// Thelen2003Muscle::calcfse at a normalized tendon length l_T / l_Ts.
double thelen_tendon_force_multiplier(const MuscleModel& m, double norm_tendon_length);
/// d calcfse / d(normalized tendon length) (calcDfseDtlN).
double thelen_tendon_force_multiplier_slope(const MuscleModel& m, double norm_tendon_length);
/// Thelen2003Muscle::calcfal: exp(−(l̃ − 1)² / K_shapeActive).
double thelen_active_force_length(const MuscleModel& m, double norm_fiber_length);
/// Thelen2003Muscle::calcdlceN: the normalized fiber velocity at which the fiber develops
/// a f_AL f_V = `active_force_multiple` (force-velocity inverted, linear extrapolation outside).
double thelen_norm_fiber_velocity(const MuscleModel& m, double activation, double fal, double active_force_multiple);

/// One elastic-tendon Thelen muscle at a state.
struct ElasticTendonFiber {
  double fiber_length = 0;       ///< m, after the minimum-length clamp
  double pennation = 0;          ///< rad
  double tendon_length = 0;      ///< m
  double norm_fiber_length = 0, norm_tendon_length = 0;
  double active_force_length = 0, passive_force_length = 0, tendon_force_multiplier = 0;
  double force_velocity = 0;     ///< f_V
  double fiber_velocity = 0;     ///< m/s, the state's derivative
  double norm_fiber_velocity = 0;
  double tendon_force = 0;       ///< N, the actuation
  bool clamped = false;          ///< fiber at its minimum length and not lengthening
};
/// The muscle at musculotendon length `mt_length` (m) with activation `activation` (clamped to
/// [minimum_activation, 1]) and fiber length state `fiber_length` (m). Thelen muscles only.
ElasticTendonFiber thelen_elastic_tendon_fiber(const MuscleModel& m, double mt_length, double activation,
                                               double fiber_length);

/// The fiber length (m) at which the fiber force along the tendon equals the tendon force,
/// (a f_AL + f_PE) F_max cos α = f_SE F_max, with the fiber isometric (f_V = 1): the static
/// equilibrium OpenSim's equilibrateMuscles approaches (its initMuscleState also splits the
/// musculotendon speed between fiber and tendon; CMC then lets the states settle over 0.4 s
/// of held kinematics, which forgets the difference). Safeguarded Newton on the residual,
/// bracketed between the minimum fiber length and the length of a slack tendon. Returns the
/// minimum fiber length when even that leaves the tendon in tension beyond the fiber's force.
double thelen_equilibrium_fiber_length(const MuscleModel& m, double mt_length, double activation,
                                       double* residual = nullptr);

}  // namespace cohort
