// OpenSim's one-argument functions with exact first and second derivatives.
//
// Each type reproduces what OpenSim 4.x computes (opensim-core OpenSim/Common/*.cpp, and for the
// types OpenSim hands to Simbody, SimTKcommon Function.h and SimTKmath's Spline/GCVSPL); see the
// summary in function.hpp. The equations are re-derived here; no code was taken from either.
#include "model/function.hpp"

#include <fmt/format.h>

#include <Eigen/Dense>
#include <Eigen/SparseCore>
#include <Eigen/SparseLU>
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

// Value and two derivatives of sum_k a[k] dt^k (Horner).
FunctionValue eval_power(const double* a, int count, double dt) {
  double f = 0, df = 0, ddf = 0;
  for (int k = count - 1; k >= 0; --k) {
    ddf = ddf * dt + 2 * df;
    df = df * dt + f;
    f = f * dt + a[k];
  }
  return {f, df, ddf};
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

double factorial(int k) {
  double f = 1;
  for (int i = 2; i <= k; ++i) f *= i;
  return f;
}

struct NaturalSpline {
  int m = 1;
  std::vector<double> x;
  std::vector<double> piece;  // (n-1) x 2m power coefficients in (t - x_i), lowest power first
  std::vector<double> left;   // m coefficients in (t - x_0), used for t < x_0
  std::vector<double> right;  // m coefficients in (t - x_{n-1}), used for t >= x_{n-1}

  FunctionValue eval(double t) const {
    const std::size_t n = x.size();
    if (t < x[0]) return eval_power(left.data(), m, t - x[0]);
    if (t >= x[n - 1]) return eval_power(right.data(), m, t - x[n - 1]);
    // the interval [x_i, x_{i+1}) holding t (NaN falls through to the first one)
    std::size_t i = static_cast<std::size_t>(std::upper_bound(x.begin(), x.end(), t) - x.begin());
    i = i == 0 ? 0 : std::min(i - 1, n - 2);
    return eval_power(&piece[i * 2 * m], 2 * m, t - x[i]);
  }
};

// One interval of length h as a map from the derivatives 0..m-1 at its ends to the derivatives
// m..2m-1 at its ends. In scaled units (derivative k times h^k) the map does not depend on h:
// with A = left-end data, B = right-end data, C = scaled Taylor coefficients at the left end,
//   C_high = GA A + GB B  (left-end derivatives m..2m-1),
//   right-end derivatives m..2m-1 = RA A + RB B.
struct HermiteMaps {
  Eigen::MatrixXd GA, GB, RA, RB;
  explicit HermiteMaps(int m) {
    // sum_{k>=j} C_k / (k-j)! = B_j: split into known low (k < m) and unknown high parts
    Eigen::MatrixXd M0(m, m), T = Eigen::MatrixXd::Zero(m, m), E = Eigen::MatrixXd::Zero(m, m);
    for (int j = 0; j < m; ++j)
      for (int k = m; k < 2 * m; ++k) M0(j, k - m) = 1 / factorial(k - j);
    for (int j = 0; j < m; ++j)
      for (int l = j; l < m; ++l) T(j, l) = 1 / factorial(l - j);
    for (int k = m; k < 2 * m; ++k)
      for (int l = k; l < 2 * m; ++l) E(k - m, l - m) = 1 / factorial(l - k);
    const Eigen::MatrixXd P = M0.fullPivLu().inverse();
    GB = P;
    GA = -P * T;
    RA = E * GA;
    RB = E * GB;
  }
};

// The natural spline of order 2m through (x_i, g_i); needs n >= m + 1 (callers ask n >= 2m).
NaturalSpline natural_spline(int m, const std::vector<double>& x, const std::vector<double>& g) {
  const std::size_t n = x.size();
  const int mm1 = m - 1;
  // derivatives 0..m-1 at every knot
  std::vector<double> D(n * m, 0.0);
  for (std::size_t i = 0; i < n; ++i) D[i * m] = g[i];
  const HermiteMaps H(m);

  if (m >= 2) {
    // unknowns u_{i,l} = s^(l)(x_i) * s_i^l (l = 1..m-1), s_i = shortest neighbouring interval;
    // equations: s^(k) continuous at interior knots and 0 at the ends (k = m..2m-2), row k of
    // knot i scaled by s_i^k
    std::vector<double> scale(n);
    for (std::size_t i = 0; i < n; ++i) {
      const double a = i > 0 ? x[i] - x[i - 1] : std::numeric_limits<double>::infinity();
      const double b = i + 1 < n ? x[i + 1] - x[i] : std::numeric_limits<double>::infinity();
      scale[i] = std::min(a, b);
    }
    const Eigen::Index size = static_cast<Eigen::Index>(n) * mm1;
    std::vector<Eigen::Triplet<double>> entries;
    entries.reserve(static_cast<std::size_t>(size) * 2 * mm1);
    Eigen::VectorXd rhs = Eigen::VectorXd::Zero(size);
    auto row_of = [&](std::size_t knot, int k) {
      return static_cast<Eigen::Index>(knot) * mm1 + (k - m);
    };
    auto col_of = [&](std::size_t knot, int l) {
      return static_cast<Eigen::Index>(knot) * mm1 + (l - 1);
    };
    // coefficient of knot var's derivative l (scaled) in the equation for derivative k at knot eq
    auto add = [&](std::size_t eq, int k, std::size_t var, int l, double coefficient) {
      if (l == 0)
        rhs[row_of(eq, k)] -= coefficient * g[var];
      else
        entries.emplace_back(row_of(eq, k), col_of(var, l), coefficient);
    };
    for (std::size_t i = 0; i + 1 < n; ++i) {
      const double h = x[i + 1] - x[i];
      for (int k = m; k <= 2 * m - 2; ++k) {
        // interval i's right end enters knot i+1's equation with +, its left end knot i's with -
        const double row_right = std::pow(scale[i + 1] / h, k);
        const double row_left = -std::pow(scale[i] / h, k);
        for (int l = 0; l < m; ++l) {
          const double col_a = std::pow(h / scale[i], l);      // A_l = u_{i,l} * col_a
          const double col_b = std::pow(h / scale[i + 1], l);  // B_l = u_{i+1,l} * col_b
          add(i + 1, k, i, l, row_right * H.RA(k - m, l) * col_a);
          add(i + 1, k, i + 1, l, row_right * H.RB(k - m, l) * col_b);
          add(i, k, i, l, row_left * H.GA(k - m, l) * col_a);
          add(i, k, i + 1, l, row_left * H.GB(k - m, l) * col_b);
        }
      }
    }
    Eigen::SparseMatrix<double> A(size, size);
    A.setFromTriplets(entries.begin(), entries.end());
    Eigen::SparseLU<Eigen::SparseMatrix<double>> lu;
    lu.compute(A);
    Eigen::VectorXd u = lu.info() == Eigen::Success ? Eigen::VectorXd(lu.solve(rhs))
                                                    : Eigen::VectorXd::Constant(size, kNaN);
    for (std::size_t i = 0; i < n; ++i)
      for (int l = 1; l < m; ++l) D[i * m + l] = u[col_of(i, l)] / std::pow(scale[i], l);
  }

  NaturalSpline s;
  s.m = m;
  s.x = x;
  s.piece.assign((n - 1) * 2 * m, 0.0);
  Eigen::VectorXd A(m), B(m);
  for (std::size_t i = 0; i + 1 < n; ++i) {
    const double h = x[i + 1] - x[i];
    for (int l = 0; l < m; ++l) {
      A[l] = D[i * m + l] * std::pow(h, l);
      B[l] = D[(i + 1) * m + l] * std::pow(h, l);
    }
    const Eigen::VectorXd high = H.GA * A + H.GB * B;
    double* a = &s.piece[i * 2 * m];
    for (int k = 0; k < 2 * m; ++k)
      a[k] = (k < m ? A[k] : high[k - m]) / (std::pow(h, k) * factorial(k));
  }
  s.left.resize(m);
  s.right.resize(m);
  for (int k = 0; k < m; ++k) {
    s.left[k] = D[k] / factorial(k);
    s.right[k] = D[(n - 1) * m + k] / factorial(k);
  }
  return s;
}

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

SmoothingResult smooth_at(const SmoothingProblem& pb, double p) {
  const int m = pb.m;
  const std::size_t nq = pb.nq, band = m + 1;
  SmoothingResult out;
  out.p = p;
  // M = R + p Q'W^-1 Q = L D L' (banded, L unit lower with m subdiagonals)
  std::vector<double> L(nq * band, 0.0), D(nq, 0.0);
  auto Mjd = [&](std::size_t j, std::size_t d) {
    return pb.r[j * band + d] + p * pb.qwq[j * band + d];
  };
  for (std::size_t j = 0; j < nq; ++j) {
    // row j: L(j, j-d) for d = m..1, then D(j)
    for (std::size_t d = std::min<std::size_t>(m, j); d >= 1; --d) {
      const std::size_t k = j - d;
      double v = Mjd(j, d);
      for (std::size_t e = d + 1; e <= static_cast<std::size_t>(m) && e <= j; ++e) {
        const std::size_t i = j - e;  // i < k, within the band of both j and k
        v -= L[j * band + e] * L[k * band + (k - i)] * D[i];
      }
      L[j * band + d] = v / D[k];
    }
    double dj = Mjd(j, 0);
    for (std::size_t d = 1; d <= static_cast<std::size_t>(m) && d <= j; ++d)
      dj -= L[j * band + d] * L[j * band + d] * D[j - d];
    D[j] = dj;
  }
  // c = M^-1 Q'y
  std::vector<double> c(pb.qty);
  for (std::size_t j = 0; j < nq; ++j)
    for (std::size_t d = 1; d <= static_cast<std::size_t>(m) && d <= j; ++d)
      c[j] -= L[j * band + d] * c[j - d];
  for (std::size_t j = 0; j < nq; ++j) c[j] /= D[j];
  for (std::size_t j = nq; j-- > 0;)
    for (std::size_t d = 1; d <= static_cast<std::size_t>(m) && j + d < nq; ++d)
      c[j] -= L[(j + d) * band + d] * c[j + d];
  // g = y - p W^-1 Q c
  out.g = pb.y;
  for (std::size_t j = 0; j < nq; ++j)
    for (int r = 0; r <= m; ++r) out.g[j + r] -= p * pb.q[j * band + r] * c[j] / pb.w[j + r];
  for (std::size_t i = 0; i < pb.n; ++i)
    out.rss += pb.w[i] * (pb.y[i] - out.g[i]) * (pb.y[i] - out.g[i]);
  // band of Z = M^-1: Z_ij = delta_ij / D_i - sum_{k=i+1..i+m} L_ki Z_kj (j >= i), backwards
  std::vector<double> Z(nq * band, 0.0);  // Z[j*band + d] = Z(j, j-d)
  auto zget = [&](std::size_t a, std::size_t b) {
    if (a < b) std::swap(a, b);
    return a - b > static_cast<std::size_t>(m) ? 0.0 : Z[a * band + (a - b)];
  };
  for (std::size_t i = nq; i-- > 0;) {
    for (std::size_t jd = std::min<std::size_t>(m, nq - 1 - i); jd >= 1; --jd) {
      const std::size_t j = i + jd;
      double v = 0;
      for (std::size_t kd = 1; kd <= static_cast<std::size_t>(m) && i + kd < nq; ++kd)
        v -= L[(i + kd) * band + kd] * zget(i + kd, j);
      Z[j * band + jd] = v;
    }
    double v = 1 / D[i];
    for (std::size_t kd = 1; kd <= static_cast<std::size_t>(m) && i + kd < nq; ++kd)
      v -= L[(i + kd) * band + kd] * zget(i + kd, i);
    Z[i * band] = v;
  }
  double tr = 0;
  for (std::size_t j = 0; j < nq; ++j) {
    tr += Z[j * band] * pb.qwq[j * band];
    for (std::size_t d = 1; d <= static_cast<std::size_t>(m) && d <= j; ++d)
      tr += 2 * Z[j * band + d] * pb.qwq[j * band + d];
  }
  out.trace = p * tr;
  return out;
}

// ---------------------------------------------------------------------------------------------
// GCVSpline

class GcvSpline final : public Function {
 public:
  // `y` and `error_variance` are what the element says (written back as such); `fitted` are the
  // spline's values at the knots.
  GcvSpline(int half_order, std::vector<double> x, std::vector<double> y, double error_variance,
            const std::vector<double>& fitted)
      : half_order_(half_order),
        error_variance_(error_variance),
        y_(std::move(y)),
        spline_(natural_spline(half_order, x, fitted)) {}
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

constexpr int kMaxHalfOrder = 8;

std::string check_gcv(int half_order, const std::vector<double>& x, const std::vector<double>& y) {
  if (half_order < 1 || half_order > kMaxHalfOrder)
    return fmt::format("<half_order> must be 1..{} (degree 2*half_order-1), found {}",
                       kMaxHalfOrder, half_order);
  return check_points(x, y, static_cast<std::size_t>(2 * half_order), Knots::increasing,
                      fmt::format(" (2*half_order for half_order {})", half_order));
}

SplineFit fit_spline(int m, const std::vector<double>& x, const std::vector<double>& y,
                     const SplineSmoothing& how);

// OpenSim's GCVSpline::createSimTKFunction: error variance 0 (GCVSPL then ends with the smallest
// p it allows, i.e. interpolation), > 0 prescribed error variance (mode 3), < 0 GCV (mode 2).
FunctionPtr build_gcv(int m, std::vector<double> x, std::vector<double> y, double error_variance) {
  if (error_variance == 0) {
    std::vector<double> fitted = y;
    return std::make_shared<GcvSpline>(m, std::move(x), std::move(y), 0.0, fitted);
  }
  SplineSmoothing how;
  how.mode =
      error_variance > 0 ? SplineSmoothing::Mode::error_variance : SplineSmoothing::Mode::gcv;
  how.value = error_variance > 0 ? error_variance : 0;
  const SplineFit fit = fit_spline(m, x, y, how);
  return std::make_shared<GcvSpline>(m, std::move(x), std::move(y), error_variance, fit.fitted);
}

SplineFit fit_spline(int m, const std::vector<double>& x, const std::vector<double>& y,
                     const SplineSmoothing& how) {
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
    fit.spline = std::make_shared<GcvSpline>(m, x, fit.fitted, 0.0, fit.fitted);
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
  if (how.mode == Mode::smoothing_parameter) return finish(smooth_at(pb, how.value), pb.p_scale);

  // p is kept within [1e-15, 1e15] * p_scale, as GCVSPL keeps p*el within [eps, 1/eps]
  const double p_min = 1e-15 * pb.p_scale, p_max = 1e15 * pb.p_scale;
  auto at = [&](double p) { return smooth_at(pb, std::clamp(p, p_min, p_max)); };
  if (how.mode == Mode::residual_dof) {
    // tr(I - A) grows with p: bisection on log p
    double lo = std::log(p_min), hi = std::log(p_max);
    if (at(p_max).trace <= how.value) {
      fit.message = "the requested residual degrees of freedom need p beyond the searched range";
      return finish(at(p_max), pb.p_scale);
    }
    for (int it = 0; it < 200 && hi - lo > 1e-12; ++it) {
      const double mid = (lo + hi) / 2;
      (at(std::exp(mid)).trace < how.value ? lo : hi) = mid;
    }
    return finish(at(std::exp((lo + hi) / 2)), pb.p_scale);
  }
  auto criterion = [&](double p) {
    const SmoothingResult r = at(p);
    const double esn = r.rss / n, trn = r.trace / n;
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
