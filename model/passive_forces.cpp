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
    // ∂d/∂q = uᵀ (J2 − J1): each point's Jacobian column (ws.S_G, as point_jacobian) along u,
    // over the coordinates of its body's chain only (no matrices: forward dynamics calls this
    // at every right-hand side)
    const Vec3 u = (g.p2 - g.p1) / g.d;
    auto along = [&](int body, const Vec3& p, double sign) {
      for (int b = body; b > 0; b = model.bodies[b].parent) {
        const Joint& j = model.joints[b];
        for (int k = j.q_start; k < j.q_start + j.nq; ++k)
          tau[k] -= sign * tension * u.dot(Vec3(ws.S_G.col(k).tail<3>()) + Vec3(ws.S_G.col(k).head<3>()).cross(p));
      }
    };
    along(f.body2, g.p2, 1);
    along(f.body, g.p1, -1);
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
