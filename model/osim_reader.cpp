#include "model/osim_reader.hpp"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <limits>
#include <set>

#include "model/xml.hpp"

namespace cohort {

const std::vector<std::string>& supported_joint_types() {
  static const std::vector<std::string> t{
      "CustomJoint", "PinJoint",   "SliderJoint", "WeldJoint",      "BallJoint",
      "UniversalJoint", "GimbalJoint", "FreeJoint", "PlanarJoint", "EllipsoidJoint",
      "ScapulothoracicJoint"};
  return t;
}

static const std::set<std::string>& muscle_types() {
  static const std::set<std::string> t{"Thelen2003Muscle",
                                       "Thelen2003Muscle_Deprecated",
                                       "Millard2012EquilibriumMuscle",
                                       "Millard2012AccelerationMuscle",
                                       "DeGrooteFregly2016Muscle",
                                       "Schutte1993Muscle_Deprecated",
                                       "Schutte1993Muscle",
                                       "Delp1990Muscle_Deprecated",
                                       "Delp1990Muscle",
                                       "RigidTendonMuscle"};
  return t;
}
static const std::set<std::string>& actuator_types() {
  static const std::set<std::string> t{"CoordinateActuator", "PointActuator", "TorqueActuator",
                                       "ActivationCoordinateActuator"};
  return t;
}
static const std::set<std::string>& passive_types() {
  static const std::set<std::string> t{"CoordinateLimitForce", "PointToPointSpring",
                                       "SpringGeneralizedForce"};
  return t;
}

const std::vector<std::string>& supported_force_types() {
  static const std::vector<std::string> t = [] {
    std::vector<std::string> v(muscle_types().begin(), muscle_types().end());
    v.insert(v.end(), actuator_types().begin(), actuator_types().end());
    v.insert(v.end(), passive_types().begin(), passive_types().end());
    return v;
  }();
  return t;
}

namespace {

using xml::Document;

std::string join(const std::vector<std::string>& v) {
  std::string s;
  for (const auto& x : v) s += (s.empty() ? "" : ", ") + x;
  return s;
}

std::string name_of(const pugi::xml_node& n) { return n.attribute("name").value(); }

// OpenSim converts 3.x joint frames and body inertias (Version < 30500) by printing them with
// a default ostream, which keeps 6 significant digits; the model it simulates holds those.
double round6(double x) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%g", x);
  return std::strtod(buf, nullptr);
}
Vec3 round6(const Vec3& v) { return {round6(v.x()), round6(v.y()), round6(v.z())}; }

using xml::set_objects;

// A frame fixed to a body: which body and where.
struct FrameRef {
  int body = -1;
  Transform X_BF;
};

class Reader {
 public:
  Reader(const Document& doc, const ReadOptions& opt) : doc_(doc), opt_(opt) {}

  Model read() {
    pugi::xml_node root = doc_.root();
    pugi::xml_node model_node = root;
    if (std::string(root.name()) == "OpenSimDocument") {
      model_.file_version = root.attribute("Version").as_int(0);
      model_node = root.child("Model");
      if (!model_node) throw doc_.error(root, "expected a <Model> inside <OpenSimDocument>");
    } else if (std::string(root.name()) != "Model") {
      throw doc_.error(root, "expected <OpenSimDocument> or <Model> as the root element of a model file");
    }
    if (model_.file_version > 0 && model_.file_version < 20000)
      throw doc_.error(root, "this is an OpenSim 1.x model file (Version " +
                                 std::to_string(model_.file_version) +
                                 "), which cohort does not read; open it in OpenSim 4 and save it "
                                 "again to convert it to the 4.x format");
    if (!model_node.child("BodySet") && model_node.child("DynamicsEngine"))
      throw doc_.error(model_node, "this is an OpenSim 1.x model file (<DynamicsEngine>), which cohort "
                                   "does not read; open it in OpenSim 4 and save it again");
    model_.name = name_of(model_node);
    model_.file = doc_.path();
    model_.gravity = xml::vec3(doc_, model_node, "gravity", Vec3(0, -9.80665, 0));
    const std::string length_units = xml::child_text(model_node, "length_units");
    if (!length_units.empty() && length_units != "meters" && length_units != "m")
      throw doc_.error(model_node.child("length_units"), "only models in metres are supported, found '" +
                                                            length_units + "'");
    read_bodies(model_node);
    read_joints(model_node);
    build_tree();
    read_wrap_objects();
    read_markers(model_node);
    read_constraints(model_node);
    for (const auto& f : set_objects(model_node.child("ForceSet"))) read_force(f);
    check_other_sets(model_node);
    model_.finalize();
    return std::move(model_);
  }

  // forces from a separate ForceSet file, into an existing model
  void read_force_file(Model& model, bool replace) {
    model_ = model;
    rebuild_lookup_from_model();
    pugi::xml_node root = doc_.root();
    pugi::xml_node set = root;
    if (std::string(root.name()) == "OpenSimDocument") {
      set = pugi::xml_node();
      for (pugi::xml_node c = root.first_child(); c; c = c.next_sibling())
        if (c.type() == pugi::node_element) { set = c; break; }
    }
    const std::string tag = set ? set.name() : "";
    if (tag != "ForceSet" && tag != "ActuatorSet")
      throw doc_.error(set ? set : root, "expected a <ForceSet> (or the old <ActuatorSet>) of forces");
    if (replace) {
      std::vector<Force> kept;
      for (auto& f : model_.forces)
        if (f.category != Force::Category::Actuator && f.category != Force::Category::Muscle) kept.push_back(f);
      model_.forces = kept;
    }
    for (const auto& f : set_objects(set)) {
      const std::string n = name_of(f);
      const int existing = find_force(n);
      if (existing >= 0) model_.forces.erase(model_.forces.begin() + existing);
      read_force(f);
    }
    model_.finalize();
    model = std::move(model_);
  }

 private:
  const Document& doc_;
  const ReadOptions& opt_;
  Model model_;
  bool layout3_ = false;

  // bodies by file name; index into file_bodies_
  struct FileBody {
    std::string name;
    pugi::xml_node node;
    Body body;
  };
  std::vector<FileBody> file_bodies_;     // [0] = ground
  std::map<std::string, int> file_body_;  // name -> index in file_bodies_
  struct FileJoint {
    pugi::xml_node node;
    int parent = -1, child = -1;  // file body indices
    Transform X_PF, X_BM;
  };
  std::vector<FileJoint> file_joints_;
  std::vector<int> file_to_model_;  // file body -> model body
  std::map<std::string, FrameRef> global_frames_;

  void warn(const std::string& w) {
    if (opt_.warnings) opt_.warnings->push_back(w);
  }

  int find_force(const std::string& n) const {
    for (std::size_t i = 0; i < model_.forces.size(); ++i)
      if (model_.forces[i].name == n) return static_cast<int>(i);
    return -1;
  }

  void rebuild_lookup_from_model() {
    file_bodies_.clear();
    file_body_.clear();
    file_to_model_.clear();
    for (int b = 0; b < model_.nbodies(); ++b) {
      file_bodies_.push_back({model_.bodies[b].name, {}, model_.bodies[b]});
      file_body_[model_.bodies[b].name] = b;
      file_to_model_.push_back(b);
    }
    file_body_["ground"] = 0;
  }

  // ---- bodies ----------------------------------------------------------------------------
  void read_bodies(const pugi::xml_node& model_node) {
    FileBody ground;
    ground.name = "ground";
    if (auto g = model_node.child("Ground")) {
      ground.name = name_of(g).empty() ? "ground" : name_of(g);
      ground.node = g;
      ground.body.line = doc_.line_of(g);
    }
    ground.body.name = ground.name;
    file_bodies_.push_back(ground);
    file_body_[ground.name] = 0;
    file_body_["ground"] = 0;
    const pugi::xml_node set = model_node.child("BodySet");
    if (!set) throw doc_.error(model_node, "the model has no <BodySet>");
    for (const auto& n : set_objects(set)) {
      if (std::string(n.name()) != "Body")
        throw doc_.error(n, std::string("unknown element <") + n.name() + "> in <BodySet> (expected <Body>)");
      const std::string name = name_of(n);
      if (name.empty()) throw doc_.error(n, "a body without a name");
      if (!model_node.child("Ground") && name == "ground") {
        // 3.x: ground is the first body of the BodySet
        layout3_ = true;
        file_bodies_[0].node = n;
        file_bodies_[0].body.line = doc_.line_of(n);
        continue;
      }
      if (file_body_.count(name)) throw doc_.error(n, "a second body named '" + name + "'");
      FileBody fb;
      fb.name = name;
      fb.node = n;
      Body& b = fb.body;
      b.name = name;
      b.line = doc_.line_of(n);
      b.mass = xml::number(doc_, n, "mass", 0.0);
      b.com = xml::vec3(doc_, n, "mass_center");
      if (auto in = n.child("inertia")) {
        const auto v = xml::numbers(doc_, in);
        if (v.size() != 6 && v.size() != 3)
          throw doc_.error(in, "expected 6 numbers (Ixx Iyy Izz Ixy Ixz Iyz), found " + std::to_string(v.size()));
        b.inertia_com.setZero();
        b.inertia_com.diagonal() << v[0], v[1], v[2];
        if (v.size() == 6) {
          b.inertia_com(0, 1) = b.inertia_com(1, 0) = v[3];
          b.inertia_com(0, 2) = b.inertia_com(2, 0) = v[4];
          b.inertia_com(1, 2) = b.inertia_com(2, 1) = v[5];
        }
      } else {
        // 3.x: a missing principal moment defaults to 1, as in OpenSim's Body
        const double xx = xml::number(doc_, n, "inertia_xx", 1), yy = xml::number(doc_, n, "inertia_yy", 1),
                     zz = xml::number(doc_, n, "inertia_zz", 1), xy = xml::number(doc_, n, "inertia_xy", 0),
                     xz = xml::number(doc_, n, "inertia_xz", 0), yz = xml::number(doc_, n, "inertia_yz", 0);
        b.inertia_com << xx, xy, xz, xy, yy, yz, xz, yz, zz;
        if (model_.file_version < 30500) b.inertia_com = b.inertia_com.unaryExpr([](double x) { return round6(x); });
      }
      if (!std::isfinite(b.mass) || b.mass < 0)
        throw doc_.error(n.child("mass") ? n.child("mass") : n, "mass must be a finite non-negative number");
      if (!b.inertia_com.allFinite()) throw doc_.error(n, "the inertia holds a non-finite number");
      file_body_[name] = static_cast<int>(file_bodies_.size());
      file_bodies_.push_back(fb);
    }
  }

  // ---- frames ----------------------------------------------------------------------------
  FrameRef body_frame(int file_body) const { return {file_body, Transform()}; }

  static Transform offset(const Document& doc, const pugi::xml_node& n) {
    Transform X;
    X.p = xml::vec3(doc, n, "translation");
    X.R = body_xyz<double>(xml::vec3(doc, n, "orientation"));
    return X;
  }

  // the last meaningful component of a socket path ("/bodyset/femur_r" -> "femur_r")
  static std::vector<std::string> path_parts(const std::string& path) {
    std::vector<std::string> parts;
    std::string cur;
    for (char c : path + "/") {
      if (c == '/') {
        if (!cur.empty() && cur != "." && cur != "..") parts.push_back(cur);
        cur.clear();
      } else {
        cur.push_back(c);
      }
    }
    return parts;
  }

  // resolve a frame path against local frames (a joint's <frames>) then bodies and global frames
  FrameRef resolve_frame(const std::string& path, const std::map<std::string, pugi::xml_node>& local,
                         const pugi::xml_node& at, int depth = 0) {
    if (depth > 16) throw doc_.error(at, "frame '" + path + "' refers to itself");
    const auto parts = path_parts(path);
    if (parts.empty()) throw doc_.error(at, "empty frame reference");
    const std::string& last = parts.back();
    if (auto it = local.find(last); it != local.end() && (parts.size() == 1 || parts[parts.size() - 2] != "bodyset")) {
      const pugi::xml_node f = it->second;
      const std::string parent = xml::child_text(f, "socket_parent");
      FrameRef base = resolve_frame(parent.empty() ? "/ground" : parent, local, f, depth + 1);
      base.X_BF = base.X_BF * offset(doc_, f);
      return base;
    }
    if (auto it = global_frames_.find(last); it != global_frames_.end()) return it->second;
    if (auto it = file_body_.find(last); it != file_body_.end()) return body_frame(it->second);
    throw doc_.error(at, "refers to frame '" + path + "', which is neither a body of the model nor a frame of this element");
  }

  int resolve_body(const std::string& path, const pugi::xml_node& at) {
    const auto parts = path_parts(path);
    if (parts.empty()) throw doc_.error(at, "empty body reference");
    if (auto it = file_body_.find(parts.back()); it != file_body_.end()) return it->second;
    if (auto it = global_frames_.find(parts.back()); it != global_frames_.end()) return it->second.body;
    throw doc_.error(at, "refers to body '" + path + "', which the model does not have");
  }

  // a frame or body reference that may carry an offset (markers, path points, 4.x)
  FrameRef resolve_attachment(const pugi::xml_node& n, const char* socket, const char* body_tag) {
    std::string ref = xml::child_text(n, socket);
    if (ref.empty()) ref = xml::child_text(n, body_tag);
    if (ref.empty()) throw doc_.error(n, std::string("missing <") + socket + "> (or <" + body_tag + ">)");
    return resolve_frame(ref, {}, n.child(socket) ? n.child(socket) : n.child(body_tag));
  }

  // ---- joints ----------------------------------------------------------------------------
  void read_joints(const pugi::xml_node& model_node) {
    if (auto js = model_node.child("JointSet")) {
      // 4.x: model-level offset frames may be referenced (ComponentSet / body components)
      for (const auto& j : set_objects(js)) read_joint_4x(j);
    }
    // 3.x: joints inside bodies
    for (std::size_t b = 0; b < file_bodies_.size(); ++b) {
      const pugi::xml_node body = file_bodies_[b].node;
      if (!body) continue;
      const pugi::xml_node holder = body.child("Joint");
      if (!holder) continue;
      for (pugi::xml_node j = holder.first_child(); j; j = j.next_sibling()) {
        if (j.type() != pugi::node_element) continue;
        layout3_ = true;
        read_joint_3x(j, static_cast<int>(b));
      }
    }
  }

  void check_joint_type(const pugi::xml_node& j) {
    const std::string type = j.name();
    const auto& ok = supported_joint_types();
    if (std::find(ok.begin(), ok.end(), type) == ok.end())
      throw doc_.error(j, "unknown joint type '" + type + "' (cohort reads: " + join(ok) + ")");
    if (xml::boolean(doc_, j, "reverse", false))
      throw doc_.error(j, "reversed joints (<reverse>true</reverse>) are not supported; re-save the model in OpenSim 4, which removes them");
  }

  void read_joint_3x(const pugi::xml_node& j, int child) {
    check_joint_type(j);
    FileJoint fj;
    fj.node = j;
    fj.child = child;
    const std::string parent = xml::child_text(j, "parent_body");
    if (parent.empty()) throw doc_.error(j, "missing <parent_body>");
    auto it = file_body_.find(parent);
    if (it == file_body_.end())
      throw doc_.error(j.child("parent_body"), "parent body '" + parent + "' does not exist in the model");
    fj.parent = it->second;
    const bool round = model_.file_version < 30500;
    auto v = [&](const char* tag) {
      const Vec3 x = xml::vec3(doc_, j, tag);
      return round ? round6(x) : x;
    };
    fj.X_PF.p = v("location_in_parent");
    fj.X_PF.R = body_xyz<double>(v("orientation_in_parent"));
    fj.X_BM.p = v("location");
    fj.X_BM.R = body_xyz<double>(v("orientation"));
    file_joints_.push_back(fj);
  }

  void read_joint_4x(const pugi::xml_node& j) {
    check_joint_type(j);
    FileJoint fj;
    fj.node = j;
    std::map<std::string, pugi::xml_node> local;
    for (pugi::xml_node f = j.child("frames").first_child(); f; f = f.next_sibling()) {
      if (f.type() != pugi::node_element) continue;
      if (std::string(f.name()) != "PhysicalOffsetFrame")
        throw doc_.error(f, std::string("unknown frame type <") + f.name() + "> (expected PhysicalOffsetFrame)");
      local[name_of(f)] = f;
    }
    const std::string pref = xml::child_text(j, "socket_parent_frame");
    const std::string cref = xml::child_text(j, "socket_child_frame");
    if (pref.empty()) throw doc_.error(j, "missing <socket_parent_frame>");
    if (cref.empty()) throw doc_.error(j, "missing <socket_child_frame>");
    const FrameRef P = resolve_frame(pref, local, j.child("socket_parent_frame"));
    const FrameRef C = resolve_frame(cref, local, j.child("socket_child_frame"));
    fj.parent = P.body;
    fj.child = C.body;
    fj.X_PF = P.X_BF;
    fj.X_BM = C.X_BF;
    if (fj.child == 0) throw doc_.error(j, "the joint's child frame is on ground; reversed joints are not supported");
    file_joints_.push_back(fj);
  }

  // ---- tree ------------------------------------------------------------------------------
  void build_tree() {
    const int nfb = static_cast<int>(file_bodies_.size());
    std::vector<int> inbound(nfb, -1);
    for (int k = 0; k < static_cast<int>(file_joints_.size()); ++k) {
      const FileJoint& fj = file_joints_[k];
      if (fj.child == fj.parent) throw doc_.error(fj.node, "the joint connects a body to itself");
      if (inbound[fj.child] >= 0)
        throw doc_.error(fj.node, "body '" + file_bodies_[fj.child].name +
                                      "' already has a joint to its parent ('" +
                                      name_of(file_joints_[inbound[fj.child]].node) +
                                      "'); closed loops need a constraint instead");
      inbound[fj.child] = k;
    }
    for (int b = 1; b < nfb; ++b)
      if (inbound[b] < 0)
        throw doc_.error(file_bodies_[b].node, "body '" + file_bodies_[b].name + "' has no joint to a parent body");
    // order: parents before children, keeping file order otherwise
    file_to_model_.assign(nfb, -1);
    file_to_model_[0] = 0;
    std::vector<int> order{0};
    bool progress = true;
    while (static_cast<int>(order.size()) < nfb && progress) {
      progress = false;
      for (int b = 1; b < nfb; ++b) {
        if (file_to_model_[b] >= 0) continue;
        const int p = file_joints_[inbound[b]].parent;
        if (file_to_model_[p] >= 0) {
          file_to_model_[b] = static_cast<int>(order.size());
          order.push_back(b);
          progress = true;
        }
      }
    }
    if (static_cast<int>(order.size()) < nfb) {
      for (int b = 1; b < nfb; ++b)
        if (file_to_model_[b] < 0)
          throw doc_.error(file_joints_[inbound[b]].node, "body '" + file_bodies_[b].name +
                                                           "' is not connected to ground (its joints form a loop)");
    }
    model_.bodies.resize(nfb);
    model_.joints.resize(nfb);
    model_.bodies[0] = file_bodies_[0].body;
    model_.joints[0].name = "ground";
    model_.joints[0].kind = JointKind::Ground;
    int q = 0;
    for (int m = 1; m < nfb; ++m) {
      const int fb = order[m];
      const FileJoint& fj = file_joints_[inbound[fb]];
      model_.bodies[m] = file_bodies_[fb].body;
      Joint& j = model_.joints[m];
      j.name = name_of(fj.node);
      j.type = fj.node.name();
      j.line = doc_.line_of(fj.node);
      j.parent = file_to_model_[fj.parent];
      j.child = m;
      j.X_PF = fj.X_PF;
      j.X_BM = fj.X_BM;
      j.q_start = q;
      read_coordinates(fj.node, j, m);
      build_mobilizer(fj.node, j);
      q += j.nq;
    }
    // body lookups now point at model indices
    for (auto& [name, idx] : file_body_) idx = file_to_model_[idx];
  }

  void read_coordinates(const pugi::xml_node& jn, Joint& j, int body) {
    pugi::xml_node holder = jn.child("coordinates");
    if (!holder) holder = jn.child("CoordinateSet").child("objects");
    for (pugi::xml_node c = holder.first_child(); c; c = c.next_sibling()) {
      if (c.type() != pugi::node_element) continue;
      if (std::string(c.name()) != "Coordinate")
        throw doc_.error(c, std::string("unknown element <") + c.name() + "> among the joint's coordinates");
      Coordinate co;
      co.name = name_of(c);
      if (co.name.empty()) throw doc_.error(c, "a coordinate without a name");
      co.joint = body;
      co.index = static_cast<int>(model_.coordinates.size());
      std::string mt = xml::child_text(c, "motion_type");
      for (auto& ch : mt) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
      if (mt == "translational") co.motion = MotionType::Translational;
      else if (mt == "coupled") co.motion = MotionType::Coupled;
      else if (mt.empty() || mt == "rotational") co.motion = MotionType::Rotational;
      else throw doc_.error(c.child("motion_type"), "unknown motion_type '" + mt + "' (expected rotational, translational or coupled)");
      motion_given_.push_back(!mt.empty());
      co.default_value = xml::number(doc_, c, "default_value", 0.0);
      co.default_speed = xml::number(doc_, c, "default_speed_value", 0.0);
      if (auto r = c.child("range")) {
        const auto v = xml::numbers(doc_, r);
        if (v.size() != 2) throw doc_.error(r, "expected 2 numbers (min max)");
        co.range_min = v[0];
        co.range_max = v[1];
        if (co.range_min > co.range_max) throw doc_.error(r, "range minimum is above its maximum");
      }
      co.clamped = xml::boolean(doc_, c, "clamped", false);
      co.locked = xml::boolean(doc_, c, "locked", false);
      co.prescribed = xml::boolean(doc_, c, "prescribed", false);
      co.free_to_satisfy_constraints = xml::boolean(doc_, c, "is_free_to_satisfy_constraints", false);
      model_.coordinates.push_back(co);
      j.coordinates.push_back(co.index);
    }
    j.nq = static_cast<int>(j.coordinates.size());
  }
  std::vector<bool> motion_given_;

  int local_coordinate(const Joint& j, const std::string& name, const pugi::xml_node& at) {
    for (int k : j.coordinates)
      if (model_.coordinates[k].name == name) return k;
    throw doc_.error(at, "coordinate '" + name + "' is not one of joint '" + j.name + "''s coordinates");
  }

  void require_coordinates(const pugi::xml_node& jn, const Joint& j, int n) {
    if (j.nq != n)
      throw doc_.error(jn, std::string(jn.name()) + " '" + j.name + "' needs " + std::to_string(n) +
                               " coordinates, the file gives " + std::to_string(j.nq));
  }

  void set_axis(Joint& j, int i, const Vec3& axis, int coordinate) {
    j.axes[i].axis = axis;
    j.axes[i].coordinate = coordinate;
    j.axes[i].function = coordinate >= 0 ? make_linear(1, 0) : make_constant(0);
  }

  void default_axes(Joint& j) {
    for (int i = 0; i < 6; ++i) set_axis(j, i, Vec3::Unit(i % 3), -1);
  }

  void infer_motion(int coordinate, MotionType t) {
    model_.coordinates[coordinate].motion = t;  // the joint decides, as in OpenSim 4
  }

  void build_mobilizer(const pugi::xml_node& jn, Joint& j) {
    const std::string type = jn.name();
    j.kind = JointKind::FunctionBased;
    default_axes(j);
    const auto& c = j.coordinates;
    auto rot = [&](int i, const Vec3& ax, int k) { set_axis(j, i, ax, k); if (k >= 0) infer_motion(k, MotionType::Rotational); };
    auto tra = [&](int i, const Vec3& ax, int k) { set_axis(j, 3 + i, ax, k); if (k >= 0) infer_motion(k, MotionType::Translational); };
    if (type == "CustomJoint") {
      read_spatial_transform(jn, j);
    } else if (type == "PinJoint") {
      require_coordinates(jn, j, 1);
      rot(0, Vec3::UnitZ(), c[0]);
      set_axis(j, 1, Vec3::UnitX(), -1);
      set_axis(j, 2, Vec3::UnitY(), -1);
    } else if (type == "SliderJoint") {
      require_coordinates(jn, j, 1);
      tra(0, Vec3::UnitX(), c[0]);
    } else if (type == "WeldJoint") {
      require_coordinates(jn, j, 0);
    } else if (type == "BallJoint" || type == "GimbalJoint") {
      require_coordinates(jn, j, 3);
      rot(0, Vec3::UnitX(), c[0]);
      rot(1, Vec3::UnitY(), c[1]);
      rot(2, Vec3::UnitZ(), c[2]);
    } else if (type == "UniversalJoint") {
      require_coordinates(jn, j, 2);
      rot(0, Vec3::UnitX(), c[0]);
      rot(1, Vec3::UnitY(), c[1]);
    } else if (type == "FreeJoint") {
      require_coordinates(jn, j, 6);
      rot(0, Vec3::UnitX(), c[0]);
      rot(1, Vec3::UnitY(), c[1]);
      rot(2, Vec3::UnitZ(), c[2]);
      tra(0, Vec3::UnitX(), c[3]);
      tra(1, Vec3::UnitY(), c[4]);
      tra(2, Vec3::UnitZ(), c[5]);
    } else if (type == "PlanarJoint") {
      require_coordinates(jn, j, 3);
      rot(0, Vec3::UnitZ(), c[0]);
      set_axis(j, 1, Vec3::UnitX(), -1);
      set_axis(j, 2, Vec3::UnitY(), -1);
      tra(0, Vec3::UnitX(), c[1]);
      tra(1, Vec3::UnitY(), c[2]);
    } else if (type == "EllipsoidJoint") {
      require_coordinates(jn, j, 3);
      j.kind = JointKind::Ellipsoid;
      j.radii = xml::vec3(doc_, jn, "radii_x_y_z");
      if ((j.radii.array() <= 0).any()) throw doc_.error(jn, "radii_x_y_z must be three positive numbers");
      for (int k : c) infer_motion(k, MotionType::Rotational);
    } else if (type == "ScapulothoracicJoint") {
      require_coordinates(jn, j, 4);
      j.kind = JointKind::Scapulothoracic;
      j.radii = xml::vec3(doc_, jn, "thoracic_ellipsoid_radii_x_y_z");
      if ((j.radii.array() <= 0).any())
        throw doc_.error(jn, "thoracic_ellipsoid_radii_x_y_z must be three positive numbers");
      const auto o = xml::numbers(doc_, jn.child("scapula_winging_axis_origin"));
      const auto d = xml::numbers(doc_, jn.child("scapula_winging_axis_direction"));
      if (o.size() != 2) throw doc_.error(jn, "scapula_winging_axis_origin needs 2 numbers");
      if (d.size() != 1) throw doc_.error(jn, "scapula_winging_axis_direction needs 1 number");
      j.winging_origin = Vec3(o[0], o[1], 0);
      j.winging_direction = Vec3(d[0], 0, 0);
      for (int k : c) infer_motion(k, MotionType::Rotational);
    }
  }

  void read_spatial_transform(const pugi::xml_node& jn, Joint& j) {
    const pugi::xml_node st = jn.child("SpatialTransform");
    if (!st) throw doc_.error(jn, "a CustomJoint needs a <SpatialTransform>");
    static const char* names[6] = {"rotation1", "rotation2", "rotation3", "translation1", "translation2", "translation3"};
    std::vector<pugi::xml_node> axes;
    for (pugi::xml_node a = st.first_child(); a; a = a.next_sibling())
      if (a.type() == pugi::node_element) {
        if (std::string(a.name()) != "TransformAxis")
          throw doc_.error(a, std::string("unknown element <") + a.name() + "> in <SpatialTransform> (expected TransformAxis)");
        axes.push_back(a);
      }
    std::set<int> used;
    bool explicit_function[6] = {false, false, false, false, false, false};
    for (std::size_t k = 0; k < axes.size(); ++k) {
      const pugi::xml_node a = axes[k];
      int i = -1;
      for (int n = 0; n < 6; ++n)
        if (name_of(a) == names[n]) i = n;
      if (i < 0) {
        if (axes.size() == 6 && name_of(a).empty()) i = static_cast<int>(k);
        else throw doc_.error(a, "TransformAxis name must be rotation1..3 or translation1..3, found '" + name_of(a) + "'");
      }
      if (!used.insert(i).second) throw doc_.error(a, std::string("a second ") + names[i]);
      TransformAxis& ax = j.axes[i];
      Vec3 axis = xml::vec3(doc_, a, "axis", Vec3::Unit(i % 3));
      const auto coords = xml::split_ws(xml::child_text(a, "coordinates"));
      if (coords.size() > 1)
        throw doc_.error(a, "a TransformAxis of more than one coordinate is not supported (found " +
                                std::to_string(coords.size()) + ")");
      ax.coordinate = coords.empty() ? -1 : local_coordinate(j, coords[0], a);
      FunctionPtr f;
      if (auto holder = a.child("function")) f = parse_function_in(doc_, holder);
      // 4.x: the function is the axis's one other child element, whatever its type
      for (pugi::xml_node c = a.first_child(); c && !f; c = c.next_sibling()) {
        if (c.type() != pugi::node_element) continue;
        const std::string tag = c.name();
        if (tag == "coordinates" || tag == "axis" || tag == "function") continue;
        f = parse_function(doc_, c);
      }
      explicit_function[i] = f != nullptr;
      if (!f) f = ax.coordinate >= 0 ? make_linear(1, 0) : make_constant(0);
      ax.function = f;
      const double len = axis.norm();
      if (!(len > 0) || !std::isfinite(len)) {
        if (ax.coordinate >= 0) throw doc_.error(a, "the axis of a TransformAxis with a coordinate must not be zero");
        axis = Vec3::Unit(i % 3);
      } else {
        axis /= len;
      }
      ax.axis = axis;
    }
    // every joint coordinate must move something
    for (int k : j.coordinates) {
      bool found = false;
      for (const auto& ax : j.axes) found = found || ax.coordinate == k;
      if (!found)
        throw doc_.error(jn, "coordinate '" + model_.coordinates[k].name + "' of CustomJoint '" + j.name +
                                 "' is used by none of its TransformAxis");
    }
    // axes are used as written (normalized), as OpenSim does for files of Version >= 10901
    // motion types as OpenSim's CustomJoint::constructCoordinates derives them (the file's
    // motion_type is not used since 3.x): an axis whose function is a LinearFunction of slope
    // ±1 makes the coordinate Rotational (axes 1-3) or Translational (4-6), later axes winning;
    // any other function makes it Coupled unless a pure axis already decided
    for (int k : j.coordinates) {
      enum { Undefined, Rot, Trans, Coup } mt = Undefined;
      for (int i = 0; i < 6; ++i) {
        if (j.axes[i].coordinate != k || !explicit_function[i]) continue;
        const Function& f = *j.axes[i].function;
        const double slope = f.eval(0).df;
        if (f.type() == "LinearFunction" && (slope == 1.0 || slope == -1.0)) mt = i < 3 ? Rot : Trans;
        else if (mt == Undefined) mt = Coup;
      }
      Coordinate& c = model_.coordinates[k];
      if (mt == Rot) c.motion = MotionType::Rotational;
      else if (mt == Trans) c.motion = MotionType::Translational;
      else if (mt == Coup) c.motion = MotionType::Coupled;
    }
  }

  // ---- wrap objects, markers -------------------------------------------------------------
  void read_wrap_objects() {
    for (std::size_t fb = 0; fb < file_bodies_.size(); ++fb) {
      const pugi::xml_node b = file_bodies_[fb].node;
      if (!b) continue;
      for (const auto& w : set_objects(b.child("WrapObjectSet"))) {
        static const std::set<std::string> types{"WrapCylinder", "WrapSphere", "WrapEllipsoid", "WrapTorus"};
        const std::string type = w.name();
        if (!types.count(type))
          throw doc_.error(w, "unknown wrap object type '" + type + "' (cohort reads WrapCylinder, WrapSphere, WrapEllipsoid, WrapTorus)");
        WrapObject o;
        o.name = name_of(w);
        o.type = type;
        o.body = file_to_model_[fb];
        o.X_BW.R = body_xyz<double>(xml::vec3(doc_, w, "xyz_body_rotation"));
        o.X_BW.p = xml::vec3(doc_, w, "translation");
        o.quadrant = xml::child_text(w, "quadrant");
        if (o.quadrant.empty()) o.quadrant = "all";
        o.active = xml::boolean(doc_, w, "active", true);
        o.radius = xml::number(doc_, w, "radius", 0);
        o.length = xml::number(doc_, w, "length", 0);
        o.dimensions = xml::vec3(doc_, w, "dimensions");
        o.inner_radius = xml::number(doc_, w, "inner_radius", 0);
        o.outer_radius = xml::number(doc_, w, "outer_radius", 0);
        if (type == "WrapCylinder" && !(o.radius > 0)) throw doc_.error(w, "a WrapCylinder needs a positive radius");
        if (type == "WrapSphere" && !(o.radius > 0)) throw doc_.error(w, "a WrapSphere needs a positive radius");
        if (type == "WrapEllipsoid" && !(o.dimensions.array() > 0).all())
          throw doc_.error(w, "a WrapEllipsoid needs three positive dimensions");
        model_.wrap_objects.push_back(o);
      }
    }
  }

  void read_markers(const pugi::xml_node& model_node) {
    for (const auto& m : set_objects(model_node.child("MarkerSet"))) {
      if (std::string(m.name()) != "Marker")
        throw doc_.error(m, std::string("unknown element <") + m.name() + "> in <MarkerSet> (expected Marker)");
      Marker mk;
      mk.name = name_of(m);
      const FrameRef F = resolve_attachment(m, "socket_parent_frame", "body");
      mk.body = F.body;
      mk.location = F.X_BF.apply(xml::vec3(doc_, m, "location"));
      mk.fixed = xml::boolean(doc_, m, "fixed", false);
      model_.markers.push_back(mk);
    }
  }

  // ---- constraints -----------------------------------------------------------------------
  int coordinate_by_path(const std::string& path, const pugi::xml_node& at) {
    const auto parts = path_parts(path);
    if (parts.empty()) throw doc_.error(at, "empty coordinate reference");
    for (std::size_t i = 0; i < model_.coordinates.size(); ++i)
      if (model_.coordinates[i].name == parts.back()) return static_cast<int>(i);
    throw doc_.error(at, "coordinate '" + path + "' does not exist in the model");
  }

  bool enabled(const pugi::xml_node& n) {
    if (n.child("isDisabled")) return !xml::boolean(doc_, n, "isDisabled", false);
    if (n.child("appliesForce")) return xml::boolean(doc_, n, "appliesForce", true);
    if (n.child("isEnforced")) return xml::boolean(doc_, n, "isEnforced", true);
    return true;
  }

  void read_constraints(const pugi::xml_node& model_node) {
    for (const auto& c : set_objects(model_node.child("ConstraintSet"))) {
      const std::string type = c.name();
      if (type == "CoordinateCouplerConstraint") {
        CoordinateCoupler cc;
        cc.name = name_of(c);
        cc.line = doc_.line_of(c);
        cc.enabled = enabled(c);
        for (const auto& n : xml::split_ws(xml::child_text(c, "independent_coordinate_names")))
          cc.independent.push_back(coordinate_by_path(n, c));
        if (cc.independent.size() != 1)
          throw doc_.error(c, "a CoordinateCouplerConstraint needs exactly one independent coordinate (found " +
                                  std::to_string(cc.independent.size()) + ")");
        cc.dependent = coordinate_by_path(xml::child_text(c, "dependent_coordinate_name"), c);
        cc.function = parse_function_in(doc_, c.child("coupled_coordinates_function"));
        if (!cc.function) throw doc_.error(c, "missing <coupled_coordinates_function>");
        cc.scale_factor = xml::number(doc_, c, "scale_factor", 1.0);
        model_.couplers.push_back(cc);
      } else if (type == "PointConstraint") {
        PointConstraintSpec pc;
        pc.name = name_of(c);
        pc.line = doc_.line_of(c);
        pc.enabled = enabled(c);
        std::string b1 = xml::child_text(c, "socket_body_1"), b2 = xml::child_text(c, "socket_body_2");
        if (b1.empty()) b1 = xml::child_text(c, "body_1");
        if (b2.empty()) b2 = xml::child_text(c, "body_2");
        const FrameRef F1 = resolve_frame(b1, {}, c), F2 = resolve_frame(b2, {}, c);
        pc.body1 = F1.body;
        pc.body2 = F2.body;
        pc.p1 = F1.X_BF.apply(xml::vec3(doc_, c, "location_body_1"));
        pc.p2 = F2.X_BF.apply(xml::vec3(doc_, c, "location_body_2"));
        model_.point_constraints.push_back(pc);
      } else {
        throw doc_.error(c, "unknown constraint type '" + type +
                                "' (cohort reads CoordinateCouplerConstraint and PointConstraint)");
      }
    }
  }

  // ---- forces ----------------------------------------------------------------------------
  void flatten(const pugi::xml_node& n, const std::string& prefix, std::map<std::string, std::string>& out) {
    for (pugi::xml_node c = n.first_child(); c; c = c.next_sibling()) {
      if (c.type() != pugi::node_element) continue;
      const std::string tag = c.name();
      if (tag == "GeometryPath" || tag == "Appearance" || tag == "VisibleObject") continue;
      bool leaf = true;
      for (pugi::xml_node g = c.first_child(); g; g = g.next_sibling())
        if (g.type() == pugi::node_element) leaf = false;
      if (leaf) out[prefix + tag] = xml::text(c);
      else flatten(c, prefix + tag + "/", out);
    }
  }

  PathPoint read_path_point(const pugi::xml_node& p) {
    PathPoint pp;
    pp.name = name_of(p);
    const std::string type = p.name();
    const FrameRef F = resolve_attachment(p, "socket_parent_frame", "body");
    pp.body = F.body;
    pp.location = F.X_BF.apply(xml::vec3(doc_, p, "location"));
    if (type == "PathPoint") {
      pp.kind = PathPoint::Kind::Fixed;
    } else if (type == "ConditionalPathPoint") {
      pp.kind = PathPoint::Kind::Conditional;
      std::string cref = xml::child_text(p, "socket_coordinate");
      if (cref.empty()) cref = xml::child_text(p, "coordinate");
      pp.coordinate = coordinate_by_path(cref, p);
      const auto r = xml::numbers(doc_, p.child("range"));
      if (r.size() != 2) throw doc_.error(p, "a ConditionalPathPoint needs a <range> of two numbers");
      pp.range_min = r[0];
      pp.range_max = r[1];
    } else if (type == "MovingPathPoint") {
      pp.kind = PathPoint::Kind::Moving;
      static const char* loc[3] = {"x_location", "y_location", "z_location"};
      static const char* sock[3] = {"socket_x_coordinate", "socket_y_coordinate", "socket_z_coordinate"};
      static const char* old[3] = {"x_coordinate", "y_coordinate", "z_coordinate"};
      for (int i = 0; i < 3; ++i) {
        pp.moving[i] = parse_function_in(doc_, p.child(loc[i]));
        std::string cref = xml::child_text(p, sock[i]);
        if (cref.empty()) cref = xml::child_text(p, old[i]);
        if (pp.moving[i]) {
          if (cref.empty()) throw doc_.error(p, std::string("a MovingPathPoint with a ") + loc[i] + " needs its coordinate");
          pp.moving_coordinate[i] = coordinate_by_path(cref, p);
        }
      }
      if (F.X_BF.p.norm() != 0 || !F.X_BF.R.isIdentity())
        throw doc_.error(p, "a MovingPathPoint on an offset frame is not supported");
    } else {
      throw doc_.error(p, "unknown path point type '" + type + "' (expected PathPoint, ConditionalPathPoint, MovingPathPoint)");
    }
    return pp;
  }

  GeometryPath read_path(const pugi::xml_node& gp) {
    GeometryPath path;
    for (const auto& p : set_objects(gp.child("PathPointSet"))) path.points.push_back(read_path_point(p));
    for (const auto& w : set_objects(gp.child("PathWrapSet"))) {
      if (std::string(w.name()) != "PathWrap") throw doc_.error(w, std::string("unknown element <") + w.name() + "> in <PathWrapSet>");
      PathWrap pw;
      const std::string obj = xml::child_text(w, "wrap_object");
      for (std::size_t i = 0; i < model_.wrap_objects.size(); ++i)
        if (model_.wrap_objects[i].name == obj) pw.wrap_object = static_cast<int>(i);
      if (pw.wrap_object < 0) throw doc_.error(w, "wrap object '" + obj + "' does not exist in the model");
      pw.method = xml::child_text(w, "method");
      if (pw.method.empty()) pw.method = "hybrid";
      const auto r = xml::numbers(doc_, w.child("range"));
      if (r.size() == 2) {
        pw.range_begin = static_cast<int>(r[0]);
        pw.range_end = static_cast<int>(r[1]);
      }
      path.wraps.push_back(pw);
    }
    if (path.points.size() < 2) throw doc_.error(gp, "a geometry path needs at least two points");
    return path;
  }

  void read_force(const pugi::xml_node& f) {
    const std::string type = f.name();
    Force force;
    force.name = name_of(f);
    force.type = type;
    force.line = doc_.line_of(f);
    force.enabled = enabled(f);
    flatten(f, "", force.properties);
    force.optimal_force = xml::number(doc_, f, "optimal_force", 1.0);
    force.min_control = xml::number(doc_, f, "min_control", -std::numeric_limits<double>::infinity());
    force.max_control = xml::number(doc_, f, "max_control", std::numeric_limits<double>::infinity());
    if (muscle_types().count(type)) {
      force.category = Force::Category::Muscle;
      if (type.find("Deprecated") != std::string::npos || type.rfind("Schutte", 0) == 0 || type.rfind("Delp", 0) == 0)
        warn(doc_.path() + ":" + std::to_string(force.line) + ": muscle '" + force.name + "' of the old type " +
             type + " is read as its closest current model (Thelen2003Muscle)");
      force.max_isometric_force = xml::required_number(doc_, f, "max_isometric_force");
      force.optimal_fiber_length = xml::required_number(doc_, f, "optimal_fiber_length");
      force.tendon_slack_length = xml::required_number(doc_, f, "tendon_slack_length");
      force.pennation_angle_at_optimal = xml::number(doc_, f, "pennation_angle_at_optimal", 0.0);
      force.max_contraction_velocity = xml::number(doc_, f, "max_contraction_velocity", 10.0);
      if (!f.child("max_control")) force.max_control = 1;
      if (!f.child("min_control")) force.min_control = 0;
      const pugi::xml_node gp = f.child("GeometryPath");
      if (!gp) throw doc_.error(f, "a muscle needs a <GeometryPath>");
      force.path = read_path(gp);
    } else if (actuator_types().count(type)) {
      force.category = Force::Category::Actuator;
      if (type == "CoordinateActuator" || type == "ActivationCoordinateActuator") {
        force.coordinate = coordinate_by_path(xml::child_text(f, "coordinate"), f);
      } else if (type == "PointActuator") {
        force.body = resolve_body(xml::child_text(f, "body"), f);
        force.point = xml::vec3(doc_, f, "point");
        force.direction = xml::vec3(doc_, f, "direction");
        force.point_is_global = xml::boolean(doc_, f, "point_is_global", false);
        force.force_is_global = xml::boolean(doc_, f, "force_is_global", false);
      } else if (type == "TorqueActuator") {
        std::string a = xml::child_text(f, "bodyA"), b = xml::child_text(f, "bodyB");
        if (a.empty()) a = xml::child_text(f, "socket_bodyA");
        if (b.empty()) b = xml::child_text(f, "socket_bodyB");
        force.body = resolve_body(a, f);
        force.body2 = b.empty() ? 0 : resolve_body(b, f);
        force.direction = xml::vec3(doc_, f, "axis");
        force.torque_is_global = xml::boolean(doc_, f, "torque_is_global", true);
      }
    } else if (passive_types().count(type)) {
      force.category = Force::Category::Passive;
      if (type == "CoordinateLimitForce" || type == "SpringGeneralizedForce")
        force.coordinate = coordinate_by_path(xml::child_text(f, "coordinate"), f);
      if (type == "PointToPointSpring") {
        std::string a = xml::child_text(f, "socket_body1"), b = xml::child_text(f, "socket_body2");
        if (a.empty()) a = xml::child_text(f, "body1");
        if (b.empty()) b = xml::child_text(f, "body2");
        force.body = resolve_body(a, f);
        force.body2 = resolve_body(b, f);
      }
    } else {
      throw doc_.error(f, "unknown force type '" + type + "' (cohort reads: " + join(supported_force_types()) + ")");
    }
    model_.forces.push_back(std::move(force));
  }

  // ---- the rest ----------------------------------------------------------------------------
  void check_other_sets(const pugi::xml_node& model_node) {
    for (const char* set : {"ControllerSet", "ComponentSet", "ContactGeometrySet"}) {
      const auto objs = set_objects(model_node.child(set));
      if (!objs.empty())
        throw doc_.error(objs.front(), std::string("<") + objs.front().name() + "> in <" + set +
                                           "> is not modelled by cohort; remove it from the model to use it here");
    }
    const auto probes = set_objects(model_node.child("ProbeSet"));
    if (!probes.empty())
      warn(doc_.path() + ": " + std::to_string(probes.size()) +
           " probe(s) in <ProbeSet> are ignored (they do not change the dynamics)");
  }
};

}  // namespace

Model read_osim(const std::string& path, const ReadOptions& options) {
  const xml::Document doc(path);
  return Reader(doc, options).read();
}

Model read_osim_string(const std::string& text, const std::string& label, const ReadOptions& options) {
  const xml::Document doc = xml::Document::from_string(text, label);
  return Reader(doc, options).read();
}

Model with_force_set(const Model& model, const std::string& force_set_path, bool replace,
                     const ReadOptions& options) {
  const xml::Document doc(force_set_path);
  Model out = model;
  Reader(doc, options).read_force_file(out, replace);
  return out;
}

}  // namespace cohort
