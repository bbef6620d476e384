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

}  // namespace cohort
