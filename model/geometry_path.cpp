// Muscle paths: active points, wrapping (GeometryPath::applyWrapObjects, WrapCylinder::wrapLine,
// WrapEllipsoid::wrapLine, WrapSphere::wrapLine, WrapTorus::wrapLine),
// length, lengthening speed and moment arms. See geometry_path.hpp.
//
// Every wrap algorithm is written once, on a scalar type T: double for the path itself, and
// ceres::Jet (forward-mode dual numbers) for the exact derivative of the length that the
// algorithm computes, with respect to the coordinates (path_length_gradient). Branches compare
// the value part only, so the derivative is that of the very path the double pass found.
#include "model/geometry_path.hpp"

#include <ceres/jet.h>

#include <Eigen/LU>
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <type_traits>

#include "model/kinematics.hpp"

namespace cohort {

namespace {

using std::abs;
using std::acos;
using std::asin;
using std::atan2;
using std::cos;
using std::hypot;
using std::isfinite;
using std::pow;
using std::sin;
using std::sqrt;

template <class T> using V3 = Vec3T<T>;
template <class T> using M3 = Mat3T<T>;

// the value part of a scalar
inline double val(double x) { return x; }
template <int N>
inline double val(const ceres::Jet<double, N>& x) { return x.a; }

constexpr double kEps = std::numeric_limits<double>::epsilon();

// WrapObject::WrapAction
enum WrapCode { kInsideRadius = -1, kNoWrap = 0, kWrapped = 1, kMandatoryWrap = 2 };

// quadrant -> (axis, sign); sign 0 for "all" (WrapObject::extendFinalizeFromProperties)
void quadrant_of(const std::string& q, int& axis, int& sign) {
  axis = 0;
  sign = 0;
  if (q == "-x" || q == "-X") { axis = 0; sign = -1; }
  else if (q == "x" || q == "+x" || q == "X" || q == "+X") { axis = 0; sign = 1; }
  else if (q == "-y" || q == "-Y") { axis = 1; sign = -1; }
  else if (q == "y" || q == "+y" || q == "Y" || q == "+Y") { axis = 1; sign = 1; }
  else if (q == "-z" || q == "-Z") { axis = 2; sign = -1; }
  else if (q == "z" || q == "+z" || q == "Z" || q == "+Z") { axis = 2; sign = 1; }
}

template <class T>
int dsign(const T& a) { return a >= 0.0 ? 1 : -1; }

// WrapMath helpers (OpenSim/Simulation/Wrap/WrapMath.*)
template <class T>
T normalize_or_zero(const V3<T>& a, V3<T>& r) {
  const T mag = a.norm();
  if (mag >= kEps) r = a / mag;
  else r.setZero();
  return mag;
}

template <class T>
T distance_sq_point_to_line(const V3<T>& point, const Vec3& line_pt, const Vec3& line) {
  const V3<T> d = line_pt.cast<T>() - point;
  const Vec3 n = line.normalized();
  return (d - d.dot(n.cast<T>()) * n.cast<T>()).squaredNorm();
}

template <class T, class U>
void closest_point_on_line(const V3<T>& pt, const V3<U>& line_pt, const V3<U>& line, V3<T>& closest, T& t) {
  V3<T> v1 = pt - line_pt.template cast<T>(), v2 = line.template cast<T>();
  const T mag = normalize_or_zero(v1, v1);
  const T mag2 = normalize_or_zero(v2, v2);
  t = v1.dot(v2) * mag;
  closest = line_pt.template cast<T>() + t * v2;
  t = t / mag2;
}

template <class T, class U>
bool intersect_lines(const V3<T>& p1, const V3<T>& p2, const V3<U>& p3, const V3<U>& p4, V3<T>& pint1, T& s,
                     V3<T>& pint2, T& t) {
  V3<T> vec1 = p2 - p1;
  const T mag1 = normalize_or_zero(vec1, vec1);
  V3<T> vec2 = (p4 - p3).template cast<T>();
  const T mag2 = normalize_or_zero(vec2, vec2);
  const V3<T> cross = vec1.cross(vec2);
  const T denom = cross.squaredNorm();
  if (abs(denom) <= 0.0000000000002) {
    s = t = T(std::numeric_limits<double>::quiet_NaN());
    return false;
  }
  M3<T> m;
  m.row(0) = (p3.template cast<T>() - p1).transpose();
  m.row(1) = vec1.transpose();
  m.row(2) = cross.transpose();
  t = m.determinant() / denom;
  pint2 = p3.template cast<T>() + t * vec2;
  m.row(1) = vec2.transpose();
  s = m.determinant() / denom;
  pint1 = p1 + s * vec1;
  s /= mag1;
  t /= mag2;
  return true;
}

template <class T>
bool intersect_segment_plane(const V3<T>& pt1, const V3<T>& pt2, const V3<T>& plane, const T& d, V3<T>& inter) {
  constexpr double kLineEps = 0.00001;
  const V3<T> vec = pt2 - pt1;
  const T dot = vec.dot(plane);
  if (abs(dot) < kLineEps) return false;
  const T t = (-d - plane.dot(pt1)) / dot;
  if (t < -kLineEps || t > 1.0 + kLineEps) return false;
  inter = pt1 + t * vec;
  return true;
}

template <class T>
struct WrapOut {
  V3<T> r1 = V3<T>::Zero(), r2 = V3<T>::Zero();  // tangent points (wrap frame)
  T length = T(0.0);                             // over the surface
};

// WrapCylinder::_adjust_tangent_point
template <class T>
bool adjust_tangent_point(const V3<T>& pt1, const Vec3& dn, V3<T>& r1, const V3<T>& w1) {
  constexpr double kTangency = 0.1 * M_PI / 180.0;
  V3<T> pr = r1 - pt1, rw = w1 - r1;
  normalize_or_zero(pr, pr);
  normalize_or_zero(rw, rw);
  const T alpha = acos(pr.dot(dn.cast<T>()));
  const T omega = acos(rw.dot(dn.cast<T>()));
  if (abs(alpha - omega) <= kTangency) return false;
  V3<T> p1a, w1a, p1w1_int, p1aw1a_int;
  T t, s1, s2;
  const V3<T> dnT = dn.cast<T>();
  closest_point_on_line(pt1, r1, dnT, p1a, t);
  closest_point_on_line(w1, r1, dnT, w1a, t);
  intersect_lines(pt1, w1, p1a, w1a, p1w1_int, s1, p1aw1a_int, s2);
  r1 += 1.5 * (p1aw1a_int - r1);
  return true;
}

// WrapCylinder::_make_spiral_path: the surface length, with the tangency adjustment that OpenSim
// performs when the path has more than one wrap (or visualization is on).
template <class T>
void make_spiral_path(double radius, const V3<T>& a1, const V3<T>& a2, bool long_wrap, bool single_wrap,
                      WrapOut<T>& w) {
  const Vec3 p0 = Vec3::Zero(), dn = Vec3::UnitZ();
  const double sense = long_wrap ? -1.0 : 1.0;
  int iterations = 0;
  for (;;) {
    V3<T> r1a, r2a;
    T t;
    closest_point_on_line(w.r1, p0, dn, r1a, t);
    closest_point_on_line(w.r2, p0, dn, r2a, t);
    const T axial = (r2a - r1a).dot(dn.cast<T>());
    const V3<T> uu = w.r1 - r1a, vv = w.r2 - r2a;
    T theta = atan2(uu.cross(vv).dot(dn.cast<T>()), uu.dot(vv));
    if (long_wrap) theta = 2.0 * M_PI - theta;
    const T x = radius * theta, y = axial;
    w.length = sqrt(x * x + y * y);
    if (single_wrap) return;
    auto spiral = [&](double s) -> V3<T> {
      const T ang = sense * s * theta, c = cos(ang), sn = sin(ang);
      M3<T> R;
      R << c, -sn, T(0.0), sn, c, T(0.0), T(0.0), T(0.0), T(1.0);
      return R * w.r1 + dn.cast<T>() * (s * axial);
    };
    int segments = static_cast<int>(val(w.length) / 0.002);
    if (segments < 1) segments = 1;
    bool restarted = false;
    for (int i = 0; i < segments; ++i) {
      const double s = static_cast<double>(i) / segments;
      if (i == 1 && iterations < 100) {
        const V3<T> wp = spiral(s);
        const bool adj1 = adjust_tangent_point(a1, dn, w.r1, wp);
        const V3<T> wp2 = spiral(1.0 - s);
        const bool adj2 = adjust_tangent_point(a2, dn, w.r2, wp2);
        if (adj1 || adj2) {
          ++iterations;
          restarted = true;
          break;
        }
      }
    }
    if (!restarted) return;
  }
}

// WrapCylinder::wrapLine in the cylinder's frame (axis z through the origin).
template <class T>
int wrap_cylinder(const WrapObject& wo, const V3<T>& a1, const V3<T>& a2, bool single_wrap, WrapOut<T>& w) {
  const double radius = wo.radius, r2 = radius * radius;
  int axis, sign;
  quadrant_of(wo.quadrant, axis, sign);
  const bool constrained = sign != 0;
  const Vec3 p0 = Vec3::Zero(), dn = Vec3::UnitZ();
  const V3<T> dnT = dn.cast<T>();
  int code = kWrapped;
  bool far_side = false, long_wrap = false;

  if (distance_sq_point_to_line(a1, p0, dn) < r2 || distance_sq_point_to_line(a2, p0, dn) < r2) return kInsideRadius;

  const Vec3 cyl_start(0, 0, -0.5 * wo.length), cyl_end(0, 0, 0.5 * wo.length);
  V3<T> near12, near00;
  T t12, t00;
  intersect_lines(a1, a2, cyl_start, cyl_end, near12, t12, near00, t00);
  if (!constrained) {
    if ((near12 - near00).squaredNorm() < r2 && t12 > 0.0 && t12 < 1.0) code = kMandatoryWrap;
    else return kNoWrap;
  }

  // the four tangent points of the lines from each end to the cylinder
  V3<T> p11, p22, r1a, r1b, r2a, r2b;
  T t;
  closest_point_on_line(a1, p0, dn, p11, t);
  closest_point_on_line(a2, p0, dn, p22, t);
  auto tangents = [&](const V3<T>& a, const V3<T>& pa, V3<T>& ra, V3<T>& rb) {
    V3<T> vv = a - pa;
    const T pdist = normalize_or_zero(vv, vv);
    const T sin_theta = radius / pdist;
    T dist = radius * sin_theta;
    const V3<T> pp = pa + dist * vv;
    dist = sqrt(r2 - dist * dist);
    const V3<T> uu = dnT.cross(vv);
    ra = pp + dist * uu;
    rb = pp - dist * uu;
    return pdist;
  };
  const T p11_dist = tangents(a1, p11, r1a, r1b);
  const T p22_dist = tangents(a2, p22, r2a, r2b);

  if (constrained) {
    if (dsign(a1[axis]) == sign || dsign(a2[axis]) == sign) {
      if ((near12 - near00).squaredNorm() < r2 && t12 > 0.0 && t12 < 1.0) code = kMandatoryWrap;
      else if (dsign(a1[axis]) != dsign(a2[axis]) && dsign(near12[axis]) != sign) code = kWrapped;
      else return kNoWrap;
    }
    const V3<T> r1am = r1a - p11, r1bm = r1b - p11, r2am = r2a - p22, r2bm = r2b - p22;
    const T alpha = acos(r1am.dot(r2bm) / (r1am.norm() * r2bm.norm()));
    const T beta = acos(r1bm.dot(r2am) / (r1bm.norm() * r2am.norm()));
    const bool r1a_in = dsign(r1a[axis]) == sign, r1b_in = dsign(r1b[axis]) == sign;
    if (r1a_in && r1b_in) {
      if (dsign(r2a[axis]) == sign) {
        w.r1 = r1b; w.r2 = r2a; far_side = !(alpha > beta);
      } else {
        w.r1 = r1a; w.r2 = r2b; far_side = alpha > beta;
      }
    } else if (r1a_in && !r1b_in) {
      w.r1 = r1a; w.r2 = r2b; far_side = alpha > beta;
    } else if (!r1a_in && r1b_in) {
      w.r1 = r1b; w.r2 = r2a; far_side = !(alpha > beta);
    } else {
      if (dsign(r2a[axis]) == sign) {
        w.r1 = r1b; w.r2 = r2a; far_side = !(alpha > beta);
      } else if (dsign(r2b[axis]) == sign) {
        w.r1 = r1a; w.r2 = r2b; far_side = alpha > beta;
      } else if (alpha > beta) {
        w.r1 = r1a; w.r2 = r2b; far_side = true;
      } else {
        w.r1 = r1b; w.r2 = r2a; far_side = true;
      }
    }
    const V3<T> sum_musc = (w.r1 - a1) + (w.r2 - a2);
    const V3<T> sum_r = (w.r1 - p11) + (w.r2 - p22);
    if (sum_r.dot(sum_musc) < 0.0) long_wrap = true;
  } else {
    V3<T> r1am = r1a - p11, r1bm = r1b - p11, r2am = r2a - p22, r2bm = r2b - p22;
    normalize_or_zero(r1am, r1am);
    normalize_or_zero(r1bm, r1bm);
    normalize_or_zero(r2am, r2am);
    normalize_or_zero(r2bm, r2bm);
    const T d1 = r1am.dot(r2am), d2 = r1am.dot(r2bm), d3 = r1bm.dot(r2am), d4 = r1bm.dot(r2bm);
    if (d1 > d2 && d1 > d3 && d1 > d4) { w.r1 = r1a; w.r2 = r2a; }
    else if (d2 > d3 && d2 > d4) { w.r1 = r1a; w.r2 = r2b; }
    else if (d3 > d4) { w.r1 = r1b; w.r2 = r2a; }
    else { w.r1 = r1b; w.r2 = r2b; }
  }

  // the apex: where the plane through both ends touches the cylinder on the wrapping side
  const T tmid = p11_dist / (p11_dist + p22_dist);
  const V3<T> mpt = a1 + tmid * (a2 - a1);
  V3<T> axispt;
  closest_point_on_line(mpt, p0, dn, axispt, t);
  V3<T> l1 = a1 - axispt, l2 = a2 - axispt;
  normalize_or_zero(l1, l1);
  normalize_or_zero(l2, l2);
  V3<T> plane_normal = l1.cross(l2).normalized();
  normalize_or_zero(plane_normal, plane_normal);
  V3<T> vert1 = dnT.cross(plane_normal), vert2 = plane_normal.cross(dnT);
  normalize_or_zero(vert1, vert1);
  normalize_or_zero(vert2, vert2);
  const V3<T> apex1 = axispt + radius * vert1, apex2 = axispt + radius * vert2;
  const T dist1 = (mpt - apex1).squaredNorm(), dist2 = (mpt - apex2).squaredNorm();
  const V3<T> apex = far_side ? (dist1 < dist2 ? apex2 : apex1) : (dist1 < dist2 ? apex1 : apex2);

  // slide the tangent points along the axis into the plane through both ends and the apex
  V3<T> uu = a1 - apex, vv = a2 - apex;
  normalize_or_zero(uu, uu);
  normalize_or_zero(vv, vv);
  plane_normal = uu.cross(vv).normalized();
  const T d = -a1.dot(plane_normal);
  const V3<T> s1a = w.r1 - 10.0 * dnT, s2a = w.r2 - 10.0 * dnT, s1b = w.r1 + 10.0 * dnT, s2b = w.r2 + 10.0 * dnT;
  V3<T> r1p, r2p, tmp;
  const bool r1_inter = intersect_segment_plane(s1a, s1b, plane_normal, d, r1p);
  const bool r2_inter = intersect_segment_plane(s2a, s2b, plane_normal, d, r2p);
  if (r1_inter) {
    closest_point_on_line(r1p, p11, p22, tmp, t);
    if ((tmp - p22).squaredNorm() < (p11 - p22).squaredNorm()) w.r1 = r1p;
  }
  if (r2_inter) {
    closest_point_on_line(r2p, p11, p22, tmp, t);
    if ((tmp - p11).squaredNorm() < (p22 - p11).squaredNorm()) w.r2 = r2p;
  }

  // both tangent points beyond the cylinder's ends: no wrap
  const double half = wo.length / 2.0;
  if ((w.r1[2] < -half || w.r1[2] > half) && (w.r2[2] < -half || w.r2[2] > half)) return kNoWrap;

  make_spiral_path(radius, a1, a2, long_wrap, single_wrap, w);
  return code;
}

// ---- WrapEllipsoid (OpenSim/Simulation/Wrap/WrapEllipsoid.cpp) -----------------------------

constexpr double kRoundoff = 0.0000000000002;
template <class A, class B>
bool equal_within_error(const A& a, const B& b) { return abs(val(a) - val(b)) <= kRoundoff; }
template <class T>
T sqr(const T& x) { return x * x; }

// The root t of f(t, p) = 0 found in double (fp = df/dt there), as a scalar T: for dual numbers,
// value t and derivative -(df/dp dp) / fp by the implicit function theorem, where f_of(t) is f at
// t with the dual inputs p (so its derivative part is df/dp dp). No Newton iterates are
// differentiated, so the derivative is that of the converged root.
template <class T, class F>
T implicit_root(double t, double fp, F&& f_of) {
  if constexpr (std::is_same_v<T, double>) {
    return t;
  } else {
    const T f = f_of(t);
    T r(t);
    r.v = -f.v / fp;
    return r;
  }
}

// WrapEllipsoid::closestPointToEllipse: the point (x, y) of the ellipse (a, b) nearest (u, v)
template <class T>
T closest_point_to_ellipse(double a, double b, const T& u, const T& v, T* x, T* y) {
  const double a2 = a * a, b2 = b * b;
  const T u2 = u * u, v2 = v * v;
  const T a2u2 = a2 * u2, b2v2 = b2 * v2;
  const bool near_x = equal_within_error(0.0, u), near_y = equal_within_error(0.0, v);
  if (near_x && near_y) {
    if (a < b) {
      *x = T(u < 0.0 ? -a : a);
      *y = v;
      return T(a);
    }
    *x = u;
    *y = T(v < 0.0 ? -b : b);
    return T(b);
  }
  if (near_x) {
    if (a >= b || abs(v) >= b - a2 / b) {
      *x = u;
      *y = T(v >= 0 ? b : -b);
      return abs(*y - v);
    }
    *y = b2 * v / (b2 - a2);
    const T dy = *y - v, ydb = *y / b;
    *x = a * sqrt(abs(1.0 - ydb * ydb));
    return sqrt(*x * *x + dy * dy);
  }
  if (near_y) {
    if (b >= a || abs(u) >= a - b2 / a) {
      *x = T(u >= 0 ? a : -a);
      *y = v;
      return abs(*x - u);
    }
    *x = a2 * u / (a2 - b2);
    const T dx = *x - u, xda = *x / a;
    *y = b * sqrt(abs(1.0 - xda * xda));
    return sqrt(dx * dx + *y * *y);
  }
  // Newton on the root t of P^2 Q^2 - a^2 u^2 Q^2 - b^2 v^2 P^2 (P = t + a^2, Q = t + b^2), in
  // double; a dual t gets the implicit derivative at that t, -(df/d(u, v)) / (df/dt)
  const double ud = val(u), vd = val(v);
  double t;
  if ((ud / a) * (ud / a) + (vd / b) * (vd / b) < 1.0) t = 0.0;
  else t = std::max(a, b) * std::sqrt(ud * ud + vd * vd);
  double t_eval = t, fp = 1.0;
  for (int i = 0; i < 64; ++i) {
    t_eval = t;
    const double P = t + a2, P2 = P * P, Q = t + b2, Q2 = Q * Q;
    const double a2u2d = a2 * (ud * ud), b2v2d = b2 * (vd * vd);
    const double f = P2 * Q2 - a2u2d * Q2 - b2v2d * P2;
    fp = 2.0 * (P * Q * (P + Q) - a2u2d * Q - b2v2d * P);
    if (std::abs(f) < 1e-09) break;
    t -= f / fp;
  }
  const T tt = implicit_root<T>(t_eval, fp, [&](double tv) {
    const double P2 = sqr(tv + a2), Q2 = sqr(tv + b2);
    return P2 * Q2 - a2u2 * Q2 - b2v2 * P2;
  });
  *x = a2 * u / (tt + a2);
  *y = b2 * v / (tt + b2);
  const T dx = *x - u, dy = *y - v;
  return sqrt(dx * dx + dy * dy);
}

// findClosestPoint's Newton on the root t of P^2 Q^2 R^2 - a^2 u^2 Q^2 R^2 - b^2 v^2 P^2 R^2
// - c^2 w^2 P^2 Q^2 (P = t + a^2, Q = t + b^2, R = t + c^2), from OpenSim's start; t and
// fp = df/dt at the root, false when 64 steps do not bring |f| below 1e-9
bool ellipsoid_closest_root(double a, double b, double c, double u, double v, double w, double& t, double& fp) {
  const double a2 = a * a, b2 = b * b, c2 = c * c;
  const double a2u2 = a2 * u * u, b2v2 = b2 * v * v, c2w2 = c2 * w * w;
  if ((u / a) * (u / a) + (v / b) * (v / b) + (w / c) * (w / c) < 1.0) t = 0.0;
  else t = std::max(a, std::max(b, c)) * std::sqrt(u * u + v * v + w * w);
  for (int i = 0; i < 64; ++i) {
    const double P = t + a2, P2 = P * P, Q = t + b2, Q2 = Q * Q, R = t + c2, R2 = R * R;
    const double f = P2 * Q2 * R2 - a2u2 * Q2 * R2 - b2v2 * P2 * R2 - c2w2 * P2 * Q2;
    const double PQ = P * Q, PR = P * R, QR = Q * R, PQR = P * Q * R;
    fp = 2.0 * (PQR * (QR + PR + PQ) - a2u2 * QR * (Q + R) - b2v2 * PR * (P + R) - c2w2 * PQ * (P + Q));
    if (std::abs(f) < 1e-09) return true;
    t -= f / fp;
  }
  return false;
}

// WrapEllipsoid::findClosestPoint; `dims` the object's unnormalized radii (special-case choice)
template <class T>
T find_closest_point(const Vec3& dims, double a, double b, double c, const T& u, const T& v, const T& w, T* x, T* y,
                     T* z, int special = -1) {
  if (special < 0) {
    const T uvw[3] = {u, v, w};
    double min_sum = std::numeric_limits<double>::infinity();
    for (int i = 0; i < 3; ++i) {
      if (!equal_within_error(0.0, uvw[i])) continue;
      double sum = 0;
      for (int j = 0; j < 3; ++j)
        if (j != i) sum += dims[j];
      if (min_sum > sum) {
        special = i;
        min_sum = sum;
      }
    }
  }
  if (special == 0) {
    *x = u;
    return closest_point_to_ellipse(b, c, v, w, y, z);
  }
  if (special == 1) {
    *y = v;
    return closest_point_to_ellipse(c, a, w, u, z, x);
  }
  if (special == 2) {
    *z = w;
    return closest_point_to_ellipse(a, b, u, v, x, y);
  }
  const double a2 = a * a, b2 = b * b, c2 = c * c;
  const T a2u2 = a2 * u * u, b2v2 = b2 * v * v, c2w2 = c2 * w * w;
  double t, fp;
  if (!ellipsoid_closest_root(a, b, c, val(u), val(v), val(w), t, fp)) return T(-1.0);
  // the root t in double; a dual t gets the implicit derivative -(df/d(u, v, w)) / (df/dt)
  const T tt = implicit_root<T>(t, fp, [&](double tv) {
    const double P2 = sqr(tv + a2), Q2 = sqr(tv + b2), R2 = sqr(tv + c2);
    return P2 * Q2 * R2 - a2u2 * Q2 * R2 - b2v2 * P2 * R2 - c2w2 * P2 * Q2;
  });
  *x = a2 * u / (tt + a2);
  *y = b2 * v / (tt + b2);
  *z = c2 * w / (tt + c2);
  const T dx = *x - u, dy = *y - v, dz = *z - w;
  return sqrt(dx * dx + dy * dy + dz * dz);
}

// WrapEllipsoid::calcTangentPoint: slides r1 within the plane (vs, vs4) until the line from p1
// touches the ellipsoid there (a damped Gauss-Newton on four residuals)
template <class T>
void calc_tangent_point(const T& p1e, V3<T>& r1, const V3<T>& p1, const Vec3& m, const Vec3& a, const V3<T>& vs,
                        const T& vs4) {
  constexpr double kTiny = 0.00000001;
  if (abs(p1e) < 0.0001) {
    r1 = p1;
    return;
  }
  V3<T> nr1;
  T ee[4], v[4], vt[4] = {T(0.0), T(0.0), T(0.0), T(0.0)}, diag[4];
  double alpha = 0.01;
  auto residuals = [&](const T& d1) {
    for (int i = 0; i < 3; ++i) nr1[i] = 2.0 * (r1[i] - m[i]) / sqr(a[i]);
    ee[0] = vs.dot(r1) + vs4;
    ee[1] = T(-1.0);
    for (int i = 0; i < 3; ++i) ee[1] += sqr((r1[i] - m[i]) / a[i]);
    ee[2] = nr1.dot(r1) + d1;
    ee[3] = nr1.dot(p1) + d1;
    return sqr(ee[0]) + sqr(ee[1]) + sqr(ee[2]) + sqr(ee[3]);
  };
  for (int i = 0; i < 3; ++i) nr1[i] = 2.0 * (r1[i] - m[i]) / sqr(a[i]);
  T d1 = -nr1.dot(r1);
  T ssqo = residuals(d1), ssq = ssqo;
  int nit = 0;
  while (ssq > kTiny && nit < 50) {
    ++nit;
    Eigen::Matrix<T, 4, 4> dedth;
    for (int i = 0; i < 3; ++i) {
      dedth(i, 0) = vs[i];
      dedth(i, 1) = 2.0 * (r1[i] - m[i]) / sqr(a[i]);
      dedth(i, 2) = 2.0 * (2.0 * r1[i] - m[i]) / sqr(a[i]);
      dedth(i, 3) = 2.0 * p1[i] / sqr(a[i]);
    }
    dedth(3, 0) = T(0.0);
    dedth(3, 1) = T(0.0);
    dedth(3, 2) = T(1.0);
    dedth(3, 3) = T(1.0);
    V3<T> p1r1 = p1 - r1, p1m = p1 - m.cast<T>();
    normalize_or_zero(p1r1, p1r1);
    normalize_or_zero(p1m, p1m);
    const T pcos = p1r1.dot(p1m);
    const T dd = pcos > 0.1 ? 1.0 - pow(pcos, 100) : T(1.0);
    for (int i = 0; i < 4; ++i) {
      v[i] = T(0.0);
      for (int j = 0; j < 4; ++j) v[i] -= dedth(i, j) * ee[j];
    }
    Eigen::Matrix<T, 4, 4> dedth2 = dedth * dedth.transpose();
    for (int i = 0; i < 4; ++i) diag[i] = dedth2(i, i);
    int nit2 = 0;
    while (ssq >= ssqo && nit2 < 1000) {
      for (int i = 0; i < 4; ++i) dedth2(i, i) = diag[i] * (1.0 + alpha);
      const Eigen::Matrix<T, 4, 4> inv = dedth2.inverse();
      for (int i = 0; i < 4; ++i) {
        vt[i] = T(0.0);
        for (int j = 0; j < 4; ++j) vt[i] += dd * inv(i, j) * v[j] / 16.0;
      }
      for (int i = 0; i < 3; ++i) r1[i] += vt[i];
      d1 += vt[3];
      ssqo = ssq;
      ssq = residuals(d1);
      alpha *= 4.0;
      ++nit2;
    }
    alpha /= 8.0;
    double fakt = 0.5;
    nit2 = 0;
    while (ssq <= ssqo && nit2 < 1000) {
      fakt *= 2.0;
      for (int i = 0; i < 3; ++i) r1[i] += vt[i] * fakt;
      d1 += vt[3] * fakt;
      ssqo = ssq;
      ssq = residuals(d1);
      ++nit2;
    }
    for (int i = 0; i < 3; ++i) r1[i] -= vt[i] * fakt;
    d1 -= vt[3] * fakt;
    ssq = residuals(d1);
    ssqo = ssq;
  }
}

// WrapEllipsoid::CalcDistanceOnEllipsoid: the surface path from r1 to r2 in the plane (vs, vs4),
// sampled at about 1 mm; its polyline length (normalized units)
template <class T>
T calc_distance_on_ellipsoid(const V3<T>& r1, const V3<T>& r2, const Vec3& m, const Vec3& a, const V3<T>& vs,
                             const T& vs4, bool far_side, double factor, std::vector<V3<T>>& pts) {
  const double seg = 0.001;
  const T len = (r1 - r2).norm() / factor;
  pts.clear();
  if (len < seg) {
    pts.push_back(r1);
    pts.push_back(r2);
    return len * factor;
  }
  int nseg = static_cast<int>(val(len) / seg);
  if (nseg <= 0) return len;
  if (nseg > 499) nseg = 499;
  const int interior = nseg - 1;
  int imax = 0;
  for (int i = 1; i < 3; ++i)
    if (abs(vs[i]) > abs(vs[imax])) imax = i;
  V3<T> u = V3<T>::Zero();
  u[imax] = T(1.0);
  const T mu = (-vs.dot(m.cast<T>()) - vs4) / vs.dot(u);
  const V3<T> a0 = m.cast<T>() + mu * u;
  V3<T> ar1 = r1 - a0, ar2 = r2 - a0;
  normalize_or_zero(ar1, ar1);
  normalize_or_zero(ar2, ar2);
  const T phi0 = acos(ar1.dot(ar2));
  const double ns = nseg;
  const T dphi = far_side ? T(-(2 * M_PI - phi0) / ns) : T(phi0 / ns);
  V3<T> vsz = ar1.cross(ar2);
  normalize_or_zero(vsz, vsz);
  const V3<T> vsy = vsz.cross(ar1);
  pts.push_back(r1);
  for (int i = 0; i < interior; ++i) {
    const T phi = static_cast<double>(i + 1) * dphi;
    // r = R0 * Rphi * ux with R0 = [ar1 vsy vsz]
    const V3<T> r = cos(phi) * ar1 + sin(phi) * vsy;
    V3<T> f1, f2;
    for (int j = 0; j < 3; ++j) {
      f1[j] = r[j] / a[j];
      f2[j] = (a0[j] - m[j]) / a[j];
    }
    const T aa = f1.dot(f1), bb = 2.0 * f1.dot(f2), cc = f2.dot(f2) - 1.0;
    const T mu3 = (-bb + sqrt(sqr(bb) - 4.0 * aa * cc)) / (2.0 * aa);
    pts.push_back(a0 + mu3 * r);
  }
  pts.push_back(r2);
  T length(0.0);
  for (int i = 0; i < nseg; ++i) length += (pts[i + 1] - pts[i]).norm();
  return length;
}

// find_closest_point's general case in double, with the derivative of the closest point with
// respect to the query point s, J = d cp / d s (the implicit function theorem on the root t);
// false where find_closest_point takes a special case (a coordinate of s at 0) or its Newton
// does not converge, which the caller then differentiates by dual numbers.
bool closest_point_with_jacobian(double a, double b, double c, const Vec3& s, Vec3& cp, Mat3& J) {
  for (int i = 0; i < 3; ++i)
    if (equal_within_error(0.0, s[i])) return false;
  const double u = s[0], v = s[1], w = s[2];
  double t, fp;
  if (!ellipsoid_closest_root(a, b, c, u, v, w, t, fp)) return false;
  const double a2 = a * a, b2 = b * b, c2 = c * c;
  const double P = t + a2, Q = t + b2, R = t + c2, P2 = P * P, Q2 = Q * Q, R2 = R * R;
  cp = Vec3(a2 * u / P, b2 * v / Q, c2 * w / R);
  const Vec3 dt = -Vec3(-2.0 * a2 * u * Q2 * R2, -2.0 * b2 * v * P2 * R2, -2.0 * c2 * w * P2 * Q2) / fp;
  const Vec3 D(P, Q, R);
  J = Vec3(a2 / P, b2 / Q, c2 / R).asDiagonal();
  for (int r = 0; r < 3; ++r) J.row(r) -= (cp[r] / D[r]) * dt.transpose();
  return true;
}

// WrapEllipsoid::wrapLine's fan in double: the sum of the unit vectors from the points
// s_i = r1 + t_i r1r2 (t_i = i / samples, 0 < i < samples - 1) to their closest points on the
// ellipsoid, and the two parts of its derivative, A = sum G_i and B = sum t_i G_i with
// G_i = d(unit vector)/ds, so that d(sum) = A dr1 + B dr1r2. `c` holds the previous closest
// point, which OpenSim keeps where a closest-point solve fails. The last few fans are kept per
// thread: the path's double pass and its dual-number pass (path_length_gradient) ask for the
// same fan, and its 298 closest-point solves are then done once.
void fan_in_double(const Vec3& dims, const Vec3& a, const Vec3& r1, const Vec3& r1r2, int samples, Vec3& c, Vec3& sum,
                   Mat3& A, Mat3& B) {
  struct Memo {
    Vec3 dims, r1, r1r2, c_in, c_out, sum;
    Mat3 A, B;
    int samples = -1;
  };
  thread_local std::array<Memo, 8> memo;
  thread_local std::size_t next = 0;
  // the dual-number pass's value parts equal the double pass's to round-off, not bit for bit
  auto same = [](const Vec3& x, const Vec3& y) { return ((x - y).array().abs() <= 1e-12 * (1.0 + y.array().abs())).all(); };
  for (const Memo& m : memo)
    if (m.samples == samples && m.dims == dims && same(r1, m.r1) && same(r1r2, m.r1r2) && same(c, m.c_in)) {
      c = m.c_out;
      sum = m.sum;
      A = m.A;
      B = m.B;
      return;
    }
  Memo& m = memo[next++ % memo.size()];
  m.samples = -1;
  m.dims = dims;
  m.r1 = r1;
  m.r1r2 = r1r2;
  m.c_in = c;
  using J3 = ceres::Jet<double, 3>;
  sum.setZero();
  A.setZero();
  B.setZero();
  for (int i = 1; i < samples - 1; ++i) {
    const double tt = static_cast<double>(i) / samples;
    const Vec3 sd = r1 + tt * r1r2;
    Vec3 cp;
    Mat3 Jc, G = Mat3::Zero();
    if (closest_point_with_jacobian(a[0], a[1], a[2], sd, cp, Jc)) {
      // the unit vector v = d / |d|, d = cp - s: dv = (I - v v^T) / |d| (Jc - I) ds
      c = cp;
      const Vec3 d = cp - sd;
      const double n = d.norm();
      if (n >= kEps) {
        const Vec3 v = d / n;
        sum += v;
        G = (Mat3::Identity() - v * v.transpose()) / n * (Jc - Mat3::Identity());
      }
    } else {
      J3 cj[3] = {J3(c[0]), J3(c[1]), J3(c[2])};
      const J3 sj[3] = {J3(sd[0], 0), J3(sd[1], 1), J3(sd[2], 2)};
      find_closest_point(dims, a[0], a[1], a[2], sj[0], sj[1], sj[2], &cj[0], &cj[1], &cj[2]);
      V3<J3> v(cj[0] - sj[0], cj[1] - sj[1], cj[2] - sj[2]);
      normalize_or_zero(v, v);
      for (int r = 0; r < 3; ++r) {
        c[r] = cj[r].a;
        sum[r] += v[r].a;
        G.row(r) = v[r].v.transpose();
      }
    }
    A += G;
    B += tt * G;
  }
  m.c_out = c;
  m.sum = sum;
  m.A = A;
  m.B = B;
  m.samples = samples;
}

// the fan's sum in scalar T; for dual numbers with its derivative A dr1 + B dr1r2
template <class T>
V3<T> fan_sum(const Vec3& dims, const Vec3& a, const V3<T>& r1, const V3<T>& r1r2, int samples, T (&c)[3]) {
  Vec3 r1d, dd, cd, sum;
  for (int k = 0; k < 3; ++k) r1d[k] = val(r1[k]), dd[k] = val(r1r2[k]), cd[k] = val(c[k]);
  Mat3 A, B;
  fan_in_double(dims, a, r1d, dd, samples, cd, sum, A, B);
  for (int k = 0; k < 3; ++k) c[k] = T(cd[k]);
  if constexpr (std::is_same_v<T, double>) {
    return sum;
  } else {
    V3<T> out;
    for (int r = 0; r < 3; ++r) {
      out[r] = T(sum[r]);
      for (int k = 0; k < 3; ++k) out[r].v += A(r, k) * r1[k].v + B(r, k) * r1r2[k].v;
    }
    return out;
  }
}

// WrapEllipsoid::wrapLine in the ellipsoid's frame
template <class T>
int wrap_ellipsoid(const WrapObject& wo, const std::string& method, const V3<T>& point1, const V3<T>& point2,
                   WrapOut<T>& w) {
  constexpr double kMuBlendMin = 0.7073, kMuBlendMax = 0.9, kSvBoundaryBlend = 0.3;
  constexpr int kFanSamples = 300;
  const bool hybrid = method == "hybrid", axial = method == "axial";
  int axis, sign;
  quadrant_of(wo.quadrant, axis, sign);
  const Vec3& dims = wo.dimensions;
  const double factor = 3.0 / dims.sum();
  const V3<T> p1 = point1 * factor, p2 = point2 * factor;
  const Vec3 m = Vec3::Zero(), a = dims * factor;
  T p1e(-1.0), p2e(-1.0);
  for (int i = 0; i < 3; ++i) {
    p1e += sqr((p1[i] - m[i]) / a[i]);
    p2e += sqr((p2[i] - m[i]) / a[i]);
  }
  if (p1e < -0.0001 || p2e < -0.0001) return kInsideRadius;
  const V3<T> p1p2 = p1 - p2;
  V3<T> p1m = p1 - m.cast<T>(), p2m = p2 - m.cast<T>();
  normalize_or_zero(p1m, p1m);
  normalize_or_zero(p2m, p2m);
  if (abs(p1m.dot(p2m) - 1.0) < 0.0001) return kNoWrap;
  V3<T> f1, f2;
  for (int i = 0; i < 3; ++i) {
    f1[i] = p1p2[i] / a[i];
    f2[i] = (p2[i] - m[i]) / a[i];
  }
  const T aa = f1.dot(f1), bb = 2.0 * f1.dot(f2), cc = f2.dot(f2) - 1.0;
  const T disc = sqr(bb) - 4.0 * aa * cc;
  if (disc < 0.0) return kNoWrap;
  const T l1 = (-bb + sqrt(disc)) / (2.0 * aa), l2 = (-bb - sqrt(disc)) / (2.0 * aa);
  if (!(0.0 < l1 && l1 < 1.0) || !(0.0 < l2 && l2 < 1.0)) return kNoWrap;
  V3<T> r1 = p2 + l1 * p1p2, r2 = p2 + l2 * p1p2;
  const V3<T> r1r2 = r2 - r1;
  V3<T> mu;
  normalize_or_zero(p1p2, mu);
  T t_sv[3][3], t_c1[3][3], t[3];
  for (int i = 0; i < 3; ++i) {
    mu[i] = abs(mu[i]);
    t[i] = (m[i] - r1[i]) / r1r2[i];
    for (int j = 0; j < 3; ++j) t_sv[i][j] = r1[j] + t[i] * r1r2[j];
    find_closest_point(dims, a[0], a[1], a[2], t_sv[i][0], t_sv[i][1], t_sv[i][2], &t_c1[i][0], &t_c1[i][1],
                       &t_c1[i][2], i);
  }
  int best = 0;
  for (int i = 1; i < 3; ++i)
    if (mu[i] > mu[best]) best = i;
  V3<T> c1 = V3<T>::Zero(), sv = V3<T>::Zero();
  T fan_weight(-std::numeric_limits<double>::infinity());
  if (hybrid || axial) {
    if (hybrid && mu[best] > kMuBlendMin) {
      T s(1.0);
      if (t[best] < 0.0 || t[best] > 1.0) s = T(0.0);
      else if (t[best] < kSvBoundaryBlend) s = t[best] / kSvBoundaryBlend;
      else if (t[best] > 1.0 - kSvBoundaryBlend) s = (1.0 - t[best]) / kSvBoundaryBlend;
      if (s < 1.0) mu[best] = kMuBlendMin + s * (mu[best] - kMuBlendMin);
    }
    if (axial || mu[best] > kMuBlendMin)
      for (int i = 0; i < 3; ++i) {
        c1[i] = t_c1[best][i];
        sv[i] = t_sv[best][i];
      }
    if (hybrid && mu[best] < kMuBlendMax) {
      for (int i = 0; i < 3; ++i) t_sv[2][i] = r1[i] + 0.5 * r1r2[i];
      V3<T> v_sum = fan_sum(dims, a, r1, r1r2, kFanSamples, t_c1[0]);
      normalize_or_zero(v_sum, v_sum);
      for (int i = 0; i < 3; ++i) t_c1[0][i] = t_sv[2][i] + v_sum[i];
      if (mu[best] <= kMuBlendMin) {
        find_closest_point(dims, a[0], a[1], a[2], t_c1[0][0], t_c1[0][1], t_c1[0][2], &c1[0], &c1[1], &c1[2]);
        for (int i = 0; i < 3; ++i) sv[i] = t_sv[2][i];
        fan_weight = T(1.0);
      } else {
        const T tt = (mu[best] - kMuBlendMin) / (kMuBlendMax - kMuBlendMin), omt = 1.0 - tt;
        find_closest_point(dims, a[0], a[1], a[2], t_c1[0][0], t_c1[0][1], t_c1[0][2], &t_c1[1][0], &t_c1[1][1],
                           &t_c1[1][2]);
        for (int i = 0; i < 3; ++i) {
          t_c1[2][i] = tt * c1[i] + omt * t_c1[1][i];
          sv[i] = tt * sv[i] + omt * t_sv[2][i];
        }
        find_closest_point(dims, a[0], a[1], a[2], t_c1[2][0], t_c1[2][1], t_c1[2][2], &c1[0], &c1[1], &c1[2]);
        fan_weight = omt;
      }
    }
  } else {  // midpoint
    sv = r1 + 0.5 * (r2 - r1);
    find_closest_point(dims, a[0], a[1], a[2], sv[0], sv[1], sv[2], &c1[0], &c1[1], &c1[2]);
  }
  bool use_c1 = true;
  if (axial) use_c1 = t[best] > 0.0 && t[best] < 1.0;
  if (use_c1) r1 = r2 = c1;
  if (sign != 0) {
    const T dist = c1[axis] - m[axis];
    if (dsign(dist) != sign) {
      const V3<T> orig_c1 = c1;
      c1[axis] = -c1[axis];
      r1 = r2 = c1;
      if (equal_within_error(fan_weight, -std::numeric_limits<double>::infinity()))
        fan_weight = 1.0 - (mu[best] - kMuBlendMin) / (kMuBlendMax - kMuBlendMin);
      if (fan_weight > 1.0) fan_weight = T(1.0);
      if (fan_weight > 0.0) {
        const T bisection = (orig_c1[axis] + c1[axis]) / 2.0;
        c1[axis] = c1[axis] + fan_weight * (bisection - c1[axis]);
        const V3<T> tc1 = c1;
        find_closest_point(dims, a[0], a[1], a[2], tc1[0], tc1[1], tc1[2], &c1[0], &c1[1], &c1[2]);
      }
    }
  }
  const V3<T> p1c1 = p1 - c1;
  V3<T> vs = p1p2.cross(p1c1);
  normalize_or_zero(vs, vs);
  const T vs4 = -vs.dot(c1);
  calc_tangent_point(p1e, r1, p1, m, a, vs, vs4);
  calc_tangent_point(p2e, r2, p2, m, a, vs, vs4);
  bool far_side = false;
  std::vector<V3<T>> pts;
  T length = calc_distance_on_ellipsoid(r1, r2, m, a, vs, vs4, far_side, factor, pts);
  if (sign != 0 && pts.size() > 2 && !far_side) {
    V3<T> r1p1 = p1 - r1, r1w1 = pts[1] - r1, r2p2 = p2 - r2, r2w2 = pts[pts.size() - 2] - r2;
    normalize_or_zero(r1p1, r1p1);
    normalize_or_zero(r1w1, r1w1);
    normalize_or_zero(r2p2, r2p2);
    normalize_or_zero(r2w2, r2w2);
    if (r1p1.dot(r1w1) > 0.0 || r2p2.dot(r2w2) > 0.0) {
      far_side = true;
      length = calc_distance_on_ellipsoid(r1, r2, m, a, vs, vs4, far_side, factor, pts);
    }
  }
  w.length = length / factor;
  w.r1 = r1 / factor;
  w.r2 = r2 / factor;
  return kMandatoryWrap;
}

// WrapSphere::wrapLine in the sphere's frame (centre at the origin). As in OpenSim, a path wraps
// only when its straight segment enters the sphere; a quadrant then picks the side the path goes
// round (the tangent points whose sum points along the quadrant axis), and a "far side" wrap
// reports the surface length -(2 pi - angle) r, negative, as WrapSphere.cpp does.
template <class T>
int wrap_sphere(const WrapObject& wo, const V3<T>& a1, const V3<T>& a2, WrapOut<T>& w) {
  const double radius = wo.radius;
  int axis, sign;
  quadrant_of(wo.quadrant, axis, sign);
  int code = kWrapped;
  bool far_side = false;
  if (a1.norm() < radius || a2.norm() < radius) return kInsideRadius;

  // the segment's intersections with the sphere
  const V3<T> ri = a1 - a2, mp = -a2;
  const T aa = ri.dot(ri), bb = -2.0 * mp.dot(ri), cc = mp.dot(mp) - radius * radius;
  const T disc = bb * bb - 4.0 * aa * cc;
  if (disc < 0.0) return kNoWrap;
  const T l1 = (-bb + sqrt(disc)) / (2.0 * aa), l2 = (-bb - sqrt(disc)) / (2.0 * aa);
  if (!(0.0 < l1 && l1 < 1.0) || !(0.0 < l2 && l2 < 1.0)) return kNoWrap;
  if (l1 < l2) return kNoWrap;

  V3<T> p1p2, np2;
  normalize_or_zero(V3<T>(a1 - a2), p1p2);
  normalize_or_zero(a2, np2);
  const V3<T> hp2 = p1p2.cross(np2);
  // OpenSim reuses the previous wrap's tangent points when the line passes (within 1e-5) through
  // the centre; without that history the plane of the wrap is undefined: no wrap.
  if (hp2.norm() < 0.00001) return kNoWrap;
  V3<T> n;
  normalize_or_zero(hp2, n);

  // tangent point candidates: from each end, the lines at asin(r/|a|) to the centre direction
  auto tangents = [&](const V3<T>& a, V3<T>& ra, V3<T>& rb) {
    V3<T> y;
    normalize_or_zero(V3<T>(-a), y);
    const V3<T> z = n.cross(y);
    const T ang = asin(radius / a.norm()), c = cos(ang), s = sin(ang);
    const T reach = a.norm() * cos(ang);
    ra = a + (c * y - s * z) * reach;
    rb = a + (c * y + s * z) * reach;
  };
  V3<T> r1a, r1b, r2a, r2b;
  tangents(a1, r1a, r1b);
  tangents(a2, r2a, r2b);
  V3<T> r1am, r1bm, r2am, r2bm;
  normalize_or_zero(r1a, r1am);
  normalize_or_zero(r1b, r1bm);
  normalize_or_zero(r2a, r2am);
  normalize_or_zero(r2b, r2bm);
  V3<T> r11, r22;  // the alternatives
  {
    const T j1 = r1am.dot(r2am), j2 = r1am.dot(r2bm), j3 = r1bm.dot(r2am), j4 = r1bm.dot(r2bm);
    if (j1 > j2 && j1 > j3 && j1 > j4) { w.r1 = r1a; w.r2 = r2a; r11 = r1b; r22 = r2b; }
    else if (j2 > j3 && j2 > j4) { w.r1 = r1a; w.r2 = r2b; r11 = r1b; r22 = r2a; }
    else if (j3 > j4) { w.r1 = r1b; w.r2 = r2a; r11 = r1a; r22 = r2b; }
    else { w.r1 = r1b; w.r2 = r2b; r11 = r1a; r22 = r2a; }
  }

  if (sign != 0) {
    if (dsign(a1[axis]) == sign || dsign(a2[axis]) == sign) {
      V3<T> mm;
      T tt;
      closest_point_on_line(V3<T>(V3<T>::Zero()), a1, p1p2, mm, tt);
      tt = -tt;  // p1p2 runs from a2 to a1 (tt in metres, as in OpenSim)
      if (mm.squaredNorm() < radius * radius && tt > 0.0 && tt < 1.0) code = kMandatoryWrap;
      else if (dsign(a1[axis]) != dsign(a2[axis]) && dsign(mm[axis]) != sign) code = kWrapped;
      else return kNoWrap;
    }
    if (dsign(a1[axis]) != sign || dsign(a2[axis]) != sign) {
      V3<T> wrapaxis = V3<T>::Zero();
      wrapaxis[axis] = T(sign);
      V3<T> sum_musc;
      normalize_or_zero(V3<T>(-a1 - a2), sum_musc);
      if (r1am.dot(sum_musc) > r1bm.dot(sum_musc)) { w.r1 = r1a; r11 = r1b; }
      else { w.r1 = r1b; r11 = r1a; }
      if (r2am.dot(sum_musc) > r2bm.dot(sum_musc)) { w.r2 = r2a; r22 = r2b; }
      else { w.r2 = r2b; r22 = r2a; }
      normalize_or_zero(V3<T>((w.r1 - a1) + (w.r2 - a2)), sum_musc);
      if (sum_musc.dot(wrapaxis) < 0.0) {
        w.r1 = r11;
        w.r2 = r22;
      }
      sum_musc = (w.r1 - a1) + (w.r2 - a2);
      const V3<T> sum_r = w.r1 + w.r2;
      if (sum_r.dot(sum_musc) < 0.0) far_side = true;
    }
  }

  V3<T> r1n, r2n;
  normalize_or_zero(w.r1, r1n);
  normalize_or_zero(w.r2, r2n);
  T angle = acos(r1n.dot(r2n));
  if (far_side) angle = -(2 * M_PI - angle);
  w.length = radius * angle;
  return code;
}

// WrapTorus::findClosestPoint's residual (calcCircleResids): d/du of the squared distance from
// p1 + u n to the circle, written in OpenSim with 2 r where the derivative has r (kept).
template <class T>
T circle_resid(const V3<T>& p1, const V3<T>& n, double r, const T& u, T* df) {
  const T c2 = 2.0 * p1.dot(n), c3 = p1[0] * n[0] + p1[1] * n[1], c4 = n[0] * n[0] + n[1] * n[1];
  const T c5 = p1[0] * p1[0] + p1[1] * p1[1];
  const T rho = sqrt(u * u * c4 + 2.0 * c3 * u + c5);
  const T g = (2.0 * c4 * u + 2.0 * c3) / rho;
  if (df) *df = 2.0 - 2.0 * r * (2.0 * c4 / rho - 2.0 * (c4 * u + c3) * (c4 * u + c3) / (rho * rho * rho));
  return c2 + 2.0 * u - 2.0 * r * g;
}

// The root of circle_resid reached from u = 0 (OpenSim runs MINPACK's lmdif from u = 0 with
// ftol = xtol = 1e-4; this converges the same local solve to round-off): Newton steps, limited
// to lmdif's initial 0.2 step bound and halved until |resid| decreases.
template <class T>
T circle_closest_u(const V3<T>& p1, const V3<T>& n, double r) {
  T u(0.0), df(0.0);
  T f = circle_resid(p1, n, r, u, &df);
  for (int it = 0; it < 500 && isfinite(f) && abs(f) > 1e-14; ++it) {
    if (!(abs(df) > 0.0) || !isfinite(df)) break;
    T step = -f / df;
    const T bound(0.2 * std::max(1.0, val(abs(u))));
    if (abs(step) > bound) step = step > 0.0 ? bound : T(-bound);
    bool moved = false;
    for (int k = 0; k < 60; ++k, step *= 0.5) {
      T df_new(0.0);
      const T f_new = circle_resid(p1, n, r, T(u + step), &df_new);
      if (isfinite(f_new) && abs(f_new) < abs(f)) {
        u += step;
        f = f_new;
        df = df_new;
        moved = true;
        break;
      }
    }
    if (!moved) break;
  }
  return u;
}

// WrapTorus::findClosestPoint: the point of the circle of radius `radius` in z = 0 nearest the
// line p1 p2, from the two one-sided solves; false when a quadrant rules both out.
template <class T>
bool torus_closest_point(double radius, const V3<T>& p1, const V3<T>& p2, int sign, int axis, V3<T>& closest) {
  const T mag = (p2 - p1).norm();
  const V3<T> n12 = (p2 - p1) / mag, n21 = (p1 - p2) / mag;
  const V3<T> a1 = p1 + circle_closest_u(p1, n12, radius) * n12;
  const V3<T> a2 = p2 + circle_closest_u(p2, n21, radius) * n21;
  auto dist = [&](const V3<T>& x) {
    return sqrt(x.squaredNorm() + radius * radius - 2.0 * radius * hypot(x[0], x[1]));
  };
  const T d1 = dist(a1), d2 = dist(a2);
  int better;
  if (sign != 0) {
    const bool in1 = dsign(a1[axis]) == sign, in2 = dsign(a2[axis]) == sign;
    if (in1 && in2) better = d1 < d2 ? 0 : 1;
    else if (in1) better = 0;
    else if (in2) better = 1;
    else return false;
  } else {
    better = d1 < d2 ? 0 : 1;
  }
  const V3<T>& a = better == 0 ? a1 : a2;
  const T m = hypot(a[0], a[1]);
  closest = V3<T>(a[0] * radius / m, a[1] * radius / m, T(0.0));
  return isfinite(closest[0]) && isfinite(closest[1]);
}

// WrapTorus::wrapLine in the torus frame (axis z, tube centre circle of radius outer_radius in
// z = 0): a cylinder of radius inner_radius, 10000 long, tangent to that circle at the closest
// point, constrained to its "+x" side (toward the torus axis), wraps the line. OpenSim returns
// "wrapped" whatever the cylinder found; when the cylinder does not wrap, OpenSim's result holds
// the previous wrap's tangent points and a zero surface length — here: no wrap.
template <class T>
int wrap_torus(const WrapObject& wo, const V3<T>& a1, const V3<T>& a2, bool single_wrap, WrapOut<T>& w) {
  int axis, sign;
  quadrant_of(wo.quadrant, axis, sign);
  V3<T> closest;
  if (!torus_closest_point(wo.outer_radius, a1, a2, sign, axis, closest)) return kNoWrap;
  WrapObject cyl;
  cyl.type = "WrapCylinder";
  cyl.radius = wo.inner_radius;
  cyl.length = 10000.0;
  cyl.quadrant = "+x";
  closest = -closest;
  V3<T> cx;
  normalize_or_zero(closest, cx);
  const V3<T> cy(T(0.0), T(0.0), T(-1.0)), cz = cx.cross(cy);
  M3<T> R;  // torus -> cylinder (rows: the cylinder's axes in the torus frame)
  R.row(0) = cx.transpose();
  R.row(1) = cy.transpose();
  R.row(2) = cz.transpose();
  const V3<T> P = R * closest;
  const V3<T> p1 = R * a1 + P, p2 = R * a2 + P;
  WrapOut<T> wc;
  const int code = wrap_cylinder(cyl, p1, p2, single_wrap, wc);
  if (code <= 0) return kNoWrap;
  w.r1 = R.transpose() * (wc.r1 - P);
  w.r2 = R.transpose() * (wc.r2 - P);
  w.length = wc.length;
  return kWrapped;
}

bool wrap_supported(const WrapObject& wo) {
  return wo.type == "WrapCylinder" || wo.type == "WrapEllipsoid" || wo.type == "WrapSphere" || wo.type == "WrapTorus";
}

// One element of the path being wrapped: a path point, or tangent point 1/2 of a PathWrap.
struct Entry {
  int point = -1;  // index into path.points
  int wrap = -1;   // index into path.wraps (tangent points)
  int which = 0;   // 1 or 2
};

template <class T>
struct WrapSlot {
  V3<T> r1_B = V3<T>::Zero(), r2_B = V3<T>::Zero();  // in the wrap object's body
  T length = T(0.0);
};

// The path after wrapping: its elements in order and the wrap objects' tangent points.
template <class T>
struct WrappedPath {
  std::vector<Entry> entries;
  std::vector<WrapSlot<T>> slots;
  int unsupported_wraps = 0;
};

template <class T>
TransformT<T> cast_transform(const Transform& X) {
  return {X.R.cast<T>(), X.p.cast<T>()};
}

bool point_active(const PathPoint& pp, const Eigen::VectorXd& q) {
  if (pp.kind != PathPoint::Kind::Conditional || pp.coordinate < 0) return true;
  const double v = q[pp.coordinate];
  return v >= pp.range_min && v <= pp.range_max;
}

// GeometryPath::applyWrapObjects in scalar T: X_GB the bodies' poses (those of the path's points
// and wrap objects are read), p_B the path points in their bodies, active which of them are.
template <class T>
void wrap_path(const Model& model, const std::vector<TransformT<T>>& X_GB, const GeometryPath& path,
               const std::vector<char>& active, const std::vector<V3<T>>& p_B, WrappedPath<T>& out) {
  const int np = static_cast<int>(path.points.size());
  const int nw = static_cast<int>(path.wraps.size());
  std::vector<V3<T>> p_G(np);
  for (int i = 0; i < np; ++i) p_G[i] = X_GB[path.points[i].body].apply(p_B[i]);
  std::vector<Entry>& entries = out.entries;
  entries.clear();
  for (int i = 0; i < np; ++i)
    if (active[i]) entries.push_back({i, -1, 0});
  std::vector<WrapSlot<T>>& slots = out.slots;
  slots.assign(nw, WrapSlot<T>());
  out.unsupported_wraps = 0;
  if (nw == 0) return;

  auto wrap_object_of = [&](const Entry& e) { return e.wrap < 0 ? -1 : path.wraps[e.wrap].wrap_object; };
  auto entry_G = [&](const Entry& e) -> V3<T> {
    if (e.wrap < 0) return p_G[e.point];
    const WrapObject& wo = model.wrap_objects[path.wraps[e.wrap].wrap_object];
    return X_GB[wo.body].apply(e.which == 1 ? slots[e.wrap].r1_B : slots[e.wrap].r2_B);
  };
  auto path_length = [&]() {
    T len(0.0);
    for (std::size_t i = 0; i + 1 < entries.size(); ++i) {
      const Entry &a = entries[i], &b = entries[i + 1];
      if (a.wrap >= 0 && b.wrap >= 0 && wrap_object_of(a) == wrap_object_of(b)) len += slots[b.wrap].length;
      else len += (entry_G(a) - entry_G(b)).norm();
    }
    return len;
  };

  std::vector<int> result(nw, 0), order(nw);
  for (int i = 0; i < nw; ++i) order[i] = i;
  const int max_iterations = nw < 2 ? 1 : 8;
  T last_length(std::numeric_limits<double>::infinity());
  auto remove_wrap_points = [&](int w) {
    for (std::size_t j = 0; j < entries.size(); ++j)
      if (entries[j].wrap == w) {
        entries.erase(entries.begin() + static_cast<long>(j), entries.begin() + static_cast<long>(j) + 2);
        break;
      }
  };
  bool done = false;
  for (int kk = 0; kk < max_iterations && !done; ++kk) {
    for (int i = 0; i < nw && !done; ++i) {
      result[i] = 0;
      const int w = order[i];
      const PathWrap& pw = path.wraps[w];
      const WrapObject& wo = model.wrap_objects[pw.wrap_object];
      remove_wrap_points(w);
      if (!wo.active) continue;
      if (!wrap_supported(wo)) {
        if (kk == 0) ++out.unsupported_wraps;
        continue;
      }
      // the user's range of path points, as indices into the active path
      const int wrap_start = pw.range_begin < 1 ? 0 : pw.range_begin - 1;
      const int wrap_end = pw.range_end < 1 ? np - 1 : pw.range_end - 1;
      int jf = wrap_start;
      for (; jf <= wrap_end; ++jf)
        if (active[jf]) break;
      if (jf > wrap_end) { done = true; break; }
      int jr = wrap_end;
      for (; jr >= wrap_start; --jr)
        if (active[jr]) break;
      if (jr < wrap_start) { done = true; break; }
      int start = -1, end = -1;
      for (int j = 0; j < static_cast<int>(entries.size()); ++j) {
        if (entries[j].wrap < 0 && entries[j].point == jf) start = j;
        if (entries[j].wrap < 0 && entries[j].point == jr) end = j;
      }
      if (start < 0 || end < 0) { done = true; break; }

      const TransformT<T> X_BW = cast_transform<T>(wo.X_BW);
      const TransformT<T> X_GW = X_GB[wo.body] * X_BW;
      const TransformT<T> X_WG = X_GW.inverse();
      bool have_best = false;
      WrapOut<T> best;
      int best_end = -1;
      T min_change(std::numeric_limits<double>::infinity());
      for (int pt1 = start; pt1 < end; ++pt1) {
        const int pt2 = pt1 + 1;
        const int wo1 = wrap_object_of(entries[pt1]), wo2 = wrap_object_of(entries[pt2]);
        if (wo1 >= 0 && wo2 >= 0 && wo1 == wo2) continue;
        const V3<T> g1 = entry_G(entries[pt1]), g2 = entry_G(entries[pt2]);
        WrapOut<T> wr;
        const V3<T> w1 = X_WG.apply(g1), w2 = X_WG.apply(g2);
        if (wo.type == "WrapEllipsoid") result[i] = wrap_ellipsoid(wo, pw.method, w1, w2, wr);
        else if (wo.type == "WrapSphere") result[i] = wrap_sphere(wo, w1, w2, wr);
        else if (wo.type == "WrapTorus") result[i] = wrap_torus(wo, w1, w2, nw == 1, wr);
        else result[i] = wrap_cylinder(wo, w1, w2, nw == 1, wr);
        if (result[i] == kMandatoryWrap) {
          best = wr;
          best_end = pt2;
          have_best = true;
          break;
        }
        if (result[i] == kWrapped) {
          const T straight = (g1 - g2).norm();
          const T wrapped = (g1 - X_GW.apply(wr.r1)).norm() + wr.length + (g2 - X_GW.apply(wr.r2)).norm();
          const T change = wrapped - straight;
          if (change < min_change) {
            best = wr;
            best_end = pt2;
            have_best = true;
            min_change = change;
          }
        }
      }
      if (have_best) {
        slots[w].r1_B = X_BW.apply(best.r1);
        slots[w].r2_B = X_BW.apply(best.r2);
        slots[w].length = best.length;
        entries.insert(entries.begin() + best_end, Entry{-1, w, 1});
        entries.insert(entries.begin() + best_end + 1, Entry{-1, w, 2});
      }
    }
    if (done) break;
    const T len = path_length();
    if (abs(len - last_length) < 0.0005) break;
    last_length = len;
    if (kk == 0 && nw > 1 && result[0] == kNoWrap && result[1] == kInsideRadius) {
      order[0] = 1;
      order[1] = 0;
      remove_wrap_points(0);
    }
  }
}

// the length of a wrapped path: straight segments and the surfaces between tangent points
template <class T>
T wrapped_path_length(const Model& model, const std::vector<TransformT<T>>& X_GB, const GeometryPath& path,
                      const std::vector<V3<T>>& p_B, const WrappedPath<T>& wp) {
  auto body_of = [&](const Entry& e) {
    return e.wrap < 0 ? path.points[e.point].body : model.wrap_objects[path.wraps[e.wrap].wrap_object].body;
  };
  auto entry_G = [&](const Entry& e) -> V3<T> {
    const V3<T>& p = e.wrap < 0 ? p_B[e.point] : (e.which == 1 ? wp.slots[e.wrap].r1_B : wp.slots[e.wrap].r2_B);
    return X_GB[body_of(e)].apply(p);
  };
  T length(0.0);
  for (std::size_t i = 0; i + 1 < wp.entries.size(); ++i) {
    const Entry &a = wp.entries[i], &b = wp.entries[i + 1];
    if (a.wrap >= 0 && b.wrap >= 0 && path.wraps[a.wrap].wrap_object == path.wraps[b.wrap].wrap_object)
      length += wp.slots[b.wrap].length;
    else
      length += (entry_G(a) - entry_G(b)).norm();
  }
  return length;
}

Vec3 point_location_B(const PathPoint& pp, const Eigen::VectorXd& q) {
  if (pp.kind != PathPoint::Kind::Moving) return pp.location;
  Vec3 p = pp.location;
  for (int k = 0; k < 3; ++k)
    if (pp.moving[k] && pp.moving_coordinate[k] >= 0) p[k] = pp.moving[k]->value(q[pp.moving_coordinate[k]]);
  return p;
}

// marks the coordinates that move body b: those of its joint and of its ancestors' joints
void mark_chain_coordinates(const Model& model, int b, std::vector<char>& moves) {
  for (; b > 0; b = model.bodies[b].parent) {
    const Joint& j = model.joints[b];
    for (int k = j.q_start; k < j.q_start + j.nq; ++k) moves[k] = 1;
  }
}

// dL/dq_k of a wrapped path for up to N coordinates `coords` (-1 for unused slots): the path
// computed once more in dual numbers, seeded with the bodies' motion per coordinate (ws.S_G)
// and the moving points' functions.
template <int N>
void wrapped_length_gradient(const Model& model, const Workspace& ws, const Eigen::VectorXd& q,
                             const GeometryPath& path, const std::vector<char>& active, const int (&coords)[N],
                             const std::vector<int>& bodies, Eigen::Ref<Eigen::VectorXd> dL_dq) {
  using J = ceres::Jet<double, N>;
  std::vector<TransformT<J>> X_GB(model.bodies.size());
  std::vector<char> moves(model.nq());
  for (int b : bodies) {
    const Transform& X = ws.X_GB[b];
    TransformT<J>& Y = X_GB[b];
    Y = cast_transform<J>(X);
    std::fill(moves.begin(), moves.end(), 0);
    mark_chain_coordinates(model, b, moves);
    for (int j = 0; j < N; ++j) {
      const int k = coords[j];
      if (k < 0 || !moves[k]) continue;
      const Vec3 w = ws.S_G.col(k).head<3>(), v = ws.S_G.col(k).tail<3>() + w.cross(X.p);
      const Mat3 dR = skew(w) * X.R;
      for (int r = 0; r < 3; ++r) {
        Y.p[r].v[j] = v[r];
        for (int c = 0; c < 3; ++c) Y.R(r, c).v[j] = dR(r, c);
      }
    }
  }
  const int np = static_cast<int>(path.points.size());
  std::vector<V3<J>> p_B(np);
  for (int i = 0; i < np; ++i) {
    const PathPoint& pp = path.points[i];
    p_B[i] = point_location_B(pp, q).cast<J>();
    if (pp.kind != PathPoint::Kind::Moving) continue;
    for (int a = 0; a < 3; ++a) {
      const int c = pp.moving_coordinate[a];
      if (!pp.moving[a] || c < 0) continue;
      for (int j = 0; j < N; ++j)
        if (coords[j] == c) p_B[i][a].v[j] = pp.moving[a]->eval(q[c]).df;
    }
  }
  WrappedPath<J> wp;
  wrap_path(model, X_GB, path, active, p_B, wp);
  const J length = wrapped_path_length(model, X_GB, path, p_B, wp);
  for (int j = 0; j < N; ++j)
    if (coords[j] >= 0) dL_dq[coords[j]] = length.v[j];
}

}  // namespace

void compute_path(const Model& model, const Workspace& ws, const Eigen::VectorXd& q, const GeometryPath& path,
                  PathState& state) {
  const int np = static_cast<int>(path.points.size());
  std::vector<Vec3> p_B(np);
  std::vector<char> active(np);
  for (int i = 0; i < np; ++i) {
    active[i] = point_active(path.points[i], q);
    p_B[i] = point_location_B(path.points[i], q);
  }
  WrappedPath<double> wp;
  wrap_path(model, ws.X_GB, path, active, p_B, wp);
  state.unsupported_wraps = wp.unsupported_wraps;

  // the state
  state.points.clear();
  state.surface_length.clear();
  for (const Entry& e : wp.entries) {
    PathPointAtState s;
    if (e.wrap < 0) {
      s.body = path.points[e.point].body;
      s.p_B = p_B[e.point];
      s.path_point = e.point;
    } else {
      const WrapObject& wo = model.wrap_objects[path.wraps[e.wrap].wrap_object];
      s.body = wo.body;
      s.p_B = e.which == 1 ? wp.slots[e.wrap].r1_B : wp.slots[e.wrap].r2_B;
      s.wrap = e.wrap;
    }
    s.p_G = ws.X_GB[s.body].apply(s.p_B);
    state.points.push_back(s);
  }
  state.length = 0;
  for (std::size_t i = 0; i + 1 < wp.entries.size(); ++i) {
    const Entry &a = wp.entries[i], &b = wp.entries[i + 1];
    if (a.wrap >= 0 && b.wrap >= 0 && path.wraps[a.wrap].wrap_object == path.wraps[b.wrap].wrap_object) {
      state.surface_length.push_back(wp.slots[b.wrap].length);
      state.length += wp.slots[b.wrap].length;
    } else {
      state.surface_length.push_back(-1);
      state.length += (state.points[i].p_G - state.points[i + 1].p_G).norm();
    }
  }
}

double geometry_path_length(const Model& model, const Workspace& ws, const Eigen::VectorXd& q,
                            const GeometryPath& path) {
  PathState state;
  compute_path(model, ws, q, path, state);
  return state.length;
}

void path_length_gradient(const Model& model, const Workspace& ws, const Eigen::VectorXd& q,
                          const GeometryPath& path, const PathState& state, Eigen::Ref<Eigen::VectorXd> dL_dq) {
  dL_dq.setZero();
  bool wraps = false;
  for (const PathPointAtState& p : state.points) wraps = wraps || p.wrap >= 0;
  if (wraps) {
    // the tangent points move with the points the path runs between: differentiate the wrap
    // algorithms themselves, over the coordinates that move the path's bodies
    std::vector<int> bodies;
    for (const PathPoint& pp : path.points) bodies.push_back(pp.body);
    for (const PathWrap& pw : path.wraps) bodies.push_back(model.wrap_objects[pw.wrap_object].body);
    std::sort(bodies.begin(), bodies.end());
    bodies.erase(std::unique(bodies.begin(), bodies.end()), bodies.end());
    std::vector<char> used(model.nq(), 0);
    for (int b : bodies) mark_chain_coordinates(model, b, used);
    for (const PathPoint& pp : path.points)
      for (int a = 0; a < 3; ++a)
        if (pp.moving[a] && pp.moving_coordinate[a] >= 0) used[pp.moving_coordinate[a]] = 1;
    std::vector<int> coords;
    for (int k = 0; k < model.nq(); ++k)
      if (used[k]) coords.push_back(k);
    const int np = static_cast<int>(path.points.size());
    std::vector<char> active(np);
    for (int i = 0; i < np; ++i) active[i] = point_active(path.points[i], q);
    // 2 lanes of dual numbers for planar chains (arm26's shoulder and elbow), 4 otherwise
    auto lanes = [&](auto width) {
      constexpr int kLanes = decltype(width)::value;
      for (std::size_t c0 = 0; c0 < coords.size(); c0 += kLanes) {
        int lane[kLanes];
        for (int j = 0; j < kLanes; ++j) lane[j] = c0 + j < coords.size() ? coords[c0 + j] : -1;
        wrapped_length_gradient<kLanes>(model, ws, q, path, active, lane, bodies, dL_dq);
      }
    };
    if (coords.size() <= 2) lanes(std::integral_constant<int, 2>());
    else lanes(std::integral_constant<int, 4>());
    if (dL_dq.allFinite()) return;
    // a derivative that does not exist where the algorithm divides by a vanishing quantity
    // (acos at 1: tangent points that meet): tension along the path, tangent points fixed in
    // their wrap bodies, as OpenSim's MomentArmSolver applies it
  }
  path_tension_jacobian(model, ws, q, path, state, dL_dq);
}

void path_tension_jacobian(const Model& model, const Workspace& ws, const Eigen::VectorXd& q, const GeometryPath& path,
                           const PathState& state, Eigen::Ref<Eigen::VectorXd> J) {
  J.setZero();
  // straight segments between points of the path: J = sum e_i . (J(p_{i+1}) - J(p_i)), a
  // tangent point moving with its wrap body (a surface segment's ends both do: no term)
  auto add_point = [&](const PathPointAtState& p, const Vec3& e) {
    for (int body = p.body; body > 0; body = model.bodies[body].parent) {
      const Joint& j = model.joints[body];
      for (int k = j.q_start; k < j.q_start + j.nq; ++k)
        J[k] += e.dot(ws.S_G.col(k).tail<3>() + ws.S_G.col(k).head<3>().cross(p.p_G));
    }
    if (p.path_point >= 0) {
      const PathPoint& pp = path.points[p.path_point];
      if (pp.kind == PathPoint::Kind::Moving) {
        const Mat3& R = ws.X_GB[p.body].R;
        for (int k = 0; k < 3; ++k) {
          const int c = pp.moving_coordinate[k];
          if (!pp.moving[k] || c < 0) continue;
          J[c] += e.dot(R.col(k)) * pp.moving[k]->eval(q[c]).df;
        }
      }
    }
  };
  for (std::size_t i = 0; i + 1 < state.points.size(); ++i) {
    if (state.surface_length[i] >= 0) continue;
    Vec3 e = state.points[i + 1].p_G - state.points[i].p_G;
    const double n = e.norm();
    if (n < kEps) continue;
    e /= n;
    add_point(state.points[i + 1], e);
    add_point(state.points[i], -e);
  }
}

void geometry_path_moment_arms(const Model& model, const Workspace& ws, const Eigen::VectorXd& q,
                               const GeometryPath& path, Eigen::Ref<Eigen::VectorXd> r) {
  PathState state;
  compute_path(model, ws, q, path, state);
  path_length_gradient(model, ws, q, path, state, r);
  r = -r;
}

void coupled_moment_arms(const Model& model, const Eigen::VectorXd& q, const Eigen::VectorXd& partial,
                         Eigen::Ref<Eigen::VectorXd> r) {
  r = partial;
  for (const CoordinateCoupler& c : model.couplers) {
    if (!c.enabled || c.dependent < 0 || c.independent.size() != 1 || !c.function) continue;
    const int i = c.independent[0];
    r[i] += partial[c.dependent] * c.scale_factor * c.function->eval(q[i]).df;
  }
}

double geometry_path_lengthening_speed(const Model& model, const Workspace& ws, const Eigen::VectorXd& q,
                                       const Eigen::VectorXd& qd, const GeometryPath& path) {
  PathState state;
  compute_path(model, ws, q, path, state);
  Eigen::VectorXd g(model.nq());
  path_length_gradient(model, ws, q, path, state, g);
  return g.dot(qd);
}

}  // namespace cohort
