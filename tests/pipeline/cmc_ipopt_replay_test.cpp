// CMC's fast target by OpenSim's Ipopt: the in-process iterations (solvers/simtk_ipopt_qp.hpp)
// against Debian's Ipopt 3.11.9 itself, on the problems the CMC runs of OpenSim's own setups
// hand over (each window's forces, bounds, accelerations and warm start, recorded through
// CmcOptions::fast_target_record), each solved by both from the same start.
#include <gtest/gtest.h>

#include <algorithm>
#include <iostream>

#include "pipeline/run_cmc.hpp"
#include "pipeline/setup.hpp"
#include "solvers/simtk_ipopt_qp.hpp"
#include "tests/test_support.hpp"

namespace cohort {
namespace {

namespace fs = std::filesystem;
using Status = SimTKIpoptQpResult::Status;

std::vector<SimTKIpoptQpCase> record(const fs::path& setup, const std::string& tag, double final_time,
                                     const std::string& model = "") {
  std::vector<SimTKIpoptQpCase> cases;
  CmcOptions o;
  o.fast_solver = CmcOptions::FastSolver::OpenSimIpopt;
  o.fast_target_record = &cases;
  RunToolOptions opt;
  opt.out_dir = test::temp_dir(tag).string();
  opt.opensim_ipopt = true;
  if (!model.empty()) opt.model = model;
  CmcRunSummary sum;
  run_cmc_tool(SetupFile(setup.string()), opt, &o, &sum, final_time);
  EXPECT_EQ(sum.status, CmcResult::Status::Success) << sum.message;
  return cases;
}

struct Tally {
  int cases = 0, same_iterations = 0, fixed = 0, backtracks = 0, socs = 0, monotone = 0, unsupported = 0;
  double worst_same = 0, worst = 0;  // max |x − x_Ipopt| / (1 + |x_Ipopt|∞)
  std::vector<double> same;          // that, per solve with the same iterations
  double median() {
    std::sort(same.begin(), same.end());
    return same.empty() ? 1 : same[same.size() / 2];
  }
};

// (with the L-BFGS pair as 3.11.9 forms it, as Debian's Ipopt does: SimTKIpoptSettings)
void compare(const std::vector<SimTKIpoptQpCase>& cases, Tally& t) {
  for (const SimTKIpoptQpCase& c : cases) {
    SimTKIpoptSettings settings = c.settings;
    settings.lbfgs_pair_as_simbody_bundle = false;
    Eigen::VectorXd x = c.x, y = c.y, zl = c.z_lower, zu = c.z_upper;
    const SimTKIpoptQpResult ours = solve_simtk_ipopt_qp(c.problem, settings, x, y, zl, zu);
    Eigen::VectorXd xi = c.x, yi = c.y, zli = c.z_lower, zui = c.z_upper;
    const SimTKIpoptQpResult theirs = solve_simtk_qp_by_ipopt(c.problem, settings, xi, yi, zli, zui);
    ++t.cases;
    if ((c.problem.lower.array() == c.problem.upper.array()).any()) ++t.fixed;
    if (ours.status == Status::Unsupported) {
      ++t.unsupported;
      std::cout << "  unsupported: " << ours.why << "\n";
      continue;
    }
    EXPECT_EQ(ours.status, theirs.status);
    t.backtracks += ours.backtracks;
    t.socs += ours.second_order_corrections;
    t.monotone += ours.monotone_iterations;
    const double d = (x - xi).lpNorm<Eigen::Infinity>() / (1 + xi.lpNorm<Eigen::Infinity>());
    t.worst = std::max(t.worst, d);
    if (ours.iterations == theirs.iterations) {
      ++t.same_iterations;
      t.worst_same = std::max(t.worst_same, d);
      t.same.push_back(d);
      // the multipliers too (scaled by the largest of Ipopt's)
      const double dy = (y - yi).lpNorm<Eigen::Infinity>() / (1e-3 + yi.lpNorm<Eigen::Infinity>());
      EXPECT_LT(dy, 1e-5);
    } else {
      std::cout << "  iterations " << ours.iterations << " vs Ipopt's " << theirs.iterations << ": x within " << d
                << "\n";
    }
  }
}

// Every window of the arm26 and gait10dof18musc core tests (trimmed) and the start of the
// gait10dof18musc walk, whose slack tendons fix some forces (xl = xu): the same status, the same
// number of iterations in nearly every window and then the same iterate to round-off (relative
// 5e-11 in the median window; up to 9e-5 where a gait window takes 30–35 iterations, most in the
// monotone mode). Where a line-search test is decided by round-off (MUMPS's iterative refinement
// against an exact Cholesky here), the two stop at different iterates of the same tolerance.
// The in-process iterations follow the Ipopt Simbody bundles, which OpenSim runs; on these
// problems it does what Debian's 3.11.9 does (simtk_ipopt_qp.hpp lists where they differ).
TEST(SimTKIpoptQp, FollowsIpoptOnTheFastTargetsOfOpenSimsSetups) {
  REQUIRE_REFERENCE();
  const fs::path ref = test::reference_dir();
  Tally t;
  std::vector<SimTKIpoptQpCase> all = record(ref / "arm26_core_tests/cmc/arm26_Setup_CMC.xml", "qp_arm26", 0.65);
  compare(all, t);
  const int arm26 = t.cases;
  EXPECT_EQ(t.same_iterations, arm26);  // arm26: every window
  const fs::path walk = ref / "gait10dof18musc_walk";
  for (auto&& more : {record(ref / "gait10dof18musc_core_tests/cmc/gait10dof18musc_Setup_CMC.xml", "qp_gait_core", 0.75),
                      record(walk / "walk_Setup_CMC.xml", "qp_walk", 0.9, (walk / "subject01.osim").string())}) {
    compare(more, t);
    all.insert(all.end(), more.begin(), more.end());
  }
  std::cout << "  " << t.cases << " fast targets (" << arm26 << " arm26), " << t.fixed << " with fixed forces; "
            << t.unsupported << " left to Ipopt; the same iterations in " << t.same_iterations << ", x within "
            << t.median() << " in the median there, " << t.worst_same << " at worst, " << t.worst << " in all; "
            << t.backtracks << " shortened steps, " << t.socs << " second-order corrections, " << t.monotone
            << " monotone-mode iterations\n";
  EXPECT_EQ(t.unsupported, 0);
  EXPECT_GE(t.same_iterations, t.cases * 95 / 100);  // measured 76 of 76
  EXPECT_LT(t.median(), 1e-8);                      // measured 4e-11
  // round-off over the 30–35 iterations of some gait windows, most of them in the monotone mode
  EXPECT_LT(t.worst_same, 1e-3);  // measured 2.3e-5
  EXPECT_LT(t.worst, 1e-3);
  // the branches these problems take, beyond a full step in the free μ mode
  EXPECT_GT(t.fixed, 0);
  EXPECT_GT(t.backtracks, 0);
  EXPECT_GT(t.monotone, 0);

  // the same problems with the reserves (the symmetric bounds) free, as static optimization's
  // are: variables without bounds on the same path, the monotone mode among it
  Tally f;
  for (SimTKIpoptQpCase& c : all)
    for (Eigen::Index j = 0; j < c.problem.lower.size(); ++j)
      if (c.problem.lower[j] < 0 && c.problem.lower[j] == -c.problem.upper[j]) {
        c.problem.lower[j] = -1e20;
        c.problem.upper[j] = 1e20;
      }
  compare(all, f);
  std::cout << "  reserves free: the same iterations in " << f.same_iterations << " of " << f.cases << ", x within "
            << f.median() << " in the median there, " << f.worst_same << " at worst; " << f.monotone
            << " monotone-mode iterations\n";
  EXPECT_EQ(f.unsupported, 0);
  EXPECT_GE(f.same_iterations, f.cases * 95 / 100);
  EXPECT_LT(f.median(), 1e-8);
  EXPECT_LT(f.worst, 1e-3);
  EXPECT_GT(f.monotone, 0);
}

// Where the in-process iterations leave Ipopt's path they say so, and Ipopt itself solves the
// problem: a variable with one bound (Ipopt's damping of one-sided bounds is not followed).
// With that variable free instead (static optimization's reserves), both take the same path.
TEST(SimTKIpoptQp, LeavesProblemsOffItsPathToIpopt) {
  SimTKIpoptQp p;
  p.q = Eigen::Vector3d(1e-4, 1e-4, 1);
  p.l = Eigen::Vector3d::Zero();
  p.A = Eigen::RowVector3d(0.02, 0.03, 1);
  p.b = Eigen::VectorXd::Constant(1, 2.0);
  p.lower = Eigen::Vector3d(0, 0, 0);
  p.upper = Eigen::Vector3d(1000, 1000, 1e20);
  SimTKIpoptSettings s;
  Eigen::VectorXd x = Eigen::Vector3d::Zero(), y, zl, zu;
  const SimTKIpoptQpResult r = solve_simtk_ipopt_qp(p, s, x, y, zl, zu);
  EXPECT_EQ(r.status, Status::Unsupported);
  EXPECT_STREQ(r.why, "a variable with one bound");
  EXPECT_EQ(x, Eigen::Vector3d::Zero());  // left as it was
  const SimTKIpoptQpResult ipopt = solve_simtk_qp_by_ipopt(p, s, x, y, zl, zu);
  ASSERT_EQ(ipopt.status, Status::Solved);
  EXPECT_GT(ipopt.iterations, 0);
  // the optimum of this QP, analytically: x_i ∝ a_i / q_i on the constraint a·x = b (no bound
  // active), to Ipopt's tolerance
  const Eigen::Vector3d dir = p.A.row(0).transpose().cwiseQuotient(p.q);
  const Eigen::Vector3d opt = dir * (p.b[0] / p.A.row(0).dot(dir));
  EXPECT_LT((x - opt).lpNorm<Eigen::Infinity>(), 1e-2 * opt.lpNorm<Eigen::Infinity>());
  EXPECT_NEAR(p.A.row(0).dot(x), p.b[0], 1e-4);

  p.lower[2] = -1e20;  // free
  Eigen::VectorXd xo = Eigen::Vector3d::Zero(), yo, zlo, zuo, xi = xo, yi, zli, zui;
  const SimTKIpoptQpResult ours = solve_simtk_ipopt_qp(p, s, xo, yo, zlo, zuo);
  const SimTKIpoptQpResult theirs = solve_simtk_qp_by_ipopt(p, s, xi, yi, zli, zui);
  ASSERT_EQ(ours.status, Status::Solved) << ours.why;
  ASSERT_EQ(theirs.status, Status::Solved);
  EXPECT_EQ(ours.iterations, theirs.iterations);
  EXPECT_LT((xo - xi).lpNorm<Eigen::Infinity>(), 1e-9 * xi.lpNorm<Eigen::Infinity>());
  EXPECT_LT((yo - yi).lpNorm<Eigen::Infinity>(), 1e-9 * yi.lpNorm<Eigen::Infinity>());
  EXPECT_EQ(zlo[2], -1e19);  // the free variable's: as the Ipopt Simbody bundles return it
}

}  // namespace
}  // namespace cohort
