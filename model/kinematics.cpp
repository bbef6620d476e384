#include "model/kinematics.hpp"

#include <cassert>
#include <cmath>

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
  Ic_composite.assign(nb, Inertia());
  Ic.assign(nb, Mat6::Zero());
  pA.assign(nb, Vec6::Zero());
  U.resize(nb);
  Dinv.resize(nb);
  uu.resize(nb);
  zeros = Eigen::VectorXd::Zero(nq);
  joint_cache.assign(nb, JointCache());
  for (int b = 1; b < nb; ++b) {
    const Joint& j = model.joints[b];
    JointCache& jc = joint_cache[b];
    jc.M_is_B = j.X_BM.R == Mat3::Identity() && j.X_BM.p == Vec3::Zero();
    jc.F_unrotated = j.X_PF.R == Mat3::Identity();
    if (j.kind != JointKind::FunctionBased) continue;
    for (int i = 0; i < 6; ++i) {
      const TransformAxis& ax = j.axes[i];
      AxisEval& e = jc.axes[i];
      const FunctionValue f0 = ax.function->eval(0.0);
      if (ax.coordinate < 0) {
        e = {AxisEval::Kind::constant, 0.0, f0.f};
      } else if (ax.function->type() == "LinearFunction") {
        e = {AxisEval::Kind::linear, f0.df, f0.f};
      }
    }
  }
}

namespace {
using detail::transform_of;

// the hot loops get every small spatial-algebra call inlined (GCC and Clang; no effect on
// results), the cold ones stay out of them
#if defined(__GNUC__)
#define COHORT_FLATTEN [[gnu::flatten]]
#define COHORT_NOINLINE [[gnu::noinline]]
#else
#define COHORT_FLATTEN
#define COHORT_NOINLINE
#endif

inline Vec3 vee_skew(const Mat3& A) {
  // vector of the skew-symmetric part of A
  return 0.5 * Vec3(A(2, 1) - A(1, 2), A(0, 2) - A(2, 0), A(1, 0) - A(0, 1));
}

/// M <- Rot(u, angle) M for a unit axis u. About a coordinate axis (nearly every axis of an
/// .osim file) only two rows change; any other axis takes the full product.
inline void rotate_left(const Vec3& u, double angle, Mat3& M) {
  const double c = std::cos(angle), s = std::sin(angle);
  // rows i and k turn in their plane, i towards k
  const auto turn = [&](int i, int k) {
    const Eigen::RowVector3d ri = M.row(i), rk = M.row(k);
    M.row(i) = c * ri - s * rk;
    M.row(k) = s * ri + c * rk;
  };
  if (u.x() == 1 && u.y() == 0 && u.z() == 0) {
    turn(1, 2);
  } else if (u.x() == 0 && u.y() == 1 && u.z() == 0) {
    turn(2, 0);
  } else if (u.x() == 0 && u.y() == 0 && u.z() == 1) {
    turn(0, 1);
  } else {
    M = (rotation<double>(u, angle) * M).eval();
  }
}

using AxisEval = Workspace::AxisEval;

/// f, f', f'' of a transform axis at q: from the workspace's cache when there is one (no
/// virtual call for constants and straight lines), else through its Function.
inline FunctionValue eval_axis(const TransformAxis& ax, const AxisEval* cached, const double* q) {
  if (cached) {
    if (cached->kind == AxisEval::Kind::constant) return {cached->intercept, 0, 0};
    if (cached->kind == AxisEval::Kind::linear)
      return {cached->slope * q[ax.coordinate] + cached->intercept, cached->slope, 0};
  }
  return ax.function->eval(ax.coordinate >= 0 ? q[ax.coordinate] : 0.0);
}

/// How much of a joint's motion a caller needs.
enum class Need {
  pose,      ///< X_FM only
  subspace,  ///< X_FM and the motion subspace S_M
  motion     ///< X_FM, S_M and the velocity-product term c_M = Ṡ q̇
};

/// A function-based joint (CustomJoint and its special cases): R = R1 R2 R3 (body-fixed) with
/// angles θi = fi(q), p = Σ ti(q) t̂i along axes fixed in F. The same transform as
/// detail::transform_of, with the work of zero angles (axes without a function of q) left out
/// and the partial products R3, R2 R3 kept for the subspace. S_M: the first nq columns are
/// written (kNeed != pose); c_M with kNeed == motion. `cache`: the workspace's axis cache of
/// this joint, or null.
template <Need kNeed>
void function_based_motion(const Joint& j, const AxisEval* cache, const double* q, const double* qd,
                           Transform& X_FM, Mat6& S_M, Vec6& c_M) {
  // rotation angles θi, their slopes dθi/dq, rates and (q̈ = 0) second rates
  double th[3], th_q[3] = {0, 0, 0}, th_d[3] = {0, 0, 0}, th_dd[3] = {0, 0, 0};
  for (int i = 0; i < 3; ++i) {
    const TransformAxis& ax = j.axes[i];
    const FunctionValue fv = eval_axis(ax, cache ? cache + i : nullptr, q);
    th[i] = fv.f;
    if constexpr (kNeed != Need::pose) {
      th_q[i] = fv.df;
      if constexpr (kNeed == Need::motion) {
        const double xd = ax.coordinate >= 0 ? qd[ax.coordinate] : 0.0;
        th_d[i] = fv.df * xd;
        th_dd[i] = fv.ddf * xd * xd;
      }
    }
  }
  // R built from the right: R3, then R2 R3, then R1 R2 R3
  Mat3 R = Mat3::Identity();
  if (th[2] != 0) rotate_left(j.axes[2].axis, th[2], R);
  const Mat3 R3 = R;
  if (th[1] != 0) rotate_left(j.axes[1].axis, th[1], R);
  const Mat3 R23 = R;
  if (th[0] != 0) rotate_left(j.axes[0].axis, th[0], R);
  X_FM.R = R;
  // translations along axes fixed in F
  Vec3 p = Vec3::Zero(), pd = Vec3::Zero(), pdd = Vec3::Zero();
  double tr_q[3] = {0, 0, 0};
  for (int i = 0; i < 3; ++i) {
    const TransformAxis& ax = j.axes[3 + i];
    const FunctionValue fv = eval_axis(ax, cache ? cache + 3 + i : nullptr, q);
    p += ax.axis * fv.f;
    if constexpr (kNeed != Need::pose) {
      tr_q[i] = fv.df;
      if constexpr (kNeed == Need::motion) {
        const double xd = ax.coordinate >= 0 ? qd[ax.coordinate] : 0.0;
        pd += ax.axis * (fv.df * xd);
        pdd += ax.axis * (fv.ddf * xd * xd);
      }
    }
  }
  X_FM.p = p;
  if constexpr (kNeed != Need::pose) {
    // the rotation axes seen in M: ã3 = a3, ã2 = R3ᵀ a2, ã1 = (R2 R3)ᵀ a1
    const Vec3 at[3] = {R23.transpose() * j.axes[0].axis, R3.transpose() * j.axes[1].axis,
                        j.axes[2].axis};
    // motion subspace: one column per coordinate of this joint
    S_M.leftCols(j.nq).setZero();
    for (int i = 0; i < 3; ++i) {
      const int k = j.axes[i].coordinate - j.q_start;
      if (j.axes[i].coordinate >= 0) S_M.col(k).head<3>() += at[i] * th_q[i];
      const int kt = j.axes[3 + i].coordinate - j.q_start;
      if (j.axes[3 + i].coordinate >= 0)
        S_M.col(kt).tail<3>() += R.transpose() * (j.axes[3 + i].axis * tr_q[i]);
    }
    if constexpr (kNeed == Need::motion) {
      // Ṡ q̇: d/dt of ω_M and v_M = Rᵀ ṗ in M components
      const Vec3 w = at[0] * th_d[0] + at[1] * th_d[1] + at[2] * th_d[2];
      const Vec3 v = R.transpose() * pd;
      const Vec3 dw = at[0] * th_dd[0] + at[1] * th_dd[1] + at[2] * th_dd[2] -
                      w.cross(at[0]) * th_d[0] - (at[2] * th_d[2]).cross(at[1]) * th_d[1];
      const Vec3 dv = R.transpose() * pdd - w.cross(v);
      c_M << dw, dv;
    }
  }
}

/// joint_motion_by_differentiation, kept out of line: the hot loops that reach it (a rare joint
/// kind) are flattened and must not carry its hyper-dual temporaries.
COHORT_NOINLINE void differentiated_motion(const Model& model, int b, const Eigen::VectorXd& q,
                                           const Eigen::VectorXd& qd, Transform& X_FM, Mat6& S_M,
                                           Vec6& c_M) {
  const int n = std::max(model.joints[b].nq, 1);
  joint_motion_by_differentiation(model, b, q, qd, X_FM, S_M.leftCols(n), c_M);
}

/// X_FM (and per kNeed S_M, c_M) of body b's joint, any kind.
template <Need kNeed>
void joint_motion_of(const Model& model, const Workspace& ws, int b, const Eigen::VectorXd& q,
                     const Eigen::VectorXd& qd, Transform& X_FM, Mat6& S_M, Vec6& c_M) {
  const Joint& j = model.joints[b];
  switch (j.kind) {
    case JointKind::Ground:
      X_FM = Transform();
      c_M.setZero();
      return;
    case JointKind::FunctionBased:
      function_based_motion<kNeed>(j, ws.joint_cache[b].axes.data(), q.data(), qd.data(), X_FM,
                                   S_M, c_M);
      return;
    default:
      if constexpr (kNeed == Need::pose) {
        X_FM = transform_of<double>(j, q.data());
      } else {
        differentiated_motion(model, b, q, qd, X_FM, S_M, c_M);
      }
      return;
  }
}

/// Xup = X_PB.motion_matrix_to_B(), written in place (the returned 6x6 would be copied).
inline void set_motion_matrix_to_B(const Transform& X_PB, Mat6& Xup) {
  const Mat3 Rt = X_PB.R.transpose();
  Xup.topLeftCorner<3, 3>() = Rt;
  Xup.topRightCorner<3, 3>().setZero();
  Xup.bottomLeftCorner<3, 3>().noalias() = -Rt * skew<double>(X_PB.p);
  Xup.bottomRightCorner<3, 3>() = Rt;
}

/// Pose of body b from its joint transform: X_PB = X_PF X_FM X_MB, X_GB = X_GP X_PB (the
/// products with an identity frame, the usual case, left out).
inline void place_body(const Joint& j, Workspace& ws, int b) {
  const Workspace::JointCache& jc = ws.joint_cache[b];
  Transform& X_PB = ws.X_PB[b];
  if (jc.F_unrotated) {
    X_PB.R = ws.X_FM[b].R;
    X_PB.p = ws.X_FM[b].p + j.X_PF.p;
  } else {
    X_PB = j.X_PF * ws.X_FM[b];
  }
  // X_MB comes from Model::finalize: a joint edited since (X_BM) must be finalized again
  assert((j.X_BM * j.X_MB).p.norm() <= 1e-9 * (1 + j.X_BM.p.norm()));
  if (!jc.M_is_B) X_PB = X_PB * j.X_MB;
  ws.X_GB[b] = ws.X_GB[j.parent] * X_PB;
}

/// A motion of M (in M, about M's origin) in body b's frame.
inline Vec6 motion_M_to_B(const Joint& j, const Workspace& ws, int b, const Vec6& m_M) {
  return ws.joint_cache[b].M_is_B ? m_M : j.X_BM.motion_to_A(m_M);
}

/// Body b's subspace columns from S_M: in its body frame (ws.S) and in ground (ws.S_G).
inline void place_subspace(const Joint& j, Workspace& ws, int b, const Mat6& S_M) {
  for (int k = 0; k < j.nq; ++k) {
    const Vec6 s = motion_M_to_B(j, ws, b, S_M.col(k));
    ws.S.col(j.q_start + k) = s;
    ws.S_G.col(j.q_start + k) = ws.X_GB[b].motion_to_A(s);
  }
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
  // one buffer per thread, grown once: no heap allocation per call
  thread_local std::vector<HyperDual> qh;
  qh.resize(n);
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
  Mat6 S;
  function_based_motion<Need::motion>(j, nullptr, q.data(), qd.data(), X_FM, S, c_M);
  S_M.leftCols(j.nq) = S.leftCols(j.nq);
}

bool is_ancestor(const Model& model, int ancestor, int b) {
  while (b > ancestor) b = model.bodies[b].parent;
  return b == ancestor;
}

COHORT_FLATTEN
void forward_kinematics(const Model& model, Workspace& ws, const Eigen::VectorXd& q) {
  Mat6 S_M;  // unused for poses
  Vec6 c_M;
  for (int b = 1; b < model.nbodies(); ++b) {
    joint_motion_of<Need::pose>(model, ws, b, q, q, ws.X_FM[b], S_M, c_M);
    place_body(model.joints[b], ws, b);
  }
}

COHORT_FLATTEN
void forward_kinematics(const Model& model, Workspace& ws, const Eigen::VectorXd& q,
                        const Eigen::VectorXd& qd) {
  Mat6 S_M;
  Vec6 c_M;
  for (int b = 1; b < model.nbodies(); ++b) {
    const Joint& j = model.joints[b];
    joint_motion_of<Need::motion>(model, ws, b, q, qd, ws.X_FM[b], S_M, c_M);
    place_body(j, ws, b);
    place_subspace(j, ws, b, S_M);
    set_motion_matrix_to_B(ws.X_PB[b], ws.Xup[b]);
    Vec6 vJ = Vec6::Zero();
    for (int k = 0; k < j.nq; ++k) vJ += ws.S.col(j.q_start + k) * qd[j.q_start + k];
    ws.cJ[b] = motion_M_to_B(j, ws, b, c_M);
    ws.v[b] = ws.X_PB[b].motion_to_B(ws.v[j.parent]) + vJ;
    ws.c[b] = ws.cJ[b] + cross_motion<double>(ws.v[b], vJ);
  }
}

namespace detail {
// poses and subspaces without the velocity work (CRBA); declared in model/dynamics.cpp
COHORT_FLATTEN
void forward_kinematics_subspaces(const Model& model, Workspace& ws, const Eigen::VectorXd& q) {
  Mat6 S_M;
  Vec6 c_M;
  for (int b = 1; b < model.nbodies(); ++b) {
    const Joint& j = model.joints[b];
    joint_motion_of<Need::subspace>(model, ws, b, q, ws.zeros, ws.X_FM[b], S_M, c_M);
    place_body(j, ws, b);
    place_subspace(j, ws, b, S_M);
    set_motion_matrix_to_B(ws.X_PB[b], ws.Xup[b]);
  }
}
}  // namespace detail

COHORT_FLATTEN
void compute_ground_subspaces(const Model& model, Workspace& ws, const Eigen::VectorXd& q) {
  Mat6 S_M;
  Vec6 c_M;
  Transform X;
  for (int b = 1; b < model.nbodies(); ++b) {
    const Joint& j = model.joints[b];
    if (j.nq == 0) continue;
    joint_motion_of<Need::subspace>(model, ws, b, q, ws.zeros, X, S_M, c_M);
    place_subspace(j, ws, b, S_M);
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
  // point_jacobian of every marker, with one zeroing of the whole matrix
  ws.J_markers.setZero();
  for (std::size_t m = 0; m < model.markers.size(); ++m) {
    const Vec3& p_G = ws.p_G_markers[m];
    const Eigen::Index row = 3 * static_cast<Eigen::Index>(m);
    for (int body = model.markers[m].body; body > 0; body = model.bodies[body].parent) {
      const Joint& j = model.joints[body];
      for (int k = j.q_start; k < j.q_start + j.nq; ++k)
        ws.J_markers.block<3, 1>(row, k) =
            ws.S_G.col(k).tail<3>() + ws.S_G.col(k).head<3>().cross(p_G);
    }
  }
}

void frame_jacobian(const Model& model, const Workspace& ws, int b, Eigen::Ref<Matrix6X> J) {
  J.setZero();
  for (int body = b; body > 0; body = model.bodies[body].parent) {
    const Joint& j = model.joints[body];
    for (int k = j.q_start; k < j.q_start + j.nq; ++k) J.col(k) = ws.S_G.col(k);
  }
}

}  // namespace cohort
