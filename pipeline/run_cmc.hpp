#pragma once
// `cohort run-tool` for CMCTool setups, as OpenSim 4.x's CMCTool::run (pipeline/run_cmc.cpp):
// the desired kinematics padded (60 rows each end) and low-passed by OpenSim's FIR filter
// (order 50) when lowpass_cutoff_frequency >= 0, completed to every model coordinate
// (formCompleteStorages: a missing coordinate is 0), fitted by quintic GCV splines (q), the
// splines' derivatives refitted (q̇) and differentiated again (q̈); the CMC_TaskSet (CMC_Joint
// tasks, MuscleStateTrackingTask with the set's <datafile> splined cubic); force_set_files
// appended or replacing the model's actuators; a ControlSet of constraints (constraints_file);
// external loads; then solvers/computed_muscle_control.hpp. Outputs, with OpenSim's names, in
// the results directory: `<name>_states.sto` (4.x state paths), `<name>_controls.sto`,
// `<name>_Actuation_force.sto`, `<name>_pErr.sto`, `<name>_Kinematics_q.sto` (degrees).
#include <limits>
#include <string>

#include "pipeline/run_tool.hpp"
#include "pipeline/setup.hpp"
#include "solvers/computed_muscle_control.hpp"

namespace cohort {

/// What the run did, beyond the files.
struct CmcRunSummary {
  CmcResult::Status status = CmcResult::Status::Success;
  std::string message;
  std::vector<CmcFailure> failures;
  int windows = 0;
  /// fast targets by OpenSim's Ipopt: in process, and by Ipopt itself (CmcResult's)
  int fast_target_in_process = 0, fast_target_by_ipopt = 0;
  long integrator_steps = 0;
  double solve_seconds = 0;
  std::string states_file;
};

RunToolReport run_cmc_tool(const SetupFile& setup, const RunToolOptions& options);
/// `overrides` (may be null): CMC options that no setup property sets (stop_on_infeasible,
/// time_budget_s, the predictor's settings); the setup's own properties are applied on top.
/// `final_time` < +inf trims the run (tests).
RunToolReport run_cmc_tool(const SetupFile& setup, const RunToolOptions& options, const CmcOptions* overrides,
                           CmcRunSummary* summary, double final_time = std::numeric_limits<double>::infinity());

}  // namespace cohort
