// The .osim writer (model/osim_writer.hpp): every reference model that the reader reads, written
// and read back, is the same model — bodies, joints and their transforms, coordinates, markers,
// wrap objects, constraints, forces and their paths — to 1e-12, and gives the same marker
// positions at random poses.
#include <gtest/gtest.h>

#include <pugixml.hpp>

#include <filesystem>
#include <random>

#include "model/error.hpp"
#include "model/kinematics.hpp"
#include "model/osim_reader.hpp"
#include "model/osim_writer.hpp"
#include "model/workspace.hpp"
#include "tests/test_support.hpp"

namespace cohort {
namespace {

namespace fs = std::filesystem;

constexpr double kTol = 1e-12;

void expect_same_function(const Function& a, const Function& b, const std::string& what) {
  EXPECT_EQ(a.type(), b.type()) << what;
  for (double x : {-2.0, -1.0, -0.3, 0.0, 0.25, 0.7, 1.5}) {
    const FunctionValue va = a.eval(x), vb = b.eval(x);
    EXPECT_NEAR(va.f, vb.f, kTol) << what << " at " << x;
    EXPECT_NEAR(va.df, vb.df, kTol * 10) << what << " at " << x;
  }
}

void expect_same_transform(const Transform& a, const Transform& b, const std::string& what) {
  EXPECT_LT((a.p - b.p).norm(), kTol) << what;
  EXPECT_LT((a.R - b.R).norm(), kTol) << what;
}

void expect_same_model(const Model& a, const Model& b) {
  ASSERT_EQ(a.nbodies(), b.nbodies());
  ASSERT_EQ(a.nq(), b.nq());
  ASSERT_EQ(a.markers.size(), b.markers.size());
  ASSERT_EQ(a.forces.size(), b.forces.size());
  ASSERT_EQ(a.wrap_objects.size(), b.wrap_objects.size());
  ASSERT_EQ(a.couplers.size(), b.couplers.size());
  ASSERT_EQ(a.point_constraints.size(), b.point_constraints.size());
  EXPECT_EQ(a.name, b.name);
  EXPECT_LT((a.gravity - b.gravity).norm(), kTol);
  for (int i = 0; i < a.nbodies(); ++i) {
    const Body &x = a.bodies[i], &y = b.bodies[i];
    EXPECT_EQ(x.name, y.name);
    EXPECT_EQ(x.parent, y.parent) << x.name;
    EXPECT_NEAR(x.mass, y.mass, kTol) << x.name;
    EXPECT_LT((x.com - y.com).norm(), kTol) << x.name;
    EXPECT_LT((x.inertia_com - y.inertia_com).norm(), kTol) << x.name;
    if (i == 0) continue;
    const Joint &j = a.joints[i], &k = b.joints[i];
    EXPECT_EQ(j.name, k.name);
    EXPECT_EQ(j.type, k.type) << j.name;
    EXPECT_EQ(j.kind, k.kind) << j.name;
    EXPECT_EQ(j.parent, k.parent) << j.name;
    EXPECT_EQ(j.coordinates, k.coordinates) << j.name;
    expect_same_transform(j.X_PF, k.X_PF, j.name + " X_PF");
    expect_same_transform(j.X_BM, k.X_BM, j.name + " X_BM");
    EXPECT_LT((j.radii - k.radii).norm(), kTol) << j.name;
    EXPECT_LT((j.winging_origin - k.winging_origin).norm(), kTol) << j.name;
    EXPECT_LT((j.winging_direction - k.winging_direction).norm(), kTol) << j.name;
    if (j.kind != JointKind::FunctionBased) continue;
    for (int ax = 0; ax < 6; ++ax) {
      EXPECT_LT((j.axes[ax].axis - k.axes[ax].axis).norm(), kTol) << j.name << " axis " << ax;
      EXPECT_EQ(j.axes[ax].coordinate, k.axes[ax].coordinate) << j.name << " axis " << ax;
      expect_same_function(*j.axes[ax].function, *k.axes[ax].function, j.name + " axis " + std::to_string(ax));
    }
  }
  for (int i = 0; i < a.nq(); ++i) {
    const Coordinate &x = a.coordinates[i], &y = b.coordinates[i];
    EXPECT_EQ(x.name, y.name);
    EXPECT_EQ(x.joint, y.joint) << x.name;
    EXPECT_EQ(x.motion, y.motion) << x.name;
    EXPECT_NEAR(x.default_value, y.default_value, kTol) << x.name;
    EXPECT_NEAR(x.default_speed, y.default_speed, kTol) << x.name;
    EXPECT_EQ(x.range_min, y.range_min) << x.name;
    EXPECT_EQ(x.range_max, y.range_max) << x.name;
    EXPECT_EQ(x.clamped, y.clamped) << x.name;
    EXPECT_EQ(x.locked, y.locked) << x.name;
    EXPECT_EQ(x.prescribed, y.prescribed) << x.name;
  }
  for (std::size_t i = 0; i < a.markers.size(); ++i) {
    EXPECT_EQ(a.markers[i].name, b.markers[i].name);
    EXPECT_EQ(a.markers[i].body, b.markers[i].body) << a.markers[i].name;
    EXPECT_EQ(a.markers[i].fixed, b.markers[i].fixed) << a.markers[i].name;
    EXPECT_LT((a.markers[i].location - b.markers[i].location).norm(), kTol) << a.markers[i].name;
  }
  for (std::size_t i = 0; i < a.wrap_objects.size(); ++i) {
    const WrapObject &x = a.wrap_objects[i], &y = b.wrap_objects[i];
    EXPECT_EQ(x.name, y.name);
    EXPECT_EQ(x.type, y.type);
    EXPECT_EQ(x.body, y.body) << x.name;
    EXPECT_EQ(x.quadrant, y.quadrant) << x.name;
    EXPECT_EQ(x.active, y.active) << x.name;
    expect_same_transform(x.X_BW, y.X_BW, x.name);
    EXPECT_NEAR(x.radius, y.radius, kTol) << x.name;
    EXPECT_NEAR(x.length, y.length, kTol) << x.name;
    EXPECT_LT((x.dimensions - y.dimensions).norm(), kTol) << x.name;
    EXPECT_NEAR(x.inner_radius, y.inner_radius, kTol) << x.name;
    EXPECT_NEAR(x.outer_radius, y.outer_radius, kTol) << x.name;
  }
  for (std::size_t i = 0; i < a.couplers.size(); ++i) {
    EXPECT_EQ(a.couplers[i].name, b.couplers[i].name);
    EXPECT_EQ(a.couplers[i].independent, b.couplers[i].independent);
    EXPECT_EQ(a.couplers[i].dependent, b.couplers[i].dependent);
    EXPECT_EQ(a.couplers[i].enabled, b.couplers[i].enabled);
    EXPECT_NEAR(a.couplers[i].scale_factor, b.couplers[i].scale_factor, kTol);
    expect_same_function(*a.couplers[i].function, *b.couplers[i].function, a.couplers[i].name);
  }
  for (std::size_t i = 0; i < a.point_constraints.size(); ++i) {
    const auto &x = a.point_constraints[i], &y = b.point_constraints[i];
    EXPECT_EQ(x.name, y.name);
    EXPECT_EQ(x.body1, y.body1);
    EXPECT_EQ(x.body2, y.body2);
    EXPECT_LT((x.p1 - y.p1).norm(), kTol);
    EXPECT_LT((x.p2 - y.p2).norm(), kTol);
  }
  for (std::size_t i = 0; i < a.forces.size(); ++i) {
    const Force &x = a.forces[i], &y = b.forces[i];
    EXPECT_EQ(x.name, y.name);
    EXPECT_EQ(x.type, y.type);
    EXPECT_EQ(x.category, y.category) << x.name;
    EXPECT_EQ(x.enabled, y.enabled) << x.name;
    EXPECT_EQ(x.coordinate, y.coordinate) << x.name;
    EXPECT_EQ(x.body, y.body) << x.name;
    EXPECT_EQ(x.body2, y.body2) << x.name;
    EXPECT_NEAR(x.optimal_force, y.optimal_force, kTol) << x.name;
    EXPECT_EQ(x.min_control, y.min_control) << x.name;
    EXPECT_EQ(x.max_control, y.max_control) << x.name;
    EXPECT_NEAR(x.max_isometric_force, y.max_isometric_force, kTol) << x.name;
    EXPECT_NEAR(x.optimal_fiber_length, y.optimal_fiber_length, kTol) << x.name;
    EXPECT_NEAR(x.tendon_slack_length, y.tendon_slack_length, kTol) << x.name;
    EXPECT_NEAR(x.pennation_angle_at_optimal, y.pennation_angle_at_optimal, kTol) << x.name;
    EXPECT_NEAR(x.max_contraction_velocity, y.max_contraction_velocity, kTol) << x.name;
    EXPECT_LT((x.point - y.point).norm(), kTol) << x.name;
    EXPECT_LT((x.direction - y.direction).norm(), kTol) << x.name;
    ASSERT_EQ(x.path.points.size(), y.path.points.size()) << x.name;
    ASSERT_EQ(x.path.wraps.size(), y.path.wraps.size()) << x.name;
    for (std::size_t p = 0; p < x.path.points.size(); ++p) {
      const PathPoint &u = x.path.points[p], &v = y.path.points[p];
      const std::string what = x.name + "/" + u.name;
      EXPECT_EQ(u.name, v.name);
      EXPECT_EQ(u.kind, v.kind) << what;
      EXPECT_EQ(u.body, v.body) << what;
      EXPECT_EQ(u.coordinate, v.coordinate) << what;
      EXPECT_EQ(u.range_min, v.range_min) << what;
      EXPECT_EQ(u.range_max, v.range_max) << what;
      if (u.kind != PathPoint::Kind::Moving) {
        EXPECT_LT((u.location - v.location).norm(), kTol) << what;
      }
      EXPECT_EQ(u.moving_coordinate, v.moving_coordinate) << what;
      for (int k = 0; k < 3; ++k) {
        ASSERT_EQ(u.moving[k] == nullptr, v.moving[k] == nullptr) << what;
        if (u.moving[k]) expect_same_function(*u.moving[k], *v.moving[k], what);
      }
    }
    for (std::size_t w = 0; w < x.path.wraps.size(); ++w) {
      EXPECT_EQ(x.path.wraps[w].wrap_object, y.path.wraps[w].wrap_object) << x.name;
      EXPECT_EQ(x.path.wraps[w].method, y.path.wraps[w].method) << x.name;
      EXPECT_EQ(x.path.wraps[w].range_begin, y.path.wraps[w].range_begin) << x.name;
      EXPECT_EQ(x.path.wraps[w].range_end, y.path.wraps[w].range_end) << x.name;
    }
  }
}

std::vector<fs::path> reference_models() {
  std::vector<fs::path> out;
  for (const fs::path& dir : {test::reference_dir(), test::reference46_dir()}) {
    if (!fs::exists(dir)) continue;
    for (const auto& e : fs::recursive_directory_iterator(dir))
      if (e.path().extension() == ".osim") out.push_back(e.path());
  }
  std::sort(out.begin(), out.end());
  return out;
}

TEST(OsimWriter, EveryReferenceModelReadsBackTheSame) {
  REQUIRE_REFERENCE();
  int checked = 0;
  for (const fs::path& p : reference_models()) {
    SCOPED_TRACE(p.string());
    Model a;
    try {
      a = read_osim(p.string());
    } catch (const InputError& e) {
      // the one 1.x file (arm26_core_tests/id) the reader refuses by design
      EXPECT_NE(std::string(e.what()).find("1.x"), std::string::npos) << e.what();
      continue;
    }
    const std::string text = format_osim(a);
    const Model b = read_osim_string(text, p.filename().string() + " (written)");
    expect_same_model(a, b);
    // and the same kinematics at random poses
    std::mt19937 rng(7);
    std::uniform_real_distribution<double> u(-0.5, 0.5);
    Workspace wa(a), wb(b);
    for (int trial = 0; trial < 3; ++trial) {
      Eigen::VectorXd q = a.default_q();
      for (int i = 0; i < q.size(); ++i) q[i] += u(rng);
      forward_kinematics(a, wa, q);
      forward_kinematics(b, wb, q);
      compute_markers(a, wa);
      compute_markers(b, wb);
      for (std::size_t k = 0; k < a.markers.size(); ++k)
        EXPECT_LT((wa.p_G_markers[k] - wb.p_G_markers[k]).norm(), kTol) << a.markers[k].name;
      for (int bi = 0; bi < a.nbodies(); ++bi) expect_same_transform(wa.X_GB[bi], wb.X_GB[bi], a.bodies[bi].name);
    }
    // a second round trip gives the same model again (angles may move by an ulp)
    expect_same_model(b, read_osim_string(format_osim(b), p.filename().string() + " (written twice)"));
    ++checked;
  }
  EXPECT_GE(checked, 15);
}

TEST(OsimWriter, WritesThe4xLayoutWithOffsetFramesAndSockets) {
  REQUIRE_REFERENCE();
  const Model a = read_osim((test::reference_dir() / "gait2354_core_tests/scale/gait2354_simbody.osim").string());
  pugi::xml_document doc;
  ASSERT_TRUE(doc.load_string(format_osim(a).c_str()));
  const pugi::xml_node root = doc.child("OpenSimDocument");
  EXPECT_STREQ(root.attribute("Version").value(), "40000");
  const pugi::xml_node knee = root.select_node("//JointSet/objects/CustomJoint[@name='knee_r']").node();
  ASSERT_TRUE(knee);
  EXPECT_STREQ(knee.child_value("socket_parent_frame"), "femur_r_offset");
  EXPECT_STREQ(knee.child_value("socket_child_frame"), "tibia_r_offset");
  EXPECT_STREQ(knee.child("frames").first_child().child_value("socket_parent"), "/bodyset/femur_r");
  EXPECT_TRUE(knee.select_node("SpatialTransform/TransformAxis[@name='translation1']/SimmSpline[@name='function']"));
  EXPECT_TRUE(root.select_node("//ForceSet/objects/Thelen2003Muscle/GeometryPath/PathPointSet/objects/MovingPathPoint/x_location/SimmSpline"));
}

}  // namespace
}  // namespace cohort
