// Static optimization against OpenSim's standards (issue 4), compared as OpenSim's
// CHECK_STORAGE_AGAINST_STANDARD does: the standard splined (cubic interpolating), evaluated at
// our times within the common range, RMS = sqrt(Σd²/(N−1)) per column.
//   arm26_core_tests/so (testStaticOptimization.cpp testArm26): Thelen2003Muscle standards,
//     activation RMS < 0.025, force RMS < 4 N; re-typed as Millard2012EquilibriumMuscle vs the
//     Millard standards: < 0.04 and < 5 N.
//   gait10dof18musc_core_tests/so_spring (testModelWithPassiveForces): activations < 0.025,
//     forces < 3 N over the whole setup; and the fast path (central path) with its own figures.
//   arm26_elbow_flex vs OpenSim 4.6 (../opensim46/arm26_elbow_flex/so): activations < 0.025
//     (held to 0.002, see the test).
// OpenSim's results are those of an Ipopt stopped at optimizer_convergence_criterion, not the
// optimum (solvers/static_optimization.hpp). Each case runs with OpenSim's own Ipopt problem and
// settings (SoSolve::OpenSimIpopt, what `cohort run-tool` and the trial chain use; its
// iterations in process), within OpenSim's tolerances everywhere, and by the central path
// (SoSolve::CentralPath, an approximation of OpenSim's stopping point), within them everywhere
// but the whole of so_spring (4.12 N; see Gait10dofSpringCentralPath).
#include <gtest/gtest.h>

#include <pugixml.hpp>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <iostream>

#include "model/function.hpp"
#include "model/workspace.hpp"
#include "model/osim_reader.hpp"
#include "model/dynamics.hpp"
#include "pipeline/run_so.hpp"
#include "pipeline/run_tool.hpp"
#include "pipeline/sto.hpp"
#include "tests/test_support.hpp"

namespace cohort {
namespace {

namespace fs = std::filesystem;

struct Rms {
  std::string worst;
  double rms = 0;
  int columns = 0;
};

Rms compare(const Table& result, const Table& standard) {
  Rms out;
  for (const auto& c : test::compare_columns(result, standard)) {
    if (std::getenv("COHORT_TEST_LOG")) std::cerr << "  " << c.label << " rms " << c.rms << "\n";
    ++out.columns;
    if (c.rms > out.rms) {
      out.rms = c.rms;
      out.worst = c.label;
    }
  }
  return out;
}

// a copy of a setup in `dir` with properties replaced; relative paths made absolute
std::string patched(const fs::path& setup, const std::vector<std::pair<std::string, std::string>>& props,
                    const fs::path& dir, const std::vector<std::pair<std::string, std::string>>& so_props = {}) {
  pugi::xml_document doc;
  EXPECT_TRUE(doc.load_file(setup.c_str()));
  pugi::xml_node tool = doc.document_element();
  if (std::string(tool.name()) == "OpenSimDocument") tool = tool.first_element_by_path("AnalyzeTool");
  for (const char* k : {"model_file", "coordinates_file", "external_loads_file", "force_set_files"}) {
    pugi::xml_node n = tool.child(k);
    if (!n) continue;
    std::string v = n.text().get();
    v.erase(0, v.find_first_not_of(" \t"));
    v.erase(v.find_last_not_of(" \t") + 1);
    if (!v.empty() && v != "Unassigned" && fs::path(v).is_relative()) n.text().set((setup.parent_path() / v).c_str());
  }
  for (const auto& [k, v] : props) {
    pugi::xml_node n = tool.child(k.c_str());
    if (!n) n = tool.append_child(k.c_str());
    n.text().set(v.c_str());
  }
  pugi::xml_node so = tool.child("AnalysisSet").child("objects").child("StaticOptimization");
  for (const auto& [k, v] : so_props) {
    pugi::xml_node n = so.child(k.c_str());
    if (!n) n = so.append_child(k.c_str());
    n.text().set(v.c_str());
  }
  const fs::path out = dir / setup.filename();
  doc.save_file(out.c_str());
  return out.string();
}

struct SoRun {
  Table activation, force;
  StaticOptimizationRunSummary summary;
};

SoRun run(const std::string& setup_path, const fs::path& out, const MuscleKind* as = nullptr,
          SoSolve how = SoSolve::CentralPath) {
  RunToolOptions o;
  o.out_dir = out.string();
  if (std::getenv("COHORT_TEST_LOG")) o.log = &std::cerr;
  const SetupFile setup(setup_path);
  SoRun r;
  const RunToolReport rep = run_static_optimization_tool(setup, o, as, &r.summary, how);
  EXPECT_EQ(rep.outputs.size(), 2u);
  r.activation = read_sto(rep.outputs[0]);
  r.force = read_sto(rep.outputs[1]);
  return r;
}

void check(const std::string& what, const SoRun& r, const fs::path& std_act, const fs::path& std_force, double tol_a,
           double tol_f) {
  const Rms a = compare(r.activation, read_sto(std_act.string()));
  EXPECT_GT(a.columns, 0);
  EXPECT_LT(a.rms, tol_a) << what << ": worst activation column " << a.worst;
  std::cout << what << ": " << r.summary.frames << " frames, worst activation RMS " << a.rms << " (" << a.worst << ")";
  if (!std_force.empty()) {
    const Rms f = compare(r.force, read_sto(std_force.string()));
    EXPECT_GT(f.columns, 0);
    EXPECT_LT(f.rms, tol_f) << what << ": worst force column " << f.worst;
    std::cout << ", worst force RMS " << f.rms << " N (" << f.worst << ")";
  }
  std::cout << ", " << 1e3 * r.summary.solve_seconds / std::max(r.summary.frames, 1) << " ms per frame\n";
}

TEST(StaticOptimizationReference, Arm26Thelen) {
  REQUIRE_REFERENCE();
  const fs::path dir = test::reference_dir() / "arm26_core_tests/so";
  const fs::path tmp = test::temp_dir("so_arm26");
  // as OpenSim solves (0.016 N, 0.45 N; activations 3.4e-5, 0.0010; with Ipopt 3.11.9's L-BFGS
  // pair instead of the Simbody bundle's 0.42 N, 0.47 N; 0.00056, 0.0010) and by the fast path
  // (0.91 N, 0.57 N); with -dL/dq over the wraps instead of OpenSim's force application
  // (path_tension_jacobian) they were 0.93 N, 1.81 N (0.0020, 0.0035) and 0.98 N, 1.75 N
  for (const SoSolve how : {SoSolve::OpenSimIpopt, SoSolve::CentralPath})
  for (const char* name : {"arm26", "arm26_bounds"}) {
    const std::string setup = patched(dir / (std::string(name) + "_Setup_StaticOptimization.xml"), {}, tmp);
    const SoRun r = run(setup, tmp, nullptr, how);
    EXPECT_EQ(r.summary.failed_frames, 0);
    check(std::string(name) + " Thelen" + (how == SoSolve::CentralPath ? " (central path)" : ""), r, dir / ("std_Thelen2003Muscle_" + std::string(name) + "_StaticOptimization_activation.sto"),
          dir / ("std_Thelen2003Muscle_" + std::string(name) + "_StaticOptimization_force.sto"), 0.025, 4.0);
  }
}

// `cohort run-tool` solves as OpenSim does by default: its files are those of
// SoSolve::OpenSimIpopt (with `--opensim-ipopt` too); with `--exact-optimum` those of each
// frame's optimum
TEST(StaticOptimizationReference, RunToolSolvesAsOpenSimByDefault) {
  REQUIRE_REFERENCE();
  const fs::path dir = test::reference_dir() / "arm26_core_tests/so";
  const fs::path tmp = test::temp_dir("so_arm26_flag");
  const std::string setup = patched(dir / "arm26_Setup_StaticOptimization.xml", {}, tmp);
  auto by_run_tool = [&](bool opensim_flag, bool exact_flag, const std::string& sub) {
    RunToolOptions o;
    o.out_dir = (tmp / sub).string();
    o.opensim_ipopt = opensim_flag;
    o.exact_optimum = exact_flag;
    const RunToolReport rep = run_tool(setup, o);
    EXPECT_EQ(rep.outputs.size(), 2u);
    return read_sto(rep.outputs.at(0));
  };
  const Table by_default = by_run_tool(false, false, "default"), with_flag = by_run_tool(true, false, "flag"),
              exact = by_run_tool(false, true, "exact");
  const SoRun opensim = run(setup, tmp / "opensim", nullptr, SoSolve::OpenSimIpopt);
  const SoRun optimum = run(setup, tmp / "optimum", nullptr, SoSolve::ExactOptimum);
  ASSERT_EQ(by_default.data.rows(), opensim.activation.data.rows());
  ASSERT_EQ(exact.data.rows(), optimum.activation.data.rows());
  EXPECT_EQ((by_default.data - opensim.activation.data).cwiseAbs().maxCoeff(), 0.0);
  EXPECT_EQ((with_flag.data - opensim.activation.data).cwiseAbs().maxCoeff(), 0.0);
  EXPECT_EQ((exact.data - optimum.activation.data).cwiseAbs().maxCoeff(), 0.0);
  // the two stop at different points
  EXPECT_GT((by_default.data - exact.data).cwiseAbs().maxCoeff(), 1e-6);
  // and the command line takes one of the two flags: both are a usage error (exit code 2)
  const fs::path log = tmp / "both.txt";
  EXPECT_EQ(test::shell(std::string(COHORT_BINARY) + " run-tool " + setup + " --out " + (tmp / "both").string() +
                        " --opensim-ipopt --exact-optimum > " + log.string() + " 2>&1"),
            2)
      << test::slurp(log);
  EXPECT_NE(test::slurp(log).find("excludes"), std::string::npos) << test::slurp(log);
}

TEST(StaticOptimizationReference, Arm26Millard) {
  REQUIRE_REFERENCE();
  const fs::path dir = test::reference_dir() / "arm26_core_tests/so";
  const fs::path tmp = test::temp_dir("so_arm26_millard");
  const MuscleKind millard = MuscleKind::Millard2012;
  // as OpenSim solves, and by the fast path (5.00 N, 3.47 N)
  for (const SoSolve how : {SoSolve::OpenSimIpopt, SoSolve::CentralPath})
  for (const char* name : {"arm26", "arm26_bounds"}) {
    const std::string setup = patched(dir / (std::string(name) + "_Setup_StaticOptimization.xml"), {}, tmp);
    const SoRun r = run(setup, tmp, &millard, how);
    check(std::string(name) + " Millard" + (how == SoSolve::CentralPath ? " (central path)" : ""), r,
          dir / ("std_Millard2012EquilibriumMuscle_" + std::string(name) + "_StaticOptimization_activation.sto"),
          dir / ("std_Millard2012EquilibriumMuscle_" + std::string(name) + "_StaticOptimization_force.sto"), 0.04,
          // OpenSim's tolerance; cohort: 4.91 N on arm26 (BICshort), 3.29 N on arm26_bounds
          // (BIClong). The standards date from 2014 (the Thelen file read as a Millard muscle,
          // that version's Millard defaults): the differences are systematic over the motion
          // (BICshort 8 N below, BIClong 3 N above at 0.25 s, decaying to 0 by 0.65 s) where the
          // Thelen standards of the same motion and paths are met to 0.016 N, a difference in
          // the Millard muscle, not the solver's or the paths'
          5.0);
  }
}

// Σ x² per row of an activation table (columns in the order of `labels`)
std::vector<std::pair<double, double>> objective_per_row(const Table& t, const std::vector<std::string>& labels) {
  std::vector<std::pair<double, double>> out;
  for (Eigen::Index r = 0; r < t.rows(); ++r) {
    double f = 0;
    for (const std::string& l : labels) f += std::pow(t.data(r, t.column(l)), 2);
    out.push_back({t.time[r], f});
  }
  return out;
}

// the rows of a table up to time t_end
Table rows_until(const Table& t, double t_end) {
  Table o = t;
  Eigen::Index n = 0;
  while (n < t.rows() && t.time[n] <= t_end + 1e-9) ++n;
  o.time = t.time.head(n);
  o.data = t.data.topRows(n);
  return o;
}

TEST(StaticOptimizationReference, Gait10dofSpring) {
  // the whole setup (0.5-1.3 s, 84 frames), solved as OpenSim solves it
  REQUIRE_REFERENCE();
  const fs::path dir = test::reference_dir() / "gait10dof18musc_core_tests/so_spring";
  const fs::path tmp = test::temp_dir("so_spring");
  const std::string setup = patched(dir / "staticoptimization_spring_Setup.xml", {}, tmp);
  const SoRun r = run(setup, tmp, nullptr, SoSolve::OpenSimIpopt);
  EXPECT_EQ(r.summary.failed_frames, 0);
  EXPECT_EQ(r.summary.frames, 84);
  check("so_spring (OpenSim's Ipopt)", r, dir / "std_walk_subject01_ankle_spring_StaticOptimization_activation.sto",
        dir / "std_walk_subject01_ankle_spring_StaticOptimization_force.sto", 0.025, 3.0);
}

TEST(StaticOptimizationReference, Gait10dofSpringCentralPath) {
  // The central path: the optimum moved to it at μ = 1e-4/11, Ipopt's smallest
  // barrier parameter. Where OpenSim's Ipopt ran down to it the standard is that point: its
  // objective exceeds the optimum by the central path's excess (7.2e-5 vs 7.1e-5 at 0.5 s),
  // and on 0.5-0.805 s every force column meets OpenSim's 3 N (2.74 N, soleus_l; 3.91 N at the
  // exact optimum). On 0.81-1.07 s OpenSim's Ipopt stopped earlier (its excess 2 to 5 times the
  // central path's) and the left leg's forces differ by up to 12 N (tib_ant_l at 0.988 s): over
  // the whole setup the worst force column is 4.12 N (5.28 N at the exact optimum), so the
  // OpenSim comparison runs SoSolve::OpenSimIpopt; this bound catches regressions.
  REQUIRE_REFERENCE();
  const fs::path dir = test::reference_dir() / "gait10dof18musc_core_tests/so_spring";
  const fs::path tmp = test::temp_dir("so_spring_central");
  fs::create_directories(tmp / "optimum");
  const std::string setup = patched(dir / "staticoptimization_spring_Setup.xml", {}, tmp);
  const SoRun r = run(setup, tmp, nullptr, SoSolve::CentralPath);
  EXPECT_EQ(r.summary.failed_frames, 0);
  const Table std_act = read_sto((dir / "std_walk_subject01_ankle_spring_StaticOptimization_activation.sto").string());
  const Table std_force = read_sto((dir / "std_walk_subject01_ankle_spring_StaticOptimization_force.sto").string());
  check("so_spring (central path) 0.5-1.3 s", r, dir / "std_walk_subject01_ankle_spring_StaticOptimization_activation.sto",
        dir / "std_walk_subject01_ankle_spring_StaticOptimization_force.sto", 0.025, 4.5);
  // 0.5-0.805 s (33 frames; 0.805 s is one of the standard's rows): OpenSim's tolerance
  const Rms early = compare(rows_until(r.force, 0.805), std_force);
  EXPECT_LT(early.rms, 3.0) << "worst force column on 0.5-0.805 s: " << early.worst;
  std::cout << "so_spring (central path) 0.5-0.805 s: worst force RMS " << early.rms << " N (" << early.worst << ")\n";

  // the same problem solved to its optimum (criterion 0): the standard's objective is above it
  // in every frame, and in at least a fifth of the frames (21 of 84 measured) its excess is
  // the central path's within 3% — the mark of Ipopt stopping at mu_min
  const std::string exact = patched(dir / "staticoptimization_spring_Setup.xml", {}, tmp / "optimum",
                                    {{"optimizer_convergence_criterion", "0"}});
  const SoRun o = run(exact, tmp / "optimum", nullptr, SoSolve::CentralPath);
  const auto f_std = objective_per_row(std_act, r.activation.labels);
  const auto f_ours = objective_per_row(r.activation, r.activation.labels);
  const auto f_opt = objective_per_row(o.activation, r.activation.labels);
  ASSERT_EQ(f_ours.size(), f_opt.size());
  int frames = 0, matched = 0;
  for (std::size_t k = 0; k < f_opt.size(); ++k) {
    std::size_t j = 0;
    while (j + 1 < f_std.size() && std::abs(f_std[j].first - f_opt[k].first) > 1e-5) ++j;
    if (std::abs(f_std[j].first - f_opt[k].first) > 1e-5) continue;
    ++frames;
    const double excess_std = f_std[j].second - f_opt[k].second, excess_ours = f_ours[k].second - f_opt[k].second;
    EXPECT_GT(excess_std, 0) << "t = " << f_opt[k].first;
    EXPECT_GT(excess_ours, 0) << "t = " << f_opt[k].first;
    if (std::abs(excess_std / excess_ours - 1) <= 0.03) ++matched;
  }
  std::cout << "so_spring: the standard's objective excess is the central path's within 3% in " << matched << " of "
            << frames << " frames\n";
  EXPECT_GE(frames, 80);
  EXPECT_GE(5 * matched, frames);
  // and the central path is closer to OpenSim than the optimum is
  const Rms at_optimum = compare(o.force, std_force);
  const Rms ours = compare(r.force, std_force);
  std::cout << "so_spring at the exact optimum: worst force RMS " << at_optimum.rms << " N (" << at_optimum.worst << ")\n";
  EXPECT_LT(ours.rms, at_optimum.rms);
}

TEST(StaticOptimizationReference, Arm26ElbowFlexOpenSim46) {
  REQUIRE_REFERENCE();
  const fs::path dir = test::reference_dir() / "arm26_elbow_flex/OutputReference";
  const fs::path tmp = test::temp_dir("so_elbow");
  const std::string setup =
      patched(dir / "StaticOptimization/arm26_Setup_StaticOptimization.xml",
              {{"model_file", (dir / "arm26.osim").string()},
               {"coordinates_file", (dir / "InverseKinematics/arm26_InverseKinematics.mot").string()}},
              tmp);
  // OpenSim's 0.025, and the measured figures: 3e-9 as OpenSim solves (the 8 digits of its file;
  // 0.00069 with Ipopt 3.11.9's L-BFGS pair instead of the Simbody bundle's, which
  // SimTKIpoptSettings::lbfgs_pair_as_simbody_bundle follows), 0.0011 by the central path
  // (BICshort). Both need OpenSim's force application over the wraps (path_tension_jacobian):
  // with -dL/dq they were 0.0023 and 0.0024 (BIClong), which 0.002 would not let pass.
  for (const SoSolve how : {SoSolve::OpenSimIpopt, SoSolve::CentralPath}) {
    const SoRun r = run(setup, tmp, nullptr, how);
    check(std::string("arm26_elbow_flex vs 4.6") + (how == SoSolve::CentralPath ? " (central path)" : ""), r,
          test::reference46_dir() / "arm26_elbow_flex/so/arm26_StaticOptimization_activation.sto", {},
          how == SoSolve::CentralPath ? 0.002 : 1e-6, 0);
  }
}

// an analytic arm26 motion (shoulder elevation, elbow flexion; rad) and its d-th derivative
Eigen::Vector2d arm_motion(double t, int d) {
  const double w1 = 2 * M_PI, w2 = 3 * M_PI, a1 = 10 * M_PI / 180, a2 = 30 * M_PI / 180;
  const double s1 = std::sin(w1 * t), c1 = std::cos(w1 * t), s2 = std::sin(w2 * t), c2 = std::cos(w2 * t);
  Eigen::Vector2d v;
  if (d == 0) v << 20 * M_PI / 180 + a1 * s1, 60 * M_PI / 180 + a2 * s2;
  if (d == 1) v << a1 * w1 * c1, a2 * w2 * c2;
  if (d == 2) v << -a1 * w1 * w1 * s1, -a2 * w2 * w2 * s2;
  return v;
}

TEST(StaticOptimizationReference, WithoutTheModelForceSetTheControlsAreInverseDynamics) {
  // use_model_force_set false: a CoordinateActuator (optimal force 1) per free coordinate
  // replaces the muscles, so with p = 2 each control is the generalized force the motion needs;
  // on arm26 with an analytic motion it equals inverse dynamics at the exact q, q̇, q̈
  REQUIRE_REFERENCE();
  const fs::path dir = test::reference_dir() / "arm26_core_tests/so";
  const fs::path tmp = test::temp_dir("so_no_forceset");
  const Model model = read_osim((dir / "arm26.osim").string());
  const int sh = model.coordinate_index("r_shoulder_elev"), el = model.coordinate_index("r_elbow_flex");
  Table coords;
  coords.name = "analytic";
  coords.labels = {"r_shoulder_elev", "r_elbow_flex"};
  coords.in_degrees = true;
  coords.in_degrees_stated = true;
  const int n = 1001;
  coords.time = Eigen::VectorXd::LinSpaced(n, 0, 1);
  coords.data.resize(n, 2);
  for (int i = 0; i < n; ++i) coords.data.row(i) = arm_motion(coords.time[i], 0).transpose() * 180 / M_PI;
  write_sto(coords, (tmp / "analytic.mot").string());
  const std::string setup = patched(dir / "arm26_Setup_StaticOptimization.xml",
                                    {{"coordinates_file", (tmp / "analytic.mot").string()},
                                     {"lowpass_cutoff_frequency_for_coordinates", "-1"},
                                     {"initial_time", "0"},
                                     {"final_time", "1"}},
                                    tmp, {{"use_model_force_set", "false"}, {"start_time", "0"}, {"end_time", "1"}, {"step_interval", "1"}});
  const SoRun r = run(setup, tmp, nullptr, SoSolve::CentralPath);
  ASSERT_EQ(r.activation.labels, (std::vector<std::string>{"r_shoulder_elev_actuator", "r_elbow_flex_actuator"}));
  Workspace ws(model);
  double worst = 0, range = 0;
  int frames = 0;
  for (Eigen::Index f = 0; f < r.activation.rows(); ++f) {
    const double t = r.activation.time[f];
    if (t < 0.1 || t > 0.9) continue;  // away from the splines' ends
    Eigen::VectorXd q = model.default_q(), qd = Eigen::VectorXd::Zero(model.nq()), qdd = qd;
    const Eigen::Vector2d a = arm_motion(t, 0), b = arm_motion(t, 1), c = arm_motion(t, 2);
    q[sh] = a[0], q[el] = a[1], qd[sh] = b[0], qd[el] = b[1], qdd[sh] = c[0], qdd[el] = c[1];
    const Eigen::VectorXd tau = rnea(model, ws, q, qd, qdd, nullptr);
    for (int k = 0; k < 2; ++k) {
      const double want = tau[k == 0 ? sh : el];
      worst = std::max(worst, std::abs(r.activation.data(f, k) - want));
      range = std::max(range, std::abs(want));
    }
    ++frames;
  }
  std::cout << "use_model_force_set false: " << frames << " frames, worst |control - ID| " << worst << " N m (peak "
            << range << ")\n";
  EXPECT_GT(frames, 700);
  EXPECT_LT(worst, 1e-3 * range);
}

TEST(StaticOptimizationReference, SpeedsFromASpeedsFileOrAStatesFile) {
  // given speeds replace the differentiated ones, and the accelerations follow them: with
  // speeds twice the motion's, the controls (use_model_force_set false) are inverse dynamics at
  // (q, 2 q̇, 2 q̈); a states_file with value and speed columns (4.x state paths) the same
  REQUIRE_REFERENCE();
  const fs::path dir = test::reference_dir() / "arm26_core_tests/so";
  const fs::path tmp = test::temp_dir("so_speeds");
  const Model model = read_osim((dir / "arm26.osim").string());
  const int sh = model.coordinate_index("r_shoulder_elev"), el = model.coordinate_index("r_elbow_flex");
  const int n = 1001;
  Table coords, speeds, states;
  coords.time = speeds.time = states.time = Eigen::VectorXd::LinSpaced(n, 0, 1);
  coords.labels = speeds.labels = {"r_shoulder_elev", "r_elbow_flex"};
  states.labels = {"/jointset/r_shoulder/r_shoulder_elev/value", "/jointset/r_shoulder/r_shoulder_elev/speed",
                   "/jointset/r_elbow/r_elbow_flex/value", "/jointset/r_elbow/r_elbow_flex/speed"};
  coords.data.resize(n, 2);
  speeds.data.resize(n, 2);
  states.data.resize(n, 4);
  for (int i = 0; i < n; ++i) {
    const double t = coords.time[i];
    coords.data.row(i) = arm_motion(t, 0).transpose();
    speeds.data.row(i) = 2 * arm_motion(t, 1).transpose();
    states.data.row(i) << coords.data(i, 0), speeds.data(i, 0), coords.data(i, 1), speeds.data(i, 1);
  }
  coords.name = speeds.name = states.name = "analytic";
  coords.in_degrees_stated = speeds.in_degrees_stated = states.in_degrees_stated = true;  // radians
  write_sto(coords, (tmp / "q.sto").string());
  write_sto(speeds, (tmp / "u.sto").string());
  write_sto(states, (tmp / "states.sto").string());
  auto controls = [&](const std::vector<std::pair<std::string, std::string>>& files, const std::string& tag) {
    std::vector<std::pair<std::string, std::string>> props = files;
    for (const auto& p : std::vector<std::pair<std::string, std::string>>{
             {"lowpass_cutoff_frequency_for_coordinates", "-1"}, {"initial_time", "0"}, {"final_time", "1"}})
      props.push_back(p);
    fs::create_directories(tmp / tag);
    const std::string setup = patched(dir / "arm26_Setup_StaticOptimization.xml", props, tmp / tag,
                                      {{"use_model_force_set", "false"}, {"start_time", "0"}, {"end_time", "1"}});
    return run(setup, tmp / tag, nullptr, SoSolve::CentralPath).activation;
  };
  const Table with_speeds = controls({{"coordinates_file", (tmp / "q.sto").string()}, {"speeds_file", (tmp / "u.sto").string()}}, "speeds");
  const Table with_states = controls({{"coordinates_file", ""}, {"states_file", (tmp / "states.sto").string()}}, "states");
  Workspace ws(model);
  for (const Table* r : {&with_speeds, &with_states}) {
    double worst = 0, range = 0;
    int frames = 0;
    for (Eigen::Index f = 0; f < r->rows(); ++f) {
      const double t = r->time[f];
      if (t < 0.1 || t > 0.9) continue;
      Eigen::VectorXd q = model.default_q(), qd = Eigen::VectorXd::Zero(model.nq()), qdd = qd;
      const Eigen::Vector2d a = arm_motion(t, 0), b = 2 * arm_motion(t, 1), c = 2 * arm_motion(t, 2);
      q[sh] = a[0], q[el] = a[1], qd[sh] = b[0], qd[el] = b[1], qdd[sh] = c[0], qdd[el] = c[1];
      const Eigen::VectorXd tau = rnea(model, ws, q, qd, qdd, nullptr);
      for (int k = 0; k < 2; ++k) {
        worst = std::max(worst, std::abs(r->data(f, k) - tau[k == 0 ? sh : el]));
        range = std::max(range, std::abs(tau[k == 0 ? sh : el]));
      }
      ++frames;
    }
    std::cout << (r == &with_speeds ? "speeds_file" : "states_file") << ": worst |control - ID(q, 2q', 2q'')| " << worst
              << " N m (peak " << range << ")\n";
    EXPECT_GT(frames, 700);
    EXPECT_LT(worst, 1e-3 * range);
  }
}

}  // namespace
}  // namespace cohort
