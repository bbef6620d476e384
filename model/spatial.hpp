#pragma once
// Spatial algebra on Eigen fixed-size types (Featherstone's conventions, Plücker coordinates).
//
// A spatial motion is [angular; linear] = [w; v], v the velocity of the point at the frame's
// origin; a spatial force is [moment about the origin; force] = [n; f]. A Transform X_AB is the
// pose of frame B in frame A (R_AB: B's axes in A, p_AB: B's origin in A), so that a point maps
// as p_A = R_AB p_B + p_AB. Frames are in the names (X_GB, p_BM), as in Simbody.
#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>

namespace cohort {

template <class S> using Vec3T = Eigen::Matrix<S, 3, 1>;
template <class S> using Mat3T = Eigen::Matrix<S, 3, 3>;
template <class S> using Vec6T = Eigen::Matrix<S, 6, 1>;
template <class S> using Mat6T = Eigen::Matrix<S, 6, 6>;
using Vec3 = Vec3T<double>;
using Mat3 = Mat3T<double>;
using Vec6 = Vec6T<double>;
using Mat6 = Mat6T<double>;

/// The skew matrix [a]x with [a]x b = a x b.
template <class S>
inline Mat3T<S> skew(const Vec3T<S>& a) {
  Mat3T<S> m;
  m << S(0), -a.z(), a.y(), a.z(), S(0), -a.x(), -a.y(), a.x(), S(0);
  return m;
}

/// Rotation by angle about a unit axis.
template <class S>
inline Mat3T<S> rotation(const Vec3T<S>& unit_axis, S angle) {
  using std::cos;
  using std::sin;
  const S c = cos(angle), s = sin(angle), t = S(1) - c;
  const S x = unit_axis.x(), y = unit_axis.y(), z = unit_axis.z();
  Mat3T<S> R;
  R << t * x * x + c, t * x * y - s * z, t * x * z + s * y,  //
      t * x * y + s * z, t * y * y + c, t * y * z - s * x,   //
      t * x * z - s * y, t * y * z + s * x, t * z * z + c;
  return R;
}

/// Body-fixed X-Y-Z rotation sequence (OpenSim's orientation_in_parent and
/// PhysicalOffsetFrame orientation): R = Rx(a) Ry(b) Rz(c).
template <class S>
inline Mat3T<S> body_xyz(const Vec3T<S>& angles) {
  return rotation<S>(Vec3T<S>::UnitX(), angles.x()) * rotation<S>(Vec3T<S>::UnitY(), angles.y()) *
         rotation<S>(Vec3T<S>::UnitZ(), angles.z());
}

/// Body-fixed X-Y-Z angles of a rotation matrix (inverse of body_xyz, for writing models).
inline Vec3 body_xyz_angles(const Mat3& R) {
  // R = Rx(a) Ry(b) Rz(c): R(0,2) = sin b.
  const double b = std::asin(std::clamp(R(0, 2), -1.0, 1.0));
  const double a = std::atan2(-R(1, 2), R(2, 2));
  const double c = std::atan2(-R(0, 1), R(0, 0));
  return {a, b, c};
}

/// Pose of frame B in frame A.
template <class S>
struct TransformT {
  Mat3T<S> R = Mat3T<S>::Identity();
  Vec3T<S> p = Vec3T<S>::Zero();

  static TransformT identity() { return {}; }
  /// X_AC = X_AB * X_BC.
  TransformT operator*(const TransformT& X_BC) const { return {R * X_BC.R, R * X_BC.p + p}; }
  TransformT inverse() const { return {R.transpose(), -(R.transpose() * p)}; }
  /// A point of B in A.
  Vec3T<S> apply(const Vec3T<S>& p_B) const { return R * p_B + p; }

  /// A motion in A coordinates (about A's origin) as seen in B (about B's origin).
  Vec6T<S> motion_to_B(const Vec6T<S>& m_A) const {
    const Vec3T<S> w = m_A.template head<3>();
    const Vec3T<S> v = m_A.template tail<3>() + w.cross(p);
    Vec6T<S> out;
    out << R.transpose() * w, R.transpose() * v;
    return out;
  }
  /// A motion in B coordinates as seen in A.
  Vec6T<S> motion_to_A(const Vec6T<S>& m_B) const {
    const Vec3T<S> w = R * m_B.template head<3>();
    Vec6T<S> out;
    out << w, R * m_B.template tail<3>() - w.cross(p);
    return out;
  }
  /// A force in B coordinates (moment about B's origin) as seen in A.
  Vec6T<S> force_to_A(const Vec6T<S>& f_B) const {
    const Vec3T<S> f = R * f_B.template tail<3>();
    Vec6T<S> out;
    out << R * f_B.template head<3>() + p.cross(f), f;
    return out;
  }
  /// A force in A coordinates as seen in B.
  Vec6T<S> force_to_B(const Vec6T<S>& f_A) const {
    Vec6T<S> out;
    out << R.transpose() * (f_A.template head<3>() - p.cross(f_A.template tail<3>())),
        R.transpose() * f_A.template tail<3>();
    return out;
  }
  /// The 6x6 motion transform from A coordinates to B coordinates (Featherstone's BXA).
  Mat6T<S> motion_matrix_to_B() const {
    Mat6T<S> X;
    const Mat3T<S> Rt = R.transpose();
    X.template topLeftCorner<3, 3>() = Rt;
    X.template topRightCorner<3, 3>().setZero();
    X.template bottomLeftCorner<3, 3>() = -Rt * skew<S>(p);
    X.template bottomRightCorner<3, 3>() = Rt;
    return X;
  }
};
using Transform = TransformT<double>;

/// Spatial cross product for motions: (m x) m2.
template <class S>
inline Vec6T<S> cross_motion(const Vec6T<S>& m, const Vec6T<S>& m2) {
  const Vec3T<S> w = m.template head<3>(), v = m.template tail<3>();
  Vec6T<S> out;
  out << w.cross(m2.template head<3>()), w.cross(m2.template tail<3>()) + v.cross(m2.template head<3>());
  return out;
}

/// Spatial cross product for forces: (m x*) f.
template <class S>
inline Vec6T<S> cross_force(const Vec6T<S>& m, const Vec6T<S>& f) {
  const Vec3T<S> w = m.template head<3>(), v = m.template tail<3>();
  Vec6T<S> out;
  out << w.cross(f.template head<3>()) + v.cross(f.template tail<3>()), w.cross(f.template tail<3>());
  return out;
}

/// Rigid-body inertia about a frame's origin: mass, first moment h = m c, and the rotational
/// inertia about the origin.
template <class S>
struct InertiaT {
  S mass = S(0);
  Vec3T<S> h = Vec3T<S>::Zero();
  Mat3T<S> I_o = Mat3T<S>::Zero();

  /// From mass, centre of mass c and the inertia about the centre of mass (all in one frame).
  static InertiaT from_com(S m, const Vec3T<S>& c, const Mat3T<S>& I_com) {
    InertiaT I;
    I.mass = m;
    I.h = m * c;
    const Mat3T<S> cx = skew<S>(c);
    I.I_o = I_com - m * cx * cx;
    return I;
  }
  /// Momentum: I * [w; v].
  Vec6T<S> operator*(const Vec6T<S>& m) const {
    const Vec3T<S> w = m.template head<3>(), v = m.template tail<3>();
    Vec6T<S> out;
    out << I_o * w + h.cross(v), mass * v - h.cross(w);
    return out;
  }
  Mat6T<S> matrix() const {
    Mat6T<S> M;
    const Mat3T<S> hx = skew<S>(h);
    M.template topLeftCorner<3, 3>() = I_o;
    M.template topRightCorner<3, 3>() = hx;
    M.template bottomLeftCorner<3, 3>() = -hx;
    M.template bottomRightCorner<3, 3>() = mass * Mat3T<S>::Identity();
    return M;
  }
};
using Inertia = InertiaT<double>;

}  // namespace cohort
