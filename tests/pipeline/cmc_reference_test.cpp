// CMC against OpenSim's regression standards (Applications/CMC/tests: testCMCArm26_Thelen,
// testCMCEMGDrivenArm_Thelen, testCMCGait10dof18musc): every state column of `cohort run-tool`
// on the arm26 setups, splined standard vs result (CHECK_STORAGE_AGAINST_STANDARD), and on the
// gait10dof18musc setup (Millard2012EquilibriumMuscle, elastic tendons, fiber damping) both
// splined and compared at the standard's times, within OpenSim's tolerances; the gait
// tutorials against OpenSim 4.6's own runs of them (../opensim46).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <iostream>
#include <map>

#include "pipeline/run_cmc.hpp"
#include "pipeline/setup.hpp"
#include "pipeline/sto.hpp"
#include "solvers/filter.hpp"
#include "tests/test_support.hpp"

namespace cohort {
namespace {

namespace fs = std::filesystem;

using test::relabel_standard;  // the standard's 3.x labels as the result's 4.x state paths

// a setup's text with element <tag> set to v: the element, not its mention in the comment before it
void set_element(std::string& x, const std::string& tag, const std::string& v) {
  const auto a = x.rfind("<" + tag + ">"), b = x.rfind("</" + tag + ">");
  ASSERT_NE(a, std::string::npos) << tag;
  x.replace(a, b - a, "<" + tag + ">" + v);
}

// the row of `t` at time `time` (within 1e-7 s), or -1
Eigen::Index row_at_time(const Table& t, double time) {
  for (Eigen::Index r = 0; r < t.rows(); ++r)
    if (std::abs(t.time[r] - time) < 1e-7) return r;
  return -1;
}

// copies the row `r` of `t` into the entries of `y` whose label (`labels`) is a column of `t`;
// returns how many
int state_from(const Table& t, Eigen::Index r, const std::vector<std::string>& labels, Eigen::VectorXd& y) {
  int copied = 0;
  for (std::size_t i = 0; i < labels.size(); ++i)
    if (const int c = t.column(labels[i]); c >= 0) y[i] = t.data(r, c), ++copied;
  return copied;
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? std::nan("") : v[v.size() / 2];
}

struct CmcCase {
  CmcRunSummary summary;
  std::vector<test::ColumnRms> rms;
};

// `cohort run-tool` on an arm26 setup: by default (OpenSim's Ipopt on the fast target), or with
// `--exact-optimum`
CmcCase run_case(const std::string& setup_file, const std::string& tag, bool exact_optimum = false) {
  const fs::path dir = test::reference_dir() / "arm26_core_tests" / "cmc";
  const fs::path out = test::temp_dir(tag);
  RunToolOptions opt;
  opt.out_dir = out.string();
  opt.exact_optimum = exact_optimum;
  CmcCase c;
  run_cmc_tool(SetupFile((dir / setup_file).string()), opt, nullptr, &c.summary);
  const Table result = read_sto(c.summary.states_file);
  const Table standard = relabel_standard(read_sto((dir / "std_arm26_states.sto").string()), result);
  c.rms = test::compare_columns(result, standard);
  for (const auto& r : c.rms)
    std::cout << "  " << r.label << ": RMS " << r.rms << " (n " << r.n << ", range " << r.range << ")\n";
  std::cout << "  windows " << c.summary.windows << ", integrator steps " << c.summary.integrator_steps << ", "
            << c.summary.solve_seconds << " s\n";
  return c;
}

// testCMCArm26_Thelen: rms_tols 0.01 on every state, by the default `run-tool`: OpenSim's own
// optimizer on the fast target (Ipopt, L-BFGS, tolerance 1e-4, each window warm started from the
// last, with the defaults of the Ipopt that Simbody bundles, solvers/ipopt_library.hpp; its
// iterations in process, solvers/simtk_ipopt_qp.hpp). OpenSim 4.6 here: worst 0.0053; cohort
// 0.0059 (elbow speed), BICshort 0.0031.
TEST(CmcReference, Arm26StatesWithinOpenSimTolerance) {
  REQUIRE_REFERENCE();
  const CmcCase c = run_case("arm26_Setup_CMC.xml", "cmc_arm26_ipopt");
  // every window's fast target by the in-process iterations
  EXPECT_EQ(c.summary.fast_target_in_process, c.summary.windows + 2);  // and computeInitialStates' two
  EXPECT_EQ(c.summary.status, CmcResult::Status::Success) << c.summary.message;
  EXPECT_TRUE(c.summary.failures.empty());
  ASSERT_EQ(c.rms.size(), 16u);  // 2 coordinates, 2 speeds, 6 × (activation, fiber length)
  for (const auto& r : c.rms) {
    EXPECT_GT(r.n, 100) << r.label;
    EXPECT_LT(r.rms, 0.01) << r.label;
  }
}

// The same setup with `--exact-optimum`, the exact optimum of each window's problem: within 0.01
// on every state but BICshort's activation (measured 0.0114). The standard (2014) has a jump of
// BICshort from 0.052 to 0.088 within 10 ms at 0.53 s, where BIClong flattens: before it, its
// BICshort is its warm-started Ipopt's stopping point below the optimum of the problem it poses,
// which it catches up with there (Arm26WindowByWindowAgainstStandard). Held to the measured
// figure so that any regression shows.
TEST(CmcReference, Arm26StatesExactOptimum) {
  REQUIRE_REFERENCE();
  const CmcCase c = run_case("arm26_Setup_CMC.xml", "cmc_arm26", true);
  EXPECT_EQ(c.summary.status, CmcResult::Status::Success) << c.summary.message;
  EXPECT_TRUE(c.summary.failures.empty());
  ASSERT_EQ(c.rms.size(), 16u);
  for (const auto& r : c.rms) {
    EXPECT_GT(r.n, 100) << r.label;
    const double tol = r.label == "/forceset/BICshort/activation" ? 0.012 : 0.01;
    EXPECT_LT(r.rms, tol) << r.label;
  }
}

// arm26_Setup_CMC.xml window by window: each window starts from the standard's state at its
// start, and the activations cohort reaches at its end are compared with the standard's there.
// This places the BICshort gap of the exact optimum (Arm26StatesExactOptimum): from the
// standard's own states, the optimum raises BICshort at every window before 0.52 s (by 0.0105 to
// 0.036) where the standard's decays (0.072 to 0.052); from its state at 0.52 s it reaches the
// standard's jump to 0.088 at 0.53 s (0.0855), and from there on follows it (BICshort within
// 0.003). Other activations: within 0.0072 of the standard's at every window end. The
// standard's BICshort before 0.53 s is thus not the optimum of the problem it poses but its
// warm-started Ipopt's stopping point (tolerance 1e-4, the previous window's forces and
// multipliers as the start), which catches up with the optimum at 0.53 s. With OpenSim's Ipopt
// (FastSolver::OpenSimIpopt) from the same states, BICshort stays below the optimum too and
// comes down to the standard's stopping point (within 0.0016 at 0.51 s and 0.0011 at 0.52 s;
// its warm start is its own previous window's solution); it catches up one window after the
// standard, at 0.54 s, and from there on is within 1e-4 of the standard at every window end
// (measured 4.9e-5), as are BIClong (1e-4), BRA and TRIlong (1e-8); TRIlat and TRImed within
// 0.003. Those figures need OpenSim's force application (path_tension_jacobian): with -dL/dq
// over the wraps, BIClong ended every window 0.009 above the standard by either solver.
TEST(CmcReference, Arm26WindowByWindowAgainstStandard) {
  REQUIRE_REFERENCE();
  const fs::path dir = test::reference_dir() / "arm26_core_tests" / "cmc";
  const Table raw = read_sto((dir / "std_arm26_states.sto").string());
  Table standard;
  bool relabelled = false;
  // activations at each window's end (rounded to 10 ms): cohort's and the standard's, per label
  std::map<std::string, std::map<double, double>> ours, theirs;
  CmcOptions o;
  o.fast_solver = CmcOptions::FastSolver::ExactQP;  // first the optimum, OpenSim's Ipopt below
  o.window_hooks.start = [&](double t, Eigen::VectorXd& y, const CmcResult& so_far) {
    if (!relabelled) {
      Table labels;
      labels.labels = so_far.state_labels;
      standard = relabel_standard(raw, labels);
      relabelled = true;
    }
    const Eigen::Index r = row_at_time(standard, t);
    ASSERT_GE(r, 0) << "the standard has no state at " << t;
    EXPECT_EQ(state_from(standard, r, so_far.state_labels, y), 16) << t;
  };
  o.window_hooks.end = [&](double t_end, const Eigen::VectorXd& y, const CmcResult& so_far) {
    const Eigen::Index r = row_at_time(standard, t_end);
    ASSERT_GE(r, 0) << "the standard has no state at " << t_end;
    for (std::size_t i = 0; i < so_far.state_labels.size(); ++i) {
      const std::string& l = so_far.state_labels[i];
      const int c = standard.column(l);
      if (c < 0 || !l.ends_with("/activation")) continue;
      const double key = std::round(t_end * 100) / 100;
      ours[l][key] = y[i];
      theirs[l][key] = standard.data(r, c);
    }
  };
  const std::string bicshort = "/forceset/BICshort/activation";
  // the largest |cohort − standard| over the activations other than BICshort's (all of them if
  // `with_bicshort`) at the window ends within [t0, t1]
  auto worst = [&](double t0, double t1, bool with_bicshort, std::string& where) {
    double w = 0;
    for (const auto& [l, by_time] : ours)
      for (const auto& [t, a] : by_time)
        if (t >= t0 && t <= t1 && (with_bicshort || l != bicshort) && std::abs(a - theirs[l][t]) > w) {
          w = std::abs(a - theirs[l][t]);
          where = l + " at " + std::to_string(t);
        }
    return w;
  };
  RunToolOptions opt;
  opt.out_dir = test::temp_dir("cmc_arm26_windows").string();
  CmcRunSummary sum;
  run_cmc_tool(SetupFile((dir / "arm26_Setup_CMC.xml").string()), opt, &o, &sum);
  EXPECT_EQ(sum.status, CmcResult::Status::Success) << sum.message;
  const std::map<double, double> optimum = ours[bicshort], standard_bicshort = theirs[bicshort];
  ASSERT_TRUE(optimum.count(0.44) && optimum.count(0.53) && optimum.count(0.64));
  for (const auto& [t, a] : optimum) {
    std::cout << "  " << t << " s: BICshort " << a << " (standard " << standard_bicshort.at(t) << ")\n";
    if (t < 0.525) {
      EXPECT_GT(a - standard_bicshort.at(t), 0.01) << t;  // the optimum above the standard's stopping point
    } else {
      EXPECT_NEAR(a, standard_bicshort.at(t), 0.004) << t;
    }
  }
  EXPECT_GT(standard_bicshort.at(0.53) - standard_bicshort.at(0.52), 0.03);  // the standard's jump
  std::string where;
  const double other = worst(0, 1, false, where);
  std::cout << "  other activations: worst " << other << " (" << where << ")\n";
  EXPECT_LT(other, 0.009);

  // OpenSim's own optimizer from the same states
  o.fast_solver = CmcOptions::FastSolver::OpenSimIpopt;
  ours.clear();
  opt.out_dir = test::temp_dir("cmc_arm26_windows_ipopt").string();
  run_cmc_tool(SetupFile((dir / "arm26_Setup_CMC.xml").string()), opt, &o, &sum);
  EXPECT_EQ(sum.status, CmcResult::Status::Success) << sum.message;
  const std::map<double, double>& ipopt = ours[bicshort];
  ASSERT_TRUE(ipopt.count(0.44) && ipopt.count(0.64));
  for (const auto& [t, a] : ipopt) {
    std::cout << "  OpenSim's Ipopt, " << t << " s: BICshort " << a << " (standard " << standard_bicshort.at(t)
              << ", optimum " << optimum.at(t) << ")\n";
    // below the optimum, nearer the standard's stopping point than the optimum is, and at it by
    // 0.51 s (the first window, 0.44 s, starts from a solution of another state)
    if (t > 0.445 && t < 0.525) {
      EXPECT_LT(a, optimum.at(t) - 0.002) << t;
      EXPECT_LT(std::abs(a - standard_bicshort.at(t)), std::abs(optimum.at(t) - standard_bicshort.at(t))) << t;
    }
    if (t > 0.505 && t < 0.525) {
      EXPECT_NEAR(a, standard_bicshort.at(t), 0.002) << t;
    }
  }
  double after = 0;
  for (const auto& [t, a] : ipopt)
    if (t > 0.535) after = std::max(after, std::abs(a - standard_bicshort.at(t)));
  std::cout << "  OpenSim's Ipopt from 0.54 s: BICshort within " << after << "\n";
  EXPECT_LT(after, 1e-4);
  double biclong_after = 0;
  for (const auto& [t, a] : ours["/forceset/BIClong/activation"])
    if (t > 0.535) biclong_after = std::max(biclong_after, std::abs(a - theirs["/forceset/BIClong/activation"][t]));
  std::cout << "  OpenSim's Ipopt from 0.54 s: BIClong within " << biclong_after << "\n";
  EXPECT_LT(biclong_after, 2e-4);
  const double other_ipopt = worst(0, 1, false, where);
  std::cout << "  OpenSim's Ipopt, other activations: worst " << other_ipopt << " (" << where << ")\n";
  EXPECT_LT(other_ipopt, 0.008);  // measured 0.0059 (BIClong at 0.53 s, the window it catches up late)
}

// testCMCEMGDrivenArm_Thelen, by both solvers of the fast target
TEST(CmcReference, Arm26EmgDrivenWithinOpenSimTolerance) {
  REQUIRE_REFERENCE();
  for (const bool exact : {false, true}) {
    SCOPED_TRACE(exact ? "exact optimum" : "OpenSim's Ipopt");
    const CmcCase c = run_case("arm26_Setup_ComputedMuscleControl_EMG.xml", "cmc_arm26_emg", exact);
    EXPECT_EQ(c.summary.status, CmcResult::Status::Success) << c.summary.message;
    ASSERT_EQ(c.rms.size(), 16u);
    // its rms_tols in 4.x state order: speeds 0.05, the activations of TRIlong 0.10, TRIlat/TRImed
    // 0.25, BIClong/BICshort 0.50, all else 0.01
    const std::map<std::string, double> relaxed = {
        {"r_shoulder_elev/speed", 0.05}, {"r_elbow_flex/speed", 0.05}, {"TRIlong/activation", 0.10},
        {"TRIlat/activation", 0.25},     {"TRImed/activation", 0.25},   {"BIClong/activation", 0.50},
        {"BICshort/activation", 0.50}};
    for (const auto& r : c.rms) {
      const LabelKey k = canonical_label(r.label);
      const auto it = relaxed.find(k.name + "/" + k.quantity);
      EXPECT_LT(r.rms, it == relaxed.end() ? 0.01 : it->second) << r.label;
    }
  }
}

// The arm26 elbow-flexion tutorial (0.03 to 0.99 s) against OpenSim 4.6's own run of it
// (../opensim46/arm26_elbow_flex/cmc; README there: CMC activations depend on optimizer
// details, kinematics are the tight check).
TEST(CmcReference, Arm26TutorialAgainstOpenSim46) {
  REQUIRE_REFERENCE();
  const fs::path src = test::reference_dir() / "arm26_elbow_flex" / "OutputReference";
  const fs::path std46 = test::reference46_dir() / "arm26_elbow_flex" / "cmc" / "arm26_states.sto";
  if (!fs::exists(std46)) GTEST_SKIP() << "needs " << std46;
  const fs::path work = test::temp_dir("cmc_tutorial");
  for (const char* f : {"ComputedMuscleControl/arm26_Setup_ComputedMuscleControl.xml",
                        "ComputedMuscleControl/arm26_ComputedMuscleControl_Tasks.xml",
                        "ComputedMuscleControl/arm26_Reserve_Actuators.xml", "arm26.osim",
                        "InverseKinematics/arm26_InverseKinematics.mot"})
    fs::copy_file(src / f, work / fs::path(f).filename());
  RunToolOptions opt;
  opt.out_dir = (work / "out").string();
  CmcRunSummary sum;
  run_cmc_tool(SetupFile((work / "arm26_Setup_ComputedMuscleControl.xml").string()), opt, nullptr, &sum);
  EXPECT_EQ(sum.status, CmcResult::Status::Success) << sum.message;
  const Table result = read_sto(sum.states_file);
  const std::vector<test::ColumnRms> rms = test::compare_columns(result, read_sto(std46.string()));
  ASSERT_EQ(rms.size(), 16u);
  for (const auto& r : rms) {
    std::cout << "  " << r.label << ": RMS " << r.rms << " (n " << r.n << ", range " << r.range << ")\n";
    const LabelKey k = canonical_label(r.label);
    const double tol = k.quantity == "value" ? 0.005 : k.quantity == "speed" ? 0.02 : 0.02;
    EXPECT_LT(r.rms, tol) << r.label;
  }
}

// Failure is data: a run out of time stops with what it has; a window the actuators cannot
// serve (every muscle and reserve bounded to almost nothing by a ControlSet of constraints) is
// recorded, and with stop_on_infeasible the run ends there, files written.
TEST(CmcReference, Arm26FailuresAreRecorded) {
  REQUIRE_REFERENCE();
  const fs::path dir = test::reference_dir() / "arm26_core_tests" / "cmc";
  const fs::path work = test::temp_dir("cmc_failures");
  {
    std::ofstream c(work / "weak.xml");
    c << "<OpenSimDocument Version=\"20302\"><ControlSet name=\"weak\"><objects>\n";
    for (const char* m : {"TRIlong", "TRIlat", "TRImed", "BIClong", "BICshort", "BRA"})
      c << "<ControlLinear name=\"" << m << ".excitation\"><default_min>0.02</default_min><default_max>0.021</default_max>"
        << "</ControlLinear>\n";
    for (const char* r : {"r_shoulder_elev_reserve", "r_elbow_flex_reserve"})
      c << "<ControlLinear name=\"" << r << ".excitation\"><default_min>-0.01</default_min><default_max>0.01</default_max>"
        << "</ControlLinear>\n";
    c << "</objects></ControlSet></OpenSimDocument>\n";
    std::string x = test::slurp(dir / "arm26_Setup_CMC.xml");
    auto set = [&](const std::string& tag, const std::string& v) { set_element(x, tag, v); };
    set("model_file", (dir / "arm26.osim").string());
    set("force_set_files", (dir / "arm26_Reserve_Actuators.xml").string());
    set("desired_kinematics_file", (dir / "arm26_InverseKinematics.mot").string());
    set("task_set_file", (dir / "arm26_ComputedMuscleControl_Tasks.xml").string());
    set("constraints_file", (work / "weak.xml").string());
    std::ofstream(work / "setup.xml") << x;
  }
  RunToolOptions opt;
  opt.out_dir = (work / "out").string();
  CmcOptions o;
  o.stop_on_infeasible = true;
  CmcRunSummary sum;
  run_cmc_tool(SetupFile((work / "setup.xml").string()), opt, &o, &sum);
  EXPECT_EQ(sum.status, CmcResult::Status::Stopped);
  ASSERT_FALSE(sum.failures.empty());
  EXPECT_NE(sum.failures[0].reason.find("out of reach"), std::string::npos) << sum.failures[0].reason;
  EXPECT_NEAR(sum.failures.back().time, 0.43, 1e-9);
  EXPECT_EQ(sum.windows, 0);
  EXPECT_GE(read_sto(sum.states_file).rows(), 1);
  // without stopping, the reserves' bounds are relaxed and the run goes to the end
  o.stop_on_infeasible = false;
  run_cmc_tool(SetupFile((work / "setup.xml").string()), opt, &o, &sum);
  EXPECT_EQ(sum.status, CmcResult::Status::Success) << sum.message;
  EXPECT_EQ(sum.windows, 21);
  EXPECT_FALSE(sum.failures.empty());
  // a time budget that runs out stops the run with the rows it has
  o.time_budget_s = 1e-9;
  run_cmc_tool(SetupFile((dir / "arm26_Setup_CMC.xml").string()), opt, &o, &sum);
  EXPECT_EQ(sum.status, CmcResult::Status::Stopped);
  EXPECT_NE(sum.message.find("time budget"), std::string::npos) << sum.message;
  EXPECT_GE(read_sto(sum.states_file).rows(), 1);
}

// use_fast_optimization_target false: the desired accelerations as weighted objective terms
// (ActuatorForceTarget). OpenSim has no standard for it on arm26; the coordinates must still
// track the standard's to its tolerance (0.01 rad) and the speeds to 0.05 rad/s.
TEST(CmcReference, Arm26SlowTargetTracks) {
  REQUIRE_REFERENCE();
  const fs::path dir = test::reference_dir() / "arm26_core_tests" / "cmc";
  const fs::path work = test::temp_dir("cmc_slow");
  std::string x = test::slurp(dir / "arm26_Setup_CMC.xml");
  auto set = [&](const std::string& tag, const std::string& v) { set_element(x, tag, v); };
  set("model_file", (dir / "arm26.osim").string());
  set("force_set_files", (dir / "arm26_Reserve_Actuators.xml").string());
  set("desired_kinematics_file", (dir / "arm26_InverseKinematics.mot").string());
  set("task_set_file", (dir / "arm26_ComputedMuscleControl_Tasks.xml").string());
  set("use_fast_optimization_target", "false");
  std::ofstream(work / "setup.xml") << x;
  RunToolOptions opt;
  opt.out_dir = (work / "out").string();
  CmcRunSummary sum;
  run_cmc_tool(SetupFile((work / "setup.xml").string()), opt, nullptr, &sum);
  EXPECT_EQ(sum.status, CmcResult::Status::Success) << sum.message;
  const Table result = read_sto(sum.states_file);
  const auto rms = test::compare_columns(result, relabel_standard(read_sto((dir / "std_arm26_states.sto").string()), result));
  int checked = 0;
  for (const auto& r : rms) {
    const LabelKey k = canonical_label(r.label);
    std::cout << "  " << r.label << ": RMS " << r.rms << "\n";
    if (k.quantity == "value") {
      EXPECT_LT(r.rms, 0.01) << r.label;
      ++checked;
    }
    if (k.quantity == "speed") {
      EXPECT_LT(r.rms, 0.05) << r.label;
      ++checked;
    }
  }
  EXPECT_EQ(checked, 4);
}

// testCMCGait10dof18musc: result and standard each fitted with degree-5 interpolating GCV
// splines, evaluated at the standard's times within both ranges, |difference| <= 0.1 on every
// column. The largest |difference| per column.
struct ColumnMax {
  std::string label;
  double max_abs = 0;
  int n = 0;
};

// the rows of a table with strictly increasing times (a spline needs them)
void increasing_rows(const Table& t, Eigen::VectorXd& time, Eigen::MatrixXd& data) {
  std::vector<Eigen::Index> keep;
  for (Eigen::Index r = 0; r < t.rows(); ++r)
    if (keep.empty() || t.time[r] > t.time[keep.back()]) keep.push_back(r);
  time.resize(static_cast<Eigen::Index>(keep.size()));
  data.resize(time.size(), t.data.cols());
  for (std::size_t i = 0; i < keep.size(); ++i) {
    time[static_cast<Eigen::Index>(i)] = t.time[keep[i]];
    data.row(static_cast<Eigen::Index>(i)) = t.data.row(keep[i]);
  }
}

std::vector<ColumnMax> compare_at_standard_times(const Table& result, const Table& standard) {
  Eigen::VectorXd tr, ts;
  Eigen::MatrixXd dr, ds;
  increasing_rows(result, tr, dr);
  increasing_rows(standard, ts, ds);
  const double t0 = std::max(tr[0], ts[0]), t1 = std::min(tr[tr.size() - 1], ts[ts.size() - 1]);
  const auto fr = gcv_spline_set(tr, dr, 5, 0), fs = gcv_spline_set(ts, ds, 5, 0);
  std::vector<ColumnMax> out;
  for (std::size_t c = 0; c < standard.labels.size(); ++c) {
    const int k = result.column(standard.labels[c]);
    if (k < 0) continue;
    ColumnMax m;
    m.label = standard.labels[c];
    for (Eigen::Index r = 0; r < ts.size(); ++r) {
      if (ts[r] < t0 || ts[r] > t1) continue;
      m.max_abs = std::max(m.max_abs, std::abs(fr[k]->value(ts[r]) - fs[c]->value(ts[r])));
      ++m.n;
    }
    out.push_back(m);
  }
  return out;
}

// testCMCGait10dof18musc: every state within 0.1 of the standard at its times, by both solvers
// of the fast target (measured 0.062 by the exact optimum, 0.061 by OpenSim's Ipopt; OpenSim 4.6
// here 0.022)
TEST(CmcReference, Gait10dof18muscStatesWithinOpenSimTolerance) {
  REQUIRE_REFERENCE();
  const fs::path dir = test::reference_dir() / "gait10dof18musc_core_tests" / "cmc";
  for (const bool exact : {false, true}) {
    SCOPED_TRACE(exact ? "exact optimum" : "OpenSim's Ipopt");
    RunToolOptions opt;
    opt.out_dir = test::temp_dir("cmc_gait10dof18musc").string();
    opt.exact_optimum = exact;
    CmcRunSummary sum;
    run_cmc_tool(SetupFile((dir / "gait10dof18musc_Setup_CMC.xml").string()), opt, nullptr, &sum);
    EXPECT_EQ(sum.status, CmcResult::Status::Success) << sum.message;
    EXPECT_TRUE(sum.failures.empty()) << sum.failures.size() << " windows failed, the first at t = "
                                      << sum.failures[0].time << ": " << sum.failures[0].reason;
    const Table result = read_sto(sum.states_file);
    const Table standard = read_sto((dir / "gait10dof18musc_std_walk_subject_states_unix.sto").string());
    const std::vector<ColumnMax> cmp = compare_at_standard_times(result, standard);
    // 10 coordinates and their speeds, 18 muscles × (activation, fiber length)
    ASSERT_EQ(cmp.size(), 56u);
    double worst = 0;
    for (const auto& c : cmp) {
      EXPECT_GT(c.n, 300) << c.label;
      EXPECT_LE(c.max_abs, 0.1) << c.label;
      worst = std::max(worst, c.max_abs);
      std::cout << "  " << c.label << ": max |diff| " << c.max_abs << "\n";
    }
    std::cout << "  worst " << worst << "; windows " << sum.windows << ", integrator steps " << sum.integrator_steps
              << ", " << sum.solve_seconds << " s\n";
  }
}

// The tutorials against OpenSim 4.6's runs of them (../opensim46, README there): simulated
// coordinates (the _Kinematics_q files, degrees) within 0.5° RMS, every muscle activation
// within 0.1 RMS (splined 4.6 result at our times, over the trimmed run).
struct WalkCheck {
  double worst_coordinate = 0, worst_activation = 0;
  std::string worst_coordinate_label, worst_activation_label;
};

WalkCheck check_walk(const CmcRunSummary& sum, const fs::path& std_states, const fs::path& std_kinematics,
                     const std::map<std::string, double>& activation_tolerance) {
  WalkCheck w;
  EXPECT_EQ(sum.status, CmcResult::Status::Success) << sum.message;
  const Table states = read_sto(sum.states_file);
  std::string kin_file = sum.states_file;
  kin_file.replace(kin_file.size() - std::string("_states.sto").size(), std::string::npos, "_Kinematics_q.sto");
  const auto kin = test::compare_columns(read_sto(kin_file), read_sto(std_kinematics.string()));
  EXPECT_GE(kin.size(), 10u);
  for (const auto& r : kin) {
    std::cout << "  " << r.label << ": RMS " << r.rms << " deg\n";
    EXPECT_LE(r.rms, 0.5) << r.label;
    if (r.rms > w.worst_coordinate) w.worst_coordinate = r.rms, w.worst_coordinate_label = r.label;
  }
  int activations = 0;
  for (const auto& r : test::compare_columns(states, read_sto(std_states.string()))) {
    const LabelKey k = canonical_label(r.label);
    if (k.quantity != "activation") continue;
    ++activations;
    std::cout << "  " << r.label << ": RMS " << r.rms << "\n";
    const auto it = activation_tolerance.find(k.name);
    EXPECT_LE(r.rms, it == activation_tolerance.end() ? 0.1 : it->second) << r.label;
    if (r.rms > w.worst_activation) w.worst_activation = r.rms, w.worst_activation_label = r.label;
  }
  EXPECT_GT(activations, 0);
  std::cout << "  worst coordinate " << w.worst_coordinate_label << " " << w.worst_coordinate << " deg, worst activation "
            << w.worst_activation_label << " " << w.worst_activation << "; " << sum.windows << " windows, "
            << sum.solve_seconds << " s\n";
  return w;
}

// gait10dof18musc_walk (Millard muscles): walk_Setup_CMC.xml with subject01.osim, trimmed to
// 0.6–1.0 s.
TEST(CmcReference, Gait10dof18muscWalkAgainstOpenSim46) {
  REQUIRE_REFERENCE();
  const fs::path dir = test::reference_dir() / "gait10dof18musc_walk";
  const fs::path std46 = test::reference46_dir() / "gait10dof18musc_walk" / "cmc";
  if (!fs::exists(std46 / "walk_subject_states.sto")) GTEST_SKIP() << "needs " << std46;
  RunToolOptions opt;
  opt.out_dir = test::temp_dir("cmc_gait10dof18musc_walk").string();
  opt.model = (dir / "subject01.osim").string();
  CmcRunSummary sum;
  run_cmc_tool(SetupFile((dir / "walk_Setup_CMC.xml").string()), opt, nullptr, &sum, 1.0);
  EXPECT_TRUE(sum.failures.empty());
  // With this setup's 0.01 s windows the controls alternate between windows and the loop
  // amplifies small differences in the actuator predictor: before the predicted musculotendon
  // lengths followed OpenSim's path L(q_exp + δq) (rate ∂L/∂q · q̇_exp, not · (q̇_exp + δq̇))
  // tib_ant_r and soleus_r co-contracted from 0.73 s (activation RMS 0.24 and 0.13); then every
  // activation was within OpenSim's 0.1 (worst 0.072, gastroc_l). With the muscles equilibrated
  // at the default pose as OpenSim does (glut_max_l no longer starts at its minimum fiber
  // length, see the whole walk below) the worst is 0.0067 (tib_ant_l), coordinates 0.009°, by
  // the exact optimum; by default (OpenSim's Ipopt) 0.0064 (tib_ant_r), coordinates 0.005°.
  check_walk(sum, std46 / "walk_subject_states.sto", std46 / "walk_subject_Kinematics_q.sto", {});
}

// the value of column `label` in the last row at or before time t (a control is constant over
// its window; both files hold a row at each integrator step)
double value_at_or_before(const Table& t, const std::string& label, double time) {
  const int c = t.column(label);
  EXPECT_GE(c, 0) << label;
  Eigen::Index row = 0;
  for (Eigen::Index r = 0; r < t.rows() && t.time[r] <= time; ++r) row = r;
  return c < 0 ? std::nan("") : t.data(row, c);
}

// The whole gait10dof18musc walk, 0.6–1.9 s (about 1 s in Release). Two of OpenSim's choices
// decide it beyond the trimmed run above, each checked where it acts, before the loop's
// amplification: (1) the muscles are equilibrated at the model's default pose before t0, so a
// muscle slack at t0 starts above its minimum fiber length — glut_max_l at 0.63 s is OpenSim's
// 0.07521 m (at the minimum, 0.07079 m, before), and its force passes 1 N at 0.794 s as there;
// (2) a muscle slack at a window's end takes the control that just takes up its slack
// (muscle_control_for_force) — glut_max_r's controls over 1.00–1.09 s within 0.01 of OpenSim's
// (0.02 throughout before, OpenSim's up to 0.65). With both, the activations over the whole
// walk: 7 above 0.1 before (tib_ant_l 0.244 worst), now tib_ant_l 0.152 and tib_ant_r 0.133
// (all others <= 0.098). Those two are in the stance phases' ankle co-contraction, where both
// OpenSim and cohort alternate tib_ant and soleus/gastroc between near 0.02 and 1 from window
// to window (a period-2 cycle of the 0.01 s windows): which window takes which side there
// follows the controls' last digits: the same run with the root solver's tolerance at 3.9e-3
// instead of OpenSim's 4e-3 differs from this one by activation RMS 0.22 (tib_ant_l), with
// the predictor's accuracy at 1e-7 by 0.24 (bench/cmc_sensitivity_bench.cpp), while window by
// window, from OpenSim's states, the controls agree within 0.002 in the median window (the
// test below). So they are held at their measured figures so that a regression shows, and the
// gap is reported. Coordinates: worst 0.24° (ankle_angle_r). Those figures are the exact
// optimum's (`--exact-optimum`, which check (2) is about: its force on the bound). By default
// (OpenSim's Ipopt) the run parts from OpenSim's in the same place (0.9–1.0 s, the right
// ankle's swing) and three activations end above 0.1 (tib_ant_r 0.183, soleus_r 0.132,
// tib_ant_l 0.127; all others <= 0.10), coordinates within 0.29°. (Following Debian's Ipopt
// 3.11.9 instead of the Ipopt Simbody bundles — chiefly a fixed force's multipliers returned as
// 0 instead of ∓1e19 — six ended above 0.1, tib_ant_l 0.212 the worst; with the bundle's
// multipliers but 3.11.9's L-BFGS pair, tib_ant_l 0.184 and tib_ant_r 0.108.) For scale:
// OpenSim 4.6 itself, built from the same sources as the reference run and so reproducing it
// to the last digit, ends this walk 0.198 (tib_ant_l) from its own reference when only its BLAS
// is Debian's reference BLAS instead of ATLAS, 0.141 with integrator_error_tolerance 0.975e-5
// and 0.184 with optimization_convergence_tolerance 0.975e-5 (BENCHMARKS.md): no other run,
// OpenSim's included, can be held to 0.1 of it over the whole walk.
TEST(CmcReference, Gait10dof18muscWholeWalkAgainstOpenSim46) {
  REQUIRE_REFERENCE();
  const fs::path dir = test::reference_dir() / "gait10dof18musc_walk";
  const fs::path std46 = test::reference46_dir() / "gait10dof18musc_walk" / "cmc";
  if (!fs::exists(std46 / "walk_subject_states.sto")) GTEST_SKIP() << "needs " << std46;
  const Table std_states = read_sto((std46 / "walk_subject_states.sto").string());
  const Table std_controls = read_sto((std46 / "walk_subject_controls.sto").string());
  for (const bool exact : {true, false}) {
    SCOPED_TRACE(exact ? "exact optimum" : "OpenSim's Ipopt");
    RunToolOptions opt;
    opt.out_dir = test::temp_dir("cmc_gait10dof18musc_whole_walk").string();
    opt.model = (dir / "subject01.osim").string();
    opt.exact_optimum = exact;
    CmcRunSummary sum;
    run_cmc_tool(SetupFile((dir / "walk_Setup_CMC.xml").string()), opt, nullptr, &sum);
    EXPECT_TRUE(sum.failures.empty());
    EXPECT_EQ(sum.windows, 126);  // 0.63 s to the last window's start, 1.89 s (final time - T)
    const Table states = read_sto(sum.states_file);
    // (1) the slack glut_max_l's starting fiber length
    const std::string lce = "/forceset/glut_max_l/fiber_length";
    const double lce_std = value_at_or_before(std_states, lce, 0.63);
    EXPECT_NEAR(lce_std, 0.07521, 1e-5);
    EXPECT_NEAR(value_at_or_before(states, lce, 0.63), lce_std, 2e-5);
    if (exact) {
      // (2) the slack glut_max_r's controls, window by window: the exact optimum puts its force
      // on the bound, and muscle_control_for_force's target makes up for it
      std::string controls_file = sum.states_file;
      controls_file.replace(controls_file.size() - std::string("_states.sto").size(), std::string::npos,
                            "_controls.sto");
      const Table controls = read_sto(controls_file);
      double top = 0;
      for (int w = 0; w < 9; ++w) {
        const double t = 1.005 + 0.01 * w;
        const double ours = value_at_or_before(controls, "glut_max_r", t);
        const double theirs = value_at_or_before(std_controls, "glut_max_r", t);
        EXPECT_NEAR(ours, theirs, 0.01) << "window at " << t - 0.005 << " s";
        top = std::max(top, theirs);
      }
      EXPECT_GT(top, 0.6);  // OpenSim's controls there rise to 0.65: the check is not of 0.02 against 0.02
    }
    // the activations held at their measured figures (see above)
    const std::map<std::string, double> held =
        exact ? std::map<std::string, double>{{"tib_ant_l", 0.16}, {"tib_ant_r", 0.14}}
              : std::map<std::string, double>{{"tib_ant_r", 0.19}, {"soleus_r", 0.14}, {"tib_ant_l", 0.13}};
    const WalkCheck w = check_walk(sum, std46 / "walk_subject_states.sto", std46 / "walk_subject_Kinematics_q.sto", held);
    EXPECT_LE(w.worst_coordinate, 0.3);
  }
}

// the figures of a window-by-window replay (or their limits)
struct WalkWindows {
  double median_control = 0, worst_control = 0, worst_q = 0, worst_u = 0, worst_a = 0, worst_l = 0;
};

void expect_below(const WalkWindows& got, const WalkWindows& limit) {
  EXPECT_LT(got.median_control, limit.median_control);
  EXPECT_LT(got.worst_control, limit.worst_control);
  EXPECT_LT(got.worst_q, limit.worst_q);
  EXPECT_LT(got.worst_u, limit.worst_u);
  EXPECT_LT(got.worst_a, limit.worst_a);
  EXPECT_LT(got.worst_l, limit.worst_l);
}

WalkWindows walk_window_by_window(bool exact_optimum) {
  WalkWindows w;
  const fs::path dir = test::reference_dir() / "gait10dof18musc_walk";
  const fs::path std46 = test::reference46_dir() / "gait10dof18musc_walk" / "cmc";
  const Table S = read_sto((std46 / "walk_subject_states.sto").string());
  const Table C = read_sto((std46 / "walk_subject_controls.sto").string());
  std::vector<double> control_gap;  // per window: the largest muscle control difference
  std::string worst_control_at;
  int started = 0, ended = 0;
  CmcOptions o;
  o.window_hooks.start = [&](double t, Eigen::VectorXd& y, const CmcResult& so_far) {
    const Eigen::Index r = row_at_time(S, t);
    ASSERT_GE(r, 0) << "OpenSim 4.6 has no state at " << t;
    // 10 coordinates, 10 speeds, 18 × (activation, fiber length)
    EXPECT_EQ(state_from(S, r, so_far.state_labels, y), 56) << t;
    ++started;
  };
  o.window_hooks.controls = [&](double t, double t_end, Eigen::VectorXd& x, const CmcResult& so_far) {
    // OpenSim's controls file has a row at each integrator step; the one at the window's end
    // holds the window's controls (a muscle's excitation over the window, the others' value
    // at its end)
    const Eigen::Index r = row_at_time(C, t_end);
    ASSERT_GE(r, 0) << "OpenSim 4.6 has no controls at " << t_end;
    double gap = 0;
    for (std::size_t j = 0; j < so_far.actuator_names.size(); ++j) {
      const int c = C.column(so_far.actuator_names[j]);
      ASSERT_GE(c, 0) << so_far.actuator_names[j];
      if (so_far.is_muscle[j] && std::abs(x[j] - C.data(r, c)) > gap) {
        gap = std::abs(x[j] - C.data(r, c));
        if (gap > w.worst_control) {
          w.worst_control = gap;
          worst_control_at = so_far.actuator_names[j] + " at " + std::to_string(t);
        }
      }
      x[j] = C.data(r, c);
    }
    control_gap.push_back(gap);
  };
  o.window_hooks.end = [&](double t_end, const Eigen::VectorXd& y, const CmcResult& so_far) {
    const Eigen::Index r = row_at_time(S, t_end);
    ASSERT_GE(r, 0) << "OpenSim 4.6 has no state at " << t_end;
    Eigen::VectorXd theirs = Eigen::VectorXd::Constant(y.size(), std::nan(""));
    state_from(S, r, so_far.state_labels, theirs);
    for (std::size_t i = 0; i < so_far.state_labels.size(); ++i) {
      const std::string& l = so_far.state_labels[i];
      const double v = theirs[i];
      if (std::isnan(v)) continue;
      const double d = std::abs(y[i] - v);
      if (l.ends_with("/value")) w.worst_q = std::max(w.worst_q, d);
      else if (l.ends_with("/speed")) w.worst_u = std::max(w.worst_u, d);
      else if (l.ends_with("/activation")) w.worst_a = std::max(w.worst_a, d);
      else if (l.ends_with("/fiber_length")) w.worst_l = std::max(w.worst_l, d / v);
    }
    ++ended;
  };
  RunToolOptions opt;
  opt.out_dir = test::temp_dir("cmc_gait10dof18musc_windows").string();
  opt.exact_optimum = exact_optimum;
  opt.model = (dir / "subject01.osim").string();
  CmcRunSummary sum;
  run_cmc_tool(SetupFile((dir / "walk_Setup_CMC.xml").string()), opt, &o, &sum);
  EXPECT_EQ(sum.status, CmcResult::Status::Success) << sum.message;
  EXPECT_EQ(started, 126);
  EXPECT_EQ(ended, 126);
  w.median_control = median(control_gap);
  std::cout << "  muscle controls from OpenSim's states: median window " << w.median_control << ", worst "
            << w.worst_control << " (" << worst_control_at << ")\n  window ends: q " << w.worst_q << " rad, u "
            << w.worst_u << " rad/s, activation " << w.worst_a << ", fiber length " << w.worst_l << " (relative)\n";
  return w;
}

// The whole gait10dof18musc walk window by window against OpenSim 4.6's run of it: every window
// starts from OpenSim's state at its start; the controls cohort computes from that state are
// compared with OpenSim's for the window and then replaced by them, and the state cohort
// integrates to the window's end is compared with OpenSim's there. Each window's controller
// and simulation are so checked on their own, free of the closed loop, which amplifies
// differences far below these (see the whole-walk test above: the same run with a root
// tolerance of 3.9e-3 instead of 4e-3 differs from itself by activation RMS 0.22).
// By default (OpenSim's Ipopt on the fast target, warm started from cohort's last window) the
// muscle controls from OpenSim's states come within 0.0015 of OpenSim's in the median window,
// 0.059 at worst (tib_ant_l at 1.20 s); the window ends, integrated with OpenSim's controls,
// within 3e-5 rad, 0.004 rad/s, activation 9e-5 and fiber length 8e-5 (relative). The
// in-process Ipopt iterations make these figures the same from run to run (Ipopt itself, with
// MUMPS and ATLAS, moved them by up to 0.0005 with where its arrays lay in memory). Given
// OpenSim's own problem and warm start for a window (dumped from OpenSim 4.6's run of this
// walk), the in-process Ipopt ends within 3e-8 of OpenSim's Ipopt in the median window
// (BENCHMARKS.md); the figures here are larger because each window's warm start is cohort's own
// last solution, and OpenSim's Ipopt, whose L-BFGS matrix its Simbody bundle makes
// ill-conditioned (SimTKIpoptSettings::lbfgs_pair_as_simbody_bundle), stops where the last
// digits of its start put it. (With 3.11.9's L-BFGS pair: 0.0010 in the median window, 0.040
// at worst.)
TEST(CmcReference, Gait10dof18muscWalkWindowByWindowAgainstOpenSim46) {
  REQUIRE_REFERENCE();
  if (!fs::exists(test::reference46_dir() / "gait10dof18musc_walk" / "cmc")) GTEST_SKIP() << "needs ../opensim46";
  expect_below(walk_window_by_window(false), {0.002, 0.07, 1e-4, 0.012, 2e-4, 2e-4});
}

// The same with `--exact-optimum`: the controls from OpenSim's states within 0.002 of OpenSim's
// in the median window (half the root solver's tolerance, where both stop), 0.041 at worst
// (hamstrings_l at 1.18 s); window ends within 5e-5 rad, 0.003 rad/s, activation 9e-5 and fiber
// length 1.2e-4 (relative).
TEST(CmcReference, Gait10dof18muscWalkWindowByWindowExactOptimum) {
  REQUIRE_REFERENCE();
  if (!fs::exists(test::reference46_dir() / "gait10dof18musc_walk" / "cmc")) GTEST_SKIP() << "needs ../opensim46";
  expect_below(walk_window_by_window(true), {0.005, 0.06, 1e-4, 0.01, 2e-4, 2e-4});
}

// gait2354_walk (Thelen muscles, ControlSet constraints, 23 tasks, 77 actuators):
// subject01_Setup_CMC.xml with the RRA-adjusted model and kinematics staged as the README says,
// trimmed to 0.8–1.0 s.
TEST(CmcReference, Gait2354WalkAgainstOpenSim46) {
  REQUIRE_REFERENCE();
  const fs::path src = test::reference_dir() / "gait2354_walk";
  const fs::path std46 = test::reference46_dir() / "gait2354_walk" / "cmc";
  if (!fs::exists(std46 / "subject01_walk1_states.sto")) GTEST_SKIP() << "needs " << std46;
  const fs::path work = test::temp_dir("cmc_gait2354_walk");
  for (const char* f : {"subject01_Setup_CMC.xml", "gait2354_CMC_Actuators.xml", "gait2354_CMC_Tasks.xml",
                        "gait2354_CMC_ControlConstraints.xml", "subject01_walk1_grf.xml", "subject01_walk1_grf.mot"})
    fs::copy_file(src / f, work / f);
  fs::copy_file(src / "OutputReference" / "subject01_simbody_adjusted.osim", work / "subject01_simbody_adjusted.osim");
  fs::create_directories(work / "ResultsRRA");
  fs::copy_file(src / "OutputReference" / "ResultsRRA" / "subject01_walk1_RRA_Kinematics_q.sto",
                work / "ResultsRRA" / "subject01_walk1_RRA_Kinematics_q.sto");
  RunToolOptions opt;
  opt.out_dir = (work / "out").string();
  CmcRunSummary sum;
  run_cmc_tool(SetupFile((work / "subject01_Setup_CMC.xml").string()), opt, nullptr, &sum, 1.0);
  EXPECT_TRUE(sum.failures.empty());
  check_walk(sum, std46 / "subject01_walk1_states.sto", std46 / "subject01_walk1_Kinematics_q.sto", {});
}

// ignore_tendon_compliance (Millard's rigid tendon): the same setup with every muscle's tendon
// rigid. OpenSim has no standard for it; the muscles have no fiber-length state (no column),
// and the coordinates must still track the elastic standard's to OpenSim's 0.1 (measured
// within 0.012 rad).
TEST(CmcReference, Gait10dof18muscRigidTendonsTrack) {
  REQUIRE_REFERENCE();
  const fs::path dir = test::reference_dir() / "gait10dof18musc_core_tests" / "cmc";
  const fs::path work = test::temp_dir("cmc_gait10dof18musc_rigid");
  for (const auto& e : fs::directory_iterator(dir))
    if (e.path().filename() != "gait10dof18musc_subject01.osim") fs::copy_file(e.path(), work / e.path().filename());
  std::string osim = test::slurp(dir / "gait10dof18musc_subject01.osim");
  const std::string tag = "<max_contraction_velocity>10</max_contraction_velocity>";
  int n = 0;
  for (auto at = osim.find(tag); at != std::string::npos; at = osim.find(tag, at + 1), ++n)
    osim.insert(at + tag.size(), "<ignore_tendon_compliance>true</ignore_tendon_compliance>");
  ASSERT_EQ(n, 18);
  std::ofstream(work / "gait10dof18musc_subject01.osim") << osim;
  RunToolOptions opt;
  opt.out_dir = (work / "out").string();
  CmcRunSummary sum;
  run_cmc_tool(SetupFile((work / "gait10dof18musc_Setup_CMC.xml").string()), opt, nullptr, &sum);
  EXPECT_EQ(sum.status, CmcResult::Status::Success) << sum.message;
  EXPECT_TRUE(sum.failures.empty());
  const Table result = read_sto(sum.states_file);
  int activations = 0, fibers = 0, coordinates = 0;
  for (const auto& l : result.labels) {
    const LabelKey k = canonical_label(l);
    activations += k.quantity == "activation";
    fibers += k.quantity == "fiber_length";
  }
  EXPECT_EQ(activations, 18);
  EXPECT_EQ(fibers, 0);
  const Table standard = read_sto((dir / "gait10dof18musc_std_walk_subject_states_unix.sto").string());
  for (const auto& c : compare_at_standard_times(result, standard)) {
    if (canonical_label(c.label).quantity != "value") continue;
    ++coordinates;
    EXPECT_LE(c.max_abs, 0.02) << c.label;
  }
  EXPECT_EQ(coordinates, 10);
}

}  // namespace
}  // namespace cohort
