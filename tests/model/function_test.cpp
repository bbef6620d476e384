// Tests of OpenSim's one-argument functions: exact derivatives against central differences,
// analytic cases derived by hand, OpenSim's algorithms on a real model, Woltring's GCVSPL, the
// XML holders, round trips through write(), and the InputErrors of bad elements.
#include "model/function.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <pugixml.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "model/xml.hpp"
#include "tests/test_support.hpp"

namespace cohort {
namespace {

// ------------------------------------------------------------------------------------------------
// helpers

// Parses the root element of `text` as a function.
FunctionPtr parse_text(const std::string& text) {
  const xml::Document doc = xml::Document::from_string(text, "test.osim");
  return parse_function(doc, doc.root());
}

// The InputError that parsing `text` (root element, or inside the root as holder) gives.
InputError parse_error(const std::string& text, bool as_holder = false) {
  try {
    const xml::Document doc = xml::Document::from_string(text, "bad.osim");
    if (as_holder)
      parse_function_in(doc, doc.root());
    else
      parse_function(doc, doc.root());
  } catch (const InputError& e) {
    return e;
  }
  ADD_FAILURE() << "no InputError for:\n" << text;
  return InputError("", 0, "");
}

std::string xy_element(const std::string& tag, const std::vector<double>& x,
                       const std::vector<double>& y, const std::string& extra = "") {
  std::ostringstream s;
  s.precision(17);
  s << "<" << tag << ">" << extra << "<x>";
  for (double v : x) s << " " << v;
  s << "</x><y>";
  for (double v : y) s << " " << v;
  s << "</y></" << tag << ">";
  return s.str();
}

// Samples used throughout: 30 uneven knots and smooth data with a deterministic ripple.
struct Data {
  std::vector<double> x, y;
};
Data ripple_data() {
  Data d;
  for (int i = 0; i < 30; ++i) {
    const double xi = 0.1 * i + 0.03 * std::sin(1.7 * i);
    d.x.push_back(xi);
    d.y.push_back(std::sin(2 * xi) + 0.5 * xi + 0.05 * std::sin(37.0 * i));
  }
  return d;
}

// The right knee's anterior translation in subject01.osim (TransformAxis translation1 of
// CustomJoint knee_r, inside a MultiplierFunction with scale 1.14724), copied from the file.
const std::vector<double> kKneeX = {-2.0944,   -1.74533, -1.39626, -1.0472,  -0.698132, -0.349066,
                                    -0.174533, 0.197344, 0.337395, 0.490178, 1.52146,   2.0944};
const std::vector<double> kKneeY = {-0.0032, 0.00179,   0.00411,   0.0041,    0.00212,   -0.001,
                                    -0.0031, -0.005227, -0.005435, -0.005574, -0.005435, -0.00525};

// ------------------------------------------------------------------------------------------------
// derivatives against central differences, for every type

struct Case {
  std::string name;
  FunctionPtr f;
  std::vector<double> knots;  // where f'' (or f') may jump: no difference stencil straddles them
  double lo, hi;              // sampled range (reaches beyond the data on both sides)
};

// gtest prints a failing case by its name
void PrintTo(const Case& c, std::ostream* os) { *os << c.name; }

std::vector<Case> cases() {
  const Data d = ripple_data();
  std::vector<Case> c;
  c.push_back({"Constant", make_constant(2.5), {}, -3, 3});
  c.push_back({"Linear", make_linear(2, -1), {}, -3, 3});
  c.push_back({"Polynomial", make_polynomial({2, -3, 0.5, 4}), {}, -3, 3});
  c.push_back({"Sine", make_sine(1.5, 2.0, 0.3, -0.2), {}, -3, 3});
  c.push_back({"Step", make_step(0.2, 1.4, -1, 2), {0.2, 1.4}, -1, 3});
  c.push_back({"StepReversed", make_step(1.4, 0.2, -1, 2), {0.2, 1.4}, -1, 3});
  c.push_back({"SimmSplineKnee", make_simm_spline(kKneeX, kKneeY), kKneeX, -3, 3});
  c.push_back({"SimmSpline3", make_simm_spline({0, 1, 2}, {0, 1, 0}), {0, 1, 2}, -1, 3});
  c.push_back({"SimmSpline2", make_simm_spline({0, 1}, {1, 3}), {0, 1}, -1, 2});
  c.push_back({"PiecewiseLinear",
               make_piecewise_linear({0, 0.5, 1.5, 2}, {1, -1, 2, 0}),
               {0, 0.5, 1.5, 2},
               -1,
               3});
  c.push_back({"PiecewiseConstant",
               make_piecewise_constant({0, 0.5, 1.5, 2}, {1, -1, 2, 0}),
               {0, 0.5, 1.5, 2},
               -1,
               3});
  for (int m = 1; m <= 4; ++m)
    c.push_back(
        {"GcvSplineHalfOrder" + std::to_string(m), make_gcv_spline(m, d.x, d.y), d.x, -0.5, 3.3});
  c.push_back({"NaturalCubicSpline", make_natural_cubic_spline(d.x, d.y), d.x, -0.5, 3.3});
  SplineSmoothing gcv;
  c.push_back({"GcvSmoothedQuintic", gcv_smooth(3, d.x, d.y, gcv).spline, d.x, -0.5, 3.3});
  c.push_back({"GcvSplineErrorVariance", make_gcv_spline(2, d.x, d.y, 4e-4), d.x, -0.5, 3.3});
  c.push_back({"MultiplierKnee", make_multiplier(make_simm_spline(kKneeX, kKneeY), 1.14724), kKneeX,
               -3, 3});
  c.push_back({"MultiplierNested",
               make_multiplier(make_multiplier(make_sine(1, 3, 0, 0), -2), 0.25),
               {},
               -3,
               3});
  return c;
}

class EveryType : public ::testing::TestWithParam<Case> {};

TEST_P(EveryType, MatchCentralDifferences) {
  const Case& c = GetParam();
  const Function& f = *c.f;
  const double h = 1e-5;
  // scale of the function's derivatives, for a relative tolerance
  double scale = 1e-300;
  for (double t = c.lo; t <= c.hi; t += 0.01) {
    const FunctionValue v = f.eval(t);
    scale = std::max({scale, std::abs(v.df), std::abs(v.ddf)});
  }
  std::vector<double> points;
  for (double t = c.lo; t <= c.hi; t += 0.0173) points.push_back(t);
  for (double k : c.knots)
    for (double off : {-1e-3, -5e-5, 5e-5, 1e-3}) points.push_back(k + off);  // near knots
  int checked = 0;
  for (double t : points) {
    bool straddles = false;
    for (double k : c.knots) straddles = straddles || std::abs(t - k) < 3 * h;
    if (straddles) continue;
    const FunctionValue v = f.eval(t);
    const FunctionValue lo = f.eval(t - h), hi = f.eval(t + h);
    const double fd1 = (hi.f - lo.f) / (2 * h);
    const double fd2 = (hi.df - lo.df) / (2 * h);
    EXPECT_NEAR(v.df, fd1, 1e-6 * scale) << c.name << " f' at x = " << t;
    EXPECT_NEAR(v.ddf, fd2, 1e-6 * scale) << c.name << " f'' at x = " << t;
    EXPECT_EQ(v.f, f.value(t));
    ++checked;
  }
  EXPECT_GT(checked, 100);
}

// write() then parse gives the same type and bit-identical values; clone() too
TEST_P(EveryType, RoundTripThroughXmlAndClone) {
  const Case& c = GetParam();
  pugi::xml_document out;
  pugi::xml_node holder = out.append_child("function");
  c.f->write(holder);
  std::ostringstream text;
  out.save(text);
  const xml::Document doc = xml::Document::from_string(text.str(), "written.osim");
  const FunctionPtr back = parse_function_in(doc, doc.root());
  ASSERT_TRUE(back) << text.str();
  EXPECT_EQ(back->type(), c.f->type());
  const std::unique_ptr<Function> copy = c.f->clone();
  EXPECT_EQ(copy->type(), c.f->type());
  for (double t = c.lo; t <= c.hi; t += 0.0371) {
    const FunctionValue a = c.f->eval(t), b = back->eval(t), k = copy->eval(t);
    EXPECT_EQ(a.f, b.f) << c.name << " at " << t << "\n" << text.str();
    EXPECT_EQ(a.df, b.df) << c.name << " at " << t;
    EXPECT_EQ(a.ddf, b.ddf) << c.name << " at " << t;
    EXPECT_EQ(a.f, k.f);
    EXPECT_EQ(a.ddf, k.ddf);
  }
}

INSTANTIATE_TEST_SUITE_P(Function, EveryType, ::testing::ValuesIn(cases()),
                         [](const ::testing::TestParamInfo<Case>& info) {
                           return info.param.name;
                         });

// ------------------------------------------------------------------------------------------------
// SimmSpline

// Points (0,0), (1,1), (2,0), h = 1. SIMM's 3-point system
//   -s0 + s1 = 0,  s0 + 4 s1 + s2 = (y2-y1) - (y1-y0) = -2,  s1 - s2 = 0
// gives sigma = -1/3 everywhere, so d = 0, c = 3 sigma = -1, b0 = 1 - (s1 + 2 s0) = 2:
// the parabola 2x - x^2, continued along its end tangents (slopes 2 and -2).
TEST(FunctionSimmSpline, ThreePointsGiveTheParabolaByHand) {
  const FunctionPtr f = make_simm_spline({0, 1, 2}, {0, 1, 0});
  for (double t : {0.0, 0.25, 0.5, 1.0, 1.3, 1.75, 2.0}) {
    const FunctionValue v = f->eval(t);
    EXPECT_NEAR(v.f, 2 * t - t * t, 1e-15) << t;
    EXPECT_NEAR(v.df, 2 - 2 * t, 1e-15) << t;
    EXPECT_NEAR(v.ddf, -2, 1e-15) << t;
  }
  EXPECT_NEAR(f->value(-1), -2, 1e-15);
  EXPECT_NEAR(f->eval(-1).df, 2, 1e-15);
  EXPECT_EQ(f->eval(-1).ddf, 0);
  EXPECT_NEAR(f->value(3), -2, 1e-15);
  EXPECT_NEAR(f->eval(3).df, -2, 1e-15);
  EXPECT_EQ(f->eval(3).ddf, 0);
}

TEST(FunctionSimmSpline, TwoPointsGiveTheLine) {
  const FunctionPtr f = make_simm_spline({1, 3}, {2, 6});
  for (double t : {-1.0, 1.0, 2.0, 3.0, 5.0}) {
    EXPECT_NEAR(f->value(t), 2 * t, 1e-14);
    EXPECT_NEAR(f->eval(t).df, 2, 1e-14);
    EXPECT_EQ(f->eval(t).ddf, 0);
  }
}

// The end conditions match third divided differences, so points of a cubic give the cubic.
TEST(FunctionSimmSpline, ReproducesACubicInsideItsRange) {
  auto p = [](double t) { return 0.5 * t * t * t - t * t + 2 * t - 1; };
  auto dp = [](double t) { return 1.5 * t * t - 2 * t + 2; };
  const std::vector<double> x = {-1, -0.3, 0.2, 1.1, 1.5, 2.6};
  std::vector<double> y;
  for (double t : x) y.push_back(p(t));
  const FunctionPtr f = make_simm_spline(x, y);
  for (double t = -1; t <= 2.6; t += 0.013) {
    const FunctionValue v = f->eval(t);
    EXPECT_NEAR(v.f, p(t), 1e-12) << t;
    EXPECT_NEAR(v.df, dp(t), 1e-11) << t;
    EXPECT_NEAR(v.ddf, 3 * t - 2, 1e-10) << t;
  }
  // beyond: the end tangent, f'' = 0
  EXPECT_NEAR(f->value(3.6), p(2.6) + dp(2.6), 1e-11);
  EXPECT_NEAR(f->value(-2), p(-1) - dp(-1), 1e-11);
  EXPECT_EQ(f->eval(3.6).ddf, 0);
}

// Values of OpenSim's SimmSpline algorithm (opensim-core 0435b081d, OpenSim/Common/SimmSpline.cpp
// calcCoefficients/calcValue/calcDerivative, run in a scratch transcription) on the knee spline.
TEST(FunctionSimmSpline, KneeSplineMatchesOpenSimsAlgorithm) {
  const FunctionPtr f = make_simm_spline(kKneeX, kKneeY);
  struct Row {
    double t, f, df, ddf;
  };
  const Row rows[] = {
      {-2.5, -0.010689669209195545, 0.018465653868825298, 0},
      {-2.0944, -0.0032000000000000002, 0.018465653868825298, -0.024825097586180431},
      {-1.9, -6.9577203513001076e-05, 0.013790685520673678, -0.023271284596449442},
      {-0.5, 0.00054933111323003918, -0.0089930525280988924, -0.014217634508111634},
      {0.0, -0.0044998565175360132, -0.0056468842095570362, 0.023767834422454961},
      {0.25, -0.0053227571878179314, -0.0015640196275936373, 0.0084392671117913074},
      {1.0, -0.0056652777964533848, 0.0002459399440392846, 0.0012139744790588824},
      {2.0, -0.0052558123214514257, 0.00013278889562515201, -0.00142665347968919},
      {2.0944, -0.0052500000000000003, -1.3526141561142778e-05, -0.0016732413759526555},
      {2.5, -0.0052554862030171996, -1.3526141561142778e-05, 0},
  };
  for (const Row& r : rows) {
    const FunctionValue v = f->eval(r.t);
    EXPECT_NEAR(v.f, r.f, 1e-17) << r.t;
    EXPECT_NEAR(v.df, r.df, 1e-16) << r.t;
    EXPECT_NEAR(v.ddf, r.ddf, 1e-15) << r.t;
  }
}

TEST(FunctionSimmSpline, KneeSplineFromSubject01PassesThroughItsPoints) {
  REQUIRE_REFERENCE();
  const auto path = test::reference_dir() / "gait10dof18musc_walk" / "subject01.osim";
  const xml::Document doc(path.string());
  const pugi::xpath_node hit = doc.doc().select_node(
      "//CustomJoint[@name='knee_r']//TransformAxis[@name='translation1']/MultiplierFunction");
  ASSERT_TRUE(hit) << "no knee_r translation1 MultiplierFunction in " << path;
  const pugi::xml_node multiplier = hit.node();
  const pugi::xml_node spline = multiplier.child("function").child("SimmSpline");
  const std::vector<double> x = xml::numbers(doc, spline.child("x"));
  const std::vector<double> y = xml::numbers(doc, spline.child("y"));
  ASSERT_EQ(x, kKneeX);
  ASSERT_EQ(y, kKneeY);

  const FunctionPtr inner = parse_function_in(doc, multiplier.child("function"));
  const FunctionPtr scaled = parse_function(doc, multiplier);
  ASSERT_EQ(inner->type(), "SimmSpline");
  ASSERT_EQ(scaled->type(), "MultiplierFunction");
  for (std::size_t i = 0; i < x.size(); ++i) {
    EXPECT_NEAR(inner->value(x[i]), y[i], 1e-17) << "knot " << i;
    EXPECT_NEAR(scaled->value(x[i]), 1.14724 * y[i], 1e-17) << "knot " << i;
  }
  // C2 at the interior knots: both sides agree
  const double e = 1e-9;
  for (std::size_t i = 1; i + 1 < x.size(); ++i) {
    const FunctionValue a = inner->eval(x[i] - e), b = inner->eval(x[i] + e);
    EXPECT_NEAR(a.f, b.f, 1e-10);
    EXPECT_NEAR(a.df, b.df, 1e-9);
    EXPECT_NEAR(a.ddf, b.ddf, 1e-6);
  }
}

// OpenSim reads <NaturalCubicSpline> and <natCubicSpline> as SimmSpline
// (RegisterTypes_osimCommon.cpp: Object::renameType).
TEST(FunctionSimmSpline, NaturalCubicSplineElementIsReadAsSimmSpline) {
  const FunctionPtr simm = make_simm_spline(kKneeX, kKneeY);
  for (const char* tag : {"NaturalCubicSpline", "natCubicSpline"}) {
    const FunctionPtr f = parse_text(xy_element(tag, kKneeX, kKneeY));
    EXPECT_EQ(f->type(), "SimmSpline");
    for (double t = -3; t <= 3; t += 0.05) {
      EXPECT_EQ(f->value(t), simm->value(t));
      EXPECT_EQ(f->eval(t).ddf, simm->eval(t).ddf);
    }
  }
}

// ------------------------------------------------------------------------------------------------
// natural cubic spline (GCVSpline, half_order 2, interpolating)

TEST(FunctionNaturalCubicSpline, StraightLineIsExactEverywhere) {
  const FunctionPtr f = make_natural_cubic_spline({-1, 0.2, 0.5, 2, 3.7}, {-5, -1.4, -0.5, 4, 9.1});
  for (double t = -3; t <= 6; t += 0.07) {
    const FunctionValue v = f->eval(t);
    EXPECT_NEAR(v.f, 3 * t - 2, 1e-13) << t;
    EXPECT_NEAR(v.df, 3, 1e-13) << t;
    EXPECT_NEAR(v.ddf, 0, 1e-12) << t;
  }
}

// Points (0,0), (1,1), (2,1), (3,0), h = 1, M = s'' (OpenSim's GCVSpline needs 2*half_order = 4
// points). M0 = M3 = 0 and (h/6) M_{i-1} + (2h/3) M_i + (h/6) M_{i+1} = slope_i - slope_{i-1}:
//   4 M1 + M2 = 6 (0 - 1),  M1 + 4 M2 = 6 (-1 - 0)  =>  M1 = M2 = -1.2.
// So s = 1.2 x - 0.2 x^3 on [0, 1], s = 1 + 0.6 (x-1)(2-x) on [1, 2], mirrored on [2, 3], and
// straight beyond the ends with slopes s'(0) = 1.2 and s'(3) = -1.2.
TEST(FunctionNaturalCubicSpline, FourPointsByHand) {
  const FunctionPtr f = make_natural_cubic_spline({0, 1, 2, 3}, {0, 1, 1, 0});
  for (double t : {0.0, 0.25, 0.5, 0.9, 1.0}) {
    for (double u : {t, 3 - t}) {
      const FunctionValue v = f->eval(u);
      EXPECT_NEAR(v.f, 1.2 * t - 0.2 * t * t * t, 1e-15) << u;
      EXPECT_NEAR(v.df, (u == t ? 1 : -1) * (1.2 - 0.6 * t * t), 1e-14) << u;
      EXPECT_NEAR(v.ddf, -1.2 * t, 1e-14) << u;
    }
  }
  for (double t : {1.1, 1.5, 1.75}) {
    const FunctionValue v = f->eval(t);
    EXPECT_NEAR(v.f, 1 + 0.6 * (t - 1) * (2 - t), 1e-15) << t;
    EXPECT_NEAR(v.df, 0.6 * (3 - 2 * t), 1e-14) << t;
    EXPECT_NEAR(v.ddf, -1.2, 1e-14) << t;
  }
  EXPECT_NEAR(f->value(0.5), 0.575, 1e-15);
  EXPECT_NEAR(f->value(1.5), 1.15, 1e-15);
  EXPECT_NEAR(f->value(-1), -1.2, 1e-14);
  EXPECT_NEAR(f->value(4), -1.2, 1e-14);
  EXPECT_EQ(f->eval(-1).ddf, 0);
  EXPECT_EQ(f->eval(4).ddf, 0);
}

// sin on [0, pi] has f'' = 0 at both ends, so the natural spline's error is O(h^4) everywhere:
// at most (5/384) h^4 max|f''''| for the values.
TEST(FunctionNaturalCubicSpline, ReproducesSineToFourthOrder) {
  const double pi = std::acos(-1.0);
  const int n = 41;
  std::vector<double> x, y;
  for (int i = 0; i < n; ++i) {
    x.push_back(pi * i / (n - 1));
    y.push_back(std::sin(x.back()));
  }
  const double h = pi / (n - 1);
  const FunctionPtr f = make_natural_cubic_spline(x, y);
  for (double t = 0; t <= pi; t += 0.01) {
    const FunctionValue v = f->eval(t);
    EXPECT_NEAR(v.f, std::sin(t), 5.0 / 384 * std::pow(h, 4) * 1.01) << t;
    EXPECT_NEAR(v.df, std::cos(t), std::pow(h, 3)) << t;
    EXPECT_NEAR(v.ddf, -std::sin(t), h * h) << t;
  }
  EXPECT_NEAR(f->eval(0).ddf, 0, 1e-12);
  EXPECT_NEAR(f->eval(pi).ddf, 0, 1e-12);
}

// ------------------------------------------------------------------------------------------------
// GCVSpline

// Reference values: Woltring's GCVSPL as OpenSim runs it (Simbody f312d0dd,
// SimTKmath/Geometry/src/gcvspl.cpp, gcvspl with unit weights then splder at t; OpenSim's
// GCVSpline uses mode 3 with the element's error_variance), compiled standalone outside the
// project, on ripple_data(). Columns: t, f, f', f''.
struct Ref {
  double t, f, df, ddf;
};
const Ref kGcvInterpolating[3][6] = {
    {// half_order 1 (linear; constant beyond the ends)
     {-0.4, 0, 0, 0},
     {0, 0, 2.22963704657954, 0},
     {0.37, 0.82843268301593, 2.22551850228495, 0},
     {1.234, 1.19908665269928, -0.735427993971992, 0},
     {2.9, 0.880487819054613, 0, 0},
     {3.3, 0.880487819054613, 0, 0}},
    {// half_order 2 (cubic; straight beyond the ends)
     {-0.4, -0.91501615477681, 2.28754038694203, 0},
     {0, 0, 2.28754038694203, 0},
     {0.37, 0.833392987272367, 2.16600967027458, -2.27384944619245},
     {1.234, 1.19889033352503, -0.779010744438715, 2.63320196853899},
     {2.9, 0.932746318790362, 2.11832679739274, 0},
     {3.3, 1.78007703774746, 2.11832679739274, 0}},
    {// half_order 3 (quintic; a parabola beyond the ends)
     {-0.4, -1.29460365395315, 4.01466040112788, -3.89075633122505},
     {0, 0, 2.45835786863787, -3.89075633122505},
     {0.37, 0.835628667445007, 2.13383916144915, -3.48464243430587},
     {1.234, 1.19885090071431, -0.789189798934639, 2.53562033666571},
     {2.9, 0.943262632256914, 2.6790290653221, 10.8973948112048},
     {3.3, 2.88666584328214, 7.03798698980403, 10.8973948112048}},
};

void expect_matches(const Function& f, const Ref (&rows)[6], double tol, const std::string& what) {
  for (const Ref& r : rows) {
    const FunctionValue v = f.eval(r.t);
    EXPECT_NEAR(v.f, r.f, tol * (1 + std::abs(r.f))) << what << " f at " << r.t;
    EXPECT_NEAR(v.df, r.df, tol * (1 + std::abs(r.df))) << what << " f' at " << r.t;
    EXPECT_NEAR(v.ddf, r.ddf, tol * (1 + std::abs(r.ddf))) << what << " f'' at " << r.t;
  }
}

TEST(FunctionGcvSpline, InterpolatingSplinesMatchWoltring) {
  const Data d = ripple_data();
  for (int m = 1; m <= 3; ++m) {
    const FunctionPtr f = parse_text(xy_element(
        "GCVSpline", d.x, d.y,
        "<half_order>" + std::to_string(m) + "</half_order><error_variance>0</error_variance>"));
    EXPECT_EQ(f->type(), "GCVSpline");
    expect_matches(*f, kGcvInterpolating[m - 1], 1e-11, "half_order " + std::to_string(m));
    for (std::size_t i = 0; i < d.x.size(); ++i) EXPECT_NEAR(f->value(d.x[i]), d.y[i], 1e-14);
  }
}

// Beyond the data a natural spline of half order m is a polynomial of degree m-1, and it
// reproduces any polynomial of degree < m exactly, also beyond the data.
TEST(FunctionGcvSpline, ExtrapolatesWithDegreeHalfOrderMinusOne) {
  const Data d = ripple_data();
  const double a = d.x.front(), b = d.x.back();
  for (int m = 1; m <= 4; ++m) {
    const FunctionPtr f = make_gcv_spline(m, d.x, d.y);
    const FunctionValue at_a = f->eval(a), at_b = f->eval(b);
    for (double dt : {0.1, 0.7, 2.0}) {
      const FunctionValue l = f->eval(a - dt), r = f->eval(b + dt);
      if (m == 1) {
        EXPECT_EQ(l.f, at_a.f);
        EXPECT_EQ(r.f, at_b.f);
        EXPECT_EQ(l.df, 0);
        EXPECT_EQ(r.df, 0);
      }
      if (m == 2) {
        EXPECT_NEAR(l.f, at_a.f - dt * at_a.df, 1e-12);
        EXPECT_NEAR(r.f, at_b.f + dt * at_b.df, 1e-12);
        EXPECT_EQ(l.ddf, 0);
        EXPECT_EQ(r.ddf, 0);
      }
      if (m == 3) {
        EXPECT_NEAR(l.ddf, at_a.ddf, 1e-9);
        EXPECT_NEAR(r.ddf, at_b.ddf, 1e-9);
      }
    }
  }
  // polynomials of degree < m
  for (int m = 1; m <= 4; ++m) {
    auto p = [m](double t) {
      return m == 1 ? 1.5 : m == 2 ? 2 * t - 1 : m == 3 ? t * t - t + 2 : t * t * t - 2 * t;
    };
    std::vector<double> y;
    for (double t : d.x) y.push_back(p(t));
    const FunctionPtr f = make_gcv_spline(m, d.x, y);
    for (double t = -1; t <= 4; t += 0.09)
      EXPECT_NEAR(f->value(t), p(t), 1e-8) << "m " << m << " t " << t;
  }
}

TEST(FunctionGcvSpline, ReadsOpenSimsElementIgnoringWeightsAndCoefficients) {
  const FunctionPtr f = parse_text(
      "<GCVSpline name=\"active_force_length_curve\">\n"
      "  <half_order>3</half_order>\n"
      "  <error_variance>0</error_variance>\n"
      "  <x>0 0.4 0.8 1.0 1.2 1.6 2</x>\n"
      "  <y>0 0.2 0.9 1 0.9 0.2 0</y>\n"
      "  <weights>1 1 1 1 1 1 1</weights>\n"
      "  <coefficients>9 9 9 9 9 9 9</coefficients>\n"
      "</GCVSpline>");
  EXPECT_EQ(f->type(), "GCVSpline");
  EXPECT_NEAR(f->value(1.0), 1, 1e-14);
  EXPECT_NEAR(f->value(0.4), 0.2, 1e-14);
  EXPECT_NEAR(f->eval(1.0).df, 0, 1e-12);  // symmetric data
}

// error_variance > 0: GCVSPL mode 3; < 0: generalized cross-validation (mode 2). The p search
// differs from Woltring's (grid + golden section vs doubling + golden section), so values agree to
// the search tolerance.
const Ref kGcvVariance4e4[6] = {  // half_order 2, mode 3, variance 4e-4
    {-0.4, -0.899969553603981, 2.24428260866365, 0},
    {0, -0.00225651013852111, 2.24428260866365, 0},
    {0.37, 0.836322453992375, 2.2002048348327, -1.62847253102628},
    {1.234, 1.21024784506045, -0.850180085694567, -0.818241547302084},
    {2.9, 0.905907765765043, 1.66126840148763, 0},
    {3.3, 1.5704151263601, 1.66126840148763, 0}};
const Ref kGcvCubic[6] = {  // half_order 2, mode 2: gcv 7.18258531915e-05, tr(I-A) 11.9918691746
    {-0.4, -0.884779586489642, 2.21182112047508, 0},
    {0, -5.11382996086635e-05, 2.21182112047508, 0},
    {0.37, 0.831251144785549, 2.21782185252361, -1.32399803768722},
    {1.234, 1.20312835732713, -0.784140107217351, 0.336593566005919},
    {2.9, 0.921342039549896, 1.85370315169263, 0},
    {3.3, 1.66282330022695, 1.85370315169263, 0}};
const Ref kGcvQuintic[6] = {  // half_order 3, mode 2: gcv 5.45205422087e-05, tr(I-A) 16.3024289915
    {-0.4, -0.821123856628722, 1.9395209803268, 0.565729157496035},
    {0, -5.71318983201424e-05, 2.16581264332521, 0.565729157496035},
    {0.37, 0.831791602847314, 2.23330037024588, -1.27040724913807},
    {1.234, 1.2047869689316, -0.78815340781925, -0.60170019610857},
    {2.9, 0.927183560095881, 2.05172977442081, 3.3085406456602},
    {3.3, 2.01255872151702, 3.37514603268489, 3.3085406456602}};
const Ref kGcvDof20[6] = {  // half_order 2, mode 4, tr(I-A) = 20
    {-0.4, -0.912094423309862, 2.27323985238712, 0},
    {0, -0.002798482355013, 2.27323985238712, 0},
    {0.37, 0.838937184461135, 2.17425297249735, -1.81488366055444},
    {1.234, 1.2137858146059, -0.884042696954711, -1.11353985257326},
    {2.9, 0.899329959270097, 1.60491479273542, 0},
    {3.3, 1.54129587636426, 1.60491479273542, 0}};

TEST(FunctionGcvSpline, ErrorVarianceElementsSmoothLikeOpenSim) {
  const Data d = ripple_data();
  const FunctionPtr variance = parse_text(xy_element(
      "GCVSpline", d.x, d.y, "<half_order>2</half_order><error_variance>0.0004</error_variance>"));
  expect_matches(*variance, kGcvVariance4e4, 1e-6, "error_variance 4e-4");
  const FunctionPtr gcv = parse_text(xy_element(
      "GCVSpline", d.x, d.y, "<half_order>3</half_order><error_variance>-1</error_variance>"));
  expect_matches(*gcv, kGcvQuintic, 1e-5, "error_variance -1 (GCV)");
}

// ------------------------------------------------------------------------------------------------
// gcv_smooth

TEST(FunctionGcvSmooth, GcvMatchesWoltring) {
  const Data d = ripple_data();
  SplineSmoothing how;  // GCV
  const SplineFit cubic = gcv_smooth(2, d.x, d.y, how);
  expect_matches(*cubic.spline, kGcvCubic, 1e-6, "cubic GCV");
  EXPECT_NEAR(cubic.gcv, 7.18258531915e-05, 1e-12);
  EXPECT_NEAR(cubic.residual_dof, 11.9918691746, 1e-4);
  EXPECT_NEAR(cubic.mean_squared_residual, 1.14765683608e-05, 1e-10);
  EXPECT_TRUE(cubic.message.empty()) << cubic.message;
  const SplineFit quintic = gcv_smooth(3, d.x, d.y, how);
  expect_matches(*quintic.spline, kGcvQuintic, 1e-5, "quintic GCV");
  EXPECT_NEAR(quintic.gcv, 5.45205422087e-05, 1e-12);
  EXPECT_NEAR(quintic.residual_dof, 16.3024289915, 1e-4);
  // the spline passes through its fitted values
  for (std::size_t i = 0; i < d.x.size(); ++i)
    EXPECT_NEAR(quintic.spline->value(d.x[i]), quintic.fitted[i], 1e-12);
}

// tr(I - A) pins p, so this compares the trace computation exactly with Woltring's
TEST(FunctionGcvSmooth, ResidualDofMatchesWoltring) {
  const Data d = ripple_data();
  SplineSmoothing how;
  how.mode = SplineSmoothing::Mode::residual_dof;
  how.value = 20;
  const SplineFit fit = gcv_smooth(2, d.x, d.y, how);
  EXPECT_NEAR(fit.residual_dof, 20, 1e-8);
  expect_matches(*fit.spline, kGcvDof20, 1e-7, "dof 20");
  EXPECT_NEAR(fit.gcv, 0.00027620415819, 1e-10);
  EXPECT_NEAR(fit.error_variance, 0.000184136110263, 1e-10);
}

// For half_order 1 and 2 the penalty integral (s')^2 or (s'')^2 is exact by Gauss-Legendre on each
// interval, so the objective can be evaluated independently: its gradient at the fit is 0.
TEST(FunctionGcvSmooth, MinimizesThePenalizedLeastSquares) {
  const Data d = ripple_data();
  const std::size_t n = d.x.size();
  for (int m = 1; m <= 2; ++m) {
    SplineSmoothing how;
    how.mode = SplineSmoothing::Mode::smoothing_parameter;
    how.value = m == 1 ? 0.01 : 1e-3;
    const SplineFit fit = gcv_smooth(m, d.x, d.y, how);
    EXPECT_EQ(fit.p, how.value);
    auto objective = [&](const std::vector<double>& g) {
      const FunctionPtr s = make_gcv_spline(m, d.x, g);
      double rss = 0, penalty = 0;
      for (std::size_t i = 0; i < n; ++i) rss += (d.y[i] - g[i]) * (d.y[i] - g[i]);
      const double node = 1 / std::sqrt(3.0);
      for (std::size_t i = 0; i + 1 < n; ++i) {
        const double mid = (d.x[i] + d.x[i + 1]) / 2, half = (d.x[i + 1] - d.x[i]) / 2;
        for (double z : {-node, node}) {
          const FunctionValue v = s->eval(mid + half * z);
          const double deriv = m == 1 ? v.df : v.ddf;
          penalty += half * deriv * deriv;
        }
      }
      return rss + how.value * penalty;
    };
    // the objective is quadratic in g, so central differences give its gradient exactly (up to
    // rounding); at the minimum the residual term 2 (g_k - y_k) and the penalty term cancel
    const double at_fit = objective(fit.fitted);
    for (std::size_t k : {0u, 7u, 15u, 29u}) {
      const double eps = 1e-4;
      std::vector<double> up = fit.fitted, down = fit.fitted;
      up[k] += eps;
      down[k] -= eps;
      const double o_up = objective(up), o_down = objective(down);
      const double gradient = (o_up - o_down) / (2 * eps);
      const double residual_term = 2 * (fit.fitted[k] - d.y[k]);
      EXPECT_GT(std::abs(residual_term), 1e-4) << "m " << m << ": the test needs real smoothing";
      EXPECT_NEAR(gradient, 0, 1e-6 * std::abs(residual_term) + 1e-11)
          << "m " << m << " point " << k;
      EXPECT_GT(o_up, at_fit);
      EXPECT_GT(o_down, at_fit);
    }
  }
}

// p -> infinity leaves only polynomials of degree < m: the least-squares line for half_order 2
TEST(FunctionGcvSmooth, HugeSmoothingGivesTheLeastSquaresLine) {
  const Data d = ripple_data();
  const double n = static_cast<double>(d.x.size());
  double sx = 0, sy = 0, sxx = 0, sxy = 0;
  for (std::size_t i = 0; i < d.x.size(); ++i) {
    sx += d.x[i], sy += d.y[i], sxx += d.x[i] * d.x[i], sxy += d.x[i] * d.y[i];
  }
  const double slope = (n * sxy - sx * sy) / (n * sxx - sx * sx), intercept = (sy - slope * sx) / n;
  SplineSmoothing how;
  how.mode = SplineSmoothing::Mode::smoothing_parameter;
  how.value = 1e9;
  const SplineFit fit = gcv_smooth(2, d.x, d.y, how);
  for (double t = -1; t <= 4; t += 0.1)
    EXPECT_NEAR(fit.spline->value(t), slope * t + intercept, 1e-6);
  EXPECT_NEAR(fit.residual_dof, n - 2, 1e-6);
}

TEST(FunctionGcvSmooth, WeightsAndZeroSettings) {
  const Data d = ripple_data();
  SplineSmoothing how;
  how.mode = SplineSmoothing::Mode::error_variance;
  how.value = 0;
  const SplineFit interp = gcv_smooth(2, d.x, d.y, how);
  EXPECT_EQ(interp.fitted, d.y);
  EXPECT_EQ(interp.p, 0);
  // a much heavier weight pulls the fit onto that point
  SplineSmoothing weighted;
  weighted.mode = SplineSmoothing::Mode::smoothing_parameter;
  weighted.value = 1e-3;
  const double before = std::abs(gcv_smooth(2, d.x, d.y, weighted).fitted[10] - d.y[10]);
  weighted.weights.assign(d.x.size(), 1.0);
  weighted.weights[10] = 1e4;
  const double after = std::abs(gcv_smooth(2, d.x, d.y, weighted).fitted[10] - d.y[10]);
  EXPECT_LT(after, before * 1e-2);
}

TEST(FunctionGcvSmooth, BadArgumentsThrow) {
  const Data d = ripple_data();
  SplineSmoothing how;
  how.weights = {1, 2};
  EXPECT_THROW(gcv_smooth(2, d.x, d.y, how), std::invalid_argument);
  how.weights.clear();
  how.mode = SplineSmoothing::Mode::residual_dof;
  how.value = 29;  // more than n - m = 28
  EXPECT_THROW(gcv_smooth(2, d.x, d.y, how), std::invalid_argument);
  EXPECT_FALSE(how.validate(30, 2).empty());
  EXPECT_THROW(gcv_smooth(3, {0, 1, 2, 3, 4}, {0, 1, 0, 1, 0}), std::invalid_argument);
  EXPECT_THROW(gcv_smooth(0, d.x, d.y), std::invalid_argument);
}

// ------------------------------------------------------------------------------------------------
// piecewise functions

TEST(FunctionPiecewise, LinearInterpolatesAndContinuesTheEndSegments) {
  const FunctionPtr f = parse_text(
      "<PiecewiseLinearFunction><x>0 0.5 1.5 2</x><y>1 -1 2 0</y></PiecewiseLinearFunction>");
  EXPECT_NEAR(f->value(0.25), 0, 1e-15);
  EXPECT_NEAR(f->value(1.0), 0.5, 1e-15);
  EXPECT_NEAR(f->eval(1.0).df, 3, 1e-15);
  EXPECT_NEAR(f->value(-1), 5, 1e-15);  // slope -4 before 0
  EXPECT_NEAR(f->value(3), -4, 1e-15);  // slope -4 after 2
  EXPECT_NEAR(f->eval(3).df, -4, 1e-15);
  for (double t : {-1.0, 0.3, 1.0, 3.0}) EXPECT_EQ(f->eval(t).ddf, 0);
  const FunctionPtr single = make_piecewise_linear({1}, {7});
  EXPECT_EQ(single->value(-5), 7);
  EXPECT_EQ(single->value(5), 7);
  EXPECT_EQ(single->eval(5).df, 0);
}

// y[k] on (x[k], x[k+1]); y[0] up to and at x[0]; y[n-1] at and after x[n-1]
TEST(FunctionPiecewise, ConstantTakesTheLeftKnotsValue) {
  const FunctionPtr f = make_piecewise_constant({0, 0.5, 1.5, 2}, {1, -1, 2, 0});
  EXPECT_EQ(f->value(-1), 1);
  EXPECT_EQ(f->value(0), 1);
  EXPECT_EQ(f->value(0.2), 1);
  EXPECT_EQ(f->value(0.7), -1);
  EXPECT_EQ(f->value(1.9), 2);
  EXPECT_EQ(f->value(2), 0);
  EXPECT_EQ(f->value(5), 0);
  // on an interior knot SIMM's bisection picks a side: one of the two neighbouring values
  const double on_knot = f->value(0.5);
  EXPECT_TRUE(on_knot == 1 || on_knot == -1);
  EXPECT_EQ(f->eval(0.7).df, 0);
  EXPECT_EQ(f->eval(0.7).ddf, 0);
}

// ------------------------------------------------------------------------------------------------
// simple types and defaults

TEST(FunctionSimple, PolynomialCoefficientsAreHighestPowerFirst) {
  const FunctionPtr f =
      parse_text("<PolynomialFunction><coefficients>2 3 4</coefficients></PolynomialFunction>");
  EXPECT_EQ(f->value(0), 4);
  EXPECT_EQ(f->value(2), 2 * 4 + 3 * 2 + 4);
  EXPECT_EQ(f->eval(2).df, 4 * 2 + 3);
  EXPECT_EQ(f->eval(2).ddf, 4);
}

TEST(FunctionSimple, LinearCoefficientsAreSlopeThenIntercept) {
  const FunctionPtr f =
      parse_text("<LinearFunction name=\"f\"><coefficients> 2 -1 </coefficients></LinearFunction>");
  EXPECT_EQ(f->value(3), 5);
  EXPECT_EQ(f->eval(3).df, 2);
  EXPECT_EQ(f->eval(3).ddf, 0);
}

TEST(FunctionSimple, OpenSimDefaults) {
  EXPECT_EQ(parse_text("<Constant/>")->value(3), 0);
  EXPECT_EQ(parse_text("<Constant><value>1.5</value></Constant>")->value(3), 1.5);
  EXPECT_EQ(parse_text("<LinearFunction/>")->value(3), 3);      // coefficients 1 0
  EXPECT_EQ(parse_text("<PolynomialFunction/>")->value(3), 1);  // coefficients 1
  EXPECT_EQ(parse_text("<Sine/>")->value(0.5), std::sin(0.5));
  const FunctionPtr step = parse_text("<StepFunction/>");  // 0 -> 1 between 0.99 and 1.01
  EXPECT_EQ(step->value(0.5), 0);
  EXPECT_EQ(step->value(1.5), 1);
  EXPECT_NEAR(step->value(1.0), 0.5, 1e-12);
  const FunctionPtr m = parse_text(
      "<MultiplierFunction><function><Constant><value>2</value></Constant></function>"
      "</MultiplierFunction>");
  EXPECT_EQ(m->value(0), 2);  // scale 1
}

TEST(FunctionSimple, SineAndStepByHand) {
  const FunctionPtr s = parse_text(
      "<Sine><amplitude>2</amplitude><omega>3</omega><phase>0.5</phase><offset>1</offset></Sine>");
  EXPECT_NEAR(s->value(0.2), 2 * std::sin(0.6 + 0.5) + 1, 1e-15);
  EXPECT_NEAR(s->eval(0.2).df, 6 * std::cos(1.1), 1e-14);
  EXPECT_NEAR(s->eval(0.2).ddf, -18 * std::sin(1.1), 1e-14);
  const FunctionPtr step = make_step(0, 2, 1, 3);
  // u = 0.5: 0.5^3 (10 - 7.5 + 1.5) = 0.5; slope 30 u^2 (1-u)^2 / 2 = 0.9375 per unit of y
  EXPECT_NEAR(step->value(1), 2, 1e-15);
  EXPECT_NEAR(step->eval(1).df, 2 * 30 * 0.0625 / 2, 1e-15);
  EXPECT_NEAR(step->eval(1).ddf, 0, 1e-15);
}

// ------------------------------------------------------------------------------------------------
// holders

TEST(FunctionXml, MultiplierHolderForms) {
  const std::string spline = xy_element("SimmSpline", kKneeX, kKneeY);
  const FunctionPtr with_holder =
      parse_text("<MultiplierFunction name=\"function\"><function>" + spline +
                 "</function><scale>1.14724</scale></MultiplierFunction>");
  const FunctionPtr direct =
      parse_text("<MultiplierFunction>" + spline + "<scale>1.14724</scale></MultiplierFunction>");
  const FunctionPtr nested =
      parse_text("<MultiplierFunction><function><MultiplierFunction><function>" + spline +
                 "</function><scale>2</scale></MultiplierFunction></function><scale>0.5</scale></"
                 "MultiplierFunction>");
  const FunctionPtr plain = make_simm_spline(kKneeX, kKneeY);
  for (double t = -2.5; t <= 2.5; t += 0.1) {
    EXPECT_EQ(with_holder->value(t), 1.14724 * plain->value(t));
    EXPECT_EQ(direct->value(t), 1.14724 * plain->value(t));
    EXPECT_EQ(nested->eval(t).df, 0.5 * (2 * plain->eval(t).df));
  }
}

TEST(FunctionXml, ParseFunctionInHolders) {
  const xml::Document doc = xml::Document::from_string(
      "<MovingPathPoint name=\"p\">\n"
      "  <x_location>\n"
      "    <!-- a comment -->\n"
      "    <SimmSpline name=\"f1\"><x>0 1 2</x><y>0 1 0</y></SimmSpline>\n"
      "  </x_location>\n"
      "  <y_location>\n"
      "    <MultiplierFunction><function><Constant><value>3</value></Constant></function>"
      "<scale>2</scale></MultiplierFunction>\n"
      "  </y_location>\n"
      "  <z_location>  </z_location>\n"
      "</MovingPathPoint>",
      "holders.osim");
  const pugi::xml_node point = doc.root();
  const FunctionPtr x = parse_function_in(doc, point.child("x_location"));
  ASSERT_TRUE(x);
  EXPECT_EQ(x->type(), "SimmSpline");
  EXPECT_NEAR(x->value(0.5), 0.75, 1e-15);
  const FunctionPtr y = parse_function_in(doc, point.child("y_location"));
  ASSERT_TRUE(y);
  EXPECT_EQ(y->value(0), 6);
  EXPECT_EQ(parse_function_in(doc, point.child("z_location")), nullptr);
  EXPECT_EQ(parse_function_in(doc, point.child("absent")), nullptr);
  EXPECT_TRUE(is_function_type("GCVSpline"));
  EXPECT_TRUE(is_function_type("NaturalCubicSpline"));
  EXPECT_FALSE(is_function_type("Spline"));
}

TEST(FunctionXml, WriteProducesOpenSim4Elements) {
  pugi::xml_document out;
  pugi::xml_node axis = out.append_child("TransformAxis");
  const pugi::xml_node e = write_function(
      *make_multiplier(make_simm_spline({0, 1, 2}, {0, 1, 0}), 1.5), axis, "function");
  EXPECT_STREQ(e.name(), "MultiplierFunction");
  EXPECT_STREQ(e.attribute("name").value(), "function");
  EXPECT_STREQ(e.child("function").first_child().name(), "SimmSpline");
  EXPECT_STREQ(e.child("function").child("SimmSpline").child_value("x"), "0 1 2");
  EXPECT_STREQ(e.child_value("scale"), "1.5");
  pugi::xml_node holder = out.append_child("function");
  make_gcv_spline(2, {0, 1, 2, 3}, {0, 1, 0, 1}, -1)->write(holder);
  const pugi::xml_node g = holder.child("GCVSpline");
  EXPECT_STREQ(g.child_value("half_order"), "2");
  EXPECT_STREQ(g.child_value("error_variance"), "-1");
  EXPECT_STREQ(g.child_value("y"), "0 1 0 1");
}

// ------------------------------------------------------------------------------------------------
// errors: each names the element and its line

TEST(FunctionErrors, UnknownTypeNamesTheElementAndLine) {
  const InputError e = parse_error("\n\n<Spline name=\"f\"><x>0 1</x></Spline>");
  EXPECT_EQ(e.file(), "bad.osim");
  EXPECT_EQ(e.line(), 3);
  EXPECT_NE(e.detail().find("unknown function type 'Spline'"), std::string::npos) << e.what();
  EXPECT_NE(e.detail().find("SimmSpline"), std::string::npos) << e.what();
  const InputError in_holder = parse_error("<x_location>\n  <Foo/>\n</x_location>", true);
  EXPECT_EQ(in_holder.line(), 1);
  EXPECT_NE(in_holder.detail().find("'Foo'"), std::string::npos) << in_holder.what();
  const InputError in_multiplier =
      parse_error("<MultiplierFunction>\n<function>\n<Bar/>\n</function>\n</MultiplierFunction>");
  EXPECT_NE(in_multiplier.detail().find("'Bar'"), std::string::npos) << in_multiplier.what();
}

TEST(FunctionErrors, BadPointsNameTheElement) {
  struct Bad {
    std::string text, expected;
    int line;
  };
  const Bad bad[] = {
      {"<!-- line 1 -->\n<SimmSpline><x>0 1 2</x><y>0 1</y></SimmSpline>",
       "<x> has 3 values but <y> has 2", 2},
      {"<SimmSpline><x>0</x><y>0</y></SimmSpline>", "at least 2 points", 1},
      {"<SimmSpline/>", "at least 2 points", 1},
      {"<SimmSpline><x>0 2 1</x><y>0 1 0</y></SimmSpline>", "x must be increasing", 1},
      {"<PiecewiseLinearFunction><x>0 1</x><y>0 NaN</y></PiecewiseLinearFunction>", "not a finite",
       1},
      {"<PiecewiseConstantFunction><x>0 1 2</x><y>0 1</y></PiecewiseConstantFunction>",
       "has 3 values", 1},
      {"<GCVSpline><half_order>2</half_order><x>0 1 1 2 3</x><y>0 1 2 3 4</y></GCVSpline>",
       "strictly increasing", 1},
      {"<GCVSpline><half_order>3</half_order><x>0 1 2 3 4</x><y>0 1 2 3 4</y></GCVSpline>",
       "at least 6 points", 1},
      {"<GCVSpline><x>0 1 2 3</x><y>0 1 2 3</y></GCVSpline>", "<half_order> must be", 1},
      {"<GCVSpline><half_order>1.5</half_order><x>0 1</x><y>0 1</y></GCVSpline>", "integer", 1},
      {"<LinearFunction>\n<coefficients>1 2 3</coefficients></LinearFunction>",
       "expected 2 coefficients", 2},
      {"<PolynomialFunction><coefficients/></PolynomialFunction>", "at least one coefficient", 1},
      {"<MultiplierFunction><scale>2</scale></MultiplierFunction>", "needs the function", 1},
      {"<StepFunction><transition_start_time>1</transition_start_time>"
       "<transition_end_time>1</transition_end_time></StepFunction>",
       "both 1", 1},
      {"<SimmSpline>\n<x>0 1 2e</x><y>0 1 2</y></SimmSpline>", "expected numbers, found '2e'", 2},
  };
  for (const Bad& b : bad) {
    const InputError e = parse_error(b.text);
    EXPECT_EQ(e.line(), b.line) << b.text << "\n" << e.what();
    EXPECT_NE(e.detail().find(b.expected), std::string::npos) << b.text << "\n" << e.what();
  }
}

TEST(FunctionErrors, TruncatedXmlGivesTheLine) {
  try {
    (void)xml::Document::from_string("<function>\n<SimmSpline>\n<x>0 1 2</x>\n<y>0 1", "cut.osim");
    FAIL() << "no error for truncated XML";
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), "cut.osim");
    EXPECT_GE(e.line(), 4) << e.what();
    EXPECT_NE(e.detail().find("malformed XML"), std::string::npos) << e.what();
  }
}

TEST(FunctionErrors, ConstructorsCheckTheirArguments) {
  EXPECT_THROW(make_simm_spline({0, 1}, {0}), std::invalid_argument);
  EXPECT_THROW(make_simm_spline({0}, {0}), std::invalid_argument);
  EXPECT_THROW(make_piecewise_linear({1, 0}, {0, 1}), std::invalid_argument);
  EXPECT_THROW(make_piecewise_constant({}, {}), std::invalid_argument);
  EXPECT_THROW(make_gcv_spline(2, {0, 1, 2}, {0, 1, 2}), std::invalid_argument);
  EXPECT_THROW(make_natural_cubic_spline({0, 1, 1, 2}, {0, 1, 2, 3}), std::invalid_argument);
  EXPECT_THROW(make_polynomial({}), std::invalid_argument);
  EXPECT_THROW(make_multiplier(nullptr, 2), std::invalid_argument);
  EXPECT_THROW(make_step(1, 1, 0, 1), std::invalid_argument);
  try {
    make_simm_spline({0, 2, 1}, {0, 1, 2});
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("x[2] = 1 follows x[1] = 2"), std::string::npos)
        << e.what();
  }
}

}  // namespace
}  // namespace cohort
