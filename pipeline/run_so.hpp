#pragma once
// `cohort run-tool` for AnalyzeTool setups with a StaticOptimization analysis, as OpenSim 4.x's
// AnalyzeTool + StaticOptimization (pipeline/run_so.cpp).
#include <string>

#include "model/muscle.hpp"
#include "pipeline/run_tool.hpp"
#include "pipeline/setup.hpp"

namespace cohort {

/// What the run did per frame, beyond the files (for tests and the quality record).
struct StaticOptimizationRunSummary {
  int frames = 0;
  int failed_frames = 0;          ///< frames whose solve did not succeed
  double worst_violation = 0;     ///< max |A x - b| over frames (N·m or N)
  double solve_seconds = 0;       ///< building + solving the frames
  int max_iterations = 0;         ///< most solver iterations in a frame
};

/// How each frame is solved (solvers/static_optimization.hpp).
enum class SoSolve {
  /// OpenSim's own Ipopt problem and settings (Method::OpenSimIpopt) under the setup's
  /// optimizer_convergence_criterion: OpenSim's results within its regression tolerances on
  /// every standard. With activation exponent 2 Ipopt's iterations run in process
  /// (solvers/simtk_ipopt_qp.hpp; tens to hundreds of microseconds per frame), else Ipopt itself (about
  /// 10 ms per frame). `cohort run-tool` and the trial chain (whose files must equal run-tool's on
  /// the setup they leave); a criterion of 0 means the exact optimum.
  OpenSimIpopt,
  /// The optimum (the dense QP for p = 2, else Ipopt) moved to the central path at
  /// μ = optimizer_convergence_criterion / 11, where OpenSim's Ipopt stops when it runs down to
  /// its smallest barrier parameter (an approximation of OpenSim's stopping point).
  CentralPath,
  /// Each frame's exact optimum, whatever the setup's criterion (`run-tool --exact-optimum`).
  ExactOptimum,
};

/// Runs the setup: coordinates (degrees -> radians), padding + low-pass when a cutoff is given,
/// q̇ and q̈ as AnalyzeTool derives them, force_set_files appended or replacing the model's
/// actuators, external loads, the frames AnalyzeTool records (the first and last row of the
/// initial_time..final_time range and every row whose index is a multiple of step_interval),
/// and writes `<name>_StaticOptimization_activation.sto` and `<name>_StaticOptimization_force.sto`
/// in the results directory. `as`, when given, re-types every muscle (OpenSim's
/// testStaticOptimization runs arm26 as Millard2012EquilibriumMuscle that way). The first form
/// (`cohort run-tool`) solves by SoSolve::OpenSimIpopt, or ExactOptimum with
/// options.exact_optimum (`--exact-optimum`); the second as `how` says.
RunToolReport run_static_optimization_tool(const SetupFile& setup, const RunToolOptions& options);
RunToolReport run_static_optimization_tool(const SetupFile& setup, const RunToolOptions& options,
                                           const MuscleKind* as, StaticOptimizationRunSummary* summary,
                                           SoSolve how = SoSolve::OpenSimIpopt);

}  // namespace cohort
