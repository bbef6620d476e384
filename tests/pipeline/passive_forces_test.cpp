// Passive force elements (issue 4): SpringGeneralizedForce and PointToPointSpring as OpenSim
// applies them, checked against their potential energies by central differences, and acting in
// inverse dynamics and static optimization.
#include <gtest/gtest.h>

#include <cmath>

#include "model/kinematics.hpp"
#include "model/osim_reader.hpp"
#include "model/passive_forces.hpp"
#include "model/workspace.hpp"
#include "pipeline/stages.hpp"
#include "pipeline/sto.hpp"
#include "solvers/static_optimization.hpp"
#include "tests/test_support.hpp"

namespace cohort {
namespace {

Force spring_between(const Model& m, const std::string& b1, const std::string& p1, const std::string& b2,
                     const std::string& p2, double k, double d0) {
  Force f;
  f.name = "p2p";
  f.type = "PointToPointSpring";
  f.category = Force::Category::Passive;
  f.body = m.body_index(b1);
  f.body2 = m.body_index(b2);
  f.properties = {{"point1", p1}, {"point2", p2}, {"stiffness", std::to_string(k)}, {"rest_length", std::to_string(d0)}};
  return f;
}

Force coordinate_spring(const Model& m, const std::string& c, double k, double q0, double viscosity) {
  Force f;
  f.name = "sgf";
  f.type = "SpringGeneralizedForce";
  f.category = Force::Category::Passive;
  f.coordinate = m.coordinate_index(c);
  f.properties = {{"stiffness", std::to_string(k)}, {"rest_length", std::to_string(q0)}, {"viscosity", std::to_string(viscosity)}};
  return f;
}

TEST(PassiveForces, SpringsAreTheGradientsOfTheirEnergies) {
  REQUIRE_REFERENCE();
  const Model model = read_osim((test::reference_dir() / "arm26_core_tests/so/arm26.osim").string());
  ASSERT_GE(model.body_index("r_ulna_radius_hand"), 0);
  // from ground to the forearm: across both joints
  const Force p2p = spring_between(model, "ground", "0.02 -0.05 0.1", "r_ulna_radius_hand", "0.01 -0.2 0.03", 350, 0.1);
  const Force sgf = coordinate_spring(model, "r_elbow_flex", 12, 0.4, 0.7);
  Eigen::VectorXd q = model.default_q(), qd = Eigen::VectorXd::Zero(model.nq());
  q[model.coordinate_index("r_shoulder_elev")] = 0.3;
  q[model.coordinate_index("r_elbow_flex")] = 1.1;
  qd[model.coordinate_index("r_elbow_flex")] = -0.5;
  Workspace ws(model);
  forward_kinematics(model, ws, q, qd);
  Eigen::VectorXd tau = Eigen::VectorXd::Zero(model.nq());
  const double tension = add_passive_generalized_force(model, ws, p2p, q, qd, tau);
  EXPECT_GT(tension, 0);  // stretched
  const double h = 1e-6;
  for (int k = 0; k < model.nq(); ++k) {
    Eigen::VectorXd qp = q, qm = q;
    qp[k] += h;
    qm[k] -= h;
    forward_kinematics(model, ws, qp);
    const double vp = spring_potential_energy(model, ws, p2p, qp);
    forward_kinematics(model, ws, qm);
    const double vm = spring_potential_energy(model, ws, p2p, qm);
    EXPECT_NEAR(tau[k], -(vp - vm) / (2 * h), 1e-6 * std::max(1.0, std::abs(tau[k]))) << model.coordinates[k].name;
  }
  EXPECT_GT(tau.cwiseAbs().maxCoeff(), 1e-3);
  // the coordinate spring: -k (q - q0) - c q̇
  forward_kinematics(model, ws, q, qd);
  Eigen::VectorXd t2 = Eigen::VectorXd::Zero(model.nq());
  const double v = add_passive_generalized_force(model, ws, sgf, q, qd, t2);
  EXPECT_DOUBLE_EQ(v, -12 * (1.1 - 0.4) - 0.7 * -0.5);
  EXPECT_DOUBLE_EQ(t2[sgf.coordinate], v);
  EXPECT_EQ(t2.cwiseAbs().sum(), std::abs(v));
}

TEST(PassiveForces, InverseDynamicsIsWhatTheMotionNeedsBeyondTheSprings) {
  REQUIRE_REFERENCE();
  const auto dir = test::reference_dir() / "arm26_core_tests/so";  // (id/ holds the 1.x copy)
  const Model plain = read_osim((dir / "arm26.osim").string());
  Model sprung = plain;
  sprung.forces.push_back(spring_between(plain, "ground", "0.02 -0.05 0.1", "r_ulna_radius_hand", "0.01 -0.2 0.03", 350, 0.1));
  sprung.forces.push_back(coordinate_spring(plain, "r_elbow_flex", 12, 0.4, 0));
  sprung.finalize();
  const Table motion = read_sto((dir / "arm26_InverseKinematics.mot").string());
  auto id = [&](const Model& m, std::vector<std::string> exclude) {
    IdStageInput in;
    in.model = &m;
    in.coordinates = &motion;
    in.lowpass_cutoff_hz = 6;
    in.forces_to_exclude = exclude;
    return run_id_stage(in, [](const std::string&) {});
  };
  const IdStageOutput a = id(plain, {"Muscles"}), b = id(sprung, {"Muscles"}), c = id(sprung, {"Muscles", "p2p", "sgf"});
  ASSERT_EQ(a.result.tau.rows(), b.result.tau.rows());
  EXPECT_LT((c.result.tau - a.result.tau).cwiseAbs().maxCoeff(), 1e-12);  // excluded: as without
  Workspace ws(sprung);
  double worst = 0, largest = 0;
  for (Eigen::Index f = 0; f < a.result.tau.rows(); ++f) {
    const Eigen::VectorXd q = a.q.row(f).transpose(), zero = Eigen::VectorXd::Zero(sprung.nq());
    forward_kinematics(sprung, ws, q, zero);
    Eigen::VectorXd tp = Eigen::VectorXd::Zero(sprung.nq());
    for (std::size_t i = plain.forces.size(); i < sprung.forces.size(); ++i)
      add_passive_generalized_force(sprung, ws, sprung.forces[i], q, zero, tp);
    const Eigen::VectorXd diff = (a.result.tau.row(f) - b.result.tau.row(f)).transpose();
    worst = std::max(worst, (diff - tp).cwiseAbs().maxCoeff());
    largest = std::max(largest, tp.cwiseAbs().maxCoeff());
  }
  EXPECT_GT(largest, 1);
  EXPECT_LT(worst, 1e-9);
}

TEST(PassiveForces, StaticOptimizationTakesThemAsItTakesCoordinateLimitForces) {
  REQUIRE_REFERENCE();
  Model model = read_osim((test::reference_dir() / "arm26_core_tests/so/arm26.osim").string());
  const Model plain = model;
  model.forces.push_back(coordinate_spring(plain, "r_elbow_flex", 12, 0.4, 0.7));
  model.forces.push_back(spring_between(plain, "ground", "0.02 -0.05 0.1", "r_ulna_radius_hand", "0.01 -0.2 0.03", 350, 0.1));
  model.finalize();
  const StaticOptimizationModel so = make_static_optimization_model(model, true), so0 = make_static_optimization_model(plain, true);
  ASSERT_EQ(so.passive.size(), 2u);
  Eigen::VectorXd q = model.default_q(), qd = Eigen::VectorXd::Zero(model.nq()), qdd = qd;
  q[model.coordinate_index("r_elbow_flex")] = 1.1;
  qd[model.coordinate_index("r_elbow_flex")] = -0.5;
  Workspace ws(model), ws0(plain);
  StaticOptimizationFrame frame, frame0;
  build_static_optimization_frame(so, ws, q, qd, qdd, nullptr, frame);
  build_static_optimization_frame(so0, ws0, q, qd, qdd, nullptr, frame0);
  // b is inverse dynamics less the springs' generalized forces
  forward_kinematics(model, ws, q, qd);
  Eigen::VectorXd tp = Eigen::VectorXd::Zero(model.nq());
  for (int i : so.passive) add_passive_generalized_force(model, ws, model.forces[i], q, qd, tp);
  for (std::size_t r = 0; r < so.free_coordinates.size(); ++r)
    EXPECT_NEAR(frame.problem.b[r], frame0.problem.b[r] - tp[so.free_coordinates[r]], 1e-9);
  EXPECT_DOUBLE_EQ(frame.passive_force[0], -12 * (1.1 - 0.4) - 0.7 * -0.5);
}

}  // namespace
}  // namespace cohort
