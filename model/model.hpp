#pragma once
// The constant Model: bodies in tree order, one inbound joint each, coordinates, markers,
// forces (muscles, actuators, passive elements, with their geometry paths) and constraints.
// A Model never changes after it is built (parse -> compile -> run, as in MuJoCo); every
// per-evaluation result lives in a Workspace (model/workspace.hpp), one per thread.
#include <array>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "model/function.hpp"
#include "model/spatial.hpp"

namespace cohort {

enum class MotionType { Rotational, Translational, Coupled };
const char* to_string(MotionType t);

/// A generalized coordinate. Values are in radians or metres (as in .osim files).
struct Coordinate {
  std::string name;
  int joint = -1;   ///< index of the joint (= of its child body) that owns it
  int index = -1;   ///< its index in q (and in qdot, qddot, tau)
  MotionType motion = MotionType::Rotational;
  double default_value = 0;
  double default_speed = 0;
  double range_min = -1e300, range_max = 1e300;
  bool clamped = false, locked = false, prescribed = false;
  bool free_to_satisfy_constraints = false;
};

/// How a joint maps its coordinates to the transform between its frames F (on the parent) and
/// M (on the child).
enum class JointKind {
  Ground,          ///< placeholder for body 0
  FunctionBased,   ///< three rotations (body-fixed sequence) + three translations along axes,
                   ///< each a function of at most one coordinate (CustomJoint and the named
                   ///< joints that are special cases of it)
  Ellipsoid,       ///< Simbody's Ellipsoid mobilizer (EllipsoidJoint)
  Scapulothoracic  ///< OpenSim's ScapulothoracicJoint (ellipsoid + winging)
};

/// One of the six axes of a function-based joint.
struct TransformAxis {
  Vec3 axis = Vec3::UnitX();  ///< unit axis (rotations: in the rotating frame; translations: in F)
  int coordinate = -1;        ///< model coordinate index, -1 when the function is of nothing
  FunctionPtr function;       ///< never null (Constant 0 when the file gave none)
};

struct Joint {
  std::string name;
  std::string type;  ///< OpenSim's element name: CustomJoint, PinJoint, ...
  int line = 0;      ///< line in the .osim file
  JointKind kind = JointKind::Ground;
  int parent = -1;   ///< parent body
  int child = -1;    ///< child body (= the joint's index)
  Transform X_PF;    ///< the joint's parent frame F in the parent body
  Transform X_BM;    ///< the joint's child frame M in the child body
  Transform X_MB;    ///< X_BM.inverse(), filled by Model::finalize (kinematics reads it)
  int q_start = 0;   ///< first coordinate index in q
  int nq = 0;        ///< number of coordinates (= mobilities; q̇ = u for every joint)
  std::vector<int> coordinates;      ///< model coordinate indices, in the joint's order
  std::array<TransformAxis, 6> axes; ///< FunctionBased: rotation1..3, translation1..3
  // Ellipsoid / Scapulothoracic parameters.
  Vec3 radii = Vec3::Zero();         ///< ellipsoid radii (in F)
  Vec3 winging_origin = Vec3::Zero();       ///< Scapulothoracic: winging axis origin (x, y)
  Vec3 winging_direction = Vec3::Zero();    ///< Scapulothoracic: winging axis direction
};

struct Body {
  std::string name;
  int line = 0;
  double mass = 0;
  Vec3 com = Vec3::Zero();            ///< centre of mass in the body frame
  Mat3 inertia_com = Mat3::Zero();    ///< inertia about the centre of mass, body frame
  Inertia inertia;                    ///< spatial inertia about the body origin
  int parent = -1;                    ///< parent body (-1 for ground)
};

struct Marker {
  std::string name;
  int body = 0;
  Vec3 location = Vec3::Zero();  ///< in the body frame
  bool fixed = false;
};

/// A point of a geometry path.
struct PathPoint {
  enum class Kind { Fixed, Conditional, Moving };
  std::string name;
  Kind kind = Kind::Fixed;
  int body = 0;
  Vec3 location = Vec3::Zero();  ///< body frame (Fixed, Conditional)
  int coordinate = -1;           ///< Conditional: the coordinate whose range activates it
  double range_min = 0, range_max = 0;
  std::array<FunctionPtr, 3> moving;      ///< Moving: x, y, z as functions of a coordinate
  std::array<int, 3> moving_coordinate{{-1, -1, -1}};
};

struct WrapObject {
  std::string name;
  std::string type;  ///< WrapCylinder, WrapSphere, WrapEllipsoid, WrapTorus
  int body = 0;
  Transform X_BW;    ///< the wrap object's frame in its body
  std::string quadrant = "all";
  bool active = true;
  double radius = 0, length = 0;          ///< cylinder, sphere
  Vec3 dimensions = Vec3::Zero();         ///< ellipsoid radii
  double inner_radius = 0, outer_radius = 0;  ///< torus
};

struct PathWrap {
  int wrap_object = -1;  ///< index into Model::wrap_objects
  std::string method = "hybrid";
  int range_begin = -1, range_end = -1;  ///< 1-based path-point range, -1 for all
};

struct GeometryPath {
  std::vector<PathPoint> points;
  std::vector<PathWrap> wraps;
};

/// A force element: a muscle, an actuator (reserve or residual) or a passive element. The
/// mechanics come with static optimization; here every property is kept, the common ones typed.
struct Force {
  enum class Category { Muscle, Actuator, Passive };
  std::string name;
  std::string type;  ///< OpenSim's element name
  int line = 0;
  Category category = Category::Passive;
  bool enabled = true;
  // actuators
  double optimal_force = 1;
  double min_control = -1e300, max_control = 1e300;
  int coordinate = -1;                 ///< CoordinateActuator, CoordinateLimitForce
  int body = -1, body2 = -1;           ///< PointActuator (body), TorqueActuator (bodyA, bodyB)
  Vec3 point = Vec3::Zero(), direction = Vec3::Zero();
  bool point_is_global = false, force_is_global = false, torque_is_global = true;
  // muscles
  double max_isometric_force = 0, optimal_fiber_length = 0, tendon_slack_length = 0;
  double pennation_angle_at_optimal = 0, max_contraction_velocity = 10;
  GeometryPath path;
  /// Every scalar leaf property by path ("ActiveForceLengthCurve/minimum_value" -> "0").
  std::map<std::string, std::string> properties;
};

struct CoordinateCoupler {
  std::string name;
  int line = 0;
  bool enabled = true;
  std::vector<int> independent;
  int dependent = -1;
  FunctionPtr function;  ///< q_dep = scale_factor * f(q_indep)
  double scale_factor = 1;
};

struct PointConstraintSpec {
  std::string name;
  int line = 0;
  bool enabled = true;
  int body1 = 0, body2 = 0;
  Vec3 p1 = Vec3::Zero(), p2 = Vec3::Zero();  ///< points in each body frame that coincide
};

class Model {
 public:
  std::string name;
  std::string file;         ///< the .osim it came from ("" when built in code)
  int file_version = 0;     ///< the OpenSimDocument Version
  Vec3 gravity{0, -9.80665, 0};

  std::vector<Body> bodies;      ///< bodies[0] is ground; parents before children
  std::vector<Joint> joints;     ///< joints[b] is the inbound joint of body b (joints[0]: ground)
  std::vector<Coordinate> coordinates;  ///< in q order
  std::vector<Marker> markers;
  std::vector<WrapObject> wrap_objects;
  std::vector<Force> forces;
  std::vector<CoordinateCoupler> couplers;
  std::vector<PointConstraintSpec> point_constraints;

  int nq() const { return static_cast<int>(coordinates.size()); }
  int nbodies() const { return static_cast<int>(bodies.size()); }
  double total_mass() const;

  /// Index lookups; -1 when absent.
  int body_index(const std::string& name) const;
  int coordinate_index(const std::string& name) const;
  int marker_index(const std::string& name) const;
  int joint_index(const std::string& name) const;
  int force_index(const std::string& name) const;

  /// Default values of every coordinate.
  Eigen::VectorXd default_q() const;

  /// Finishes a model built in code or by the reader: checks the tree, orders the
  /// coordinates, computes spatial inertias. Throws InputError on an inconsistent model.
  void finalize();

 private:
  std::map<std::string, int> body_by_name_, coord_by_name_, marker_by_name_, joint_by_name_,
      force_by_name_;
};

}  // namespace cohort
