#include "model/dynamics.hpp"

#include <Eigen/Cholesky>
#include <Eigen/LU>

namespace cohort {

namespace {
// gravity as a fictitious upward acceleration of ground: a_0 = [0; -g]
Vec6 ground_acceleration(const Model& model) {
  Vec6 a0;
  a0 << Vec3::Zero(), -model.gravity;
  return a0;
}
}  // namespace

const Eigen::VectorXd& rnea(const Model& model, Workspace& ws, const Eigen::VectorXd& q,
                            const Eigen::VectorXd& qd, const Eigen::VectorXd& qdd,
                            const std::vector<Vec6>* f_ext) {
  forward_kinematics(model, ws, q, qd);
  const int nb = model.nbodies();
  ws.a[0] = ground_acceleration(model);
  // forward pass: accelerations and the forces each body needs
  for (int b = 1; b < nb; ++b) {
    const Joint& j = model.joints[b];
    Vec6 Sqdd = Vec6::Zero();
    for (int k = j.q_start; k < j.q_start + j.nq; ++k) Sqdd += ws.S.col(k) * qdd[k];
    ws.a[b] = ws.Xup[b] * ws.a[j.parent] + Sqdd + ws.c[b];
    const Inertia& I = model.bodies[b].inertia;
    ws.f[b] = I * ws.a[b] + cross_force<double>(ws.v[b], I * ws.v[b]);
    if (f_ext) ws.f[b] -= (*f_ext)[b];
  }
  // backward pass: project onto the joints, pass the rest to the parent
  for (int b = nb - 1; b > 0; --b) {
    const Joint& j = model.joints[b];
    for (int k = j.q_start; k < j.q_start + j.nq; ++k) ws.tau[k] = ws.S.col(k).dot(ws.f[b]);
    if (j.parent > 0) ws.f[j.parent] += ws.Xup[b].transpose() * ws.f[b];
  }
  return ws.tau;
}

const Eigen::VectorXd& nonlinear_effects(const Model& model, Workspace& ws,
                                         const Eigen::VectorXd& q, const Eigen::VectorXd& qd) {
  return rnea(model, ws, q, qd, ws.zeros);
}

const Eigen::MatrixXd& crba(const Model& model, Workspace& ws, const Eigen::VectorXd& q) {
  forward_kinematics(model, ws, q, ws.zeros);
  const int nb = model.nbodies();
  for (int b = 1; b < nb; ++b) ws.Ic[b] = model.bodies[b].inertia.matrix();
  // composite inertias, leaves to root
  for (int b = nb - 1; b > 0; --b) {
    const int p = model.joints[b].parent;
    if (p > 0) ws.Ic[p].noalias() += ws.Xup[b].transpose() * ws.Ic[b] * ws.Xup[b];
  }
  ws.M.setZero();
  Eigen::Matrix<double, 6, 6> F;
  for (int b = 1; b < nb; ++b) {
    const Joint& j = model.joints[b];
    if (j.nq == 0) continue;
    auto Sb = ws.S.middleCols(j.q_start, j.nq);
    F.leftCols(j.nq).noalias() = ws.Ic[b] * Sb;
    ws.M.block(j.q_start, j.q_start, j.nq, j.nq).noalias() = Sb.transpose() * F.leftCols(j.nq);
    // walk to the root, carrying F into each ancestor's frame
    int body = b;
    while (model.joints[body].parent > 0) {
      F.leftCols(j.nq) = (ws.Xup[body].transpose() * F.leftCols(j.nq)).eval();
      body = model.joints[body].parent;
      const Joint& ja = model.joints[body];
      if (ja.nq == 0) continue;
      auto Sa = ws.S.middleCols(ja.q_start, ja.nq);
      ws.M.block(ja.q_start, j.q_start, ja.nq, j.nq).noalias() = Sa.transpose() * F.leftCols(j.nq);
      ws.M.block(j.q_start, ja.q_start, j.nq, ja.nq) =
          ws.M.block(ja.q_start, j.q_start, ja.nq, j.nq).transpose();
    }
  }
  return ws.M;
}

const Eigen::VectorXd& aba(const Model& model, Workspace& ws, const Eigen::VectorXd& q,
                           const Eigen::VectorXd& qd, const Eigen::VectorXd& tau,
                           const std::vector<Vec6>* f_ext) {
  forward_kinematics(model, ws, q, qd);
  const int nb = model.nbodies();
  // articulated inertias start as the rigid ones; bias forces as gyroscopic minus external
  for (int b = 1; b < nb; ++b) {
    const Inertia& I = model.bodies[b].inertia;
    ws.Ic[b] = I.matrix();
    ws.pA[b] = cross_force<double>(ws.v[b], I * ws.v[b]);
    if (f_ext) ws.pA[b] -= (*f_ext)[b];
  }
  // backward pass
  for (int b = nb - 1; b > 0; --b) {
    const Joint& j = model.joints[b];
    const int p = j.parent;
    const int n = j.nq;
    Mat6 Ia;
    Vec6 pa;
    if (n > 0) {
      auto Sb = ws.S.middleCols(j.q_start, n);
      ws.U[b].noalias() = ws.Ic[b] * Sb;
      Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, 6, 6> D = Sb.transpose() * ws.U[b];
      ws.Dinv[b] = D.inverse();
      ws.uu[b] = tau.segment(j.q_start, n) - Sb.transpose() * ws.pA[b];
      Ia.noalias() = ws.Ic[b] - ws.U[b] * ws.Dinv[b] * ws.U[b].transpose();
      pa = ws.pA[b] + Ia * ws.c[b] + ws.U[b] * (ws.Dinv[b] * ws.uu[b]);
    } else {
      Ia = ws.Ic[b];
      pa = ws.pA[b] + Ia * ws.c[b];
    }
    if (p > 0) {
      ws.Ic[p].noalias() += ws.Xup[b].transpose() * Ia * ws.Xup[b];
      ws.pA[p].noalias() += ws.Xup[b].transpose() * pa;
    }
  }
  // forward pass
  ws.a[0] = ground_acceleration(model);
  for (int b = 1; b < nb; ++b) {
    const Joint& j = model.joints[b];
    const Vec6 a_prime = ws.Xup[b] * ws.a[j.parent] + ws.c[b];
    if (j.nq > 0) {
      auto Sb = ws.S.middleCols(j.q_start, j.nq);
      ws.qdd.segment(j.q_start, j.nq) = ws.Dinv[b] * (ws.uu[b] - ws.U[b].transpose() * a_prime);
      ws.a[b] = a_prime + Sb * ws.qdd.segment(j.q_start, j.nq);
    } else {
      ws.a[b] = a_prime;
    }
  }
  return ws.qdd;
}

Vec6 spatial_force_on_body(const Workspace& ws, int b, const Vec3& force_G, const Vec3& point_G,
                           const Vec3& torque_G) {
  // moment about ground's origin, then carried into the body frame
  Vec6 f_G;
  f_G << torque_G + point_G.cross(force_G), force_G;
  return ws.X_GB[b].force_to_B(f_G);
}

double kinetic_energy(const Model& model, const Workspace& ws) {
  double T = 0;
  for (int b = 1; b < model.nbodies(); ++b) T += 0.5 * ws.v[b].dot(model.bodies[b].inertia * ws.v[b]);
  return T;
}

double potential_energy(const Model& model, const Workspace& ws) {
  double V = 0;
  for (int b = 1; b < model.nbodies(); ++b)
    V -= model.bodies[b].mass * model.gravity.dot(ws.X_GB[b].apply(model.bodies[b].com));
  return V;
}

}  // namespace cohort
