// Forward dynamics with CVODE: energy conservation without muscles, the activation dynamics
// against their closed-form solution, and the state derivative against inverse dynamics.
#include "solvers/forward_dynamics.hpp"

#include <gtest/gtest.h>

#include <cmath>

#include "model/dynamics.hpp"
#include "model/error.hpp"
#include "model/geometry_path.hpp"
#include "model/osim_reader.hpp"
#include "tests/test_support.hpp"

using namespace cohort;

namespace {

Model upper_limb() { return read_osim(std::string(COHORT_SOURCE_DIR) + "/datasets/models/upper_limb.osim"); }

}  // namespace

TEST(ForwardDynamics, WithoutMusclesTheArmKeepsItsEnergy) {
  Model m = upper_limb();
  for (Force& f : m.forces) f.enabled = false;
  const ForwardDynamicsModel fd = make_forward_dynamics_model(m);
  ASSERT_EQ(fd.muscle_count(), 0);
  Eigen::VectorXd q = m.default_q(), qd = Eigen::VectorXd::Zero(m.nq());
  q << 0.6, 0.3, -0.2, 1.0;
  qd << 1.5, -0.5, 0.8, -2.0;
  Workspace ws(m);
  auto energy = [&](const Eigen::VectorXd& y) {
    forward_kinematics(m, ws, y.head(m.nq()), y.segment(m.nq(), m.nq()));
    return kinetic_energy(m, ws) + potential_energy(m, ws);
  };
  IntegratorOptions o;
  o.relative_tolerance = 1e-10;
  o.absolute_tolerance = 1e-12;
  ForwardIntegrator integ(fd, o);
  const Eigen::VectorXd y0 = forward_dynamics_state(fd, q, qd, 0);
  integ.reset(0, y0);
  const double E0 = energy(y0);
  const ControlFunction none = [](double, Eigen::VectorXd&) {};
  double worst = 0, moved = 0;
  for (int k = 1; k <= 20; ++k) {
    const auto r = integ.advance(0.05 * k, none);
    ASSERT_TRUE(r.ok) << r.message;
    worst = std::max(worst, std::abs(energy(integ.state()) - E0));
    moved = std::max(moved, (integ.state().head(m.nq()) - q).norm());
  }
  EXPECT_GT(moved, 0.5);                         // it really swung
  EXPECT_LT(worst, 1e-6 * std::max(1.0, std::abs(E0)));
}

TEST(ForwardDynamics, ActivationFollowsTheClosedFormSolution) {
  // u = 1 from a0: da/dt = (1 − a)/(τ_act (0.5 + 1.5 a)), so
  // t(a) = τ_act [−1.5 (a − a0) − 2 ln((1 − a)/(1 − a0))]
  const Model m = upper_limb();
  const ForwardDynamicsModel fd = make_forward_dynamics_model(m);
  ASSERT_GT(fd.muscle_count(), 9);
  const MuscleModel& mm = fd.muscle_models[0];
  IntegratorOptions o;
  o.relative_tolerance = 1e-10;
  o.absolute_tolerance = 1e-12;
  ForwardIntegrator integ(fd, o);
  const double a0 = 0.05;
  integ.reset(0, forward_dynamics_state(fd, m.default_q(), Eigen::VectorXd::Zero(m.nq()), a0));
  const ControlFunction full = [&](double, Eigen::VectorXd& u) { u.setConstant(1.0); };
  const double t_end = 0.02;
  ASSERT_TRUE(integ.advance(t_end, full).ok);
  const double a = integ.state()[2 * m.nq()];
  const double t_of_a = mm.activation_time_constant * (-1.5 * (a - a0) - 2 * std::log((1 - a) / (1 - a0)));
  EXPECT_NEAR(t_of_a, t_end, 1e-7);
  // and deactivation (u = 0 from 1): da/dt = −a (0.5 + 1.5 a)/τ_deact, so
  // t(a) = 2 τ_deact ln(a0 (0.5 + 1.5 a) / (a (0.5 + 1.5 a0)))
  integ.reset(0, forward_dynamics_state(fd, m.default_q(), Eigen::VectorXd::Zero(m.nq()), 1.0));
  const ControlFunction off = [&](double, Eigen::VectorXd& u) { u.setZero(); };
  ASSERT_TRUE(integ.advance(0.03, off).ok);
  const double b = integ.state()[2 * m.nq()];
  EXPECT_NEAR(2 * mm.deactivation_time_constant * std::log((0.5 + 1.5 * b) / (b * 2.0)), 0.03, 1e-7);
}

TEST(ForwardDynamics, AccelerationsSatisfyInverseDynamics) {
  // RNEA at the computed q̈ equals the muscles' generalized forces -Σ J F (path_tension_jacobian)
  const Model m = upper_limb();
  const ForwardDynamicsModel fd = make_forward_dynamics_model(m);
  Workspace ws(m);
  Eigen::VectorXd q(4), qd(4);
  q << 0.8, 0.4, 0.1, 1.2;
  qd << 0.5, -0.3, 0.2, 1.0;
  Eigen::VectorXd y = forward_dynamics_state(fd, q, qd, 0.2), u = Eigen::VectorXd::Constant(fd.control_size(), 0.5);
  for (int k = 0; k < fd.muscle_count(); ++k) y[8 + k] = 0.05 + 0.04 * k;
  Eigen::VectorXd ydot;
  MuscleOutputs out;
  forward_dynamics_derivative(fd, ws, y, u, nullptr, ydot, &out);
  Eigen::VectorXd tau = Eigen::VectorXd::Zero(4), r(4);
  forward_kinematics(m, ws, q);
  compute_ground_subspaces(m, ws, q);
  for (int k = 0; k < fd.muscle_count(); ++k) {
    PathState path;
    compute_path(m, ws, q, m.forces[fd.muscles[k]].path, path);
    path_tension_jacobian(m, ws, q, m.forces[fd.muscles[k]].path, path, r);  // as OpenSim applies tension
    tau -= r * out.tendon_force[k];
    EXPECT_GT(out.tendon_force[k], 0);
  }
  const Eigen::VectorXd id = rnea(m, ws, q, qd, ydot.segment(4, 4));
  EXPECT_LT((id - tau).cwiseAbs().maxCoeff(), 1e-9);
  EXPECT_EQ(ydot.head(4), qd);
  EXPECT_NEAR(ydot[8], activation_rate(fd.muscle_models[0], 0.5, y[8]), 1e-15);
}

TEST(ForwardDynamics, BadOptionsAndStatesAreClearErrors) {
  const Model m = upper_limb();
  const ForwardDynamicsModel fd = make_forward_dynamics_model(m);
  IntegratorOptions o;
  o.relative_tolerance = 0;
  EXPECT_THROW(ForwardIntegrator(fd, o), InputError);
  ForwardIntegrator integ(fd);
  EXPECT_THROW(integ.reset(0, Eigen::VectorXd::Zero(3)), InputError);
}
