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

Bool ipopt_eval_f(Index n, Number* x, Bool, Number* f, UserDataPtr user) {
  const IpoptFrame& F = *static_cast<IpoptFrame*>(user);
  double sum = 0;
  for (Index i = 0; i < n; ++i) sum += std::pow(std::abs(x[i]), F.p);
  *f = sum;
  return TRUE;
}

Bool ipopt_eval_grad_f(Index n, Number* x, Bool, Number* g, UserDataPtr user) {
  const IpoptFrame& F = *static_cast<IpoptFrame*>(user);
  for (Index i = 0; i < n; ++i) {
    const double a = F.p * std::pow(std::abs(x[i]), F.p - 1);
    g[i] = x[i] < 0 ? -a : a;
  }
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
};

StaticOptimizationSolver::StaticOptimizationSolver(const StaticOptimizationOptions& options)
    : options_(options), impl_(std::make_unique<Impl>()) {
  const std::string why = options.validate();
  if (!why.empty()) throw std::invalid_argument("StaticOptimizationOptions: " + why);
}

StaticOptimizationSolver::~StaticOptimizationSolver() {
  if (impl_ && impl_->ipopt) {
    std::lock_guard<std::mutex> lock(ipopt_mutex());
    ipopt_library().free(impl_->ipopt);
  }
}

StaticOptimizationFrameResult StaticOptimizationSolver::solve(const StaticOptimizationProblem& P,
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
  StaticOptimizationFrameResult r;
  r.x = x;
  r.objective = objective;
  r.iterations = frame.iterations;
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
  fill_violation(P, r, options_.feasibility_tolerance);
  impl_->last = r.x;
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
      path_length_gradient(model, ws, q, f.path, path, col);
      const double speed = col.dot(qd);
      const double F = so.use_muscle_physiology ? rigid_tendon_fiber(so.muscles[j], path.length, speed, 1.0).active_force
                                                : f.max_isometric_force;
      frame.optimal_force[j] = F;
      col *= -F;  // a tension T gives the generalized forces -T dL/dq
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
}

}  // namespace cohort
