// Computed muscle control pieces: activation dynamics and its inversion against the closed-form
// solution of the first-order ODE, the elastic-tendon Thelen muscle (tendon curve identities,
// finite differences, equilibrium), which speed the predictor's force at the window's end takes,
// the root solver (and its slack-muscle target) and the CVODE integrator on analytic problems.
#include <gtest/gtest.h>

#include <cmath>

#include "model/muscle.hpp"
#include "solvers/computed_muscle_control.hpp"

namespace cohort {
namespace {

MuscleModel thelen_muscle() {
  Force f;
  f.type = "Thelen2003Muscle";
  f.name = "test";
  f.max_isometric_force = 800;
  f.optimal_fiber_length = 0.12;
  f.tendon_slack_length = 0.15;
  f.pennation_angle_at_optimal = 0.15;
  f.max_contraction_velocity = 10;
  return muscle_model(f);
}

// time for da/dt = (u − a) / (τ_act (0.5 + 1.5 a)) (u > a throughout) to take a from a0 to a1:
// t = τ_act [−1.5 (a1 − a0) − (0.5 + 1.5 u) ln((u − a1)/(u − a0))]
double activation_time(double tau, double u, double a0, double a1) {
  return tau * (-1.5 * (a1 - a0) - (0.5 + 1.5 * u) * std::log((u - a1) / (u - a0)));
}

TEST(CmcActivation, PredictorMatchesClosedForm) {
  const MuscleModel m = thelen_muscle();
  const double lmt = 0.27;
  MuscleWindow w{0.0, 0.01, lmt, 0.0, lmt, 0.0};
  for (double u : {0.2, 0.5, 1.0}) {
    double y[2] = {0.05, thelen_equilibrium_fiber_length(m, lmt, 0.05)};
    predict_muscle_force(m, w, u, y, 1e-9, 1e-3);
    EXPECT_NEAR(activation_time(m.activation_time_constant, u, 0.05, y[0]), 0.01, 1e-7) << "u = " << u;
  }
}

TEST(CmcActivation, InversionReachesTargetActivation) {
  // the excitation held over the window that brings activation from 0.05 to 0.3 at its end
  const MuscleModel m = thelen_muscle();
  const double lmt = 0.27, a0 = 0.05, target = 0.3, T = 0.01;
  MuscleWindow w{0.0, T, lmt, 0.0, lmt, 0.0};
  const double l0 = thelen_equilibrium_fiber_length(m, lmt, a0);
  auto g = [&](double u) {
    double y[2] = {a0, l0};
    predict_muscle_force(m, w, u, y, 1e-10, 1e-3);
    return y[0] - target;
  };
  int evals = 0;
  const double u = brent_root(g, 0.02, 1.0, 1e-10, &evals);
  EXPECT_NEAR(activation_time(m.activation_time_constant, u, a0, target), T, 1e-7);
  EXPECT_LT(evals, 30);
  // deactivation: τ_deact / (0.5 + 1.5 a); d/da of t is (0.5 + 1.5 a)^-1 τ ... check by ODE
  // reversibility instead: from the reached activation, the same excitation keeps rising
  double y[2] = {a0, l0};
  predict_muscle_force(m, w, u, y, 1e-10, 1e-3);
  EXPECT_NEAR(y[0], target, 1e-8);
}

TEST(CmcMuscle, TendonCurveIdentities) {
  const MuscleModel m = thelen_muscle();
  // unit force at the strain at maximum isometric force, zero when slack
  EXPECT_NEAR(thelen_tendon_force_multiplier(m, 1 + m.fmax_tendon_strain), 1.0, 1e-12);
  EXPECT_EQ(thelen_tendon_force_multiplier(m, 0.99), 0.0);
  // continuous at the end of the toe region, where it reaches 0.33
  const double e0 = m.fmax_tendon_strain, e3 = std::exp(3.0);
  const double e_toe = 99 * e0 * e3 / (166 * e3 - 67);
  EXPECT_NEAR(thelen_tendon_force_multiplier(m, 1 + e_toe - 1e-12), 0.33, 1e-9);
  EXPECT_NEAR(thelen_tendon_force_multiplier(m, 1 + e_toe + 1e-12), 0.33, 1e-9);
  // slope against central differences
  for (double x : {1.001, 1.01, 1.02, 1.03, 1.05}) {
    const double h = 1e-7;
    const double fd = (thelen_tendon_force_multiplier(m, x + h) - thelen_tendon_force_multiplier(m, x - h)) / (2 * h);
    EXPECT_NEAR(thelen_tendon_force_multiplier_slope(m, x), fd, 1e-5 * std::max(1.0, std::abs(fd))) << x;
  }
}

TEST(CmcMuscle, EquilibriumBalancesFiberAndTendon) {
  const MuscleModel m = thelen_muscle();
  for (double lmt : {0.24, 0.27, 0.29}) {
    for (double a : {0.02, 0.3, 1.0}) {
      double res = 1;
      const double l = thelen_equilibrium_fiber_length(m, lmt, a, &res);
      const ElasticTendonFiber f = thelen_elastic_tendon_fiber(m, lmt, a, l);
      // the fiber force along the tendon equals the tendon force, computed independently here
      const double c = std::cos(f.pennation);
      const double fiber = (a * f.active_force_length + f.passive_force_length) * c * m.max_isometric_force;
      EXPECT_NEAR(fiber, f.tendon_force, 1e-8 * m.max_isometric_force) << lmt << " " << a;
      // and at equilibrium the fiber is isometric (f_V = 1 means a zero velocity)
      EXPECT_NEAR(f.fiber_velocity, 0.0, 1e-6) << lmt << " " << a;
      EXPECT_NEAR(f.force_velocity, 1.0, 1e-6);
      // a longer musculotendon stretches the tendon: the fiber lengthens
      EXPECT_GT(thelen_elastic_tendon_fiber(m, lmt + 1e-3, a, l).fiber_velocity, 0.0);
      EXPECT_LT(thelen_elastic_tendon_fiber(m, lmt - 1e-3, a, l).fiber_velocity, 0.0);
    }
  }
}

TEST(CmcMuscle, FiberVelocityInvertsForceVelocity) {
  const MuscleModel m = thelen_muscle();
  for (double a : {0.05, 0.5, 1.0})
    for (double fv : {0.2, 0.7, 1.0, 1.2, 1.35}) {
      const double fal = 0.9;
      const double v = thelen_norm_fiber_velocity(m, a, fal, a * fal * fv);
      EXPECT_NEAR(thelen_fv_inverse(m, a, fal, v), fv, 1e-5) << a << " " << fv;
    }
}

// CMC's predictor follows the lengths L(q_exp(t') + δq), whose rate is ∂L/∂q · q̇_exp, while its
// state's speeds carry the correction δq̇: the force at t1 takes MuscleWindow::force_speed,
// which only a rigid tendon's force-velocity reads.
// a Millard muscle of 1000 N, 0.1 m optimal fiber, 0.2 m tendon slack length
Force millard_test_force(double pennation) {
  Force f;
  f.type = "Millard2012EquilibriumMuscle";
  f.name = "test";
  f.category = Force::Category::Muscle;
  f.max_isometric_force = 1000;
  f.optimal_fiber_length = 0.1;
  f.tendon_slack_length = 0.2;
  f.pennation_angle_at_optimal = pennation;
  f.max_contraction_velocity = 10;
  return f;
}

TEST(CmcPredictor, ForceSpeedEntersOnlyTheRigidTendonForce) {
  const Force f = millard_test_force(0.1);
  MuscleModel rigid = millard_finalized(muscle_model(f));
  rigid.ignore_tendon_compliance = true;
  const double lmt = 0.3, v_path = 0.05, v_state = -0.2;
  MuscleWindow w{0.0, 0.01, lmt - 0.01 * v_path, v_path, lmt, v_path};
  double y[2] = {0.3, 0};
  const double f_path = predict_muscle_force(rigid, w, 0.6, y, 1e-9, 1e-3);
  const double a1 = y[0];
  // the force at t1 is the rigid-tendon force at (L(t1), force_speed, a(t1))
  w.force_speed = v_state;
  double z[2] = {0.3, 0};
  const double f_state = predict_muscle_force(rigid, w, 0.6, z, 1e-9, 1e-3);
  EXPECT_EQ(z[0], a1);  // activation does not depend on the lengths
  EXPECT_NEAR(f_state, elastic_tendon_fiber(rigid, lmt, v_state, a1, 0).tendon_force, 1e-9);
  EXPECT_NEAR(f_path, elastic_tendon_fiber(rigid, lmt, v_path, a1, 0).tendon_force, 1e-9);
  // shortening lowers the force-velocity multiplier, lengthening raises it
  EXPECT_LT(f_state, f_path - 1.0);
  // an elastic tendon's force is the tendon curve's at the lengths: force_speed does not enter
  const MuscleModel elastic = millard_finalized(muscle_model(f));
  const double l0 = equilibrium_fiber_length(elastic, lmt - 0.01 * v_path, 0.3);
  MuscleWindow we{0.0, 0.01, lmt - 0.01 * v_path, v_path, lmt, v_path};
  double e1[2] = {0.3, l0}, e2[2] = {0.3, l0};
  const double fe1 = predict_muscle_force(elastic, we, 0.6, e1, 1e-9, 1e-3);
  we.force_speed = v_state;
  const double fe2 = predict_muscle_force(elastic, we, 0.6, e2, 1e-9, 1e-3);
  EXPECT_EQ(fe1, fe2);
  EXPECT_GT(fe1, 0);
}

// A fiber started far from its equilibrium (CMC's muscles equilibrated at the default pose, then
// held at the pose of t0: arm26's TRIlat starts with its tendon stretched 60 %): the first
// steps' stages send the fiber beyond any length the curves cover; the predictor retries them
// shorter and the fiber settles onto the static equilibrium.
TEST(CmcPredictor, FiberFarFromEquilibriumSettles) {
  const MuscleModel m = thelen_muscle();
  const double lmt = 0.3, l0 = 0.06;  // tendon 0.3 − 0.06 cos α ≈ 0.24 m against its 0.15
  const MuscleWindow w{0.0, 0.2, lmt, 0.0, lmt, 0.0};
  double y[2] = {0.05, l0};
  const double f = predict_muscle_force(m, w, 0.01, y, 5e-6, 1e-3);
  ASSERT_TRUE(std::isfinite(f) && std::isfinite(y[0]) && std::isfinite(y[1]));
  EXPECT_GT(y[1], l0);
  EXPECT_NEAR(y[1], thelen_equilibrium_fiber_length(m, lmt, y[0]), 1e-4);
}

TEST(CmcRoot, BrentFindsRootWithinTolerance) {
  int evals = 0;
  const double r = brent_root([](double x) { return std::exp(x) - 2.0; }, 0.0, 3.0, 1e-3, &evals);
  EXPECT_NEAR(r, std::log(2.0), 1e-3);
  EXPECT_LT(evals, 15);
}

// Step 5 for a muscle whose tendon is slack at the window's end under its least control: the
// predicted force is exactly 0 for every control too weak to take up the slack within the
// window, so a target of 0 (the optimum on its bound) has every such control as a root, and
// Brent's method would return the least control; the control CMC takes is the one that just
// takes up the slack (the smallest whose force reaches kSlackTendonTargetForce), found here
// independently by bisection on the predictor.
TEST(CmcRoot, SlackMuscleTakesTheControlThatTakesUpItsSlack) {
  const Force f = millard_test_force(0.0);
  const MuscleModel m = millard_finalized(muscle_model(f));
  // held at a length where a 0.095 m fiber leaves the tendon 4 mm slack
  const double lmt = 0.2 + 0.091;
  const MuscleWindow w{0.0, 0.01, lmt, 0.0, lmt, 0.0};
  auto force = [&](double x) {
    double y[2] = {0.02, 0.095};
    return predict_muscle_force(m, w, x, y, 1e-9, 1e-4);
  };
  const double xmin = 0.02, xmax = 1.0, f_min = force(xmin);
  ASSERT_EQ(f_min, 0.0);       // still slack at the window's end
  ASSERT_GT(force(xmax), 1.0);  // taut under full excitation
  double lo = xmin, hi = xmax;  // force(lo) below the target, force(hi) at or above
  for (int k = 0; k < 40; ++k) {
    const double mid = 0.5 * (lo + hi);
    (force(mid) < kSlackTendonTargetForce ? lo : hi) = mid;
  }
  const double x = muscle_control_for_force(force, 0.0, f_min, xmin, xmax, 4e-3);
  EXPECT_NEAR(x, hi, 4e-3);
  EXPECT_GT(hi, xmin + 0.05);  // well away from the least control
  // a taut muscle's target is its optimal force, as for any actuator
  const double target = 0.5 * force(xmax);
  const double xt = muscle_control_for_force(force, target, f_min, xmin, xmax, 1e-6);
  EXPECT_NEAR(force(xt), target, 1e-3 * target);
  const MuscleWindow taut{0.0, 0.01, lmt + 0.01, 0.0, lmt + 0.01, 0.0};
  auto force_taut = [&](double x) {
    double y[2] = {0.02, 0.095};
    return predict_muscle_force(m, taut, x, y, 1e-9, 1e-4);
  };
  const double ft_min = force_taut(xmin);
  ASSERT_GT(ft_min, 0.0);
  EXPECT_EQ(muscle_control_for_force(force_taut, ft_min, ft_min, xmin, xmax, 4e-3), xmin);
}

TEST(CmcIntegrator, HarmonicOscillatorAndStiffDecay) {
  // y0'' = −ω² y0 ; y2' = −1e4 (y2 − cos t): exact y0 = cos ωt; y2 follows cos t closely
  const double w = 2 * M_PI;
  CvodeIntegrator::Options o;
  o.relative_tolerance = 1e-9;
  o.absolute_tolerance = 1e-11;
  CvodeIntegrator integ(
      3,
      [&](double t, const Eigen::VectorXd& y, Eigen::VectorXd& yd) {
        yd.resize(3);
        yd[0] = y[1];
        yd[1] = -w * w * y[0];
        yd[2] = -1e4 * (y[2] - std::cos(t));
      },
      o);
  Eigen::VectorXd y0(3);
  y0 << 1, 0, 1;
  integ.reset(0, y0);
  int steps = 0;
  std::string msg;
  ASSERT_TRUE(integ.advance(0.5, [&](double, const Eigen::VectorXd&) { ++steps; }, &msg)) << msg;
  ASSERT_TRUE(integ.advance(1.0, nullptr, &msg)) << msg;
  EXPECT_DOUBLE_EQ(integ.time(), 1.0);
  EXPECT_NEAR(integ.state()[0], std::cos(w * 1.0), 1e-6);
  EXPECT_NEAR(integ.state()[1], -w * std::sin(w * 1.0), 1e-5);
  // y2 = cos t + sin t / 1e4 + O(1e-8) after the transient
  EXPECT_NEAR(integ.state()[2], std::cos(1.0) + std::sin(1.0) / 1e4, 1e-7);
  EXPECT_GT(steps, 0);
  // reset restarts cleanly
  integ.reset(0, y0);
  ASSERT_TRUE(integ.advance(0.25, nullptr, &msg));
  EXPECT_NEAR(integ.state()[0], std::cos(w * 0.25), 1e-6);
}

TEST(CmcOptionsTest, Validate) {
  CmcOptions o;
  EXPECT_EQ(o.validate(), "");
  o.time_window = 0;
  EXPECT_NE(o.validate(), "");
}

}  // namespace
}  // namespace cohort
