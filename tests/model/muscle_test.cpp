// Muscle curves and forces (OpenSim 4.x definitions): curve identities at their defining
// points, continuity of OpenSim's quintic Bezier curves, the Thelen force-velocity inversion,
// CoordinateLimitForce's limits; Millard2012EquilibriumMuscle with an elastic tendon: its
// passive and tendon curves at their defining points, curve slopes against finite differences,
// the damped and undamped fiber velocity against the equilibrium equation by hand, the static
// equilibrium, the rigid tendon, and the fiber-length ODE settling onto the static equilibrium.
#include <gtest/gtest.h>

#include <cmath>

#include "model/muscle.hpp"

namespace cohort {
namespace {

Force muscle(const std::string& type) {
  Force f;
  f.type = type;
  f.category = Force::Category::Muscle;
  f.max_isometric_force = 1000;
  f.optimal_fiber_length = 0.1;
  f.tendon_slack_length = 0.2;
  f.pennation_angle_at_optimal = 0;
  f.max_contraction_velocity = 10;
  return f;
}

TEST(Muscle, MillardCurvesPassThroughTheirDefiningPoints) {
  const MuscleModel m = muscle_model(muscle("Millard2012EquilibriumMuscle"));
  // ActiveForceLengthCurve: 1 at the optimal length, minimum_value 0.1 at and below
  // min_norm_active_fiber_length 0.4441 and at and above max 1.8123
  EXPECT_NEAR(m.active_force_length.value(1.0), 1.0, 1e-12);
  EXPECT_NEAR(m.active_force_length.value(0.4441), 0.1, 1e-12);
  EXPECT_NEAR(m.active_force_length.value(0.3), 0.1, 1e-12);
  EXPECT_NEAR(m.active_force_length.value(1.8123), 0.1, 1e-12);
  // ForceVelocityCurve: 0 at -1, 1 at 0, 1.4 at +1, linear beyond with the end slopes (0)
  EXPECT_NEAR(m.force_velocity.value(-1), 0, 1e-12);
  EXPECT_NEAR(m.force_velocity.value(0), 1, 1e-12);
  EXPECT_NEAR(m.force_velocity.value(1), 1.4, 1e-12);
  EXPECT_NEAR(m.force_velocity.value(2), 1.4, 1e-12);
  // continuous and monotonic force-velocity across the segment joints
  double prev = m.force_velocity.value(-1);
  for (double v = -0.999; v <= 1.0; v += 0.001) {
    const double y = m.force_velocity.value(v);
    EXPECT_GE(y, prev - 1e-12) << v;
    EXPECT_LT(std::abs(y - prev), 0.01) << v;
    prev = y;
  }
}

TEST(Muscle, ThelenForceVelocityInversion) {
  const MuscleModel m = muscle_model(muscle("Thelen2003Muscle"));
  EXPECT_NEAR(thelen_fv_inverse(m, 1, 1, 0), 1, 1e-9);
  // shortening lowers, lengthening raises the multiplier, below Flen = 1.4
  EXPECT_LT(thelen_fv_inverse(m, 1, 1, -0.3), 1);
  EXPECT_GT(thelen_fv_inverse(m, 1, 1, 0.3), 1);
  EXPECT_LT(thelen_fv_inverse(m, 1, 1, 0.3), 1.4);
}

TEST(Muscle, RigidTendonAtOptimalLengthGivesMaxIsometricForce) {
  for (const char* t : {"Thelen2003Muscle", "Millard2012EquilibriumMuscle", "DeGrooteFregly2016Muscle"}) {
    const MuscleModel m = muscle_model(muscle(t));
    const RigidTendonFiber r = rigid_tendon_fiber(m, 0.3, 0.0, 1.0);
    EXPECT_NEAR(r.fiber_length, 0.1, 1e-12) << t;
    EXPECT_NEAR(r.active_force, 1000, t == std::string("DeGrooteFregly2016Muscle") ? 2.0 : 1e-6) << t;
  }
  // pennated: the force along the tendon carries cos(phi) (Thelen)
  Force f = muscle("Thelen2003Muscle");
  f.pennation_angle_at_optimal = 0.3;
  const MuscleModel m = muscle_model(f);
  const double along = 0.1 * std::cos(0.3);
  const RigidTendonFiber r = rigid_tendon_fiber(m, 0.2 + along, 0.0, 1.0);
  EXPECT_NEAR(r.fiber_length, 0.1, 1e-12);
  EXPECT_NEAR(r.active_force, 1000 * std::cos(0.3), 1e-6);
}

TEST(Muscle, CoordinateLimitForce) {
  Model model;
  Coordinate c;
  c.name = "q";
  c.motion = MotionType::Rotational;
  model.coordinates.push_back(c);
  Force f;
  f.type = "CoordinateLimitForce";
  f.coordinate = 0;
  f.properties = {{"upper_stiffness", "30"}, {"upper_limit", "5"}, {"lower_stiffness", "1"},
                  {"lower_limit", "-90"}, {"damping", "0.01"}, {"transition", "2"}};
  const double deg = M_PI / 180;
  EXPECT_EQ(coordinate_limit_force(model, f, 0.0, 1.0), 0.0);
  // beyond the transition: full stiffness 30 N·m/deg, and damping 0.01 N·m/(deg/s)
  const double q = 10 * deg;
  EXPECT_NEAR(coordinate_limit_force(model, f, q, 0.0), -30 / deg * (q - 5 * deg), 1e-9);
  EXPECT_NEAR(coordinate_limit_force(model, f, q, 1.0) - coordinate_limit_force(model, f, q, 0.0), -0.01 / deg, 1e-9);
  EXPECT_GT(coordinate_limit_force(model, f, -95 * deg, 0.0), 0.0);
}

// ---- Millard2012EquilibriumMuscle with an elastic tendon -------------------------------------

TEST(Muscle, MillardPassiveAndTendonCurvesPassThroughTheirDefiningPoints) {
  const MuscleModel m = muscle_model(muscle("Millard2012EquilibriumMuscle"));
  double d = 0;
  // TendonForceLengthCurve defaults: strain 0.049 at one normalized force, stiffness 1.375/0.049
  // there and beyond (linear), 0 at and below the slack length, 2/3 at the toe's end
  EXPECT_NEAR(m.tendon_force_length.value_slope(1.0, &d), 0, 1e-14);
  EXPECT_NEAR(d, 0, 1e-12);
  EXPECT_EQ(m.tendon_force_length.value_slope(0.97, &d), 0);
  EXPECT_NEAR(m.tendon_force_length.value_slope(1.049, &d), 1, 1e-12);
  EXPECT_NEAR(d, 1.375 / 0.049, 1e-9);
  const double k = 1.375 / 0.049, x_toe = (2.0 / 3.0 - 1) / k + 1.049;
  EXPECT_NEAR(m.tendon_force_length.value_slope(x_toe, &d), 2.0 / 3.0, 1e-12);
  EXPECT_NEAR(m.tendon_force_length.value_slope(1.06, &d), 1 + k * 0.011, 1e-12);
  // FiberForceLengthCurve defaults: 0 at the optimal length, 1 at 1.7 with slope 2/0.7
  EXPECT_NEAR(m.fiber_force_length.value_slope(1.0, &d), 0, 1e-14);
  EXPECT_EQ(m.fiber_force_length.value_slope(0.8, &d), 0);
  EXPECT_NEAR(m.fiber_force_length.value_slope(1.7, &d), 1, 1e-12);
  EXPECT_NEAR(d, 2 / 0.7, 1e-9);
  // the inverse force-velocity curve undoes the force-velocity curve of its own end slopes
  // (half the near-vmax slopes: 0.125 concentric, 0.075 eccentric), and is linear beyond
  const SmoothSegmentedCurve fv = make_fiber_force_velocity_curve(1.4, 0.125, 0.25, 5, 0.075, 0.15, 0.6, 0.9);
  for (double v = -1.0; v <= 1.0; v += 0.05)
    EXPECT_NEAR(m.force_velocity_inverse.value(fv.value(v)), v, 1e-9) << v;
  EXPECT_NEAR(m.force_velocity_inverse.value_slope(1.5, &d), 1 + 0.1 / 0.075, 1e-12);
  EXPECT_NEAR(d, 1 / 0.075, 1e-12);
}

TEST(Muscle, MillardCurveSlopesMatchFiniteDifferences) {
  const MuscleModel m = muscle_model(muscle("Millard2012EquilibriumMuscle"));
  const std::pair<const SmoothSegmentedCurve*, std::pair<double, double>> curves[] = {
      {&m.active_force_length, {0.3, 1.9}}, {&m.force_velocity, {-1.2, 1.2}},
      {&m.force_velocity_inverse, {-0.1, 1.5}}, {&m.fiber_force_length, {0.9, 1.9}},
      {&m.tendon_force_length, {0.99, 1.08}}};
  for (const auto& [c, range] : curves) {
    const double h = 1e-6;
    for (double x = range.first; x <= range.second; x += (range.second - range.first) / 97) {
      double d = 0, dp = 0, dm = 0;
      const double y = c->value_slope(x, &d);
      EXPECT_NEAR(y, c->value(x), 1e-12) << x;  // both evaluations agree
      const double fd = (c->value_slope(x + h, &dp) - c->value_slope(x - h, &dm)) / (2 * h);
      EXPECT_NEAR(d, fd, 1e-5 * std::max(1.0, std::abs(d))) << x;
    }
  }
}

Force millard_elastic(double pennation, double damping) {
  Force f = muscle("Millard2012EquilibriumMuscle");
  f.pennation_angle_at_optimal = pennation;
  f.properties["fiber_damping"] = std::to_string(damping);
  f.properties["ActiveForceLengthCurve/minimum_value"] = damping > 0 ? "0" : "0.1";
  return f;
}

TEST(Muscle, MillardDampedFiberVelocitySolvesTheEquilibrium) {
  for (double penn : {0.0, 0.25}) {
    const MuscleModel m = millard_finalized(muscle_model(millard_elastic(penn, 0.1)));
    ASSERT_TRUE(m.uses_fiber_damping());
    for (double a : {0.05, 0.3, 1.0})
      for (double l : {0.07, 0.1, 0.12})
        for (double lmt : {0.29, 0.3, 0.31}) {
          const ElasticTendonFiber r = millard_elastic_tendon_fiber(m, lmt, 0.0, a, l);
          if (r.clamped) continue;
          // by hand: the pennation at constant width h = l_opt sin α_opt, the tendon's length,
          // and F_iso (a f_AL f_V(v) + f_PE + β v) cos α = F_iso f_SE
          const double h = 0.1 * std::sin(penn), cosphi = std::cos(std::asin(h / l));
          const double lT = lmt - l * cosphi;
          EXPECT_NEAR(r.tendon_length, lT, 1e-14);
          const double fse = m.tendon_force_length.value(lT / 0.2);
          const double v = r.norm_fiber_velocity;
          const double fiber = a * m.active_force_length.value(l / 0.1) * m.force_velocity.value(v) +
                               m.fiber_force_length.value(l / 0.1) + 0.1 * v;
          EXPECT_NEAR(fiber * cosphi, fse, 1e-9) << penn << " " << a << " " << l << " " << lmt;
          EXPECT_NEAR(r.tendon_force, 1000 * fse, 1e-9);
          EXPECT_NEAR(r.fiber_velocity, v * 0.1 * 10, 1e-12 * std::max(1.0, std::abs(v)));
        }
  }
}

TEST(Muscle, MillardUndampedFiberVelocityInvertsTheForceVelocityCurve) {
  const MuscleModel m = millard_finalized(muscle_model(millard_elastic(0.0, 0.0)));
  ASSERT_FALSE(m.uses_fiber_damping());
  for (double a : {0.2, 1.0})
    for (double lmt : {0.298, 0.3, 0.302}) {
      const ElasticTendonFiber r = millard_elastic_tendon_fiber(m, lmt, 0.0, a, 0.1);
      // f_V = (f_SE / cos α − f_PE) / (a f_AL), v its inverse
      const double fse = m.tendon_force_length.value((lmt - 0.1) / 0.2);
      const double fv = (fse - m.fiber_force_length.value(1.0)) / (a * m.active_force_length.value(1.0));
      EXPECT_NEAR(r.force_velocity, fv, 1e-12);
      EXPECT_NEAR(r.norm_fiber_velocity, m.force_velocity_inverse.value(fv), 1e-12);
    }
  // at the isometric balance the fiber does not move
  const double lT = 0.2 * 1.049;  // f_SE = 1 = a f_AL at a = 1, l = l_opt
  EXPECT_NEAR(millard_elastic_tendon_fiber(m, 0.1 + lT, 0.0, 1.0, 0.1).fiber_velocity, 0, 1e-9);
}

TEST(Muscle, MillardStaticEquilibriumBalancesFiberAndTendon) {
  for (double penn : {0.0, 0.25}) {
    const MuscleModel m = millard_finalized(muscle_model(millard_elastic(penn, 0.1)));
    for (double a : {0.02, 0.3, 1.0})
      for (double lmt : {0.25, 0.3, 0.33}) {
        double residual = 1;
        const double l = millard_equilibrium_fiber_length(m, lmt, a, &residual);
        ASSERT_GE(l, m.muscle_minimum_fiber_length);
        const double h = 0.1 * std::sin(penn), cosphi = std::cos(std::asin(h / l));
        const double fiber = (a * m.active_force_length.value(l / 0.1) + m.fiber_force_length.value(l / 0.1)) * cosphi;
        const double tendon = m.tendon_force_length.value((lmt - l * cosphi) / 0.2);
        if (l > m.muscle_minimum_fiber_length) {
          EXPECT_NEAR(fiber, tendon, 1e-8) << penn << " " << a << " " << lmt;  // 1e-8 F_iso
          // and there the damped fiber is at rest
          // (the residual 1e-8 F_iso over the damping's 0.1 F_iso per unit of v)
          EXPECT_NEAR(millard_elastic_tendon_fiber(m, lmt, 0.0, a, l).fiber_velocity, 0, 1e-6);
        }
      }
  }
  // by hand at a = 1: l = l_opt with the tendon at 1.049 l_Ts gives f_AL = 1 = f_SE
  const MuscleModel m = millard_finalized(muscle_model(millard_elastic(0.0, 0.1)));
  EXPECT_NEAR(millard_equilibrium_fiber_length(m, 0.1 + 0.2 * 1.049, 1.0), 0.1, 1e-9);
}

TEST(Muscle, MillardFiberLengthSettlesOntoTheStaticEquilibrium) {
  // l̇ = v(l) at a fixed musculotendon length: explicit Euler with small steps until rest
  const MuscleModel m = millard_finalized(muscle_model(millard_elastic(0.2, 0.1)));
  const double lmt = 0.31, a = 0.4;
  double l = 0.085;
  for (int i = 0; i < 20000; ++i) l += 1e-4 * millard_elastic_tendon_fiber(m, lmt, 0.0, a, l).fiber_velocity;
  EXPECT_NEAR(l, millard_equilibrium_fiber_length(m, lmt, a), 1e-7);
}

// Why CMC's initial fiber lengths depend on where the muscles were equilibrated (OpenSim's
// CMCTool equilibrates at the model's default pose, then settles at t0): with its tendon
// slack, the static equilibrium puts the fiber at its minimum length (the warning case of
// estimateMuscleFiberState: f_AL = 0 there, nothing balances), while the damped fiber only
// creeps toward it — its velocity solves a f_AL(l̃) f_V(v) + f_PE + β v = 0 and f_AL → 0 at
// the minimum — so a fiber that starts above it is still well above it after CMC's 0.43 s of
// settling, while one that starts at it stays there.
TEST(Muscle, MillardSlackFiberCreepsTowardItsMinimumLength) {
  const MuscleModel m = millard_finalized(muscle_model(millard_elastic(0.0, 0.1)));
  const double lmin = m.muscle_minimum_fiber_length, a = 0.02;
  ASSERT_NEAR(lmin, 0.1 * m.afl_parameters[0], 1e-15);  // l_opt x0 (no pennation)
  const double lmt = 0.2 + 0.04;  // below l_Ts + l_min: the tendon is slack at every fiber length
  ASSERT_LT(lmt - lmin, 0.2);
  double residual = 1;
  EXPECT_EQ(millard_equilibrium_fiber_length(m, lmt, a, &residual), lmin);
  // the slack fiber's velocity by hand (f_SE = 0)
  const ElasticTendonFiber r = millard_elastic_tendon_fiber(m, lmt, 0.0, a, 0.055);
  ASSERT_LT(r.tendon_length, 0.2);
  EXPECT_EQ(r.tendon_force, 0);
  const double v = r.norm_fiber_velocity;
  EXPECT_LT(v, 0);
  EXPECT_NEAR(a * m.active_force_length.value(0.55) * m.force_velocity.value(v) + m.fiber_force_length.value(0.55) + 0.1 * v,
              0, 1e-9);
  // 0.43 s of settling (explicit Euler, 1e-5 s steps) from two starts
  auto settle = [&](double l) {
    for (int i = 0; i < 43000; ++i) l += 1e-5 * millard_elastic_tendon_fiber(m, lmt, 0.0, a, l).fiber_velocity;
    return l;
  };
  for (double l0 : {0.058, lmin + 0.005}) {
    const double l = settle(l0);
    EXPECT_LT(l, l0);
    EXPECT_GT(l, lmin + 2e-3) << l0;  // still well above the minimum
  }
  // while a fiber that starts at its minimum (the static equilibrium) stays there, clamped
  EXPECT_EQ(settle(lmin), lmin);
}

TEST(Muscle, MillardRigidTendonAndClamping) {
  Force f = millard_elastic(0.0, 0.1);
  f.properties["ignore_tendon_compliance"] = "true";
  const MuscleModel m = millard_finalized(muscle_model(f));
  ASSERT_TRUE(m.ignore_tendon_compliance);
  // fiber from the path, velocity from its speed; tendon force = fiber force along the tendon
  const ElasticTendonFiber r = millard_elastic_tendon_fiber(m, 0.31, -0.2, 0.5, 0.0);
  EXPECT_NEAR(r.fiber_length, 0.11, 1e-14);
  EXPECT_NEAR(r.norm_fiber_velocity, -0.2, 1e-14);
  const double fm = 0.5 * m.active_force_length.value(1.1) * m.force_velocity.value(-0.2) +
                    m.fiber_force_length.value(1.1) + 0.1 * -0.2;
  EXPECT_NEAR(r.tendon_force, 1000 * fm, 1e-9);
  EXPECT_NEAR(millard_equilibrium_fiber_length(m, 0.31, 0.5), 0.11, 1e-14);
  // elastic: a fiber state below the minimum length is clamped there and, its tendon slack,
  // does not shorten
  const MuscleModel e = millard_finalized(muscle_model(millard_elastic(0.0, 0.1)));
  const ElasticTendonFiber c = millard_elastic_tendon_fiber(e, 0.22, 0.0, 1.0, 0.01);
  EXPECT_EQ(c.fiber_length, e.muscle_minimum_fiber_length);
  EXPECT_TRUE(c.clamped);
  EXPECT_EQ(c.fiber_velocity, 0);
}

}  // namespace
}  // namespace cohort
