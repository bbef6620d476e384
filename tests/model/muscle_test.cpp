// Muscle curves and forces (OpenSim 4.x definitions): curve identities at their defining
// points, continuity of OpenSim's quintic Bezier curves, the Thelen force-velocity inversion,
// CoordinateLimitForce's limits.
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

}  // namespace
}  // namespace cohort
