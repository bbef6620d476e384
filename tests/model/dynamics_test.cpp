// Identities between the rigid-body algorithms on every reference model at random states
// (Pinocchio's way of testing): RNEA = CRBA q̈ + nonlinear effects, ABA(RNEA(q̈)) = q̈, joint
// motion subspaces and velocity-product terms against exact differentiation, Jacobians against
// central finite differences, and conservation of energy in a free swing.
#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <filesystem>
#include <random>

#include "model/dynamics.hpp"
#include "model/osim_reader.hpp"
#include "tests/test_support.hpp"

namespace cohort {
namespace {

namespace fs = std::filesystem;

std::vector<Model> reference_models() {
  std::vector<Model> out;
  std::vector<fs::path> paths;
  for (const auto& e : fs::recursive_directory_iterator(test::reference_dir()))
    if (e.path().extension() == ".osim" && e.path().string().find("arm26_core_tests/id") == std::string::npos)
      paths.push_back(e.path());
  std::sort(paths.begin(), paths.end());
  for (const auto& p : paths) out.push_back(read_osim(p.string()));
  return out;
}

const std::vector<Model>& models() {
  static const std::vector<Model> m = reference_models();
  return m;
}

// a random state: coordinates inside their range (at most ±1 rad / ±0.2 m around the default)
struct State {
  Eigen::VectorXd q, qd, qdd;
};
State random_state(const Model& m, std::mt19937& rng) {
  std::uniform_real_distribution<double> u(-1, 1);
  State s{m.default_q(), Eigen::VectorXd(m.nq()), Eigen::VectorXd(m.nq())};
  for (int i = 0; i < m.nq(); ++i) {
    const auto& c = m.coordinates[i];
    const double span = c.motion == MotionType::Translational ? 0.2 : 1.0;
    double lo = std::max(c.range_min, c.default_value - span), hi = std::min(c.range_max, c.default_value + span);
    if (lo > hi) std::swap(lo, hi);
    s.q[i] = lo + (hi - lo) * 0.5 * (u(rng) + 1);
    s.qd[i] = 2 * u(rng);
    s.qdd[i] = 5 * u(rng);
  }
  return s;
}

std::vector<Vec6> random_forces(const Model& m, std::mt19937& rng) {
  std::uniform_real_distribution<double> u(-1, 1);
  std::vector<Vec6> f(m.nbodies(), Vec6::Zero());
  for (int b = 1; b < m.nbodies(); ++b)
    for (int k = 0; k < 6; ++k) f[b][k] = 20 * u(rng);
  return f;
}

TEST(Dynamics, RneaEqualsCrbaTimesQddPlusNonlinearEffects) {
  REQUIRE_REFERENCE();
  std::mt19937 rng(1);
  for (const Model& m : models()) {
    SCOPED_TRACE(m.file);
    Workspace ws(m);
    for (int trial = 0; trial < 5; ++trial) {
      const State s = random_state(m, rng);
      const Eigen::VectorXd tau = rnea(m, ws, s.q, s.qd, s.qdd);
      const Eigen::MatrixXd M = crba(m, ws, s.q);
      const Eigen::VectorXd nle = nonlinear_effects(m, ws, s.q, s.qd);
      const double scale = std::max(1.0, tau.cwiseAbs().maxCoeff());
      EXPECT_LT((tau - (M * s.qdd + nle)).cwiseAbs().maxCoeff(), 1e-9 * scale);
      EXPECT_LT((M - M.transpose()).cwiseAbs().maxCoeff(), 1e-12 * std::max(1.0, M.cwiseAbs().maxCoeff()));
    }
  }
}

TEST(Dynamics, AbaInvertsRnea) {
  REQUIRE_REFERENCE();
  std::mt19937 rng(2);
  int checked = 0;
  for (const Model& m : models()) {
    SCOPED_TRACE(m.file);
    Workspace ws(m);
    const State s0 = random_state(m, rng);
    Eigen::LLT<Eigen::MatrixXd> llt(crba(m, ws, s0.q));
    if (llt.info() != Eigen::Success) {
      // massless leaf bodies (e.g. the shoulder's scapula helper frames) make M singular; then
      // forward dynamics is undefined and ABA is not tested on that model
      const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(ws.M);
      EXPECT_LT(es.eigenvalues().minCoeff(), 1e-9) << "M is definite but LLT failed";
      continue;
    }
    for (int trial = 0; trial < 5; ++trial) {
      const State s = random_state(m, rng);
      const auto fext = random_forces(m, rng);
      const Eigen::VectorXd tau = rnea(m, ws, s.q, s.qd, s.qdd, &fext);
      const Eigen::VectorXd qdd = aba(m, ws, s.q, s.qd, tau, &fext);
      EXPECT_LT((qdd - s.qdd).cwiseAbs().maxCoeff(), 1e-8 * std::max(1.0, s.qdd.cwiseAbs().maxCoeff()));
    }
    ++checked;
  }
  EXPECT_GE(checked, 12);
}

TEST(Kinematics, HandWrittenJointMotionMatchesExactDifferentiation) {
  REQUIRE_REFERENCE();
  std::mt19937 rng(3);
  for (const Model& m : models()) {
    SCOPED_TRACE(m.file);
    for (int trial = 0; trial < 3; ++trial) {
      const State s = random_state(m, rng);
      for (int b = 1; b < m.nbodies(); ++b) {
        const int n = std::max(1, m.joints[b].nq);
        Matrix6X S1(6, n), S2(6, n);
        Vec6 c1, c2;
        Transform X1, X2;
        joint_motion(m, b, s.q, s.qd, X1, S1, c1);
        joint_motion_by_differentiation(m, b, s.q, s.qd, X2, S2, c2);
        EXPECT_LT((X1.R - X2.R).cwiseAbs().maxCoeff(), 1e-14);
        EXPECT_LT((X1.p - X2.p).cwiseAbs().maxCoeff(), 1e-14);
        EXPECT_LT((S1.leftCols(m.joints[b].nq) - S2.leftCols(m.joints[b].nq)).cwiseAbs().maxCoeff(), 1e-12)
            << m.joints[b].name;
        EXPECT_LT((c1 - c2).cwiseAbs().maxCoeff(), 1e-11) << m.joints[b].name;
      }
    }
  }
}

TEST(Kinematics, JointMotionMatchesFiniteDifferencesOfTheTransform) {
  // independent of the hyper-dual path: central differences of X_FM along each coordinate
  REQUIRE_REFERENCE();
  std::mt19937 rng(4);
  for (const Model& m : models()) {
    SCOPED_TRACE(m.file);
    const State s = random_state(m, rng);
    for (int b = 1; b < m.nbodies(); ++b) {
      const Joint& j = m.joints[b];
      if (j.nq == 0) continue;
      Matrix6X S(6, j.nq);
      Vec6 c;
      Transform X;
      joint_motion(m, b, s.q, s.qd, X, S, c);
      const double h = 1e-6;
      for (int k = 0; k < j.nq; ++k) {
        Eigen::VectorXd qp = s.q, qm = s.q;
        qp[j.q_start + k] += h;
        qm[j.q_start + k] -= h;
        const Transform Xp = joint_transform(m, b, qp), Xm = joint_transform(m, b, qm);
        const Mat3 W = X.R.transpose() * (Xp.R - Xm.R) / (2 * h);
        const Vec3 w(W(2, 1), W(0, 2), W(1, 0));
        const Vec3 v = X.R.transpose() * (Xp.p - Xm.p) / (2 * h);
        EXPECT_LT((S.col(k).head<3>() - w).norm(), 1e-6) << j.name;
        EXPECT_LT((S.col(k).tail<3>() - v).norm(), 1e-6) << j.name;
      }
    }
  }
}

TEST(Kinematics, MarkerAndFrameJacobiansMatchCentralDifferences) {
  REQUIRE_REFERENCE();
  std::mt19937 rng(5);
  for (const Model& m : models()) {
    SCOPED_TRACE(m.file);
    Workspace ws(m);
    const State s = random_state(m, rng);
    forward_kinematics(m, ws, s.q, s.qd);
    compute_markers(m, ws);
    marker_jacobians(m, ws);
    const Eigen::MatrixXd J = ws.J_markers;
    const std::vector<Vec3> p0 = ws.p_G_markers;
    std::vector<Transform> X0 = ws.X_GB;
    std::vector<Matrix6X> Jf(m.nbodies(), Matrix6X(6, m.nq()));
    for (int b = 1; b < m.nbodies(); ++b) frame_jacobian(m, ws, b, Jf[b]);
    const double h = 1e-6;
    for (int k = 0; k < m.nq(); ++k) {
      Eigen::VectorXd qp = s.q, qm = s.q;
      qp[k] += h;
      qm[k] -= h;
      Workspace wp(m), wm(m);
      forward_kinematics(m, wp, qp);
      forward_kinematics(m, wm, qm);
      compute_markers(m, wp);
      compute_markers(m, wm);
      for (std::size_t i = 0; i < m.markers.size(); ++i) {
        const Vec3 fd = (wp.p_G_markers[i] - wm.p_G_markers[i]) / (2 * h);
        EXPECT_LT((J.block<3, 1>(3 * i, k) - fd).norm(), 1e-6) << m.markers[i].name << " q" << k;
      }
      for (int b = 1; b < m.nbodies(); ++b) {
        const Mat3 W = (wp.X_GB[b].R - wm.X_GB[b].R) / (2 * h) * X0[b].R.transpose();
        const Vec3 w(W(2, 1), W(0, 2), W(1, 0));
        const Vec3 dp = (wp.X_GB[b].p - wm.X_GB[b].p) / (2 * h);
        const Vec3 w_J = Jf[b].col(k).head<3>();
        const Vec3 v_J = Jf[b].col(k).tail<3>() + w_J.cross(X0[b].p);  // body origin velocity
        EXPECT_LT((w_J - w).norm(), 1e-6) << m.bodies[b].name;
        EXPECT_LT((v_J - dp).norm(), 1e-6) << m.bodies[b].name;
      }
    }
  }
}

TEST(Dynamics, ExternalForceActsThroughTheTransposedJacobian) {
  // RNEA with a point force F at a marker equals RNEA without it minus Jᵀ F
  REQUIRE_REFERENCE();
  std::mt19937 rng(6);
  const Model m = read_osim((test::reference_dir() / "gait10dof18musc_walk/subject01.osim").string());
  Workspace ws(m);
  const State s = random_state(m, rng);
  forward_kinematics(m, ws, s.q, s.qd);
  compute_markers(m, ws);
  marker_jacobians(m, ws);
  const int mk = 5;
  const Vec3 F(30, -200, 15);
  std::vector<Vec6> fext(m.nbodies(), Vec6::Zero());
  fext[m.markers[mk].body] = spatial_force_on_body(ws, m.markers[mk].body, F, ws.p_G_markers[mk]);
  const Eigen::MatrixXd Jm = ws.J_markers.middleRows(3 * mk, 3);
  const Eigen::VectorXd tau0 = rnea(m, ws, s.q, s.qd, s.qdd);
  const Eigen::VectorXd tau1 = rnea(m, ws, s.q, s.qd, s.qdd, &fext);
  EXPECT_LT((tau1 - (tau0 - Jm.transpose() * F)).cwiseAbs().maxCoeff(), 1e-9);
}

TEST(Dynamics, FreeSwingOfGait10dofKeepsItsEnergy) {
  // gait10dof18musc under gravity alone (no muscles, no contact, no damping), RK4 over 1 s:
  // kinetic + potential energy is conserved
  REQUIRE_REFERENCE();
  const Model m = read_osim((test::reference_dir() / "gait10dof18musc_walk/subject01.osim").string());
  Workspace ws(m);
  Eigen::VectorXd q = m.default_q(), qd = Eigen::VectorXd::Zero(m.nq());
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1, 1);
  for (int i = 0; i < m.nq(); ++i) {
    q[i] += 0.2 * u(rng);
    qd[i] = u(rng);
  }
  const Eigen::VectorXd zero = Eigen::VectorXd::Zero(m.nq());
  auto energy = [&](const Eigen::VectorXd& q_, const Eigen::VectorXd& qd_) {
    forward_kinematics(m, ws, q_, qd_);
    return kinetic_energy(m, ws) + potential_energy(m, ws);
  };
  auto accel = [&](const Eigen::VectorXd& q_, const Eigen::VectorXd& qd_) -> Eigen::VectorXd {
    return aba(m, ws, q_, qd_, zero);
  };
  const double E0 = energy(q, qd);
  double max_dev = 0, max_ke = 0;
  const double dt = 2e-4;
  for (int step = 0; step < 5000; ++step) {
    const Eigen::VectorXd k1q = qd, k1v = accel(q, qd);
    const Eigen::VectorXd k2q = qd + 0.5 * dt * k1v, k2v = accel(q + 0.5 * dt * k1q, k2q);
    const Eigen::VectorXd k3q = qd + 0.5 * dt * k2v, k3v = accel(q + 0.5 * dt * k2q, k3q);
    const Eigen::VectorXd k4q = qd + dt * k3v, k4v = accel(q + dt * k3q, k4q);
    q += dt / 6 * (k1q + 2 * k2q + 2 * k3q + k4q);
    qd += dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v);
    const double E = energy(q, qd);
    max_dev = std::max(max_dev, std::abs(E - E0));
    max_ke = std::max(max_ke, kinetic_energy(m, ws));
  }
  // relative to the energy that was exchanged (the largest kinetic energy reached)
  EXPECT_LT(max_dev / max_ke, 1e-6) << "max |E - E0| " << max_dev << " J, max KE " << max_ke << " J";
  EXPECT_GT(max_ke, 100.0);  // it really fell and swung
}

}  // namespace
}  // namespace cohort
