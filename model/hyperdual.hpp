#pragma once
// Hyper-dual numbers x = a + b e1 + c e2 + d e1e2 (e1² = e2² = 0): exact first derivatives along
// two directions and the mixed second derivative, with no step size. The joints whose
// transforms are not written out by hand (Ellipsoid, Scapulothoracic) get their motion subspace
// and velocity-product terms from these.
#include <cmath>

namespace cohort {

struct HyperDual {
  double a = 0, b = 0, c = 0, d = 0;
  HyperDual() = default;
  HyperDual(double v) : a(v) {}  // NOLINT: implicit from constants, as a scalar type must be
  HyperDual(double a_, double b_, double c_, double d_) : a(a_), b(b_), c(c_), d(d_) {}

  /// f applied with its first and second derivative at a.
  HyperDual chain(double f, double df, double ddf) const {
    return {f, df * b, df * c, df * d + ddf * b * c};
  }
  HyperDual& operator+=(const HyperDual& o) { a += o.a; b += o.b; c += o.c; d += o.d; return *this; }
  HyperDual& operator-=(const HyperDual& o) { a -= o.a; b -= o.b; c -= o.c; d -= o.d; return *this; }
  HyperDual& operator*=(const HyperDual& o) { *this = *this * o; return *this; }
  HyperDual& operator/=(const HyperDual& o) { *this = *this / o; return *this; }
  friend HyperDual operator+(HyperDual x, const HyperDual& y) { return x += y; }
  friend HyperDual operator-(HyperDual x, const HyperDual& y) { return x -= y; }
  friend HyperDual operator-(const HyperDual& x) { return {-x.a, -x.b, -x.c, -x.d}; }
  friend HyperDual operator*(const HyperDual& x, const HyperDual& y) {
    return {x.a * y.a, x.a * y.b + x.b * y.a, x.a * y.c + x.c * y.a,
            x.a * y.d + x.b * y.c + x.c * y.b + x.d * y.a};
  }
  friend HyperDual operator/(const HyperDual& x, const HyperDual& y) {
    const double inv = 1.0 / y.a;
    return x * y.chain(inv, -inv * inv, 2 * inv * inv * inv);
  }
  friend bool operator<(const HyperDual& x, const HyperDual& y) { return x.a < y.a; }
  friend bool operator>(const HyperDual& x, const HyperDual& y) { return x.a > y.a; }
};

inline HyperDual sin(const HyperDual& x) { return x.chain(std::sin(x.a), std::cos(x.a), -std::sin(x.a)); }
inline HyperDual cos(const HyperDual& x) { return x.chain(std::cos(x.a), -std::sin(x.a), -std::cos(x.a)); }
inline HyperDual sqrt(const HyperDual& x) {
  const double s = std::sqrt(x.a);
  return x.chain(s, 0.5 / s, -0.25 / (s * x.a));
}
inline HyperDual atan2(const HyperDual& y, const HyperDual& x) {
  // first and second partial derivatives of atan2(y, x), then the two-direction chain rule
  const double r = x.a * x.a + y.a * y.a;
  const double gy = x.a / r, gx = -y.a / r;
  const double gyy = -2 * x.a * y.a / (r * r), gxx = -gyy, gxy = (y.a * y.a - x.a * x.a) / (r * r);
  return {std::atan2(y.a, x.a), gy * y.b + gx * x.b, gy * y.c + gx * x.c,
          gy * y.d + gx * x.d + gyy * y.b * y.c + gxx * x.b * x.c + gxy * (y.b * x.c + x.b * y.c)};
}

}  // namespace cohort

#include <Eigen/Core>
namespace Eigen {
template <>
struct NumTraits<cohort::HyperDual> : NumTraits<double> {
  typedef cohort::HyperDual Real;
  typedef cohort::HyperDual NonInteger;
  typedef cohort::HyperDual Nested;
  enum { IsComplex = 0, IsInteger = 0, IsSigned = 1, RequireInitialization = 1, ReadCost = 4, AddCost = 4, MulCost = 12 };
};
}  // namespace Eigen
