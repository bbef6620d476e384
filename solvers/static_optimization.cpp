// Static optimization: the per-frame problem, Ipopt behind StaticOptimizationSolver, and the
// dense QP for p = 2. See static_optimization.hpp.
#include "solvers/static_optimization.hpp"

#include <IpIpoptApplication.hpp>

#include <mutex>
#include <IpSolveStatistics.hpp>
#include <IpTNLP.hpp>

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <Eigen/QR>
#include <cmath>
#include <limits>

#include "model/dynamics.hpp"
#include "model/error.hpp"
#include "model/geometry_path.hpp"
#include "model/kinematics.hpp"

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

class SoNlp : public Ipopt::TNLP {
 public:
  SoNlp(const StaticOptimizationProblem& P, double p, const Eigen::VectorXd& x0) : P_(P), p_(p), x0_(x0) {}
  Eigen::VectorXd x;
  double objective = 0;
  Ipopt::SolverReturn status = Ipopt::INTERNAL_ERROR;

  bool get_nlp_info(Ipopt::Index& n, Ipopt::Index& m, Ipopt::Index& nnz_jac, Ipopt::Index& nnz_h,
                    IndexStyleEnum& style) override {
    n = static_cast<Ipopt::Index>(P_.A.cols());
    m = static_cast<Ipopt::Index>(P_.A.rows());
    nnz_jac = n * m;
    nnz_h = n;
    style = C_STYLE;
    return true;
  }
  bool get_bounds_info(Ipopt::Index n, Ipopt::Number* xl, Ipopt::Number* xu, Ipopt::Index m, Ipopt::Number* gl,
                       Ipopt::Number* gu) override {
    for (Ipopt::Index i = 0; i < n; ++i) {
      xl[i] = std::isfinite(P_.lower[i]) ? P_.lower[i] : -kIpoptInf;
      xu[i] = std::isfinite(P_.upper[i]) ? P_.upper[i] : kIpoptInf;
    }
    for (Ipopt::Index i = 0; i < m; ++i) gl[i] = gu[i] = P_.b[i];
    return true;
  }
  bool get_starting_point(Ipopt::Index n, bool init_x, Ipopt::Number* x0, bool, Ipopt::Number*, Ipopt::Number*,
                          Ipopt::Index, bool, Ipopt::Number*) override {
    if (init_x)
      for (Ipopt::Index i = 0; i < n; ++i) x0[i] = x0_[i];
    return true;
  }
  bool eval_f(Ipopt::Index n, const Ipopt::Number* x, bool, Ipopt::Number& f) override {
    f = 0;
    for (Ipopt::Index i = 0; i < n; ++i) f += std::pow(std::abs(x[i]), p_);
    return true;
  }
  bool eval_grad_f(Ipopt::Index n, const Ipopt::Number* x, bool, Ipopt::Number* g) override {
    for (Ipopt::Index i = 0; i < n; ++i) {
      const double a = p_ * std::pow(std::abs(x[i]), p_ - 1);
      g[i] = x[i] < 0 ? -a : a;
    }
    return true;
  }
  bool eval_g(Ipopt::Index n, const Ipopt::Number* x, bool, Ipopt::Index m, Ipopt::Number* g) override {
    const Eigen::Map<const Eigen::VectorXd> xv(x, n);
    Eigen::Map<Eigen::VectorXd>(g, m) = P_.A * xv;
    return true;
  }
  bool eval_jac_g(Ipopt::Index n, const Ipopt::Number*, bool, Ipopt::Index m, Ipopt::Index, Ipopt::Index* iRow,
                  Ipopt::Index* jCol, Ipopt::Number* values) override {
    Ipopt::Index k = 0;
    for (Ipopt::Index i = 0; i < m; ++i)
      for (Ipopt::Index j = 0; j < n; ++j, ++k) {
        if (values) values[k] = P_.A(i, j);
        else {
          iRow[k] = i;
          jCol[k] = j;
        }
      }
    return true;
  }
  bool eval_h(Ipopt::Index n, const Ipopt::Number* x, bool, Ipopt::Number obj_factor, Ipopt::Index, const Ipopt::Number*,
              bool, Ipopt::Index, Ipopt::Index* iRow, Ipopt::Index* jCol, Ipopt::Number* values) override {
    for (Ipopt::Index i = 0; i < n; ++i) {
      if (values) values[i] = obj_factor * p_ * (p_ - 1) * (p_ == 2 ? 1.0 : std::pow(std::abs(x[i]), p_ - 2));
      else iRow[i] = jCol[i] = i;
    }
    return true;
  }
  void finalize_solution(Ipopt::SolverReturn st, Ipopt::Index n, const Ipopt::Number* xs, const Ipopt::Number*,
                         const Ipopt::Number*, Ipopt::Index, const Ipopt::Number*, const Ipopt::Number*,
                         Ipopt::Number obj, const Ipopt::IpoptData*, Ipopt::IpoptCalculatedQuantities*) override {
    status = st;
    x = Eigen::Map<const Eigen::VectorXd>(xs, n);
    objective = obj;
  }

 private:
  const StaticOptimizationProblem& P_;
  double p_;
  Eigen::VectorXd x0_;
};

}  // namespace

// Debian's Ipopt solves its linear systems with sequential MUMPS, which keeps global state and
// is not thread-safe: every Ipopt call of the process goes through this lock (the parallel
// workers of a batch run then take turns for the frames that reach Ipopt).
std::mutex& ipopt_mutex() {
  static std::mutex m;
  return m;
}

struct StaticOptimizationSolver::Impl {
  Ipopt::SmartPtr<Ipopt::IpoptApplication> app;
  Eigen::VectorXd last;
  Eigen::VectorXd lambda;  // the QP's last dual solution
};

StaticOptimizationSolver::StaticOptimizationSolver(const StaticOptimizationOptions& options)
    : options_(options), impl_(std::make_unique<Impl>()) {
  const std::string why = options.validate();
  if (!why.empty()) throw std::invalid_argument("StaticOptimizationOptions: " + why);
  std::lock_guard<std::mutex> lock(ipopt_mutex());
  impl_->app = IpoptApplicationFactory();
  auto& o = *impl_->app->Options();
  o.SetIntegerValue("print_level", 0);
  o.SetStringValue("sb", "yes");
  o.SetNumericValue("tol", options.tolerance);
  o.SetNumericValue("constr_viol_tol", options.feasibility_tolerance * 1e-3);
  o.SetIntegerValue("max_iter", options.max_iterations);
  o.SetStringValue("jac_c_constant", "yes");
  o.SetStringValue("jac_d_constant", "yes");
  if (options.activation_exponent == 2) o.SetStringValue("hessian_constant", "yes");
  o.SetStringValue("mu_strategy", "adaptive");
  o.SetStringValue("nlp_scaling_method", "none");
  o.SetNumericValue("bound_relax_factor", 1e-12);
  o.SetNumericValue("acceptable_constr_viol_tol", options.feasibility_tolerance * 1e-3);
  o.SetNumericValue("acceptable_tol", options.tolerance * 10);
  impl_->app->Initialize();
}

StaticOptimizationSolver::~StaticOptimizationSolver() {
  std::lock_guard<std::mutex> lock(ipopt_mutex());
  impl_.reset();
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
  Ipopt::SmartPtr<SoNlp> nlp = new SoNlp(P, options_.activation_exponent, x0);
  std::unique_lock<std::mutex> lock(ipopt_mutex());
  const Ipopt::ApplicationReturnStatus st = impl_->app->OptimizeTNLP(Ipopt::SmartPtr<Ipopt::TNLP>(GetRawPtr(nlp)));
  lock.unlock();
  StaticOptimizationFrameResult r;
  r.x = nlp->x.size() == n ? nlp->x : x0;
  r.objective = nlp->objective;
  if (auto stats = impl_->app->Statistics(); Ipopt::IsValid(stats)) r.iterations = stats->IterationCount();
  if (st == Ipopt::Solve_Succeeded || st == Ipopt::Solved_To_Acceptable_Level) {
    r.status = StaticOptimizationFrameResult::Status::Success;
  } else if (st == Ipopt::Maximum_Iterations_Exceeded) {
    r.status = StaticOptimizationFrameResult::Status::MaxIterations;
    r.message = "Ipopt stopped at its iteration limit";
  } else if (st == Ipopt::Infeasible_Problem_Detected) {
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
      if (f.type != "CoordinateLimitForce")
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
  for (const CoordinateCoupler& c : model.couplers)
    if (c.enabled && c.dependent >= 0) constrained[c.dependent] = true;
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
  for (std::size_t k = 0; k < so.passive.size(); ++k) {
    const Force& f = model.forces[so.passive[k]];
    const double v = coordinate_limit_force(model, f, q[f.coordinate], qd[f.coordinate]);
    frame.passive_force[static_cast<Eigen::Index>(k)] = v;
    tau_passive[f.coordinate] += v;
  }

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
    for (Eigen::Index r = 0; r < nr; ++r) frame.problem.A(r, j) = col[so.free_coordinates[r]];
  }
  for (Eigen::Index r = 0; r < nr; ++r) {
    const int c = so.free_coordinates[r];
    frame.problem.b[r] = tau[c] - tau_passive[c];
  }
}

}  // namespace cohort
