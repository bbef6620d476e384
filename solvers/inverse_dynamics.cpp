#include "solvers/inverse_dynamics.hpp"

#include <chrono>

#include "model/dynamics.hpp"

namespace cohort {

InverseDynamicsResult solve_inverse_dynamics(const Model& model, const Eigen::MatrixXd& q,
                                             const Eigen::MatrixXd& qd, const Eigen::MatrixXd& qdd,
                                             const std::vector<ExternalLoadSeries>& loads) {
  const auto t0 = std::chrono::steady_clock::now();
  InverseDynamicsResult res;
  const Eigen::Index frames = q.rows();
  res.tau.resize(frames, model.nq());
  Workspace ws(model);
  std::vector<Vec6> fext(model.nbodies(), Vec6::Zero());
  Eigen::VectorXd qi(model.nq()), qdi(model.nq()), qddi(model.nq());
  for (Eigen::Index f = 0; f < frames; ++f) {
    qi = q.row(f).transpose();
    qdi = qd.row(f).transpose();
    qddi = qdd.row(f).transpose();
    if (!qi.allFinite() || !qdi.allFinite() || !qddi.allFinite()) {
      res.status = InverseDynamicsResult::Status::Failure;
      res.message = "frame " + std::to_string(f) + ": the coordinates hold a non-finite value";
      res.tau.row(f).setConstant(std::numeric_limits<double>::quiet_NaN());
      continue;
    }
    // poses first, to carry the loads into the body frames
    if (!loads.empty()) {
      forward_kinematics(model, ws, qi);
      external_forces_at(model, ws, loads, f, fext);
    }
    res.tau.row(f) = rnea(model, ws, qi, qdi, qddi, loads.empty() ? nullptr : &fext).transpose();
  }
  res.solve_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return res;
}

void external_forces_at(const Model& model, const Workspace& ws, const std::vector<ExternalLoadSeries>& loads,
                        Eigen::Index frame, std::vector<Vec6>& fext) {
  fext.assign(model.nbodies(), Vec6::Zero());
  for (const auto& L : loads)
    fext[L.body] += spatial_force_on_body(ws, L.body, L.force.row(frame).transpose(), L.point.row(frame).transpose(),
                                          L.torque.row(frame).transpose());
}

std::string generalized_force_label(const Model& model, int coordinate) {
  const Coordinate& c = model.coordinates[coordinate];
  MotionType t = c.motion;
  if (t == MotionType::Coupled) {
    t = MotionType::Rotational;
    const Joint& j = model.joints[c.joint];
    if (j.kind == JointKind::FunctionBased)
      for (int i = 3; i < 6; ++i)
        if (j.axes[i].coordinate == coordinate) t = MotionType::Translational;
  }
  return c.name + (t == MotionType::Translational ? "_force" : "_moment");
}

}  // namespace cohort
