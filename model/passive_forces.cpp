#include "model/passive_forces.hpp"

#include <sstream>
#include <string>

#include "model/error.hpp"
#include "model/kinematics.hpp"
#include "model/muscle.hpp"

namespace cohort {
namespace {

double number(const Force& f, const char* key, double fallback) {
  const auto it = f.properties.find(key);
  if (it == f.properties.end()) return fallback;
  try {
    return std::stod(it->second);
  } catch (const std::exception&) {
    throw InputError("", f.line, f.type + " '" + f.name + "': <" + key + "> is not a number: '" + it->second + "'");
  }
}

Vec3 vector3(const Force& f, const char* key) {
  const auto it = f.properties.find(key);
  if (it == f.properties.end()) return Vec3::Zero();
  std::istringstream in(it->second);
  Vec3 v;
  if (!(in >> v[0] >> v[1] >> v[2]))
    throw InputError("", f.line, f.type + " '" + f.name + "': <" + key + "> is not three numbers: '" + it->second + "'");
  return v;
}

struct SpringGeometry {
  Vec3 p1, p2;
  double d = 0;
};

SpringGeometry spring_points(const Workspace& ws, const Force& f) {
  SpringGeometry g;
  g.p1 = point_in_ground(ws, f.body, vector3(f, "point1"));
  g.p2 = point_in_ground(ws, f.body2, vector3(f, "point2"));
  g.d = (g.p2 - g.p1).norm();
  return g;
}

}  // namespace

bool is_modelled_passive_force(const Force& f) {
  return f.type == "CoordinateLimitForce" || f.type == "SpringGeneralizedForce" || f.type == "PointToPointSpring";
}

double add_passive_generalized_force(const Model& model, const Workspace& ws, const Force& f, const Eigen::VectorXd& q,
                                     const Eigen::VectorXd& qd, Eigen::Ref<Eigen::VectorXd> tau) {
  if (f.type == "CoordinateLimitForce") {
    const double v = coordinate_limit_force(model, f, q[f.coordinate], qd[f.coordinate]);
    tau[f.coordinate] += v;
    return v;
  }
  if (f.type == "SpringGeneralizedForce") {
    const double v = -number(f, "stiffness", 0) * (q[f.coordinate] - number(f, "rest_length", 0)) -
                     number(f, "viscosity", 0) * qd[f.coordinate];
    tau[f.coordinate] += v;
    return v;
  }
  if (f.type == "PointToPointSpring") {
    const SpringGeometry g = spring_points(ws, f);
    const double tension = number(f, "stiffness", 1) * (g.d - number(f, "rest_length", 0));
    if (g.d <= 0) return tension;  // no direction
    const Vec3 u = (g.p2 - g.p1) / g.d;
    Eigen::MatrixXd J1(3, model.nq()), J2(3, model.nq());
    point_jacobian(model, ws, f.body, g.p1, J1);
    point_jacobian(model, ws, f.body2, g.p2, J2);
    tau.noalias() -= tension * ((J2 - J1).transpose() * u);  // ∂d/∂q = uᵀ (J2 − J1)
    return tension;
  }
  throw InputError(model.file, f.line, f.type + " '" + f.name + "' is not a passive element cohort applies");
}

double spring_potential_energy(const Model& model, const Workspace& ws, const Force& f, const Eigen::VectorXd& q) {
  if (f.type == "SpringGeneralizedForce") {
    const double e = q[f.coordinate] - number(f, "rest_length", 0);
    return 0.5 * number(f, "stiffness", 0) * e * e;
  }
  if (f.type == "PointToPointSpring") {
    const double e = spring_points(ws, f).d - number(f, "rest_length", 0);
    return 0.5 * number(f, "stiffness", 1) * e * e;
  }
  (void)model;
  return 0;
}

}  // namespace cohort
