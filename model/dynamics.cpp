#include "model/dynamics.hpp"

#include <Eigen/LU>

namespace cohort {

namespace detail {
// model/kinematics.cpp: poses (X_FM, X_PB, X_GB, Xup) and motion subspaces (S, S_G) at q,
// without the velocity work that forward_kinematics with speeds does
void forward_kinematics_subspaces(const Model& model, Workspace& ws, const Eigen::VectorXd& q);
}  // namespace detail

namespace {

// ABA's and CRBA's loops get every small spatial-algebra call inlined (GCC and Clang; no effect
// on results; RNEA's short loops measured no faster with it)
#if defined(__GNUC__)
#define COHORT_FLATTEN [[gnu::flatten]]
#else
#define COHORT_FLATTEN
#endif

using SmallMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, 6, 6>;

// gravity as a fictitious upward acceleration of ground: a_0 = [0; -g]
Vec6 ground_acceleration(const Model& model) {
  Vec6 a0;
  a0 << Vec3::Zero(), -model.gravity;
  return a0;
}

/// The rigid-body inertia of body B (about B's origin, in B) about P's origin, in P, with
/// X_PB = (R, p) the pose of B in P. Parallel-axis theorem with h' = R h and
/// [a]x[b]x = b aᵀ - (a·b) 1:
///   h_P = h' + m p,   I_P = R I Rᵀ - (p h'ᵀ + h' pᵀ) + 2 (h'·p) 1 - m (p pᵀ - |p|² 1).
/// Equal to Xᵀ I X with X = X_PB.motion_matrix_to_B(), without the 6x6 products.
Inertia inertia_in_parent(const Transform& X_PB, const Inertia& I_B) {
  const Mat3& R = X_PB.R;
  const Vec3& p = X_PB.p;
  const double m = I_B.mass;
  const Vec3 h = R * I_B.h;
  Inertia I_P;
  I_P.mass = m;
  I_P.h = h + m * p;
  I_P.I_o.noalias() = R * I_B.I_o * R.transpose();
  I_P.I_o.noalias() -= p * h.transpose() + h * p.transpose() + m * p * p.transpose();
  I_P.I_o.diagonal().array() += 2 * h.dot(p) + m * p.squaredNorm();
  return I_P;
}

/// Xᵀ I X for a symmetric spatial inertia of body B that need not be a rigid body's (an
/// articulated inertia), X = X_PB.motion_matrix_to_B(): the inertia carried into P. With
/// I = [A B; Bᵀ C] and A', B', C' its blocks turned into P (R A Rᵀ, ...):
///   Xᵀ I X = [A' + [p]x B'ᵀ - T [p]x, T; Tᵀ, C'],   T = B' + [p]x C'.
Mat6 articulated_in_parent(const Transform& X_PB, const Mat6& I_B) {
  const Mat3& R = X_PB.R;
  const Mat3 px = skew<double>(X_PB.p);
  const Mat3 A = R * I_B.topLeftCorner<3, 3>() * R.transpose();
  const Mat3 B = R * I_B.topRightCorner<3, 3>() * R.transpose();
  const Mat3 C = R * I_B.bottomRightCorner<3, 3>() * R.transpose();
  const Mat3 T = B + px * C;
  Mat6 I_P;
  I_P.topLeftCorner<3, 3>() = A + px * B.transpose() - T * px;
  I_P.topRightCorner<3, 3>() = T;
  I_P.bottomLeftCorner<3, 3>() = T.transpose();
  I_P.bottomRightCorner<3, 3>() = C;
  return I_P;
}

template <int N>
void invert_fixed(const SmallMatrix& D, SmallMatrix& D_inv) {
  const Eigen::Matrix<double, N, N> D_N = D;
  D_inv = D_N.inverse();
}

/// D⁻¹ of a joint's n x n block (1 <= n <= 6) through Eigen's fixed-size inverses (closed forms
/// up to 4 x 4): no heap, no blocked LU.
void invert_small(const SmallMatrix& D, SmallMatrix& D_inv) {
  switch (D.rows()) {
    case 1: invert_fixed<1>(D, D_inv); break;
    case 2: invert_fixed<2>(D, D_inv); break;
    case 3: invert_fixed<3>(D, D_inv); break;
    case 4: invert_fixed<4>(D, D_inv); break;
    case 5: invert_fixed<5>(D, D_inv); break;
    default: invert_fixed<6>(D, D_inv); break;
  }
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
    ws.a[b] = ws.X_PB[b].motion_to_B(ws.a[j.parent]) + Sqdd + ws.c[b];
    const Inertia& I = model.bodies[b].inertia;
    ws.f[b] = I * ws.a[b] + cross_force<double>(ws.v[b], I * ws.v[b]);
    if (f_ext) ws.f[b] -= (*f_ext)[b];
  }
  // backward pass: project onto the joints, pass the rest to the parent
  for (int b = nb - 1; b > 0; --b) {
    const Joint& j = model.joints[b];
    for (int k = j.q_start; k < j.q_start + j.nq; ++k) ws.tau[k] = ws.S.col(k).dot(ws.f[b]);
    if (j.parent > 0) ws.f[j.parent] += ws.X_PB[b].force_to_A(ws.f[b]);
  }
  return ws.tau;
}

const Eigen::VectorXd& nonlinear_effects(const Model& model, Workspace& ws,
                                         const Eigen::VectorXd& q, const Eigen::VectorXd& qd) {
  return rnea(model, ws, q, qd, ws.zeros);
}

COHORT_FLATTEN
const Eigen::MatrixXd& crba(const Model& model, Workspace& ws, const Eigen::VectorXd& q) {
  detail::forward_kinematics_subspaces(model, ws, q);
  const int nb = model.nbodies();
  // composite inertias, leaves to root (rigid-body form all the way: 10 numbers each)
  for (int b = 1; b < nb; ++b) ws.Ic_composite[b] = model.bodies[b].inertia;
  for (int b = nb - 1; b > 0; --b) {
    const int p = model.joints[b].parent;
    if (p == 0) continue;
    const Inertia I = inertia_in_parent(ws.X_PB[b], ws.Ic_composite[b]);
    Inertia& I_p = ws.Ic_composite[p];
    I_p.mass += I.mass;
    I_p.h += I.h;
    I_p.I_o += I.I_o;
  }
  ws.M.setZero();
  Mat6 F;  // column k: the composite's force for unit q̇ of the joint's coordinate k
  for (int b = 1; b < nb; ++b) {
    const Joint& j = model.joints[b];
    const int n = j.nq;
    if (n == 0) continue;
    for (int k = 0; k < n; ++k) F.col(k) = ws.Ic_composite[b] * ws.S.col(j.q_start + k);
    // the joint's own block, upper triangle mirrored
    for (int k = 0; k < n; ++k)
      for (int l = k; l < n; ++l)
        ws.M(j.q_start + k, j.q_start + l) = ws.M(j.q_start + l, j.q_start + k) =
            ws.S.col(j.q_start + k).dot(F.col(l));
    // walk to the root, carrying F into each ancestor's frame
    int body = b;
    while (model.joints[body].parent > 0) {
      for (int k = 0; k < n; ++k) F.col(k) = ws.X_PB[body].force_to_A(F.col(k));
      body = model.joints[body].parent;
      const Joint& ja = model.joints[body];
      for (int i = 0; i < ja.nq; ++i)
        for (int k = 0; k < n; ++k)
          ws.M(ja.q_start + i, j.q_start + k) = ws.M(j.q_start + k, ja.q_start + i) =
              ws.S.col(ja.q_start + i).dot(F.col(k));
    }
  }
  return ws.M;
}

COHORT_FLATTEN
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
  SmallMatrix D;
  for (int b = nb - 1; b > 0; --b) {
    const Joint& j = model.joints[b];
    const int n = j.nq;
    // Ia, pa: what body b's subtree passes through its joint to the parent
    Mat6 Ia = ws.Ic[b];
    Vec6 pa = ws.pA[b];
    if (n > 0) {
      auto& U = ws.U[b];
      auto& D_inv = ws.Dinv[b];
      auto& u = ws.uu[b];
      U.resize(6, n);
      u.resize(n);
      D.resize(n, n);
      // U = I^A S, D = Sᵀ U, u = τ - Sᵀ p^A
      for (int k = 0; k < n; ++k) U.col(k).noalias() = ws.Ic[b] * ws.S.col(j.q_start + k);
      for (int k = 0; k < n; ++k) {
        u[k] = tau[j.q_start + k] - ws.S.col(j.q_start + k).dot(ws.pA[b]);
        for (int l = 0; l < n; ++l) D(k, l) = ws.S.col(j.q_start + k).dot(U.col(l));
      }
      invert_small(D, D_inv);
      // Ia = I^A - U D⁻¹ Uᵀ, pa = p^A + Ia c + U D⁻¹ u (a sum over the columns of U D⁻¹)
      Vec6 UDu = Vec6::Zero();
      for (int k = 0; k < n; ++k) {
        Vec6 UD_k = U.col(0) * D_inv(0, k);
        for (int l = 1; l < n; ++l) UD_k += U.col(l) * D_inv(l, k);
        Ia.noalias() -= UD_k * U.col(k).transpose();
        UDu += UD_k * u[k];
      }
      pa += Ia * ws.c[b] + UDu;
    } else {
      pa += Ia * ws.c[b];
    }
    if (j.parent > 0) {
      ws.Ic[j.parent] += articulated_in_parent(ws.X_PB[b], Ia);
      ws.pA[j.parent] += ws.X_PB[b].force_to_A(pa);
    }
  }
  // forward pass
  ws.a[0] = ground_acceleration(model);
  for (int b = 1; b < nb; ++b) {
    const Joint& j = model.joints[b];
    const Vec6 a_prime = ws.X_PB[b].motion_to_B(ws.a[j.parent]) + ws.c[b];
    ws.a[b] = a_prime;
    if (j.nq == 0) continue;
    // q̈ = D⁻¹ (u - Uᵀ a'), a = a' + S q̈
    const auto& U = ws.U[b];
    const auto& D_inv = ws.Dinv[b];
    double r[6];
    for (int k = 0; k < j.nq; ++k) r[k] = ws.uu[b][k] - U.col(k).dot(a_prime);
    for (int k = 0; k < j.nq; ++k) {
      double qdd_k = 0;
      for (int l = 0; l < j.nq; ++l) qdd_k += D_inv(k, l) * r[l];
      ws.qdd[j.q_start + k] = qdd_k;
      ws.a[b] += ws.S.col(j.q_start + k) * qdd_k;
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
