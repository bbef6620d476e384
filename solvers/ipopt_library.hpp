#pragma once
// Ipopt's C interface opened with dlopen at first use (internal to solvers/): a process that
// never reaches Ipopt (IK, ID, scaling, the dense QP) does not load Ipopt, MUMPS, SCOTCH and
// METIS at start-up. Static optimization and CMC's OpenSim-style fast target share it.
#include <IpStdCInterface.h>

#include <mutex>

namespace cohort {

/// The functions of Ipopt's C interface, resolved once from the shared library
/// (COHORT_IPOPT_LIBRARY, then COHORT_IPOPT_SONAME, from the build).
struct IpoptLibrary {
  decltype(&::CreateIpoptProblem) create = nullptr;
  decltype(&::FreeIpoptProblem) free = nullptr;
  decltype(&::AddIpoptStrOption) str_option = nullptr;
  decltype(&::AddIpoptNumOption) num_option = nullptr;
  decltype(&::AddIpoptIntOption) int_option = nullptr;
  decltype(&::SetIntermediateCallback) intermediate = nullptr;
  decltype(&::IpoptSolve) solve = nullptr;
};

/// Opens Ipopt at the first call; the caller holds ipopt_mutex(). A missing library or symbol
/// is a std::runtime_error naming it (tried again at the next call).
const IpoptLibrary& ipopt_library();

/// Debian's Ipopt uses sequential MUMPS, which is not thread-safe: every Ipopt call of the
/// process holds this lock.
std::mutex& ipopt_mutex();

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
};

/// Sets the options of `s` on an Ipopt problem: Simbody's wrapper's (adaptive μ, L-BFGS with a
/// history of 500, SimTK's constraintTolerance, obj_scaling_factor 1), and two defaults of the
/// Ipopt Simbody bundles (3.2.2) that Debian's 3.11.9 changed. (1) μ's floor in the adaptive mode:
/// 3.2.2 takes min(tol, df · compl_inf_tol)/(barrier_tol_factor + 1) = df · tol/11, 3.11.9 takes
/// 1e-11; on a warm start the higher floor keeps pushing a variable that the previous solve left
/// near its bound back into the interior. (2) A warm start's push of x off its bounds: 3.2.2 uses
/// warm_start_bound_push and _frac (1e-3), 3.11.9 falls back to bound_push and bound_frac (1e-2)
/// unless they are set. The caller holds ipopt_mutex().
void add_simtk_ipopt_options(const IpoptLibrary& ip, IpoptProblem problem, const SimTKIpoptSettings& s);

}  // namespace cohort
