// Scaling a model (model/scaling.hpp): OpenSim's inertia rules on analytic cases, and on the
// gait2354 model the identities of a uniform scale (every point of the model, seen from the
// pelvis origin, moves by the factor; every straight muscle path length too) and the
// elementwise rules of a non-uniform one.
#include <gtest/gtest.h>

#include <cmath>

#include "model/error.hpp"
#include "model/kinematics.hpp"
#include "model/osim_reader.hpp"
#include "model/scaling.hpp"
#include "model/workspace.hpp"
#include "tests/test_support.hpp"

namespace cohort {
namespace {

Model gait2354() { return read_osim((test::reference_dir() / "gait2354_walk/gait2354_simbody.osim").string()); }

TEST(ScaleInertia, UniformFactorsScaleBySquareAndMass) {
  Mat3 I;
  I << 2, 0.1, 0.2, 0.1, 3, 0.3, 0.2, 0.3, 4;
  const Vec3 s = Vec3::Constant(1.1);
  EXPECT_TRUE(scale_inertia(I, s, 5, 5, false).isApprox(I * 1.21, 1e-15));
  const double k = 1.1 * 1.1 * 1.1;
  EXPECT_TRUE(scale_inertia(I, s, 5, 5 * k, true).isApprox(I * 1.21 * k, 1e-15));
  EXPECT_TRUE(scale_inertia(I, s, 0, 0, false).isZero());
}

TEST(ScaleInertia, NonUniformFactorsFollowTheCylinderModel) {
  // a solid cylinder along y: radius r, length L, mass m (about its centre)
  const double m = 3, r = 0.05, L = 0.4;
  Mat3 I = Mat3::Zero();
  I(0, 0) = I(2, 2) = m * (L * L / 12 + r * r / 4);
  I(1, 1) = 0.5 * m * r * r;
  const Vec3 s(1.2, 0.9, 1.2);
  const double r2 = r * 1.2, L2 = L * 0.9;
  Mat3 expected = Mat3::Zero();
  expected(0, 0) = expected(2, 2) = m * (L2 * L2 / 12 + r2 * r2 / 4);
  expected(1, 1) = 0.5 * m * r2 * r2;
  EXPECT_TRUE(scale_inertia(I, s, m, m, false).isApprox(expected, 1e-14));
}

TEST(ScaleModel, UniformScaleMovesEveryPointFromThePelvisByTheFactor) {
  REQUIRE_REFERENCE();
  const Model g = gait2354();
  const double k = 1.07;
  ScaleSet set = ScaleSet::unity(g);
  for (auto& s : set.scales)
    if (s.segment != "ground") s.factors = Vec3::Constant(k);
  ScalingOptions opt;
  opt.preserve_mass_distribution = true;
  opt.final_mass = 80;
  ScalingReport rep;
  const Model m = scale_model(g, set, opt, &rep);
  EXPECT_NEAR(m.total_mass(), 80, 1e-12);
  EXPECT_NEAR(rep.mass_before, g.total_mass(), 1e-12);
  // mass distribution kept
  for (int b = 1; b < g.nbodies(); ++b) EXPECT_NEAR(m.bodies[b].mass / 80, g.bodies[b].mass / g.total_mass(), 1e-14);

  // ground positions at any pose: p' - t = k (p - t), t the pelvis origin (its coordinates are
  // the unscaled translations of ground_pelvis)
  Eigen::VectorXd q = g.default_q();
  for (int i = 0; i < q.size(); ++i) q[i] += 0.1 * std::sin(1.0 + i);
  Workspace wg(g), wm(m);
  forward_kinematics(g, wg, q);
  forward_kinematics(m, wm, q);
  const int pelvis = g.body_index("pelvis");
  const Vec3 t = wg.X_GB[pelvis].p;
  EXPECT_LT((wm.X_GB[pelvis].p - t).norm(), 1e-15);
  for (int b = 1; b < g.nbodies(); ++b) {
    EXPECT_LT((wm.X_GB[b].p - t - k * (wg.X_GB[b].p - t)).norm(), 1e-12) << g.bodies[b].name;
    EXPECT_LT((wm.X_GB[b].R - wg.X_GB[b].R).norm(), 1e-12) << g.bodies[b].name;
  }
  // muscles: a uniform factor scales every straight path, so fibre and tendon lengths by k
  int muscles = 0;
  for (std::size_t i = 0; i < g.forces.size(); ++i) {
    if (g.forces[i].category != Force::Category::Muscle) continue;
    ++muscles;
    EXPECT_NEAR(rep.path_length_ratio[i], k, 1e-12) << g.forces[i].name;
    EXPECT_NEAR(m.forces[i].optimal_fiber_length, k * g.forces[i].optimal_fiber_length, 1e-14);
    EXPECT_NEAR(m.forces[i].tendon_slack_length, k * g.forces[i].tendon_slack_length, 1e-14);
    EXPECT_EQ(std::stod(m.forces[i].properties.at("tendon_slack_length")), m.forces[i].tendon_slack_length);
  }
  EXPECT_EQ(muscles, 54);
}

TEST(ScaleModel, NonUniformFactorsAreElementwiseInEachBody) {
  REQUIRE_REFERENCE();
  Model g = gait2354();
  g.markers.push_back({"m1", g.body_index("femur_r"), Vec3(0.01, -0.2, 0.03), false});
  g.finalize();
  ScaleSet set = ScaleSet::unity(g);
  const Vec3 sf(1.1, 1.2, 0.9), st(0.95, 1.05, 1.0);
  set.entry("femur_r")->factors = sf;
  set.entry("tibia_r")->factors = st;
  const Model m = scale_model(g, set, ScalingOptions{});
  const int femur = g.body_index("femur_r"), tibia = g.body_index("tibia_r");
  EXPECT_LT((m.markers[0].location - g.markers[0].location.cwiseProduct(sf)).norm(), 1e-16);
  // mass by the volume factor when the distribution is not preserved
  EXPECT_NEAR(m.bodies[femur].mass, g.bodies[femur].mass * sf.prod(), 1e-13);
  EXPECT_LT((m.bodies[femur].com - g.bodies[femur].com.cwiseProduct(sf)).norm(), 1e-16);
  // knee: offsets by parent / child factors; the translation functions of the knee (parent
  // femur) become MultiplierFunctions of |axis|·s_femur
  const Joint& jg = g.joints[tibia];
  const Joint& jm = m.joints[tibia];
  EXPECT_LT((jm.X_PF.p - jg.X_PF.p.cwiseProduct(sf)).norm(), 1e-16);
  EXPECT_LT((jm.X_BM.p - jg.X_BM.p.cwiseProduct(st)).norm(), 1e-16);
  for (int i = 3; i < 6; ++i) {
    EXPECT_EQ(jm.axes[i].function->type(), "MultiplierFunction");
    const double k = jg.axes[i].axis.cwiseAbs().dot(sf);
    for (double x : {-1.5, -0.3, 0.0, 0.2})
      EXPECT_NEAR(jm.axes[i].function->value(x), k * jg.axes[i].function->value(x), 1e-15);
  }
  // rotations are never wrapped; the pelvis translations (LinearFunction 1 0) stay as they are
  for (int i = 0; i < 3; ++i) EXPECT_NE(jm.axes[i].function->type(), "MultiplierFunction");
  EXPECT_EQ(m.joints[g.body_index("pelvis")].axes[3].function->type(), "LinearFunction");
  // path points elementwise; moving points by per-axis multipliers
  for (std::size_t f = 0; f < g.forces.size(); ++f)
    for (std::size_t p = 0; p < g.forces[f].path.points.size(); ++p) {
      const PathPoint& a = g.forces[f].path.points[p];
      const PathPoint& b = m.forces[f].path.points[p];
      const Vec3 s = a.body == femur ? sf : a.body == tibia ? st : Vec3::Ones();
      EXPECT_LT((b.location - a.location.cwiseProduct(s)).norm(), 1e-16);
      if (a.kind == PathPoint::Kind::Moving) {
        for (int i = 0; i < 3; ++i)
          EXPECT_NEAR(b.moving[i]->value(0.3), s[i] * a.moving[i]->value(0.3), 1e-15);
      }
    }
  // scaling twice folds into one MultiplierFunction with the product of the factors
  const Model m2 = scale_model(m, set, ScalingOptions{});
  const auto& f2 = m2.joints[tibia].axes[3].function;
  EXPECT_EQ(f2->type(), "MultiplierFunction");
  const double k = jg.axes[3].axis.cwiseAbs().dot(sf);
  EXPECT_NEAR(f2->value(-0.7), k * k * jg.axes[3].function->value(-0.7), 1e-15);
}

TEST(ScaleModel, UniformScaleScalesWrappedPathsToo) {
  // arm26: muscles wrap over cylinders and ellipsoids; a uniform factor on every body scales the
  // wrap objects with the bodies, so every musculotendon length (wrapping included) by the factor
  REQUIRE_REFERENCE();
  const Model g = read_osim((test::reference_dir() / "arm26_core_tests/so/arm26.osim").string());
  ASSERT_FALSE(g.wrap_objects.empty());
  const double k = 0.93;
  ScaleSet set = ScaleSet::unity(g);
  for (auto& s : set.scales) s.factors = Vec3::Constant(k);
  ScalingReport rep;
  const Model m = scale_model(g, set, ScalingOptions{}, &rep);
  for (std::size_t w = 0; w < g.wrap_objects.size(); ++w) {
    EXPECT_NEAR(m.wrap_objects[w].radius, k * g.wrap_objects[w].radius, 1e-15);
    EXPECT_NEAR(m.wrap_objects[w].length, k * g.wrap_objects[w].length, 1e-15);
    EXPECT_LT((m.wrap_objects[w].dimensions - k * g.wrap_objects[w].dimensions).norm(), 1e-15);
  }
  // (to the wrap solver's own tolerance: one wrapped path comes out 6e-7 relative off)
  for (std::size_t i = 0; i < g.forces.size(); ++i) {
    if (g.forces[i].category == Force::Category::Muscle) {
      EXPECT_NEAR(rep.path_length_ratio[i], k, 2e-6) << g.forces[i].name;
    }
  }
  EXPECT_NEAR(m.total_mass(), g.total_mass() * k * k * k, 1e-12);
}

TEST(ScaleModel, RejectsAScaleForABodyTheModelLacks) {
  REQUIRE_REFERENCE();
  const Model g = gait2354();
  ScaleSet set = ScaleSet::unity(g);
  set.scales.push_back({"femur_x", Vec3::Ones(), true});
  try {
    scale_model(g, set, ScalingOptions{});
    FAIL() << "expected an InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("femur_x"), std::string::npos) << e.what();
  }
  ScaleSet bad = ScaleSet::unity(g);
  bad.entry("pelvis")->factors = Vec3(1, -1, 1);
  EXPECT_THROW(scale_model(g, bad, ScalingOptions{}), InputError);
}

}  // namespace
}  // namespace cohort
