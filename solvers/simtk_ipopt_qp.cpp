#include "solvers/simtk_ipopt_qp.hpp"

#include "solvers/ipopt_library.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

namespace cohort {

namespace {

using Eigen::MatrixXd;
using Eigen::VectorXd;
using Status = SimTKIpoptQpResult::Status;

constexpr double kEps = std::numeric_limits<double>::epsilon();

// The defaults on the path followed here (the option registrations of the files the header
// names; the same in the Ipopt Simbody bundles and in 3.11.9)
constexpr double kBoundRelaxFactor = 1e-8;      // bound_relax_factor
constexpr double kInfinity = 1e19;              // nlp_lower/upper_bound_inf
constexpr double kBoundPush = 1e-2, kBoundFrac = 1e-2;  // bound_push, bound_frac (cold start)
constexpr double kBoundMultInit = 1;            // bound_mult_init_val
constexpr double kConstrMultInitMax = 1e3;      // constr_mult_init_max
constexpr double kWarmStartBoundPush = 1e-3, kWarmStartBoundFrac = 1e-3;  // as SimTK's Ipopt
constexpr double kWarmStartMultBoundPush = 1e-3;  // warm_start_mult_bound_push
constexpr double kWarmStartMultInitMax = 1e6;     // warm_start_mult_init_max
constexpr double kSMax = 100;                   // s_max of the optimality error's scaling
constexpr double kTauMin = 0.99;                // tau_min
constexpr double kMuMaxFact = 1e3;              // mu_max_fact (mu_max not set)
constexpr double kFilterMarginFact = 1e-5, kFilterMaxMargin = 1;  // adaptive μ's filter
constexpr double kSigmaMin = 1e-6, kSigmaMax = 1e2;               // quality function oracle
constexpr double kSectionSigmaTol = 1e-2;
constexpr int kMaxSectionSteps = 8;
constexpr double kThetaMaxFact = 1e4, kThetaMinFact = 1e-4;       // filter line search
constexpr double kGammaTheta = 1e-5, kGammaPhi = 1e-8, kEtaPhi = 1e-8;
constexpr double kDelta = 1, kSPhi = 2.3, kSTheta = 1.1, kObjMaxInc = 5;
constexpr double kTinyStepTol = 10 * kEps;      // tiny_step_tol
constexpr double kKappaSigma = 1e10;            // kappa_sigma
constexpr double kLmInitVal = 1, kLmInitMin = 1e-8, kLmInitMax = 1e8;  // limited_memory_init_val*
constexpr int kLmMaxSkipping = 2;               // limited_memory_max_skipping
constexpr double kDivergingTol = 1e20;          // diverging_iterates_tol
constexpr double kRecalcYFeasTol = 1e-6;        // recalc_y_feas_tol
constexpr double kBarrierTolFactor = 10;        // barrier_tol_factor
constexpr double kMuLinearDecrease = 0.2, kMuSuperlinearPower = 1.5;  // the monotone mode's decrease
constexpr double kMonotoneInitFactor = 0.8;     // adaptive_mu_monotone_init_factor
constexpr double kAlphaMinFrac = 0.05, kAlphaRedFactor = 0.5;  // alpha_min_frac, alpha_red_factor
constexpr int kMaxSoc = 4;                      // max_soc
constexpr double kKappaSoc = 0.99;              // kappa_soc
constexpr int kWatchdogShortenedIterTrigger = 10;

// Ipopt's Compare_le: lhs ≤ rhs up to 10 ε |basval|
bool compare_le(double lhs, double rhs, double basval) { return lhs - rhs <= 10. * kEps * std::abs(basval); }

// DenseVector::FracToBound: the largest α ≤ 1 with v + α δ ≥ (1 − τ) v
double frac_to_bound(const VectorXd& v, const VectorXd& delta, double tau) {
  double alpha = 1.;
  for (Eigen::Index i = 0; i < v.size(); ++i)
    if (delta[i] < 0.) alpha = std::min(alpha, -tau / delta[i] * v[i]);
  return alpha;
}

// DefaultIterateInitializer::push_variables for variables with two finite bounds
VectorXd push_variables(const VectorXd& x0, const VectorXd& lo, const VectorXd& hi, double push, double frac) {
  VectorXd x = x0;
  const double tiny = 100.0 * std::numeric_limits<double>::min();
  for (Eigen::Index i = 0; i < x.size(); ++i) {
    const double q = frac * (hi[i] - lo[i]) - tiny;
    const double pl = 1. / std::max(1. / (push * std::max(std::abs(lo[i]), 1.)), 1. / q);
    const double pu = 1. / std::max(1. / (push * std::max(std::abs(hi[i]), 1.)), 1. / q) + tiny;
    const double dl = std::max(lo[i] + pl - x[i], 0.);
    const double du = std::max(x[i] - (hi[i] - pu), 0.);
    if (dl > 0. || du > 0.) x[i] = x[i] + dl - du;
  }
  return x;
}

// Ipopt's Filter of two coordinates: a pair is acceptable if, for every entry, one of its
// coordinates is no larger; a new entry removes the ones it dominates
struct Filter2 {
  std::vector<std::pair<double, double>> entries;
  bool acceptable(double a, double b) const {
    for (const auto& [ea, eb] : entries)
      if (!(a <= ea || b <= eb)) return false;
    return true;
  }
  void add(double a, double b) {
    std::erase_if(entries, [&](const std::pair<double, double>& e) { return a <= e.first && b <= e.second; });
    entries.emplace_back(a, b);
  }
  void clear() { entries.clear(); }
};

// Ipopt's state along the path: the scaled problem, the iterate, the L-BFGS pairs, the filters
struct IpoptPath {
  // the scaled problem: f_s = df Σ (q x² + l x), c_s = dc (b − A x), relaxed bounds on the
  // variables bi (each has two; the others none)
  int n = 0, m = 0, nb = 0;
  std::vector<int> bi;
  double df = 1;
  VectorXd dc;
  VectorXd q, l, b, xl, xu;  // xl, xu: of the bounded variables
  MatrixXd J;  // ∂c_s/∂x = −dc A
  // the Simbody bundle's L-BFGS pair with its scaled Jacobian (SimTKIpoptSettings)
  bool doubled_jacobian_term = false;

  // the iterate (zl, zu: of the bounded variables)
  VectorXd x, y, zl, zu;
  double mu = 1, tau = 0;

  // L-BFGS (BFGS pairs from B0 = σ I, as LimMemQuasiNewtonUpdater's compact form)
  bool have_last = false;
  VectorXd last_x, last_gf;
  std::vector<VectorXd> S, Y;
  double sigma = kLmInitVal;
  int lm_skipped = 0;
  MatrixXd B;

  // adaptive μ
  double mu_max = -1;
  bool free_mode = true;
  Filter2 mu_filter;  // obj-constr-filter of (f, θ)
  // filter line search
  Filter2 ls_filter;  // of (φ, θ)
  double theta_max = -1, theta_min = -1;
  double last_mu = -1;
  int watchdog_shortened_iter = 0;

  Eigen::LLT<MatrixXd> JJt;
  // LeastSquareMultipliers: [I Jᵀ; J 0] [w; y] = [z_L − ∇f − z_U; 0]
  VectorXd least_square_y(const VectorXd& gf) const {
    VectorXd r = -gf;
    r(bi) = zl - gf(bi) - zu;  // (the same rounding as z_L − ∇f − z_U where every variable is bounded)
    return JJt.solve(J * r);
  }
  VectorXd slack_l(const VectorXd& v) const { return v(bi) - xl; }
  VectorXd slack_u(const VectorXd& v) const { return xu - v(bi); }

  VectorXd grad_f(const VectorXd& v) const { return df * (2. * q.cwiseProduct(v) + l); }
  double f(const VectorXd& v) const { return df * (q.cwiseProduct(v).dot(v) + l.dot(v)); }
  VectorXd c(const VectorXd& v) const { return b + J * v; }  // J v = −dc A v, b holds dc b
  VectorXd grad_lag(const VectorXd& gf) const {
    VectorXd g = gf + J.transpose() * y;
    g(bi) = g(bi) - zl + zu;
    return g;
  }
  double avrg_compl(const VectorXd& sl, const VectorXd& su) const {
    return (sl.cwiseProduct(zl).sum() + su.cwiseProduct(zu).sum()) / (2. * nb);
  }

  // IpoptCalculatedQuantities::curr_nlp_error (mu_target 0), or with the complementarity less
  // μ curr_barrier_error
  double nlp_error(const VectorXd& gl, const VectorXd& cv, const VectorXd& sl, const VectorXd& su,
                   double mu_target = 0.) const {
    const double zsum = zl.lpNorm<1>() + zu.lpNorm<1>();
    const double s_c = std::max(kSMax, zsum / (2. * nb)) / kSMax;
    const double s_d = std::max(kSMax, (y.lpNorm<1>() + zsum) / (m + 2. * nb)) / kSMax;
    const double compl_max = std::max((sl.cwiseProduct(zl).array() - mu_target).abs().maxCoeff(),
                                      (su.cwiseProduct(zu).array() - mu_target).abs().maxCoeff());
    double e = gl.lpNorm<Eigen::Infinity>() / s_d;
    e = std::max(e, cv.lpNorm<Eigen::Infinity>());
    return std::max(e, compl_max / s_c);
  }

  // QualityFunctionMuOracle::CalculateMu: σ minimizing the 2-norm² quality function of the
  // step aff + σ cen (golden section, quality_function_section_sigma_tol 1e-2, at most 8
  // sections; its qf tolerance 0 never stops it), μ = σ × the average complementarity
  double quality_function_mu(const VectorXd& sl, const VectorXd& su, const VectorXd& gl, const VectorXd& cv,
                             double avrg, double mu_lo) const {
    VectorXd ax, ay, azl, azu, cx, cy, czl, czu;
    solve(sl, su, -gl, -cv, -sl.cwiseProduct(zl), -su.cwiseProduct(zu), ax, ay, azl, azu);
    const VectorXd avrg_b = VectorXd::Constant(nb, avrg);
    solve(sl, su, VectorXd::Zero(n), VectorXd::Zero(m), avrg_b, avrg_b, cx, cy, czl, czu);
    const double gl2 = std::pow(gl.norm(), 2), c2 = std::pow(cv.norm(), 2);
    auto qf = [&](double sg) {
      const VectorXd dx = (ax + sg * cx)(bi), dzl = azl + sg * czl, dzu = azu + sg * czu;
      const double ap = std::min(frac_to_bound(sl, dx, tau), frac_to_bound(su, -dx, tau));
      const double ad = std::min(frac_to_bound(zl, dzl, tau), frac_to_bound(zu, dzu, tau));
      const double dual = std::pow(1. - ad, 2) * gl2 / n;
      const double primal = std::pow(1. - ap, 2) * c2 / m;
      const double cl = (sl + ap * dx).cwiseProduct(zl + ad * dzl).squaredNorm();
      const double cu = (su - ap * dx).cwiseProduct(zu + ad * dzu).squaredNorm();
      return dual + primal + (cl + cu) / (2. * nb);
    };
    // PerformGoldenSection; a negative q marks a value not computed yet
    auto golden = [&](double up_in, double q_up, double lo_in, double q_lo) {
      double up = up_in, lo = lo_in;
      const double g = (3. - std::sqrt(5.)) / 2.;
      double m1 = lo + g * (up - lo), m2 = lo + (1. - g) * (up - lo);
      double q1 = qf(m1), q2 = qf(m2);
      for (int sections = 0; up - lo >= kSectionSigmaTol * up && sections < kMaxSectionSteps; ++sections) {
        if (q1 > q2) {
          lo = m1;
          q_lo = q1;
          m1 = m2;
          q1 = q2;
          m2 = lo + (1. - g) * (up - lo);
          q2 = qf(m2);
        } else {
          up = m2;
          q_up = q2;
          m2 = m1;
          q2 = q1;
          m1 = lo + g * (up - lo);
          q1 = qf(m1);
        }
      }
      double sg = q1 < q2 ? m1 : m2;
      const double qv = q1 < q2 ? q1 : q2;
      if (up == up_in) {
        if ((q_up < 0. ? qf(up) : q_up) < qv) sg = up;
      } else if (lo == lo_in) {
        if ((q_lo < 0. ? qf(lo) : q_lo) < qv) sg = lo;
      }
      return sg;
    };
    const double q_1 = qf(1.);
    const double sigma_1minus = 1. - std::max(1e-4, kSectionSigmaTol);
    const double q_1minus = qf(sigma_1minus);
    double sg;
    if (q_1minus > q_1) {
      const double up = std::min(kSigmaMax, mu_max / avrg), lo = 1.;
      sg = lo >= up ? up : golden(up, -100., lo, q_1);
    } else {
      const double lo = std::max(kSigmaMin, mu_lo / avrg);
      const double up = std::min(std::max(lo, sigma_1minus), mu_max / avrg);
      sg = lo >= up ? lo : golden(up, q_1minus, lo, -100.);
    }
    return sg * avrg;
  }

  // B: the BFGS updates by the pairs in order from B0 = σ I (the matrix of Ipopt's compact form
  // σ I + V Vᵀ − U Uᵀ; built this way it follows Ipopt's iterates closest). Only its lower
  // triangle is kept (LLT reads no more).
  bool rebuild_hessian() {
    B = sigma * MatrixXd::Identity(n, n);
    VectorXd Bs(n);
    for (std::size_t k = 0; k < S.size(); ++k) {
      Bs.noalias() = B.selfadjointView<Eigen::Lower>() * S[k];
      const double ys = Y[k].dot(S[k]), sBs = S[k].dot(Bs);
      B.selfadjointView<Eigen::Lower>().rankUpdate(Y[k], 1. / ys);
      B.selfadjointView<Eigen::Lower>().rankUpdate(Bs, -1. / sBs);
    }
    return true;
  }

  // LimMemQuasiNewtonUpdater::UpdateHessian (BFGS, scalar1 initialization); false where its
  // Cholesky factorization fails (Ipopt then skips the update with its history already grown)
  bool update_hessian(const VectorXd& gf) {
    if (!have_last || lm_skipped >= kLmMaxSkipping) {
      have_last = true;
      last_x = x;
      last_gf = gf;
      S.clear();
      Y.clear();
      lm_skipped = 0;
      sigma = kLmInitVal;
      return rebuild_hessian();
    }
    const VectorXd s = x - last_x;
    // the constraints are linear: J^T y_k − J_{k−1}^T y_k is exactly 0, but where the bundle's
    // scaled Jacobian ignores the − of the second term, it is 2 J^T y_k
    VectorXd yv = gf - last_gf;
    if (doubled_jacobian_term) {
      const VectorXd Jty = J.transpose() * y;
      yv += Jty;
      yv += Jty;
    }
    bool skip = s.lpNorm<Eigen::Infinity>() < 100. * kEps;
    if (!skip) {
      const double sTy = s.dot(yv);
      skip = sTy <= std::sqrt(kEps) * s.norm() * yv.norm();
      if (!skip) {
        S.push_back(s);
        Y.push_back(yv);
        sigma = sTy / std::pow(s.norm(), 2);
        if (sigma < kLmInitMin || sigma > kLmInitMax) sigma = std::max(std::min(kLmInitMax, sigma), kLmInitMin);
        if (!rebuild_hessian()) return false;
        lm_skipped = 0;
      }
    }
    if (skip) ++lm_skipped;
    last_x = x;
    last_gf = gf;
    return true;
  }

  // the primal-dual system's factorization at the current iterate, in the augmented form
  // [W + Σ, Jᵀ; J, 0] (the header says how the bundle factors it). Its inertia is Ipopt's without
  // a correction: the L-BFGS matrix takes only pairs with sᵀy > 0 and so is positive definite,
  // Σ ≥ 0, and J has full rank (checked at the start). A dense LU of the whole system stays
  // accurate where the L-BFGS matrix is ill-conditioned (the bundle's 2 Jᵀy pairs make it so:
  // eliminating W + Σ first, by a Cholesky factor and the Schur complement, loses digits there
  // and, in rounding, a pivot's sign).
  Eigen::PartialPivLU<MatrixXd> K_lu;
  bool factor(const VectorXd& sl, const VectorXd& su) {
    const VectorXd sigma_x = zl.cwiseQuotient(sl) + zu.cwiseQuotient(su);
    MatrixXd K = MatrixXd::Zero(n + m, n + m);
    K.topLeftCorner(n, n) = B.selfadjointView<Eigen::Lower>();
    for (int k = 0; k < nb; ++k) K(bi[k], bi[k]) += sigma_x[k];
    K.topRightCorner(n, m) = J.transpose();
    K.bottomLeftCorner(m, n) = J;
    K_lu.compute(K);
    return K.allFinite();
  }
  // K [dx; dy; dzl; dzu] = [rx; rc; rzl; rzu] with Ipopt's K (PDFullSpaceSolver::SolveOnce)
  void solve_once(const VectorXd& sl, const VectorXd& su, const VectorXd& rx, const VectorXd& rc, const VectorXd& rzl,
                  const VectorXd& rzu, VectorXd& dx, VectorXd& dy, VectorXd& dzl, VectorXd& dzu) const {
    VectorXd r(n + m);
    r.head(n) = rx;
    r(bi) += rzl.cwiseQuotient(sl) - rzu.cwiseQuotient(su);
    r.tail(m) = rc;
    const VectorXd v = K_lu.solve(r);
    dx = v.head(n);
    dy = v.tail(m);
    const VectorXd dxb = dx(bi);
    dzl = (rzl - zl.cwiseProduct(dxb)).cwiseQuotient(sl);
    dzu = (rzu + zu.cwiseProduct(dxb)).cwiseQuotient(su);
  }
  // PDFullSpaceSolver::Solve: the solve and its iterative refinement (at least
  // min_refinement_steps 1, until the residual ratio is ≤ residual_ratio_max 1e-10, at most
  // max_refinement_steps 10). Where a refinement step no longer improves the residual the
  // better solution is kept: Ipopt would ask its linear solver for more accuracy there, and the
  // LU here is at the limit of its precision.
  void solve(const VectorXd& sl, const VectorXd& su, const VectorXd& rx, const VectorXd& rc, const VectorXd& rzl,
             const VectorXd& rzu, VectorXd& dx, VectorXd& dy, VectorXd& dzl, VectorXd& dzu) const {
    solve_once(sl, su, rx, rc, rzl, rzu, dx, dy, dzl, dzu);
    const double nrm_rhs =
        std::max({rx.lpNorm<Eigen::Infinity>(), rc.lpNorm<Eigen::Infinity>(), rzl.lpNorm<Eigen::Infinity>(),
                  rzu.lpNorm<Eigen::Infinity>()});
    VectorXd ex, ey, ezl, ezu, qx, qy, qzl, qzu;
    // ComputeResiduals: K [dx; dy; dzl; dzu] − rhs, K the primal-dual system of solve_once
    auto ratio = [&]() {
      const VectorXd dxb = dx(bi);
      ex = B.selfadjointView<Eigen::Lower>() * dx + J.transpose() * dy - rx;
      ex(bi) += dzu - dzl;
      ey = J * dx - rc;
      ezl = zl.cwiseProduct(dxb) + sl.cwiseProduct(dzl) - rzl;
      ezu = su.cwiseProduct(dzu) - zu.cwiseProduct(dxb) - rzu;
      const double nrm_sol = std::max({dx.lpNorm<Eigen::Infinity>(), dy.lpNorm<Eigen::Infinity>(),
                                       dzl.lpNorm<Eigen::Infinity>(), dzu.lpNorm<Eigen::Infinity>()});
      const double nrm_resid = std::max({ex.lpNorm<Eigen::Infinity>(), ey.lpNorm<Eigen::Infinity>(),
                                         ezl.lpNorm<Eigen::Infinity>(), ezu.lpNorm<Eigen::Infinity>()});
      if (nrm_rhs + nrm_sol == 0.) return nrm_resid;
      return nrm_resid / (std::min(nrm_sol, 1e6 * nrm_rhs) + nrm_rhs);  // ComputeResidualRatio
    };
    double r = ratio(), r_old = r;
    for (int k = 0; k < 1 || r > 1e-10;) {
      solve_once(sl, su, ex, ey, ezl, ezu, qx, qy, qzl, qzu);
      dx -= qx;
      dy -= qy;
      dzl -= qzl;
      dzu -= qzu;
      r = ratio();
      ++k;
      if (k > 1 && (k > 10 || r > 0.999999999 * r_old)) {
        if (r > r_old) {  // the step before was better
          dx += qx;
          dy += qy;
          dzl += qzl;
          dzu += qzu;
        }
        return;
      }
      r_old = r;
    }
  }
};

}  // namespace

SimTKIpoptQpResult solve_simtk_ipopt_qp(const SimTKIpoptQp& p, const SimTKIpoptSettings& s, VectorXd& x_io,
                                        VectorXd& y_io, VectorXd& zl_io, VectorXd& zu_io) {
  SimTKIpoptQpResult R;
  const int n = static_cast<int>(p.q.size()), m = static_cast<int>(p.b.size());
  auto unsupported = [&](const char* why) {
    R.status = Status::Unsupported;
    R.why = why;
    return R;
  };
  if (n == 0 || m == 0 || p.A.rows() != m || p.A.cols() != n || x_io.size() != n) return unsupported("problem size");
  if (m >= n) return unsupported("square problem");
  if (s.warm_start && (y_io.size() != m || zl_io.size() != n || zu_io.size() != n))
    return unsupported("warm start without multipliers");
  std::vector<int> free_vars;
  std::vector<int> bounded;  // among the variables not fixed
  for (int i = 0; i < n; ++i) {
    const bool has_l = p.lower[i] > -kInfinity, has_u = p.upper[i] < kInfinity;
    if (has_l != has_u) return unsupported("a variable with one bound");
    if (p.lower[i] > p.upper[i]) return unsupported("inconsistent bounds");
    if (p.lower[i] < p.upper[i]) {
      if (has_l) bounded.push_back(static_cast<int>(free_vars.size()));
      free_vars.push_back(i);
    }
  }
  if (static_cast<int>(free_vars.size()) < n) {
    // TNLPAdapter's fixed_variable_treatment make_parameter: a variable with equal bounds is
    // taken out (x = its bound, its bound multipliers ∓1e19 as the Simbody bundle returns them;
    // 3.11: 0); with no more free variables than constraints Ipopt gives up (3.11 relaxes the
    // bounds)
    const int nf = static_cast<int>(free_vars.size());
    if (nf <= m) return unsupported("fixed variables leaving too few degrees of freedom");
    SimTKIpoptQp r;
    r.q.resize(nf);
    r.l.resize(nf);
    r.A.resize(m, nf);
    r.lower.resize(nf);
    r.upper.resize(nf);
    r.b = p.b;
    VectorXd xf(nf), zlf(nf), zuf(nf);
    for (int k = 0; k < nf; ++k) {
      const int i = free_vars[k];
      r.q[k] = p.q[i];
      r.l[k] = p.l[i];
      r.A.col(k) = p.A.col(i);
      r.lower[k] = p.lower[i];
      r.upper[k] = p.upper[i];
      xf[k] = x_io[i];
      if (s.warm_start) {
        zlf[k] = zl_io[i];
        zuf[k] = zu_io[i];
      }
    }
    for (int i = 0, k = 0; i < n; ++i) {
      if (k < nf && free_vars[k] == i) ++k;
      else r.b -= p.A.col(i) * p.lower[i];
    }
    VectorXd yf = y_io;
    R = solve_simtk_ipopt_qp(r, s, xf, yf, zlf, zuf);
    if (R.status == Status::Unsupported) return R;
    x_io = p.lower;
    zl_io = VectorXd::Constant(n, -kInfinity);
    zu_io = VectorXd::Constant(n, kInfinity);
    for (int k = 0; k < nf; ++k) {
      x_io[free_vars[k]] = xf[k];
      zl_io[free_vars[k]] = zlf[k];
      zu_io[free_vars[k]] = zuf[k];
    }
    y_io = yf;
    return R;
  }

  if (bounded.empty()) return unsupported("no bounds");
  IpoptPath I;
  I.n = n;
  I.m = m;
  I.bi = bounded;
  I.nb = static_cast<int>(bounded.size());
  I.q = p.q;
  I.l = p.l;
  // GradientScaling at the starting point as given
  {
    I.df = simtk_objective_scaling((2. * p.q.cwiseProduct(x_io) + p.l).lpNorm<Eigen::Infinity>(), s.max_gradient);
    // each constraint row alike, by its largest Jacobian entry
    I.dc.resize(m);
    for (int i = 0; i < m; ++i) I.dc[i] = simtk_objective_scaling(p.A.row(i).lpNorm<Eigen::Infinity>(), s.max_gradient);
  }
  I.J = -(I.dc.asDiagonal() * p.A);
  // Ipopt scales the constraints (a ScaledMatrix) where some row has an entry beyond max_gradient
  I.doubled_jacobian_term = s.lbfgs_pair_as_simbody_bundle && (I.dc.array() < 1.).any();
  I.JJt.compute(I.J * I.J.transpose());
  if (I.JJt.info() != Eigen::Success) return unsupported("rank-deficient constraints");
  I.b = I.dc.cwiseProduct(p.b);
  // OrigIpoptNLP::relax_bounds
  {
    const VectorXd lo = p.lower(I.bi), hi = p.upper(I.bi);
    I.xl = lo - kBoundRelaxFactor * lo.cwiseAbs().cwiseMax(1.);
    I.xu = hi + kBoundRelaxFactor * hi.cwiseAbs().cwiseMax(1.);
  }

  // the starting point
  if (s.warm_start) {
    // WarmStartIterateInitializer: the multipliers scaled and clipped, x and z pushed
    I.y = (I.df * y_io.cwiseQuotient(I.dc)).cwiseMax(-kWarmStartMultInitMax).cwiseMin(kWarmStartMultInitMax);
    I.zl = (I.df * zl_io(I.bi)).cwiseMin(kWarmStartMultInitMax).cwiseMax(kWarmStartMultBoundPush);
    I.zu = (I.df * zu_io(I.bi)).cwiseMin(kWarmStartMultInitMax).cwiseMax(kWarmStartMultBoundPush);
    I.x = x_io;
    I.x(I.bi) = push_variables(x_io(I.bi), I.xl, I.xu, kWarmStartBoundPush, kWarmStartBoundFrac);
  } else {
    // DefaultIterateInitializer: x pushed, z = 1, y the least-squares multipliers
    I.x = x_io;
    I.x(I.bi) = push_variables(x_io(I.bi), I.xl, I.xu, kBoundPush, kBoundFrac);
    I.zl = VectorXd::Constant(I.nb, kBoundMultInit);
    I.zu = VectorXd::Constant(I.nb, kBoundMultInit);
    I.y = I.least_square_y(I.grad_f(I.x));
    if (I.y.lpNorm<Eigen::Infinity>() > kConstrMultInitMax) I.y.setZero();
  }
  I.mu = 1.;
  I.tau = 0.;

  // add_simtk_ipopt_options' mu_min (the floor of the Ipopt Simbody bundles)
  const double mu_floor = simtk_mu_min(s.tolerance, I.df);

  for (int iter = 0;; ++iter) {
    const VectorXd sl = I.slack_l(I.x), su = I.slack_u(I.x);
    if (sl.minCoeff() < kEps * std::min(1., I.mu) || su.minCoeff() < kEps * std::min(1., I.mu))
      return unsupported("a slack below Ipopt's safeguard");
    const VectorXd gf = I.grad_f(I.x);
    const VectorXd cv = I.c(I.x);
    const VectorXd gl = I.grad_lag(gf);
    const double err = I.nlp_error(gl, cv, sl, su);

    // OptimalityErrorConvergenceCheck (the acceptable level has the same tolerances here)
    {
      const double dual_inf = gl.lpNorm<Eigen::Infinity>() / I.df;
      const double constr_viol = (p.b - p.A * I.x).lpNorm<Eigen::Infinity>();
      const double compl_inf = std::max(sl.cwiseProduct(I.zl).lpNorm<Eigen::Infinity>(),
                                        su.cwiseProduct(I.zu).lpNorm<Eigen::Infinity>()) / I.df;
      if (iter >= s.max_iterations) {
        R.status = Status::MaxIterations;
        break;
      }
      if (err <= s.tolerance && dual_inf <= s.tolerance && constr_viol <= kSimTKConstraintTolerance &&
          compl_inf <= s.tolerance) {
        R.status = Status::Solved;
        break;
      }
      if (I.x.lpNorm<Eigen::Infinity>() > kDivergingTol) return unsupported("diverging iterates");
    }

    if (!I.update_hessian(gf)) return unsupported("a failed L-BFGS update");

    // AdaptiveMuUpdate::UpdateBarrierParameter: the free mode (the quality function oracle) while
    // the iterates make progress against the filter of (f, θ), else the fixed (monotone) mode
    const double avrg = I.avrg_compl(sl, su);
    if (I.mu_max < 0.) I.mu_max = kMuMaxFact * avrg;
    const double f_s = I.f(I.x), theta = cv.lpNorm<1>();
    auto sufficient_progress = [&]() {
      const double margin = kFilterMarginFact * std::min(kFilterMaxMargin, err);
      return I.mu_filter.acceptable(f_s + margin, theta + margin);
    };
    bool mu_changed = false;  // the line search's filter is reset
    if (!I.free_mode) {
      if (sufficient_progress()) {
        I.free_mode = true;
        I.mu_filter.add(f_s, theta);
      } else {
        // the barrier problem solved well enough: μ decreases, down to its floor
        if (I.nlp_error(gl, cv, sl, su, I.mu) <= kBarrierTolFactor * I.mu) {
          double new_mu = std::min(kMuLinearDecrease * I.mu, std::pow(I.mu, kMuSuperlinearPower));
          new_mu = std::max(new_mu, mu_floor);
          I.tau = std::max(kTauMin, 1. - I.mu);
          I.mu = new_mu;
          mu_changed = true;
        }
      }
    } else {
      if (sufficient_progress()) {
        I.mu_filter.add(f_s, theta);
      } else {
        // NewFixedMu with the average_compl oracle, Compute_tau_monotone
        I.free_mode = false;
        double new_mu = kMonotoneInitFactor * avrg;
        new_mu = std::min(std::max(new_mu, mu_floor), I.mu_max);
        I.mu = new_mu;
        I.tau = std::max(kTauMin, 1. - new_mu);
        mu_changed = true;
      }
    }
    if (!I.factor(sl, su)) return unsupported("a primal-dual system that is not finite");
    if (I.free_mode) {
      I.tau = std::max(kTauMin, 1. - err);
      I.mu = std::min(std::max(I.quality_function_mu(sl, su, gl, cv, avrg, mu_floor), mu_floor), I.mu_max);
      mu_changed = true;
    }
    if (mu_changed) I.ls_filter.clear();
    const double mu = I.mu;
    if (mu != I.last_mu) {
      I.watchdog_shortened_iter = 0;
      I.last_mu = mu;
    }

    // PDSearchDirCalculator: the step for this μ
    VectorXd dx, dy, dzl, dzu;
    const VectorXd rzl = -(sl.cwiseProduct(I.zl).array() - mu).matrix();
    const VectorXd rzu = -(su.cwiseProduct(I.zu).array() - mu).matrix();
    I.solve(sl, su, -gl, -cv, rzl, rzu, dx, dy, dzl, dzu);

    // BacktrackingLineSearch::FindAcceptableTrialPoint with FilterLSAcceptor
    if ((dx.cwiseAbs().array() / (I.x.cwiseAbs().array() + 1.)).maxCoeff() <= kTinyStepTol)
      return unsupported("a tiny step");
    if (I.watchdog_shortened_iter >= kWatchdogShortenedIterTrigger) return unsupported("the watchdog");
    VectorXd grad_barr = gf;
    grad_barr(I.bi) = gf(I.bi) - mu * sl.cwiseInverse() + mu * su.cwiseInverse();
    auto barrier = [&](const VectorXd& v) {
      return I.f(v) - mu * (I.slack_l(v).array().log().sum() + I.slack_u(v).array().log().sum());
    };
    const double ref_theta = theta;
    const double ref_barr = barrier(I.x);
    double ref_gBD = grad_barr.dot(dx);
    auto is_ftype = [&](double alpha_test) {
      if (ref_theta == 0. && ref_gBD > 0. && ref_gBD < 100. * kEps) ref_gBD = -kEps;
      return ref_gBD < 0. && alpha_test * std::pow(-ref_gBD, kSPhi) > kDelta * std::pow(ref_theta, kSTheta);
    };
    auto armijo = [&](double trial_barr, double alpha_test) {
      return compare_le(trial_barr - ref_barr, kEtaPhi * alpha_test * ref_gBD, ref_barr);
    };
    // FilterLSAcceptor::CheckAcceptabilityOfTrialPoint; false also for a trial point whose
    // slacks Ipopt would have to correct
    bool slack_adjust = false;
    auto acceptable = [&](const VectorXd& xt, double alpha_test) {
      const VectorXd slt = I.slack_l(xt), sut = I.slack_u(xt);
      if (slt.minCoeff() < kEps * std::min(1., mu) || sut.minCoeff() < kEps * std::min(1., mu)) {
        slack_adjust = true;
        return false;
      }
      const double trial_theta = I.c(xt).lpNorm<1>();
      if (I.theta_max < 0.) I.theta_max = kThetaMaxFact * std::max(1., ref_theta);
      if (I.theta_min < 0.) I.theta_min = kThetaMinFact * std::max(1., ref_theta);
      if (I.theta_max > 0. && trial_theta > I.theta_max) return false;
      const double trial_barr = barrier(xt);
      bool accept;
      if (alpha_test > 0. && is_ftype(alpha_test) && ref_theta <= I.theta_min) {
        accept = armijo(trial_barr, alpha_test);
      } else {
        accept = true;
        if (trial_barr > ref_barr) {
          const double basval = std::abs(ref_barr) > 10. ? std::log10(std::abs(ref_barr)) : 1.;
          if (std::log10(trial_barr - ref_barr) > kObjMaxInc + basval) accept = false;
        }
        accept = accept && (compare_le(trial_theta, (1. - kGammaTheta) * ref_theta, ref_theta) ||
                            compare_le(trial_barr - ref_barr, -kGammaPhi * ref_theta, ref_barr));
      }
      // the filter reset heuristic needs 5 successive filter rejections: not followed here
      return accept && I.ls_filter.acceptable(trial_barr, trial_theta);
    };
    const double alpha_max = std::min(frac_to_bound(sl, dx(I.bi), I.tau), frac_to_bound(su, -dx(I.bi), I.tau));
    double alpha_min = kGammaTheta;  // CalculateAlphaMin
    if (ref_gBD < 0.) {
      alpha_min = std::min(kGammaTheta, kGammaPhi * ref_theta / -ref_gBD);
      if (ref_theta <= I.theta_min) alpha_min = std::min(alpha_min, kDelta * std::pow(ref_theta, kSTheta) / std::pow(-ref_gBD, kSPhi));
    }
    alpha_min *= kAlphaMinFrac;
    double alpha = alpha_max, alpha_test = alpha;
    int n_steps = 0;
    bool accept = false;
    VectorXd xt;
    while (alpha > alpha_min || n_steps == 0) {
      xt = I.x + alpha * dx;
      alpha_test = alpha;
      accept = acceptable(xt, alpha_test);
      if (accept) break;
      if (slack_adjust) return unsupported("a slack below Ipopt's safeguard");
      // TrySecondOrderCorrection after the first trial point, if it did not reduce θ
      if (double theta_trial = I.c(xt).lpNorm<1>(); alpha == alpha_max && ref_theta <= theta_trial) {
        VectorXd c_soc = cv;
        double alpha_soc = alpha, theta_soc_old = 0.;
        for (int count = 0; count < kMaxSoc && (count == 0 || theta_trial <= kKappaSoc * theta_soc_old); ++count) {
          theta_soc_old = theta_trial;
          c_soc = alpha_soc * c_soc + I.c(xt);
          VectorXd sx, sy, szl, szu;
          I.solve(sl, su, -gl, -c_soc, rzl, rzu, sx, sy, szl, szu);
          alpha_soc = std::min(frac_to_bound(sl, sx(I.bi), I.tau), frac_to_bound(su, -sx(I.bi), I.tau));
          xt = I.x + alpha_soc * sx;
          if (acceptable(xt, alpha_test)) {
            accept = true;
            ++R.second_order_corrections;
            alpha = alpha_soc;
            dx = sx;
            dy = sy;
            dzl = szl;
            dzu = szu;
            break;
          }
          if (slack_adjust) return unsupported("a slack below Ipopt's safeguard");
          theta_trial = I.c(xt).lpNorm<1>();
        }
        if (accept) break;
      }
      alpha *= kAlphaRedFactor;
      ++n_steps;
    }
    if (!accept) return unsupported("the restoration phase");
    // UpdateForNextIteration: an h-type iteration augments the filter
    if (!is_ftype(alpha_test) || !armijo(barrier(xt), alpha_test))
      I.ls_filter.add(ref_barr - kGammaPhi * ref_theta, (1. - kGammaTheta) * ref_theta);
    if (n_steps == 0) I.watchdog_shortened_iter = 0;
    else ++I.watchdog_shortened_iter;
    R.backtracks += n_steps;
    if (!I.free_mode) ++R.monotone_iterations;

    // PerformDualStep (alpha_for_y primal)
    const double alpha_dual = std::min(frac_to_bound(I.zl, dzl, I.tau), frac_to_bound(I.zu, dzu, I.tau));
    VectorXd zlt = I.zl + alpha_dual * dzl, zut = I.zu + alpha_dual * dzu;
    I.y += alpha * dy;
    I.x = xt;
    const VectorXd slt = I.slack_l(xt), sut = I.slack_u(xt);
    // IpoptAlgorithm::correct_bound_multiplier (μ: in the free mode the trial point's average
    // complementarity)
    {
      const double mu_c =
          I.free_mode ? std::min((slt.cwiseProduct(zlt).sum() + sut.cwiseProduct(zut).sum()) / (2. * I.nb), 1e3) : mu;
      auto correct = [&](VectorXd& z, const VectorXd& sv) {
        const VectorXd compl_v = sv.cwiseProduct(z);
        if (compl_v.cwiseAbs().maxCoeff() <= kKappaSigma * mu_c && compl_v.minCoeff() >= 1. / kKappaSigma * mu_c) return;
        const VectorXd inv = sv.cwiseInverse();
        VectorXd step = kKappaSigma * mu_c * inv - z;
        if (step.minCoeff() < 0.) z += step.cwiseMin(0.);
        step = 1. / kKappaSigma * mu_c * inv - z;
        if (step.maxCoeff() > 0.) z += step.cwiseMax(0.);
      };
      correct(zlt, slt);
      correct(zut, sut);
    }
    I.zl = zlt;
    I.zu = zut;
    // recalc_y, on by default with a limited-memory Hessian: the least-squares multipliers once
    // the iterate is feasible (LeastSquareMultipliers)
    if (I.c(I.x).lpNorm<1>() < kRecalcYFeasTol) I.y = I.least_square_y(I.grad_f(I.x));
    R.iterations = iter + 1;
  }

  // OrigIpoptNLP::FinalizeSolution: honor_original_bounds, the multipliers unscaled
  x_io = I.x.cwiseMax(p.lower).cwiseMin(p.upper);
  y_io = I.dc.cwiseProduct(I.y) / I.df;
  // a variable without bounds: ∓1e19, as 3.2's TNLPAdapter::FinalizeSolution leaves it (3.11: 0)
  zl_io = VectorXd::Constant(n, -kInfinity);
  zu_io = VectorXd::Constant(n, kInfinity);
  zl_io(I.bi) = I.zl / I.df;
  zu_io(I.bi) = I.zu / I.df;
  return R;
}

// ---- Ipopt itself ----------------------------------------------------------------------------

namespace {

struct IpoptQpData {
  const SimTKIpoptQp* p;
  int iterations = 0;
};

Bool qp_f(Index n, Number* x, Bool, Number* f, UserDataPtr u) {
  const SimTKIpoptQp& p = *static_cast<IpoptQpData*>(u)->p;
  double v = 0;
  for (Index i = 0; i < n; ++i) v += p.q[i] * x[i] * x[i] + p.l[i] * x[i];
  *f = v;
  return TRUE;
}
Bool qp_grad(Index n, Number* x, Bool, Number* g, UserDataPtr u) {
  const SimTKIpoptQp& p = *static_cast<IpoptQpData*>(u)->p;
  for (Index i = 0; i < n; ++i) g[i] = 2 * p.q[i] * x[i] + p.l[i];
  return TRUE;
}
Bool qp_g(Index n, Number* x, Bool, Index m, Number* g, UserDataPtr u) {
  const SimTKIpoptQp& p = *static_cast<IpoptQpData*>(u)->p;
  Eigen::Map<VectorXd>(g, m) = p.b - p.A * Eigen::Map<const VectorXd>(x, n);
  return TRUE;
}
Bool qp_jac(Index n, Number*, Bool, Index m, Index, Index* iRow, Index* jCol, Number* values, UserDataPtr u) {
  const SimTKIpoptQp& p = *static_cast<IpoptQpData*>(u)->p;
  Index k = 0;
  for (Index i = 0; i < m; ++i)
    for (Index j = 0; j < n; ++j, ++k) {
      if (values) values[k] = -p.A(i, j);
      else {
        iRow[k] = i;
        jCol[k] = j;
      }
    }
  return TRUE;
}
Bool qp_h(Index, Number*, Bool, Number, Index, Number*, Bool, Index, Index*, Index*, Number*, UserDataPtr) {
  return FALSE;  // limited-memory Hessian
}
Bool qp_iteration(Index, Index iter_count, Number, Number, Number, Number, Number, Number, Number, Number, Index,
                  UserDataPtr u) {
  static_cast<IpoptQpData*>(u)->iterations = iter_count;
  return TRUE;
}

}  // namespace

SimTKIpoptQpResult solve_simtk_qp_by_ipopt(const SimTKIpoptQp& p, const SimTKIpoptSettings& settings, VectorXd& x,
                                           VectorXd& y, VectorXd& z_lower, VectorXd& z_upper) {
  SimTKIpoptQpResult R;
  R.status = Status::Failed;
  const Index n = static_cast<Index>(p.q.size()), m = static_cast<Index>(p.b.size());
  SimTKIpoptSettings s = settings;
  s.start_gradient = 0;
  for (Index j = 0; j < n; ++j)
    if (p.lower[j] < p.upper[j]) s.start_gradient = std::max(s.start_gradient, std::abs(2 * p.q[j] * x[j] + p.l[j]));
  if (!s.warm_start) {
    y = VectorXd::Zero(m);
    z_lower = VectorXd::Zero(n);
    z_upper = VectorXd::Zero(n);
  }
  VectorXd xl = p.lower, xu = p.upper, gl = VectorXd::Zero(m), gu = VectorXd::Zero(m);
  std::lock_guard<std::mutex> lock(ipopt_mutex());
  const IpoptLibrary* ip = nullptr;
  try {
    ip = &ipopt_library();
  } catch (const std::runtime_error&) {
    R.why = "Ipopt could not be opened";
    return R;
  }
  IpoptProblem prob =
      ip->create(n, xl.data(), xu.data(), m, gl.data(), gu.data(), n * m, 0, 0, &qp_f, &qp_g, &qp_grad, &qp_jac, &qp_h);
  if (!prob) return R;
  add_simtk_ipopt_options(*ip, prob, s);
  ip->intermediate(prob, &qp_iteration);
  IpoptQpData data{&p};
  double obj = 0;
  const ApplicationReturnStatus st =
      ip->solve(prob, x.data(), nullptr, &obj, y.data(), z_lower.data(), z_upper.data(), &data);
  ip->free(prob);
  R.iterations = data.iterations;
  if (st == Solve_Succeeded || st == Solved_To_Acceptable_Level) R.status = Status::Solved;
  else if (st == Maximum_Iterations_Exceeded) R.status = Status::MaxIterations;
  return R;
}

}  // namespace cohort
