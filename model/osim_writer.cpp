#include "model/osim_writer.hpp"

#include <fmt/format.h>
#include <pugixml.hpp>

#include <cmath>
#include <fstream>
#include <set>
#include <sstream>

#include "model/error.hpp"

namespace cohort {

namespace {

std::string num(double v) {
  if (std::isnan(v)) return "NaN";
  if (std::isinf(v)) return v > 0 ? "Inf" : "-Inf";
  return fmt::format("{}", v);
}

std::string vec(const Vec3& v) { return num(v[0]) + " " + num(v[1]) + " " + num(v[2]); }

pugi::xml_node add(pugi::xml_node parent, const char* tag, const std::string& text) {
  pugi::xml_node e = parent.append_child(tag);
  e.text().set(text.c_str());
  return e;
}

pugi::xml_node named(pugi::xml_node parent, const char* tag, const std::string& name) {
  pugi::xml_node e = parent.append_child(tag);
  e.append_attribute("name") = name.c_str();
  return e;
}

// a set element with its <objects> holder
pugi::xml_node set_objects(pugi::xml_node parent, const char* tag, const char* name) {
  pugi::xml_node s = named(parent, tag, name);
  pugi::xml_node o = s.append_child("objects");
  s.append_child("groups");
  return o;
}

std::string body_path(const Model& m, int b) { return b == 0 ? "/ground" : "/bodyset/" + m.bodies[b].name; }

std::string coordinate_path(const Model& m, int c) {
  const Coordinate& co = m.coordinates[c];
  return "/jointset/" + m.joints[co.joint].name + "/" + co.name;
}

void write_frame(pugi::xml_node frames, const std::string& name, const std::string& parent, const Transform& X) {
  pugi::xml_node f = named(frames, "PhysicalOffsetFrame", name);
  add(f, "socket_parent", parent);
  add(f, "translation", vec(X.p));
  add(f, "orientation", vec(body_xyz_angles(X.R)));
}

void write_coordinate(pugi::xml_node holder, const Coordinate& c) {
  pugi::xml_node e = named(holder, "Coordinate", c.name);
  add(e, "default_value", num(c.default_value));
  add(e, "default_speed_value", num(c.default_speed));
  if (c.range_min > -1e300 || c.range_max < 1e300) add(e, "range", num(c.range_min) + " " + num(c.range_max));
  add(e, "clamped", c.clamped ? "true" : "false");
  add(e, "locked", c.locked ? "true" : "false");
  add(e, "prescribed", c.prescribed ? "true" : "false");
  add(e, "is_free_to_satisfy_constraints", c.free_to_satisfy_constraints ? "true" : "false");
}

void write_joint(pugi::xml_node objs, const Model& m, int b) {
  const Joint& j = m.joints[b];
  const std::string type = j.type.empty() ? "CustomJoint" : j.type;
  pugi::xml_node e = named(objs, type.c_str(), j.name);
  const std::string pf = m.bodies[j.parent].name + "_offset", cf = m.bodies[b].name + "_offset";
  add(e, "socket_parent_frame", pf);
  add(e, "socket_child_frame", cf);
  pugi::xml_node coords = e.append_child("coordinates");
  for (int k : j.coordinates) write_coordinate(coords, m.coordinates[k]);
  pugi::xml_node frames = e.append_child("frames");
  write_frame(frames, pf, body_path(m, j.parent), j.X_PF);
  write_frame(frames, cf, body_path(m, b), j.X_BM);
  if (type == "CustomJoint") {
    static const char* names[6] = {"rotation1", "rotation2", "rotation3", "translation1", "translation2", "translation3"};
    pugi::xml_node st = e.append_child("SpatialTransform");
    for (int i = 0; i < 6; ++i) {
      const TransformAxis& ax = j.axes[i];
      pugi::xml_node a = named(st, "TransformAxis", names[i]);
      add(a, "coordinates", ax.coordinate >= 0 ? m.coordinates[ax.coordinate].name : "");
      add(a, "axis", vec(ax.axis));
      write_function(*ax.function, a, "function");
    }
  } else if (type == "EllipsoidJoint") {
    add(e, "radii_x_y_z", vec(j.radii));
  } else if (type == "ScapulothoracicJoint") {
    add(e, "thoracic_ellipsoid_radii_x_y_z", vec(j.radii));
    add(e, "scapula_winging_axis_origin", num(j.winging_origin.x()) + " " + num(j.winging_origin.y()));
    add(e, "scapula_winging_axis_direction", num(j.winging_direction.x()));
  }
}

void write_wrap_object(pugi::xml_node objs, const WrapObject& w) {
  pugi::xml_node e = named(objs, w.type.c_str(), w.name);
  add(e, "xyz_body_rotation", vec(body_xyz_angles(w.X_BW.R)));
  add(e, "translation", vec(w.X_BW.p));
  add(e, "active", w.active ? "true" : "false");
  add(e, "quadrant", w.quadrant);
  if (w.type == "WrapCylinder") {
    add(e, "radius", num(w.radius));
    add(e, "length", num(w.length));
  } else if (w.type == "WrapSphere") {
    add(e, "radius", num(w.radius));
  } else if (w.type == "WrapEllipsoid") {
    add(e, "dimensions", vec(w.dimensions));
  } else if (w.type == "WrapTorus") {
    add(e, "inner_radius", num(w.inner_radius));
    add(e, "outer_radius", num(w.outer_radius));
  }
}

void write_path(pugi::xml_node parent, const Model& m, const GeometryPath& path) {
  pugi::xml_node gp = named(parent, "GeometryPath", "path");
  pugi::xml_node pts = set_objects(gp, "PathPointSet", "pathpointset");
  for (const auto& p : path.points) {
    const char* tag = p.kind == PathPoint::Kind::Fixed         ? "PathPoint"
                      : p.kind == PathPoint::Kind::Conditional ? "ConditionalPathPoint"
                                                               : "MovingPathPoint";
    pugi::xml_node e = named(pts, tag, p.name);
    add(e, "socket_parent_frame", body_path(m, p.body));
    if (p.kind != PathPoint::Kind::Moving) add(e, "location", vec(p.location));
    if (p.kind == PathPoint::Kind::Conditional) {
      add(e, "socket_coordinate", coordinate_path(m, p.coordinate));
      add(e, "range", num(p.range_min) + " " + num(p.range_max));
    }
    if (p.kind == PathPoint::Kind::Moving) {
      static const char* sock[3] = {"socket_x_coordinate", "socket_y_coordinate", "socket_z_coordinate"};
      static const char* loc[3] = {"x_location", "y_location", "z_location"};
      for (int i = 0; i < 3; ++i)
        if (p.moving[i] && p.moving_coordinate[i] >= 0) add(e, sock[i], coordinate_path(m, p.moving_coordinate[i]));
      for (int i = 0; i < 3; ++i)
        if (p.moving[i] && p.moving_coordinate[i] >= 0) write_function(*p.moving[i], e.append_child(loc[i]));
    }
  }
  pugi::xml_node wraps = set_objects(gp, "PathWrapSet", "pathwrapset");
  for (std::size_t k = 0; k < path.wraps.size(); ++k) {
    const PathWrap& w = path.wraps[k];
    pugi::xml_node e = named(wraps, "PathWrap", "pathwrap" + std::to_string(k));
    add(e, "wrap_object", m.wrap_objects[w.wrap_object].name);
    add(e, "method", w.method);
    add(e, "range", std::to_string(w.range_begin) + " " + std::to_string(w.range_end));
  }
}

// the element for a property path "A/B/c" under `root`, creating the missing levels
pugi::xml_node property_node(pugi::xml_node root, const std::string& path) {
  pugi::xml_node cur = root;
  std::size_t start = 0;
  while (true) {
    const std::size_t slash = path.find('/', start);
    const std::string part = path.substr(start, slash == std::string::npos ? std::string::npos : slash - start);
    pugi::xml_node next = cur.child(part.c_str());
    if (!next) next = cur.append_child(part.c_str());
    cur = next;
    if (slash == std::string::npos) return cur;
    start = slash + 1;
  }
}

void write_force(pugi::xml_node objs, const Model& m, const Force& f) {
  pugi::xml_node e = named(objs, f.type.c_str(), f.name);
  // properties the writer states itself (typed, or of the 3.x layout)
  static const std::set<std::string> own{"isDisabled",     "appliesForce",        "optimal_force",
                                         "min_control",    "max_control",         "max_isometric_force",
                                         "optimal_fiber_length", "tendon_slack_length", "pennation_angle_at_optimal",
                                         "max_contraction_velocity", "coordinate", "body", "bodyA", "bodyB",
                                         "socket_bodyA",   "socket_bodyB",        "point", "direction", "axis",
                                         "point_is_global", "force_is_global",    "torque_is_global",
                                         "body1", "body2", "socket_body1", "socket_body2"};
  add(e, "appliesForce", f.enabled ? "true" : "false");
  for (const auto& [key, value] : f.properties) {
    if (own.count(key)) continue;
    property_node(e, key).text().set(value.c_str());
  }
  auto finite_or_skip = [&](const char* tag, double v) {
    if (std::isfinite(v)) add(e, tag, num(v));
  };
  finite_or_skip("min_control", f.min_control);
  finite_or_skip("max_control", f.max_control);
  if (f.category == Force::Category::Muscle) {
    add(e, "max_isometric_force", num(f.max_isometric_force));
    add(e, "optimal_fiber_length", num(f.optimal_fiber_length));
    add(e, "tendon_slack_length", num(f.tendon_slack_length));
    add(e, "pennation_angle_at_optimal", num(f.pennation_angle_at_optimal));
    add(e, "max_contraction_velocity", num(f.max_contraction_velocity));
    write_path(e, m, f.path);
    return;
  }
  if (f.category == Force::Category::Actuator) add(e, "optimal_force", num(f.optimal_force));
  if (f.type == "CoordinateActuator" || f.type == "ActivationCoordinateActuator" || f.type == "CoordinateLimitForce" ||
      f.type == "SpringGeneralizedForce") {
    if (f.coordinate >= 0) add(e, "coordinate", m.coordinates[f.coordinate].name);
  } else if (f.type == "PointActuator") {
    add(e, "body", m.bodies[f.body].name);
    add(e, "point", vec(f.point));
    add(e, "point_is_global", f.point_is_global ? "true" : "false");
    add(e, "direction", vec(f.direction));
    add(e, "force_is_global", f.force_is_global ? "true" : "false");
  } else if (f.type == "TorqueActuator") {
    add(e, "socket_bodyA", body_path(m, f.body));
    add(e, "socket_bodyB", body_path(m, f.body2));
    add(e, "axis", vec(f.direction));
    add(e, "torque_is_global", f.torque_is_global ? "true" : "false");
  } else if (f.type == "PointToPointSpring") {
    add(e, "socket_body1", body_path(m, f.body));
    add(e, "socket_body2", body_path(m, f.body2));
    for (const char* k : {"point1", "point2"})
      if (auto it = f.properties.find(k); it != f.properties.end() && !e.child(k)) add(e, k, it->second);
  }
}

}  // namespace

std::string format_osim(const Model& m) {
  pugi::xml_document doc;
  pugi::xml_node decl = doc.append_child(pugi::node_declaration);
  decl.append_attribute("version") = "1.0";
  decl.append_attribute("encoding") = "UTF-8";
  pugi::xml_node root = doc.append_child("OpenSimDocument");
  root.append_attribute("Version") = "40000";
  pugi::xml_node model = named(root, "Model", m.name);
  pugi::xml_node ground = named(model, "Ground", m.bodies.empty() ? "ground" : m.bodies[0].name);
  (void)ground;
  add(model, "gravity", vec(m.gravity));
  add(model, "length_units", "meters");
  add(model, "force_units", "N");

  // bodies, each with its wrap objects
  pugi::xml_node bodies = set_objects(model, "BodySet", "bodyset");
  for (int b = 1; b < m.nbodies(); ++b) {
    const Body& body = m.bodies[b];
    pugi::xml_node e = named(bodies, "Body", body.name);
    add(e, "mass", num(body.mass));
    add(e, "mass_center", vec(body.com));
    const Mat3& I = body.inertia_com;
    add(e, "inertia", num(I(0, 0)) + " " + num(I(1, 1)) + " " + num(I(2, 2)) + " " + num(I(0, 1)) + " " +
                          num(I(0, 2)) + " " + num(I(1, 2)));
    pugi::xml_node wraps = set_objects(e, "WrapObjectSet", "wrapobjectset");
    for (const auto& w : m.wrap_objects)
      if (w.body == b) write_wrap_object(wraps, w);
  }
  // wrap objects on ground
  bool ground_wraps = false;
  for (const auto& w : m.wrap_objects) ground_wraps = ground_wraps || w.body == 0;
  if (ground_wraps) {
    pugi::xml_node wraps = set_objects(ground, "WrapObjectSet", "wrapobjectset");
    for (const auto& w : m.wrap_objects)
      if (w.body == 0) write_wrap_object(wraps, w);
  }

  pugi::xml_node joints = set_objects(model, "JointSet", "jointset");
  for (int b = 1; b < m.nbodies(); ++b) write_joint(joints, m, b);

  pugi::xml_node constraints = set_objects(model, "ConstraintSet", "constraintset");
  for (const auto& c : m.couplers) {
    pugi::xml_node e = named(constraints, "CoordinateCouplerConstraint", c.name);
    add(e, "isEnforced", c.enabled ? "true" : "false");
    write_function(*c.function, e.append_child("coupled_coordinates_function"));
    std::string indep;
    for (int k : c.independent) indep += (indep.empty() ? "" : " ") + m.coordinates[k].name;
    add(e, "independent_coordinate_names", indep);
    add(e, "dependent_coordinate_name", m.coordinates[c.dependent].name);
    add(e, "scale_factor", num(c.scale_factor));
  }
  for (const auto& p : m.point_constraints) {
    pugi::xml_node e = named(constraints, "PointConstraint", p.name);
    add(e, "isEnforced", p.enabled ? "true" : "false");
    add(e, "socket_body_1", body_path(m, p.body1));
    add(e, "socket_body_2", body_path(m, p.body2));
    add(e, "location_body_1", vec(p.p1));
    add(e, "location_body_2", vec(p.p2));
  }

  pugi::xml_node forces = set_objects(model, "ForceSet", "forceset");
  for (const auto& f : m.forces) write_force(forces, m, f);

  pugi::xml_node markers = set_objects(model, "MarkerSet", "markerset");
  for (const auto& mk : m.markers) {
    pugi::xml_node e = named(markers, "Marker", mk.name);
    add(e, "socket_parent_frame", body_path(m, mk.body));
    add(e, "location", vec(mk.location));
    add(e, "fixed", mk.fixed ? "true" : "false");
  }

  std::ostringstream out;
  doc.save(out, "\t", pugi::format_default, pugi::encoding_utf8);
  return out.str();
}

void write_osim(const Model& model, const std::string& path) {
  std::ofstream f(path, std::ios::binary);
  if (!f) throw InputError(path, 0, "cannot write the model file");
  f << format_osim(model);
  if (!f) throw InputError(path, 0, "cannot write the model file");
}

}  // namespace cohort
