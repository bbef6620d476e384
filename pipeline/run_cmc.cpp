// `cohort run-tool` for CMCTool setups (OpenSim/Tools/CMCTool.cpp). See run_cmc.hpp.
#include "pipeline/run_cmc.hpp"

#include <fmt/format.h>

#include <cmath>
#include <filesystem>
#include <optional>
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
#include "solvers/inverse_dynamics.hpp"
#include "solvers/static_optimization.hpp"

namespace cohort {

namespace fs = std::filesystem;

namespace {

struct CmcSetup {
  std::string name, model_file, results_directory, external_loads_file, desired_kinematics_file, task_set_file,
      constraints_file;
  bool replace_force_set = false;
  std::vector<std::string> force_set_files;
  double initial_time = 0, final_time = 1;
  double lowpass_cutoff = -1;
  CmcOptions options;
};

CmcSetup read_cmc_setup(const SetupFile& s, CmcOptions base) {
  CmcSetup o;
  o.name = s.name();
  o.model_file = s.file("model_file");
  o.results_directory = s.file("results_directory");
  o.external_loads_file = s.file("external_loads_file");
  o.desired_kinematics_file = s.file("desired_kinematics_file");
  o.task_set_file = s.file("task_set_file");
  o.constraints_file = s.file("constraints_file");
  o.replace_force_set = s.boolean("replace_force_set", false);
  for (const auto& f : xml::split_ws(s.text("force_set_files"))) o.force_set_files.push_back(s.resolve(f));
  o.initial_time = s.number("initial_time", 0);
  o.final_time = s.number("final_time", 1);
  o.lowpass_cutoff = s.number("lowpass_cutoff_frequency", -1);
  if (!s.file("desired_points_file").empty())
    throw s.error(s.node().child("desired_points_file"), "desired_points_file (CMC_Point tasks) is not supported yet");
  if (o.desired_kinematics_file.empty()) throw s.error(s.node(), "the setup names no <desired_kinematics_file>");
  if (o.task_set_file.empty()) throw s.error(s.node(), "the setup names no <task_set_file>");
  if (!fs::exists(o.desired_kinematics_file))
    throw s.error(s.node().child("desired_kinematics_file"), "the file '" + o.desired_kinematics_file + "' does not exist");
  if (!fs::exists(o.task_set_file))
    throw s.error(s.node().child("task_set_file"), "the file '" + o.task_set_file + "' does not exist");
  CmcOptions& c = base;
  c.time_window = s.number("cmc_time_window", 0.01);
  c.use_fast_target = s.boolean("use_fast_optimization_target", true);
  c.equilibrate_muscles = s.boolean("solve_for_equilibrium_for_auxiliary_states", true);
  c.integrator_tolerance = s.number("integrator_error_tolerance", 1e-5);
  c.max_step = s.number("maximum_integrator_step_size", 1);
  c.min_step = s.number("minimum_integrator_step_size", 1e-8);
  c.max_steps = static_cast<int>(s.number("maximum_number_of_integrator_steps", 20000));
  c.optimizer_tolerance = s.number("optimization_convergence_tolerance", 1e-4);
  c.optimizer_max_iterations = static_cast<int>(s.number("optimizer_max_iterations", 100));
  const std::string why = c.validate();
  if (!why.empty()) throw s.error(s.node(), why);
  o.options = c;
  return o;
}

// the root of an OpenSim set file, with or without the OpenSimDocument wrapper
pugi::xml_node set_root(const xml::Document& doc, const char* tag) {
  pugi::xml_node r = doc.root();
  if (std::string(r.name()) == "OpenSimDocument") r = r.child(tag);
  if (!r || std::string(r.name()) != tag) throw doc.error(doc.root(), std::string("expected a <") + tag + ">");
  return r;
}

struct TaskSet {
  std::vector<CmcJointTask> joints;
  struct StateTask {
    std::string name;
    double weight = 1;
    int line = 0;
  };
  std::vector<StateTask> states;
  std::string datafile;
};

TaskSet read_task_set(const std::string& path, const Model& model) {
  const xml::Document doc(path);
  const pugi::xml_node set = set_root(doc, "CMC_TaskSet");
  TaskSet ts;
  const std::string df = xml::child_text(set, "datafile");
  if (!is_unassigned(df)) ts.datafile = (fs::path(doc.folder()) / df).string();
  for (const pugi::xml_node t : xml::set_objects(set)) {
    const std::string tag = t.name();
    if (!xml::boolean(doc, t, "on", true)) continue;
    std::vector<bool> active;
    for (const auto& a : xml::split_ws(xml::child_text(t, "active"))) active.push_back(a == "true" || a == "1");
    if (active.empty()) active.push_back(true);
    auto first = [&](const char* k, double d) {
      if (!t.child(k)) return d;
      const std::vector<double> v = xml::numbers(doc, t.child(k));
      return v.empty() ? d : v[0];
    };
    if (tag == "CMC_Joint") {
      if (!active[0]) continue;
      CmcJointTask j;
      j.name = t.attribute("name").value();
      std::string coord = xml::child_text(t, "coordinate");
      if (coord.empty()) coord = j.name;
      j.coordinate = model.coordinate_index(coord);
      if (j.coordinate < 0)
        throw doc.error(t, "CMC_Joint '" + j.name + "': the model has no coordinate '" + coord + "'");
      j.kp = first("kp", 1);
      j.kv = first("kv", 1);
      j.ka = first("ka", 1);
      j.weight = first("weight", 1);
      ts.joints.push_back(j);
    } else if (tag == "MuscleStateTrackingTask") {
      if (!active[0]) continue;
      TaskSet::StateTask st;
      st.name = t.attribute("name").value();
      st.weight = first("weight", 1);
      st.line = doc.line_of(t);
      ts.states.push_back(st);
    } else {
      throw doc.error(t, "the CMC task <" + tag + "> is not supported (CMC_Joint, MuscleStateTrackingTask)");
    }
  }
  if (ts.joints.empty()) throw doc.error(set, "the task set has no active CMC_Joint task");
  return ts;
}

// a ControlSet of constraints: per control, default bounds and min/max nodes over time
struct ControlBound {
  int actuator = -1;
  std::optional<double> default_min, default_max;
  std::vector<std::pair<double, double>> min_nodes, max_nodes;
};

double node_value(const std::vector<std::pair<double, double>>& nodes, double t) {
  if (t <= nodes.front().first) return nodes.front().second;
  if (t >= nodes.back().first) return nodes.back().second;
  for (std::size_t i = 1; i < nodes.size(); ++i)
    if (t <= nodes[i].first) {
      const auto& [t0, v0] = nodes[i - 1];
      const auto& [t1, v1] = nodes[i];
      return t1 > t0 ? v0 + (v1 - v0) * (t - t0) / (t1 - t0) : v1;
    }
  return nodes.back().second;
}

std::vector<ControlBound> read_control_constraints(const std::string& path, const Model& model,
                                                   const std::vector<int>& actuators, RunToolReport& rep) {
  const xml::Document doc(path);
  const pugi::xml_node set = set_root(doc, "ControlSet");
  std::vector<ControlBound> out;
  for (const pugi::xml_node c : xml::set_objects(set)) {
    std::string name = c.attribute("name").value();
    const auto dot = name.rfind('.');
    if (dot != std::string::npos) name = name.substr(0, dot);  // "<actuator>.excitation"
    ControlBound b;
    for (std::size_t j = 0; j < actuators.size(); ++j)
      if (model.forces[actuators[j]].name == name) b.actuator = static_cast<int>(j);
    if (b.actuator < 0) {
      rep.warnings.push_back(fmt::format("{}:{}: control '{}' names no actuator of the model; ignored", path,
                                         doc.line_of(c), c.attribute("name").value()));
      continue;
    }
    if (c.child("default_min")) b.default_min = xml::number(doc, c, "default_min", 0);
    if (c.child("default_max")) b.default_max = xml::number(doc, c, "default_max", 0);
    auto nodes = [&](const char* k, std::vector<std::pair<double, double>>& v) {
      for (const pugi::xml_node n : xml::set_objects(c.child(k)))
        v.emplace_back(xml::number(doc, n, "t", 0), xml::number(doc, n, "value", 0));
      std::sort(v.begin(), v.end());
    };
    nodes("min_nodes", b.min_nodes);
    nodes("max_nodes", b.max_nodes);
    out.push_back(b);
  }
  return out;
}

std::vector<FunctionPtr> splines(const Eigen::VectorXd& time, const Eigen::MatrixXd& data, int degree) {
  return gcv_spline_set(time, data, degree, 0);
}

Eigen::MatrixXd derivative_samples(const std::vector<FunctionPtr>& f, const Eigen::VectorXd& time) {
  Eigen::MatrixXd d(time.size(), static_cast<Eigen::Index>(f.size()));
  for (std::size_t c = 0; c < f.size(); ++c)
    for (Eigen::Index r = 0; r < time.size(); ++r) d(r, static_cast<Eigen::Index>(c)) = f[c]->eval(time[r]).df;
  return d;
}

}  // namespace

RunToolReport run_cmc_tool(const SetupFile& setup, const RunToolOptions& opt) {
  return run_cmc_tool(setup, opt, nullptr, nullptr);
}

RunToolReport run_cmc_tool(const SetupFile& setup, const RunToolOptions& opt, const CmcOptions* overrides,
                           CmcRunSummary* summary, double final_time) {
  RunToolReport rep;
  rep.tool = setup.tool();
  CmcSetup s = read_cmc_setup(setup, overrides ? *overrides : CmcOptions{});
  if (final_time < s.final_time) s.final_time = final_time;
  if (opt.exact_optimum) s.options.fast_solver = CmcOptions::FastSolver::ExactQP;
  else if (opt.opensim_ipopt) s.options.fast_solver = CmcOptions::FastSolver::OpenSimIpopt;
  ToolContext ctx(setup, opt, rep);
  const Model model = ctx.load_model(s.model_file, s.force_set_files, s.replace_force_set);
  const int nq = model.nq();

  // desired kinematics: pad(60), lowpassFIR(50, cutoff), complete to every coordinate
  Table file = read_sto(s.desired_kinematics_file);
  // Storage::append on reading: a row with the time of the previous one replaces it
  if (file.rows() >= 2) {
    Eigen::Index kept = 0;
    for (Eigen::Index i = 1; i < file.rows(); ++i) {
      if (file.time[i] == file.time[kept]) {
        file.data.row(kept) = file.data.row(i);
      } else if (++kept != i) {
        file.time[kept] = file.time[i];
        file.data.row(kept) = file.data.row(i);
      }
    }
    if (kept + 1 < file.rows()) {
      ctx.warn(fmt::format("{}: {} row(s) repeat the previous row's time; the later row is kept",
                           s.desired_kinematics_file, file.rows() - (kept + 1)));
      file.time.conservativeResize(kept + 1);
      file.data.conservativeResize(kept + 1, Eigen::NoChange);
    }
  }
  if (file.rows() < 2) throw InputError(s.desired_kinematics_file, 0, "the desired kinematics have fewer than 2 rows");
  if (s.initial_time < file.time[0]) {
    ctx.warn(fmt::format("initial_time {} precedes the desired kinematics; {} is used", s.initial_time, file.time[0]));
    s.initial_time = file.time[0];
  }
  if (s.final_time > file.time[file.rows() - 1]) {
    ctx.warn(fmt::format("final_time {} is past the desired kinematics; {} is used", s.final_time,
                         file.time[file.rows() - 1]));
    s.final_time = file.time[file.rows() - 1];
  }
  Table kin = pad_table(file, 60);
  if (s.lowpass_cutoff >= 0) {
    const StorageFilterReport fr = lowpass_fir_table(kin, 50, s.lowpass_cutoff);
    if (fr.status != StorageFilterReport::Status::Success)
      throw InputError(s.desired_kinematics_file, 0, "cannot low-pass the desired kinematics: " + fr.message);
    for (const auto& w : fr.warnings) ctx.warn(w);
  }
  Eigen::MatrixXd q(kin.rows(), nq);
  for (int i = 0; i < nq; ++i) {
    const int c = kin.find(model.coordinates[i].name, "value");
    if (c < 0) {
      ctx.warn(fmt::format("{}: no column for coordinate '{}'; it is tracked at 0", s.desired_kinematics_file,
                           model.coordinates[i].name));
      q.col(i).setZero();
    } else {
      q.col(i) = kin.data.col(c) * to_model_units(model, i, file.in_degrees);
    }
  }
  const std::vector<FunctionPtr> q_fit = splines(kin.time, q, 5);
  const Eigen::MatrixXd u = derivative_samples(q_fit, kin.time);
  CmcProblem P;
  P.model = &model;
  P.q_desired = splines(kin.time, q, 5);
  P.u_desired = splines(kin.time, u, 5);
  P.udot_desired = splines(kin.time, derivative_samples(P.u_desired, kin.time), 5);
  P.initial_time = s.initial_time;
  P.final_time = s.final_time;

  // tasks
  const TaskSet ts = read_task_set(s.task_set_file, model);
  P.joint_tasks = ts.joints;
  const StaticOptimizationModel so = make_static_optimization_model(model, true);
  if (!ts.states.empty()) {
    if (ts.datafile.empty()) throw InputError(s.task_set_file, ts.states[0].line, "state tracking tasks need the task set's <datafile>");
    const Table data = read_sto(ts.datafile);
    for (const auto& st : ts.states) {
      const auto dot = st.name.rfind('.');
      const std::string muscle = st.name.substr(0, dot), quantity = dot == std::string::npos ? "" : st.name.substr(dot + 1);
      if (quantity != "activation")
        throw InputError(s.task_set_file, st.line, "MuscleStateTrackingTask '" + st.name + "': only activations are tracked");
      CmcActivationTask a;
      a.name = st.name;
      a.weight = st.weight;
      for (std::size_t j = 0; j < so.actuators.size(); ++j)
        if (so.is_muscle[j] && model.forces[so.actuators[j]].name == muscle) a.actuator = static_cast<int>(j);
      if (a.actuator < 0) throw InputError(s.task_set_file, st.line, "the model has no muscle '" + muscle + "'");
      const int c = data.find(muscle, "activation");
      if (c < 0) throw InputError(ts.datafile, 0, "no column for '" + st.name + "'");
      a.target = gcv_spline_set(data.time, data.data.col(c), 3, 0)[0];
      P.activation_tasks.push_back(a);
    }
  }

  // control constraints
  std::vector<ControlBound> bounds;
  if (!s.constraints_file.empty()) {
    bounds = read_control_constraints(s.constraints_file, model, so.actuators, rep);
    P.control_bounds = [bounds](double t, Eigen::VectorXd& lo, Eigen::VectorXd& hi) {
      for (const ControlBound& b : bounds) {
        if (!b.min_nodes.empty()) lo[b.actuator] = node_value(b.min_nodes, t);
        else if (b.default_min) lo[b.actuator] = *b.default_min;
        if (!b.max_nodes.empty()) hi[b.actuator] = node_value(b.max_nodes, t);
        else if (b.default_max) hi[b.actuator] = *b.default_max;
      }
    };
  }

  // external loads: the series at a 1 ms grid over the run (points carried by the desired
  // kinematics, as OpenSim's ExternalForce takes them), linear in time between
  std::vector<ExternalLoadSeries> loads;
  Eigen::VectorXd load_time;
  if (!s.external_loads_file.empty()) {
    const ExternalLoads el = read_external_loads(s.external_loads_file);
    const int n = std::max(2, static_cast<int>(std::ceil((s.final_time - s.initial_time) / 1e-3)) + 1);
    load_time = Eigen::VectorXd::LinSpaced(n, s.initial_time, s.final_time);
    Eigen::MatrixXd qg(n, nq);
    for (int r = 0; r < n; ++r)
      for (int i = 0; i < nq; ++i) qg(r, i) = P.q_desired[i]->value(load_time[r]);
    loads = external_load_series(model, el, load_time, qg);
    P.loads = [&loads, &load_time](double t, const Workspace& ws, std::vector<Vec6>& f) {
      const Eigen::Index n = load_time.size();
      const double h = (load_time[n - 1] - load_time[0]) / static_cast<double>(n - 1);
      const double pos = std::clamp((t - load_time[0]) / h, 0.0, static_cast<double>(n - 1));
      const Eigen::Index i = std::min<Eigen::Index>(static_cast<Eigen::Index>(pos), n - 2);
      const double w = pos - static_cast<double>(i);
      for (const auto& L : loads) {
        const Vec3 F = (1 - w) * L.force.row(i).transpose() + w * L.force.row(i + 1).transpose();
        const Vec3 p = (1 - w) * L.point.row(i).transpose() + w * L.point.row(i + 1).transpose();
        const Vec3 T = (1 - w) * L.torque.row(i).transpose() + w * L.torque.row(i + 1).transpose();
        f[L.body] += spatial_force_on_body(ws, L.body, F, p, T);
      }
    };
  }

  ctx.log(fmt::format("computed muscle control: {} to {} s, window {} s, {} tasks, {} actuators ({} target)",
                      s.initial_time, s.final_time, s.options.time_window, P.joint_tasks.size(), so.actuators.size(),
                      s.options.use_fast_target ? "fast" : "slow"));
  const CmcResult R = run_computed_muscle_control(P, s.options);
  rep.seconds = R.seconds;
  for (const CmcFailure& f : R.failures) ctx.warn(fmt::format("CMC at t = {}: {}", f.time, f.reason));

  // outputs
  const std::string name = s.name.empty() ? "cmc" : s.name;
  auto write = [&](Table& t, const std::string& suffix) {
    const std::string path = ctx.output_path(name + suffix, s.results_directory);
    write_sto(t, path);
    rep.outputs.push_back(path);
    return path;
  };
  Table states;
  states.name = name + "_states";
  states.in_degrees = false;
  states.in_degrees_stated = true;
  states.time = R.state_time;
  states.labels = R.state_labels;
  states.data = R.states;
  const std::string states_path = write(states, "_states.sto");
  const std::vector<std::string>& act_names = R.actuator_names;
  Table controls;
  controls.name = "ControlSet";
  controls.time = R.control_time;
  controls.labels = act_names;
  controls.data = R.controls;
  write(controls, "_controls.sto");
  Table force;
  force.name = "Actuation_force";
  force.time = R.force_time;
  force.labels = act_names;
  force.data = R.forces;
  write(force, "_Actuation_force.sto");
  Table perr;
  perr.name = "PositionErrors";
  perr.time = R.error_time;
  for (const auto& t : P.joint_tasks) perr.labels.push_back(t.name);
  perr.data = R.position_errors;
  write(perr, "_pErr.sto");
  Table kq = motion_table(model, R.state_time, R.states.leftCols(nq));
  kq.name = "Kinematics_q";
  write(kq, "_Kinematics_q.sto");

  const std::string ipopt = R.fast_target_in_process + R.fast_target_by_ipopt == 0
                                ? std::string()
                                : fmt::format(" (OpenSim's Ipopt: {} windows in process, {} by Ipopt itself)",
                                              R.fast_target_in_process, R.fast_target_by_ipopt);
  ctx.log(fmt::format("computed muscle control done: {} windows, {} integrator steps, {:.3f} s{}{}", R.windows,
                      R.integrator_steps, R.seconds, ipopt, R.ok() ? "" : " — " + R.message));
  if (summary) {
    summary->status = R.status;
    summary->message = R.message;
    summary->failures = R.failures;
    summary->windows = R.windows;
    summary->fast_target_in_process = R.fast_target_in_process;
    summary->fast_target_by_ipopt = R.fast_target_by_ipopt;
    summary->integrator_steps = R.integrator_steps;
    summary->solve_seconds = R.seconds;
    summary->states_file = states_path;
  }
  return rep;
}

}  // namespace cohort
