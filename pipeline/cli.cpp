#include "pipeline/cli.hpp"

#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include <cmath>
#include <iostream>
#include <map>
#include <sstream>

#include "model/error.hpp"
#include "model/osim_reader.hpp"
#include "pipeline/run_tool.hpp"

namespace cohort {

namespace {

std::string range_text(const Coordinate& c) {
  const bool deg = c.motion == MotionType::Rotational;
  const double k = deg ? 180.0 / M_PI : 1.0;
  return fmt::format("[{:.4g}, {:.4g}] {}", c.range_min * k, c.range_max * k, deg ? "deg" : "m");
}

}  // namespace

int inspect_model(const char* path, std::ostream& out, std::ostream& err) {
  std::vector<std::string> warnings;
  ReadOptions opt;
  opt.warnings = &warnings;
  Model m;
  try {
    m = read_osim(path, opt);
  } catch (const InputError& e) {
    err << "cohort inspect: " << e.what() << "\n";
    return 2;
  }
  for (const auto& w : warnings) err << "warning: " << w << "\n";
  int muscles = 0;
  for (const auto& f : m.forces) muscles += f.category == Force::Category::Muscle;
  out << fmt::format("model {} ({}; file version {})\n", m.name, m.file, m.file_version);
  out << fmt::format("gravity {} {} {} m/s^2; total mass {:.4f} kg\n", m.gravity.x(), m.gravity.y(),
                     m.gravity.z(), m.total_mass());
  out << fmt::format("counts: bodies {} joints {} coordinates {} markers {} muscles {} forces {} constraints {}\n",
                     m.nbodies() - 1, m.nbodies() - 1, m.nq(), m.markers.size(), muscles,
                     m.forces.size(), m.couplers.size() + m.point_constraints.size());
  out << fmt::format("\nbodies ({}):\n", m.nbodies() - 1);
  for (int b = 1; b < m.nbodies(); ++b) {
    const Body& body = m.bodies[b];
    out << fmt::format("  {:<24} mass {:>9.4f} kg  com [{:.4f} {:.4f} {:.4f}]  parent {}\n", body.name,
                       body.mass, body.com.x(), body.com.y(), body.com.z(), m.bodies[body.parent].name);
  }
  out << fmt::format("\njoints ({}):\n", m.nbodies() - 1);
  for (int b = 1; b < m.nbodies(); ++b) {
    const Joint& j = m.joints[b];
    std::string coords;
    for (int k : j.coordinates) coords += (coords.empty() ? "" : " ") + m.coordinates[k].name;
    out << fmt::format("  {:<24} {:<20} {} -> {}  [{}]\n", j.name, j.type, m.bodies[j.parent].name,
                       m.bodies[b].name, coords);
  }
  out << fmt::format("\ncoordinates ({}):\n", m.nq());
  for (const auto& c : m.coordinates) {
    std::string flags;
    if (c.clamped) flags += " clamped";
    if (c.locked) flags += " locked";
    if (c.prescribed) flags += " prescribed";
    const bool deg = c.motion == MotionType::Rotational;
    out << fmt::format("  {:<24} {:<13} default {:.4g} {}  range {}{}\n", c.name, to_string(c.motion),
                       c.default_value * (deg ? 180.0 / M_PI : 1.0), deg ? "deg" : "m", range_text(c), flags);
  }
  out << fmt::format("\nmarkers ({}):\n", m.markers.size());
  for (const auto& mk : m.markers)
    out << fmt::format("  {:<24} on {:<20} [{:.4f} {:.4f} {:.4f}]{}\n", mk.name, m.bodies[mk.body].name,
                       mk.location.x(), mk.location.y(), mk.location.z(), mk.fixed ? " fixed" : "");
  out << fmt::format("\nforces ({}):\n", m.forces.size());
  for (const auto& f : m.forces) {
    std::string what;
    if (f.category == Force::Category::Muscle)
      what = fmt::format("Fmax {:.1f} N, l0 {:.4f} m, lts {:.4f} m, {} path points, {} wraps",
                         f.max_isometric_force, f.optimal_fiber_length, f.tendon_slack_length,
                         f.path.points.size(), f.path.wraps.size());
    else if (f.coordinate >= 0)
      what = fmt::format("on {}, optimal force {}", m.coordinates[f.coordinate].name, f.optimal_force);
    else if (f.body >= 0)
      what = fmt::format("on {}, optimal force {}", m.bodies[f.body].name, f.optimal_force);
    out << fmt::format("  {:<24} {:<30} {}{}\n", f.name, f.type, what, f.enabled ? "" : " (disabled)");
  }
  out << fmt::format("\nconstraints ({}):\n", m.couplers.size() + m.point_constraints.size());
  for (const auto& c : m.couplers)
    out << fmt::format("  {:<24} CoordinateCouplerConstraint {} = f({})\n", c.name,
                       m.coordinates[c.dependent].name, m.coordinates[c.independent[0]].name);
  for (const auto& c : m.point_constraints)
    out << fmt::format("  {:<24} PointConstraint {} - {}\n", c.name, m.bodies[c.body1].name,
                       m.bodies[c.body2].name);
  if (!m.wrap_objects.empty()) {
    out << fmt::format("\nwrap objects ({}):\n", m.wrap_objects.size());
    for (const auto& w : m.wrap_objects)
      out << fmt::format("  {:<24} {:<14} on {}\n", w.name, w.type, m.bodies[w.body].name);
  }
  return 0;
}

int run_cli(int argc, char** argv) {
  CLI::App app{"cohort: musculoskeletal simulation (scale, IK, ID, SO, CMC, EMG validation) over a whole "
               "motion-capture experiment, results in one SQLite database"};
  app.set_version_flag("--version", std::string("cohort ") + COHORT_VERSION);
  app.require_subcommand(1);

  std::string model_path;
  auto* inspect = app.add_subcommand("inspect", "what a model holds: bodies, joints, coordinates, markers, muscles, forces, constraints");
  inspect->add_option("MODEL", model_path, "an OpenSim model file (.osim)")->required();

  std::string setup_path;
  RunToolOptions rt;
  auto* run_tool_cmd = app.add_subcommand(
      "run-tool", "run one OpenSim setup file (InverseKinematicsTool, InverseDynamicsTool), like opensim-cmd run-tool");
  run_tool_cmd->add_option("SETUP", setup_path, "the setup file (.xml)")->required();
  run_tool_cmd->add_option("--out", rt.out_dir, "write every output into this folder instead of where the setup says");
  run_tool_cmd->add_option("--model", rt.model, "the model to use when the setup's <model_file/> is empty (or instead of it)");

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int code = app.exit(e);
    return code == 0 ? 0 : 2;
  }
  if (*inspect) return inspect_model(model_path.c_str(), std::cout, std::cerr);
  if (*run_tool_cmd) {
    rt.log = &std::cerr;
    try {
      const RunToolReport rep = run_tool(setup_path, rt);
      for (const auto& f : rep.outputs) std::cout << "wrote " << f << "\n";
      return 0;
    } catch (const InputError& e) {
      std::cerr << "cohort run-tool: " << e.what() << "\n";
      return 2;
    } catch (const std::exception& e) {
      std::cerr << "cohort run-tool: " << e.what() << "\n";
      return 1;
    }
  }
  return 2;
}

}  // namespace cohort
