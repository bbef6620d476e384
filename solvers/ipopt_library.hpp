#pragma once
// Ipopt's C interface opened with dlopen at first use (internal to solvers/): a process that
// never reaches Ipopt (IK, ID, scaling, the dense QP) does not load Ipopt, MUMPS, SCOTCH and
// METIS at start-up. Static optimization and CMC's OpenSim-style fast target share it.
#include <IpStdCInterface.h>

#include "solvers/simtk_ipopt_qp.hpp"  // SimTKIpoptSettings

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
