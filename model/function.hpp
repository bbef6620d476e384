#pragma once
// OpenSim's one-argument functions (used by TransformAxis, MovingPathPoint, couplers), each with
// exact first and second derivatives. A Function never changes after it is built.
#include <pugixml.hpp>

#include <memory>
#include <string>
#include <vector>

#include "model/xml.hpp"

namespace cohort {

/// f(x), f'(x), f''(x) at one argument.
struct FunctionValue {
  double f = 0, df = 0, ddf = 0;
};

class Function {
 public:
  virtual ~Function() = default;
  /// Value and exact first and second derivatives at x.
  virtual FunctionValue eval(double x) const = 0;
  double value(double x) const { return eval(x).f; }
  /// OpenSim's type name ("SimmSpline", "MultiplierFunction", ...).
  virtual std::string type() const = 0;
  /// A deep copy (the scaler wraps copies in MultiplierFunction).
  virtual std::unique_ptr<Function> clone() const = 0;
  /// Writes this function as an OpenSim XML element (a child of `parent`).
  virtual void write(pugi::xml_node parent) const = 0;
};

using FunctionPtr = std::shared_ptr<const Function>;

/// Builds a function from its OpenSim element (<SimmSpline>, <Constant>, <LinearFunction>,
/// <NaturalCubicSpline>, <GCVSpline>, <PolynomialFunction>, <PiecewiseLinearFunction>,
/// <PiecewiseConstantFunction>, <MultiplierFunction>). An unknown type is an InputError naming
/// the element and its line.
FunctionPtr parse_function(const xml::Document& doc, const pugi::xml_node& element);

/// Finds the function element inside a holder such as <function> or <x_location> (the first
/// child element that is a known function type, or an InputError naming the holder). Returns
/// nullptr when the holder is empty or absent.
FunctionPtr parse_function_in(const xml::Document& doc, const pugi::xml_node& holder);

/// true when `tag` names a function type that parse_function accepts.
bool is_function_type(const std::string& tag);

/// Constructors used by code (joints built programmatically, scaling, tests).
FunctionPtr make_constant(double value);
FunctionPtr make_linear(double slope, double intercept);
FunctionPtr make_multiplier(FunctionPtr inner, double scale);

// --- additions (all additive; the declarations above are unchanged) ---------------------------
//
// Semantics, as OpenSim 4.x evaluates each type (opensim-core OpenSim/Common, Simbody SimTKmath):
// - SimmSpline (also read from <NaturalCubicSpline> and <natCubicSpline>: OpenSim renames those
//   types to SimmSpline on reading): the SIMM cubic spline (Forsythe-Malcolm-Moler end conditions:
//   third derivatives at the ends from divided differences; 3 points give the parabola through
//   them; 2 points a straight line). Outside [x0, xn] it continues along the end tangent:
//   f'' = 0 there.
// - GCVSpline: Woltring's natural spline of degree 2*half_order-1 (error_variance 0: interpolating;
//   > 0: smoothed for that error variance; < 0: smoothed by generalized cross-validation). Outside
//   [x0, xn] it is the polynomial of degree half_order-1 that continues the end knot (constant for
//   half_order 1, a straight line for 2, a parabola for 3). Intervals are closed on the left.
// - PiecewiseLinearFunction: straight segments, extended along the first/last segment; f'' = 0.
// - PiecewiseConstantFunction: y[k] on (x[k], x[k+1]), y[0] at and before x[0], y[n-1] at and
//   after x[n-1]; at an interior knot the SIMM bisection picks one side; f' = f'' = 0.
// - PolynomialFunction: <coefficients> highest power first (default "1").
// - LinearFunction: <coefficients>slope intercept</coefficients> (default "1 0").
// - Constant: <value> (default 0). MultiplierFunction: scale * f (scale default 1).
// - Sine: amplitude*sin(omega*x + phase) + offset. StepFunction: Simbody's quintic step from
//   start_value to end_value between transition_start_time and transition_end_time.

/// Writes `f` as a child of `parent` and returns the new element; `name` (when not empty) becomes
/// its name="..." attribute, as OpenSim 4.x writes an object property (<SimmSpline name="function">).
pugi::xml_node write_function(const Function& f, pugi::xml_node parent, const std::string& name = "");

/// More constructors. Bad arguments (lengths, too few points, x not increasing, not finite) throw
/// std::invalid_argument with the same message the .osim reader gives.
FunctionPtr make_polynomial(std::vector<double> coefficients_highest_power_first);
FunctionPtr make_simm_spline(std::vector<double> x, std::vector<double> y);
FunctionPtr make_piecewise_linear(std::vector<double> x, std::vector<double> y);
FunctionPtr make_piecewise_constant(std::vector<double> x, std::vector<double> y);
/// OpenSim's GCVSpline(degree = 2*half_order-1, x, y, error_variance); needs n >= 2*half_order.
FunctionPtr make_gcv_spline(int half_order, std::vector<double> x, std::vector<double> y,
                            double error_variance = 0);
/// A true natural cubic spline through the points (f'' = 0 at both ends, straight beyond them).
/// OpenSim has no such element (its <NaturalCubicSpline> is a SimmSpline), so this is a
/// GCVSpline with half_order 2 and error_variance 0, and writes itself as one.
FunctionPtr make_natural_cubic_spline(std::vector<double> x, std::vector<double> y);
FunctionPtr make_sine(double amplitude, double omega, double phase, double offset);
FunctionPtr make_step(double start_time, double end_time, double start_value, double end_value);

/// How gcv_smooth chooses the smoothing parameter p (Woltring's GCVSPL modes 1-4).
struct SplineSmoothing {
  enum class Mode {
    interpolate,          ///< p = 0: the spline passes through every point
    smoothing_parameter,  ///< p = value (see SplineFit::p for its definition)
    gcv,                  ///< p minimizes the generalized cross-validation function (mode 2)
    error_variance,       ///< the error variance is `value`: p minimizes the predicted mean
                          ///< squared error RSS/n - value*(2*tr(I-A)/n - 1) (mode 3; value 0
                          ///< gives interpolation)
    residual_dof,         ///< tr(I - A) = value, in [0, n - half_order] (mode 4)
  };
  /// Which criterion picks p. Default: GCV.
  Mode mode = Mode::gcv;
  /// p, the error variance (units of y squared), or the residual degrees of freedom; per mode.
  double value = 0;
  /// Weight of each point (> 0); empty means all 1 (OpenSim always uses 1).
  std::vector<double> weights;
  /// Empty when the options make sense for n points of half order m, else why not.
  std::string validate(std::size_t n, int half_order) const;
};

/// A smoothing spline and how it was chosen. A = influence ("hat") matrix, y_fit = A y.
struct SplineFit {
  /// The natural spline through `fitted` (a GCVSpline that writes as an interpolating one).
  FunctionPtr spline;
  /// s(x_i).
  std::vector<double> fitted;
  /// p in: minimize sum w_i (y_i - s(x_i))^2 + p * integral (s^(m))^2 dx, m = half_order.
  double p = 0;
  /// p relative to its natural scale trace(R)/trace(Q'W^-1 Q) (dimensionless).
  double p_relative = 0;
  /// RSS/n, RSS = sum w_i (y_i - s(x_i))^2.
  double mean_squared_residual = 0;
  /// tr(I - A): residual degrees of freedom.
  double residual_dof = 0;
  /// GCV function (RSS/n) / (tr(I-A)/n)^2 (NaN when p = 0).
  double gcv = 0;
  /// Error variance estimate RSS / tr(I - A) (NaN when p = 0).
  double error_variance = 0;
  /// Empty, or a note about the search (e.g. the optimum lies at the end of the searched range).
  std::string message;
};

/// Woltring's natural smoothing spline of degree 2*half_order-1 through (x, y): x strictly
/// increasing, n >= 2*half_order. p has GCVSPL's meaning, and for gcv / error_variance it is found
/// as GCVSPL does (from a start p, steps of 2 downhill to a bracket, then golden section to a
/// relative width of 1e-6): the local minimum found matches GCVSPL's unless the criterion has two
/// minima close to the start. O(n half_order^2) per trial p. Throws std::invalid_argument on bad
/// arguments; a search that ends at its p limits says so in SplineFit::message.
SplineFit gcv_smooth(int half_order, const std::vector<double>& x, const std::vector<double>& y,
                     const SplineSmoothing& how = {});

}  // namespace cohort
