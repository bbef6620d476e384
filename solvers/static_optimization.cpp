// Static optimization: the per-frame problem, Ipopt behind StaticOptimizationSolver, and the
// dense QP for p = 2. See static_optimization.hpp.
#include "solvers/static_optimization.hpp"

#include "model/passive_forces.hpp"

// Ipopt is opened with dlopen at the first frame that needs it (solvers/ipopt_library.hpp): about
// a third of the process start time of `cohort run-tool` was loading it and its dependencies.
#include <dlfcn.h>

#include <mutex>
#include <stdexcept>

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <Eigen/QR>
#include <cmath>
#include <limits>

#include "model/dynamics.hpp"
#include "model/error.hpp"
#include "model/geometry_path.hpp"
#include "model/kinematics.hpp"
#include "solvers/ipopt_library.hpp"

namespace cohort {

std::string StaticOptimizationOptions::validate() const {
  if (!(activation_exponent > 1)) return "activation_exponent must be > 1 (got " + std::to_string(activation_exponent) + ")";
  if (!(tolerance > 0)) return "tolerance must be > 0";
  if (max_iterations < 1) return "max_iterations must be >= 1";
  if (method == Method::DenseQP && activation_exponent != 2) return "the dense QP solves activation_exponent = 2 only";
  if (!(feasibility_tolerance > 0)) return "feasibility_tolerance must be > 0";
  if (!(opensim_convergence_criterion >= 0)) return "opensim_convergence_criterion must be >= 0";
  return "";
}

namespace {

constexpr double kIpoptInf = 2e19;

void fill_violation(const StaticOptimizationProblem& P, StaticOptimizationFrameResult& r, double tol) {
  const Eigen::VectorXd res = P.A * r.x - P.b;
  r.max_violation = 0;
  r.worst_row = -1;
  for (Eigen::Index i = 0; i < res.size(); ++i)
    if (std::abs(res[i]) > r.max_violation) {
      r.max_violation = std::abs(res[i]);
      r.worst_row = static_cast<int>(i);
    }
  if (r.status == StaticOptimizationFrameResult::Status::Success && r.max_violation > tol) {
    r.status = StaticOptimizationFrameResult::Status::Infeasible;
    r.message = "the constraints are violated by " + std::to_string(r.max_violation) + " at row " + std::to_string(r.worst_row);
  }
}

// the frame's problem for Ipopt's callbacks (user_data). The constraints are g(x) = A x - b with
// bounds 0 = g = 0, so that the bounds handed to Ipopt do not change from frame to frame and one
// Ipopt problem serves every frame (creating one costs about 1.5 ms). Ipopt's equality
// residual is g(x) - g_L either way: fl(A x) - b, the same numbers as with g(x) = A x, g_L = b.
struct IpoptFrame {
  const StaticOptimizationProblem* P = nullptr;
  double p = 2;
  int iterations = 0;
};

// a frame's result from Ipopt's return status
StaticOptimizationFrameResult ipopt_result(ApplicationReturnStatus st, const Eigen::VectorXd& x, double objective,
                                           int iterations) {
  StaticOptimizationFrameResult r;
  r.x = x;
  r.objective = objective;
  r.iterations = iterations;
  if (st == Solve_Succeeded || st == Solved_To_Acceptable_Level) {
    r.status = StaticOptimizationFrameResult::Status::Success;
  } else if (st == Maximum_Iterations_Exceeded) {
    r.status = StaticOptimizationFrameResult::Status::MaxIterations;
    r.message = "Ipopt stopped at its iteration limit";
  } else if (st == Infeasible_Problem_Detected) {
    r.status = StaticOptimizationFrameResult::Status::Infeasible;
    r.message = "Ipopt: the problem is locally infeasible";
  } else {
    r.status = StaticOptimizationFrameResult::Status::Failure;
    r.message = "Ipopt returned status " + std::to_string(static_cast<int>(st));
  }
  return r;
}

// the objective sum |x_i|^p and its gradient, for both Ipopt forms
double sum_abs_pow(Index n, const Number* x, double p) {
  double sum = 0;
  for (Index i = 0; i < n; ++i) sum += std::pow(std::abs(x[i]), p);
  return sum;
}
void grad_sum_abs_pow(Index n, const Number* x, double p, Number* g) {
  for (Index i = 0; i < n; ++i) {
    const double a = p * std::pow(std::abs(x[i]), p - 1);
    g[i] = x[i] < 0 ? -a : a;
  }
}

Bool ipopt_eval_f(Index n, Number* x, Bool, Number* f, UserDataPtr user) {
  *f = sum_abs_pow(n, x, static_cast<IpoptFrame*>(user)->p);
  return TRUE;
}

Bool ipopt_eval_grad_f(Index n, Number* x, Bool, Number* g, UserDataPtr user) {
  grad_sum_abs_pow(n, x, static_cast<IpoptFrame*>(user)->p, g);
  return TRUE;
}

Bool ipopt_eval_g(Index n, Number* x, Bool, Index m, Number* g, UserDataPtr user) {
  const StaticOptimizationProblem& P = *static_cast<IpoptFrame*>(user)->P;
  const Eigen::Map<const Eigen::VectorXd> xv(x, n);
  Eigen::Map<Eigen::VectorXd> gv(g, m);
  // two statements: the product first (as Ipopt saw it before), then the right-hand side
  gv = P.A * xv;
  gv -= P.b;
  return TRUE;
}

Bool ipopt_eval_jac_g(Index n, Number*, Bool, Index m, Index, Index* iRow, Index* jCol, Number* values,
                      UserDataPtr user) {
  const StaticOptimizationProblem& P = *static_cast<IpoptFrame*>(user)->P;
  Index k = 0;
  for (Index i = 0; i < m; ++i)
    for (Index j = 0; j < n; ++j, ++k) {
      if (values) values[k] = P.A(i, j);
      else {
        iRow[k] = i;
        jCol[k] = j;
      }
    }
  return TRUE;
}

Bool ipopt_eval_h(Index n, Number* x, Bool, Number obj_factor, Index, Number*, Bool, Index, Index* iRow, Index* jCol,
                  Number* values, UserDataPtr user) {
  const double p = static_cast<IpoptFrame*>(user)->p;
  for (Index i = 0; i < n; ++i) {
    if (values) values[i] = obj_factor * p * (p - 1) * (p == 2 ? 1.0 : std::pow(std::abs(x[i]), p - 2));
    else iRow[i] = jCol[i] = i;
  }
  return TRUE;
}

// OpenSim's form (Method::OpenSimIpopt): c(x) = b_acc − A_acc x, the Jacobian −A_acc; the
// Hessian is Ipopt's limited-memory approximation (no eval_h)
struct OpenSimFrame {
  const Eigen::MatrixXd* A = nullptr;  // A_acc = M_r⁻¹ A
  const Eigen::VectorXd* b = nullptr;  // b_acc = M_r⁻¹ b
  double p = 2;
  int iterations = 0;
};

Bool opensim_eval_f(Index n, Number* x, Bool, Number* f, UserDataPtr user) {
  *f = sum_abs_pow(n, x, static_cast<OpenSimFrame*>(user)->p);
  return TRUE;
}

Bool opensim_eval_grad_f(Index n, Number* x, Bool, Number* g, UserDataPtr user) {
  grad_sum_abs_pow(n, x, static_cast<OpenSimFrame*>(user)->p, g);
  return TRUE;
}

Bool opensim_eval_g(Index n, Number* x, Bool, Index m, Number* g, UserDataPtr user) {
  const OpenSimFrame& F = *static_cast<OpenSimFrame*>(user);
  const Eigen::Map<const Eigen::VectorXd> xv(x, n);
  Eigen::Map<Eigen::VectorXd> gv(g, m);
  gv = *F.b;
  gv.noalias() -= *F.A * xv;
  return TRUE;
}

Bool opensim_eval_jac_g(Index n, Number*, Bool, Index m, Index, Index* iRow, Index* jCol, Number* values,
                        UserDataPtr user) {
  const OpenSimFrame& F = *static_cast<OpenSimFrame*>(user);
  Index k = 0;
  for (Index i = 0; i < m; ++i)
    for (Index j = 0; j < n; ++j, ++k) {
      if (values) values[k] = -(*F.A)(i, j);
      else {
        iRow[k] = i;
        jCol[k] = j;
      }
    }
  return TRUE;
}

Bool opensim_eval_h(Index, Number*, Bool, Number, Index, Number*, Bool, Index, Index*, Index*, Number*, UserDataPtr) {
  return FALSE;  // not called: limited-memory Hessian
}

Bool opensim_intermediate(Index alg_mod, Index iter_count, Number, Number, Number, Number, Number, Number, Number,
                          Number, Index, UserDataPtr user) {
  static_cast<OpenSimFrame*>(user)->iterations = alg_mod == 1 ? iter_count - 1 : iter_count;
  return TRUE;
}

// records the iteration count as Ipopt's statistics give it: the last call is the final
// iterate's convergence check; inside the restoration phase (alg_mod 1) Ipopt numbers the
// iterations one ahead of the count it reports when the solve ends there
Bool ipopt_intermediate(Index alg_mod, Index iter_count, Number, Number, Number, Number, Number, Number, Number, Number,
                        Index, UserDataPtr user) {
  static_cast<IpoptFrame*>(user)->iterations = alg_mod == 1 ? iter_count - 1 : iter_count;
  return TRUE;
}

}  // namespace

const IpoptLibrary& ipopt_library() {
  static IpoptLibrary lib;
  static bool loaded = false;
  if (loaded) return lib;
  void* h = nullptr;
  std::string tried;
  for (const char* name : {COHORT_IPOPT_LIBRARY, COHORT_IPOPT_SONAME}) {
    if ((h = dlopen(name, RTLD_NOW | RTLD_LOCAL))) break;
    const char* e = dlerror();
    tried += std::string("; ") + (e ? e : name);
  }
  if (!h) throw std::runtime_error("static optimization: cannot load Ipopt" + tried);
  auto sym = [&](auto& fn, const char* name) {
    fn = reinterpret_cast<std::remove_reference_t<decltype(fn)>>(dlsym(h, name));
    if (!fn) throw std::runtime_error(std::string("static optimization: Ipopt library has no ") + name);
  };
  sym(lib.create, "CreateIpoptProblem");
  sym(lib.free, "FreeIpoptProblem");
  sym(lib.str_option, "AddIpoptStrOption");
  sym(lib.num_option, "AddIpoptNumOption");
  sym(lib.int_option, "AddIpoptIntOption");
  sym(lib.intermediate, "SetIntermediateCallback");
  sym(lib.solve, "IpoptSolve");
  loaded = true;
  return lib;
}

void add_simtk_ipopt_options(const IpoptLibrary& ip, IpoptProblem problem, const SimTKIpoptSettings& s) {
  auto num = [&](const char* k, double v) { ip.num_option(problem, const_cast<char*>(k), v); };
  auto str = [&](const char* k, const char* v) { ip.str_option(problem, const_cast<char*>(k), const_cast<char*>(v)); };
  auto integer = [&](const char* k, int v) { ip.int_option(problem, const_cast<char*>(k), v); };
  for (const char* k :
       {"tol", "dual_inf_tol", "compl_inf_tol", "acceptable_tol", "acceptable_dual_inf_tol", "acceptable_compl_inf_tol"})
    num(k, s.tolerance);
  for (const char* k : {"constr_viol_tol", "acceptable_constr_viol_tol"}) num(k, kSimTKConstraintTolerance);
  integer("max_iter", s.max_iterations);
  str("mu_strategy", "adaptive");
  str("hessian_approximation", "limited-memory");
  integer("limited_memory_max_history", 500);
  integer("print_level", 0);
  str("sb", "yes");
  num("obj_scaling_factor", 1);
  num("nlp_scaling_max_gradient", s.max_gradient);
  // Ipopt 3.2.2's defaults (IpAdaptiveMuUpdate, IpWarmStartIterateInitializer, IpGradientScaling)
  num("mu_min", simtk_mu_min(s.tolerance, simtk_objective_scaling(s.start_gradient, s.max_gradient)));
  if (s.warm_start) {
    str("warm_start_init_point", "yes");
    num("warm_start_bound_push", 1e-3);
    num("warm_start_bound_frac", 1e-3);
  }
}

// Debian's Ipopt solves its linear systems with sequential MUMPS, which keeps global state and
// is not thread-safe: every Ipopt call of the process goes through this lock (the parallel
// workers of a batch run then take turns for the frames that reach Ipopt).
std::mutex& ipopt_mutex() {
  static std::mutex m;
  return m;
}

struct StaticOptimizationSolver::Impl {
  // the Ipopt problem of the last frame that reached Ipopt (its options set), kept while the
  // size and the variable bounds stay the same; created and freed under ipopt_mutex()
  IpoptProblem ipopt = nullptr;
  Eigen::VectorXd ipopt_lower, ipopt_upper;
  Eigen::Index ipopt_m = -1;
  Eigen::VectorXd last;
  Eigen::VectorXd lambda;  // the QP's last dual solution
  // Method::OpenSimIpopt: its own Ipopt problem (no Hessian; kept while the size and bounds
  // stay: the same iterates as a new one, checked bit for bit), the frame's acceleration form
  IpoptProblem opensim = nullptr;
  Eigen::VectorXd opensim_lower, opensim_upper;
  Eigen::Index opensim_m = -1;
  Eigen::MatrixXd A_acc;
  Eigen::VectorXd b_acc;
};

StaticOptimizationSolver::StaticOptimizationSolver(const StaticOptimizationOptions& options)
    : options_(options), impl_(std::make_unique<Impl>()) {
  const std::string why = options.validate();
  if (!why.empty()) throw std::invalid_argument("StaticOptimizationOptions: " + why);
}

StaticOptimizationSolver::~StaticOptimizationSolver() {
  if (impl_ && (impl_->ipopt || impl_->opensim)) {
    std::lock_guard<std::mutex> lock(ipopt_mutex());
    if (impl_->ipopt) ipopt_library().free(impl_->ipopt);
    if (impl_->opensim) ipopt_library().free(impl_->opensim);
  }
}

StaticOptimizationFrameResult StaticOptimizationSolver::solve(const StaticOptimizationProblem& P,
                                                              const Eigen::VectorXd& x0) {
  if (options_.method == StaticOptimizationOptions::Method::OpenSimIpopt) return solve_opensim_ipopt(P);
  StaticOptimizationFrameResult r = solve_optimum(P, x0);
  if (!(options_.opensim_convergence_criterion > 0) || !r.ok()) return r;
  // OpenSim's stopping point: the central path at Ipopt's smallest barrier parameter, from the
  // optimum (when Newton's method does not settle there, which has not been seen, the optimum)
  const double mu = options_.opensim_convergence_criterion / 11;
  StaticOptimizationFrameResult c =
      solve_static_optimization_barrier(P, options_.activation_exponent, mu, r.x, options_.feasibility_tolerance, 50);
  if (!c.ok()) return r;
  c.iterations += r.iterations;
  impl_->last = c.x;
  return c;
}

StaticOptimizationFrameResult StaticOptimizationSolver::solve_optimum(const StaticOptimizationProblem& P,
                                                                      const Eigen::VectorXd& x0_in) {
  const bool qp = options_.method == StaticOptimizationOptions::Method::DenseQP ||
                  (options_.method == StaticOptimizationOptions::Method::Auto && options_.activation_exponent == 2);
  if (qp) {
    // the dense QP when it settles quickly; Ipopt otherwise (forced, or as the fallback)
    // warm start from the previous frame's dual solution (consecutive frames are close)
    StaticOptimizationFrameResult r = solve_static_optimization_qp(P, options_.feasibility_tolerance, 60, &impl_->lambda);
    if (r.ok() && r.iterations < 60) return r;
    if (options_.method == StaticOptimizationOptions::Method::DenseQP) return r;
  }
  const Eigen::Index n = P.A.cols();
  Eigen::VectorXd x0 = x0_in.size() == n ? x0_in : Eigen::VectorXd::Zero(n);
  for (Eigen::Index i = 0; i < n; ++i) x0[i] = std::min(P.upper[i], std::max(P.lower[i], x0[i]));
  Eigen::VectorXd xl(n), xu(n);
  for (Eigen::Index i = 0; i < n; ++i) {
    xl[i] = std::isfinite(P.lower[i]) ? P.lower[i] : -kIpoptInf;
    xu[i] = std::isfinite(P.upper[i]) ? P.upper[i] : kIpoptInf;
  }
  const Eigen::Index m = P.A.rows();
  IpoptFrame frame{&P, options_.activation_exponent, 0};
  Eigen::VectorXd x = x0;
  double objective = 0;
  ApplicationReturnStatus st;
  {
    std::lock_guard<std::mutex> lock(ipopt_mutex());
    const IpoptLibrary& ip = ipopt_library();
    Impl& I = *impl_;
    if (I.ipopt && (I.ipopt_m != m || I.ipopt_lower.size() != n || I.ipopt_lower != xl || I.ipopt_upper != xu)) {
      ip.free(I.ipopt);
      I.ipopt = nullptr;
    }
    if (!I.ipopt) {
      Eigen::VectorXd zeros = Eigen::VectorXd::Zero(m);
      I.ipopt = ip.create(static_cast<Index>(n), xl.data(), xu.data(), static_cast<Index>(m), zeros.data(), zeros.data(),
                          static_cast<Index>(n * m), static_cast<Index>(n), 0, ipopt_eval_f, ipopt_eval_g, ipopt_eval_grad_f,
                          ipopt_eval_jac_g, ipopt_eval_h);
      if (!I.ipopt) throw std::runtime_error("static optimization: Ipopt could not create the problem");
      I.ipopt_m = m;
      I.ipopt_lower = xl;
      I.ipopt_upper = xu;
      auto str = [&](const char* k, const char* v) { ip.str_option(I.ipopt, const_cast<char*>(k), const_cast<char*>(v)); };
      auto num = [&](const char* k, double v) { ip.num_option(I.ipopt, const_cast<char*>(k), v); };
      ip.int_option(I.ipopt, const_cast<char*>("print_level"), 0);
      str("sb", "yes");
      num("tol", options_.tolerance);
      num("constr_viol_tol", options_.feasibility_tolerance * 1e-3);
      ip.int_option(I.ipopt, const_cast<char*>("max_iter"), options_.max_iterations);
      str("jac_c_constant", "yes");
      str("jac_d_constant", "yes");
      if (options_.activation_exponent == 2) str("hessian_constant", "yes");
      str("mu_strategy", "adaptive");
      str("nlp_scaling_method", "none");
      num("bound_relax_factor", 1e-12);
      num("acceptable_constr_viol_tol", options_.feasibility_tolerance * 1e-3);
      num("acceptable_tol", options_.tolerance * 10);
      ip.intermediate(I.ipopt, ipopt_intermediate);
    }
    st = ip.solve(I.ipopt, x.data(), nullptr, &objective, nullptr, nullptr, nullptr, &frame);
  }
  StaticOptimizationFrameResult r = ipopt_result(st, x, objective, frame.iterations);
  fill_violation(P, r, options_.feasibility_tolerance);
  impl_->last = r.x;
  return r;
}

StaticOptimizationFrameResult StaticOptimizationSolver::solve_opensim_ipopt(const StaticOptimizationProblem& P) {
  Impl& I = *impl_;
  const Eigen::Index n = P.A.cols(), m = P.A.rows();
  if (P.mass.rows() != m || P.mass.cols() != m)
    throw std::invalid_argument("static optimization (OpenSimIpopt): the problem has no mass matrix of its rows");
  // the accelerations of unit controls (OpenSim's constraint matrix, prepareToOptimize) and the
  // target less the accelerations at zero control
  const Eigen::LLT<Eigen::MatrixXd> llt(P.mass);
  I.A_acc = llt.solve(P.A);
  I.b_acc = llt.solve(P.b);
  Eigen::VectorXd xl(n), xu(n);
  for (Eigen::Index i = 0; i < n; ++i) {
    xl[i] = std::isfinite(P.lower[i]) ? P.lower[i] : -kIpoptInf;
    xu[i] = std::isfinite(P.upper[i]) ? P.upper[i] : kIpoptInf;
  }
  OpenSimFrame frame{&I.A_acc, &I.b_acc, options_.activation_exponent, 0};
  Eigen::VectorXd x = Eigen::VectorXd::Zero(n);  // StaticOptimization::record: "initial guess to zeros"
  // SimTK::InteriorPointOptimizer::optimize with StaticOptimization::record's settings; the
  // start is zero, where the objective's gradient is zero (df = 1)
  SimTKIpoptSettings simtk;
  simtk.tolerance = options_.tolerance;
  simtk.max_iterations = options_.max_iterations;
  simtk.max_gradient = 1;
  // with activation_exponent 2 the problem is CMC's fast target's kind: Ipopt's iterations in
  // process (simtk_ipopt_qp.hpp), Ipopt itself where they leave the path followed there
  if (options_.activation_exponent == 2) {
    SimTKIpoptQp qp{Eigen::VectorXd::Ones(n), Eigen::VectorXd::Zero(n), I.A_acc, I.b_acc, xl, xu};
    Eigen::VectorXd y, zl, zu;
    const SimTKIpoptQpResult q = solve_simtk_ipopt_qp(qp, simtk, x, y, zl, zu);
    if (q.status != SimTKIpoptQpResult::Status::Unsupported) {
      StaticOptimizationFrameResult r =
          ipopt_result(q.status == SimTKIpoptQpResult::Status::Solved ? Solve_Succeeded : Maximum_Iterations_Exceeded, x,
                       x.squaredNorm(), q.iterations);
      fill_violation(P, r, std::numeric_limits<double>::infinity());
      I.last = r.x;
      return r;
    }
  }
  double objective = 0;
  ApplicationReturnStatus st;
  {
    std::lock_guard<std::mutex> lock(ipopt_mutex());
    const IpoptLibrary& ip = ipopt_library();
    if (I.opensim && (I.opensim_m != m || I.opensim_lower.size() != n || I.opensim_lower != xl || I.opensim_upper != xu)) {
      ip.free(I.opensim);
      I.opensim = nullptr;
    }
    if (!I.opensim) {
      Eigen::VectorXd zeros = Eigen::VectorXd::Zero(m);
      I.opensim = ip.create(static_cast<Index>(n), xl.data(), xu.data(), static_cast<Index>(m), zeros.data(), zeros.data(),
                            static_cast<Index>(n * m), 0, 0, opensim_eval_f, opensim_eval_g, opensim_eval_grad_f,
                            opensim_eval_jac_g, opensim_eval_h);
      if (!I.opensim) throw std::runtime_error("static optimization: Ipopt could not create the problem");
      I.opensim_m = m;
      I.opensim_lower = xl;
      I.opensim_upper = xu;
      add_simtk_ipopt_options(ip, I.opensim, simtk);
      ip.intermediate(I.opensim, opensim_intermediate);
    }
    st = ip.solve(I.opensim, x.data(), nullptr, &objective, nullptr, nullptr, nullptr, &frame);
  }
  // at the iteration limit OpenSim records the iterate all the same (after a warning)
  StaticOptimizationFrameResult r = ipopt_result(st, x, objective, frame.iterations);
  // the violation in generalized forces, as the other methods report it; the status is Ipopt's
  fill_violation(P, r, std::numeric_limits<double>::infinity());
  I.last = r.x;
  return r;
}

StaticOptimizationFrameResult solve_static_optimization_barrier(const StaticOptimizationProblem& P, double p, double mu,
                                                               const Eigen::VectorXd& x_start, double feas_tol,
                                                               int max_iterations) {
  // minimise φ(x) = Σ|x_j|^p − μ Σ [log(x_j − l_j) + log(u_j − x_j)] (finite bounds, relaxed as
  // Ipopt relaxes them: bound_relax_factor 1e-8) s.t. A x = b, by Newton's method on the KKT
  // system from an infeasible start: H dx + Aᵀν⁺ = −∇φ, A dx = b − A x (H diagonal, so ν⁺ from
  // the m × m system A H⁻¹ Aᵀ), a fraction-to-the-boundary rule and backtracking on the KKT
  // residual; the rows are scaled to unit max-norm first (the solution does not depend on it)
  const Eigen::Index n = P.A.cols(), m = P.A.rows();
  Eigen::VectorXd rs(m);
  for (Eigen::Index i = 0; i < m; ++i) {
    const double w = P.A.row(i).lpNorm<Eigen::Infinity>();
    rs[i] = w > 0 ? 1 / w : 1;
  }
  const Eigen::MatrixXd A = rs.asDiagonal() * P.A;
  const Eigen::VectorXd b = rs.cwiseProduct(P.b);
  Eigen::VectorXd lo(n), hi(n);
  Eigen::Array<bool, Eigen::Dynamic, 1> has_lo(n), has_hi(n);
  for (Eigen::Index j = 0; j < n; ++j) {
    has_lo[j] = std::isfinite(P.lower[j]);
    has_hi[j] = std::isfinite(P.upper[j]);
    lo[j] = has_lo[j] ? P.lower[j] - 1e-8 * std::max(1.0, std::abs(P.lower[j])) : 0;
    hi[j] = has_hi[j] ? P.upper[j] + 1e-8 * std::max(1.0, std::abs(P.upper[j])) : 0;
  }
  Eigen::VectorXd x = x_start.size() == n ? x_start : Eigen::VectorXd::Zero(n);
  Eigen::VectorXd nu = Eigen::VectorXd::Zero(m), g(n), h(n), dx(n), nu_new(m), xt(n), nut(m);
  // the start strictly inside the bounds, where the central path passes near the optimum: a
  // variable that x_start has at a bound (or close to one) goes to the distance below, z its
  // bound multiplier estimated from the variables inside (least squares on ∇f + Aᵀν = 0 over
  // them)
  {
    std::vector<Eigen::Index> inside;
    Eigen::Array<int, Eigen::Dynamic, 1> at(n);  // -1 lower, +1 upper, 0 inside
    for (Eigen::Index j = 0; j < n; ++j) {
      const double tol = 1e-7 * std::max(1.0, std::abs(x[j]));
      at[j] = has_lo[j] && x[j] <= P.lower[j] + tol ? -1 : has_hi[j] && x[j] >= P.upper[j] - tol ? 1 : 0;
      if (!at[j]) inside.push_back(j);
    }
    Eigen::VectorXd z = Eigen::VectorXd::Zero(n);
    if (!inside.empty() && inside.size() < static_cast<std::size_t>(n)) {
      Eigen::MatrixXd AF(m, static_cast<Eigen::Index>(inside.size()));
      Eigen::VectorXd gF(static_cast<Eigen::Index>(inside.size()));
      for (std::size_t k = 0; k < inside.size(); ++k) {
        const Eigen::Index j = inside[k];
        AF.col(static_cast<Eigen::Index>(k)) = A.col(j);
        gF[static_cast<Eigen::Index>(k)] = p * std::pow(std::abs(x[j]), p - 1) * (x[j] < 0 ? -1 : 1);
      }
      Eigen::MatrixXd N = AF * AF.transpose();
      N.diagonal().array() += 1e-12 * std::max(N.diagonal().maxCoeff(), 1e-300);
      nu = N.ldlt().solve(-(AF * gF));
      if (!nu.allFinite()) nu.setZero();
      for (Eigen::Index j = 0; j < n; ++j)
        if (at[j]) z[j] = std::abs(p * std::pow(std::abs(x[j]), p - 1) * (x[j] < 0 ? -1 : 1) + A.col(j).dot(nu));
    }
    for (Eigen::Index j = 0; j < n; ++j) {
      const double width = has_lo[j] && has_hi[j] ? hi[j] - lo[j] : std::numeric_limits<double>::infinity();
      const double cap = std::min(0.5 * width, 1e-2 * std::max(1.0, std::isfinite(width) ? width : 1.0));
      // the distance d to the bound where the central path runs with the other variables held:
      // h d + z = μ / d (h the objective's curvature), d = μ / z for a large multiplier z and
      // √(μ / h) for a vanishing one (inside: z = 0)
      const double h = p * (p - 1) * (p == 2 ? 1.0 : std::pow(std::abs(x[j]), p - 2));
      const double zj = at[j] ? z[j] : 0.0;
      const double push = h > 1e-12 ? (std::sqrt(zj * zj + 4 * h * mu) - zj) / (2 * h) : (zj > 0 ? mu / zj : cap);
      const double inner = std::min(cap, std::max(push, 1e-3 * mu));
      if (has_lo[j]) x[j] = std::max(x[j], lo[j] + inner);
      if (has_hi[j]) x[j] = std::min(x[j], hi[j] - inner);
    }
  }
  auto gradient = [&](const Eigen::VectorXd& xv, Eigen::VectorXd& gv, Eigen::VectorXd* hv) {
    for (Eigen::Index j = 0; j < n; ++j) {
      const double a = std::abs(xv[j]);
      double gj = p * std::pow(a, p - 1) * (xv[j] < 0 ? -1 : 1);
      double hj = p * (p - 1) * (p == 2 ? 1.0 : std::pow(a, p - 2));
      if (has_lo[j]) {
        const double s = xv[j] - lo[j];
        gj -= mu / s;
        hj += mu / (s * s);
      }
      if (has_hi[j]) {
        const double s = hi[j] - xv[j];
        gj += mu / s;
        hj += mu / (s * s);
      }
      gv[j] = gj;
      if (hv) (*hv)[j] = std::max(hj, 1e-12);
    }
  };
  auto residual = [&](const Eigen::VectorXd& xv, const Eigen::VectorXd& nv) {
    Eigen::VectorXd gv(n);
    gradient(xv, gv, nullptr);
    const Eigen::VectorXd rd = gv + A.transpose() * nv;
    const Eigen::VectorXd rp = A * xv - b;
    return std::sqrt(rd.squaredNorm() + rp.squaredNorm());
  };
  StaticOptimizationFrameResult r;
  int it = 0;
  bool converged = false;
  for (; it < max_iterations; ++it) {
    gradient(x, g, &h);
    const Eigen::VectorXd hinv = h.cwiseInverse();
    const Eigen::VectorXd rp = A * x - b;
    const Eigen::MatrixXd S = A * hinv.asDiagonal() * A.transpose();
    // S ν⁺ = rp − A H⁻¹ g  (from A dx = −rp with dx = −H⁻¹(g + Aᵀν⁺))
    nu_new = S.ldlt().solve(rp - A * hinv.cwiseProduct(g));
    dx = -hinv.cwiseProduct(g + A.transpose() * nu_new);
    if (!dx.allFinite() || !nu_new.allFinite()) break;
    // converged after this step: it is below 1e-7 of the iterate's distance to its bounds (the
    // next would be below 1e-14: Newton's quadratic convergence)
    double rel = 0;
    for (Eigen::Index j = 0; j < n; ++j) {
      double scale = 1;
      if (has_lo[j]) scale = std::min(scale, x[j] - lo[j]);
      if (has_hi[j]) scale = std::min(scale, hi[j] - x[j]);
      rel = std::max(rel, std::abs(dx[j]) / scale);
    }
    // fraction to the boundary
    double alpha = 1;
    for (Eigen::Index j = 0; j < n; ++j) {
      if (has_lo[j] && dx[j] < 0) alpha = std::min(alpha, -0.995 * (x[j] - lo[j]) / dx[j]);
      if (has_hi[j] && dx[j] > 0) alpha = std::min(alpha, 0.995 * (hi[j] - x[j]) / dx[j]);
    }
    const double r0 = residual(x, nu);
    for (int k = 0; k < 40; ++k, alpha *= 0.5) {
      xt = x + alpha * dx;
      nut = nu + alpha * (nu_new - nu);
      if (residual(xt, nut) <= (1 - 1e-4 * alpha) * r0 || k == 39) break;
    }
    x = xt;
    nu = nut;
    if (rel < 1e-7 && rp.lpNorm<Eigen::Infinity>() < 1e-13 * std::max(1.0, b.lpNorm<Eigen::Infinity>())) {
      converged = true;
      ++it;
      break;
    }
  }
  r.x = x;
  r.iterations = it;
  r.objective = 0;
  for (Eigen::Index j = 0; j < n; ++j) r.objective += std::pow(std::abs(x[j]), p);
  r.status = converged ? StaticOptimizationFrameResult::Status::Success : StaticOptimizationFrameResult::Status::MaxIterations;
  if (!converged) r.message = "the barrier problem's Newton iteration did not settle";
  fill_violation(P, r, feas_tol);
  return r;
}

StaticOptimizationFrameResult solve_static_optimization_qp(const StaticOptimizationProblem& P, double feas_tol,
                                                          int max_iterations, Eigen::VectorXd* lambda_io) {
  // the dual of  min xᵀx  s.t. A x = b, l <= x <= u  is the concave, C¹ function
  //   g(λ) = Σ_j (x_j² − x_j (Aᵀλ)_j) + λᵀb  with  x_j(λ) = clamp((Aᵀλ)_j / 2, l_j, u_j),
  // whose gradient is b − A x(λ); semi-smooth Newton on it (Hessian −½ A D Aᵀ, D the free
  // variables) with a backtracking line search
  const Eigen::Index n = P.A.cols(), m = P.A.rows();
  StaticOptimizationFrameResult r;
  Eigen::VectorXd lambda = Eigen::VectorXd::Zero(m), x(n), grad(m);
  if (lambda_io && lambda_io->size() == m && lambda_io->allFinite()) lambda = *lambda_io;  // warm start
  Eigen::Array<bool, Eigen::Dynamic, 1> free_(n);
  auto primal = [&](const Eigen::VectorXd& lam, Eigen::VectorXd& xo, Eigen::Array<bool, Eigen::Dynamic, 1>* fr) {
    const Eigen::VectorXd s = 0.5 * (P.A.transpose() * lam);
    for (Eigen::Index j = 0; j < n; ++j) {
      const double v = std::min(P.upper[j], std::max(P.lower[j], s[j]));
      xo[j] = v;
      if (fr) (*fr)[j] = s[j] > P.lower[j] && s[j] < P.upper[j];
    }
  };
  auto dual = [&](const Eigen::VectorXd& lam, const Eigen::VectorXd& xo) {
    return xo.squaredNorm() - xo.dot(P.A.transpose() * lam) + lam.dot(P.b);
  };
  const double scale = std::max(1.0, P.b.lpNorm<Eigen::Infinity>());
  int it = 0;
  primal(lambda, x, &free_);
  double g = dual(lambda, x);
  const double curvature = 0.5 * P.A.squaredNorm();  // bounds the dual's Hessian
  double mu = 1e-10 * std::max(curvature, 1e-300);    // Levenberg-Marquardt damping
  Eigen::VectorXd lam_new(m), x_new(n);
  for (; it < max_iterations; ++it) {
    grad = P.b - P.A * x;
    const double res = grad.norm();
    if (grad.lpNorm<Eigen::Infinity>() <= 1e-11 * scale) break;
    Eigen::MatrixXd H = Eigen::MatrixXd::Zero(m, m);
    for (Eigen::Index j = 0; j < n; ++j)
      if (free_[j]) H.noalias() += 0.5 * P.A.col(j) * P.A.col(j).transpose();
    bool accepted = false;
    for (int k = 0; k < 40 && !accepted; ++k) {
      Eigen::MatrixXd Hd = H;
      Hd.diagonal().array() += mu;
      const Eigen::VectorXd d = Hd.ldlt().solve(grad);
      lam_new = lambda + d;
      primal(lam_new, x_new, nullptr);
      const double g_new = dual(lam_new, x_new);
      // accept an ascent of the dual, or (near the optimum, where the dual's change drowns in
      // rounding) a decrease of the residual
      if (d.allFinite() && (g_new > g || (P.b - P.A * x_new).norm() < (1 - 1e-4) * res)) {
        accepted = true;
        g = std::max(g, g_new);
        mu = std::max(mu * 0.1, 1e-14 * curvature);
      } else {
        mu *= 10;
      }
    }
    if (!accepted) break;
    lambda = lam_new;
    primal(lambda, x, &free_);
  }
  if (lambda_io) *lambda_io = lambda;
  r.x = x;
  r.iterations = it;
  r.objective = x.squaredNorm();
  r.status = StaticOptimizationFrameResult::Status::Success;
  fill_violation(P, r, feas_tol);
  if (r.status != StaticOptimizationFrameResult::Status::Success)
    r.message = "no control within the bounds produces the accelerations: " + r.message;
  return r;
}

// ---------------------------------------------------------------------------------------------

StaticOptimizationModel make_static_optimization_model(const Model& model, bool use_muscle_physiology,
                                                       const MuscleKind* as) {
  StaticOptimizationModel so;
  so.model = &model;
  so.use_muscle_physiology = use_muscle_physiology;
  for (int i = 0; i < static_cast<int>(model.forces.size()); ++i) {
    const Force& f = model.forces[i];
    if (!f.enabled) continue;
    if (f.category == Force::Category::Muscle) {
      so.actuators.push_back(i);
      so.muscles.push_back(as ? muscle_model(f, *as) : muscle_model(f));
      so.is_muscle.push_back(true);
    } else if (f.category == Force::Category::Actuator) {
      if (f.type != "CoordinateActuator" && f.type != "ActivationCoordinateActuator" && f.type != "PointActuator" &&
          f.type != "TorqueActuator")
        throw InputError(model.file, f.line, f.type + " '" + f.name + "' is not modelled by static optimization");
      so.actuators.push_back(i);
      so.muscles.emplace_back();
      so.is_muscle.push_back(false);
    } else {
      if (!is_modelled_passive_force(f))
        throw InputError(model.file, f.line,
                         f.type + " '" + f.name + "' would act during static optimization and is not modelled; disable it");
      so.passive.push_back(i);
    }
  }
  const Eigen::Index na = static_cast<Eigen::Index>(so.actuators.size());
  so.lower.resize(na);
  so.upper.resize(na);
  for (Eigen::Index j = 0; j < na; ++j) {
    const Force& f = model.forces[so.actuators[j]];
    so.lower[j] = f.min_control;
    so.upper[j] = f.max_control;
    if (so.is_muscle[j] && !f.properties.count("min_control") && so.muscles[j].kind != MuscleKind::DeGrooteFregly2016)
      so.lower[j] = 0.01;
  }
  std::vector<bool> constrained(model.nq(), false);
  for (const CoordinateCoupler& c : model.couplers) {
    if (!c.enabled || c.dependent < 0) continue;
    if (c.independent.size() != 1 || !c.function)
      throw InputError(model.file, c.line,
                       "CoordinateCouplerConstraint '" + c.name +
                           "': static optimization takes couplers with one independent coordinate");
    constrained[c.dependent] = true;
  }
  for (int i = 0; i < model.nq(); ++i) {
    const Coordinate& c = model.coordinates[i];
    if (c.locked || c.prescribed || constrained[i]) continue;
    so.free_coordinates.push_back(i);
  }
  return so;
}

void build_static_optimization_frame(const StaticOptimizationModel& so, Workspace& ws, const Eigen::VectorXd& q,
                                     const Eigen::VectorXd& qd, const Eigen::VectorXd& qdd,
                                     const std::vector<Vec6>* f_ext, StaticOptimizationFrame& frame) {
  const Model& model = *so.model;
  const int nq = model.nq();
  const Eigen::Index na = static_cast<Eigen::Index>(so.actuators.size());
  const Eigen::Index nr = static_cast<Eigen::Index>(so.free_coordinates.size());
  // inverse dynamics first (it leaves the poses of q in ws), then the subspaces in ground
  const Eigen::VectorXd tau = rnea(model, ws, q, qd, qdd, f_ext);
  forward_kinematics(model, ws, q);
  compute_ground_subspaces(model, ws, q);

  Eigen::VectorXd tau_passive = Eigen::VectorXd::Zero(nq);
  frame.passive_force.resize(static_cast<Eigen::Index>(so.passive.size()));
  for (std::size_t k = 0; k < so.passive.size(); ++k)
    frame.passive_force[static_cast<Eigen::Index>(k)] =
        add_passive_generalized_force(model, ws, model.forces[so.passive[k]], q, qd, tau_passive);

  // a coupled coordinate's generalized force acts on its independent coordinate through the
  // coupler (virtual work: δq_dep = s f'(q_ind) δq_ind), so the rows of the independent
  // coordinates take the dependents' rows times s f'(q_ind); the dependents' rows go
  std::vector<std::pair<int, std::pair<int, double>>> carry;  // dependent -> (independent, s f')
  for (const CoordinateCoupler& c : model.couplers)
    if (c.enabled && c.dependent >= 0 && c.independent.size() == 1 && c.function)
      carry.push_back({c.dependent, {c.independent[0], c.scale_factor * c.function->eval(q[c.independent[0]]).df}});
  auto carried = [&](Eigen::VectorXd& g) {
    for (const auto& [d, iw] : carry) g[iw.first] += iw.second * g[d];
  };

  frame.problem.A.resize(nr, na);
  frame.problem.b.resize(nr);
  frame.problem.lower.resize(na);
  frame.problem.upper.resize(na);
  frame.optimal_force.resize(na);
  Eigen::VectorXd col(nq);
  PathState path;
  for (Eigen::Index j = 0; j < na; ++j) {
    const Force& f = model.forces[so.actuators[j]];
    frame.problem.lower[j] = so.lower[j];
    frame.problem.upper[j] = so.upper[j];
    if (so.is_muscle[j]) {
      compute_path(model, ws, q, f.path, path);
      path_tension_jacobian(model, ws, q, f.path, path, col);
      const double speed = col.dot(qd);
      const double F = so.use_muscle_physiology ? rigid_tendon_fiber(so.muscles[j], path.length, speed, 1.0).active_force
                                                : f.max_isometric_force;
      frame.optimal_force[j] = F;
      col *= -F;  // a tension T gives the generalized forces -T J (path_tension_jacobian)
    } else {
      actuator_generalized_force(model, ws, f, col);
      frame.optimal_force[j] = f.optimal_force;
    }
    carried(col);
    for (Eigen::Index r = 0; r < nr; ++r) frame.problem.A(r, j) = col[so.free_coordinates[r]];
  }
  Eigen::VectorXd need = tau - tau_passive;
  carried(need);
  for (Eigen::Index r = 0; r < nr; ++r) frame.problem.b[r] = need[so.free_coordinates[r]];

  // the mass matrix reduced to the rows: M_r = Gᵀ M G with G = ∂q̇/∂q̇_rows (1 on a row's own
  // coordinate, s f'(q_ind) on a dependent of a coupler)
  if (!so.with_mass_matrix) {
    frame.problem.mass.resize(0, 0);
    return;
  }
  const Eigen::MatrixXd& M = crba(model, ws, q);
  Eigen::MatrixXd G = Eigen::MatrixXd::Zero(nq, nr);
  std::vector<Eigen::Index> row_of(nq, -1);
  for (Eigen::Index r = 0; r < nr; ++r) {
    G(so.free_coordinates[r], r) = 1;
    row_of[so.free_coordinates[r]] = r;
  }
  for (const auto& [d, iw] : carry)
    if (row_of[iw.first] >= 0) G(d, row_of[iw.first]) += iw.second;
  frame.problem.mass.noalias() = G.transpose() * M * G;
}

}  // namespace cohort
