#pragma once
// `cohort run-tool SETUP.xml`: runs one OpenSim setup file as `opensim-cmd run-tool` does
// (DESIGN.md §4). Paths inside the setup resolve against its folder; `out_dir` sends every
// output there instead; `model` fills an empty <model_file/> (the GUI convention).
#include <iosfwd>
#include <string>
#include <vector>

namespace cohort {

struct RunToolOptions {
  std::string out_dir;  ///< "" to write where the setup says
  std::string model;    ///< "" to use the setup's model_file
  std::ostream* log = nullptr;  ///< progress and warnings (nullptr: silent)
  /// `--opensim-ipopt`: OpenSim's own Ipopt problem and settings (SimTK::InteriorPointOptimizer's,
  /// solvers/ipopt_library.hpp) in AnalyzeTool's static optimization (SoSolve::OpenSimIpopt) and
  /// CMCTool's fast target (FastSolver::OpenSimIpopt): the default, so this only overrides a
  /// CmcOptions override's FastSolver::ExactQP
  bool opensim_ipopt = false;
  /// `--exact-optimum`: each static optimization frame (SoSolve::ExactOptimum) and each CMC
  /// window's fast target (FastSolver::ExactQP) solved to its exact optimum instead of where
  /// OpenSim's Ipopt stops
  bool exact_optimum = false;
};

/// What a run produced.
struct RunToolReport {
  std::string tool;                    ///< InverseKinematicsTool, ...
  std::vector<std::string> outputs;    ///< files written
  std::vector<std::string> warnings;
  double seconds = 0;                  ///< wall time of the solve (without reading/writing)
};

/// Runs the setup; throws InputError on bad input (exit code 2 at the command line).
RunToolReport run_tool(const std::string& setup_path, const RunToolOptions& options);

}  // namespace cohort
