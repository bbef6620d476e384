#include "model/scaling.hpp"

#include <charconv>
#include <cmath>
#include <sstream>
#include <stdexcept>

#include "model/error.hpp"
#include "model/kinematics.hpp"
#include "model/workspace.hpp"
#include "model/xml.hpp"

#include "model/geometry_path.hpp"

namespace cohort {

const Vec3* ScaleSet::find(const std::string& segment) const {
  for (const auto& s : scales)
    if (s.segment == segment && s.apply) return &s.factors;
  return nullptr;
}

Scale* ScaleSet::entry(const std::string& segment) {
  for (auto& s : scales)
    if (s.segment == segment) return &s;
  return nullptr;
}

ScaleSet ScaleSet::unity(const Model& model) {
  ScaleSet set;
  for (const auto& b : model.bodies) set.scales.push_back({b.name, Vec3::Ones(), true});
  return set;
}

std::string ScalingOptions::validate() const {
  if (std::isnan(final_mass) || std::isinf(final_mass)) return "final_mass must be a finite number (or <= 0 for none)";
  return "";
}

namespace {

bool numerically_equal(double a, double b) {
  // SimTK::isNumericallyEqual with its default tolerance (SignificantReal, relative above 1)
  const double tol = std::pow(std::numeric_limits<double>::epsilon(), 7.0 / 8.0);
  const double scale = std::max({std::abs(a), std::abs(b), 1.0});
  return std::abs(a - b) <= tol * scale;
}

// f wrapped in (or, when it already is one, folded into) a MultiplierFunction of scale k
FunctionPtr multiplied(const FunctionPtr& f, double k) {
  if (f->type() != "MultiplierFunction") return make_multiplier(f, k);
  // fold into the existing multiplier: read its inner function and scale back from its XML
  pugi::xml_document doc;
  f->write(doc);
  std::ostringstream text;
  doc.save(text);
  const xml::Document parsed = xml::Document::from_string(text.str(), "MultiplierFunction");
  const pugi::xml_node e = parsed.root();
  const double scale = xml::number(parsed, e, "scale", 1.0);
  const FunctionPtr inner = parse_function_in(parsed, e.child("function"));
  return make_multiplier(inner, scale * k);
}

bool is_identity_linear(const Function& f) {
  if (f.type() != "LinearFunction") return false;
  const FunctionValue v = f.eval(0);
  return v.f == 0.0 && v.df == 1.0;
}

// the factors of a body: its applied entry, or none (the body is left unscaled)
const Vec3* factors_of(const Model& m, const ScaleSet& set, int body) { return set.find(m.bodies[body].name); }

std::vector<double> muscle_path_lengths(const Model& model) {
  std::vector<double> L(model.forces.size(), 0.0);
  Workspace ws(model);
  const Eigen::VectorXd q = model.default_q();
  forward_kinematics(model, ws, q);
  for (std::size_t i = 0; i < model.forces.size(); ++i)
    if (model.forces[i].category == Force::Category::Muscle && !model.forces[i].path.points.empty())
      L[i] = geometry_path_length(model, ws, q, model.forces[i].path);
  return L;
}

std::string format_property(double v) {
  // the shortest text that reads back to v, as `std::ostream << setprecision(p)` (printf's %.pg)
  // writes it: to_chars in the general format is that text, without a stream per trial
  char buf[64];
  for (int p = 1; p <= 17; ++p) {
    const auto r = std::to_chars(buf, buf + sizeof buf, v, std::chars_format::general, p);
    double back = 0;
    const auto b = std::from_chars(buf, r.ptr, back);
    if (b.ec == std::errc() && b.ptr == r.ptr && back == v) return std::string(buf, r.ptr);
  }
  const auto r = std::to_chars(buf, buf + sizeof buf, v, std::chars_format::general, 17);
  return std::string(buf, r.ptr);
}

}  // namespace

Mat3 scale_inertia(const Mat3& I0, const Vec3& s, double unscaled_mass, double mass, bool mass_scaled) {
  Mat3 I = I0;
  const double mass_factor = std::abs(s[0] * s[1] * s[2]);
  if (mass <= std::numeric_limits<double>::epsilon()) return Mat3::Zero();
  if (numerically_equal(s[0], s[1]) && numerically_equal(s[1], s[2])) {
    if (mass_scaled) I *= mass_factor;
    I *= s[0] * s[0];
    return I;
  }
  // unequal factors: the body is taken as a cylinder about its smallest principal moment
  int axis;
  if (I(0, 0) <= I(1, 1)) axis = I(0, 0) <= I(2, 2) ? 0 : 2;
  else axis = I(1, 1) <= I(2, 2) ? 1 : 2;
  double term = 2.0 * I(axis, axis) / unscaled_mass;
  const double radius = term < 0 ? 0.0 : std::sqrt(term);
  const int oa = axis == 0 ? 1 : 0;
  term = 12.0 * (I(oa, oa) - 0.25 * unscaled_mass * radius * radius) / unscaled_mass;
  double length = term < 0 ? 0.0 : std::sqrt(term);
  length *= s[axis];
  const int a1 = axis == 0 ? 1 : 0, a2 = axis == 2 ? 1 : 2;
  const double rad_sqr = radius * s[a1] * radius * s[a2];
  for (int k = 0; k < 3; ++k)
    I(k, k) = k == axis ? 0.5 * mass * rad_sqr : mass * (length * length / 12.0 + 0.25 * rad_sqr);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) {
      if (r == c) continue;
      I(r, c) *= s[r] * s[c];
      if (mass_scaled) I(r, c) *= mass_factor;
    }
  return I;
}

Model scale_model(const Model& model, const ScaleSet& set, const ScalingOptions& options, ScalingReport* report) {
  if (const std::string e = options.validate(); !e.empty()) throw std::invalid_argument("ScalingOptions: " + e);
  const std::string where = model.file.empty() ? model.name : model.file;
  for (const auto& s : set.scales) {
    if (model.body_index(s.segment) < 0 && s.segment.size() > 7 &&
        s.segment.compare(s.segment.size() - 7, 7, "_offset") == 0)
      continue;  // OpenSim lists the joints' offset frames too
    if (model.body_index(s.segment) < 0 && s.segment != "ground")
      throw InputError(where, 0, "the scale set names segment '" + s.segment + "', which the model does not have");
    if (s.apply && !(s.factors.allFinite() && (s.factors.array() > 0).all()))
      throw InputError(where, 0, "the scale factors of '" + s.segment + "' must be finite and positive");
  }

  Model m = model;
  const std::vector<double> L0 = options.scale_muscles ? muscle_path_lengths(model) : std::vector<double>{};

  // joints: offsets, CustomJoint translation functions, ellipsoid parameters
  for (int b = 1; b < m.nbodies(); ++b) {
    Joint& j = m.joints[b];
    const Vec3* sp = factors_of(m, set, j.parent);
    const Vec3* sc = factors_of(m, set, b);
    if (sp) j.X_PF.p = j.X_PF.p.cwiseProduct(*sp);
    if (sc) j.X_BM.p = j.X_BM.p.cwiseProduct(*sc);
    if (sp && j.type == "CustomJoint") {
      for (int i = 3; i < 6; ++i) {
        TransformAxis& ax = j.axes[i];
        if (!ax.function || is_identity_linear(*ax.function)) continue;
        const double k = ax.axis.cwiseAbs().dot(*sp);
        ax.function = multiplied(ax.function, k);
      }
    }
    if (sp && j.kind == JointKind::Ellipsoid) j.radii = j.radii.cwiseProduct(*sp);
    if (j.kind == JointKind::Scapulothoracic && sp) {
      j.radii = j.radii.cwiseProduct(*sp);
      if (sc) {
        j.winging_origin.x() *= (*sc)[0];
        j.winging_origin.y() *= (*sc)[1];
      }
    }
  }

  // markers, wrap objects, path points
  for (auto& mk : m.markers)
    if (const Vec3* s = factors_of(m, set, mk.body)) mk.location = mk.location.cwiseProduct(*s);
  for (auto& w : m.wrap_objects) {
    const Vec3* s = factors_of(m, set, w.body);
    if (!s) continue;
    w.X_BW.p = w.X_BW.p.cwiseProduct(*s);
    const Mat3& R = w.X_BW.R;
    const double sx = R.col(0).cwiseProduct(*s).norm(), sy = R.col(1).cwiseProduct(*s).norm(),
                 sz = R.col(2).cwiseProduct(*s).norm();
    if (w.type == "WrapCylinder") {
      w.radius *= (sx + sy) * 0.5;
      w.length *= sz;
    } else if (w.type == "WrapEllipsoid") {
      w.dimensions = w.dimensions.cwiseProduct(Vec3(sx, sy, sz));
    } else if (w.type == "WrapSphere") {
      w.radius *= s->sum() / 3.0;
    } else if (w.type == "WrapTorus") {
      w.inner_radius *= (sx + sy) * 0.5;
      w.outer_radius *= (sx + sy) * 0.5;
    }
  }
  for (auto& f : m.forces)
    for (auto& p : f.path.points) {
      const Vec3* s = factors_of(m, set, p.body);
      if (!s) continue;
      p.location = p.location.cwiseProduct(*s);
      if (p.kind == PathPoint::Kind::Moving)
        for (int i = 0; i < 3; ++i)
          if (p.moving[i] && p.moving_coordinate[i] >= 0) p.moving[i] = multiplied(p.moving[i], (*s)[i]);
    }
  for (auto& c : m.couplers) {
    const Coordinate& dep = m.coordinates[c.dependent];
    if (dep.motion != MotionType::Translational) continue;
    const Vec3* s = factors_of(m, set, m.joints[dep.joint].parent);
    if (!s) continue;
    if ((*s)[0] != (*s)[1] || (*s)[0] != (*s)[2])
      throw InputError(where, c.line, "coupler '" + c.name + "': non-uniform scaling of a coupled translation is "
                                      "not defined (OpenSim refuses it too)");
    c.scale_factor *= (*s)[0];
  }

  // bodies: centre of mass, mass, inertia
  const double mass_before = model.total_mass();
  for (int b = 1; b < m.nbodies(); ++b) {
    Body& body = m.bodies[b];
    const Vec3* s = factors_of(m, set, b);
    if (!s) continue;
    body.com = body.com.cwiseProduct(*s);
    const double unscaled = body.mass;
    const bool scale_mass = !options.preserve_mass_distribution;
    if (scale_mass) body.mass *= std::abs((*s)[0] * (*s)[1] * (*s)[2]);
    body.inertia_com = scale_inertia(body.inertia_com, *s, unscaled, body.mass, scale_mass);
  }
  if (options.final_mass > 0) {
    const double total = m.total_mass();
    if (total > 0) {
      const double k = options.final_mass / total;
      for (int b = 1; b < m.nbodies(); ++b) {
        m.bodies[b].mass *= k;
        m.bodies[b].inertia_com *= k;
      }
    }
  }
  m.finalize();

  // muscles: fibre and tendon lengths with the musculotendon length at the default pose
  std::vector<double> ratio(m.forces.size(), 0.0);
  if (options.scale_muscles) {
    const std::vector<double> L1 = muscle_path_lengths(m);
    for (std::size_t i = 0; i < m.forces.size(); ++i) {
      Force& f = m.forces[i];
      if (f.category != Force::Category::Muscle || !(L0[i] > 0)) continue;
      ratio[i] = L1[i] / L0[i];
      f.optimal_fiber_length *= ratio[i];
      f.tendon_slack_length *= ratio[i];
      if (f.properties.count("optimal_fiber_length"))
        f.properties["optimal_fiber_length"] = format_property(f.optimal_fiber_length);
      if (f.properties.count("tendon_slack_length"))
        f.properties["tendon_slack_length"] = format_property(f.tendon_slack_length);
    }
  }
  if (report) {
    report->mass_before = mass_before;
    report->mass_after = m.total_mass();
    report->path_length_ratio = ratio;
  }
  return m;
}

}  // namespace cohort
