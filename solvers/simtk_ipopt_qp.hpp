#pragma once
// The iterations of OpenSim's Ipopt on CMC's fast target, in process and dense.
//
// OpenSim's CMC results carry the point where its Ipopt stops in every window, not the
// optimum (computed_muscle_control.cpp, ActuatorForceTargetFast). OpenSim runs the Ipopt that
// Simbody bundles (SimTKmath/Optimizers/src/IpOpt, an Ipopt 3.2 with a dense LAPACK solver).
// Debian's Ipopt 3.11.9 takes about 1 ms per iteration on an 8-force problem: MUMPS 5.5 sizes a
// save file at every solve, Ipopt 3.11 times each step with getrusage, and each L-BFGS column
// is its own MUMPS call. The fast target is a quadratic program,
//     min Σ q_i x_i² + l_i x_i   s.t.   b − A x = 0,   lo ≤ x ≤ hi   (finite bounds),
// on which Ipopt takes one path through its algorithm; so is static optimization's frame with
// activation exponent 2, whose reserves have no bounds. This file follows that path with the
// options SimTK's InteriorPointOptimizer and CMCTool set (SimTKIpoptSettings) and the bundled
// Ipopt's defaults, step for step: TNLPAdapter's fixed variables, OrigIpoptNLP's bound
// relaxation 1e-8, GradientScaling, Default/WarmStartIterateInitializer, recalc_y,
// LimMemQuasiNewtonUpdater (BFGS, scalar1, history 500), AdaptiveMuUpdate with the
// obj-constr-filter (free and monotone modes), QualityFunctionMuOracle (2-norm², golden
// section), BacktrackingLineSearch with FilterLSAcceptor (backtracking, second-order
// corrections), IpoptAlgorithm::AcceptTrialPoint's bound multiplier correction,
// OptimalityErrorConvergenceCheck. The primal-dual systems are solved whole, [W + Σ, Jᵀ; J, 0]
// by an LU with partial pivoting, with PDFullSpaceSolver's iterative refinement. The bundled
// Ipopt factors that system with W's L-BFGS part left out (LAPACK: DSYEV for its inertia,
// DGETRF; Debian's uses MUMPS) and adds the part by LowRankAugSystemSolver's Woodbury formula;
// where that formula's small Cholesky factor fails it corrects the inertia (δ_x), which is not
// followed here: no window of OpenSim's walk does so, 3 of the 84 so_spring SO frames do, and
// the in-process path then goes its own way (there, into the restoration phase: Debian's Ipopt).
//
// On this path the bundled Ipopt and Debian's 3.11.9 differ only where noted here: a fixed
// variable's bound multipliers are returned as ∓1e19 (3.11.9: 0; CMC warm starts the next
// window from them, so a force fixed in one window starts the next with z_U = 1e6), the
// iteration limit is tested before convergence, a tiny step needs no feasibility, x is not
// clipped into its bounds before the push, the gradient scaling has no 1e-8 floor, and the
// L-BFGS pair of scaled constraints carries 2 Jᵀy (SimTKIpoptSettings::
// lbfgs_pair_as_simbody_bundle; found by replaying problems dumped from OpenSim 4.6's own
// Ipopt, whose solutions this path then reproduces to 3e-8 in the median window, BENCHMARKS.md).
//
// Where Ipopt would leave that path — a variable with one bound, a square problem or one
// with too few free variables, the restoration phase, the watchdog, a tiny step, a slack that
// needs Ipopt's safeguard, a primal-dual system that is not finite — the result says so
// (Unsupported, with the reason) and the caller runs Debian's Ipopt itself.
#include <Eigen/Dense>

#include <algorithm>

namespace cohort {

/// SimTK::Optimizer's default constraintTolerance (Ipopt's constr_viol_tol and
/// acceptable_constr_viol_tol), which neither StaticOptimization nor CMCTool changes.
inline constexpr double kSimTKConstraintTolerance = 1e-4;

/// What SimTK::InteriorPointOptimizer::optimize hands its Ipopt (OpenSim's optimizer for static
/// optimization and CMC's fast target), and what that Ipopt does by default where Debian's does
/// otherwise.
struct SimTKIpoptSettings {
  /// SimTK::Optimizer's convergence tolerance (tol and the dual-infeasibility and
  /// complementarity tolerances, their acceptable_ twins alike)
  double tolerance = 1e-4;
  int max_iterations = 100;
  /// nlp_scaling_max_gradient as the tool sets it (StaticOptimization 1, CMCTool 100)
  double max_gradient = 100;
  /// the largest |∂f/∂x_i| at the starting point over the variables that are not fixed: Ipopt's
  /// gradient-based objective scaling df = min(1, max_gradient / it)
  double start_gradient = 0;
  /// from the second solve on: warm_start_init_point (the x and multipliers of the last solve)
  bool warm_start = false;
  /// The L-BFGS pair as the Simbody bundle forms it (true, what OpenSim runs) or as 3.11.9 does
  /// (false, Debian's Ipopt). The bundle's ScaledMatrix::TransMultVectorImpl ignores α in
  /// y ← α Mᵀx + β y (IpScaledMatrix.cpp; 3.11.9 has y.Axpy(alpha, …)), so where the
  /// constraints are scaled (a Jacobian entry beyond max_gradient) the −J_{k−1}ᵀ y_k of
  /// y_k = ∇L(x_k, y_k) − ∇L(x_{k−1}, y_k) is added: the pair is ∇f_k − ∇f_{k−1} + 2 J_sᵀ y_k
  /// instead of ∇f_k − ∇f_{k−1} (the constraints being linear).
  bool lbfgs_pair_as_simbody_bundle = true;
};

/// Ipopt's gradient-based objective scaling: df = max_gradient / g where the largest objective
/// gradient g at the start exceeds max_gradient, else 1
inline double simtk_objective_scaling(double start_gradient, double max_gradient) {
  return start_gradient > max_gradient ? max_gradient / start_gradient : 1.0;
}

/// The barrier parameter's floor of the Ipopt Simbody bundles (mu_min not set):
/// min(tol, df · compl_inf_tol) / (barrier_tol_factor + 1), barrier_tol_factor 10
inline double simtk_mu_min(double tolerance, double df) { return std::min(tolerance, df * tolerance) / 11.; }

/// min Σ q_i x_i² + l_i x_i  s.t.  b − A x = 0,  lower ≤ x ≤ upper: CMC's fast target in forces
/// (q = 1/F², l the state tasks' gradient terms), as its Ipopt problem states it, or static
/// optimization's frame in controls (q = 1, l = 0). A bound at or beyond ±1e19 is none (Ipopt's
/// nlp_lower/upper_bound_inf); each variable has two or none, or is fixed (lower = upper).
struct SimTKIpoptQp {
  Eigen::VectorXd q, l;
  Eigen::MatrixXd A;
  Eigen::VectorXd b;
  Eigen::VectorXd lower, upper;
};

/// One solve as CMC hands it over: the problem, the settings and the start (CmcOptions's
/// fast_target_record; tests compare the two solvers on them).
struct SimTKIpoptQpCase {
  SimTKIpoptQp problem;
  SimTKIpoptSettings settings;
  Eigen::VectorXd x, y, z_lower, z_upper;
};

struct SimTKIpoptQpResult {
  enum class Status {
    Solved,          ///< Ipopt's Solve_Succeeded
    MaxIterations,   ///< Ipopt's Maximum_Iterations_Exceeded
    Unsupported,     ///< Ipopt leaves the path followed here: run Ipopt itself
    Failed,          ///< (Ipopt itself) any other return, or no Ipopt to open
  };
  Status status = Status::Unsupported;
  int iterations = 0;
  const char* why = "";  ///< for Unsupported: where Ipopt's path leaves this one
  /// the branches taken (in process): trial steps shortened, second-order corrections taken,
  /// iterations in the monotone μ mode
  int backtracks = 0, second_order_corrections = 0, monotone_iterations = 0;
};

/// Ipopt's iterations on `p` under `s` (as add_simtk_ipopt_options sets them; s.start_gradient
/// is not read: the scaling is computed here from x). In: x the starting point; with
/// s.warm_start also the constraint multipliers y and the bound multipliers z_lower, z_upper of
/// the previous solve, in Ipopt's C-interface convention. Out (Solved or MaxIterations): the
/// final iterate and multipliers as IpoptSolve returns them. Unsupported leaves them unchanged.
SimTKIpoptQpResult solve_simtk_ipopt_qp(const SimTKIpoptQp& p, const SimTKIpoptSettings& s, Eigen::VectorXd& x,
                                        Eigen::VectorXd& y, Eigen::VectorXd& z_lower, Eigen::VectorXd& z_upper);

/// The same problem, start and settings by Ipopt itself (Debian's, opened with dlopen:
/// ipopt_library.hpp; s.start_gradient computed here): what solve_simtk_ipopt_qp follows, and
/// where it returns Unsupported. Solved for Solve_Succeeded and Solved_To_Acceptable_Level,
/// MaxIterations, else Failed; iterations from Ipopt's intermediate callback. Takes
/// ipopt_mutex() itself.
SimTKIpoptQpResult solve_simtk_qp_by_ipopt(const SimTKIpoptQp& p, const SimTKIpoptSettings& s, Eigen::VectorXd& x,
                                           Eigen::VectorXd& y, Eigen::VectorXd& z_lower, Eigen::VectorXd& z_upper);

}  // namespace cohort
