// OpenSim's one-argument functions with exact first and second derivatives.
//
// Each type reproduces what OpenSim 4.x computes (opensim-core OpenSim/Common/*.cpp, and for the
// types OpenSim hands to Simbody, SimTKcommon Function.h and SimTKmath's Spline/GCVSPL); see the
// summary in function.hpp. The equations are re-derived here; no code was taken from either.
#include "model/function.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <utility>

namespace cohort {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
// SIMM's TINY_NUMBER: the smallest knot spacing used in a slope (SimmMacros.h).
constexpr double kTinySpacing = 1e-7;
// SIMM's ROUNDOFF_ERROR: an argument this close to an end knot counts as on it.
constexpr double kRoundoff = 2e-13;

bool near_equal(double a, double b) { return std::abs(a - b) <= kRoundoff; }

// ---------------------------------------------------------------------------------------------
// writing helpers

std::string format_number(double v) { return fmt::format("{}", v); }

std::string format_list(const std::vector<double>& v) {
  std::string out;
  for (std::size_t i = 0; i < v.size(); ++i) {
    if (i) out += ' ';
    out += format_number(v[i]);
  }
  return out;
}

void add_text_child(pugi::xml_node parent, const char* name, const std::string& text) {
  parent.append_child(name).text().set(text.c_str());
}

// ---------------------------------------------------------------------------------------------
// argument checks shared by the .osim reader (InputError) and the constructors (invalid_argument)

std::string check_finite(const std::vector<double>& v, const char* what) {
  for (std::size_t i = 0; i < v.size(); ++i)
    if (!std::isfinite(v[i]))
      return fmt::format("{}[{}] = {} is not a finite number", what, i, format_number(v[i]));
  return {};
}

// How strictly x must increase: SimmSpline and the piecewise functions accept repeated knots as
// OpenSim does (SIMM clamps a zero spacing to TINY_NUMBER); Woltring's GCVSPL refuses them.
enum class Knots { non_decreasing, increasing };

std::string check_points(const std::vector<double>& x, const std::vector<double>& y,
                         std::size_t min_points, Knots knots, const std::string& needs) {
  if (x.size() != y.size())
    return fmt::format("<x> has {} values but <y> has {} (expected one y for each x)", x.size(),
                       y.size());
  if (x.size() < min_points)
    return fmt::format("needs at least {} points{}, found {}", min_points, needs, x.size());
  if (auto m = check_finite(x, "x"); !m.empty()) return m;
  if (auto m = check_finite(y, "y"); !m.empty()) return m;
  for (std::size_t i = 1; i < x.size(); ++i) {
    if (x[i] < x[i - 1] || (knots == Knots::increasing && x[i] == x[i - 1]))
      return fmt::format("x must be {}increasing, but x[{}] = {} follows x[{}] = {}",
                         knots == Knots::increasing ? "strictly " : "", i, format_number(x[i]),
                         i - 1, format_number(x[i - 1]));
  }
  return {};
}

void throw_if(const std::string& message, const char* type) {
  if (!message.empty()) throw std::invalid_argument(std::string(type) + ": " + message);
}

// SIMM's interval search: bisection that stops at the first midpoint interval [x_k, x_k+1]
// holding t. Needs x_0 < t < x_n-1. Reproduced because a piecewise-constant function takes the
// value of whichever side this finds when t is exactly on an interior knot.
std::size_t simm_interval(const std::vector<double>& x, double t) {
  const std::size_t n = x.size();
  if (n < 3) return 0;
  std::size_t lo = 0, hi = n;
  for (std::size_t guard = 0; guard < 2 * n + 64; ++guard) {
    const std::size_t k = std::min((lo + hi) / 2, n - 2);
    if (t < x[k])
      hi = k;
    else if (t > x[k + 1])
      lo = k;
    else
      return k;
  }
  return n - 2;  // t is NaN: any interval gives NaN
}

// ---------------------------------------------------------------------------------------------
// Constant, LinearFunction, PolynomialFunction, Sine, StepFunction

class ConstantFunction final : public Function {
 public:
  explicit ConstantFunction(double value) : value_(value) {}
  FunctionValue eval(double) const override { return {value_, 0, 0}; }
  std::string type() const override { return "Constant"; }
  std::unique_ptr<Function> clone() const override {
    return std::make_unique<ConstantFunction>(*this);
  }
  void write(pugi::xml_node parent) const override {
    add_text_child(parent.append_child("Constant"), "value", format_number(value_));
  }

 private:
  double value_;
};

class LinearFunction final : public Function {
 public:
  LinearFunction(double slope, double intercept) : slope_(slope), intercept_(intercept) {}
  FunctionValue eval(double x) const override { return {slope_ * x + intercept_, slope_, 0}; }
  std::string type() const override { return "LinearFunction"; }
  std::unique_ptr<Function> clone() const override {
    return std::make_unique<LinearFunction>(*this);
  }
  void write(pugi::xml_node parent) const override {
    add_text_child(parent.append_child("LinearFunction"), "coefficients",
                   format_list({slope_, intercept_}));
  }

 private:
  double slope_, intercept_;
};

class PolynomialFunction final : public Function {
 public:
  // coefficients highest power first, as SimTK::Function::Polynomial takes them
  explicit PolynomialFunction(std::vector<double> coefficients) : c_(std::move(coefficients)) {}
  FunctionValue eval(double x) const override {
    double f = 0, df = 0, ddf = 0;
    for (double c : c_) {
      ddf = ddf * x + 2 * df;
      df = df * x + f;
      f = f * x + c;
    }
    return {f, df, ddf};
  }
  std::string type() const override { return "PolynomialFunction"; }
  std::unique_ptr<Function> clone() const override {
    return std::make_unique<PolynomialFunction>(*this);
  }
  void write(pugi::xml_node parent) const override {
    add_text_child(parent.append_child("PolynomialFunction"), "coefficients", format_list(c_));
  }

 private:
  std::vector<double> c_;
};

class SineFunction final : public Function {
 public:
  SineFunction(double amplitude, double omega, double phase, double offset)
      : a_(amplitude), w_(omega), phase_(phase), offset_(offset) {}
  FunctionValue eval(double x) const override {
    const double arg = w_ * x + phase_;
    const double s = std::sin(arg), c = std::cos(arg);
    return {a_ * s + offset_, a_ * w_ * c, -a_ * w_ * w_ * s};
  }
  std::string type() const override { return "Sine"; }
  std::unique_ptr<Function> clone() const override { return std::make_unique<SineFunction>(*this); }
  void write(pugi::xml_node parent) const override {
    auto e = parent.append_child("Sine");
    add_text_child(e, "amplitude", format_number(a_));
    add_text_child(e, "omega", format_number(w_));
    add_text_child(e, "phase", format_number(phase_));
    add_text_child(e, "offset", format_number(offset_));
  }

 private:
  double a_, w_, phase_, offset_;
};

// Simbody's Function::Step: y0 up to x0, y1 from x1 on, and between them
// y0 + (y1 - y0) * u^3 (10 - 15 u + 6 u^2) with u = (x - x0) / (x1 - x0); x0 > x1 is allowed.
class StepFunction final : public Function {
 public:
  StepFunction(double x0, double x1, double y0, double y1) : x0_(x0), x1_(x1), y0_(y0), y1_(y1) {}
  FunctionValue eval(double x) const override {
    const double sign = x1_ > x0_ ? 1.0 : -1.0;
    if ((x - x0_) * sign <= 0) return {y0_, 0, 0};
    if ((x - x1_) * sign >= 0) return {y1_, 0, 0};
    const double inv = 1 / (x1_ - x0_);
    const double u = (x - x0_) * inv;
    const double dy = y1_ - y0_;
    const double s = u * u * u * (10 + u * (6 * u - 15));
    const double ds = 30 * u * u * (1 - u) * (1 - u);
    const double dds = 60 * u * (1 - u) * (1 - 2 * u);
    return {y0_ + dy * s, dy * ds * inv, dy * dds * inv * inv};
  }
  std::string type() const override { return "StepFunction"; }
  std::unique_ptr<Function> clone() const override { return std::make_unique<StepFunction>(*this); }
  void write(pugi::xml_node parent) const override {
    auto e = parent.append_child("StepFunction");
    add_text_child(e, "transition_start_time", format_number(x0_));
    add_text_child(e, "transition_end_time", format_number(x1_));
    add_text_child(e, "start_value", format_number(y0_));
    add_text_child(e, "end_value", format_number(y1_));
  }

 private:
  double x0_, x1_, y0_, y1_;
};

// ---------------------------------------------------------------------------------------------
// SimmSpline: the SIMM cubic spline (Forsythe, Malcolm & Moler's SPLINE)

class SimmSpline final : public Function {
 public:
  SimmSpline(std::vector<double> x, std::vector<double> y) : x_(std::move(x)), y_(std::move(y)) {
    fit();
  }

  FunctionValue eval(double t) const override {
    const std::size_t n = x_.size();
    // beyond the ends: along the end tangent
    if (t < x_[0]) return {y_[0] + (t - x_[0]) * b_[0], b_[0], 0};
    if (t > x_[n - 1]) return {y_[n - 1] + (t - x_[n - 1]) * b_[n - 1], b_[n - 1], 0};
    // on an end knot: its stored value, slope and curvature
    if (near_equal(t, x_[0])) return {y_[0], b_[0], 2 * c_[0]};
    if (near_equal(t, x_[n - 1])) return {y_[n - 1], b_[n - 1], 2 * c_[n - 1]};
    const std::size_t k = simm_interval(x_, t);
    const double dx = t - x_[k];
    return {y_[k] + dx * (b_[k] + dx * (c_[k] + dx * d_[k])),
            b_[k] + dx * (2 * c_[k] + 3 * dx * d_[k]), 2 * c_[k] + 6 * dx * d_[k]};
  }
  std::string type() const override { return "SimmSpline"; }
  std::unique_ptr<Function> clone() const override { return std::make_unique<SimmSpline>(*this); }
  void write(pugi::xml_node parent) const override {
    auto e = parent.append_child("SimmSpline");
    add_text_child(e, "x", format_list(x_));
    add_text_child(e, "y", format_list(y_));
  }

 private:
  // On interval k: y_k + b_k dx + c_k dx^2 + d_k dx^3. With sigma_i = f''(x_i)/6 the spline
  // conditions are a tridiagonal system; SIMM closes it with
  //   -h0 s0 + h0 s1 = h0^2 * D3_0,    h_{n-2} s_{n-2} - h_{n-2} s_{n-1} = -h_{n-2}^2 * D3_{n-1},
  // D3 = third divided differences at each end (so a cubic is reproduced exactly); with 3 points
  // the right-hand sides are 0 (sigma constant: the parabola through the points).
  void fit() {
    const std::size_t n = x_.size();
    b_.assign(n, 0);
    c_.assign(n, 0);
    d_.assign(n, 0);
    auto spacing = [&](std::size_t i, std::size_t j) {
      return std::max(kTinySpacing, x_[j] - x_[i]);
    };
    if (n == 2) {
      b_[0] = b_[1] = (y_[1] - y_[0]) / spacing(0, 1);
      return;
    }
    std::vector<double> h(n - 1), slope(n - 1);
    for (std::size_t i = 0; i + 1 < n; ++i) {
      h[i] = spacing(i, i + 1);
      slope[i] = (y_[i + 1] - y_[i]) / h[i];
    }
    // the system: diag, off-diagonal h, right-hand side rhs
    std::vector<double> diag(n), rhs(n, 0.0);
    diag[0] = -h[0];
    diag[n - 1] = -h[n - 2];
    for (std::size_t i = 1; i + 1 < n; ++i) {
      diag[i] = 2 * (h[i - 1] + h[i]);
      rhs[i] = slope[i] - slope[i - 1];
    }
    if (n > 3) {
      const double start = rhs[2] / spacing(1, 3) - rhs[1] / spacing(0, 2);
      const double end = rhs[n - 2] / spacing(n - 3, n - 1) - rhs[n - 3] / spacing(n - 4, n - 2);
      rhs[0] = start * h[0] * h[0] / spacing(0, 3);
      rhs[n - 1] = -end * h[n - 2] * h[n - 2] / spacing(n - 4, n - 1);
    }
    // elimination without pivoting, then back substitution
    for (std::size_t i = 1; i < n; ++i) {
      const double t = h[i - 1] / diag[i - 1];
      diag[i] -= t * h[i - 1];
      rhs[i] -= t * rhs[i - 1];
    }
    std::vector<double> sigma(n);
    sigma[n - 1] = rhs[n - 1] / diag[n - 1];
    for (std::size_t i = n - 1; i-- > 0;) sigma[i] = (rhs[i] - h[i] * sigma[i + 1]) / diag[i];
    // polynomial coefficients (the last knot keeps the slope and curvature at x_{n-1})
    for (std::size_t i = 0; i + 1 < n; ++i) {
      b_[i] = slope[i] - h[i] * (sigma[i + 1] + 2 * sigma[i]);
      c_[i] = 3 * sigma[i];
      d_[i] = (sigma[i + 1] - sigma[i]) / h[i];
    }
    b_[n - 1] = slope[n - 2] + h[n - 2] * (sigma[n - 2] + 2 * sigma[n - 1]);
    c_[n - 1] = 3 * sigma[n - 1];
    d_[n - 1] = d_[n - 2];
  }

  std::vector<double> x_, y_, b_, c_, d_;
};

// ---------------------------------------------------------------------------------------------
// PiecewiseLinearFunction, PiecewiseConstantFunction

class PiecewiseLinear final : public Function {
 public:
  PiecewiseLinear(std::vector<double> x, std::vector<double> y)
      : x_(std::move(x)), y_(std::move(y)), b_(x_.size(), 0.0) {
    // slope of each segment; the last knot repeats the last slope (a single point: slope 0)
    for (std::size_t i = 0; i + 1 < x_.size(); ++i)
      b_[i] = (y_[i + 1] - y_[i]) / std::max(kTinySpacing, x_[i + 1] - x_[i]);
    if (x_.size() >= 2) b_.back() = b_[x_.size() - 2];
  }
  FunctionValue eval(double t) const override {
    const std::size_t n = x_.size();
    if (t < x_[0]) return {y_[0] + (t - x_[0]) * b_[0], b_[0], 0};
    if (t > x_[n - 1]) return {y_[n - 1] + (t - x_[n - 1]) * b_[n - 1], b_[n - 1], 0};
    if (near_equal(t, x_[0])) return {y_[0], b_[0], 0};
    if (near_equal(t, x_[n - 1])) return {y_[n - 1], b_[n - 1], 0};
    const std::size_t k = simm_interval(x_, t);
    return {y_[k] + (t - x_[k]) * b_[k], b_[k], 0};
  }
  std::string type() const override { return "PiecewiseLinearFunction"; }
  std::unique_ptr<Function> clone() const override {
    return std::make_unique<PiecewiseLinear>(*this);
  }
  void write(pugi::xml_node parent) const override {
    auto e = parent.append_child("PiecewiseLinearFunction");
    add_text_child(e, "x", format_list(x_));
    add_text_child(e, "y", format_list(y_));
  }

 private:
  std::vector<double> x_, y_, b_;
};

class PiecewiseConstant final : public Function {
 public:
  PiecewiseConstant(std::vector<double> x, std::vector<double> y)
      : x_(std::move(x)), y_(std::move(y)) {}
  FunctionValue eval(double t) const override {
    const std::size_t n = x_.size();
    if (t < x_[0] || near_equal(t, x_[0])) return {y_[0], 0, 0};
    if (t > x_[n - 1] || near_equal(t, x_[n - 1])) return {y_[n - 1], 0, 0};
    return {y_[simm_interval(x_, t)], 0, 0};
  }
  std::string type() const override { return "PiecewiseConstantFunction"; }
  std::unique_ptr<Function> clone() const override {
    return std::make_unique<PiecewiseConstant>(*this);
  }
  void write(pugi::xml_node parent) const override {
    auto e = parent.append_child("PiecewiseConstantFunction");
    add_text_child(e, "x", format_list(x_));
    add_text_child(e, "y", format_list(y_));
  }

 private:
  std::vector<double> x_, y_;
};

// ---------------------------------------------------------------------------------------------
// MultiplierFunction

class Multiplier final : public Function {
 public:
  Multiplier(FunctionPtr inner, double scale) : inner_(std::move(inner)), scale_(scale) {}
  FunctionValue eval(double x) const override {
    const FunctionValue v = inner_->eval(x);
    return {scale_ * v.f, scale_ * v.df, scale_ * v.ddf};
  }
  std::string type() const override { return "MultiplierFunction"; }
  std::unique_ptr<Function> clone() const override {
    return std::make_unique<Multiplier>(FunctionPtr(inner_->clone()), scale_);
  }
  void write(pugi::xml_node parent) const override {
    auto e = parent.append_child("MultiplierFunction");
    inner_->write(e.append_child("function"));
    add_text_child(e, "scale", format_number(scale_));
  }

 private:
  FunctionPtr inner_;
  double scale_;
};

// ---------------------------------------------------------------------------------------------
// Natural splines of order 2m (degree 2m-1): the functions GCVSPL produces.
//
// A natural spline through values g_i at knots x_0 < ... < x_{n-1} is a polynomial of degree
// 2m-1 on each interval, has continuous derivatives up to order 2m-2, and is a polynomial of
// degree m-1 beyond each end (equivalently s^(k)(x_0) = s^(k)(x_{n-1}) = 0 for k = m..2m-2).

constexpr int kMaxHalfOrder = 8;

double factorial(int k) {
  double f = 1;
  for (int i = 2; i <= k; ++i) f *= i;
  return f;
}

// Value and two derivatives of sum_k a[k] dt^k (Horner), C known at compile time.
template <int C>
FunctionValue horner(const double* a, double dt) {
  double f = 0, df = 0, ddf = 0;
  for (int k = C - 1; k >= 0; --k) {
    ddf = ddf * dt + 2 * df;
    df = df * dt + f;
    f = f * dt + a[k];
  }
  return {f, df, ddf};
}

struct NaturalSpline {
  int m = 1;
  std::vector<double> x;
  std::vector<double> piece;  // (n-1) x 2m power coefficients in (t - x_i), lowest power first
  std::vector<double> left;   // m coefficients in (t - x_0), used for t < x_0
  std::vector<double> right;  // m coefficients in (t - x_{n-1}), used for t >= x_{n-1}
  // (n-1) / (x_{n-1} - x_0) when the knots are evenly spaced to within a quarter interval (the
  // interval of t is then guessed from it and checked), else 0 (bisection only)
  double inv_spacing = 0;

  // The interval [x_i, x_{i+1}) holding t, for x_0 <= t < x_{n-1} (NaN gives some interval).
  std::size_t interval(double t) const {
    const std::size_t n = x.size();
    const double* k = x.data();
    if (inv_spacing > 0) {
      const double u = (t - k[0]) * inv_spacing;
      if (u >= 0 && u < static_cast<double>(n - 1)) {  // false for NaN
        const std::size_t i = static_cast<std::size_t>(u);
        if (k[i] <= t) {
          if (t < k[i + 1]) return i;
          if (i + 2 < n && t < k[i + 2]) return i + 1;
        } else if (i > 0 && k[i - 1] <= t) {
          return i - 1;
        }
      }
    }
    // branchless bisection for the last i in [0, n-2] with x_i <= t
    const double* base = k;
    for (std::size_t len = n - 1; len > 1;) {
      const std::size_t half = len / 2;
      base = base[half] <= t ? base + half : base;
      len -= half;
    }
    return static_cast<std::size_t>(base - k);
  }

  template <int M>
  FunctionValue eval_order(double t) const {
    const std::size_t n = x.size();
    if (t < x[0]) return horner<M>(left.data(), t - x[0]);
    if (t >= x[n - 1]) return horner<M>(right.data(), t - x[n - 1]);
    const std::size_t i = interval(t);
    return horner<2 * M>(&piece[i * 2 * M], t - x[i]);
  }

  FunctionValue eval(double t) const {
    switch (m) {
      case 1: return eval_order<1>(t);
      case 2: return eval_order<2>(t);
      case 3: return eval_order<3>(t);
      case 4: return eval_order<4>(t);
      case 5: return eval_order<5>(t);
      case 6: return eval_order<6>(t);
      case 7: return eval_order<7>(t);
      default: return eval_order<8>(t);
    }
  }
};
static_assert(kMaxHalfOrder == 8, "NaturalSpline::eval dispatches half orders 1..8");

// ---------------------------------------------------------------------------------------------
// Woltring's smoothing: minimize sum w_i (y_i - g_i)^2 + p * integral (s^(m))^2 over natural
// splines s with s(x_i) = g_i.
//
// s^(m) is a spline of degree m-1 that vanishes outside [x_0, x_{n-1}], so s^(m) = sum_j c_j K_j
// with K_j the Peano kernel of the m-th divided difference on x_j..x_{j+m}
// ([x_j..x_{j+m}] f = integral K_j f^(m); K_j = N_j / ((m-1)! (x_{j+m} - x_j)), N_j the B-spline
// of order m on those knots). With Q the n x (n-m) matrix of divided-difference weights and
// R_jk = integral K_j K_k (banded): R c = Q'g and the penalty is c'Rc, so at the optimum
//   (R + p Q'W^-1 Q) c = Q'y,   g = y - p W^-1 Q c,   tr(I - A) = p tr(M^-1 Q'W^-1 Q),
// and only the band of M^-1 (M = R + p Q'W^-1 Q, half-bandwidth m) is needed for the trace.

struct SmoothingProblem {
  int m = 1;
  std::size_t n = 0, nq = 0;  // nq = n - m divided differences
  std::vector<double> y, w;
  std::vector<double> q;    // nq x (m+1): weight of x_{j+r} in divided difference j
  std::vector<double> r;    // nq x (m+1) lower band: r[j*(m+1)+d] = R(j, j-d)
  std::vector<double> qwq;  // same layout, (Q'W^-1 Q)(j, j-d)
  std::vector<double> qty;  // Q'y
  double p_scale = 1;       // trace(R) / trace(Q'W^-1 Q)
};

struct SmoothingResult {
  double p = 0;
  std::vector<double> g;
  double rss = 0;
  double trace = 0;  // tr(I - A)
};

// Gauss-Legendre nodes and weights on [-1, 1] (Newton on the Legendre polynomial P_k).
void gauss_legendre(int k, std::vector<double>& nodes, std::vector<double>& weights) {
  nodes.assign(k, 0);
  weights.assign(k, 0);
  const double pi = std::acos(-1.0);
  // P_k(t) and P_k'(t) by the three-term recurrence
  auto legendre = [k](double t, double& value, double& slope) {
    double p0 = 1, p1 = t;
    for (int j = 2; j <= k; ++j) {
      const double p2 = ((2 * j - 1) * t * p1 - (j - 1) * p0) / j;
      p0 = p1;
      p1 = p2;
    }
    value = p1;
    slope = k * (t * p1 - p0) / (t * t - 1);
  };
  for (int i = 0; i < k; ++i) {
    double t = std::cos(pi * (i + 0.75) / (k + 0.5)), value = 0, slope = 1;
    for (int it = 0; it < 100; ++it) {
      legendre(t, value, slope);
      const double step = value / slope;
      t -= step;
      if (std::abs(step) < 1e-16) break;
    }
    legendre(t, value, slope);
    nodes[i] = t;
    weights[i] = 2 / ((1 - t * t) * slope * slope);
  }
}

// B-spline of order m on the m+1 knots tau[0..m], at t (Cox-de Boor).
double bspline(const double* tau, int m, double t, std::vector<double>& work) {
  work.assign(m, 0.0);
  for (int r = 0; r < m; ++r) work[r] = (tau[r] <= t && t < tau[r + 1]) ? 1.0 : 0.0;
  for (int order = 2; order <= m; ++order)
    for (int r = 0; r + order <= m; ++r)
      work[r] = (t - tau[r]) / (tau[r + order - 1] - tau[r]) * work[r] +
                (tau[r + order] - t) / (tau[r + order] - tau[r + 1]) * work[r + 1];
  return work[0];
}

SmoothingProblem smoothing_problem(int m, const std::vector<double>& x,
                                   const std::vector<double>& y, const std::vector<double>& w) {
  SmoothingProblem pb;
  pb.m = m;
  pb.n = x.size();
  pb.nq = pb.n - m;
  pb.y = y;
  pb.w = w;
  const std::size_t band = m + 1;
  pb.q.assign(pb.nq * band, 0.0);
  for (std::size_t j = 0; j < pb.nq; ++j)
    for (int r = 0; r <= m; ++r) {
      double prod = 1;
      for (int l = 0; l <= m; ++l)
        if (l != r) prod *= x[j + r] - x[j + l];
      pb.q[j * band + r] = 1 / prod;
    }
  // Q'W^-1 Q and Q'y
  pb.qwq.assign(pb.nq * band, 0.0);
  pb.qty.assign(pb.nq, 0.0);
  for (std::size_t j = 0; j < pb.nq; ++j) {
    for (int r = 0; r <= m; ++r) pb.qty[j] += pb.q[j * band + r] * y[j + r];
    for (std::size_t d = 0; d <= static_cast<std::size_t>(m) && d <= j; ++d) {
      const std::size_t k = j - d;  // columns k <= j overlap on rows j..k+m
      double sum = 0;
      for (std::size_t i = j; i <= k + m; ++i)
        sum += pb.q[j * band + (i - j)] * pb.q[k * band + (i - k)] / w[i];
      pb.qwq[j * band + d] = sum;
    }
  }
  // R by Gauss-Legendre with m nodes per interval (exact: K_j K_k has degree 2m-2)
  pb.r.assign(pb.nq * band, 0.0);
  std::vector<double> nodes, weights, work, kval(m);
  gauss_legendre(m, nodes, weights);
  const double norm = factorial(m - 1);
  for (std::size_t a = 0; a + 1 < pb.n; ++a) {
    const double lo = x[a], hi = x[a + 1], half = (hi - lo) / 2;
    // kernels nonzero on [x_a, x_a+1]: j = a-m+1 .. a, within 0..nq-1
    const std::size_t j0 = a + 1 >= static_cast<std::size_t>(m) ? a + 1 - m : 0;
    const std::size_t j1 = std::min(a, pb.nq - 1);
    if (j0 > j1) continue;
    for (int gi = 0; gi < m; ++gi) {
      const double t = lo + half * (nodes[gi] + 1);
      for (std::size_t j = j0; j <= j1; ++j)
        kval[j - j0] = bspline(&x[j], m, t, work) / (norm * (x[j + m] - x[j]));
      for (std::size_t j = j0; j <= j1; ++j)
        for (std::size_t k = j0; k <= j; ++k)
          pb.r[j * band + (j - k)] += weights[gi] * half * kval[j - j0] * kval[k - j0];
    }
  }
  double tr_r = 0, tr_q = 0;
  for (std::size_t j = 0; j < pb.nq; ++j) {
    tr_r += pb.r[j * band];
    tr_q += pb.qwq[j * band];
  }
  pb.p_scale = tr_q > 0 ? tr_r / tr_q : 1.0;
  return pb;
}

// Buffers for smooth_at, reused across the trial p of one search.
struct SmoothingWork {
  std::vector<double> L, D, y, c, g, Z;
  explicit SmoothingWork(const SmoothingProblem& pb)
      : L(pb.nq * (pb.m + 1)), D(pb.nq), y(pb.nq), c(pb.nq), g(pb.n), Z(pb.nq * (pb.m + 1)) {}
};

// The smoothing spline for p: fitted values in work.g, RSS and tr(I - A) returned. M is the half
// order as a constant (the operations, and so the results, are those of any m).
template <int M>
void smooth_at_order(const SmoothingProblem& pb, double p, SmoothingWork& work, double& rss,
                     double& trace) {
  constexpr std::size_t m = M, band = M + 1;
  const std::size_t nq = pb.nq;
  const double* const r = pb.r.data();
  const double* const qwq = pb.qwq.data();
  double* const L = work.L.data();
  double* const D = work.D.data();
  double* const y = work.y.data();
  double* const c = work.c.data();
  double* const g = work.g.data();
  double* const Z = work.Z.data();
  // The three recurrences of each pass are independent: interleaving them (rather than running
  // one loop each) lets them overlap; every value gets the same operations in the same order.
  // Pass 1, ascending: M = R + p Q'W^-1 Q = L D L' (banded, L unit lower with m subdiagonals),
  // y = L^-1 Q'y, c = D^-1 y.
  for (std::size_t j = 0; j < nq; ++j) {
    // row j: L(j, j-d) for d = m..1, then D(j)
    const std::size_t reach = std::min(m, j);
    for (std::size_t d = reach; d >= 1; --d) {
      const std::size_t k = j - d;
      double v = r[j * band + d] + p * qwq[j * band + d];
      for (std::size_t e = d + 1; e <= reach; ++e) {
        const std::size_t i = j - e;  // i < k, within the band of both j and k
        v -= L[j * band + e] * L[k * band + (k - i)] * D[i];
      }
      L[j * band + d] = v / D[k];
    }
    double dj = r[j * band] + p * qwq[j * band];
    for (std::size_t d = 1; d <= reach; ++d) dj -= L[j * band + d] * L[j * band + d] * D[j - d];
    D[j] = dj;
    double yj = pb.qty[j];
    for (std::size_t d = 1; d <= reach; ++d) yj -= L[j * band + d] * y[j - d];
    y[j] = yj;
    c[j] = yj / dj;
  }
  // Pass 2, descending: c = L'^-1 c, and the band of Z = M^-1:
  // Z_ij = delta_ij / D_i - sum_{k=i+1..i+m} L_ki Z_kj (j >= i), Z[j*band + d] = Z(j, j-d);
  // every Z(k, j) read is within the band (|k - j| <= m)
  auto zget = [&](std::size_t a, std::size_t b) {
    return a < b ? Z[b * band + (b - a)] : Z[a * band + (a - b)];
  };
  for (std::size_t i = nq; i-- > 0;) {
    const std::size_t reach = std::min(m, nq - 1 - i);
    for (std::size_t d = 1; d <= reach; ++d) c[i] -= L[(i + d) * band + d] * c[i + d];
    for (std::size_t jd = reach; jd >= 1; --jd) {
      const std::size_t j = i + jd;
      double v = 0;
      for (std::size_t kd = 1; kd <= reach; ++kd) v -= L[(i + kd) * band + kd] * zget(i + kd, j);
      Z[j * band + jd] = v;
    }
    double v = 1 / D[i];
    for (std::size_t kd = 1; kd <= reach; ++kd) v -= L[(i + kd) * band + kd] * zget(i + kd, i);
    Z[i * band] = v;
  }
  // Pass 3, ascending: g = y - p W^-1 Q c (g_j is final once c_j is applied), RSS, tr(Z Q'W^-1 Q)
  std::copy(pb.y.begin(), pb.y.end(), g);
  rss = 0;
  double tr = 0;
  for (std::size_t j = 0; j < nq; ++j) {
    for (std::size_t k = 0; k <= m; ++k) g[j + k] -= p * pb.q[j * band + k] * c[j] / pb.w[j + k];
    rss += pb.w[j] * (pb.y[j] - g[j]) * (pb.y[j] - g[j]);
    tr += Z[j * band] * qwq[j * band];
    const std::size_t reach = std::min(m, j);
    for (std::size_t d = 1; d <= reach; ++d) tr += 2 * Z[j * band + d] * qwq[j * band + d];
  }
  for (std::size_t i = nq; i < pb.n; ++i) rss += pb.w[i] * (pb.y[i] - g[i]) * (pb.y[i] - g[i]);
  trace = p * tr;
}

// RSS and tr(I - A) for p (fitted values left in work.g).
void smooth_at(const SmoothingProblem& pb, double p, SmoothingWork& work, double& rss,
               double& trace) {
  switch (pb.m) {
    case 1: return smooth_at_order<1>(pb, p, work, rss, trace);
    case 2: return smooth_at_order<2>(pb, p, work, rss, trace);
    case 3: return smooth_at_order<3>(pb, p, work, rss, trace);
    case 4: return smooth_at_order<4>(pb, p, work, rss, trace);
    case 5: return smooth_at_order<5>(pb, p, work, rss, trace);
    case 6: return smooth_at_order<6>(pb, p, work, rss, trace);
    case 7: return smooth_at_order<7>(pb, p, work, rss, trace);
    default: return smooth_at_order<8>(pb, p, work, rss, trace);
  }
}

SmoothingResult smooth_at(const SmoothingProblem& pb, double p, SmoothingWork& work) {
  SmoothingResult out;
  out.p = p;
  smooth_at(pb, p, work, out.rss, out.trace);
  out.g = work.g;
  return out;
}

// ---------------------------------------------------------------------------------------------
// Building a natural spline through (x_i, g_i), as GCVSPL represents it: s^(m) = sum_j c_j K_j
// (the Peano kernels above) with R c = Q'g, the banded system of the smoothing problem at p = 0
// (its m-th divided differences of g are those of s). The power coefficients of each interval
// then come from local, well-conditioned steps:
// - derivatives m..2m-1 at x_i+ are those of the spline sum_j c_j K_j of order m (de Boor:
//   differences of its B-spline coefficients and B-spline values of lower orders at the knot);
// - derivatives 1..m-1 at x_i: on m neighbouring knots x_j, s = q + J with J the m-fold integral
//   of s^(m) from x_i (its Taylor data carried from knot to knot, 0 below order m at x_i) and q a
//   polynomial of degree m-1, which the m values g_j - J(x_j) give by Newton interpolation.
// Everything is O(n m^3), with one band solve of half-bandwidth m-1 (LDL', as GCVSPL solves its
// band systems). A solve for the derivatives at the knots instead (Hermite form) has a matrix
// whose condition number grows by two to three orders of magnitude per half order (7e3 for m = 4,
// 2e14 for m = 8 on even knots); here every step is well conditioned: on random data with knot
// spacings varying 20-fold, the values and two derivatives are within 1e-14 (relative) of the
// spline computed in quadruple precision for half orders 1..4, 2e-12 for 5..7 and 1e-10 for 8.
// Knots enter only through differences of nearby knots (never a knot plus an offset), so data
// late in a trial (x ~ 1000 s, h ~ 1 ms) are as accurate as data at 0.

// Gauss-Legendre rules with k = 1..kMaxHalfOrder nodes on [0, 1], computed once.
struct GaussRule {
  double node[kMaxHalfOrder] = {}, weight[kMaxHalfOrder] = {};
};

const GaussRule& unit_gauss_rule(int k) {
  static const std::vector<GaussRule> rules = [] {
    std::vector<GaussRule> r(kMaxHalfOrder + 1);
    std::vector<double> nodes, weights;
    for (int q = 1; q <= kMaxHalfOrder; ++q) {
      gauss_legendre(q, nodes, weights);
      for (int g = 0; g < q; ++g) {
        r[q].node[g] = (nodes[g] + 1) / 2;
        r[q].weight[g] = weights[g] / 2;
      }
    }
    return r;
  }();
  return rules[k];
}

// The knot interval [t_mu, t_mu+1] of a knot sequence t, for B-splines of order K (Cox-de Boor as
// de Boor's BSPLVB computes it, with the reciprocal knot spans formed once per interval).
template <int K>
struct KnotInterval {
  double inv[K][K] = {};  // inv[j][i] = 1 / (t_mu+i+1 - t_mu-j+i)
  double right[K] = {};   // t_mu+j+1 - t_mu
  double left[K] = {};    // t_mu - t_mu-j

  KnotInterval(const double* t, std::size_t mu) {
    for (int j = 0; j + 1 < K; ++j) {
      right[j] = t[mu + j + 1] - t[mu];
      left[j] = t[mu] - t[mu - j];
      for (int i = 0; i <= j; ++i) inv[j][i] = 1 / (t[mu + i + 1] - t[mu - j + i]);
    }
  }
  // b[r] = N_{mu-K+1+r, K}(t_mu + u); with `orders`, (*orders)[q][r] = N_{mu-q+r, q+1} too.
  void values(double u, double* b, double (*orders)[K][K] = nullptr) const {
    double dr[K], dl[K];
    b[0] = 1;
    if (orders) (*orders)[0][0] = 1;
    for (int j = 0; j + 1 < K; ++j) {
      dr[j] = right[j] - u;
      dl[j] = u + left[j];
      double saved = 0;
      for (int i = 0; i <= j; ++i) {
        const double term = b[i] * inv[j][i];
        b[i] = saved + dr[i] * term;
        saved = dl[j - i] * term;
      }
      b[j + 1] = saved;
      if (orders)
        for (int i = 0; i <= j + 1; ++i) (*orders)[j + 1][i] = b[i];
    }
  }
};

// p(u) = sum_k a[k] u^k rewritten in powers of (u - h): its Taylor coefficients at u = h.
template <int C>
void taylor_shift(double* a, double h) {
  for (int i = 0; i + 1 < C; ++i)
    for (int j = C - 2; j >= i; --j) a[j] += h * a[j + 1];
}

// Banded LDL' in place: a[j*W + d] = A(j, j-d) (d < W) becomes L(j, j-d) (d >= 1) and D(j)
// (d = 0); then b is overwritten by A^-1 b. Returns false unless A is positive definite.
template <int W>
bool band_ldlt_solve(std::size_t N, double* a, double* b) {
  for (std::size_t j = 0; j < N; ++j) {
    double* row = &a[j * W];
    const int reach = static_cast<int>(std::min<std::size_t>(W - 1, j));
    for (int d = reach; d >= 1; --d) {
      const std::size_t k = j - d;
      double v = row[d];
      for (int e = d + 1; e <= reach; ++e) v -= row[e] * a[k * W + (e - d)] * a[(j - e) * W];
      row[d] = v / a[k * W];
    }
    double dj = row[0];
    for (int d = 1; d <= reach; ++d) dj -= row[d] * row[d] * a[(j - d) * W];
    if (!(dj > 0) || !std::isfinite(dj)) return false;
    row[0] = dj;
  }
  for (std::size_t j = 0; j < N; ++j) {
    const int reach = static_cast<int>(std::min<std::size_t>(W - 1, j));
    for (int d = 1; d <= reach; ++d) b[j] -= a[j * W + d] * b[j - d];
  }
  for (std::size_t j = 0; j < N; ++j) b[j] /= a[j * W];
  for (std::size_t j = N; j-- > 0;) {
    const int reach = static_cast<int>(std::min<std::size_t>(W - 1, N - 1 - j));
    for (int d = 1; d <= reach; ++d) b[j] -= a[(j + d) * W + d] * b[j + d];
  }
  return true;
}

// Work space of at least `size` doubles for natural_spline, kept per thread between calls
// (fitting many columns one after another then allocates nothing but the results); one that grew
// beyond 4 MB is released at the next call.
double* spline_scratch(std::size_t size) {
  thread_local std::vector<double> scratch;
  constexpr std::size_t kKeep = std::size_t{1} << 19;  // doubles
  if (scratch.size() > kKeep && size <= kKeep) std::vector<double>().swap(scratch);
  if (scratch.size() < size) scratch.resize(size);
  return scratch.data();
}

// The natural spline of order 2M through (x_i, g_i) (M >= 2, n >= 2M): fills s.piece, s.right.
template <int M>
void natural_spline_coefficients(const std::vector<double>& x, const std::vector<double>& g,
                                 NaturalSpline& s) {
  constexpr int K2 = 2 * M;
  const std::size_t n = x.size(), nq = n - M;
  // work space: padded knots, kernel scales, R, c, B-spline coefficients of s^(M)
  const std::size_t nt = n + 2 * M, nk = nq + 2 * (M - 1), nr = nk * M, nb = n + M;
  double* const t = spline_scratch(nt + nk + nr + nq + nb);
  double* const kscale = t + nt;
  double* const Rp = kscale + nk;
  double* const c = Rp + nr;
  double* const bc = c + nq;
  // knots padded by M on each side (B-splines reaching them get coefficient 0): t[i + M] = x_i
  std::copy(x.begin(), x.end(), t + M);
  for (int q = 1; q <= M; ++q) {
    t[M - q] = x[0] - q * (x[1] - x[0]);
    t[n - 1 + M + q] = x[n - 1] + q * (x[n - 1] - x[n - 2]);
  }
  // K_j = kscale[j + M-1] N_j, kscale = 1 / ((M-1)! (x_j+M - x_j)), padded with M-1 zeros on
  // each side so that every interval sees M kernels (those beyond the real ones are 0)
  const double norm = factorial(M - 1);
  std::fill(kscale, kscale + nk, 0.0);
  for (std::size_t j = 0; j < nq; ++j) kscale[j + M - 1] = 1 / (norm * (x[j + M] - x[j]));
  // R (lower band of width M, rows padded likewise) by Gauss-Legendre with M nodes per interval
  // (exact: the integrand has degree 2M-2); on interval i kernel j = i-M+1+r is row i+r
  const GaussRule& rule = unit_gauss_rule(M);
  std::fill(Rp, Rp + nr, 0.0);
  for (std::size_t i = 0; i + 1 < n; ++i) {
    const KnotInterval<M> iv(t, i + M);
    const double h = x[i + 1] - x[i];
    double b[M], kv[M];
    for (int gi = 0; gi < M; ++gi) {
      iv.values(h * rule.node[gi], b);
      const double wgt = rule.weight[gi] * h;
      for (int r = 0; r < M; ++r) kv[r] = b[r] * kscale[i + r];
      for (int r = 0; r < M; ++r) {
        double* row = &Rp[(i + r) * M];
        const double wr = wgt * kv[r];
        for (int q = 0; q <= r; ++q) row[r - q] += wr * kv[q];
      }
    }
  }
  double* R = &Rp[(M - 1) * M];
  // c = R^-1 Q'g, Q'g the divided differences of order M of g
  {  // first order in bc (n values), then the higher ones in place; order M is Q'g
    for (std::size_t j = 0; j + 1 < n; ++j) bc[j] = (g[j + 1] - g[j]) / (x[j + 1] - x[j]);
    for (std::size_t ord = 2; ord <= static_cast<std::size_t>(M); ++ord)
      for (std::size_t j = 0; j + ord < n; ++j) bc[j] = (bc[j + 1] - bc[j]) / (x[j + ord] - x[j]);
    std::copy(bc, bc + nq, c);
  }
  if (!band_ldlt_solve<M>(nq, R, c)) std::fill(c, c + nq, kNaN);
  // s^(M) = sum_J bc[J] N_{J,M} over the padded knots (J = j + M; 0 beyond the real kernels)
  std::fill(bc, bc + nb, 0.0);
  for (std::size_t j = 0; j < nq; ++j) bc[j + M] = c[j] * kscale[j + M - 1];
  // high coefficients: a_M+r = s^(M+r)(x_i+) / (M+r)!
  double inv_fact[K2];
  for (int q = 0; q < K2; ++q) inv_fact[q] = 1 / factorial(q);
  for (std::size_t i = 0; i + 1 < n; ++i) {
    const KnotInterval<M> iv(t, i + M);
    double b[M], orders[M][M];
    iv.values(0.0, b, &orders);
    double cc[M];  // B-spline coefficients J = i+1+q of the r-th derivative (order M-r)
    for (int q = 0; q < M; ++q) cc[q] = bc[i + 1 + q];
    double* a = &s.piece[i * K2];
    for (int r = 0; r < M; ++r) {
      if (r > 0)
        for (int q = M - 1; q >= r; --q) {
          const std::size_t J = i + 1 + q;
          cc[q] = (M - r) * (cc[q] - cc[q - 1]) / (t[J + M - r] - t[J]);
        }
      double v = 0;
      for (int q = 0; q < M - r; ++q) v += cc[r + q] * orders[M - r - 1][q];
      a[M + r] = v * inv_fact[M + r];
    }
  }
  // low coefficients: a_l = s^(l)(x_i) / l! from the M knots j0..j0+M-1 around x_i
  constexpr std::size_t back = (M - 1) / 2;
  for (std::size_t i = 0; i < n; ++i) {
    const std::size_t j0 = std::min(i > back ? i - back : 0, n - M);
    double z[M] = {}, f[M] = {};  // Newton nodes relative to x_i (x_i first) and values g - J
    int cnt = 0;
    z[cnt] = 0;
    f[cnt++] = g[i];
    {  // forward: J's Taylor coefficients, 0 below order M at x_i
      double tau[K2] = {};
      for (std::size_t q = i; q + 1 < j0 + M; ++q) {
        const double* a = &s.piece[q * K2];
        for (int r = 0; r < M; ++r) tau[M + r] = a[M + r];
        taylor_shift<K2>(tau, x[q + 1] - x[q]);
        z[cnt] = x[q + 1] - x[i];
        f[cnt++] = g[q + 1] - tau[0];
      }
    }
    {  // backward: J = (polynomial of degree M-1) + (high part of the interval's polynomial)
      double tau[M] = {};
      for (std::size_t q = i; q > j0; --q) {
        const double h = x[q] - x[q - 1];
        const double* a = &s.piece[(q - 1) * K2];
        double hp[K2] = {};
        for (int r = 0; r < M; ++r) hp[M + r] = a[M + r];
        taylor_shift<K2>(hp, h);  // about x_q
        for (int l = 0; l < M; ++l) tau[l] -= hp[l];
        taylor_shift<M>(tau, -h);
        z[cnt] = x[q - 1] - x[i];
        f[cnt++] = g[q - 1] - tau[0];
      }
    }
    // Newton divided differences, then the power form in u = t - x_i
    for (int ord = 1; ord < M; ++ord)
      for (int q = M - 1; q >= ord; --q) f[q] = (f[q] - f[q - 1]) / (z[q] - z[q - ord]);
    double p[M] = {};
    p[0] = f[M - 1];
    for (int q = M - 2; q >= 0; --q) {  // p <- f[q] + (u - z_q) p
      for (int e = M - 1 - q; e >= 1; --e) p[e] = p[e - 1] - z[q] * p[e];
      p[0] = f[q] - z[q] * p[0];
    }
    p[0] = g[i];
    double* low = i + 1 < n ? &s.piece[i * K2] : s.right.data();
    for (int l = 0; l < M; ++l) low[l] = p[l];
  }
}

// The natural spline of order 2m through (x_i, g_i); x strictly increasing, n >= 2m.
NaturalSpline natural_spline(int m, std::vector<double> x, const std::vector<double>& g) {
  const std::size_t n = x.size(), mh = static_cast<std::size_t>(m);
  NaturalSpline s;
  s.m = m;
  s.piece.assign((n - 1) * 2 * mh, 0.0);
  s.right.assign(mh, 0.0);
  switch (m) {
    case 1:  // a broken line
      for (std::size_t i = 0; i + 1 < n; ++i) {
        s.piece[2 * i] = g[i];
        s.piece[2 * i + 1] = (g[i + 1] - g[i]) / (x[i + 1] - x[i]);
      }
      s.right[0] = g[n - 1];
      break;
    case 2: natural_spline_coefficients<2>(x, g, s); break;
    case 3: natural_spline_coefficients<3>(x, g, s); break;
    case 4: natural_spline_coefficients<4>(x, g, s); break;
    case 5: natural_spline_coefficients<5>(x, g, s); break;
    case 6: natural_spline_coefficients<6>(x, g, s); break;
    case 7: natural_spline_coefficients<7>(x, g, s); break;
    default: natural_spline_coefficients<8>(x, g, s); break;
  }
  s.left.assign(s.piece.begin(), s.piece.begin() + m);  // derivatives 0..m-1 at x_0
  // evenly spaced knots (to within a quarter interval): interval() guesses from the spacing
  if (x[n - 1] > x[0]) {
    const double spacing = (x[n - 1] - x[0]) / static_cast<double>(n - 1);
    bool even = true;
    for (std::size_t i = 0; i < n && even; ++i)
      even = std::abs(x[i] - (x[0] + spacing * static_cast<double>(i))) <= 0.25 * spacing;
    s.inv_spacing = even ? 1 / spacing : 0;
  }
  s.x = std::move(x);
  return s;
}

// ---------------------------------------------------------------------------------------------
// GCVSpline

class GcvSpline final : public Function {
 public:
  // `y` and `error_variance` are what the element says (written back as such); `fitted` are the
  // spline's values at the knots (nullptr: y itself, an interpolating spline).
  GcvSpline(int half_order, std::vector<double> x, std::vector<double> y, double error_variance,
            const std::vector<double>* fitted = nullptr)
      : half_order_(half_order),
        error_variance_(error_variance),
        y_(std::move(y)),
        spline_(natural_spline(half_order, std::move(x), fitted ? *fitted : y_)) {}
  FunctionValue eval(double t) const override { return spline_.eval(t); }
  std::string type() const override { return "GCVSpline"; }
  std::unique_ptr<Function> clone() const override { return std::make_unique<GcvSpline>(*this); }
  void write(pugi::xml_node parent) const override {
    auto e = parent.append_child("GCVSpline");
    add_text_child(e, "half_order", std::to_string(half_order_));
    add_text_child(e, "error_variance", format_number(error_variance_));
    add_text_child(e, "x", format_list(spline_.x));
    add_text_child(e, "y", format_list(y_));
  }

 private:
  int half_order_;
  double error_variance_;
  std::vector<double> y_;
  NaturalSpline spline_;
};

std::string check_gcv(int half_order, const std::vector<double>& x, const std::vector<double>& y) {
  if (half_order < 1 || half_order > kMaxHalfOrder)
    return fmt::format("<half_order> must be 1..{} (degree 2*half_order-1), found {}",
                       kMaxHalfOrder, half_order);
  return check_points(x, y, static_cast<std::size_t>(2 * half_order), Knots::increasing,
                      fmt::format(" (2*half_order for half_order {})", half_order));
}

// `with_spline` false leaves SplineFit::spline null (build_gcv builds its own).
SplineFit fit_spline(int m, const std::vector<double>& x, const std::vector<double>& y,
                     const SplineSmoothing& how, bool with_spline = true);

// OpenSim's GCVSpline::createSimTKFunction: error variance 0 (GCVSPL then ends with the smallest
// p it allows, i.e. interpolation), > 0 prescribed error variance (mode 3), < 0 GCV (mode 2).
FunctionPtr build_gcv(int m, std::vector<double> x, std::vector<double> y, double error_variance) {
  if (error_variance == 0) return std::make_shared<GcvSpline>(m, std::move(x), std::move(y), 0.0);
  SplineSmoothing how;
  how.mode =
      error_variance > 0 ? SplineSmoothing::Mode::error_variance : SplineSmoothing::Mode::gcv;
  how.value = error_variance > 0 ? error_variance : 0;
  const SplineFit fit = fit_spline(m, x, y, how, false);
  return std::make_shared<GcvSpline>(m, std::move(x), std::move(y), error_variance, &fit.fitted);
}

SplineFit fit_spline(int m, const std::vector<double>& x, const std::vector<double>& y,
                     const SplineSmoothing& how, bool with_spline) {
  using Mode = SplineSmoothing::Mode;
  const std::size_t n = x.size();
  SplineFit fit;
  auto finish = [&](const SmoothingResult& r, double p_scale) {
    fit.fitted = r.g;
    fit.p = r.p;
    fit.p_relative = r.p / p_scale;
    fit.mean_squared_residual = r.rss / n;
    fit.residual_dof = r.trace;
    const double trn = r.trace / n;
    fit.gcv = r.p > 0 ? fit.mean_squared_residual / (trn * trn) : kNaN;
    fit.error_variance = r.p > 0 ? r.rss / r.trace : kNaN;
    if (with_spline) fit.spline = std::make_shared<GcvSpline>(m, x, fit.fitted, 0.0);
    return fit;
  };
  const bool interpolate = how.mode == Mode::interpolate ||
                           (how.mode == Mode::smoothing_parameter && how.value == 0) ||
                           (how.mode == Mode::error_variance && how.value == 0) ||
                           (how.mode == Mode::residual_dof && how.value == 0);
  if (interpolate) {
    SmoothingResult r;
    r.g = y;
    return finish(r, 1.0);
  }
  const std::vector<double> w = how.weights.empty() ? std::vector<double>(n, 1.0) : how.weights;
  const SmoothingProblem pb = smoothing_problem(m, x, y, w);
  SmoothingWork work(pb);
  if (how.mode == Mode::smoothing_parameter)
    return finish(smooth_at(pb, how.value, work), pb.p_scale);

  // p is kept within [1e-15, 1e15] * p_scale, as GCVSPL keeps p*el within [eps, 1/eps]
  const double p_min = 1e-15 * pb.p_scale, p_max = 1e15 * pb.p_scale;
  auto at = [&](double p) { return smooth_at(pb, std::clamp(p, p_min, p_max), work); };
  // RSS and tr(I - A) only (no copy of the fitted values)
  auto trial = [&](double p, double& rss, double& trace) {
    smooth_at(pb, std::clamp(p, p_min, p_max), work, rss, trace);
  };
  if (how.mode == Mode::residual_dof) {
    // tr(I - A) grows with p: bisection on log p
    double lo = std::log(p_min), hi = std::log(p_max);
    double rss = 0, trace = 0;
    trial(p_max, rss, trace);
    if (trace <= how.value) {
      fit.message = "the requested residual degrees of freedom need p beyond the searched range";
      return finish(at(p_max), pb.p_scale);
    }
    for (int it = 0; it < 200 && hi - lo > 1e-12; ++it) {
      const double mid = (lo + hi) / 2;
      trial(std::exp(mid), rss, trace);
      (trace < how.value ? lo : hi) = mid;
    }
    return finish(at(std::exp((lo + hi) / 2)), pb.p_scale);
  }
  auto criterion = [&](double p) {
    double rss = 0, trace = 0;
    trial(p, rss, trace);
    const double esn = rss / n, trn = trace / n;
    if (how.mode == Mode::gcv) return esn / (trn * trn);
    return esn - how.value * (2 * trn - 1);  // predicted mean squared error (mode 3)
  };
  // GCVSPL's search: from a start p walk by factors of 2 downhill until the criterion rises again
  // (or p reaches its limit), then golden section on the bracket to a relative width of 1e-6.
  // GCVSPL starts at 1/el (its own matrix norms); p_scale is within a small factor of that, so the
  // same local minimum is found unless another one lies within that factor.
  double r1 = pb.p_scale, r2 = 2 * r1;
  double g2 = criterion(r2), g1 = criterion(r1);
  while (g1 <= g2) {
    if (r1 <= p_min) {
      fit.message = "the criterion decreases down to the smallest p searched (interpolation)";
      return finish(at(p_min), pb.p_scale);
    }
    r2 = r1, g2 = g1;
    r1 /= 2;
    g1 = criterion(r1);
  }
  double r3 = 2 * r2, g3 = criterion(r3);
  while (g3 <= g2) {
    if (r3 >= p_max) {
      fit.message = "the criterion decreases up to the largest p searched";
      return finish(at(p_max), pb.p_scale);
    }
    r2 = r3, g2 = g3;
    r3 *= 2;
    g3 = criterion(r3);
  }
  // golden section on [r1, r3]
  const double phi = (1 + std::sqrt(5.0)) / 2;
  double a = r1, b = r3;
  double alpha = (b - a) / phi;
  double c = b - alpha, d = a + alpha;  // a < c < d < b
  double gc = criterion(c), gd = criterion(d);
  for (int it = 0; it < 500; ++it) {
    if (gc <= gd) {
      b = d;
      if ((b - a) / (a + b) <= 1e-6) break;
      d = c, gd = gc;
      alpha /= phi;
      c = b - alpha, gc = criterion(c);
    } else {
      a = c;
      if ((b - a) / (a + b) <= 1e-6) break;
      c = d, gc = gd;
      alpha /= phi;
      d = a + alpha, gd = criterion(d);
    }
  }
  return finish(at((a + b) / 2), pb.p_scale);
}

// ---------------------------------------------------------------------------------------------
// reading

const char* const kTypes[] = {"SimmSpline",
                              "NaturalCubicSpline",
                              "natCubicSpline",
                              "GCVSpline",
                              "Constant",
                              "LinearFunction",
                              "PolynomialFunction",
                              "PiecewiseLinearFunction",
                              "PiecewiseConstantFunction",
                              "MultiplierFunction",
                              "Sine",
                              "StepFunction"};

std::string type_list() {
  std::string out;
  for (const char* t : kTypes) {
    if (!out.empty()) out += ", ";
    out += t;
  }
  return out;
}

struct XY {
  std::vector<double> x, y;
};

XY read_xy(const xml::Document& doc, const pugi::xml_node& e) {
  return {xml::numbers(doc, e.child("x")), xml::numbers(doc, e.child("y"))};
}

void fail_if(const xml::Document& doc, const pugi::xml_node& e, const std::string& message) {
  if (!message.empty()) throw doc.error(e, message);
}

double finite_number(const xml::Document& doc, const pugi::xml_node& e, const char* child,
                     double fallback) {
  const double v = xml::number(doc, e, child, fallback);
  if (!std::isfinite(v))
    throw doc.error(e.child(child),
                    fmt::format("<{}> must be a finite number, found {}", child, format_number(v)));
  return v;
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// public

bool is_function_type(const std::string& tag) {
  return std::any_of(std::begin(kTypes), std::end(kTypes), [&](const char* t) { return tag == t; });
}

FunctionPtr parse_function(const xml::Document& doc, const pugi::xml_node& e) {
  const std::string tag = e.name();
  if (tag == "SimmSpline" || tag == "NaturalCubicSpline" || tag == "natCubicSpline") {
    XY p = read_xy(doc, e);
    fail_if(doc, e, check_points(p.x, p.y, 2, Knots::non_decreasing, ""));
    return std::make_shared<SimmSpline>(std::move(p.x), std::move(p.y));
  }
  if (tag == "GCVSpline") {
    const double h = finite_number(doc, e, "half_order", 0);
    if (h != std::floor(h))
      throw doc.error(e.child("half_order"),
                      "<half_order> must be an integer, found " + format_number(h));
    XY p = read_xy(doc, e);
    const int m = static_cast<int>(std::clamp(h, -1.0, 1000.0));
    fail_if(doc, e, check_gcv(m, p.x, p.y));
    return build_gcv(m, std::move(p.x), std::move(p.y), finite_number(doc, e, "error_variance", 0));
  }
  if (tag == "PiecewiseLinearFunction" || tag == "PiecewiseConstantFunction") {
    XY p = read_xy(doc, e);
    fail_if(doc, e, check_points(p.x, p.y, 1, Knots::non_decreasing, ""));
    if (tag == "PiecewiseLinearFunction")
      return std::make_shared<PiecewiseLinear>(std::move(p.x), std::move(p.y));
    return std::make_shared<PiecewiseConstant>(std::move(p.x), std::move(p.y));
  }
  if (tag == "Constant") return make_constant(finite_number(doc, e, "value", 0));
  if (tag == "LinearFunction") {
    const pugi::xml_node c = e.child("coefficients");
    if (!c) return make_linear(1, 0);
    const auto v = xml::numbers(doc, c);
    if (v.size() != 2)
      throw doc.error(c,
                      fmt::format("expected 2 coefficients (slope intercept), found {}", v.size()));
    fail_if(doc, c, check_finite(v, "coefficients"));
    return make_linear(v[0], v[1]);
  }
  if (tag == "PolynomialFunction") {
    const pugi::xml_node c = e.child("coefficients");
    if (!c) return make_polynomial({1.0});
    auto v = xml::numbers(doc, c);
    if (v.empty()) throw doc.error(c, "expected at least one coefficient (highest power first)");
    fail_if(doc, c, check_finite(v, "coefficients"));
    return make_polynomial(std::move(v));
  }
  if (tag == "MultiplierFunction") {
    // OpenSim: <function><Inner/></function>; also accept the inner element directly
    FunctionPtr inner;
    if (const pugi::xml_node holder = e.child("function")) {
      inner = parse_function_in(doc, holder);
    } else {
      for (pugi::xml_node c = e.first_child(); c; c = c.next_sibling())
        if (c.type() == pugi::node_element && is_function_type(c.name())) {
          inner = parse_function(doc, c);
          break;
        }
    }
    if (!inner) throw doc.error(e, "needs the function it multiplies, in <function>");
    return make_multiplier(std::move(inner), finite_number(doc, e, "scale", 1));
  }
  if (tag == "Sine")
    return make_sine(finite_number(doc, e, "amplitude", 1), finite_number(doc, e, "omega", 1),
                     finite_number(doc, e, "phase", 0), finite_number(doc, e, "offset", 0));
  if (tag == "StepFunction") {
    const double t0 = finite_number(doc, e, "transition_start_time", 0.99);
    const double t1 = finite_number(doc, e, "transition_end_time", 1.01);
    if (t0 == t1)
      throw doc.error(e, fmt::format("transition_start_time and transition_end_time are both {}",
                                     format_number(t0)));
    return make_step(t0, t1, finite_number(doc, e, "start_value", 0),
                     finite_number(doc, e, "end_value", 1));
  }
  throw doc.error(e, "unknown function type '" + tag + "' (expected one of: " + type_list() + ")");
}

FunctionPtr parse_function_in(const xml::Document& doc, const pugi::xml_node& holder) {
  if (!holder) return nullptr;
  pugi::xml_node first;
  for (pugi::xml_node c = holder.first_child(); c; c = c.next_sibling()) {
    if (c.type() != pugi::node_element) continue;
    if (is_function_type(c.name())) return parse_function(doc, c);
    if (!first) first = c;
  }
  if (first)
    throw doc.error(holder, std::string("unknown function type '") + first.name() +
                                "' (expected one of: " + type_list() + ")");
  return nullptr;
}

pugi::xml_node write_function(const Function& f, pugi::xml_node parent, const std::string& name) {
  f.write(parent);
  pugi::xml_node e = parent.last_child();
  if (!name.empty()) e.prepend_attribute("name").set_value(name.c_str());
  return e;
}

FunctionPtr make_constant(double value) { return std::make_shared<ConstantFunction>(value); }

FunctionPtr make_linear(double slope, double intercept) {
  return std::make_shared<LinearFunction>(slope, intercept);
}

FunctionPtr make_multiplier(FunctionPtr inner, double scale) {
  if (!inner) throw std::invalid_argument("MultiplierFunction: the inner function is null");
  return std::make_shared<Multiplier>(std::move(inner), scale);
}

FunctionPtr make_polynomial(std::vector<double> coefficients) {
  if (coefficients.empty())
    throw std::invalid_argument("PolynomialFunction: needs at least one coefficient");
  throw_if(check_finite(coefficients, "coefficients"), "PolynomialFunction");
  return std::make_shared<PolynomialFunction>(std::move(coefficients));
}

FunctionPtr make_simm_spline(std::vector<double> x, std::vector<double> y) {
  throw_if(check_points(x, y, 2, Knots::non_decreasing, ""), "SimmSpline");
  return std::make_shared<SimmSpline>(std::move(x), std::move(y));
}

FunctionPtr make_piecewise_linear(std::vector<double> x, std::vector<double> y) {
  throw_if(check_points(x, y, 1, Knots::non_decreasing, ""), "PiecewiseLinearFunction");
  return std::make_shared<PiecewiseLinear>(std::move(x), std::move(y));
}

FunctionPtr make_piecewise_constant(std::vector<double> x, std::vector<double> y) {
  throw_if(check_points(x, y, 1, Knots::non_decreasing, ""), "PiecewiseConstantFunction");
  return std::make_shared<PiecewiseConstant>(std::move(x), std::move(y));
}

FunctionPtr make_gcv_spline(int half_order, std::vector<double> x, std::vector<double> y,
                            double error_variance) {
  throw_if(check_gcv(half_order, x, y), "GCVSpline");
  if (!std::isfinite(error_variance))
    throw std::invalid_argument("GCVSpline: error_variance must be a finite number");
  return build_gcv(half_order, std::move(x), std::move(y), error_variance);
}

FunctionPtr make_natural_cubic_spline(std::vector<double> x, std::vector<double> y) {
  return make_gcv_spline(2, std::move(x), std::move(y), 0.0);
}

FunctionPtr make_sine(double amplitude, double omega, double phase, double offset) {
  return std::make_shared<SineFunction>(amplitude, omega, phase, offset);
}

FunctionPtr make_step(double start_time, double end_time, double start_value, double end_value) {
  if (start_time == end_time)
    throw std::invalid_argument("StepFunction: the transition has zero length");
  return std::make_shared<StepFunction>(start_time, end_time, start_value, end_value);
}

std::string SplineSmoothing::validate(std::size_t n, int half_order) const {
  if (!weights.empty()) {
    if (weights.size() != n) return fmt::format("{} weights for {} points", weights.size(), n);
    for (std::size_t i = 0; i < n; ++i)
      if (!(weights[i] > 0) || !std::isfinite(weights[i]))
        return fmt::format("weight[{}] = {} is not a positive number", i,
                           format_number(weights[i]));
  }
  if (!std::isfinite(value)) return "value must be a finite number";
  switch (mode) {
    case Mode::interpolate:
    case Mode::gcv:
      return {};
    case Mode::smoothing_parameter:
      return value < 0 ? "the smoothing parameter must be >= 0" : std::string();
    case Mode::error_variance:
      return value < 0 ? "the error variance must be >= 0" : std::string();
    case Mode::residual_dof: {
      const double most = static_cast<double>(n) - half_order;
      if (value < 0 || value > most)
        return fmt::format("the residual degrees of freedom must be in [0, {}], found {}", most,
                           format_number(value));
      return {};
    }
  }
  return "unknown mode";
}

SplineFit gcv_smooth(int half_order, const std::vector<double>& x, const std::vector<double>& y,
                     const SplineSmoothing& how) {
  throw_if(check_gcv(half_order, x, y), "gcv_smooth");
  throw_if(how.validate(x.size(), half_order), "gcv_smooth");
  return fit_spline(half_order, x, y, how);
}

}  // namespace cohort
