#pragma once
// Static optimization as OpenSim 4.x's StaticOptimization analysis formulates it
// (OpenSim/Analyses/StaticOptimization.cpp, StaticOptimizationTarget.cpp):
//
//   minimise   Σ_j |x_j|^p                       (p = activation_exponent; x = muscle activations
//                                                 and the other actuators' controls)
//   subject to udot(x) = q̈_target  on every unconstrained coordinate,
//              min_control_j <= x_j <= max_control_j.
//
// Each actuator's force is x_j · F_j with F_j its optimal force (CoordinateActuator,
// PointActuator, TorqueActuator) or, for a muscle, its rigid-tendon active fiber force along the
// tendon at full activation (calcInextensibleTendonActiveFiberForce(s, 1), with
// use_muscle_physiology) or its maximum isometric force (without). OpenSim overrides each
// actuator's output with x_j F_j, so a muscle's passive fiber force is not applied; passive
// force elements (CoordinateLimitForce) are. Because the accelerations are linear in x
// (udot = M⁻¹(τ(x) + ...)), the constraints are equivalent to A x = b in generalized forces:
// A's column j is the generalized force of actuator j at unit control, and
// b = M q̈ + C + G − Σ Jᵀ f_ext − τ_passive (inverse dynamics less the passive forces), rows of the
// unconstrained coordinates (not locked, prescribed or dependent). Both forms have the same
// solution; this one needs no factorisation of M.
//
// The solving sits behind StaticOptimizationSolver (Ipopt inside, exact gradients and Hessian;
// a dense active-set QP for p = 2). A frame without a solution is a status, with the worst
// violated coordinate and by how much.
//
// OpenSim stops short of the optimum. It hands this problem, with the constraints in
// accelerations (c(x) = q̈_target − q̈(x) = M_r⁻¹ (b − A x), M_r the mass matrix of the rows'
// coordinates: the same solution), to a fresh SimTK::Optimizer at every frame
// (StaticOptimization::record, simbody's InteriorPointOptimizer.cpp): Ipopt from x = 0, a
// limited-memory Hessian (500 pairs), gradient-based scaling with nlp_scaling_max_gradient 1,
// obj_scaling_factor 1, adaptive μ, tol = dual_inf_tol = compl_inf_tol = acceptable_* =
// optimizer_convergence_criterion (1e-4 in its setups), constr_viol_tol = 1e-4, max_iter =
// optimizer_max_iterations; its warm_start option never applies (the optimizer is new). With
// that tolerance, muscles whose optimum is at a bound stay visibly inside it and strong muscles
// are newtons off the optimum (gait10dof18musc so_spring: the standard's objective exceeds the
// optimum of the same problem in every frame, by 4.5e-5 to 3.6e-4, while meeting the
// constraints to 1e-4 rad/s²). Two ways to land where OpenSim lands:
// - Method::OpenSimIpopt: that very problem and those settings, with the defaults of the Ipopt
//   Simbody bundles — every OpenSim standard within its tolerances (so_spring 2.35 N over the
//   whole setup; OpenSim 4.6's elbow-flex activations to 3e-9), up to 43 iterations. With
//   activation exponent 2 the frame is a quadratic program and Ipopt's iterations run in process
//   (solvers/simtk_ipopt_qp.hpp; the same iterations and controls to round-off, tens to hundreds
//   of microseconds); otherwise Debian's Ipopt
//   3.11.9 itself, about 12 ms per frame, nearly all of it its and MUMPS's set-up per solve.
// - opensim_convergence_criterion > 0 (any method): the optimum moved to the central path at
//   Ipopt's smallest barrier parameter, mu_min = min(tol, compl_inf_tol)/(barrier_tol_factor +
//   1) = criterion / 11 (IpAdaptiveMuUpdate.cpp), by Newton's method on the barrier problem;
//   tens of microseconds. Where OpenSim's Ipopt ran down to mu_min (21 of so_spring's 84
//   frames within 3% of the standard's objective) it is OpenSim's point; where Ipopt stopped
//   earlier (0.81-1.07 s, twice to five times that excess) it is closer to the optimum than
//   OpenSim (so_spring: 4.12 N over the whole setup, 2.74 N on 0.5-0.805 s; at the exact
//   optimum 5.28 N and 3.91 N).
#include <Eigen/Core>
#include <memory>
#include <string>
#include <vector>

#include "model/muscle.hpp"
#include "model/workspace.hpp"

namespace cohort {

/// One frame's problem: minimise Σ|x|^p s.t. A x = b, lower <= x <= upper.
struct StaticOptimizationProblem {
  Eigen::MatrixXd A;             ///< rows: unconstrained coordinates; columns: actuators
  Eigen::VectorXd b;             ///< generalized forces the actuators must produce (N·m or N)
  Eigen::VectorXd lower, upper;  ///< control bounds (±inf allowed)
  /// The mass matrix of the rows' coordinates (reduced over couplers: A x − b = M_r · the
  /// acceleration error). Method::OpenSimIpopt only; build_static_optimization_frame fills it
  /// when StaticOptimizationModel::with_mass_matrix is set.
  Eigen::MatrixXd mass;
};

struct StaticOptimizationOptions {
  /// p, the exponent of the activations and controls in the objective (OpenSim's
  /// activation_exponent). > 1. Default 2.
  double activation_exponent = 2;
  /// Ipopt's convergence tolerance on the scaled KKT error. Default 1e-9 (tighter than
  /// OpenSim's 1e-4 so that results do not depend on it).
  double tolerance = 1e-9;
  /// Ipopt iteration limit per frame. Default 200.
  int max_iterations = 200;
  /// Which solver: Ipopt for every p; the dense QP only when p = 2. Auto (default) tries the
  /// QP when p = 2 and falls back to Ipopt when it does not settle within 60 iterations.
  /// OpenSimIpopt: OpenSim's own problem and Ipopt settings (see the top of this file), with
  /// `tolerance` as optimizer_convergence_criterion and `max_iterations` as
  /// optimizer_max_iterations; needs the problem's mass matrix; x0 is ignored (OpenSim starts
  /// every frame at 0); the status is Ipopt's (its constraint tolerance is 1e-4 in
  /// accelerations) and feasibility_tolerance is not used.
  enum class Method { Auto, Ipopt, DenseQP, OpenSimIpopt };
  Method method = Method::Auto;
  /// A frame is infeasible when max |A x - b| exceeds this (N·m or N). Default 1e-6.
  double feasibility_tolerance = 1e-6;
  /// OpenSim's optimizer_convergence_criterion, to stop where OpenSim's Ipopt stops (see the
  /// top of this file): > 0 returns the central-path point at barrier parameter criterion / 11
  /// instead of the optimum. Default 0 (the optimum). Not used by OpenSimIpopt (which stops
  /// where Ipopt stops).
  double opensim_convergence_criterion = 0;
  /// Empty when valid, else why not.
  std::string validate() const;
};

struct StaticOptimizationFrameResult {
  enum class Status { Success, Infeasible, MaxIterations, Failure };
  Status status = Status::Success;
  std::string message;
  Eigen::VectorXd x;              ///< activations / controls
  double objective = 0;
  int iterations = 0;
  double max_violation = 0;       ///< max |A x - b|
  int worst_row = -1;             ///< row of A with that violation
  bool ok() const { return status == Status::Success; }
};

/// Solves frame after frame; keeps its solver (and the last solution for warm starts) between
/// calls. One per thread.
class StaticOptimizationSolver {
 public:
  explicit StaticOptimizationSolver(const StaticOptimizationOptions& options = {});
  ~StaticOptimizationSolver();
  StaticOptimizationSolver(const StaticOptimizationSolver&) = delete;
  StaticOptimizationSolver& operator=(const StaticOptimizationSolver&) = delete;

  /// Solves one frame from `x0` (clipped into the bounds; empty: zeros).
  StaticOptimizationFrameResult solve(const StaticOptimizationProblem& problem, const Eigen::VectorXd& x0 = {});

 private:
  StaticOptimizationFrameResult solve_optimum(const StaticOptimizationProblem& problem, const Eigen::VectorXd& x0);
  StaticOptimizationFrameResult solve_opensim_ipopt(const StaticOptimizationProblem& problem);
  StaticOptimizationOptions options_;
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// The dense QP for p = 2: minimise xᵀx s.t. A x = b, bounds, by a damped semi-smooth Newton
/// method on its dual (x = clamp(Aᵀλ/2, bounds)). Exposed for tests.
/// `lambda` (optional): the dual start on entry (a previous frame's, when its size fits), the
/// dual solution on return.
StaticOptimizationFrameResult solve_static_optimization_qp(const StaticOptimizationProblem& problem,
                                                          double feasibility_tolerance = 1e-6,
                                                          int max_iterations = 500,
                                                          Eigen::VectorXd* lambda = nullptr);

/// The point of the central path at barrier parameter `mu`: minimise Σ|x|^p − μ Σ log(distance
/// to each finite bound) s.t. A x = b (bounds relaxed by Ipopt's bound_relax_factor, 1e-8), by
/// Newton's method from `x_start` (pushed inside the bounds). Exposed for tests.
StaticOptimizationFrameResult solve_static_optimization_barrier(const StaticOptimizationProblem& problem, double p,
                                                               double mu, const Eigen::VectorXd& x_start,
                                                               double feasibility_tolerance = 1e-6,
                                                               int max_iterations = 100);

// ---------------------------------------------------------------------------------------------
// Building a frame's problem from a model

/// What acts in static optimization, built once per model.
struct StaticOptimizationModel {
  const Model* model = nullptr;
  /// Force indices of the actuators (muscles and CoordinateActuator / PointActuator /
  /// TorqueActuator), in ForceSet order: the columns of A, the columns of OpenSim's outputs.
  std::vector<int> actuators;
  /// Per actuator: its muscle model (muscles only; kind ignored otherwise).
  std::vector<MuscleModel> muscles;
  std::vector<bool> is_muscle;
  /// Per actuator: its control bounds (a Thelen2003 or Millard2012 muscle without min_control
  /// takes 0.01, the value their constructors give it before the file is read).
  Eigen::VectorXd lower, upper;
  /// Force indices of the passive elements that act (CoordinateLimitForce).
  std::vector<int> passive;
  /// Coordinates whose accelerations are constrained (the rows of A), in q order.
  std::vector<int> free_coordinates;
  bool use_muscle_physiology = true;
  /// Fill each frame's mass matrix (for Method::OpenSimIpopt; one CRBA per frame). Default off.
  bool with_mass_matrix = false;
};

/// Enabled actuators and passive elements of `model`; muscles as their own kind, or all as `as`
/// when given. Throws InputError on a force element that would act and is not modelled.
StaticOptimizationModel make_static_optimization_model(const Model& model, bool use_muscle_physiology,
                                                       const MuscleKind* as = nullptr);

/// Per frame: the problem, and what OpenSim reports besides the solution.
struct StaticOptimizationFrame {
  StaticOptimizationProblem problem;
  Eigen::VectorXd optimal_force;  ///< F_j per actuator (N or N·m)
  Eigen::VectorXd passive_force;  ///< per passive element, its generalized force
};

/// Builds the frame at (q, q̇, q̈) with external spatial forces per body (f_ext may be null).
void build_static_optimization_frame(const StaticOptimizationModel& so, Workspace& ws, const Eigen::VectorXd& q,
                                     const Eigen::VectorXd& qd, const Eigen::VectorXd& qdd,
                                     const std::vector<Vec6>* f_ext, StaticOptimizationFrame& frame);

}  // namespace cohort
