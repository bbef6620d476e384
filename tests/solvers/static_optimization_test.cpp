// Static optimization solvers: the dense QP (p = 2) against Ipopt on random problems with
// bounds (issue 4: agree to 1e-6), Ipopt for p = 3 against the KKT conditions, and infeasible
// frames reported as a status with the violated row.
#include <gtest/gtest.h>

#include <iostream>
#include <random>

#include "model/geometry_path.hpp"
#include "model/kinematics.hpp"
#include "model/osim_reader.hpp"
#include "solvers/static_optimization.hpp"
#include "tests/test_support.hpp"

namespace cohort {
namespace {

StaticOptimizationProblem random_problem(std::mt19937& rng, int m, int n, int unbounded) {
  std::uniform_real_distribution<double> u(-1, 1), a(0.05, 0.9);
  StaticOptimizationProblem P;
  P.A.resize(m, n);
  for (int i = 0; i < m; ++i)
    for (int j = 0; j < n; ++j) P.A(i, j) = 100 * u(rng);
  P.lower = Eigen::VectorXd::Constant(n, 0.01);
  P.upper = Eigen::VectorXd::Ones(n);
  for (int j = n - unbounded; j < n; ++j) {
    P.lower[j] = -std::numeric_limits<double>::infinity();
    P.upper[j] = std::numeric_limits<double>::infinity();
  }
  Eigen::VectorXd x(n);
  for (int j = 0; j < n; ++j) x[j] = j < n - unbounded ? a(rng) : 0.1 * u(rng);
  P.b = P.A * x;
  return P;
}

TEST(StaticOptimization, DenseQpAgreesWithIpopt) {
  std::mt19937 rng(7);
  StaticOptimizationOptions io;
  io.method = StaticOptimizationOptions::Method::Ipopt;
  StaticOptimizationSolver ipopt(io);
  double worst = 0;
  int settled = 0;
  StaticOptimizationSolver automatic;  // Auto: the QP, Ipopt when it does not settle
  for (int k = 0; k < 50; ++k) {
    const int m = 2 + k % 8, n = m + 4 + k % 20;
    const StaticOptimizationProblem P = random_problem(rng, m, n, k % 3);
    const auto q = solve_static_optimization_qp(P, 1e-6, 60);
    const auto i = ipopt.solve(P);
    const auto a = automatic.solve(P);
    ASSERT_TRUE(i.ok()) << i.message;
    ASSERT_TRUE(a.ok()) << a.message;
    worst = std::max(worst, (a.x - i.x).lpNorm<Eigen::Infinity>());
    if (q.ok() && q.iterations < 60) {
      ++settled;
      worst = std::max(worst, (q.x - i.x).lpNorm<Eigen::Infinity>());
    }
  }
  std::cout << "dense QP settled on " << settled << " of 50 random problems\n";
  EXPECT_GE(settled, 25);
  // issue 4: the QP path agrees with Ipopt to 1e-6
  EXPECT_LT(worst, 1e-6);
}

TEST(StaticOptimization, IpoptExponent3SatisfiesKkt) {
  std::mt19937 rng(11);
  StaticOptimizationOptions o;
  o.activation_exponent = 3;
  StaticOptimizationSolver s(o);
  const StaticOptimizationProblem P = random_problem(rng, 3, 12, 0);
  const auto r = s.solve(P);
  ASSERT_TRUE(r.ok()) << r.message;
  EXPECT_LT(r.max_violation, 1e-6);
  // stationarity on the free variables: 3 x² = (Aᵀλ)_j, λ from the free set by least squares
  std::vector<int> fr;
  for (int j = 0; j < 12; ++j)
    if (r.x[j] > 0.0101 && r.x[j] < 0.999) fr.push_back(j);
  ASSERT_GE(fr.size(), 3u);
  Eigen::MatrixXd Af(3, fr.size());
  Eigen::VectorXd g(fr.size());
  for (std::size_t k = 0; k < fr.size(); ++k) {
    Af.col(k) = P.A.col(fr[k]);
    g[k] = 3 * r.x[fr[k]] * r.x[fr[k]];
  }
  const Eigen::VectorXd lambda = Af.transpose().colPivHouseholderQr().solve(g);
  EXPECT_LT((Af.transpose() * lambda - g).norm(), 1e-5 * g.norm());
}

TEST(StaticOptimization, InfeasibleFrameIsAStatus) {
  StaticOptimizationProblem P;
  P.A = Eigen::MatrixXd::Identity(2, 2) * 10;
  P.b = Eigen::Vector2d(5, 50);  // needs x1 = 5 > 1
  P.lower = Eigen::VectorXd::Zero(2);
  P.upper = Eigen::VectorXd::Ones(2);
  const auto q = solve_static_optimization_qp(P);
  EXPECT_EQ(q.status, StaticOptimizationFrameResult::Status::Infeasible);
  EXPECT_EQ(q.worst_row, 1);
  EXPECT_NEAR(q.max_violation, 40, 1e-9);
  StaticOptimizationOptions io;
  io.method = StaticOptimizationOptions::Method::Ipopt;
  StaticOptimizationSolver ipopt(io);
  const auto i = ipopt.solve(P);
  EXPECT_FALSE(i.ok());
  EXPECT_EQ(i.worst_row, 1);
}

TEST(StaticOptimization, OptionsValidate) {
  StaticOptimizationOptions o;
  EXPECT_EQ(o.validate(), "");
  o.activation_exponent = 1;
  EXPECT_NE(o.validate(), "");
  o.activation_exponent = 3;
  o.method = StaticOptimizationOptions::Method::DenseQP;
  EXPECT_NE(o.validate(), "");
}

// ---- frames of a model with a CoordinateCouplerConstraint ------------------------------------


TEST(StaticOptimizationFrame, CoupledCoordinatesCarryTheirGeneralizedForces) {
  // walk_armless18musc: the patella's knee_angle_r_beta = knee_angle_r (a coupler). A muscle's
  // column and the needed generalized force on knee_angle_r are those of the model reduced to
  // its independent coordinates: by central differences along the coupler, of the path length
  // (-F0 dL/dq) and of the potential energy (at rest, b = dV/dq)
  REQUIRE_REFERENCE();
  const Model model =
      read_osim((test::reference_dir() / "walk_armless18musc_emg/subject_walk_armless_18musc.osim").string());
  const int knee = model.coordinate_index("knee_angle_r"), beta = model.coordinate_index("knee_angle_r_beta");
  ASSERT_GE(knee, 0);
  ASSERT_GE(beta, 0);
  const StaticOptimizationModel so = make_static_optimization_model(model, false);
  Eigen::Index row = -1;
  for (std::size_t r = 0; r < so.free_coordinates.size(); ++r) {
    EXPECT_NE(so.free_coordinates[r], beta);  // the dependent has no row
    if (so.free_coordinates[r] == knee) row = static_cast<Eigen::Index>(r);
  }
  ASSERT_GE(row, 0);
  Eigen::VectorXd q = model.default_q();
  q[knee] = -0.6;
  q[beta] = -0.6;
  Workspace ws(model);
  StaticOptimizationFrame frame;
  const Eigen::VectorXd zero = Eigen::VectorXd::Zero(model.nq());
  build_static_optimization_frame(so, ws, q, zero, zero, nullptr, frame);
  // q along the coupler
  auto along = [&](double dk) {
    Eigen::VectorXd p = q;
    p[knee] += dk;
    p[beta] = p[knee];
    return p;
  };
  const double h = 1e-6;
  int checked = 0;
  for (std::size_t j = 0; j < so.actuators.size(); ++j) {
    const Force& f = model.forces[so.actuators[j]];
    if (f.name != "vasint_r" && f.name != "recfem_r" && f.name != "bfsh_r") continue;
    double L[2];
    for (int s = 0; s < 2; ++s) {
      const Eigen::VectorXd p = along(s ? -h : h);
      forward_kinematics(model, ws, p);
      L[s] = geometry_path_length(model, ws, p, f.path);
    }
    const double expected = -f.max_isometric_force * (L[0] - L[1]) / (2 * h);
    EXPECT_NEAR(frame.problem.A(row, static_cast<Eigen::Index>(j)), expected, 1e-5 * std::abs(expected) + 1e-6) << f.name;
    ++checked;
  }
  EXPECT_EQ(checked, 3);
  double V[2];
  for (int s = 0; s < 2; ++s) {
    const Eigen::VectorXd p = along(s ? -h : h);
    forward_kinematics(model, ws, p);
    double v = 0;
    for (int b = 1; b < model.nbodies(); ++b) v -= model.bodies[b].mass * model.gravity.dot(ws.X_GB[b].apply(model.bodies[b].com));
    V[s] = v;
  }
  const double dV = (V[0] - V[1]) / (2 * h);
  EXPECT_NEAR(frame.problem.b[row], dV, 1e-5 * std::abs(dV) + 1e-6);
}

}  // namespace
}  // namespace cohort
