#include "model/kinematics.hpp"

#include "model/hyperdual.hpp"
#include "model/joint_transform.hpp"

namespace cohort {

Workspace::Workspace(const Model& model) {
  const int nb = model.nbodies(), nq = model.nq();
  X_FM.assign(nb, Transform());
  X_PB.assign(nb, Transform());
  X_GB.assign(nb, Transform());
  Xup.assign(nb, Mat6::Identity());
  S = Matrix6X::Zero(6, nq);
  S_G = Matrix6X::Zero(6, nq);
  v.assign(nb, Vec6::Zero());
  a.assign(nb, Vec6::Zero());
  c.assign(nb, Vec6::Zero());
  cJ.assign(nb, Vec6::Zero());
  f.assign(nb, Vec6::Zero());
  p_G_markers.assign(model.markers.size(), Vec3::Zero());
  J_markers = Eigen::MatrixXd::Zero(3 * static_cast<Eigen::Index>(model.markers.size()), nq);
  tau = Eigen::VectorXd::Zero(nq);
  qdd = Eigen::VectorXd::Zero(nq);
  M = Eigen::MatrixXd::Zero(nq, nq);
  Ic.assign(nb, Mat6::Zero());
  pA.assign(nb, Vec6::Zero());
  U.resize(nb);
  Dinv.resize(nb);
  uu.resize(nb);
  zeros = Eigen::VectorXd::Zero(nq);
}

namespace {
using detail::transform_of;

inline Vec3 vee_skew(const Mat3& A) {
  // vector of the skew-symmetric part of A
  return 0.5 * Vec3(A(2, 1) - A(1, 2), A(0, 2) - A(2, 0), A(1, 0) - A(0, 1));
}

}  // namespace

Transform joint_transform(const Model& model, int b, const Eigen::VectorXd& q) {
  return transform_of<double>(model.joints[b], q.data());
}

void joint_motion_by_differentiation(const Model& model, int b, const Eigen::VectorXd& q,
                                     const Eigen::VectorXd& qd, Transform& X_FM,
                                     Eigen::Ref<Matrix6X> S_M, Vec6& c_M) {
  const Joint& j = model.joints[b];
  const int n = model.nq();
  std::vector<HyperDual> qh(n);
  X_FM = transform_of<double>(j, q.data());
  const Mat3 Rt = X_FM.R.transpose();
  // one column per joint coordinate: first derivatives along that coordinate
  for (int k = 0; k < j.nq; ++k) {
    for (int i = 0; i < n; ++i) qh[i] = HyperDual(q[i]);
    qh[j.q_start + k].b = 1;
    const TransformT<HyperDual> X = transform_of<HyperDual>(j, qh.data());
    Mat3 dR;
    Vec3 dp;
    for (int r = 0; r < 3; ++r) {
      dp[r] = X.p[r].b;
      for (int s = 0; s < 3; ++s) dR(r, s) = X.R(r, s).b;
    }
    S_M.col(k) << vee_skew(Rt * dR), Rt * dp;
  }
  // velocity-product term: second derivative along q̇ (with q̈ = 0)
  for (int i = 0; i < n; ++i) qh[i] = HyperDual(q[i], qd[i], qd[i], 0);
  const TransformT<HyperDual> X = transform_of<HyperDual>(j, qh.data());
  Mat3 Rd, Rdd;
  Vec3 pd, pdd;
  for (int r = 0; r < 3; ++r) {
    pd[r] = X.p[r].b;
    pdd[r] = X.p[r].d;
    for (int s = 0; s < 3; ++s) {
      Rd(r, s) = X.R(r, s).b;
      Rdd(r, s) = X.R(r, s).d;
    }
  }
  c_M << vee_skew(Rt * Rdd), Rd.transpose() * pd + Rt * pdd;
}

void joint_motion(const Model& model, int b, const Eigen::VectorXd& q, const Eigen::VectorXd& qd,
                  Transform& X_FM, Eigen::Ref<Matrix6X> S_M, Vec6& c_M) {
  const Joint& j = model.joints[b];
  if (j.kind != JointKind::FunctionBased) {
    if (j.kind == JointKind::Ground) {
      X_FM = Transform();
      c_M.setZero();
      return;
    }
    joint_motion_by_differentiation(model, b, q, qd, X_FM, S_M, c_M);
    return;
  }
  // rotation angles θi, their rates and (q̈ = 0) second rates; dθi/dq of its coordinate
  double th_d[3], th_dd[3], th_q[3];
  Mat3 Ri[3];
  for (int i = 0; i < 3; ++i) {
    const TransformAxis& ax = j.axes[i];
    const double x = ax.coordinate >= 0 ? q[ax.coordinate] : 0.0;
    const double xd = ax.coordinate >= 0 ? qd[ax.coordinate] : 0.0;
    const FunctionValue fv = ax.function->eval(x);
    Ri[i] = rotation<double>(ax.axis, fv.f);
    th_q[i] = fv.df;
    th_d[i] = fv.df * xd;
    th_dd[i] = fv.ddf * xd * xd;
  }
  X_FM.R = Ri[0] * Ri[1] * Ri[2];
  // the rotation axes seen in M: ã3 = a3, ã2 = R3ᵀ a2, ã1 = (R2 R3)ᵀ a1
  const Vec3 at3 = j.axes[2].axis;
  const Vec3 at2 = Ri[2].transpose() * j.axes[1].axis;
  const Vec3 at1 = (Ri[1] * Ri[2]).transpose() * j.axes[0].axis;
  const Vec3 at[3] = {at1, at2, at3};
  const Vec3 w = at1 * th_d[0] + at2 * th_d[1] + at3 * th_d[2];
  // translations along axes fixed in F
  Vec3 p = Vec3::Zero(), pd = Vec3::Zero(), pdd = Vec3::Zero();
  double tr_q[3];
  for (int i = 0; i < 3; ++i) {
    const TransformAxis& ax = j.axes[3 + i];
    const double x = ax.coordinate >= 0 ? q[ax.coordinate] : 0.0;
    const double xd = ax.coordinate >= 0 ? qd[ax.coordinate] : 0.0;
    const FunctionValue fv = ax.function->eval(x);
    p += ax.axis * fv.f;
    pd += ax.axis * (fv.df * xd);
    pdd += ax.axis * (fv.ddf * xd * xd);
    tr_q[i] = fv.df;
  }
  X_FM.p = p;
  const Mat3 Rt = X_FM.R.transpose();
  // motion subspace: one column per coordinate of this joint
  S_M.leftCols(j.nq).setZero();
  for (int i = 0; i < 3; ++i) {
    const int k = j.axes[i].coordinate - j.q_start;
    if (j.axes[i].coordinate >= 0) S_M.col(k).head<3>() += at[i] * th_q[i];
    const int kt = j.axes[3 + i].coordinate - j.q_start;
    if (j.axes[3 + i].coordinate >= 0) S_M.col(kt).tail<3>() += Rt * (j.axes[3 + i].axis * tr_q[i]);
  }
  // Ṡ q̇: d/dt of ω_M and v_M = Rᵀ ṗ in M components
  const Vec3 v = Rt * pd;
  const Vec3 dw = at1 * th_dd[0] + at2 * th_dd[1] + at3 * th_dd[2] - w.cross(at1) * th_d[0] -
                  (at3 * th_d[2]).cross(at2) * th_d[1];
  const Vec3 dv = Rt * pdd - w.cross(v);
  c_M << dw, dv;
}

bool is_ancestor(const Model& model, int ancestor, int b) {
  while (b > ancestor) b = model.bodies[b].parent;
  return b == ancestor;
}

void forward_kinematics(const Model& model, Workspace& ws, const Eigen::VectorXd& q) {
  for (int b = 1; b < model.nbodies(); ++b) {
    const Joint& j = model.joints[b];
    ws.X_FM[b] = transform_of<double>(j, q.data());
    ws.X_PB[b] = j.X_PF * ws.X_FM[b] * j.X_BM.inverse();
    ws.X_GB[b] = ws.X_GB[j.parent] * ws.X_PB[b];
  }
}

void forward_kinematics(const Model& model, Workspace& ws, const Eigen::VectorXd& q,
                        const Eigen::VectorXd& qd) {
  Eigen::Matrix<double, 6, 6> S_M;
  Vec6 c_M;
  for (int b = 1; b < model.nbodies(); ++b) {
    const Joint& j = model.joints[b];
    joint_motion(model, b, q, qd, ws.X_FM[b], S_M.leftCols(std::max(j.nq, 1)), c_M);
    ws.X_PB[b] = j.X_PF * ws.X_FM[b] * j.X_BM.inverse();
    ws.X_GB[b] = ws.X_GB[j.parent] * ws.X_PB[b];
    ws.Xup[b] = ws.X_PB[b].motion_matrix_to_B();
    Vec6 vJ = Vec6::Zero();
    for (int k = 0; k < j.nq; ++k) {
      const Vec6 s = j.X_BM.motion_to_A(S_M.col(k));
      ws.S.col(j.q_start + k) = s;
      ws.S_G.col(j.q_start + k) = ws.X_GB[b].motion_to_A(s);
      vJ += s * qd[j.q_start + k];
    }
    ws.cJ[b] = j.X_BM.motion_to_A(c_M);
    ws.v[b] = ws.Xup[b] * ws.v[j.parent] + vJ;
    ws.c[b] = ws.cJ[b] + cross_motion<double>(ws.v[b], vJ);
  }
}

void compute_ground_subspaces(const Model& model, Workspace& ws, const Eigen::VectorXd& q) {
  Eigen::Matrix<double, 6, 6> S_M;
  Vec6 c_M;
  Transform X;
  for (int b = 1; b < model.nbodies(); ++b) {
    const Joint& j = model.joints[b];
    if (j.nq == 0) continue;
    joint_motion(model, b, q, model.joints[b].nq ? ws.zeros : ws.zeros, X, S_M.leftCols(j.nq), c_M);
    for (int k = 0; k < j.nq; ++k) {
      const Vec6 s = j.X_BM.motion_to_A(S_M.col(k));
      ws.S.col(j.q_start + k) = s;
      ws.S_G.col(j.q_start + k) = ws.X_GB[b].motion_to_A(s);
    }
  }
}

void compute_markers(const Model& model, Workspace& ws) {
  for (std::size_t m = 0; m < model.markers.size(); ++m)
    ws.p_G_markers[m] = ws.X_GB[model.markers[m].body].apply(model.markers[m].location);
}

void point_jacobian(const Model& model, const Workspace& ws, int b, const Vec3& p_G,
                    Eigen::Ref<Eigen::MatrixXd> J) {
  J.setZero();
  for (int body = b; body > 0; body = model.bodies[body].parent) {
    const Joint& j = model.joints[body];
    for (int k = j.q_start; k < j.q_start + j.nq; ++k)
      J.col(k) = ws.S_G.col(k).tail<3>() + ws.S_G.col(k).head<3>().cross(p_G);
  }
}

void marker_jacobians(const Model& model, Workspace& ws) {
  for (std::size_t m = 0; m < model.markers.size(); ++m)
    point_jacobian(model, ws, model.markers[m].body, ws.p_G_markers[m],
                   ws.J_markers.middleRows(3 * static_cast<Eigen::Index>(m), 3));
}

void frame_jacobian(const Model& model, const Workspace& ws, int b, Eigen::Ref<Matrix6X> J) {
  J.setZero();
  for (int body = b; body > 0; body = model.bodies[body].parent) {
    const Joint& j = model.joints[body];
    for (int k = j.q_start; k < j.q_start + j.nq; ++k) J.col(k) = ws.S_G.col(k);
  }
}

}  // namespace cohort
