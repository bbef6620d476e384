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
// With an elastic tendon (computed muscle control, forward simulation): Thelen2003Muscle's and
// Millard2012EquilibriumMuscle's activation and fiber-length state (below); the Millard curves
// add FiberForceLengthCurve, TendonForceLengthCurve and ForceVelocityInverseCurve
// (SmoothSegmentedFunctionFactory's createFiberForceLengthCurve, createTendonForceLengthCurve,
// createFiberForceVelocityInverseCurve, with the classes' fitted defaults).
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
  /// The value and dy/dx at x (the same curve as value(), by Newton's method on the segments'
  /// power-basis polynomials once finalize() has made them).
  double value_slope(double x, double* dydx) const;
  /// The segments in the power basis (x(u) = Σ c_k u^k, likewise y), for value_slope.
  std::vector<std::array<double, 6>> poly_x, poly_y;
  /// Per segment: u at 33 evenly spaced x (the start of value_slope's Newton iteration).
  std::vector<std::array<double, 33>> u_table;
  void finalize();
};

/// SmoothSegmentedFunctionFactory::createFiberActiveForceLengthCurve.
SmoothSegmentedCurve make_fiber_active_force_length_curve(double x0, double x1, double x2, double x3,
                                                          double ylow, double dydx, double curviness);
/// SmoothSegmentedFunctionFactory::createFiberForceVelocityCurve.
SmoothSegmentedCurve make_fiber_force_velocity_curve(double fmax_e, double dydx_c, double dydx_near_c,
                                                     double dydx_iso, double dydx_e, double dydx_near_e,
                                                     double conc_curviness, double ecc_curviness);
/// SmoothSegmentedFunctionFactory::createFiberForceVelocityInverseCurve: the force-velocity
/// curve's control points with x and y exchanged (domain: force multiplier 0 to fmax_e).
SmoothSegmentedCurve make_fiber_force_velocity_inverse_curve(double fmax_e, double dydx_c, double dydx_near_c,
                                                             double dydx_iso, double dydx_e, double dydx_near_e,
                                                             double conc_curviness, double ecc_curviness);
/// SmoothSegmentedFunctionFactory::createFiberForceLengthCurve (passive fiber force: 0 at
/// 1 + e_zero, 1 at 1 + e_iso with slope k_iso, linear beyond).
SmoothSegmentedCurve make_fiber_force_length_curve(double e_zero, double e_iso, double k_low, double k_iso,
                                                   double curviness);
/// SmoothSegmentedFunctionFactory::createTendonForceLengthCurve (0 at slack length, the toe up
/// to f_toe, then linear with slope k_iso through 1 at 1 + e_iso).
SmoothSegmentedCurve make_tendon_force_length_curve(double e_iso, double k_iso, double f_toe, double curviness);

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
  // Millard2012EquilibriumMuscle with an elastic tendon (CMC, forward simulation): the passive
  // fiber and tendon curves, the inverse force-velocity curve (end slopes half the near-vmax
  // slopes, as extendFinalizeFromProperties builds it), fiber_damping (default 0.1; below
  // 0.001 the undamped model) and ignore_tendon_compliance (default false)
  SmoothSegmentedCurve fiber_force_length, tendon_force_length, force_velocity_inverse;
  double fiber_damping = 0.1;
  bool ignore_tendon_compliance = false;
  /// The Millard curve parameters as read: active force-length (x0, x1, x2, x3, ylow, dydx,
  /// curviness), force-velocity (fmax_e, dydx_c, dydx_near_c, dydx_iso, dydx_e, dydx_near_e,
  /// conc_curviness, ecc_curviness).
  std::array<double, 7> afl_parameters{};
  std::array<double, 8> fv_parameters{};
  bool uses_fiber_damping() const { return fiber_damping >= 0.001; }
};

/// Builds the model of a muscle Force. `as` forces a kind (OpenSim's testStaticOptimization
/// re-types arm26's Thelen2003Muscle as Millard2012EquilibriumMuscle: the common properties
/// stay, the rest take Millard's defaults). Throws InputError on a property that does not parse.
MuscleModel muscle_model(const Force& force);
MuscleModel muscle_model(const Force& force, MuscleKind as);

/// The curve adjustments of Millard2012EquilibriumMuscle::extendFinalizeFromProperties for a
/// muscle with an elastic tendon or damping: damped model (fiber_damping >= 0.001): active
/// force-length minimum_value 0, force-velocity end slopes 0; undamped elastic model: minimum
/// value at least 0.1, end slopes at least half the near-vmax slopes. OpenSim applies them to
/// every use of the muscle; cohort's static optimization does not (its results stay those of
/// the curves as read), CMC does. Millard muscles only (others returned unchanged).
MuscleModel millard_finalized(const MuscleModel& m);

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

// ---------------------------------------------------------------------------------------------
// Millard2012EquilibriumMuscle with an elastic tendon (Millard2012EquilibriumMuscle.cpp)
//
// State: activation a and fiber length l (m), clamped below at the muscle's minimum fiber length
// max(min active length l_opt x0, the pennation model's minimum).
//   calcMuscleLengthInfo: α(l) fixed-width, l_T = l_MT − l cos α, f_AL(l̃), f_PE(l̃);
//   calcFiberVelocityInfo: f_SE(l̃_T); with damping β the normalized fiber velocity v solves
//     F_iso (a f_AL f_V(v) + f_PE + β v) cos α = F_iso f_SE (calcDampedNormFiberVelocity: Newton
//     from the inverse curve's estimate clamped to [−1, 1], tolerance 1e-10 F_iso, 20 iterations;
//     here bisection takes over where Newton does not converge, where OpenSim throws);
//     undamped: f_V = (f_SE / cos α − f_PE) / (a f_AL), v = f_V⁻¹ (the inverse curve);
//   the fiber state clamped (isFiberStateClamped) at the minimum length when v ≤ 0: l̇ = 0, f_V 1;
//   the actuation is the tendon force F_iso f_SE.
// ignore_tendon_compliance: the rigid tendon (fiber from the path, v from the path speed,
// tendon force = fiber force along the tendon, not below 0).

/// One elastic-tendon Millard muscle at musculotendon length `mt_length` (m) and lengthening
/// speed `mt_speed` (m/s; used by the rigid tendon only) with activation and fiber length state.
/// `velocity_guess` (optional, in and out): the damped Newton starts from it (a previous
/// evaluation's normalized fiber velocity) instead of the inverse curve's estimate, and
/// returns the new one.
ElasticTendonFiber millard_elastic_tendon_fiber(const MuscleModel& m, double mt_length, double mt_speed,
                                                double activation, double fiber_length,
                                                double* velocity_guess = nullptr);

/// The static fiber-tendon equilibrium of Millard2012EquilibriumMuscle::computeFiberEquilibrium
/// (estimateMuscleFiberState with solveForVelocity false: f_V = 1, v = 0): Newton on
/// F_iso (a f_AL + f_PE) cos α − F_iso f_SE from l_T = 1.01 l_Ts with step halving, tolerance
/// max(1e-8 F_iso, 10 SignificantReal), 200 iterations; at the minimum fiber length when the
/// solution lies below it. The rigid tendon: the path's fiber length.
double millard_equilibrium_fiber_length(const MuscleModel& m, double mt_length, double activation,
                                        double* residual = nullptr);

/// Either muscle kind with an elastic tendon: Thelen2003 or Millard2012.
ElasticTendonFiber elastic_tendon_fiber(const MuscleModel& m, double mt_length, double mt_speed, double activation,
                                        double fiber_length, double* velocity_guess = nullptr);
double equilibrium_fiber_length(const MuscleModel& m, double mt_length, double activation);

}  // namespace cohort
