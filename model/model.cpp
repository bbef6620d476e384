#include "model/model.hpp"

#include <Eigen/Eigenvalues>
#include <cmath>

#include "model/error.hpp"

namespace cohort {

const char* to_string(MotionType t) {
  switch (t) {
    case MotionType::Rotational: return "rotational";
    case MotionType::Translational: return "translational";
    case MotionType::Coupled: return "coupled";
  }
  return "?";
}

double Model::total_mass() const {
  double m = 0;
  for (std::size_t b = 1; b < bodies.size(); ++b) m += bodies[b].mass;
  return m;
}

static int lookup(const std::map<std::string, int>& m, const std::string& key) {
  const auto it = m.find(key);
  return it == m.end() ? -1 : it->second;
}

int Model::body_index(const std::string& n) const { return lookup(body_by_name_, n); }
int Model::coordinate_index(const std::string& n) const { return lookup(coord_by_name_, n); }
int Model::marker_index(const std::string& n) const { return lookup(marker_by_name_, n); }
int Model::joint_index(const std::string& n) const { return lookup(joint_by_name_, n); }
int Model::force_index(const std::string& n) const { return lookup(force_by_name_, n); }

Eigen::VectorXd Model::default_q() const {
  Eigen::VectorXd q(nq());
  for (int i = 0; i < nq(); ++i) q[i] = coordinates[i].default_value;
  return q;
}

void Model::finalize() {
  const std::string where = file.empty() ? name : file;
  if (bodies.empty()) throw InputError(where, 0, "the model has no ground body");
  if (joints.size() != bodies.size())
    throw InputError(where, 0, "internal: joints and bodies differ in number");
  body_by_name_.clear();
  coord_by_name_.clear();
  marker_by_name_.clear();
  joint_by_name_.clear();
  force_by_name_.clear();
  int q = 0;
  for (int b = 0; b < nbodies(); ++b) {
    Body& body = bodies[b];
    if (!body_by_name_.emplace(body.name, b).second)
      throw InputError(where, body.line, "two bodies are named '" + body.name + "'");
    if (b == 0) continue;
    Joint& j = joints[b];
    if (j.parent < 0 || j.parent >= b)
      throw InputError(where, j.line, "joint '" + j.name + "': its parent must come before its child");
    body.parent = j.parent;
    j.child = b;
    j.X_MB = j.X_BM.inverse();
    if (!std::isfinite(body.mass) || body.mass < 0)
      throw InputError(where, body.line,
                       "body '" + body.name + "': mass must be a finite non-negative number");
    if (!body.inertia_com.allFinite() || !body.com.allFinite())
      throw InputError(where, body.line, "body '" + body.name + "': inertia or mass_center is not finite");
    if (body.mass > 0) {
      // a physical inertia is symmetric positive semi-definite (the triangle inequality of the
      // principal moments is not required: real models such as the shoulder's clavicle break it
      // slightly and OpenSim accepts them)
      Eigen::SelfAdjointEigenSolver<Mat3> es(0.5 * (body.inertia_com + body.inertia_com.transpose()));
      const Vec3 ev = es.eigenvalues();
      const double tol = 1e-9 * std::max(1.0, ev.cwiseAbs().maxCoeff());
      if (ev.minCoeff() < -tol)
        throw InputError(where, body.line,
                         "body '" + body.name + "': inertia is not positive definite (principal moments " +
                             std::to_string(ev[0]) + ", " + std::to_string(ev[1]) + ", " +
                             std::to_string(ev[2]) + ")");
    }
    body.inertia = Inertia::from_com(body.mass, body.com, body.inertia_com);
    if (j.q_start != q)
      throw InputError(where, j.line, "internal: joint '" + j.name + "' coordinates are not contiguous");
    q += j.nq;
    if (!joint_by_name_.emplace(j.name, b).second)
      throw InputError(where, j.line, "two joints are named '" + j.name + "'");
  }
  if (q != nq()) throw InputError(where, 0, "internal: coordinate count does not match the joints");
  for (int i = 0; i < nq(); ++i) {
    coordinates[i].index = i;
    if (!coord_by_name_.emplace(coordinates[i].name, i).second)
      throw InputError(where, 0, "two coordinates are named '" + coordinates[i].name + "'");
  }
  for (int i = 0; i < static_cast<int>(markers.size()); ++i)
    if (!marker_by_name_.emplace(markers[i].name, i).second)
      throw InputError(where, 0, "two markers are named '" + markers[i].name + "'");
  for (int i = 0; i < static_cast<int>(forces.size()); ++i)
    force_by_name_.emplace(forces[i].name, i);
}

}  // namespace cohort
