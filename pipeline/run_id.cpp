// `cohort run-tool` for InverseDynamicsTool setups, as OpenSim 4.x's InverseDynamicsTool::run:
// coordinates (degrees -> radians), padding + 3rd-order Butterworth when a cutoff is given,
// quintic interpolating splines for q, q̇, q̈, external loads through cubic interpolating
// splines, forces_to_exclude, and the generalized forces in multibody-tree order.
#include <fmt/format.h>

#include <filesystem>
#include <optional>

#include "model/error.hpp"
#include "pipeline/external_loads.hpp"
#include "pipeline/stages.hpp"
#include "pipeline/sto.hpp"
#include "pipeline/tool_common.hpp"

namespace cohort {

RunToolReport run_inverse_dynamics_tool(const SetupFile& setup, const RunToolOptions& opt) {
  RunToolReport rep;
  rep.tool = setup.tool();
  const InverseDynamicsSetup s = read_inverse_dynamics_setup(setup);
  ToolContext ctx(setup, opt, rep);
  const Model model = ctx.load_model(s.model_file);
  if (!std::filesystem::exists(s.coordinates_file))
    throw setup.error(setup.node().child("coordinates_file"),
                      "the coordinates file '" + s.coordinates_file + "' does not exist");
  const Table file = read_sto(s.coordinates_file);
  if (s.time_range && (s.time_range->first > file.time[file.rows() - 1] || s.time_range->second < file.time[0]))
    throw setup.error(setup.node().child("time_range"),
                      fmt::format("time_range {} {} lies outside the coordinates ({} to {} s in {})", s.time_range->first,
                                  s.time_range->second, file.time[0], file.time[file.rows() - 1], s.coordinates_file));
  std::optional<ExternalLoads> loads;
  if (!s.external_loads_file.empty()) loads = read_external_loads(s.external_loads_file);
  IdStageInput in;
  in.model = &model;
  in.coordinates = &file;
  in.loads = loads ? &*loads : nullptr;
  in.lowpass_cutoff_hz = s.lowpass_cutoff;
  in.time_range = s.time_range;
  in.forces_to_exclude = s.forces_to_exclude;
  const IdStageOutput out = run_id_stage(in, [&](const std::string& w) { ctx.warn(w); });
  rep.seconds = out.result.solve_seconds;
  const Eigen::Index frames = out.time.size();
  std::string name = s.output_gen_force_file.empty() ? "inverse_dynamics.sto" : s.output_gen_force_file;
  if (name.find('.') == std::string::npos) name += ".sto";
  const std::string path = ctx.output_path(name, s.results_directory);
  write_sto(out.generalized_forces, path);
  rep.outputs.push_back(path);
  ctx.log(fmt::format("inverse dynamics done: {} frames ({} to {} s), {} external loads{}, {:.1f} us per frame", frames,
                      out.time[0], out.time[frames - 1], out.loads.size(),
                      s.lowpass_cutoff > 0 ? fmt::format(", coordinates low-passed at {} Hz", s.lowpass_cutoff) : "",
                      1e6 * out.result.solve_seconds / std::max<Eigen::Index>(frames, 1)));
  return rep;
}

}  // namespace cohort
