// `cohort run-tool` for AnalyzeTool setups with a StaticOptimization analysis, as OpenSim 4.x's
// AnalyzeTool::run + StaticOptimization::begin/step/end (OpenSim/Tools/AnalyzeTool.cpp,
// OpenSim/Analyses/StaticOptimization.cpp):
// - coordinates from the coordinates file (degrees -> radians), padded and low-passed when
//   lowpass_cutoff_frequency_for_coordinates > 0, q̇ and q̈ along AnalyzeTool's path
//   (DerivativeScheme::analyze_tool);
// - the rows are those of the processed storage from findIndex(initial_time) to
//   findIndex(final_time); StaticOptimization records the first (begin), the last (end) and
//   every row in between whose storage index is a multiple of step_interval (step);
// - each frame's solution is where OpenSim's Ipopt stops under the setup's
//   optimizer_convergence_criterion and optimizer_max_iterations, not the exact optimum: by
//   OpenSim's own Ipopt problem and settings, or by the central path at μ = criterion / 11
//   (SoSolve; solvers/static_optimization.hpp);
// - force_set_files appended (a force whose name the model already has is kept once) or, with
//   replace_force_set, replacing the model's actuators;
// - outputs `<name>_StaticOptimization_activation.sto` (one column per actuator, ForceSet order)
//   and `<name>_StaticOptimization_force.sto` (ForceReporter: every force of the model in ForceSet
//   order — muscles and actuators at x·F, a CoordinateLimitForce's force and its potential
//   energy — then the external forces as <body>_<name>_Fx..Tz).
#include "pipeline/run_so.hpp"

#include <fmt/format.h>

#include <chrono>
#include <cmath>
#include <set>

#include "model/dynamics.hpp"
#include "model/error.hpp"
#include "model/kinematics.hpp"
#include "model/osim_reader.hpp"
#include "pipeline/external_loads.hpp"
#include "pipeline/sto.hpp"
#include "pipeline/tool_common.hpp"
#include "pipeline/trial_loads.hpp"
#include "solvers/filter.hpp"
#include "solvers/static_optimization.hpp"

namespace cohort {

namespace {

struct SoSetup {
  std::string name, model_file, coordinates_file, external_loads_file, results_directory;
  std::string states_file, speeds_file;
  bool replace_force_set = false;
  std::vector<std::string> force_set_files;
  double initial_time = 0, final_time = 1;
  double lowpass_cutoff = -1;
  int step_interval = 1;
  bool use_model_force_set = true;
  double activation_exponent = 2;
  bool use_muscle_physiology = true;
  double convergence = 1e-4;
  int max_iterations = 100;
};

SoSetup read_so_setup(const SetupFile& s) {
  SoSetup o;
  o.name = s.name();
  o.model_file = s.file("model_file");
  o.coordinates_file = s.file("coordinates_file");
  o.external_loads_file = s.file("external_loads_file");
  o.results_directory = s.file("results_directory");
  o.replace_force_set = s.boolean("replace_force_set", false);
  for (const auto& f : xml::split_ws(s.text("force_set_files"))) o.force_set_files.push_back(s.resolve(f));
  o.initial_time = s.number("initial_time", 0);
  o.final_time = s.number("final_time", 1);
  o.lowpass_cutoff = s.number("lowpass_cutoff_frequency_for_coordinates", -1);
  o.states_file = s.file("states_file");
  o.speeds_file = s.file("speeds_file");
  if (o.coordinates_file.empty() && o.states_file.empty())
    throw s.error(s.node(), "the setup names neither a <coordinates_file> nor a <states_file>");
  pugi::xml_node so;
  for (pugi::xml_node n : s.node().child("AnalysisSet").child("objects").children()) {
    if (std::string(n.name()) == "StaticOptimization") {
      if (so) throw s.error(n, "more than one StaticOptimization analysis");
      so = n;
    } else if (n.type() == pugi::node_element) {
      throw s.error(n, std::string("the analysis <") + n.name() + "> is not supported (only StaticOptimization)");
    }
  }
  if (!so) throw s.error(s.node(), "the AnalyzeTool setup has no StaticOptimization analysis");
  const auto& doc = s.doc();
  if (!xml::boolean(doc, so, "on", true)) throw s.error(so, "the StaticOptimization analysis is off");
  o.step_interval = static_cast<int>(xml::number(doc, so, "step_interval", 1));
  if (o.step_interval < 1) throw s.error(so.child("step_interval"), "step_interval must be a positive integer");
  o.use_model_force_set = xml::boolean(doc, so, "use_model_force_set", true);
  o.activation_exponent = xml::number(doc, so, "activation_exponent", 2);
  o.use_muscle_physiology = xml::boolean(doc, so, "use_muscle_physiology", true);
  o.convergence = xml::number(doc, so, "optimizer_convergence_criterion", 1e-4);
  o.max_iterations = static_cast<int>(xml::number(doc, so, "optimizer_max_iterations", 100));
  return o;
}

// CoordinateLimitForce::computePotentialEnergy
double coordinate_limit_energy(const Model& model, const Force& f, double q) {
  auto prop = [&](const char* k, double d) {
    const auto it = f.properties.find(k);
    return it == f.properties.end() ? d : std::stod(it->second);
  };
  const bool rot = model.coordinates[f.coordinate].motion == MotionType::Rotational;
  const double w = rot ? M_PI / 180.0 : 1.0;
  const double qup = w * prop("upper_limit", 0), qlow = w * prop("lower_limit", 0);
  const double Kup = prop("upper_stiffness", 1) / w, Klow = prop("lower_stiffness", 1) / w;
  const double tr = w * prop("transition", 0.1);
  // integral of K(q)(q - q_lim) with the Step stiffness: OpenSim integrates the step
  // numerically (its energy is a continuous quantity); use the same closed form by quadrature
  auto step = [](double y0, double y1, double x0, double x1, double x) {
    if (x <= x0) return y0;
    if (x >= x1) return y1;
    const double t = (x - x0) / (x1 - x0);
    return y0 + (y1 - y0) * t * t * t * (10 - 15 * t + 6 * t * t);
  };
  auto integrate = [&](double a, double b, auto g) {
    const int n = 200;
    double s = 0;
    const double h = (b - a) / n;
    for (int i = 0; i <= n; ++i) s += (i == 0 || i == n ? 1 : (i % 2 ? 4 : 2)) * g(a + i * h);
    return s * h / 3;
  };
  double e = 0;
  if (q > qup)
    e = integrate(qup, q, [&](double x) { return step(0.0, Kup, qup, qup + tr, x) * (x - qup); });
  else if (q < qlow)
    e = integrate(q, qlow, [&](double x) { return step(Klow, 0.0, qlow - tr, qlow, x) * (qlow - x); });
  return e;
}

// StaticOptimization with use_model_force_set false (OpenSim's
// CoordinateActuator::CreateForceSetOfCoordinateActuatorsForModel): what SO solves for is a
// CoordinateActuator "<coordinate>_actuator" of optimal force 1 on every unconstrained
// coordinate (not locked, prescribed or coupled), in the model's coordinate order; the model's
// muscles go, its passive forces stay and act, and its other actuators stay off (OpenSim
// disables their controllers). With p = 2 the controls are the generalized forces that inverse
// dynamics needs beyond the passive ones.
Model with_coordinate_actuators_only(const Model& in) {
  Model m = in;
  m.forces.clear();
  std::vector<bool> coupled(in.nq(), false);
  for (const auto& c : in.couplers)
    if (c.enabled && c.dependent >= 0) coupled[c.dependent] = true;
  for (int k = 0; k < in.nq(); ++k) {
    const Coordinate& c = in.coordinates[k];
    if (c.locked || c.prescribed || coupled[k]) continue;
    Force f;
    f.name = c.name + "_actuator";
    f.type = "CoordinateActuator";
    f.category = Force::Category::Actuator;
    f.coordinate = k;
    f.optimal_force = 1;
    m.forces.push_back(f);
  }
  for (const Force& f : in.forces) {
    if (f.category == Force::Category::Muscle) continue;
    Force g = f;
    if (g.category == Force::Category::Actuator) g.enabled = false;
    m.forces.push_back(g);
  }
  m.finalize();
  return m;
}

}  // namespace

RunToolReport run_static_optimization_tool(const SetupFile& setup, const RunToolOptions& opt) {
  return run_static_optimization_tool(setup, opt, nullptr, nullptr,
                                      opt.exact_optimum ? SoSolve::ExactOptimum : SoSolve::OpenSimIpopt);
}

RunToolReport run_static_optimization_tool(const SetupFile& setup, const RunToolOptions& opt, const MuscleKind* as,
                                           StaticOptimizationRunSummary* summary, SoSolve how) {
  RunToolReport rep;
  rep.tool = setup.tool();
  const SoSetup s = read_so_setup(setup);
  ToolContext ctx(setup, opt, rep);
  Model model = ctx.load_model(s.model_file, s.force_set_files, s.replace_force_set);
  if (!s.use_model_force_set) model = with_coordinate_actuators_only(model);

  // coordinates in model units; a coordinate the file lacks keeps its default. A states_file
  // (OpenSim's AnalyzeTool: it wins over coordinates_file and speeds_file, and is not filtered)
  // gives the coordinates from its value columns and the speeds from its speed columns.
  Table file, speeds;
  std::string speeds_source;
  const bool from_states = !s.states_file.empty();
  if (from_states) {
    if (!s.coordinates_file.empty()) ctx.warn("coordinates_file is ignored since states_file is set (as OpenSim)");
    if (!s.speeds_file.empty()) ctx.warn("speeds_file is ignored since states_file is set (as OpenSim)");
    const Table states = read_sto(s.states_file);
    file.name = states.name;
    file.file = states.file;
    file.time = states.time;
    file.data.resize(states.rows(), 0);
    speeds = file;
    for (const auto& c : model.coordinates) {
      const int v = states.find(c.name, "value"), u = states.find(c.name, "speed");
      if (v >= 0) file.add_column(c.name, states.data.col(v));
      if (u >= 0) speeds.add_column(c.name, states.data.col(u));
    }
    speeds_source = s.states_file;
  } else {
    file = read_sto(s.coordinates_file);
    if (!s.speeds_file.empty()) {
      speeds = read_sto(s.speeds_file);
      speeds_source = s.speeds_file;
    }
  }
  const std::string& q_source = from_states ? s.states_file : s.coordinates_file;
  std::vector<int> model_of_col, missing;
  const Table coords = coordinates_in_model_units(model, file, model_of_col, missing);
  for (int i : missing)
    ctx.warn(fmt::format("{}: no column for coordinate '{}'; its default value {} is used", q_source,
                         model.coordinates[i].name, model.coordinates[i].default_value));

  CoordinateFilterOptions fo;
  fo.lowpass_cutoff_hz = from_states ? -1 : s.lowpass_cutoff;
  fo.start_time = s.initial_time;
  fo.end_time = s.final_time;
  fo.scheme = DerivativeScheme::analyze_tool;
  SmoothedCoordinates sm = prepare_coordinates(coords, fo);
  if (!sm.ok()) throw InputError(q_source, 0, "cannot prepare the coordinates: " + sm.message);
  for (const auto& w : sm.warnings) ctx.warn(w);
  if (!speeds_source.empty()) {
    // given speeds (AnalyzeTool: linearly interpolated at the coordinates' rows, taken as
    // radians, or converted when the file says inDegrees=yes) replace the differentiated ones,
    // and the accelerations are the derivative of the quintic spline through them
    for (std::size_t c = 0; c < model_of_col.size(); ++c) {
      const Coordinate& coord = model.coordinates[model_of_col[c]];
      int u = speeds.find(coord.name, "speed");
      if (u < 0) u = speeds.column(coord.name);
      if (u < 0)
        throw InputError(speeds_source, 0, "no speed column for coordinate '" + coord.name + "' (expected " + coord.name +
                                               ", " + coord.name + "_u or its state path .../speed)");
      const double w = speeds.in_degrees && coord.motion == MotionType::Rotational ? M_PI / 180 : 1;
      for (Eigen::Index r = 0; r < sm.time.size(); ++r) {
        const double t = sm.time[r];
        const Eigen::VectorXd& T = speeds.time;
        Eigen::Index k = 0;
        while (k + 2 < T.size() && T[k + 1] < t) ++k;
        const double a = T.size() > 1 && T[k + 1] > T[k] ? std::clamp((t - T[k]) / (T[k + 1] - T[k]), 0.0, 1.0) : 0.0;
        const double v0 = speeds.data(k, u), v1 = T.size() > 1 ? speeds.data(k + 1, u) : v0;
        sm.qd(r, static_cast<Eigen::Index>(c)) = w * (v0 + a * (v1 - v0));
      }
    }
    const std::vector<FunctionPtr> fit = gcv_spline_set(sm.time, sm.qd, 5, 0);
    for (std::size_t c = 0; c < fit.size(); ++c)
      for (Eigen::Index r = 0; r < sm.time.size(); ++r) sm.qdd(r, static_cast<Eigen::Index>(c)) = fit[c]->eval(sm.time[r]).df;
  }
  // storage index of the first row (AnalyzeTool's iInitial), for the step_interval rule
  const Table processed = opensim_filtered_coordinates(coords, from_states ? -1 : s.lowpass_cutoff);
  const Eigen::Index i_initial = find_index(processed.time, s.initial_time);

  // the rows StaticOptimization records
  const Eigen::Index rows = sm.time.size();
  std::vector<Eigen::Index> frames;
  for (Eigen::Index k = 0; k < rows; ++k) {
    const Eigen::Index i = i_initial + k;
    if (k == 0 || k == rows - 1 || i % s.step_interval == 0) frames.push_back(k);
  }
  const Eigen::Index nf = static_cast<Eigen::Index>(frames.size());
  Eigen::VectorXd time(nf);
  Eigen::MatrixXd q(nf, model.nq()), qd = Eigen::MatrixXd::Zero(nf, model.nq()), qdd = Eigen::MatrixXd::Zero(nf, model.nq());
  for (int i = 0; i < model.nq(); ++i) q.col(i).setConstant(model.coordinates[i].default_value);
  for (Eigen::Index f = 0; f < nf; ++f) {
    time[f] = sm.time[frames[f]];
    for (std::size_t c = 0; c < model_of_col.size(); ++c) {
      q(f, model_of_col[c]) = sm.q(frames[f], static_cast<Eigen::Index>(c));
      qd(f, model_of_col[c]) = sm.qd(frames[f], static_cast<Eigen::Index>(c));
      qdd(f, model_of_col[c]) = sm.qdd(frames[f], static_cast<Eigen::Index>(c));
    }
  }

  std::vector<ExternalLoadSeries> loads;
  if (!s.external_loads_file.empty()) {
    const ExternalLoads el = read_external_loads(s.external_loads_file);
    loads = external_load_series(model, el, time, q);
  }

  StaticOptimizationModel so = make_static_optimization_model(model, s.use_muscle_physiology, as);
  StaticOptimizationOptions so_opt;
  so_opt.activation_exponent = s.activation_exponent;
  // stop where OpenSim's Ipopt stops (solvers/static_optimization.hpp), not at the optimum
  if (how == SoSolve::OpenSimIpopt && s.convergence > 0 && s.max_iterations >= 1) {
    so_opt.method = StaticOptimizationOptions::Method::OpenSimIpopt;
    so_opt.tolerance = s.convergence;
    so_opt.max_iterations = s.max_iterations;
    so.with_mass_matrix = true;
  } else if (how == SoSolve::CentralPath) {
    so_opt.opensim_convergence_criterion = s.convergence > 0 ? s.convergence : 0;
  }  // else the exact optimum
  StaticOptimizationSolver solver(so_opt);
  Workspace ws(model);
  StaticOptimizationFrame frame;
  const Eigen::Index na = static_cast<Eigen::Index>(so.actuators.size());
  Eigen::MatrixXd activation(nf, na), force(nf, na), passive(nf, static_cast<Eigen::Index>(so.passive.size()));
  Eigen::VectorXd x_prev;
  std::vector<Vec6> fext(model.nbodies(), Vec6::Zero());
  StaticOptimizationRunSummary sum;
  ctx.log(fmt::format("static optimization: {} frames ({} to {} s), {} actuators, {} free coordinates", nf,
                      nf ? time[0] : 0.0, nf ? time[nf - 1] : 0.0, na, so.free_coordinates.size()));
  const auto t0 = std::chrono::steady_clock::now();
  for (Eigen::Index f = 0; f < nf; ++f) {
    const Eigen::VectorXd qi = q.row(f).transpose(), qdi = qd.row(f).transpose(), qddi = qdd.row(f).transpose();
    if (!loads.empty()) {
      forward_kinematics(model, ws, qi);
      external_forces_at(model, ws, loads, f, fext);
    }
    build_static_optimization_frame(so, ws, qi, qdi, qddi, loads.empty() ? nullptr : &fext, frame);
    const StaticOptimizationFrameResult r = solver.solve(frame.problem, x_prev);
    if (!r.ok()) {
      ++sum.failed_frames;
      const int c = r.worst_row >= 0 ? so.free_coordinates[r.worst_row] : -1;
      ctx.warn(fmt::format("static optimization at t = {}: {}{}", time[f], r.message,
                           c >= 0 ? fmt::format(" (worst: {} by {:.3g})", model.coordinates[c].name, r.max_violation) : ""));
    }
    sum.worst_violation = std::max(sum.worst_violation, r.max_violation);
    sum.max_iterations = std::max(sum.max_iterations, r.iterations);
    x_prev = r.x;
    activation.row(f) = r.x.transpose();
    force.row(f) = r.x.cwiseProduct(frame.optimal_force).transpose();
    if (passive.cols()) passive.row(f) = frame.passive_force.transpose();
  }
  sum.frames = static_cast<int>(nf);
  sum.solve_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  rep.seconds = sum.solve_seconds;
  if (summary) *summary = sum;

  // activation file
  Table act;
  act.name = "Static Optimization";
  act.time = time;
  act.data = activation;
  for (int j : so.actuators) act.labels.push_back(model.forces[j].name);
  // force file: ForceSet order, then the external forces
  Table frc;
  frc.name = "ModelForces";
  frc.time = time;
  std::vector<Eigen::VectorXd> cols;
  for (int i = 0; i < static_cast<int>(model.forces.size()); ++i) {
    const Force& fo_ = model.forces[i];
    if (!fo_.enabled) continue;
    for (Eigen::Index j = 0; j < na; ++j)
      if (so.actuators[j] == i) {
        frc.labels.push_back(fo_.name);
        cols.push_back(force.col(j));
      }
    for (std::size_t k = 0; k < so.passive.size(); ++k)
      if (so.passive[k] == i) {
        frc.labels.push_back(fo_.name);
        cols.push_back(passive.col(static_cast<Eigen::Index>(k)));
        if (fo_.type != "CoordinateLimitForce") continue;  // OpenSim records the springs' force only
        Eigen::VectorXd pe(nf);
        for (Eigen::Index f = 0; f < nf; ++f) pe[f] = coordinate_limit_energy(model, fo_, q(f, fo_.coordinate));
        frc.labels.push_back("PotentialEnergy");
        cols.push_back(pe);
      }
  }
  for (const auto& L : loads) {
    const std::string stem = model.bodies[L.body].name + "_" + L.name + "_";
    const char* names[9] = {"Fx", "Fy", "Fz", "px", "py", "pz", "Tx", "Ty", "Tz"};
    for (int k = 0; k < 9; ++k) {
      frc.labels.push_back(stem + names[k]);
      cols.push_back(k < 3 ? Eigen::VectorXd(L.force.col(k)) : k < 6 ? Eigen::VectorXd(L.point.col(k - 3)) : Eigen::VectorXd(L.torque.col(k - 6)));
    }
  }
  frc.data.resize(nf, static_cast<Eigen::Index>(cols.size()));
  for (std::size_t c = 0; c < cols.size(); ++c) frc.data.col(static_cast<Eigen::Index>(c)) = cols[c];

  const std::string name = s.name.empty() ? "analysis" : s.name;
  const std::string a_path = ctx.output_path(name + "_StaticOptimization_activation.sto", s.results_directory);
  const std::string f_path = ctx.output_path(name + "_StaticOptimization_force.sto", s.results_directory);
  write_sto(act, a_path);
  write_sto(frc, f_path);
  rep.outputs.push_back(a_path);
  rep.outputs.push_back(f_path);
  ctx.log(fmt::format("static optimization done: {:.1f} us per frame, {} frames without a solution",
                      1e6 * sum.solve_seconds / std::max<Eigen::Index>(nf, 1), sum.failed_frames));
  return rep;
}

}  // namespace cohort
