#pragma once
// X_FM(q) of every joint kind, templated on the scalar (double, or HyperDual for the exact
// derivatives of the joints whose motion subspace is not written out by hand). Internal to
// model/kinematics.cpp and its tests.
#include "model/hyperdual.hpp"
#include "model/model.hpp"

namespace cohort::detail {

inline double apply(const Function& f, double x) { return f.value(x); }
inline HyperDual apply(const Function& f, const HyperDual& x) {
  const FunctionValue v = f.eval(x.a);
  return x.chain(v.f, v.df, v.ddf);
}

template <class T>
T axis_argument(const TransformAxis& ax, const T* q) {
  return ax.coordinate >= 0 ? q[ax.coordinate] : T(0.0);
}

/// Simbody's Ellipsoid mobilizer: M's orientation from three body-fixed X-Y-Z angles; M's
/// origin at (a n_x, b n_y, c n_z) with n M's z axis in F and (a, b, c) the radii. That point
/// is on the ellipsoid; Simbody takes it so (its normal there is not exactly n).
template <class T>
TransformT<T> ellipsoid_transform(const Vec3& radii, const T& q0, const T& q1, const T& q2) {
  using std::sqrt;
  TransformT<T> X;
  X.R = rotation<T>(Vec3T<T>::UnitX(), q0) * rotation<T>(Vec3T<T>::UnitY(), q1) *
        rotation<T>(Vec3T<T>::UnitZ(), q2);
  const Vec3T<T> n = X.R.col(2);
  X.p << T(radii.x()) * n.x(), T(radii.y()) * n.y(), T(radii.z()) * n.z();
  return X;
}

/// OpenSim's ScapulothoracicJoint (Seth et al. 2016): an Ellipsoid mobilizer turned by +90°
/// about z (radii swapped to undo it), then a pin about the winging axis d = (-sin φ, cos φ, 0)
/// through o = (ox, oy, 0):  X_FM = [Rz(π/2)] [R_E, p_E] [Rz(-π/2)] [Rot(d, q3), o - Rot(d, q3) o].
template <class T>
TransformT<T> scapulothoracic_transform(const Joint& j, const T* qj) {
  const Vec3 swapped(j.radii.y(), j.radii.x(), j.radii.z());
  const TransformT<T> E = ellipsoid_transform<T>(swapped, qj[0], qj[1], qj[2]);
  TransformT<T> turn, unturn, wing;
  turn.R = rotation<T>(Vec3T<T>::UnitZ(), T(M_PI / 2));
  unturn.R = turn.R.transpose();
  const double phi = j.winging_direction.x();
  const Vec3T<T> d(T(-std::sin(phi)), T(std::cos(phi)), T(0.0));
  const Vec3T<T> o = j.winging_origin.cast<T>();
  wing.R = rotation<T>(d, qj[3]);
  wing.p = o - wing.R * o;
  return turn * E * unturn * wing;
}

template <class T>
TransformT<T> transform_of(const Joint& j, const T* q) {
  TransformT<T> X;
  switch (j.kind) {
    case JointKind::Ground:
      break;
    case JointKind::FunctionBased: {
      // rotations: body-fixed sequence R = R1 R2 R3; translations along axes fixed in F
      for (int i = 0; i < 3; ++i) {
        const TransformAxis& ax = j.axes[i];
        const T th = apply(*ax.function, axis_argument(ax, q));
        X.R = (X.R * rotation<T>(ax.axis.cast<T>(), th)).eval();
      }
      for (int i = 3; i < 6; ++i) {
        const TransformAxis& ax = j.axes[i];
        const T s = apply(*ax.function, axis_argument(ax, q));
        X.p += ax.axis.cast<T>() * s;
      }
      break;
    }
    case JointKind::Ellipsoid:
      X = ellipsoid_transform<T>(j.radii, q[j.q_start], q[j.q_start + 1], q[j.q_start + 2]);
      break;
    case JointKind::Scapulothoracic:
      X = scapulothoracic_transform<T>(j, q + j.q_start);
      break;
  }
  return X;
}

}  // namespace cohort::detail
