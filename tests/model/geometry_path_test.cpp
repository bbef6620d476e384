// Muscle paths: moment arms (the derivative of the wrap algorithms, see geometry_path.hpp) against central finite differences of the
// path length (issue 4: every muscle and coordinate of arm26, with wrapping, and gait2354, to
// 1e-6 m), on states spread over each coordinate's range.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <iostream>

#include "model/geometry_path.hpp"
#include "model/kinematics.hpp"
#include "model/osim_reader.hpp"
#include "tests/test_support.hpp"

namespace cohort {
namespace {

// a state at fraction s of every coordinate's range (ranges wider than 2 rad/2 m are clipped)
Eigen::VectorXd state_at(const Model& model, double s, int shift) {
  Eigen::VectorXd q = model.default_q();
  for (int i = 0; i < model.nq(); ++i) {
    const Coordinate& c = model.coordinates[i];
    if (c.locked) continue;
    const double lo = std::max(c.range_min, c.default_value - 1.0), hi = std::min(c.range_max, c.default_value + 1.0);
    const double f = std::fmod(s + 0.37 * ((i + shift) % 5), 1.0);
    q[i] = lo + (0.05 + 0.9 * f) * (hi - lo);
  }
  return q;
}

// f(q, muscle, its path at q, ws holding q's poses and subspaces) for every muscle at `states`
// states spread over the coordinates' ranges
template <class F>
void for_each_muscle_path(const Model& model, int states, F&& f) {
  Workspace ws(model);
  for (int k = 0; k < states; ++k) {
    const Eigen::VectorXd q = state_at(model, (k + 0.5) / states, k);
    forward_kinematics(model, ws, q);
    compute_ground_subspaces(model, ws, q);
    for (const Force& m : model.forces) {
      if (m.category != Force::Category::Muscle) continue;
      PathState st;
      compute_path(model, ws, q, m.path, st);
      f(q, m, st, ws, k);
    }
  }
}

// -dL/dq_i by central differences of the path length, step h
double fd_moment_arm(const Model& model, const Eigen::VectorXd& q, const GeometryPath& path, int i, double h) {
  Eigen::VectorXd qp = q, qm = q;
  qp[i] += h;
  qm[i] -= h;
  Workspace wp(model), wm(model);
  forward_kinematics(model, wp, qp);
  forward_kinematics(model, wm, qm);
  return -(geometry_path_length(model, wp, qp, path) - geometry_path_length(model, wm, qm, path)) / (2 * h);
}

struct Worst {
  double err = 0;
  std::string where;
};

// max |r_jacobian - (-dL/dq)_fd| over muscles, coordinates and states; also the count of paths
// that named an unsupported wrap object
// `which`: 0 every path and state, 1 states where the path touches no wrap object, 2 states
// where it wraps
Worst check_model(const Model& model, int states, int* unsupported, int which = 0) {
  Worst worst;
  const double h = 1e-7;
  Eigen::VectorXd r(model.nq());
  for_each_muscle_path(model, states, [&](const Eigen::VectorXd& q, const Force& f, const PathState& st, Workspace& ws, int k) {
    bool wraps = false;
    for (const auto& p : st.points) wraps = wraps || p.wrap >= 0;
    if ((which == 1 && wraps) || (which == 2 && !wraps)) return;
    if (unsupported) *unsupported += st.unsupported_wraps;
    geometry_path_moment_arms(model, ws, q, f.path, r);
    for (int i = 0; i < model.nq(); ++i) {
      const double fd = fd_moment_arm(model, q, f.path, i, h);
      const double e = std::abs(fd - r[i]);
      if (e > worst.err) {
        worst.err = e;
        worst.where = f.name + " / " + model.coordinates[i].name + " state " + std::to_string(k) + ": analytic " +
                      std::to_string(r[i]) + " fd " + std::to_string(fd);
      }
    }
  });
  return worst;
}

TEST(GeometryPath, MomentArmsMatchFiniteDifferencesGait2354) {
  REQUIRE_REFERENCE();
  const Model model = read_osim((test::reference_dir() / "gait2354_walk/gait2354_simbody.osim").string());
  int unsupported = 0;
  const Worst w = check_model(model, 6, &unsupported);
  EXPECT_EQ(unsupported, 0);
  // issue 4: 1e-6 m
  EXPECT_LT(w.err, 1e-6) << w.where;
}

TEST(GeometryPath, MomentArmsMatchFiniteDifferencesArm26) {
  REQUIRE_REFERENCE();
  const Model model = read_osim((test::reference_dir() / "arm26_core_tests/so/arm26.osim").string());
  int unsupported = 0;
  // states where a path touches no wrap object: issue 4's 1e-6 m
  const Worst straight = check_model(model, 40, &unsupported, 1);
  EXPECT_LT(straight.err, 1e-6) << straight.where;
  // wrapped states: OpenSim's wrap algorithms are heuristics (WrapCylinder::wrapLine places
  // the tangent points by a planar construction and, over several objects, slides them until
  // tangent within 0.1 degree; WrapEllipsoid::wrapLine fits them in one plane and measures a
  // 1 mm polyline), so the path is not exactly the shortest one and tension along it (tangent
  // points fixed in the wrap body) differs from -dL/dq by up to 6e-4 m here. cohort's moment arms
  // differentiate the wrap algorithms themselves, so they are -dL/dq of the length computed:
  // issue 4's 1e-6 m holds with wrapping too.
  const Worst wrapped = check_model(model, 40, nullptr, 2);
  EXPECT_LT(wrapped.err, 1e-6) << wrapped.where;
  std::cout << "arm26 moment arms: straight paths " << straight.err << " m, wrapped " << wrapped.err << " m ("
            << wrapped.where << ")\n";
  EXPECT_EQ(unsupported, 0);
}

// The tension Jacobian (path_tension_jacobian, what OpenSim's dynamics use: the speed a muscle
// sees and the forces its tension applies) is the derivative of the path with its wrap tangent
// points frozen in their wrap bodies: central differences of the straight segments' lengths,
// every point carried by its body from the state's path. On a path that touches no wrap it is
// dL/dq; over a wrap it is not, by up to 6e-4 m on arm26 (the moment arm test above).
TEST(GeometryPath, TensionJacobianFreezesTheTangentPointsArm26) {
  REQUIRE_REFERENCE();
  const Model model = read_osim((test::reference_dir() / "arm26_core_tests/so/arm26.osim").string());
  const double h = 1e-7;
  Eigen::VectorXd J(model.nq()), dL(model.nq());
  double worst_frozen = 0, worst_straight = 0, largest_wrap_gap = 0;
  int wrapped_states = 0;
  for_each_muscle_path(model, 40, [&](const Eigen::VectorXd& q, const Force& f, const PathState& st, Workspace& ws, int) {
    path_tension_jacobian(model, ws, q, f.path, st, J);
    path_length_gradient(model, ws, q, f.path, st, dL);
    bool wraps = false;
    for (const auto& p : st.points) {
      wraps = wraps || p.wrap >= 0;
      if (p.path_point >= 0) {
        ASSERT_NE(f.path.points[p.path_point].kind, PathPoint::Kind::Moving);
      }
    }
    // the straight segments' length with every point fixed in its body at its place at q
    auto frozen_length = [&](const Eigen::VectorXd& qh) {
      Workspace w(model);
      forward_kinematics(model, w, qh);
      double L = 0;
      for (std::size_t i = 0; i + 1 < st.points.size(); ++i)
        if (st.surface_length[i] < 0)
          L += (w.X_GB[st.points[i + 1].body].apply(st.points[i + 1].p_B) -
                w.X_GB[st.points[i].body].apply(st.points[i].p_B)).norm();
      return L;
    };
    for (int i = 0; i < model.nq(); ++i) {
      Eigen::VectorXd qp = q, qm = q;
      qp[i] += h;
      qm[i] -= h;
      const double fd = (frozen_length(qp) - frozen_length(qm)) / (2 * h);
      worst_frozen = std::max(worst_frozen, std::abs(fd - J[i]));
      if (wraps) largest_wrap_gap = std::max(largest_wrap_gap, std::abs(J[i] - dL[i]));
      else worst_straight = std::max(worst_straight, std::abs(J[i] - dL[i]));
    }
    wrapped_states += wraps;
  });
  std::cout << "arm26 tension Jacobian: frozen-path differences " << worst_frozen << " m, dL/dq on straight paths "
            << worst_straight << " m, over wraps up to " << largest_wrap_gap << " m from dL/dq (" << wrapped_states
            << " wrapped paths)\n";
  EXPECT_LT(worst_frozen, 1e-8);
  EXPECT_LT(worst_straight, 1e-12);
  EXPECT_GT(wrapped_states, 40);
  EXPECT_GT(largest_wrap_gap, 1e-4);  // the two are different quantities over a wrap
}

TEST(GeometryPath, Gait10dofConditionalAndMovingPoints) {
  REQUIRE_REFERENCE();
  const Model model = read_osim((test::reference_dir() / "gait10dof18musc_core_tests/so_spring/subject01_adjusted_spring.osim").string());
  const Worst w = check_model(model, 8, nullptr);
  EXPECT_LT(w.err, 1e-6) << w.where;
}


// ---- WrapSphere and WrapTorus on a model built here: a link on a pin (z) at the ground origin,
// the wrap object fixed in ground ----------------------------------------------------------

Model pin_model() {
  return read_osim_string(R"(<?xml version="1.0"?>
<OpenSimDocument Version="40000"><Model name="m">
<Ground name="ground"/>
<gravity>0 -9.80665 0</gravity>
<BodySet><objects>
<Body name="link"><mass>1</mass><mass_center>0 -0.5 0</mass_center><inertia>0.1 0.01 0.1 0 0 0</inertia></Body>
</objects></BodySet>
<JointSet><objects>
<PinJoint name="pin">
<socket_parent_frame>/ground</socket_parent_frame><socket_child_frame>link_offset</socket_child_frame>
<coordinates><Coordinate name="q"><range>-3.2 3.2</range></Coordinate></coordinates>
<frames><PhysicalOffsetFrame name="link_offset"><socket_parent>/bodyset/link</socket_parent><translation>0 0 0</translation><orientation>0 0 0</orientation></PhysicalOffsetFrame></frames>
</PinJoint>
</objects></JointSet>
</Model></OpenSimDocument>
)",
                          "pin.osim");
}

// adds a wrap object in ground at `centre`
int add_wrap(Model& m, const std::string& type, const Vec3& centre, const std::string& quadrant = "all") {
  WrapObject w;
  w.name = type;
  w.type = type;
  w.body = 0;
  w.X_BW.p = centre;
  w.quadrant = quadrant;
  m.wrap_objects.push_back(w);
  return static_cast<int>(m.wrap_objects.size()) - 1;
}

// a path from P (ground) to S (link frame) over wrap object `wrap`
GeometryPath two_point_path(const Model& m, const Vec3& P, const Vec3& S, int wrap) {
  GeometryPath path;
  PathPoint a, b;
  a.body = 0;
  a.location = P;
  b.body = 1;
  b.location = S;
  (void)m;
  path.points = {a, b};
  PathWrap pw;
  pw.wrap_object = wrap;
  path.wraps.push_back(pw);
  return path;
}

struct PathEval {
  PathState state;
  double length = 0, moment_arm = 0, fd = 0;
  bool wraps = false;
};

PathEval eval_path(const Model& m, const GeometryPath& path, double qv) {
  Workspace ws(m);
  Eigen::VectorXd q = m.default_q();
  q[0] = qv;
  forward_kinematics(m, ws, q);
  compute_ground_subspaces(m, ws, q);
  PathEval e;
  compute_path(m, ws, q, path, e.state);
  e.length = e.state.length;
  for (const auto& p : e.state.points) e.wraps = e.wraps || p.wrap >= 0;
  Eigen::VectorXd r(m.nq());
  geometry_path_moment_arms(m, ws, q, path, r);
  e.moment_arm = r[0];
  const double h = 1e-7;
  auto len = [&](double v) {
    Workspace w2(m);
    Eigen::VectorXd qq = q;
    qq[0] = v;
    forward_kinematics(m, w2, qq);
    return geometry_path_length(m, w2, qq, path);
  };
  e.fd = -(len(qv + h) - len(qv - h)) / (2 * h);
  return e;
}

double angle_between(const Vec3& a, const Vec3& b) { return std::atan2(a.cross(b).norm(), a.dot(b)); }

// the great-circle length: tangent segments from P and S plus the arc between the tangent points
double sphere_wrapped_length(const Vec3& P, const Vec3& S, double r, double angle) {
  return std::sqrt(P.squaredNorm() - r * r) + std::sqrt(S.squaredNorm() - r * r) +
         r * (angle - std::acos(r / P.norm()) - std::acos(r / S.norm()));
}

Vec3 rot_z(double q, const Vec3& v) { return Vec3(std::cos(q) * v[0] - std::sin(q) * v[1], std::sin(q) * v[0] + std::cos(q) * v[1], v[2]); }

TEST(WrapSphere, AStraightLineThatMissesTheSphereIsUnchanged) {
  Model m = pin_model();
  const int w = add_wrap(m, "WrapSphere", Vec3(0.01, -0.02, 0.005));
  m.wrap_objects[w].radius = 0.05;
  const GeometryPath path = two_point_path(m, Vec3(0.12, 0.09, 0.01), Vec3(-0.1, 0.08, -0.01), w);
  const PathEval e = eval_path(m, path, 0.0);
  EXPECT_EQ(e.state.unsupported_wraps, 0);
  EXPECT_FALSE(e.wraps);
  EXPECT_NEAR(e.length, (Vec3(0.12, 0.09, 0.01) - Vec3(-0.1, 0.08, -0.01)).norm(), 1e-15);
}

TEST(WrapSphere, AWrappedLineHasTheGreatCircleLength) {
  Model m = pin_model();
  const double r = 0.05;
  const Vec3 c(0.01, -0.02, 0.005);
  const int w = add_wrap(m, "WrapSphere", c);
  m.wrap_objects[w].radius = r;
  const Vec3 P(0.11, 0.015, 0.03), S_B(0.13, -0.01, -0.02);
  const GeometryPath path = two_point_path(m, P, S_B, w);
  int wrapped = 0;
  for (double q = 1.9; q <= 3.2; q += 0.02) {
    const PathEval e = eval_path(m, path, q);
    const Vec3 Pc = P - c, Sc = rot_z(q, S_B) - c;
    const double ang = angle_between(Pc, Sc);
    // the segment P S enters the sphere exactly when the angle exceeds the two tangent angles
    const bool expect_wrap = ang > std::acos(r / Pc.norm()) + std::acos(r / Sc.norm()) + 1e-6;
    const double dist_line = (Pc.cross(Sc - Pc)).norm() / (Sc - Pc).norm();
    ASSERT_EQ(expect_wrap, dist_line < r) << q;
    EXPECT_EQ(e.wraps, expect_wrap) << q;
    if (!expect_wrap) continue;
    ++wrapped;
    EXPECT_NEAR(e.length, sphere_wrapped_length(Pc, Sc, r, ang), 1e-12) << q;
    // the tangent points lie on the sphere, the segments touch it there
    ASSERT_EQ(e.state.points.size(), 4u);
    for (int k : {1, 2}) EXPECT_NEAR((e.state.points[k].p_G - c).norm(), r, 1e-12);
    EXPECT_NEAR((e.state.points[1].p_G - c).dot(e.state.points[1].p_G - P), 0.0, 1e-12);
    EXPECT_NEAR((e.state.points[2].p_G - c).dot(e.state.points[2].p_G - rot_z(q, S_B)), 0.0, 1e-12);
    // the moment arm against finite differences of the length
    EXPECT_NEAR(e.moment_arm, e.fd, 1e-6) << q;
  }
  EXPECT_GE(wrapped, 10);
}

TEST(WrapSphere, TheQuadrantPicksTheSide) {
  const double r = 0.05;
  const Vec3 P(0.1, -0.01, 0), S(-0.1, -0.01, 0);
  // the segment passes below the centre (y < 0): unconstrained, the path goes round the -y side
  Model m = pin_model();
  const int w = add_wrap(m, "WrapSphere", Vec3::Zero());
  m.wrap_objects[w].radius = r;
  const double ang = angle_between(P, S);
  const PathEval all = eval_path(m, two_point_path(m, P, S, w), 0.0);
  ASSERT_TRUE(all.wraps);
  EXPECT_NEAR(all.length, sphere_wrapped_length(P, S, r, ang), 1e-12);
  EXPECT_LT(all.state.points[1].p_G.y(), 0.0);
  // "-y" allows that side: the same path
  m.wrap_objects[w].quadrant = "-y";
  EXPECT_NEAR(eval_path(m, two_point_path(m, P, S, w), 0.0).length, all.length, 1e-14);
  // "+y" forbids it: the path goes round the +y side, the long way
  m.wrap_objects[w].quadrant = "+y";
  const PathEval plus = eval_path(m, two_point_path(m, P, S, w), 0.0);
  ASSERT_TRUE(plus.wraps);
  EXPECT_GT(plus.state.points[1].p_G.y(), 0.0);
  EXPECT_GT(plus.state.points[2].p_G.y(), 0.0);
  EXPECT_NEAR(plus.length, sphere_wrapped_length(P, S, r, 2 * M_PI - ang), 1e-12);
  // a segment that misses the sphere on the disallowed side does not wrap (OpenSim wraps a
  // sphere only when the straight segment enters it)
  const Vec3 P2(0.1, -0.06, 0), S2(-0.1, -0.06, 0);
  const PathEval miss = eval_path(m, two_point_path(m, P2, S2, w), 0.0);
  EXPECT_FALSE(miss.wraps);
  EXPECT_NEAR(miss.length, 0.2, 1e-15);
  // nor does one from the allowed side to the disallowed side that misses it
  const PathEval miss2 = eval_path(m, two_point_path(m, Vec3(0.1, 0.07, 0), Vec3(-0.1, -0.07, 0.12), w), 0.0);
  EXPECT_FALSE(miss2.wraps);
}

TEST(WrapSphere, MomentArmsMatchFiniteDifferences) {
  Model m = pin_model();
  const Vec3 c(0.0, 0.01, -0.01);
  const int w = add_wrap(m, "WrapSphere", c);
  m.wrap_objects[w].radius = 0.04;
  const GeometryPath path = two_point_path(m, Vec3(0.09, 0.03, 0.02), Vec3(0.1, -0.02, -0.03), w);
  int wrapped = 0;
  for (double q = -3.1; q <= 3.1; q += 0.05) {
    const PathEval e = eval_path(m, path, q);
    wrapped += e.wraps;
    EXPECT_NEAR(e.moment_arm, e.fd, 1e-6) << q;
  }
  EXPECT_GT(wrapped, 20);
}

TEST(WrapSphere, UpperLimbMomentArmsMatchFiniteDifferences) {
  const auto file = std::filesystem::path(__FILE__).parent_path().parent_path().parent_path() /
                    "datasets/models/upper_limb.osim";
  if (!std::filesystem::exists(file)) GTEST_SKIP() << "missing " << file;
  const Model model = read_osim(file.string());
  Eigen::VectorXd r(model.nq());
  Worst sphere_only, other;
  int checked = 0, sphere_wrapped = 0, skipped = 0;
  for_each_muscle_path(model, 8, [&](const Eigen::VectorXd& q, const Force& f, const PathState& st, Workspace& ws, int k) {
    EXPECT_EQ(st.unsupported_wraps, 0) << f.name;
    bool on_sphere = false, on_other = false;
    for (const auto& p : st.points)
      if (p.wrap >= 0) {
        const bool sph = model.wrap_objects[f.path.wraps[p.wrap].wrap_object].type == "WrapSphere";
        on_sphere = on_sphere || sph;
        on_other = on_other || !sph;
      }
    sphere_wrapped += on_sphere;
    geometry_path_moment_arms(model, ws, q, f.path, r);
    for (int i = 0; i < model.nq(); ++i) {
      const double fd7 = fd_moment_arm(model, q, f.path, i, 1e-7), fd5 = fd_moment_arm(model, q, f.path, i, 1e-5);
      // a wrap transition within 1e-5 of the state: the length has a kink, skip it
      if (std::abs(fd7 - fd5) > 1e-6) {
        ++skipped;
        continue;
      }
      ++checked;
      const double e = std::abs(fd7 - r[i]);
      Worst& wst = on_other ? other : sphere_only;
      if (e > wst.err) {
        wst.err = e;
        wst.where = f.name + " / " + model.coordinates[i].name + " state " + std::to_string(k) + ": analytic " +
                    std::to_string(r[i]) + " fd " + std::to_string(fd7);
      }
    }
  });
  std::cout << "upper_limb moment arms: " << checked << " checked (" << skipped << " near transitions), "
            << sphere_wrapped << " sphere-wrapped paths; straight/sphere " << sphere_only.err << " m ("
            << sphere_only.where << "), over cylinders " << other.err << " m (" << other.where << ")\n";
  EXPECT_GT(sphere_wrapped, 0);
  EXPECT_LT(sphere_only.err, 1e-6) << sphere_only.where;
  EXPECT_LT(other.err, 1e-6) << other.where;
}

// ---- WrapTorus: tube centre circle of radius R in the torus's z = 0 plane, tube radius a ----

TEST(WrapTorus, ALineThroughTheHoleIsUnchanged) {
  Model m = pin_model();
  const int w = add_wrap(m, "WrapTorus", Vec3(0.0, 0.0, 0.0));
  m.wrap_objects[w].outer_radius = 0.1;
  m.wrap_objects[w].inner_radius = 0.02;
  for (const Vec3& off : {Vec3(0.01, 0.005, 0), Vec3(-0.03, 0.02, 0), Vec3(0.05, -0.02, 0)}) {
    const Vec3 P = off + Vec3(0.002, 0.001, 0.1), S = off + Vec3(-0.003, 0.002, -0.12);
    const PathEval e = eval_path(m, two_point_path(m, P, S, w), 0.0);
    EXPECT_EQ(e.state.unsupported_wraps, 0);
    EXPECT_FALSE(e.wraps) << off.transpose();
    EXPECT_NEAR(e.length, (P - S).norm(), 1e-15);
  }
}

TEST(WrapTorus, ALineOverTheTubeIsLengthenedAndContinuous) {
  Model m = pin_model();
  const double R = 0.1, a = 0.02, h = 0.1;
  const int w = add_wrap(m, "WrapTorus", Vec3::Zero());
  m.wrap_objects[w].outer_radius = R;
  m.wrap_objects[w].inner_radius = a;
  // through the tube's centre, in a plane of the torus axis: round the inner side of the tube,
  // a circle of radius a seen from both ends at distance h
  {
    const Vec3 P(R, 0, h), S(R, 0, -h);
    const PathEval e = eval_path(m, two_point_path(m, P, S, w), 0.0);
    ASSERT_TRUE(e.wraps);
    EXPECT_NEAR(e.length, 2 * std::sqrt(h * h - a * a) + a * (M_PI - 2 * std::acos(a / h)), 1e-9);
    for (int k : {1, 2}) {
      const Vec3 t = e.state.points[k].p_G;
      EXPECT_NEAR(std::hypot(std::hypot(t.x(), t.y()) - R, t.z()), a, 1e-9);  // on the tube
      EXPECT_LT(std::hypot(t.x(), t.y()), R);  // on its inner side
    }
  }
  // the ends sweep radially across the tube, and the path's plane turns about the axis: the
  // length is never shorter than the straight line, and changes continuously
  double prev = -1;
  int wrapped = 0;
  for (double x = R - 0.015; x <= R + 0.015 + 1e-12; x += 0.0005) {
    const Vec3 P(x, 0.004, h), S(x * std::cos(0.2), x * std::sin(0.2), -h);
    const PathEval e = eval_path(m, two_point_path(m, P, S, w), 0.0);
    wrapped += e.wraps;
    EXPECT_GE(e.length, (P - S).norm() - 1e-12) << x;
    EXPECT_LT(e.length, (P - S).norm() + 2 * M_PI * a) << x;
    if (prev > 0) {
      EXPECT_NEAR(e.length, prev, 5e-4) << x;
    }
    prev = e.length;
    // the cylinder tangent to the tube's centre circle at the line's closest point is not the
    // shortest path over the torus (tension along it differs from -dL/dq by up to 3e-5 m here);
    // the moment arm is the derivative of the length computed
    if (e.wraps) {
      EXPECT_NEAR(e.moment_arm, e.fd, 1e-6) << x;
    }
  }
  EXPECT_GT(wrapped, 20);
}

}  // namespace
}  // namespace cohort
