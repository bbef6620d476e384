// Automatic settings (issue 11): reserves sized from the muscles' moment arms and the trial's
// inverse dynamics, CMC's derived task set, and the OpenSim reference cases run with them
// instead of their hand-made files.
#include <gtest/gtest.h>
#include <sqlite3.h>

#include <pugixml.hpp>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>

#include "model/geometry_path.hpp"
#include "model/kinematics.hpp"
#include "model/osim_reader.hpp"
#include "model/workspace.hpp"
#include "pipeline/automatic_settings.hpp"
#include "pipeline/run_cmc.hpp"
#include "pipeline/setup.hpp"
#include "pipeline/sto.hpp"
#include "solvers/inverse_dynamics.hpp"
#include "solvers/static_optimization.hpp"
#include "tests/test_support.hpp"

namespace cohort {
namespace {

namespace fs = std::filesystem;

// the share of a one-coordinate moment b that the reserve carries at the optimum of
// Σ a² + c² (the dense QP of static optimization), muscles in [0, 1], the reserve unbounded
double optimal_share(const Eigen::VectorXd& k, double reserve, double b) {
  StaticOptimizationProblem p;
  p.A.resize(1, k.size() + 1);
  p.A.row(0).head(k.size()) = k.transpose();
  p.A(0, k.size()) = reserve;
  p.b = Eigen::VectorXd::Constant(1, b);
  p.lower = Eigen::VectorXd::Zero(k.size() + 1);
  p.upper = Eigen::VectorXd::Ones(k.size() + 1);
  p.lower[k.size()] = -1e300;
  p.upper[k.size()] = 1e300;
  const auto r = solve_static_optimization_qp(p);
  EXPECT_TRUE(r.ok()) << r.message;
  return reserve * r.x[k.size()] / b;
}

TEST(AutomaticReserves, CarryTheTargetShareAtTheOptimum) {
  REQUIRE_REFERENCE();
  Model model = read_osim((test::reference_dir() / "arm26_core_tests/so/arm26.osim").string());
  const int shoulder = model.coordinate_index("r_shoulder_elev"), elbow = model.coordinate_index("r_elbow_flex");
  model.coordinates[shoulder].locked = true;  // one free coordinate: the elbow
  ReserveSizingOptions o;
  o.share = 0.02;
  const auto rs = automatic_reserves(model, Eigen::MatrixXd(), Table(), o);
  ASSERT_EQ(rs.size(), 1u);
  EXPECT_EQ(rs[0].name, "r_elbow_flex_reserve");
  EXPECT_TRUE(rs[0].muscle_actuated);
  // the muscles' moment arms about the elbow as static optimization takes them (OpenSim's,
  // with its wrapping), and by central differences of their path lengths
  const Eigen::VectorXd q0 = model.default_q();
  Workspace ws(model);
  std::vector<double> k;
  double s_pos = 0, s_neg = 0, fd_pos = 0, fd_neg = 0;
  const double h = 1e-6;
  Eigen::VectorXd r(model.nq());
  for (const Force& f : model.forces) {
    if (f.category != Force::Category::Muscle) continue;
    const double f0 = f.max_isometric_force * std::cos(f.pennation_angle_at_optimal);
    forward_kinematics(model, ws, q0, Eigen::VectorXd::Zero(model.nq()));
    geometry_path_moment_arms(model, ws, q0, f.path, r);
    k.push_back(f0 * r[elbow]);
    (r[elbow] > 0 ? s_pos : s_neg) += k.back() * k.back();
    Eigen::VectorXd qp = q0, qm = q0;
    qp[elbow] += h;
    qm[elbow] -= h;
    forward_kinematics(model, ws, qp);
    const double lp = geometry_path_length(model, ws, qp, f.path);
    forward_kinematics(model, ws, qm);
    const double lm = geometry_path_length(model, ws, qm, f.path);
    const double fd = -(lp - lm) / (2 * h);
    (fd > 0 ? fd_pos : fd_neg) += f0 * fd * f0 * fd;
  }
  const double expected = std::sqrt(o.share / (1 - o.share) * std::min(s_pos, s_neg));
  EXPECT_NEAR(rs[0].optimal_force, expected, 1e-9 * expected);
  // -dL/dq differs from OpenSim's wrapped moment arms by up to a millimetre on arm26 (see
  // geometry_path_test): the sizing by finite differences agrees within 2%
  EXPECT_NEAR(rs[0].optimal_force, std::sqrt(o.share / (1 - o.share) * std::min(fd_pos, fd_neg)), 0.02 * expected);
  // at the optimum the reserve carries exactly the target share of a moment in the weaker
  // direction, and less in the stronger one (far from the muscles' bounds)
  const Eigen::VectorXd kv = Eigen::Map<const Eigen::VectorXd>(k.data(), static_cast<Eigen::Index>(k.size()));
  const double weak = s_pos < s_neg ? 1 : -1;
  EXPECT_NEAR(optimal_share(kv, rs[0].optimal_force, 5 * weak), o.share, 1e-6);
  const double strong = optimal_share(kv, rs[0].optimal_force, -5 * weak);
  EXPECT_LT(strong, o.share);
  EXPECT_NEAR(strong, rs[0].optimal_force * rs[0].optimal_force /
                          (rs[0].optimal_force * rs[0].optimal_force + std::max(s_pos, s_neg)), 1e-6);
}

TEST(AutomaticReserves, CoordinatesNoMuscleMovesTakeThePeakMoment) {
  REQUIRE_REFERENCE();
  const auto R = test::reference_dir() / "gait10dof18musc_walk";
  const Model model = read_osim((R / "subject01.osim").string());
  // inverse-dynamics moments with known peaks
  Table id;
  id.time = Eigen::Vector3d(0, 0.01, 0.02);
  id.data = Eigen::MatrixXd::Zero(3, model.nq());
  for (int k = 0; k < model.nq(); ++k) {
    id.labels.push_back(generalized_force_label(model, k));
    id.data.col(k) = Eigen::Vector3d(10 + k, -(250 + k), 3);
  }
  const auto rs = automatic_reserves(model, Eigen::MatrixXd(), id);
  EXPECT_EQ(static_cast<int>(rs.size()), model.nq());  // every coordinate is free
  for (const auto& r : rs) {
    const std::string& c = model.coordinates[r.coordinate].name;
    const bool root = c.rfind("pelvis_", 0) == 0;
    // the pelvis (residuals) and the lumbar joint have no muscle; the legs' joints have both ways
    if (root || c == "lumbar_extension") {
      EXPECT_FALSE(r.muscle_actuated) << c;
      EXPECT_DOUBLE_EQ(r.optimal_force, 250 + r.coordinate) << c;
    } else {
      EXPECT_TRUE(r.muscle_actuated) << c << ": " << r.why;
      EXPECT_GT(r.optimal_force, 0.5) << c;
      EXPECT_LT(r.optimal_force, 100) << c;
    }
  }
  // written as a ForceSet and read back onto the model: the same actuators; coordinates that a
  // CoordinateActuator already drives get none
  const fs::path f = test::temp_dir("auto_reserves") / "reserves.xml";
  std::ofstream(f) << reserve_force_set_xml(model, rs);
  const Model with = with_force_set(model, f.string(), false);
  int found = 0;
  for (const auto& r : rs) {
    const int i = with.force_index(r.name);
    ASSERT_GE(i, 0) << r.name;
    EXPECT_EQ(with.forces[i].coordinate, r.coordinate);
    EXPECT_NEAR(with.forces[i].optimal_force, r.optimal_force, 1e-9 * r.optimal_force);
    found += 1;
  }
  EXPECT_EQ(found, model.nq());
  EXPECT_TRUE(automatic_reserves(with, Eigen::MatrixXd(), id).empty());
}

TEST(AutomaticReserves, BadShareIsAClearError) {
  REQUIRE_REFERENCE();
  const Model model = read_osim((test::reference_dir() / "arm26_core_tests/so/arm26.osim").string());
  ReserveSizingOptions o;
  o.share = 1.5;
  try {
    automatic_reserves(model, Eigen::MatrixXd(), Table(), o);
    FAIL() << "a share of 1.5 was accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("(0, 1)"), std::string::npos) << e.what();
  }
}

TEST(DerivedCmcTasks, GainsFromTheBandwidthAndWeightsFromTheRange) {
  REQUIRE_REFERENCE();
  const Model model = read_osim((test::reference_dir() / "arm26_core_tests/so/arm26.osim").string());
  // the shoulder moves 0.2 rad, the elbow 0.8 rad: weights 1/range², mean 1 → 1.882, 0.118
  Eigen::MatrixXd q(2, 2);
  q << 0, 0, 0.2, 0.8;
  std::vector<ChoiceRecord> choices;
  const std::string xml = derived_cmc_task_set(model, q, 10, &choices);
  pugi::xml_document doc;
  ASSERT_TRUE(doc.load_string(xml.c_str()));
  std::map<std::string, double> w;
  for (pugi::xml_node j : doc.child("OpenSimDocument").child("CMC_TaskSet").child("objects").children("CMC_Joint")) {
    EXPECT_EQ(std::string(j.child_value("kp")), "100 1 1");
    EXPECT_EQ(std::string(j.child_value("kv")), "20 1 1");
    w[j.child_value("coordinate")] = std::stod(j.child_value("weight"));
  }
  ASSERT_EQ(w.size(), 2u);
  const double a = 1 / 0.04, b = 1 / 0.64, mean = (a + b) / 2;
  EXPECT_NEAR(w["r_shoulder_elev"], a / mean, 1e-9);
  EXPECT_NEAR(w["r_elbow_flex"], b / mean, 1e-9);
  int weights = 0;
  for (const auto& c : choices) weights += c.name.rfind("cmc.weight.", 0) == 0;
  EXPECT_EQ(weights, 2);
}

// the OpenSim reference cases with automatic settings instead of their hand-made files

std::string run(const std::string& args, const fs::path& log) {
  return std::string(COHORT_BINARY) + " " + args + " > " + log.string() + " 2>&1";
}

// the gait10dof18musc walk through the batch (IK, ID, SO, CMC over 0.7-1.1 s), with the
// tutorial's reserve and CMC task files, or ("") with the automatic ones; the trial's folder
fs::path walk_trial(const fs::path& dir, const std::string& force_set, const std::string& cmc_tasks) {
  const auto R = test::reference_dir() / "gait10dof18musc_walk";
  std::ostringstream m;
  m << "[experiment]\nname = \"auto\"\nmodel = \"" << (R / "subject01.osim").string() << "\"\noutput = \"out\"\n"
    << "stages = [\"ik\", \"id\", \"so\", \"cmc\"]\n"
    << "[parameters.ik]\ntask_set = \"" << (R / "IK/walk_Setup_IK.xml").string() << "\"\n"
    << "[parameters.so]\nforce_set = \"" << force_set << "\"\n"
    // the settings compared at each window's exact optimum: OpenSim's Ipopt's stopping points
    // follow the problem's scaling, which the reserves' sizes are part of
    << "[parameters.cmc]\ntask_set = \"" << cmc_tasks << "\"\nfast_target_solver = \"exact\"\n"
    << "[[subject]]\nid = \"S\"\nmass_kg = 72.6\n"
    << "[[trial]]\nsubject = \"S\"\nid = \"walk\"\nmarkers = \"" << (R / "subject01_walk.trc").string()
    << "\"\nexternal_loads = \"" << (R / "subject01_walk_grf.xml").string() << "\"\ntime = [0.7, 1.1]\n";
  fs::create_directories(dir);
  std::ofstream(dir / "manifest.toml") << m.str();
  EXPECT_EQ(test::shell(run("run " + (dir / "manifest.toml").string(), dir / "log.txt")), 0) << test::slurp(dir / "log.txt");
  return dir / "out/S/walk";
}

// the largest RMS difference over the columns both tables have whose label `keep` accepts
template <class Keep>
std::pair<double, std::string> worst_rms(const Table& a, const Table& b, Keep keep, int* columns) {
  std::pair<double, std::string> w{0.0, ""};
  *columns = 0;
  const Eigen::Index n = std::min(a.rows(), b.rows());
  for (int c = 0; c < a.cols(); ++c) {
    const int k = b.column(a.labels[c]);
    if (k < 0 || !keep(a.labels[c])) continue;
    ++*columns;
    const double rms = std::sqrt((a.data.col(c).head(n) - b.data.col(k).head(n)).squaredNorm() / n);
    if (rms > w.first) w = {rms, a.labels[c]};
  }
  return w;
}

TEST(AutomaticSettingsReference, Gait10dofWalkWithAutomaticReservesAndTasksAgreesWithTheHandMadeFiles) {
  REQUIRE_REFERENCE();
  const auto R = test::reference_dir() / "gait10dof18musc_walk";
  const fs::path base = test::temp_dir("auto_walk");
  const fs::path hand = walk_trial(base / "hand", (R / "CMC/gait10dof_Reserve_Actuators.xml").string(),
                                   (R / "CMC/gait10dof_Kinematics_Tracking_Tasks.xml").string());
  const fs::path automatic = walk_trial(base / "auto", "", "");
  const Model model = read_osim((R / "subject01.osim").string());
  auto is_muscle = [&](const std::string& label) {
    const int f = model.force_index(label);
    return f >= 0 && model.forces[f].category == Force::Category::Muscle;
  };
  // SO: the muscles' activations
  int muscles = 0;
  const auto so = worst_rms(read_sto((hand / "so_activation.sto").string()), read_sto((automatic / "so_activation.sto").string()),
                            is_muscle, &muscles);
  std::cout << "SO activations, automatic vs hand-made reserves: worst RMS " << so.first << " (" << so.second << ") over "
            << muscles << " muscles\n";
  EXPECT_EQ(muscles, 18);
  // within the CMC issue's activation tolerance (0.1); the reserves differ (1 N m by hand, sized
  // for a 1% share here), so the muscles carry up to 1% less
  EXPECT_LT(so.first, 0.1);
  // CMC: the tutorial's tasks (kp 100, kv 20, weights by hand) and reserves, or the derived tasks
  // and the automatic reserves: coordinates and activations within the CMC issue's tolerances
  // (the states are at each run's integrator steps: the hand-made run's splined at the other's)
  const Table ch = read_sto((hand / "cmc_states.sto").string()), ca = read_sto((automatic / "cmc_states.sto").string());
  int coords = 0, acts = 0;
  std::pair<double, std::string> q{0.0, ""}, a{0.0, ""};
  for (const auto& c : test::compare_columns(ca, ch)) {
    const LabelKey k = canonical_label(c.label);
    const int qi = model.coordinate_index(k.name);
    if (k.quantity == "value" && qi >= 0 && model.coordinates[qi].motion == MotionType::Rotational) {
      ++coords;
      if (c.rms > q.first) q = {c.rms, c.label};
    } else if (k.quantity == "activation") {
      ++acts;
      // tib_ant_r and soleus_r: the two activations that alternate window to window in cohort's
      // CMC of this walk (issue 6: 0.235 and 0.124 against OpenSim 4.6), where any change of
      // reserves or weights moves them; held apart, within that bounds for them
      if (k.name == "tib_ant_r" || k.name == "soleus_r") {
        std::cout << "  " << k.name << " activation RMS " << c.rms << "\n";
        EXPECT_LT(c.rms, k.name == "tib_ant_r" ? 0.25 : 0.15);
      } else if (c.rms > a.first) {
        a = {c.rms, c.label};
      }
    }
  }
  std::cout << "CMC, automatic vs hand-made: worst coordinate RMS " << q.first * 180 / M_PI << " deg (" << q.second
            << "), worst activation RMS of the other muscles " << a.first << " (" << a.second << ")\n";
  EXPECT_GE(coords, 7);
  EXPECT_EQ(acts, 18);
  EXPECT_LT(q.first * 180 / M_PI, 0.5);
  EXPECT_LT(a.first, 0.1);
  // and every trust flag is stored for the automatic run, the pelvis's translational tracking too
  const std::string db = (base / "auto/out/results.db").string();
  sqlite3* h = nullptr;
  ASSERT_EQ(sqlite3_open_v2(db.c_str(), &h, SQLITE_OPEN_READONLY, nullptr), SQLITE_OK);
  sqlite3_stmt* st = nullptr;
  sqlite3_prepare_v2(h, "SELECT metric FROM quality ORDER BY metric", -1, &st, nullptr);
  std::string metrics;
  while (sqlite3_step(st) == SQLITE_ROW) metrics += std::string(reinterpret_cast<const char*>(sqlite3_column_text(st, 0))) + " ";
  sqlite3_finalize(st);
  sqlite3_close(h);
  for (const char* m : {"ik_marker_error_max_m", "id_residual_force_fraction", "so_reserve_share", "cmc_tracking_error_deg",
                        "cmc_tracking_error_m"})
    EXPECT_NE(metrics.find(m), std::string::npos) << m << " not in " << metrics;
}

TEST(AutomaticSettingsReference, Arm26CmcWithDerivedTasksAndAutomaticReserves) {
  REQUIRE_REFERENCE();
  const fs::path dir = test::reference_dir() / "arm26_core_tests/cmc";
  const fs::path out = test::temp_dir("auto_cmc");
  const Model model = read_osim((dir / "arm26.osim").string());
  // the desired kinematics in model units, for the tasks' weights and the reserves' poses
  const Table ik = read_sto((dir / "arm26_InverseKinematics.mot").string());
  Eigen::MatrixXd q(ik.rows(), model.nq());
  for (int k = 0; k < model.nq(); ++k) {
    const int c = ik.column(model.coordinates[k].name);
    ASSERT_GE(c, 0);
    q.col(k) = ik.data.col(c) * (ik.in_degrees && model.coordinates[k].motion == MotionType::Rotational ? M_PI / 180 : 1);
  }
  std::ofstream(out / "tasks.xml") << derived_cmc_task_set(model, q, 10);
  std::ofstream(out / "reserves.xml") << reserve_force_set_xml(model, automatic_reserves(model, q, Table()));
  // the setup as it is (hand-made tasks and reserves), and with the automatic ones
  auto run_setup = [&](bool automatic, const fs::path& where) {
    pugi::xml_document doc;
    EXPECT_TRUE(doc.load_file((dir / "arm26_Setup_CMC.xml").c_str()));
    pugi::xml_node tool = doc.child("OpenSimDocument").child("CMCTool");
    auto set = [&](const char* tag, const std::string& v) { tool.child(tag).text().set(v.c_str()); };
    set("model_file", (dir / "arm26.osim").string());
    set("desired_kinematics_file", (dir / "arm26_InverseKinematics.mot").string());
    set("task_set_file", automatic ? (out / "tasks.xml").string() : (dir / "arm26_ComputedMuscleControl_Tasks.xml").string());
    set("force_set_files", automatic ? (out / "reserves.xml").string() : (dir / "arm26_Reserve_Actuators.xml").string());
    set("results_directory", where.string());
    fs::create_directories(where);
    doc.save_file((where / "setup.xml").c_str());
    CmcRunSummary summary;
    // at the exact optimum: the standard carries its Ipopt's stopping points, which follow the
    // problem's scaling (the reserves' optimal forces among it), and so compare the hand-made
    // setup's Ipopt path, not the settings (by default, OpenSim's Ipopt, the hand-made setup is
    // within 0.0059 of the standard and the automatic one 0.0112)
    RunToolOptions exact;
    exact.exact_optimum = true;
    run_cmc_tool(SetupFile((where / "setup.xml").string()), exact, nullptr, &summary);
    EXPECT_EQ(summary.status, CmcResult::Status::Success) << summary.message;
    return read_sto(summary.states_file);
  };
  const Table result = run_setup(true, out / "automatic"), hand = run_setup(false, out / "hand");
  const Table standard = test::relabel_standard(read_sto((dir / "std_arm26_states.sto").string()), result);
  auto worst = [](const std::vector<test::ColumnRms>& cols, std::string& label) {
    double w = 0;
    for (const auto& r : cols)
      if (r.rms > w) {
        w = r.rms;
        label = r.label;
      }
    return w;
  };
  std::string l1, l2, l3;
  const auto vs_std = test::compare_columns(result, standard), hand_std = test::compare_columns(hand, standard),
             vs_hand = test::compare_columns(result, hand);
  const double w1 = worst(vs_std, l1), w2 = worst(hand_std, l2), w3 = worst(vs_hand, l3);
  std::cout << "arm26 CMC, derived tasks and automatic reserves: worst state RMS vs OpenSim's standard " << w1 << " (" << l1
            << "); the hand-made setup " << w2 << " (" << l2 << "); automatic vs hand-made " << w3 << " (" << l3 << ")\n";
  EXPECT_GE(vs_std.size(), 16u);
  // OpenSim's testCMCArm26 tolerance is 0.01; at the exact optimum the hand-made run misses it on
  // BICshort's activation (0.0114: the standard's stopping point, CmcReference). The automatic
  // settings must do no worse than the hand-made ones.
  EXPECT_LT(w1, 1.02 * w2);
  // automatic against hand-made: measured 0.0046 (BIClong's activation)
  EXPECT_LT(w3, 0.015);
}

}  // namespace
}  // namespace cohort
