#pragma once
// Computed muscle control as OpenSim 4.x's CMCTool runs it (OpenSim/Tools/CMCTool.cpp, CMC.cpp,
// CMC_Joint.cpp, ActuatorForceTarget(Fast).cpp, VectorFunctionForActuators.cpp,
// OpenSim/Simulation/Model/CMCActuatorSubsystem.cpp, OpenSim/Common/RootSolver.cpp).
//
// Per window [t, t + T] (T = cmc_time_window), from the simulated state (q, q̇, muscle states):
//  1. corrections δq = q − q_exp(t), δq̇ = q̇ − q̇_exp(t); the kinematics the window's actuator
//     predictor follows are q_exp(t') + δq, q̇_exp(t') + δq̇ (CMCActuatorSubsystem). The
//     musculotendon lengths along that path are L(q_exp(t') + δq), whose rate is
//     ∂L/∂q · q̇_exp(t'): the corrections are constant, so δq̇ does not move the path (it enters
//     only the speeds of the predictor's state: a rigid tendon's force-velocity at t + T, and
//     the static optimization's velocity terms). Taking ∂L/∂q · (q̇_exp + δq̇) as the rate bends
//     the predicted lengths inside the window by up to ~0.1 T ∂L/∂q · δq̇, which a stiff tendon
//     turns into newtons of predicted force; the 0.01 s windows' alternating controls amplify
//     that (the gait10dof18musc walk's ankle muscles co-contracted from 0.73 s);
//  2. desired accelerations of every tracked coordinate (CMC_Joint::computeDesiredAccelerations)
//       q̈* = ka q̈_exp(t + T) + kv (q̇_exp(t) − q̇(t)) + kp (q_exp(t) − q(t));
//  3. force bounds: each actuator's force at t + T under its minimum and maximum control held
//     over the window (muscles: activation and fiber-length dynamics integrated along the
//     prescribed kinematics; others: control × optimal force);
//  4. static optimization at t + T (the predicted kinematics, actuations overriding the actuators):
//     fast target (use_fast_optimization_target): min Σ (f_j / F_j)² s.t. q̈_k(f) = q̈*_k on the
//     tracked coordinates, F_j the muscle's rigid-tendon active force at full activation or the
//     actuator's optimal force; slow target: min Σ w_k (q̈_k(f) − q̈*_k)² + Σ (f_j / S_j)²,
//     S_j the maximum isometric force or the optimal force (getStress);
//     a MuscleStateTrackingTask adds OpenSim's gradient term −2 w (a_target − a) on its muscle
//     (the objective term itself is constant in the forces, as ActuatorForceTargetFast has it);
//  5. excitations: per actuator, the control in [min, max] whose predicted force at t + T equals
//     the optimal force (OpenSim's RootSolver: Brent's method, tolerance 4e-3 on the control).
//     A muscle whose tendon is slack at t + T under its least control (predicted force exactly
//     0, the tendon curve's value below its slack length) and whose optimal force is that 0:
//     OpenSim's interior-point optimum never sits on the bound, so its root solve looks for a
//     small positive force, and the force is 0 for every control too weak to take up the
//     slack within the window: its control is the one that just does (the gait10dof18musc
//     walk's glut_max_r 1.01–1.08 s, vasti_l 1.12–1.17 s, glut_max_l 1.63–1.70 s, vasti_r
//     1.75–1.79 s: controls 0.05–0.65 in OpenSim 4.6, 0.02 here before). cohort's exact QP
//     puts the force on its bound, so the root solve targets kSlackTendonTargetForce there;
//     at 1e-3 N the walk's glut_max_r controls over 1.00–1.09 s are within 0.005 of OpenSim's
//     (1e-6 N: 0.019, 1e-2 N: 0.021; the root tolerance is 4e-3);
//  6. the full state integrated over the window with CVODE (BDF): muscle excitations constant
//     over the window (CMC's step controls), other actuators' controls linear between windows.
// Muscles: Thelen2003Muscle and Millard2012EquilibriumMuscle (elastic tendon, with or without
// fiber damping, or ignore_tendon_compliance), as model/muscle.hpp computes them; a Millard
// muscle takes OpenSim's curve adjustments for its model (millard_finalized).
// The fast target's exact QP: static_optimization.hpp's dual Newton, and where that stalls (the
// gait models' 1 N·m reserves beside kilonewton muscles) a dual Newton with an exact line search
// on the directional derivative; OpenSim's Ipopt last.
// The initial muscle states: default activations, and (solve_for_equilibrium_for_auxiliary_states)
// fibers in static equilibrium at the model's *default pose* (coordinates' default values and
// speeds), not at t0: CMCTool::run calls equilibrateMuscles right after initSystem and only then
// sets the coordinates to the desired kinematics (Millard2012EquilibriumMuscle's
// computeInitialFiberEquilibrium is computeFiberEquilibrium without the velocity solve). The
// settling below forgets that start except for a muscle slack at t0, whose damped fiber only
// creeps toward its minimum length (a f_AL(l) f_V + β v = 0 with f_AL → 0 there): the walk's
// glut_max_l starts at 0.07521 m at 0.63 s as in OpenSim 4.6, not at its minimum 0.07079 m,
// and its force passes 1 N at 0.794 s, as in OpenSim (0.78 s when it started at the minimum).
// Before the first window, CMC's computeInitialStates: muscle states settled twice for 0.2 s
// at control 0.01 with the kinematics held at t0, controls computed twice over a 0.03 s window
// (settling again after the first), and the state predicted to t0 + 0.03, where tracking starts.
//
// Failure is data: a window whose static optimization cannot reach the desired accelerations
// within the force bounds is recorded (time, reason); with `stop_on_infeasible` the run ends
// there with the rows it has, else the window goes on with the least-squares compromise. A
// wall-clock budget ends a run the same way.
#include <Eigen/Core>
#include <functional>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include "model/function.hpp"
#include "model/muscle.hpp"
#include "model/workspace.hpp"
#include "solvers/cvode_integrator.hpp"

namespace cohort {

/// One active component of a CMC_Joint task: a coordinate tracked with its gains.
struct CmcJointTask {
  std::string name;
  int coordinate = -1;
  double kp = 100, kv = 20, ka = 1, weight = 1;
};

/// MuscleStateTrackingTask on a muscle's activation (EMG-driven CMC).
struct CmcActivationTask {
  std::string name;  ///< "<muscle>.activation"
  int actuator = -1; ///< index into CmcProblem's actuator list
  double weight = 1;
  FunctionPtr target;  ///< target activation over time
};

/// What CMC tracks, on a model.
struct CmcProblem {
  const Model* model = nullptr;
  /// Desired coordinates, speeds and accelerations, per model coordinate (time functions:
  /// OpenSim's qSet, uSet and uDotSet GCV splines).
  std::vector<FunctionPtr> q_desired, u_desired, udot_desired;
  std::vector<CmcJointTask> joint_tasks;
  std::vector<CmcActivationTask> activation_tasks;
  double initial_time = 0, final_time = 1;
  /// Optional time-varying control bounds (ControlSet constraints): fills lower/upper per
  /// actuator (already holding the defaults) at time t.
  std::function<void(double t, Eigen::VectorXd& lower, Eigen::VectorXd& upper)> control_bounds;
  /// Optional external loads at time t (poses of the state in ws): spatial forces per body.
  std::function<void(double t, const Workspace& ws, std::vector<Vec6>& f_ext)> loads;
};

struct CmcResult;
struct SimTKIpoptQpCase;  // solvers/simtk_ipopt_qp.hpp

struct CmcOptions {
  /// The window T (s), OpenSim's cmc_time_window. Default 0.01.
  double time_window = 0.01;
  /// Desired accelerations as equality constraints (true, default) or weighted objective terms.
  bool use_fast_target = true;
  /// How the fast target is solved: as OpenSim does (default: Ipopt with L-BFGS to
  /// `optimizer_tolerance`, warm started from the previous window's forces and multipliers, with
  /// the defaults of the Ipopt Simbody bundles, solvers/ipopt_library.hpp; its iterations run in
  /// process, solvers/simtk_ipopt_qp.hpp. OpenSim's results carry that loose optimum, which can
  /// stay below the optimum for several windows and catch up at once), or exactly (the dense QP
  /// of static_optimization.hpp). A window where Ipopt fails (or a process without Ipopt where
  /// Ipopt itself is needed) takes the exact QP.
  enum class FastSolver { OpenSimIpopt, ExactQP };
  FastSolver fast_solver = FastSolver::OpenSimIpopt;
  /// Tests and diagnostics: with FastSolver::OpenSimIpopt every window's fast target as handed
  /// to Ipopt (problem, settings, start) is appended here.
  std::vector<SimTKIpoptQpCase>* fast_target_record = nullptr;
  /// optimization_convergence_tolerance and optimizer_max_iterations of the setup
  /// (defaults 1e-4, 100).
  double optimizer_tolerance = 1e-4;
  int optimizer_max_iterations = 100;
  /// Muscle fiber lengths at their static equilibrium at the start (solve_for_equilibrium_for_
  /// auxiliary_states). Default true.
  bool equilibrate_muscles = true;
  /// CVODE of the simulation: relative and absolute tolerance (integrator_error_tolerance),
  /// step bounds (s) and the step limit per window. Defaults: OpenSim's CMCTool defaults.
  double integrator_tolerance = 1e-5;
  double max_step = 1, min_step = 1e-8;
  int max_steps = 20000;
  /// The actuator predictor's adaptive Runge-Kutta: accuracy and largest step (s).
  /// Defaults OpenSim's (5e-6, 1e-3).
  double predictor_accuracy = 5e-6, predictor_max_step = 1e-3;
  /// The root solver's tolerance on each control. Default OpenSim's 4e-3.
  double root_tolerance = 4e-3;
  /// true: an infeasible window ends the run with what it has; false (default): go on with the
  /// closest forces within the bounds (the reserves take what they can).
  bool stop_on_infeasible = false;
  /// Wall-clock budget (s) of a run; <= 0: none. Default 600.
  double time_budget_s = 600;
  /// Seeing and replacing what each window works with, to replay another tool's run window by
  /// window (tests, diagnostics); each may be empty. `so_far` is the run up to here: its
  /// state_labels (here including the unused fiber-length entries of rigid-tendon muscles)
  /// and actuator_names name the vectors' entries.
  struct WindowHooks {
    /// the state the window [t, t_end] starts from, before its controls are computed
    std::function<void(double t, Eigen::VectorXd& state, const CmcResult& so_far)> start;
    /// the controls computed for the window (a muscle's excitation holds over the window; the
    /// other actuators' controls go linearly from the previous window's to these)
    std::function<void(double t, double t_end, Eigen::VectorXd& controls, const CmcResult& so_far)> controls;
    /// the state integrated to the window's end
    std::function<void(double t_end, const Eigen::VectorXd& state, const CmcResult& so_far)> end;
  } window_hooks;
  /// Empty when valid, else why not.
  std::string validate() const;
};

/// A window CMC could not solve as asked.
struct CmcFailure {
  double time = 0;
  std::string reason;
};

struct CmcResult {
  enum class Status { Success, Stopped, Failure };
  Status status = Status::Success;
  std::string message;
  /// Actuators in ForceSet order (force indices): muscles and CoordinateActuator /
  /// PointActuator / TorqueActuator.
  std::vector<int> actuators;
  /// Their names (the columns of _controls.sto and _Actuation_force.sto).
  std::vector<std::string> actuator_names;
  std::vector<bool> is_muscle;
  /// The simulated states at every integrator step: columns q (nq), q̇ (nq), then per muscle
  /// activation and fiber length (none for a Millard muscle with ignore_tendon_compliance),
  /// labelled with OpenSim 4 state paths.
  std::vector<std::string> state_labels;
  Eigen::VectorXd state_time;
  Eigen::MatrixXd states;
  /// Per window end: the controls (actuators' order) and the actuation forces reached at the
  /// start of each window (tendon force / control × optimal force).
  Eigen::VectorXd control_time;
  Eigen::MatrixXd controls;
  Eigen::VectorXd force_time;
  Eigen::MatrixXd forces;
  /// Position errors q_exp − q of the joint tasks at each window start.
  Eigen::VectorXd error_time;
  Eigen::MatrixXd position_errors;
  std::vector<CmcFailure> failures;
  int windows = 0;
  /// FastSolver::OpenSimIpopt: windows whose Ipopt iterations ran in process
  /// (simtk_ipopt_qp.hpp) and windows that needed Ipopt itself
  int fast_target_in_process = 0, fast_target_by_ipopt = 0;
  long integrator_steps = 0;
  double seconds = 0;
  bool ok() const { return status == Status::Success; }
};

/// Runs CMC on `problem`. Never throws for numerical trouble (status and failures say);
/// std::invalid_argument on invalid options, InputError on a force element it cannot model.
CmcResult run_computed_muscle_control(const CmcProblem& problem, const CmcOptions& options = {});

// ---------------------------------------------------------------------------------------------
// Pieces exposed for tests

/// One muscle (Thelen2003, or Millard2012 — elastic or rigid tendon) over one window with its musculotendon length given as a cubic Hermite
/// between (l0, v0) at t0 and (l1, v1) at t1, under constant excitation: activation and fiber
/// length integrated by an adaptive Runge-Kutta-Merson (Simbody's RungeKuttaMersonIntegrator
/// error estimate), largest step max_step; a step whose stages leave the muscle's domain (a
/// non-finite state or error: a fiber started far from equilibrium) is retried at a tenth of
/// its length. `y` = [activation, fiber length] in and out.
/// Returns the tendon force at t1 (N). A rigid-tendon Millard muscle keeps y[1] unchanged.
struct MuscleWindow {
  double t0 = 0, t1 = 0, l0 = 0, v0 = 0, l1 = 0, v1 = 0;
  /// The lengthening speed of the state the force at t1 is read from, when it is not the
  /// path's rate v1 (CMC's predictor: ∂L/∂q · (q̇_exp + δq̇)); only a rigid tendon's
  /// force-velocity uses it. NaN: v1.
  double force_speed = std::numeric_limits<double>::quiet_NaN();
  double length(double t) const;
  double speed(double t) const;  ///< d length / dt
};
double predict_muscle_force(const MuscleModel& m, const MuscleWindow& w, double excitation, double y[2],
                            double accuracy = 5e-6, double max_step = 1e-3, int* steps = nullptr);

/// The force (N) the root solve of a muscle's control aims at when its predicted force under
/// the least control is exactly 0 (tendon slack at the window's end) and its optimal force is
/// not above it (step 5 of the header comment).
inline constexpr double kSlackTendonTargetForce = 1e-3;

/// Step 5 for a muscle: the control in [xmin, xmax] at which `force` (the predicted force at
/// the window's end, N) reaches `target`, by brent_root to `tol`; `force_at_min` is force(xmin).
/// With force_at_min == 0 a target below kSlackTendonTargetForce is raised to it.
double muscle_control_for_force(const std::function<double(double)>& force, double target, double force_at_min,
                                double xmin, double xmax, double tol, int* evaluations = nullptr);

/// OpenSim's RootSolver on one scalar function: Brent's zeroin of f on [a, b] to tolerance tol
/// in x (f(a) and f(b) are evaluated first; without a sign change it ends at an end).
double brent_root(const std::function<double(double)>& f, double a, double b, double tol, int* evaluations = nullptr);

}  // namespace cohort
