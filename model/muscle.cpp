// Muscle curves and rigid-tendon forces, passive elements and actuators. See muscle.hpp.
#include "model/muscle.hpp"

#include <algorithm>
#include <cmath>
#include <cctype>
#include <cstdlib>
#include <limits>

#include "model/error.hpp"

namespace cohort {

namespace {

constexpr double kSignificantReal = 1.4901161193847656e-08;  // SimTK::SignificantReal (sqrt eps)

// ---- quintic Bezier toolkit (OpenSim/Common/SegmentedQuinticBezierToolkit.cpp) -------------

struct Corner {
  std::array<double, 6> x, y;
};

Corner corner_control_points(double x0, double y0, double dydx0, double x1, double y1, double dydx1,
                             double curviness) {
  const double root_eps = std::sqrt(std::numeric_limits<double>::epsilon());
  double xC;
  if (std::abs(dydx0 - dydx1) > root_eps) xC = (y1 - y0 - x1 * dydx1 + x0 * dydx0) / (dydx0 - dydx1);
  else xC = (x1 + x0) / 2;
  const double yC = (xC - x1) * dydx1 + y1;
  const double x0m = x0 + curviness * (xC - x0), y0m = y0 + curviness * (yC - y0);
  const double x1m = x1 + curviness * (xC - x1), y1m = y1 + curviness * (yC - y1);
  return {{x0, x0m, x0m, x1m, x1m, x1}, {y0, y0m, y0m, y1m, y1m, y1}};
}

// a curve of Bézier corners, with its extrapolation beyond [x_min, x_max] (lines of the end slopes)
template <std::size_t N>
SmoothSegmentedCurve segmented_curve(const Corner (&p)[N], double x_min, double x_max, double y_min, double y_max,
                                     double dydx_min, double dydx_max) {
  SmoothSegmentedCurve out;
  for (const Corner& k : p) {
    out.ctrl_x.push_back(k.x);
    out.ctrl_y.push_back(k.y);
  }
  out.x_min = x_min;
  out.x_max = x_max;
  out.y_min = y_min;
  out.y_max = y_max;
  out.dydx_min = dydx_min;
  out.dydx_max = dydx_max;
  out.finalize();
  return out;
}

// B(u) and dB/du of a quintic Bezier curve with control values p
double bezier(double u, const std::array<double, 6>& p) {
  const double v = 1 - u;
  const double u2 = u * u, u3 = u2 * u, u4 = u3 * u, u5 = u4 * u;
  const double v2 = v * v, v3 = v2 * v, v4 = v3 * v, v5 = v4 * v;
  return p[0] * v5 + 5 * p[1] * u * v4 + 10 * p[2] * u2 * v3 + 10 * p[3] * u3 * v2 + 5 * p[4] * u4 * v + p[5] * u5;
}

double bezier_du(double u, const std::array<double, 6>& p) {
  const double v = 1 - u;
  const double u2 = u * u, u3 = u2 * u, u4 = u3 * u;
  const double v2 = v * v, v3 = v2 * v, v4 = v3 * v;
  return 5 * ((p[1] - p[0]) * v4 + 4 * (p[2] - p[1]) * u * v3 + 6 * (p[3] - p[2]) * u2 * v2 +
              4 * (p[4] - p[3]) * u3 * v + (p[5] - p[4]) * u4);
}

double scale_curviness(double c) { return 0.1 + 0.8 * c; }

double property(const Force& f, const std::string& key, double fallback) {
  const auto it = f.properties.find(key);
  if (it == f.properties.end()) return fallback;
  std::string s = it->second;
  const auto b = s.find_first_not_of(" \t\r\n");
  if (b == std::string::npos) return fallback;
  s = s.substr(b);
  char* end = nullptr;
  const double v = std::strtod(s.c_str(), &end);
  if (end == s.c_str()) {
    if (s.rfind("Inf", 0) == 0 || s.rfind("inf", 0) == 0) return std::numeric_limits<double>::infinity();
    if (s.rfind("-Inf", 0) == 0 || s.rfind("-inf", 0) == 0) return -std::numeric_limits<double>::infinity();
    throw InputError("", f.line, f.type + " '" + f.name + "': property " + key + " = '" + it->second + "' is no number");
  }
  return v;
}

bool bool_property(const Force& f, const std::string& key, bool fallback) {
  const auto it = f.properties.find(key);
  if (it == f.properties.end()) return fallback;
  std::string v;
  for (char c : it->second)
    if (!std::isspace(static_cast<unsigned char>(c))) v += static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  if (v == "true" || v == "1") return true;
  if (v == "false" || v == "0") return false;
  throw InputError("", f.line, f.type + " '" + f.name + "': property " + key + " = '" + it->second + "' is no boolean");
}

// Simbody's Function::Step: y0 -> y1 between x0 and x1 by 10t³ - 15t⁴ + 6t⁵
double simbody_step(double y0, double y1, double x0, double x1, double x) {
  if (x <= x0) return y0;
  if (x >= x1) return y1;
  const double t = (x - x0) / (x1 - x0);
  return y0 + (y1 - y0) * t * t * t * (10 - 15 * t + 6 * t * t);
}

}  // namespace

namespace {

// the Bezier parameter u of a segment with x(u) = x: Newton from the chord's estimate, kept
// inside a bisection bracket (x(u) rises monotonically on a segment)
double segment_parameter(const std::array<double, 6>& px, double x) {
  double lo = 0, hi = 1;
  const double span = px[5] - px[0];
  double u = span > 0 ? std::clamp((x - px[0]) / span, 0.0, 1.0) : 0.5;
  for (int k = 0; k < 100; ++k) {
    const double f = bezier(u, px) - x;
    if (std::abs(f) <= 1e-15) break;
    if (f < 0) lo = u;
    else hi = u;
    if (hi - lo <= 1e-16) break;
    const double df = bezier_du(u, px);
    double next = df != 0 ? u - f / df : 0.5 * (lo + hi);
    if (!(next > lo && next < hi)) next = 0.5 * (lo + hi);
    u = next;
  }
  return u;
}

}  // namespace

void SmoothSegmentedCurve::finalize() {
  // Bernstein to power basis: c_k = C(5,k) Σ_{i<=k} (−1)^(k−i) C(k,i) p_i
  static constexpr double C5[6] = {1, 5, 10, 10, 5, 1};
  static constexpr double C[6][6] = {{1}, {1, 1}, {1, 2, 1}, {1, 3, 3, 1}, {1, 4, 6, 4, 1}, {1, 5, 10, 10, 5, 1}};
  auto power = [&](const std::array<double, 6>& p) {
    std::array<double, 6> c{};
    for (int k = 0; k < 6; ++k) {
      double sum = 0;
      for (int i = 0; i <= k; ++i) sum += ((k - i) % 2 ? -1.0 : 1.0) * C[k][i] * p[i];
      c[k] = C5[k] * sum;
    }
    return c;
  };
  poly_x.clear();
  poly_y.clear();
  u_table.clear();
  for (std::size_t i = 0; i < ctrl_x.size(); ++i) {
    poly_x.push_back(power(ctrl_x[i]));
    poly_y.push_back(power(ctrl_y[i]));
    std::array<double, 33> t{};
    const auto& px = ctrl_x[i];
    for (int k = 0; k <= 32; ++k) t[k] = segment_parameter(px, px[0] + (px[5] - px[0]) * k / 32.0);
    u_table.push_back(t);
  }
}

double SmoothSegmentedCurve::value_slope(double x, double* dydx) const {
  if (x < x_min) {
    *dydx = dydx_min;
    return y_min + dydx_min * (x - x_min);
  }
  if (x > x_max) {
    *dydx = dydx_max;
    return y_max + dydx_max * (x - x_max);
  }
  std::size_t idx = ctrl_x.size() - 1;
  for (std::size_t i = 0; i < ctrl_x.size(); ++i)
    if (x >= ctrl_x[i][0] && x < ctrl_x[i][5]) {
      idx = i;
      break;
    }
  if (poly_x.size() != ctrl_x.size()) {
    const double u = segment_parameter(ctrl_x[idx], x);
    const double dxdu = bezier_du(u, ctrl_x[idx]);
    *dydx = dxdu != 0 ? bezier_du(u, ctrl_y[idx]) / dxdu : 0.0;
    return bezier(u, ctrl_y[idx]);
  }
  const auto& c = poly_x[idx];
  auto xu = [&](double u, double* d) {
    *d = c[1] + u * (2 * c[2] + u * (3 * c[3] + u * (4 * c[4] + u * 5 * c[5])));
    return c[0] + u * (c[1] + u * (c[2] + u * (c[3] + u * (c[4] + u * c[5]))));
  };
  // Newton from the chord's estimate inside a bisection bracket (x(u) rises on a segment)
  const auto& px = ctrl_x[idx];
  const double span = px[5] - px[0];
  double u = 0.5;
  if (span > 0) {
    const double pos = std::clamp((x - px[0]) / span, 0.0, 1.0) * 32;
    const int k = std::min(31, static_cast<int>(pos));
    const auto& t = u_table[idx];
    u = t[k] + (pos - k) * (t[k + 1] - t[k]);
  }
  double lo = 0, hi = 1, dxdu = 0;
  for (int k = 0; k < 100; ++k) {
    const double f = xu(u, &dxdu) - x;
    if (std::abs(f) <= 1e-15) break;
    if (f < 0) lo = u;
    else hi = u;
    if (hi - lo <= 1e-16) break;
    double next = dxdu != 0 ? u - f / dxdu : 0.5 * (lo + hi);
    if (!(next > lo && next < hi)) next = 0.5 * (lo + hi);
    u = next;
  }
  xu(u, &dxdu);
  const auto& d = poly_y[idx];
  const double dy = d[1] + u * (2 * d[2] + u * (3 * d[3] + u * (4 * d[4] + u * 5 * d[5])));
  *dydx = dxdu != 0 ? dy / dxdu : 0.0;
  return d[0] + u * (d[1] + u * (d[2] + u * (d[3] + u * (d[4] + u * d[5]))));
}

double SmoothSegmentedCurve::value(double x) const {
  if (x < x_min) return y_min + dydx_min * (x - x_min);
  if (x > x_max) return y_max + dydx_max * (x - x_max);
  // the segment that holds x (SegmentedQuinticBezierToolkit::calcIndex)
  std::size_t idx = ctrl_x.size() - 1;
  for (std::size_t i = 0; i < ctrl_x.size(); ++i)
    if (x >= ctrl_x[i][0] && x < ctrl_x[i][5]) {
      idx = i;
      break;
    }
  const auto& px = ctrl_x[idx];
  // u with x(u) = x: bisection to a bracket, then Newton (x(u) is monotonic on a segment)
  double lo = 0, hi = 1;
  for (int k = 0; k < 20; ++k) {
    const double mid = 0.5 * (lo + hi);
    if (bezier(mid, px) < x) lo = mid;
    else hi = mid;
  }
  double u = 0.5 * (lo + hi);
  for (int k = 0; k < 50; ++k) {
    const double f = bezier(u, px) - x;
    if (std::abs(f) <= 1e-15) break;
    const double df = bezier_du(u, px);
    if (df == 0) break;
    u = std::min(1.0, std::max(0.0, u - f / df));
  }
  return bezier(u, ctrl_y[idx]);
}

SmoothSegmentedCurve make_fiber_active_force_length_curve(double x0, double x1, double x2, double x3, double ylow,
                                                          double dydx, double curviness) {
  const double c = scale_curviness(curviness);
  const double x_delta = 0.05 * x2;
  const double xs = x2 - x_delta;
  const double y0 = 0, dydx0 = 0;
  const double y1 = 1 - dydx * (xs - x1);
  const double dydx01 = 1.25 * (y1 - y0) / (x1 - x0);
  const double x01 = x0 + 0.5 * (x1 - x0), y01 = y0 + 0.5 * (y1 - y0);
  const double x1s = x1 + 0.5 * (xs - x1), y1s = y1 + 0.5 * (1 - y1), dydx1s = dydx;
  const double y2 = 1, dydx2 = 0, y3 = 0, dydx3 = 0;
  const double x23 = (x2 + x_delta) + 0.5 * (x3 - (x2 + x_delta)), y23 = y2 + 0.5 * (y3 - y2);
  const double dydx23 = (y3 - y2) / ((x3 - x_delta) - (x2 + x_delta));
  const Corner p[5] = {corner_control_points(x0, ylow, dydx0, x01, y01, dydx01, c),
                       corner_control_points(x01, y01, dydx01, x1s, y1s, dydx1s, c),
                       corner_control_points(x1s, y1s, dydx1s, x2, y2, dydx2, c),
                       corner_control_points(x2, y2, dydx2, x23, y23, dydx23, c),
                       corner_control_points(x23, y23, dydx23, x3, ylow, dydx3, c)};
  return segmented_curve(p, x0, x3, ylow, ylow, 0, 0);
}

SmoothSegmentedCurve make_fiber_force_velocity_curve(double fmax_e, double dydx_c, double dydx_near_c,
                                                     double dydx_iso, double dydx_e, double dydx_near_e,
                                                     double conc_curviness, double ecc_curviness) {
  const double cC = scale_curviness(conc_curviness), cE = scale_curviness(ecc_curviness);
  const double xC = -1, yC = 0;
  const double xNearC = -0.9;
  const double yNearC = yC + 0.5 * dydx_near_c * (xNearC - xC) + 0.5 * dydx_c * (xNearC - xC);
  const double xIso = 0, yIso = 1;
  const double xE = 1, yE = fmax_e;
  const double xNearE = 0.9;
  const double yNearE = yE + 0.5 * dydx_near_e * (xNearE - xE) + 0.5 * dydx_e * (xNearE - xE);
  const Corner p[4] = {corner_control_points(xC, yC, dydx_c, xNearC, yNearC, dydx_near_c, cC),
                       corner_control_points(xNearC, yNearC, dydx_near_c, xIso, yIso, dydx_iso, cC),
                       corner_control_points(xIso, yIso, dydx_iso, xNearE, yNearE, dydx_near_e, cE),
                       corner_control_points(xNearE, yNearE, dydx_near_e, xE, yE, dydx_e, cE)};
  return segmented_curve(p, xC, xE, yC, yE, dydx_c, dydx_e);
}

SmoothSegmentedCurve make_fiber_force_velocity_inverse_curve(double fmax_e, double dydx_c, double dydx_near_c,
                                                             double dydx_iso, double dydx_e, double dydx_near_e,
                                                             double conc_curviness, double ecc_curviness) {
  const SmoothSegmentedCurve fv = make_fiber_force_velocity_curve(fmax_e, dydx_c, dydx_near_c, dydx_iso, dydx_e,
                                                                  dydx_near_e, conc_curviness, ecc_curviness);
  SmoothSegmentedCurve out;
  out.ctrl_x = fv.ctrl_y;
  out.ctrl_y = fv.ctrl_x;
  out.x_min = 0;
  out.x_max = fmax_e;
  out.y_min = -1;
  out.y_max = 1;
  out.dydx_min = 1 / dydx_c;
  out.dydx_max = 1 / dydx_e;
  out.finalize();
  return out;
}

SmoothSegmentedCurve make_fiber_force_length_curve(double e_zero, double e_iso, double k_low, double k_iso,
                                                   double curviness) {
  const double c = scale_curviness(curviness);
  const double x_zero = 1 + e_zero, y_zero = 0;
  const double x_iso = 1 + e_iso, y_iso = 1;
  const double dx = std::min(0.1 * (1.0 / k_iso), 0.1 * (x_iso - x_zero));
  const double x_low = x_zero + dx;
  const double x_foot = x_zero + 0.5 * (x_low - x_zero), y_foot = 0;
  const double y_low = y_foot + k_low * (x_low - x_foot);
  const Corner p[2] = {corner_control_points(x_zero, y_zero, 0, x_low, y_low, k_low, c),
                       corner_control_points(x_low, y_low, k_low, x_iso, y_iso, k_iso, c)};
  return segmented_curve(p, x_zero, x_iso, y_zero, y_iso, 0, k_iso);
}

SmoothSegmentedCurve make_tendon_force_length_curve(double e_iso, double k_iso, double f_toe, double curviness) {
  const double c = scale_curviness(curviness);
  const double x0 = 1.0, y0 = 0, dydx0 = 0;
  const double x_iso = 1.0 + e_iso, y_iso = 1;
  const double y_toe = f_toe, x_toe = (y_toe - 1) / k_iso + x_iso;
  const double x_foot = 1.0 + (x_toe - 1.0) / 10.0, y_foot = 0;
  const double y_toe_mid = y_toe * 0.5, x_toe_mid = (y_toe_mid - y_iso) / k_iso + x_iso;
  const double dydx_toe_mid = (y_toe_mid - y_foot) / (x_toe_mid - x_foot);
  const double x_toe_ctrl = x_foot + 0.5 * (x_toe_mid - x_foot);
  const double y_toe_ctrl = y_foot + dydx_toe_mid * (x_toe_ctrl - x_foot);
  const Corner p[2] = {corner_control_points(x0, y0, dydx0, x_toe_ctrl, y_toe_ctrl, dydx_toe_mid, c),
                       corner_control_points(x_toe_ctrl, y_toe_ctrl, dydx_toe_mid, x_toe, y_toe, k_iso, c)};
  return segmented_curve(p, x0, x_toe, y0, y_toe, dydx0, k_iso);
}

MuscleModel muscle_model(const Force& f) {
  MuscleKind kind = MuscleKind::Thelen2003;
  if (f.type.rfind("Millard2012", 0) == 0) kind = MuscleKind::Millard2012;
  else if (f.type == "DeGrooteFregly2016Muscle") kind = MuscleKind::DeGrooteFregly2016;
  return muscle_model(f, kind);
}

MuscleModel muscle_model(const Force& f, MuscleKind kind) {
  MuscleModel m;
  m.kind = kind;
  m.max_isometric_force = f.max_isometric_force;
  m.optimal_fiber_length = f.optimal_fiber_length;
  m.tendon_slack_length = f.tendon_slack_length;
  m.pennation_at_optimal = f.pennation_angle_at_optimal;
  m.max_contraction_velocity = f.max_contraction_velocity;
  const bool same_type = (kind == MuscleKind::Thelen2003 && f.type.rfind("Millard", 0) != 0 &&
                          f.type != "DeGrooteFregly2016Muscle") ||
                         (kind == MuscleKind::Millard2012 && f.type.rfind("Millard2012", 0) == 0) ||
                         (kind == MuscleKind::DeGrooteFregly2016 && f.type == "DeGrooteFregly2016Muscle");
  // a re-typed muscle keeps only the properties common to every Muscle (OpenSim's renameType)
  auto prop = [&](const std::string& key, double fallback) { return same_type ? property(f, key, fallback) : fallback; };
  const double default_max_penn = std::acos(0.1);
  switch (kind) {
    case MuscleKind::Thelen2003:
      m.fmax_tendon_strain = prop("FmaxTendonStrain", 0.04);
      m.fmax_muscle_strain = prop("FmaxMuscleStrain", 0.6);
      m.kshape_active = prop("KshapeActive", 0.45);
      m.kshape_passive = prop("KshapePassive", 5.0);
      m.af = prop("Af", 0.25);
      m.flen = prop("Flen", 1.4);
      m.fv_linear_extrap_threshold = prop("fv_linear_extrap_threshold", 0.95);
      m.maximum_pennation_angle = prop("maximum_pennation_angle", default_max_penn);
      m.minimum_activation = prop("minimum_activation", 0.01);
      m.activation_time_constant = prop("activation_time_constant", 0.015);
      m.deactivation_time_constant = prop("deactivation_time_constant", 0.050);
      break;
    case MuscleKind::Millard2012: {
      m.maximum_pennation_angle = prop("maximum_pennation_angle", default_max_penn);
      m.minimum_activation = prop("minimum_activation", 0.01);
      m.activation_time_constant = prop("activation_time_constant", 0.01);
      m.deactivation_time_constant = prop("deactivation_time_constant", 0.04);
      const std::string a = "ActiveForceLengthCurve/", v = "ForceVelocityCurve/";
      m.afl_parameters = {prop(a + "min_norm_active_fiber_length", 0.47 - 0.0259),
                          prop(a + "transition_norm_fiber_length", 0.73),
                          1.0,
                          prop(a + "max_norm_active_fiber_length", 1.8123),
                          prop(a + "minimum_value", 0.1),
                          prop(a + "shallow_ascending_slope", 0.8616),
                          1.0};
      m.fv_parameters = {prop(v + "max_eccentric_velocity_force_multiplier", 1.4),
                         prop(v + "concentric_slope_at_vmax", 0.0),
                         prop(v + "concentric_slope_near_vmax", 0.25),
                         prop(v + "isometric_slope", 5.0),
                         prop(v + "eccentric_slope_at_vmax", 0.0),
                         prop(v + "eccentric_slope_near_vmax", 0.15),
                         prop(v + "concentric_curviness", 0.6),
                         prop(v + "eccentric_curviness", 0.9)};
      const auto& A = m.afl_parameters;
      const auto& V = m.fv_parameters;
      m.active_force_length = make_fiber_active_force_length_curve(A[0], A[1], A[2], A[3], A[4], A[5], A[6]);
      m.force_velocity = make_fiber_force_velocity_curve(V[0], V[1], V[2], V[3], V[4], V[5], V[6], V[7]);
      // the inverse force-velocity curve: end slopes half the near-vmax slopes
      m.force_velocity_inverse =
          make_fiber_force_velocity_inverse_curve(V[0], 0.5 * V[2], V[2], V[3], 0.5 * V[5], V[5], V[6], V[7]);
      // FiberForceLengthCurve: the optional stiffnesses and curviness all given or all fitted
      const std::string p = "FiberForceLengthCurve/", t = "TendonForceLengthCurve/";
      const double e0 = prop(p + "strain_at_zero_force", 0.0), e1 = prop(p + "strain_at_one_norm_force", 0.7);
      const bool fpe_given = same_type && f.properties.count(p + "stiffness_at_low_force") &&
                             f.properties.count(p + "stiffness_at_one_norm_force") && f.properties.count(p + "curviness");
      m.fiber_force_length = make_fiber_force_length_curve(
          e0, e1, fpe_given ? prop(p + "stiffness_at_low_force", 0.2) : 0.2,
          fpe_given ? prop(p + "stiffness_at_one_norm_force", 2.0 / (e1 - e0)) : 2.0 / (e1 - e0),
          fpe_given ? prop(p + "curviness", 0.75) : 0.75);
      const double et = prop(t + "strain_at_one_norm_force", 0.049);
      const bool fse_given = same_type && f.properties.count(t + "stiffness_at_one_norm_force") &&
                             f.properties.count(t + "norm_force_at_toe_end") && f.properties.count(t + "curviness");
      m.tendon_force_length = make_tendon_force_length_curve(
          et, fse_given ? prop(t + "stiffness_at_one_norm_force", 1.375 / et) : 1.375 / et,
          fse_given ? prop(t + "norm_force_at_toe_end", 2.0 / 3.0) : 2.0 / 3.0, fse_given ? prop(t + "curviness", 0.5) : 0.5);
      m.fiber_damping = prop("fiber_damping", 0.1);
      if (m.fiber_damping < 0.001) m.fiber_damping = 0;
      m.ignore_tendon_compliance = same_type && bool_property(f, "ignore_tendon_compliance", false);
      break;
    }
    case MuscleKind::DeGrooteFregly2016:
      m.maximum_pennation_angle = default_max_penn;
      m.minimum_activation = 0;
      m.activation_time_constant = prop("activation_time_constant", 0.015);
      m.deactivation_time_constant = prop("deactivation_time_constant", 0.060);
      break;
  }
  // MuscleFixedWidthPennationModel::extendFinalizeFromProperties
  m.parallelogram_height = m.optimal_fiber_length * std::sin(m.pennation_at_optimal);
  m.maximum_sin_pennation = std::sin(m.maximum_pennation_angle);
  if (m.maximum_pennation_angle > kSignificantReal) m.minimum_fiber_length = m.parallelogram_height / m.maximum_sin_pennation;
  else m.minimum_fiber_length = m.optimal_fiber_length * 0.01;
  m.minimum_fiber_length_along_tendon = m.minimum_fiber_length * std::cos(m.maximum_pennation_angle);
  m.muscle_minimum_fiber_length = m.minimum_fiber_length;
  if (kind == MuscleKind::Millard2012) {
    const double min_active = m.active_force_length.x_min * m.optimal_fiber_length;
    m.muscle_minimum_fiber_length = std::max(kSignificantReal, std::max(min_active, m.minimum_fiber_length));
  }
  return m;
}

namespace {

double pennation_angle(const MuscleModel& m, double fiber_length) {
  if (m.pennation_at_optimal <= std::numeric_limits<double>::epsilon()) return 0;
  if (fiber_length > m.minimum_fiber_length) {
    const double s = m.parallelogram_height / fiber_length;
    return s < m.maximum_sin_pennation ? std::asin(s) : m.maximum_pennation_angle;
  }
  return m.maximum_pennation_angle;
}

double fixed_width_fiber_length(const MuscleModel& m, double mt_length) {
  const double along = mt_length - m.tendon_slack_length;
  if (along >= m.minimum_fiber_length_along_tendon)
    return std::sqrt(m.parallelogram_height * m.parallelogram_height + along * along);
  return m.minimum_fiber_length;
}

// Thelen2003Muscle::calcdlceN and calcDdlceDaFalFv
void thelen_dlceN(const MuscleModel& m, double a, double fal, double Fm, double& dlceN, double& dlcedFm) {
  const double af = m.af, flen = m.flen, afl = a * fal;
  const double Fm_asyC = 0, Fm_asyE = afl * flen, thresh = m.fv_linear_extrap_threshold;
  double b, db;
  if (Fm > Fm_asyC && Fm < Fm_asyE * thresh) {
    if (Fm <= afl) {
      b = afl + Fm / af;
      db = 1 / af;
    } else {
      b = ((2 + 2 / af) * (afl * flen - Fm)) / (flen - 1);
      db = ((2 + 2 / af) * (-1)) / (flen - 1);
    }
    dlceN = (0.25 + 0.75 * a) * (Fm - afl) / b;
    dlcedFm = (0.25 + 0.75 * a) / b - ((0.25 + 0.75 * a) * (Fm - afl) / (b * b)) * db;
  } else {
    double Fm0;
    if (Fm <= Fm_asyC) {
      Fm0 = Fm_asyC;
      b = afl + Fm0 / af;
      db = 1 / af;
    } else {
      Fm0 = thresh * Fm_asyE;
      b = ((2 + 2 / af) * (afl * flen - Fm0)) / (flen - 1);
      db = ((2 + 2 / af) * (-1)) / (flen - 1);
    }
    const double dlce0 = (0.25 + 0.75 * a) * (Fm0 - afl) / b;
    dlcedFm = (0.25 + 0.75 * a) / b - ((0.25 + 0.75 * a) * (Fm0 - afl) / (b * b)) * db;
    dlceN = dlce0 + dlcedFm * (Fm - Fm0);
  }
}

}  // namespace

double activation_rate(const MuscleModel& m, double u, double a) {
  a = std::clamp(a, m.minimum_activation, 1.0);
  const double tau = u > a ? m.activation_time_constant * (0.5 + 1.5 * a)
                           : m.deactivation_time_constant / (0.5 + 1.5 * a);
  return (u - a) / tau;
}

double passive_force_multiplier(const MuscleModel& m, double l) {
  if (m.kind != MuscleKind::Thelen2003 || l <= 1.0) return 0;
  return (std::exp(m.kshape_passive * (l - 1) / m.fmax_muscle_strain) - 1) / (std::exp(m.kshape_passive) - 1);
}

double thelen_fv_inverse(const MuscleModel& m, double a, double fal, double dlceN) {
  double ferr = 1;
  int iter = 0;
  double aFalFv = a * fal;
  while (std::abs(ferr) >= 1e-6 && iter < 100) {
    double d, dd;
    thelen_dlceN(m, a, fal, aFalFv, d, dd);
    ferr = d - dlceN;
    if (std::abs(dd) > kSignificantReal) aFalFv -= ferr / dd;
    ++iter;
  }
  return std::max(0.0, aFalFv / (a * fal));
}

RigidTendonFiber rigid_tendon_fiber(const MuscleModel& m, double lmt, double vmt, double a) {
  RigidTendonFiber r;
  const double lopt = m.optimal_fiber_length;
  const double vscale = lopt * m.max_contraction_velocity;
  switch (m.kind) {
    case MuscleKind::Thelen2003: {
      // Thelen2003Muscle::calcInextensibleTendonActiveFiberForce + calcActiveFiberForceAlongTendon
      r.fiber_length = fixed_width_fiber_length(m, lmt);
      if (r.fiber_length <= m.minimum_fiber_length) return r;
      r.pennation = pennation_angle(m, r.fiber_length);
      r.fiber_velocity = vmt * std::cos(r.pennation);
      const double ca = std::min(1.0, std::max(m.minimum_activation, a));
      r.norm_fiber_length = std::max(m.minimum_fiber_length, r.fiber_length) / lopt;
      r.norm_fiber_velocity = r.fiber_velocity / vscale;
      r.active_force_length = thelen_active_force_length(m, r.norm_fiber_length);
      r.force_velocity = thelen_fv_inverse(m, ca, r.active_force_length, r.norm_fiber_velocity);
      r.active_force = m.max_isometric_force * ca * r.active_force_length * r.force_velocity * std::cos(r.pennation);
      return r;
    }
    case MuscleKind::Millard2012: {
      r.fiber_length = fixed_width_fiber_length(m, lmt);
      r.pennation = pennation_angle(m, r.fiber_length);
      r.fiber_velocity = vmt * std::cos(r.pennation);
      if (r.fiber_length <= m.muscle_minimum_fiber_length) return r;
      const double ca = std::min(1.0, std::max(m.minimum_activation, a));
      r.norm_fiber_length = r.fiber_length / lopt;
      r.norm_fiber_velocity = r.fiber_velocity / vscale;
      r.active_force_length = m.active_force_length.value(r.norm_fiber_length);
      r.force_velocity = m.force_velocity.value(r.norm_fiber_velocity);
      // OpenSim evaluates this pennation angle at the normalized fiber length
      const double phi = pennation_angle(m, r.norm_fiber_length);
      r.active_force = m.max_isometric_force * (ca * r.active_force_length * r.force_velocity) * std::cos(phi);
      return r;
    }
    case MuscleKind::DeGrooteFregly2016: {
      const double w = m.parallelogram_height;
      const double along = lmt - m.tendon_slack_length;
      r.fiber_length = std::sqrt(along * along + w * w);
      r.pennation = std::asin(std::min(1.0, w / r.fiber_length));
      r.fiber_velocity = vmt * std::cos(r.pennation);
      r.norm_fiber_length = r.fiber_length / lopt;
      r.norm_fiber_velocity = r.fiber_velocity / vscale;
      auto gauss = [&](double b1, double b2, double b3, double b4) {
        const double l = r.norm_fiber_length;
        const double den = b3 + b4 * l;
        return b1 * std::exp(-0.5 * (l - b2) * (l - b2) / (den * den));
      };
      r.active_force_length = gauss(0.8150671134243542, 1.055033428970575, 0.162384573599574, 0.063303448465465) +
                              gauss(0.433004984392647, 0.716775413397760, -0.029947116970696, 0.200356847296188) +
                              gauss(0.1, 1.0, 0.353553390593274, 0.0);
      const double v = r.norm_fiber_velocity;
      const double d1 = -0.3211346127989808, d2 = -8.149, d3 = -0.374, d4 = 0.8825327733249912;
      const double t = d2 * v + d3;
      r.force_velocity = d1 * std::log(t + std::sqrt(t * t + 1)) + d4;
      r.active_force = m.max_isometric_force * a * r.active_force_length * r.force_velocity;
      return r;
    }
  }
  return r;
}

double coordinate_limit_force(const Model& model, const Force& f, double q, double qd) {
  const bool rot = model.coordinates[f.coordinate].motion == MotionType::Rotational;
  const double w = rot ? M_PI / 180.0 : 1.0;
  const double qup = w * property(f, "upper_limit", 0), qlow = w * property(f, "lower_limit", 0);
  const double Kup = property(f, "upper_stiffness", 1) / w, Klow = property(f, "lower_stiffness", 1) / w;
  const double damp = property(f, "damping", 0.001) / w;
  const double tr = property(f, "transition", 0.1);
  const double K_up = simbody_step(0.0, Kup, qup, qup + w * tr, q);
  const double K_low = simbody_step(Klow, 0.0, qlow - w * tr, qlow, q);
  const double f_up = -K_up * (q - qup);
  const double f_low = K_low * (qlow - q);
  const double f_damp = -damp * (K_up / Kup + K_low / Klow) * qd;
  return f_up + f_low + f_damp;
}

void angular_jacobian(const Model& model, const Workspace& ws, int b, Eigen::Ref<Eigen::MatrixXd> J) {
  J.setZero();
  for (int body = b; body > 0; body = model.bodies[body].parent) {
    const Joint& j = model.joints[body];
    for (int k = j.q_start; k < j.q_start + j.nq; ++k) J.col(k) = ws.S_G.col(k).head<3>();
  }
}

void actuator_generalized_force(const Model& model, const Workspace& ws, const Force& f,
                                Eigen::Ref<Eigen::VectorXd> tau) {
  tau.setZero();
  const int nq = model.nq();
  if (f.type == "CoordinateActuator" || f.type == "ActivationCoordinateActuator") {
    if (f.coordinate >= 0) tau[f.coordinate] = f.optimal_force;
    return;
  }
  if (f.type == "PointActuator") {
    const Transform& X = ws.X_GB[f.body];
    const Vec3 p_G = f.point_is_global ? f.point : X.apply(f.point);
    Vec3 d_G = f.force_is_global ? f.direction : Vec3(X.R * f.direction);
    const double n = d_G.norm();
    if (n > 0) d_G /= n;  // OpenSim normalizes the direction
    Eigen::MatrixXd J(3, nq);
    for (int k = 0; k < nq; ++k) J.col(k).setZero();
    for (int body = f.body; body > 0; body = model.bodies[body].parent) {
      const Joint& j = model.joints[body];
      for (int k = j.q_start; k < j.q_start + j.nq; ++k)
        J.col(k) = ws.S_G.col(k).tail<3>() + ws.S_G.col(k).head<3>().cross(p_G);
    }
    tau = f.optimal_force * (J.transpose() * d_G);
    return;
  }
  if (f.type == "TorqueActuator") {
    Vec3 axis = f.torque_is_global ? f.direction : Vec3(ws.X_GB[f.body].R * f.direction);
    const double n = axis.norm();
    if (n > 0) axis /= n;
    Eigen::MatrixXd JA(3, nq), JB(3, nq);
    angular_jacobian(model, ws, f.body, JA);
    angular_jacobian(model, ws, f.body2 < 0 ? 0 : f.body2, JB);
    tau = f.optimal_force * ((JA - JB).transpose() * axis);
    return;
  }
}

}  // namespace cohort

// ---- Thelen2003Muscle with an elastic tendon ------------------------------------------------

namespace cohort {

namespace {

// Thelen2003Muscle::calcfse's toe strain and linear stiffness (exact forms of the paper's
// rounded 0.609 ε0 and 1.712/ε0)
void thelen_tendon_constants(const MuscleModel& m, double& e_toe, double& k_lin) {
  const double e0 = m.fmax_tendon_strain, t1 = std::exp(3.0);
  e_toe = (99.0 * e0 * t1) / (166.0 * t1 - 67.0);
  k_lin = (67.0 / 100.0) / (e0 - e_toe);
}

}  // namespace

double thelen_tendon_force_multiplier(const MuscleModel& m, double tlN) {
  double e_toe, k_lin;
  thelen_tendon_constants(m, e_toe, k_lin);
  const double x = tlN - 1, k_toe = 3.0, f_toe = 0.33;
  if (x > e_toe) return k_lin * (x - e_toe) + f_toe;
  if (x > 0) return (f_toe / (std::exp(k_toe) - 1.0)) * (std::exp(k_toe * x / e_toe) - 1.0);
  return 0;
}

double thelen_tendon_force_multiplier_slope(const MuscleModel& m, double tlN) {
  double e_toe, k_lin;
  thelen_tendon_constants(m, e_toe, k_lin);
  const double x = tlN - 1, k_toe = 3.0, f_toe = 0.33;
  if (x > e_toe) return k_lin;
  if (x > 0) return (f_toe / (std::exp(k_toe) - 1.0)) * (k_toe / e_toe) * std::exp(k_toe * x / e_toe);
  return 0;
}

double thelen_active_force_length(const MuscleModel& m, double lceN) {
  const double x = lceN - 1;
  return std::exp(-x * x / m.kshape_active);
}

double thelen_norm_fiber_velocity(const MuscleModel& m, double a, double fal, double afalfv) {
  double d, dd;
  thelen_dlceN(m, a, fal, afalfv, d, dd);
  return d;
}

ElasticTendonFiber thelen_elastic_tendon_fiber(const MuscleModel& m, double lmt, double activation, double lce_state) {
  ElasticTendonFiber r;
  const double a = std::clamp(activation, m.minimum_activation, 1.0);
  const double lopt = m.optimal_fiber_length;
  r.fiber_length = std::max(m.minimum_fiber_length, lce_state);
  r.pennation = pennation_angle(m, r.fiber_length);
  const double cosphi = std::cos(r.pennation);
  r.tendon_length = lmt - r.fiber_length * cosphi;
  r.norm_fiber_length = r.fiber_length / lopt;
  r.norm_tendon_length = r.tendon_length / m.tendon_slack_length;
  r.active_force_length = thelen_active_force_length(m, r.norm_fiber_length);
  r.passive_force_length = passive_force_multiplier(m, r.norm_fiber_length);
  r.tendon_force_multiplier = thelen_tendon_force_multiplier(m, r.norm_tendon_length);
  const double afalfv = r.tendon_force_multiplier / cosphi - r.passive_force_length;
  r.force_velocity = afalfv / (a * r.active_force_length);
  r.norm_fiber_velocity = thelen_norm_fiber_velocity(m, a, r.active_force_length, afalfv);
  r.fiber_velocity = r.norm_fiber_velocity * m.max_contraction_velocity * lopt;
  if (lce_state <= m.minimum_fiber_length && r.norm_fiber_velocity <= 0) {
    r.clamped = true;
    r.fiber_velocity = r.norm_fiber_velocity = 0;
    r.force_velocity = 1;
  }
  r.tendon_force = r.tendon_force_multiplier * m.max_isometric_force;
  return r;
}

double thelen_equilibrium_fiber_length(const MuscleModel& m, double lmt, double activation, double* residual) {
  const double a = std::clamp(activation, m.minimum_activation, 1.0);
  // normalized force imbalance: fiber along the tendon minus tendon
  auto imbalance = [&](double l) {
    const double phi = pennation_angle(m, l), c = std::cos(phi);
    const double lN = l / m.optimal_fiber_length;
    const double fiber = (a * thelen_active_force_length(m, lN) + passive_force_multiplier(m, lN)) * c;
    return fiber - thelen_tendon_force_multiplier(m, (lmt - l * c) / m.tendon_slack_length);
  };
  double lo = m.minimum_fiber_length;
  double hi = std::max(lo, fixed_width_fiber_length(m, lmt));  // the tendon at its slack length
  double r_lo = imbalance(lo);
  if (r_lo >= 0 || hi <= lo) {
    if (residual) *residual = r_lo;
    return lo;
  }
  // the imbalance rises from < 0 (minimum length) to >= 0 (slack tendon): bisection with
  // secant steps where they stay inside the bracket
  double r_hi = imbalance(hi), l = hi, r = r_hi;
  for (int k = 0; k < 200 && hi - lo > 1e-15 * std::max(1.0, hi); ++k) {
    double trial = lo - r_lo * (hi - lo) / (r_hi - r_lo);
    if (!(trial > lo && trial < hi) || k % 3 == 2) trial = 0.5 * (lo + hi);
    l = trial;
    r = imbalance(l);
    if (r == 0) break;
    if (r < 0) {
      lo = l;
      r_lo = r;
    } else {
      hi = l;
      r_hi = r;
    }
  }
  if (residual) *residual = r;
  return l;
}

// ---- Millard2012EquilibriumMuscle with an elastic tendon ------------------------------------

MuscleModel millard_finalized(const MuscleModel& in) {
  if (in.kind != MuscleKind::Millard2012) return in;
  MuscleModel m = in;
  auto A = m.afl_parameters;
  auto V = m.fv_parameters;  // fmax_e, dydx_c, dydx_near_c, dydx_iso, dydx_e, dydx_near_e, curvinesses
  if (!m.ignore_tendon_compliance && !m.uses_fiber_damping()) {
    // the classic Hill model with an elastic tendon: keep it away from its singularities
    A[4] = std::max(A[4], 0.1);
    V[1] = std::max(V[1], 0.5 * V[2]);
    V[4] = std::max(V[4], 0.5 * V[5]);
  } else {
    m.minimum_activation = std::clamp(m.minimum_activation, 0.0, 1.0);
    A[4] = std::min(A[4], 0.0);
    V[1] = std::min(V[1], 0.0);
    V[4] = std::min(V[4], 0.0);
  }
  m.active_force_length = make_fiber_active_force_length_curve(A[0], A[1], A[2], A[3], A[4], A[5], A[6]);
  m.force_velocity = make_fiber_force_velocity_curve(V[0], V[1], V[2], V[3], V[4], V[5], V[6], V[7]);
  return m;
}

namespace {

// MuscleFixedWidthPennationModel::calcFiberLength(l_MT, l_T)
double fixed_width_fiber_length(const MuscleModel& m, double mt_length, double tendon_length) {
  const double along = mt_length - tendon_length;
  if (along >= m.minimum_fiber_length_along_tendon)
    return std::sqrt(m.parallelogram_height * m.parallelogram_height + along * along);
  return m.minimum_fiber_length;
}

// calc_DPennationAngle_DfiberLength
double dpennation_dlength(const MuscleModel& m, double l) {
  const double h = m.parallelogram_height;
  if (h <= 0 || l <= h) return 0;
  const double r = h / l;
  return (-r / l) / std::sqrt(1.0 - r * r);
}

// calcDampedNormFiberVelocity: v with F_iso (a f_AL f_V(v) + f_PE + β v) cos α = F_iso f_SE
double damped_norm_fiber_velocity(const MuscleModel& m, double a, double fal, double fpe, double fse, double cosphi,
                                  double* fv_out, const double* guess) {
  const double fiso = m.max_isometric_force, beta = m.fiber_damping;
  const double tol = std::max(1e-10 * fiso, kSignificantReal * 100);
  auto error = [&](double v, double* fv, double* derr) {
    double dfv = 0;
    *fv = m.force_velocity.value_slope(v, &dfv);
    if (derr) *derr = fiso * (a * fal * dfv + beta) * cosphi;
    return fiso * (a * fal * (*fv) + fpe + beta * v) * cosphi - fse * fiso;
  };
  double v = 0;
  if (guess && std::isfinite(*guess)) {
    v = std::clamp(*guess, -1.0, 1.0);
  } else {
    const double fv0 = (fse / std::max(cosphi, 0.01) - fpe) / (std::max(a, 0.01) * std::max(fal, 0.01));
    double dinv = 0;
    v = std::clamp(m.force_velocity_inverse.value_slope(fv0, &dinv), -1.0, 1.0);
  }
  double fv = 1, d = 0;
  for (int iter = 0; iter < 20; ++iter) {
    const double err = error(v, &fv, &d);
    if (std::abs(err) <= tol) {
      *fv_out = fv;
      return v;
    }
    if (std::abs(d) <= kSignificantReal) break;
    v -= err / d;
  }
  // Newton did not converge (OpenSim throws here): the error rises with v without bound
  // (f_V non-decreasing, β > 0), so bisect a bracket
  double lo = -1, hi = 1;
  while (error(lo, &fv, nullptr) > 0) lo = 2 * lo - 1;
  while (error(hi, &fv, nullptr) < 0) hi = 2 * hi + 1;
  for (int k = 0; k < 200 && hi - lo > 1e-14; ++k) {
    const double mid = 0.5 * (lo + hi);
    if (error(mid, &fv, nullptr) < 0) lo = mid;
    else hi = mid;
  }
  v = 0.5 * (lo + hi);
  error(v, &fv, nullptr);
  *fv_out = fv;
  return v;
}

}  // namespace

ElasticTendonFiber millard_elastic_tendon_fiber(const MuscleModel& m, double lmt, double vmt, double activation,
                                                double lce_state, double* velocity_guess) {
  ElasticTendonFiber r;
  const double a = std::clamp(activation, m.minimum_activation, 1.0);
  const double lopt = m.optimal_fiber_length, fiso = m.max_isometric_force, tsl = m.tendon_slack_length;
  const double vscale = lopt * m.max_contraction_velocity;
  const double lmin = m.muscle_minimum_fiber_length;
  r.fiber_length = m.ignore_tendon_compliance ? std::max(lmin, fixed_width_fiber_length(m, lmt, tsl))
                                              : std::max(lmin, lce_state);
  r.pennation = pennation_angle(m, r.fiber_length);
  const double cosphi = std::cos(r.pennation);
  r.tendon_length = lmt - r.fiber_length * cosphi;
  r.norm_fiber_length = r.fiber_length / lopt;
  r.norm_tendon_length = r.tendon_length / tsl;
  double slope = 0;  // (unused) value_slope is the faster evaluation
  r.active_force_length = m.active_force_length.value_slope(r.norm_fiber_length, &slope);
  r.passive_force_length = m.fiber_force_length.value_slope(r.norm_fiber_length, &slope);
  if (m.ignore_tendon_compliance) {
    if (r.tendon_length < tsl - kSignificantReal) {
      r.norm_fiber_velocity = 0;
      r.force_velocity = 1;
    } else {
      r.fiber_velocity = vmt * cosphi;
      r.norm_fiber_velocity = r.fiber_velocity / vscale;
      r.force_velocity = m.force_velocity.value_slope(r.norm_fiber_velocity, &slope);
    }
  } else {
    r.tendon_force_multiplier = m.tendon_force_length.value_slope(r.norm_tendon_length, &slope);
    if (m.uses_fiber_damping()) {
      r.norm_fiber_velocity = damped_norm_fiber_velocity(m, a, r.active_force_length, r.passive_force_length,
                                                         r.tendon_force_multiplier, cosphi, &r.force_velocity,
                                                         velocity_guess);
      if (velocity_guess) *velocity_guess = r.norm_fiber_velocity;
    } else {
      r.force_velocity = (r.tendon_force_multiplier / cosphi - r.passive_force_length) / (a * r.active_force_length);
      r.norm_fiber_velocity = m.force_velocity_inverse.value_slope(r.force_velocity, &slope);
    }
  }
  r.fiber_velocity = r.norm_fiber_velocity * vscale;
  // isFiberStateClamped (the length already clamped, so only the first condition can hold)
  if (r.fiber_length <= lmin && r.norm_fiber_velocity <= 0) {
    r.clamped = true;
    r.fiber_velocity = r.norm_fiber_velocity = 0;
    r.force_velocity = 1;
  }
  if (m.ignore_tendon_compliance) {
    double fm = 0;
    if (!r.clamped)
      fm = fiso * (a * r.active_force_length * r.force_velocity + r.passive_force_length +
                   m.fiber_damping * r.norm_fiber_velocity);
    fm = std::max(0.0, fm);
    r.tendon_force = fm * cosphi;
    r.tendon_force_multiplier = r.tendon_force / fiso;
  } else {
    r.tendon_force = r.tendon_force_multiplier * fiso;
  }
  return r;
}

double millard_equilibrium_fiber_length(const MuscleModel& m, double ml, double activation, double* residual) {
  const double tsl = m.tendon_slack_length, lopt = m.optimal_fiber_length, fiso = m.max_isometric_force;
  const double lmin = m.muscle_minimum_fiber_length;
  if (m.ignore_tendon_compliance) {
    if (residual) *residual = 0;
    return std::max(lmin, fixed_width_fiber_length(m, ml, tsl));
  }
  const double a = std::clamp(activation, m.minimum_activation, 1.0);
  const double tol = std::max(1e-8 * fiso, kSignificantReal * 10);
  const double sqrt_eps = std::sqrt(std::numeric_limits<double>::epsilon());
  double lce = std::max(lmin, fixed_width_fiber_length(m, ml, tsl * 1.01));
  double phi = 0, cosphi = 1, sinphi = 0, lceN = 0, tlN = 0, fal = 0, fpe = 0, fse = 0, dfal = 0, dfpe = 0, dfse = 0;
  double Fm = 0, ferr = 0, dferr = 0;
  auto update = [&] {
    phi = pennation_angle(m, lce);
    cosphi = std::cos(phi);
    sinphi = std::sin(phi);
    lceN = lce / lopt;
    tlN = (ml - lce * cosphi) / tsl;
    fal = m.active_force_length.value_slope(lceN, &dfal);
    fpe = m.fiber_force_length.value_slope(lceN, &dfpe);
    fse = m.tendon_force_length.value_slope(tlN, &dfse);
    Fm = fiso * (a * fal + fpe);  // f_V = 1, v = 0
    ferr = Fm * cosphi - fse * fiso;
  };
  auto partials = [&] {
    const double dphi = dpennation_dlength(m, lce);
    const double dFm = fiso * (a * dfal + dfpe) / lopt;
    const double dFmAT = dFm * cosphi + Fm * (-sinphi * dphi);
    const double dFt = dfse * fiso / tsl * (lce * sinphi * dphi - cosphi);
    dferr = dFmAT - dFt;
  };
  update();
  partials();
  double ferr_prev = ferr, lce_prev = lce;
  for (int iter = 0; std::abs(ferr) > tol && iter < 200; ++iter) {
    double h = 1.0;
    while (std::abs(ferr) >= std::abs(ferr_prev)) {
      const double delta = -h * ferr_prev / dferr;
      if (std::abs(delta) > kSignificantReal) {
        lce = lce_prev + delta;
      } else {
        lce = lce_prev - (delta > 0 ? 1.0 : delta < 0 ? -1.0 : 0.0) * sqrt_eps;
        h = 0;
      }
      if (lce < lmin) lce = lmin;
      update();
      if (h <= sqrt_eps) break;
      h *= 0.5;
    }
    ferr_prev = ferr;
    lce_prev = lce;
    partials();
  }
  if (residual) *residual = ferr / fiso;
  if (std::abs(ferr) < tol) return std::max(lmin, lce);
  if (lce <= lmin) return lmin;
  // Newton stalled (OpenSim throws): bisect the force imbalance between the minimum length
  // and the length of a slack tendon
  auto imbalance = [&](double l) {
    lce = l;
    update();
    return ferr;
  };
  double lo = lmin, hi = std::max(lmin, fixed_width_fiber_length(m, ml, tsl));
  if (imbalance(lo) >= 0 || hi <= lo) return lo;
  for (int k = 0; k < 200 && hi - lo > 1e-15 * std::max(1.0, hi); ++k) {
    const double mid = 0.5 * (lo + hi);
    if (imbalance(mid) < 0) lo = mid;
    else hi = mid;
  }
  if (residual) *residual = imbalance(0.5 * (lo + hi)) / fiso;
  return 0.5 * (lo + hi);
}

ElasticTendonFiber elastic_tendon_fiber(const MuscleModel& m, double lmt, double vmt, double activation,
                                        double fiber_length, double* velocity_guess) {
  if (m.kind == MuscleKind::Millard2012)
    return millard_elastic_tendon_fiber(m, lmt, vmt, activation, fiber_length, velocity_guess);
  return thelen_elastic_tendon_fiber(m, lmt, activation, fiber_length);
}

double equilibrium_fiber_length(const MuscleModel& m, double lmt, double activation) {
  if (m.kind == MuscleKind::Millard2012) return millard_equilibrium_fiber_length(m, lmt, activation);
  return thelen_equilibrium_fiber_length(m, lmt, activation);
}

}  // namespace cohort
