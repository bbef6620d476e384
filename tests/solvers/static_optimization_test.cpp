// Static optimization solvers: the dense QP (p = 2) against Ipopt on random problems with
// bounds (issue 4: agree to 1e-6), Ipopt for p = 3 against the KKT conditions, infeasible
// frames reported as a status with the violated row, and OpenSim's stopping point (the central
// path of the log-barrier problem) against a one-dimensional reduction solved by bisection and
// against the duality gap of the central path (f(x_μ) − f* ≤ (number of bounds)·μ).
#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <iostream>
#include <random>

#include "model/geometry_path.hpp"
#include "model/dynamics.hpp"
#include "model/kinematics.hpp"
#include "model/osim_reader.hpp"
#include "solvers/simtk_ipopt_qp.hpp"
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

// the barrier problem of x1, x2 with x1 + x2 = s, reduced to x1 and solved by bisection on its
// derivative (increasing: the reduced function is convex); bounds relaxed as Ipopt's
// bound_relax_factor (1e-8) relaxes them
double central_path_1d(double p, double mu, double s, const Eigen::Vector2d& l, const Eigen::Vector2d& u) {
  auto relax = [](double v, int side) { return v + side * 1e-8 * std::max(1.0, std::abs(v)); };
  const double l1 = relax(l[0], -1), u1 = relax(u[0], 1), l2 = relax(l[1], -1), u2 = relax(u[1], 1);
  auto dphi = [&](double x1) {
    const double x2 = s - x1;
    const double g1 = p * std::pow(std::abs(x1), p - 1) * (x1 < 0 ? -1 : 1);
    const double g2 = p * std::pow(std::abs(x2), p - 1) * (x2 < 0 ? -1 : 1);
    return g1 - g2 - mu * (1 / (x1 - l1) - 1 / (u1 - x1)) + mu * (1 / (x2 - l2) - 1 / (u2 - x2));
  };
  double a = std::max(l1, s - u2), b = std::min(u1, s - l2);
  for (int k = 0; k < 200; ++k) {
    const double m = 0.5 * (a + b);
    (dphi(m) > 0 ? b : a) = m;
  }
  return 0.5 * (a + b);
}

TEST(StaticOptimization, CentralPathPointMatchesTheReducedProblem) {
  // min x1^p + x2^p, x1 + x2 = 0.5, 0.4 <= x1 <= 1, 0 <= x2 <= 1: the optimum has x1 at its
  // lower bound (0.4, 0.1); the central-path point at μ = 1e-4/11 (OpenSim's criterion 1e-4)
  // is pushed inside by about μ / z
  for (const double p : {2.0, 3.0}) {
    StaticOptimizationProblem P;
    P.A = Eigen::RowVector2d(1, 1);
    P.b = Eigen::VectorXd::Constant(1, 0.5);
    P.lower = Eigen::Vector2d(0.4, 0);
    P.upper = Eigen::Vector2d(1, 1);
    const double mu = 1e-4 / 11;
    const double x1 = central_path_1d(p, mu, 0.5, P.lower, P.upper);
    const auto r = solve_static_optimization_barrier(P, p, mu, Eigen::Vector2d(0.4, 0.1));
    ASSERT_TRUE(r.ok()) << r.message;
    EXPECT_NEAR(r.x[0], x1, 1e-12) << "p = " << p;
    EXPECT_NEAR(r.x[0] + r.x[1], 0.5, 1e-14);
    EXPECT_GT(r.x[0] - 0.4, 1e-6);  // visibly off the bound: the point of OpenSim's stop
    std::cout << "p = " << p << ": central path x1 - l1 = " << r.x[0] - 0.4 << " (" << r.iterations << " Newton steps)\n";
    // and the solver with OpenSim's criterion returns that point
    StaticOptimizationOptions o;
    o.activation_exponent = p;
    o.opensim_convergence_criterion = 1e-4;
    StaticOptimizationSolver s(o);
    const auto rs = s.solve(P);
    ASSERT_TRUE(rs.ok()) << rs.message;
    EXPECT_NEAR(rs.x[0], x1, 1e-12);
  }
}

TEST(StaticOptimization, CentralPathGapIsBoundedByMuTimesTheBounds) {
  // on the central path of a convex problem, f(x_μ) − f* <= (number of barrier terms)·μ, and
  // x_μ satisfies ∇f − μ/(x − l) + μ/(u − x) + Aᵀν = 0, A x = b
  std::mt19937 rng(19);
  StaticOptimizationOptions io;
  io.method = StaticOptimizationOptions::Method::Ipopt;
  StaticOptimizationSolver ipopt(io);
  for (int k = 0; k < 20; ++k) {
    const int m = 2 + k % 6, n = m + 6 + k % 10;
    const StaticOptimizationProblem P = random_problem(rng, m, n, k % 3);
    const auto opt = ipopt.solve(P);
    ASSERT_TRUE(opt.ok()) << opt.message;
    int bounds = 0;
    for (int j = 0; j < n; ++j) bounds += std::isfinite(P.lower[j]) + std::isfinite(P.upper[j]);
    double previous_gap = std::numeric_limits<double>::infinity();
    for (const double mu : {1e-3, 1e-5, 1e-7}) {
      const auto r = solve_static_optimization_barrier(P, 2, mu, opt.x);
      ASSERT_TRUE(r.ok()) << r.message;
      EXPECT_LT(r.max_violation, 1e-9);
      const double gap = r.x.squaredNorm() - opt.x.squaredNorm();
      EXPECT_GT(gap, -1e-7);
      EXPECT_LT(gap, bounds * mu + 1e-7);
      EXPECT_LT(gap, previous_gap + 1e-9);
      previous_gap = gap;
      // stationarity of the barrier function (bounds relaxed by 1e-8), ν by least squares
      Eigen::VectorXd g(n);
      for (int j = 0; j < n; ++j) {
        g[j] = 2 * r.x[j];
        if (std::isfinite(P.lower[j])) g[j] -= mu / (r.x[j] - (P.lower[j] - 1e-8 * std::max(1.0, std::abs(P.lower[j]))));
        if (std::isfinite(P.upper[j])) g[j] += mu / ((P.upper[j] + 1e-8 * std::max(1.0, std::abs(P.upper[j]))) - r.x[j]);
      }
      const Eigen::VectorXd nu = P.A.transpose().colPivHouseholderQr().solve(-g);
      EXPECT_LT((g + P.A.transpose() * nu).norm(), 1e-7 * std::max(1.0, g.norm()));
    }
  }
}

// OpenSim's Ipopt problem and settings as StaticOptimization sets them (tolerance 1e-4)
StaticOptimizationOptions opensim_ipopt_options() {
  StaticOptimizationOptions o;
  o.method = StaticOptimizationOptions::Method::OpenSimIpopt;
  o.tolerance = 1e-4;
  o.max_iterations = 100;
  return o;
}

TEST(StaticOptimization, OpenSimIpoptStopsNearTheOptimumNotOnIt) {
  // OpenSim's problem and settings (constraints in accelerations, tol 1e-4): the result meets
  // the constraints to 1e-4 in accelerations, keeps x1 inside its active bound, and its
  // objective exceeds the optimum (x = (0.4, 0.1), f* = 0.17) by less than the duality gap
  // allowed at μ = tol (4 bounds · 1e-4)
  StaticOptimizationProblem P;
  P.A = Eigen::RowVector2d(1, 1);
  P.b = Eigen::VectorXd::Constant(1, 0.5);
  P.lower = Eigen::Vector2d(0.4, 0);
  P.upper = Eigen::Vector2d(1, 1);
  P.mass = Eigen::MatrixXd::Constant(1, 1, 3.0);  // accelerations = (A x − b) / 3
  const StaticOptimizationOptions o = opensim_ipopt_options();
  StaticOptimizationSolver s(o);
  const auto r = s.solve(P);
  ASSERT_TRUE(r.ok()) << r.message;
  EXPECT_LT(std::abs(r.x[0] + r.x[1] - 0.5) / 3, 1e-4);
  EXPECT_GT(r.x[0], 0.4);
  const double excess = r.x.squaredNorm() - 0.17;
  EXPECT_GT(excess, -1e-4);  // the constraint may be off by 1e-4·3
  EXPECT_LT(excess, 4e-4);
  std::cout << "OpenSim's Ipopt: x1 - l1 = " << r.x[0] - 0.4 << ", objective excess " << excess << ", " << r.iterations
            << " iterations\n";
  // the iteration limit is a status (OpenSim records that iterate all the same)
  StaticOptimizationOptions one = o;
  one.max_iterations = 1;
  StaticOptimizationSolver s1(one);
  EXPECT_EQ(s1.solve(P).status, StaticOptimizationFrameResult::Status::MaxIterations);
  // without the mass matrix the method cannot form OpenSim's constraints
  StaticOptimizationProblem no_mass = P;
  no_mass.mass.resize(0, 0);
  EXPECT_THROW(s.solve(no_mass), std::invalid_argument);
}

// Method::OpenSimIpopt with activation exponent 2 runs Ipopt's iterations in process
// (simtk_ipopt_qp.hpp): on random frames with free reserves (unbounded controls) and a mass
// matrix, the same iterations as Ipopt itself on OpenSim's problem (accelerations of unit
// controls, from zero, nlp_scaling_max_gradient 1) and the same controls to round-off. Debian's
// Ipopt forms the L-BFGS pair as 3.11.9 does, so the in-process path is compared with it so set
// (lbfgs_pair_as_simbody_bundle false); the solver itself runs the bundle's pair, as OpenSim.
TEST(StaticOptimization, OpenSimIpoptInProcessFollowsIpopt) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1, 1);
  int same = 0, cases = 0, monotone = 0;
  double worst = 0;
  for (int k = 0; k < 30; ++k) {
    const int m = 2 + k % 4, n = m + 4 + k % 7, reserves = m;
    StaticOptimizationProblem P = random_problem(rng, m, n, reserves);
    Eigen::MatrixXd G(m, m);
    for (int i = 0; i < m; ++i)
      for (int j = 0; j < m; ++j) G(i, j) = u(rng);
    P.mass = G * G.transpose() + m * Eigen::MatrixXd::Identity(m, m);
    StaticOptimizationSolver solver(opensim_ipopt_options());
    const auto r = solver.solve(P);
    // the same problem, as the in-process path states it, by Ipopt itself
    const Eigen::LLT<Eigen::MatrixXd> llt(P.mass);
    SimTKIpoptQp qp{Eigen::VectorXd::Ones(n), Eigen::VectorXd::Zero(n), llt.solve(P.A), llt.solve(P.b), P.lower, P.upper};
    for (int j = 0; j < n; ++j) {
      if (!std::isfinite(qp.lower[j])) qp.lower[j] = -2e19;
      if (!std::isfinite(qp.upper[j])) qp.upper[j] = 2e19;
    }
    SimTKIpoptSettings s;
    s.tolerance = 1e-4;
    s.max_iterations = 100;
    s.max_gradient = 1;
    Eigen::VectorXd x = Eigen::VectorXd::Zero(n), y, zl, zu, xc = x, yc, zlc, zuc, xb = x, yb, zlb, zub;
    const SimTKIpoptQpResult as_opensim = solve_simtk_ipopt_qp(qp, s, xb, yb, zlb, zub);
    s.lbfgs_pair_as_simbody_bundle = false;
    const SimTKIpoptQpResult in_process = solve_simtk_ipopt_qp(qp, s, xc, yc, zlc, zuc);
    const SimTKIpoptQpResult ipopt = solve_simtk_qp_by_ipopt(qp, s, x, y, zl, zu);
    ASSERT_EQ(ipopt.status, SimTKIpoptQpResult::Status::Solved) << k;
    if (in_process.status == SimTKIpoptQpResult::Status::Unsupported) {
      std::cout << "  frame " << k << ": " << in_process.why << "\n";
      continue;
    }
    ++cases;
    monotone += in_process.monotone_iterations;
    ASSERT_TRUE(r.ok()) << r.message;
    EXPECT_NE(as_opensim.status, SimTKIpoptQpResult::Status::Unsupported) << k << ": " << as_opensim.why;
    EXPECT_EQ((r.x - xb).lpNorm<Eigen::Infinity>(), 0) << k;  // the solver took the in-process path
    if (in_process.iterations != ipopt.iterations) continue;
    ++same;
    worst = std::max(worst, (xc - x).lpNorm<Eigen::Infinity>() / (1 + x.lpNorm<Eigen::Infinity>()));
  }
  std::cout << "  " << cases << " of 30 frames in process, the same iterations as Ipopt in " << same
            << ", controls within " << worst << "; " << monotone << " monotone-mode iterations\n";
  EXPECT_GE(cases, 27);
  EXPECT_GE(same, cases - 1);
  EXPECT_LT(worst, 1e-8);
}

TEST(StaticOptimizationFrame, MassMatrixOfTheRowsIsTheReducedOne) {
  // with_mass_matrix: M_r of the rows' coordinates; on arm26 (no couplers) the CRBA's entries,
  // and symmetric positive definite
  REQUIRE_REFERENCE();
  const Model model = read_osim((test::reference_dir() / "arm26_core_tests/so/arm26.osim").string());
  StaticOptimizationModel so = make_static_optimization_model(model, true);
  so.with_mass_matrix = true;
  Workspace ws(model);
  StaticOptimizationFrame frame;
  Eigen::VectorXd q = model.default_q();
  q[model.coordinate_index("r_elbow_flex")] = 1.0;
  const Eigen::VectorXd zero = Eigen::VectorXd::Zero(model.nq());
  build_static_optimization_frame(so, ws, q, zero, zero, nullptr, frame);
  const Eigen::Index nr = static_cast<Eigen::Index>(so.free_coordinates.size());
  ASSERT_EQ(frame.problem.mass.rows(), nr);
  // M by finite differences of inverse dynamics in q̈ (RNEA is linear in q̈)
  for (Eigen::Index c = 0; c < nr; ++c) {
    Eigen::VectorXd e = zero;
    e[so.free_coordinates[c]] = 1;
    const Eigen::VectorXd t1 = rnea(model, ws, q, zero, e, nullptr), t0 = rnea(model, ws, q, zero, zero, nullptr);
    for (Eigen::Index r = 0; r < nr; ++r)
      EXPECT_NEAR(frame.problem.mass(r, c), t1[so.free_coordinates[r]] - t0[so.free_coordinates[r]], 1e-12);
  }
  EXPECT_EQ(Eigen::LLT<Eigen::MatrixXd>(frame.problem.mass).info(), Eigen::Success);
  so.with_mass_matrix = false;
  build_static_optimization_frame(so, ws, q, zero, zero, nullptr, frame);
  EXPECT_EQ(frame.problem.mass.size(), 0);
}

TEST(StaticOptimization, OptionsValidate) {
  StaticOptimizationOptions o;
  EXPECT_EQ(o.validate(), "");
  o.activation_exponent = 1;
  EXPECT_NE(o.validate(), "");
  o.activation_exponent = 3;
  o.method = StaticOptimizationOptions::Method::DenseQP;
  EXPECT_NE(o.validate(), "");
  StaticOptimizationOptions c;
  c.opensim_convergence_criterion = -1e-4;
  EXPECT_NE(c.validate(), "");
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
