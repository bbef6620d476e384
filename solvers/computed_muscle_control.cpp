// Computed muscle control: the window loop, the actuator predictor and the root solver (the
// windows are integrated by solvers/cvode_integrator). See computed_muscle_control.hpp.
#include "solvers/computed_muscle_control.hpp"


#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <mutex>
#include <stdexcept>

#include "model/dynamics.hpp"
#include "model/error.hpp"
#include "model/geometry_path.hpp"
#include "model/kinematics.hpp"
#include "model/passive_forces.hpp"
#include "solvers/simtk_ipopt_qp.hpp"
#include "solvers/static_optimization.hpp"

namespace cohort {

std::string CmcOptions::validate() const {
  if (!(time_window > 0)) return "cmc_time_window must be > 0";
  if (!(integrator_tolerance > 0)) return "integrator_error_tolerance must be > 0";
  if (!(max_step > 0)) return "maximum_integrator_step_size must be > 0";
  if (!(min_step >= 0) || min_step > max_step) return "minimum_integrator_step_size must lie in [0, maximum_integrator_step_size]";
  if (max_steps < 1) return "maximum_number_of_integrator_steps must be >= 1";
  if (!(predictor_accuracy > 0) || !(predictor_max_step > 0)) return "the predictor's accuracy and step must be > 0";
  if (!(root_tolerance > 0)) return "the root tolerance must be > 0";
  return "";
}

// ---- one muscle over a window -----------------------------------------------------------------

double MuscleWindow::length(double t) const {
  const double h = t1 - t0;
  if (!(h > 0)) return l0;
  const double s = (t - t0) / h, s2 = s * s, s3 = s2 * s;
  return (2 * s3 - 3 * s2 + 1) * l0 + (s3 - 2 * s2 + s) * h * v0 + (-2 * s3 + 3 * s2) * l1 + (s3 - s2) * h * v1;
}

double MuscleWindow::speed(double t) const {
  const double h = t1 - t0;
  if (!(h > 0)) return v0;
  const double s = (t - t0) / h, s2 = s * s;
  return ((6 * s2 - 6 * s) * l0 + (-6 * s2 + 6 * s) * l1) / h + (3 * s2 - 4 * s + 1) * v0 + (3 * s2 - 2 * s) * v1;
}

namespace {

inline void muscle_rhs(const MuscleModel& m, const MuscleWindow& w, double t, double u, const double y[2],
                       double dy[2], double* v_guess) {
  dy[0] = activation_rate(m, u, y[0]);
  if (m.kind == MuscleKind::Millard2012 && m.ignore_tendon_compliance) {
    dy[1] = 0;  // no fiber-length state
    return;
  }
  dy[1] = elastic_tendon_fiber(m, w.length(t), 0.0, y[0], y[1], v_guess).fiber_velocity;
}

}  // namespace

double predict_muscle_force(const MuscleModel& m, const MuscleWindow& w, double u, double y[2], double accuracy,
                            double max_step, int* steps_out) {
  // Runge-Kutta-Merson with its embedded error estimate (4th order; Simbody's
  // RungeKuttaMersonIntegrator), error measured against max(|y|, 1) as Simbody weighs states
  double t = w.t0;
  const double tend = w.t1;
  double h = std::min(max_step, tend - t);
  int steps = 0;
  double k1[2], k2[2], k3[2], k4[2], k5[2], yt[2];
  // the damped Millard fiber velocity's Newton starts from the previous stage's solution
  double v_guess = std::numeric_limits<double>::quiet_NaN();
  while (t < tend - 1e-14 * std::max(1.0, std::abs(tend)) && steps < 100000) {
    if (t + h > tend) h = tend - t;
    muscle_rhs(m, w, t, u, y, k1, &v_guess);
    for (int i = 0; i < 2; ++i) yt[i] = y[i] + h / 3 * k1[i];
    muscle_rhs(m, w, t + h / 3, u, yt, k2, &v_guess);
    for (int i = 0; i < 2; ++i) yt[i] = y[i] + h / 6 * (k1[i] + k2[i]);
    muscle_rhs(m, w, t + h / 3, u, yt, k3, &v_guess);
    for (int i = 0; i < 2; ++i) yt[i] = y[i] + h / 8 * (k1[i] + 3 * k3[i]);
    muscle_rhs(m, w, t + h / 2, u, yt, k4, &v_guess);
    for (int i = 0; i < 2; ++i) yt[i] = y[i] + h / 2 * (k1[i] - 3 * k3[i] + 4 * k4[i]);
    muscle_rhs(m, w, t + h, u, yt, k5, &v_guess);
    double err = 0;
    double ynew[2];
    for (int i = 0; i < 2; ++i) {
      ynew[i] = y[i] + h / 6 * (k1[i] + 4 * k4[i] + k5[i]);
      const double e = std::abs(h / 30 * (2 * k1[i] - 9 * k3[i] + 8 * k4[i] - k5[i]));
      err = std::max(err, e / std::max(1.0, std::abs(ynew[i])));
    }
    ++steps;
    if (!std::isfinite(err) || !std::isfinite(ynew[0]) || !std::isfinite(ynew[1])) {
      // a stage left the muscle's domain (a fiber far from equilibrium, its velocity in the
      // thousands of m/s, sent beyond any length the curves cover): reject, as Simbody's
      // integrators reject a step whose derivatives fail, and retry with a tenth of the step
      h *= 0.1;
      continue;
    }
    const double ratio = err / accuracy;
    if (ratio <= 1 || h <= 1e-12) {
      t += h;
      y[0] = ynew[0];
      y[1] = ynew[1];
    }
    const double grow = ratio > 0 ? 0.9 * std::pow(ratio, -0.25) : 5.0;
    h = std::min(max_step, h * std::clamp(grow, 0.1, 5.0));
  }
  if (steps_out) *steps_out += steps;
  const double v_end = std::isnan(w.force_speed) ? w.speed(tend) : w.force_speed;
  return elastic_tendon_fiber(m, w.length(tend), v_end, y[0], y[1]).tendon_force;
}

double brent_root(const std::function<double(double)>& f, double ax, double bx, double tol, int* evaluations) {
  // OpenSim's RootSolver::solve for one component (Brent's zeroin)
  double a = ax, b = bx, fa = f(a), fb = f(b);
  int evals = 2;
  double c = a, fc = fa;
  for (int iter = 0; iter < 200; ++iter) {
    if ((fb > 0 && fc > 0) || (fb < 0 && fc < 0)) {
      c = a;
      fc = fa;
    }
    const double prev_step = b - a;
    if (std::abs(fc) < std::abs(fb)) {
      a = b;
      b = c;
      c = a;
      fa = fb;
      fb = fc;
      fc = fa;
    }
    const double tol_act = 2.0 * std::numeric_limits<double>::epsilon() * std::abs(b) + 0.5 * tol;
    double new_step = 0.5 * (c - b);
    if (std::abs(new_step) <= tol_act || fb == 0.0) break;
    if (std::abs(prev_step) >= tol_act && std::abs(fa) > std::abs(fb)) {
      double p, q;
      const double cb = c - b;
      if (a == c) {
        const double t1 = fb / fa;
        p = cb * t1;
        q = 1.0 - t1;
      } else {
        const double qq = fa / fc, t1 = fb / fc, t2 = fb / fa;
        p = t2 * (cb * qq * (qq - t1) - (b - a) * (t1 - 1.0));
        q = (qq - 1.0) * (t1 - 1.0) * (t2 - 1.0);
      }
      if (p > 0) q = -q;
      else p = -p;
      if (p < (0.75 * cb * q - 0.5 * std::abs(tol_act * q)) && p < std::abs(0.5 * prev_step * q)) new_step = p / q;
    }
    if (std::abs(new_step) < tol_act) new_step = new_step > 0 ? tol_act : -tol_act;
    a = b;
    fa = fb;
    b += new_step;
    fb = f(b);
    ++evals;
  }
  if (evaluations) *evaluations += evals;
  return b;
}

double muscle_control_for_force(const std::function<double(double)>& force, double target, double force_at_min,
                                double xmin, double xmax, double tol, int* evaluations) {
  if (force_at_min == 0.0 && target < kSlackTendonTargetForce) target = kSlackTendonTargetForce;
  return brent_root([&](double x) { return force(x) - target; }, xmin, xmax, tol, evaluations);
}

// ---- the CMC run ------------------------------------------------------------------------------

namespace {

constexpr double kMinCmcControl = 0.02;   // CMC.cpp MIN_CMC_CONTROL_VALUE
constexpr double kMaxCmcControl = 1.0;    // MAX_CMC_CONTROL_VALUE
constexpr double kMaxRraControl = 10000;  // MAX_CONTROLS_FOR_RRA

// min ½ xᵀ H x + gᵀ x, lo <= x <= hi (H positive definite), by projected Newton steps (Bertsekas):
// fix the variables at bounds whose gradient pushes outward, Newton on the rest, the step
// projected on the box and halved until the objective decreases; repeat until nothing moves.
Eigen::VectorXd box_qp(const Eigen::MatrixXd& H, const Eigen::VectorXd& g, const Eigen::VectorXd& lo,
                       const Eigen::VectorXd& hi) {
  const Eigen::Index n = g.size();
  Eigen::VectorXd x = (-g).cwiseQuotient(H.diagonal()).cwiseMax(lo).cwiseMin(hi);
  for (int it = 0; it < 100; ++it) {
    const Eigen::VectorXd grad = H * x + g;
    std::vector<Eigen::Index> fr;
    for (Eigen::Index i = 0; i < n; ++i) {
      const bool at_lo = x[i] <= lo[i] && grad[i] > 0, at_hi = x[i] >= hi[i] && grad[i] < 0;
      if (!at_lo && !at_hi) fr.push_back(i);
    }
    Eigen::VectorXd xn = x;
    if (!fr.empty()) {
      const Eigen::Index m = static_cast<Eigen::Index>(fr.size());
      Eigen::MatrixXd Hf(m, m);
      Eigen::VectorXd rf(m);
      for (Eigen::Index a = 0; a < m; ++a) {
        rf[a] = grad[fr[a]];
        for (Eigen::Index b = 0; b < m; ++b) Hf(a, b) = H(fr[a], fr[b]);
      }
      const Eigen::VectorXd d = Hf.ldlt().solve(-rf);
      // the projected Newton path clamp(x + α d), α halved until the objective decreases
      auto objective = [&](const Eigen::VectorXd& v) { return 0.5 * v.dot(H * v) + g.dot(v); };
      const double f0 = objective(x);
      for (double alpha = 1; alpha > 1e-10; alpha *= 0.5) {
        xn = x;
        for (Eigen::Index a = 0; a < m; ++a) xn[fr[a]] = std::clamp(x[fr[a]] + alpha * d[a], lo[fr[a]], hi[fr[a]]);
        if (objective(xn) <= f0) break;
      }
    }
    const double change = (xn - x).lpNorm<Eigen::Infinity>();
    x = xn;
    if (change <= 1e-14 * std::max(1.0, x.lpNorm<Eigen::Infinity>())) break;
  }
  return x;
}

// The fast target's exact QP  min xᵀx  s.t.  A x = b,  l <= x <= u  by Newton's method on its
// concave dual g(λ) (x(λ) = clamp(Aᵀλ / 2, l, u), ∇g = b − A x(λ), Hessian −½ A_F A_Fᵀ over the
// free variables) with an exact line search on the directional derivative dᵀ(b − A x(λ + α d)),
// which is monotone in α and free of the cancellation a comparison of dual values suffers when
// the columns of A differ by orders of magnitude (reserves of 1 N·m per unit beside muscles of
// kilonewtons). Returns false when the residual does not fall below `tol`.
bool dual_newton_qp(const Eigen::MatrixXd& A, const Eigen::VectorXd& b, const Eigen::VectorXd& lo,
                    const Eigen::VectorXd& hi, double tol, Eigen::VectorXd& x) {
  const Eigen::Index n = A.cols(), m = A.rows();
  Eigen::VectorXd lambda = Eigen::VectorXd::Zero(m);
  auto primal = [&](const Eigen::VectorXd& lam, Eigen::VectorXd& xo) {
    xo = (0.5 * (A.transpose() * lam)).cwiseMax(lo).cwiseMin(hi);
  };
  x.resize(n);
  primal(lambda, x);
  Eigen::VectorXd grad = b - A * x, xt(n);
  for (int it = 0; it < 200; ++it) {
    if (grad.lpNorm<Eigen::Infinity>() <= 1e-3 * tol) return true;
    const Eigen::VectorXd s = 0.5 * (A.transpose() * lambda);
    Eigen::MatrixXd H = Eigen::MatrixXd::Zero(m, m);
    for (Eigen::Index j = 0; j < n; ++j)
      if (s[j] > lo[j] && s[j] < hi[j]) H.noalias() += 0.5 * A.col(j) * A.col(j).transpose();
    const double eps = 1e-14 * std::max(H.trace(), 1e-300);
    H.diagonal().array() += eps;
    Eigen::VectorXd d = H.ldlt().solve(grad);
    if (!d.allFinite() || d.dot(grad) <= 0) d = grad;  // steepest ascent
    auto slope = [&](double alpha) {
      primal(lambda + alpha * d, xt);
      return d.dot(b - A * xt);
    };
    double alpha = 1;
    if (slope(1.0) < 0) {
      // the maximum along d lies in (0, 1): bisection on the slope's sign
      double a0 = 0, a1 = 1;
      for (int k = 0; k < 60; ++k) {
        const double mid = 0.5 * (a0 + a1);
        if (slope(mid) >= 0) a0 = mid;
        else a1 = mid;
      }
      alpha = a0 > 0 ? a0 : a1 * 1e-3;
    } else {
      // beyond the Newton step the dual still rises: extend while it does
      while (alpha < 1e6 && slope(2 * alpha) >= 0) alpha *= 2;
    }
    lambda += alpha * d;
    primal(lambda, x);
    grad = b - A * x;
  }
  return grad.lpNorm<Eigen::Infinity>() <= tol;
}

// ---- ActuatorForceTargetFast as OpenSim solves it ---------------------------------------------
//
// Ipopt on the forces f: objective Σ f_j² / F_j² (its gradient plus the state tasks' term),
// the linear constraints w (q̈* − q̈(f)) = 0, L-BFGS Hessian (limited-memory, history 500),
// convergence and constraint tolerances 1e-4, adaptive μ, obj_scaling_factor 1,
// nlp_scaling_max_gradient 100, started from the previous window's forces and multipliers
// (CMCTool's settings of SimTK::Optimizer's InteriorPoint), μ's floor and the warm start's push
// as in the Ipopt Simbody bundles (add_simtk_ipopt_options). Its loose optimum, not the exact
// one, is what OpenSim's results carry: on arm26 its BICshort stays below the optimum until
// 0.53 s, then catches up within a window, as the standard's does. Ipopt's iterations on this
// quadratic program run in process (solvers/simtk_ipopt_qp.hpp: the Ipopt Simbody bundles step
// for step, to round-off); a window where they leave the path followed there goes to Debian's
// Ipopt itself, opened with dlopen as static optimization opens it (solvers/ipopt_library.hpp).

struct Runner {
  const CmcProblem& P;
  const CmcOptions& O;
  const Model& model;
  int nq = 0, na = 0, nm = 0;
  StaticOptimizationModel so;
  std::vector<int> muscle_of_actuator;  // -1 for non-muscles
  std::vector<int> actuator_of_muscle;
  std::vector<MuscleModel> mm;          // per muscle
  Eigen::VectorXd xmin_default, xmax_default;
  std::vector<int> free_index;          // per coordinate: its row among the free ones, -1
  Workspace ws;
  PathState path;
  Eigen::VectorXd col;
  std::vector<Vec6> fext;
  CmcResult R;
  std::chrono::steady_clock::time_point start;

  // OpenSim's Ipopt on the fast target: the previous window's forces and multipliers
  Eigen::VectorXd f_prev, mult_g, mult_lo, mult_hi;
  bool ipopt_warm = false;

  // controls of the current window
  Eigen::VectorXd x_now, x_prev;
  double win_t0 = 0, win_t1 = 0;

  Runner(const CmcProblem& p, const CmcOptions& o)
      : P(p), O(o), model(*p.model), so(make_static_optimization_model(*p.model, true)), ws(*p.model) {
    nq = model.nq();
    na = static_cast<int>(so.actuators.size());
    muscle_of_actuator.assign(na, -1);
    for (int j = 0; j < na; ++j)
      if (so.is_muscle[j]) {
        const Force& f = model.forces[so.actuators[j]];
        if (so.muscles[j].kind == MuscleKind::DeGrooteFregly2016)
          throw InputError(model.file, f.line,
                           f.type + " '" + f.name +
                               "': CMC models Thelen2003Muscle and Millard2012EquilibriumMuscle only so far");
        muscle_of_actuator[j] = nm++;
        actuator_of_muscle.push_back(j);
        mm.push_back(millard_finalized(so.muscles[j]));
      }
    xmin_default.resize(na);
    xmax_default.resize(na);
    for (int j = 0; j < na; ++j) {
      const Force& f = model.forces[so.actuators[j]];
      double lo = f.min_control < -1e299 ? -kMaxRraControl : f.min_control;
      double hi = f.max_control > 1e299 ? kMaxRraControl : f.max_control;
      if (so.is_muscle[j]) {
        if (!f.properties.count("min_control")) lo = 0.01;  // the muscles' constructor default
        if (lo < kMinCmcControl) lo = kMinCmcControl;
        if (hi < kMaxCmcControl) hi = kMaxCmcControl;  // as CMC.cpp resets it
      }
      xmin_default[j] = lo;
      xmax_default[j] = hi;
    }
    free_index.assign(nq, -1);
    for (std::size_t r = 0; r < so.free_coordinates.size(); ++r) free_index[so.free_coordinates[r]] = static_cast<int>(r);
    col.resize(nq);
    fext.assign(model.nbodies(), Vec6::Zero());
    R.actuators = so.actuators;
    for (int j : so.actuators) R.actuator_names.push_back(model.forces[j].name);
    R.is_muscle = so.is_muscle;
    for (int i = 0; i < nq; ++i) {
      const Coordinate& c = model.coordinates[i];
      R.state_labels.push_back("/jointset/" + model.joints[c.joint].name + "/" + c.name + "/value");
    }
    for (int i = 0; i < nq; ++i) {
      const Coordinate& c = model.coordinates[i];
      R.state_labels.push_back("/jointset/" + model.joints[c.joint].name + "/" + c.name + "/speed");
    }
    for (int k = 0; k < nm; ++k) {
      const std::string& n = model.forces[so.actuators[actuator_of_muscle[k]]].name;
      R.state_labels.push_back("/forceset/" + n + "/activation");
      R.state_labels.push_back("/forceset/" + n + "/fiber_length");
    }
    x_now = x_prev = xmin_default;
    f_prev = Eigen::VectorXd::Zero(na);
  }

  // the fast target by OpenSim's Ipopt; false when Ipopt is unavailable or does not succeed
  bool solve_fast_ipopt(const Eigen::MatrixXd& A, const Eigen::VectorXd& b, const Eigen::VectorXd& w,
                        const Eigen::VectorXd& F, const Eigen::VectorXd& lo, const Eigen::VectorXd& hi,
                        const Eigen::VectorXd& linear, Eigen::VectorXd& f) {
    const Eigen::Index n = F.size(), m = A.rows();
    SimTKIpoptQp qp;
    qp.A = w.asDiagonal() * A * F.cwiseInverse().asDiagonal();
    qp.b = w.asDiagonal() * b;
    qp.q = F.cwiseProduct(F).cwiseInverse();
    qp.l = linear;
    qp.lower.resize(n);
    qp.upper.resize(n);
    for (Eigen::Index j = 0; j < n; ++j) {
      qp.lower[j] = std::min(lo[j] * F[j], hi[j] * F[j]);
      qp.upper[j] = std::max(lo[j] * F[j], hi[j] * F[j]);
    }
    // CMCTool's settings of SimTK::Optimizer (ipopt_library.hpp)
    SimTKIpoptSettings simtk;
    simtk.tolerance = O.optimizer_tolerance;
    simtk.max_iterations = O.optimizer_max_iterations;
    simtk.max_gradient = 100;
    simtk.warm_start = ipopt_warm && mult_lo.size() == n && mult_g.size() == m;
    Eigen::VectorXd x = f_prev.size() == n ? f_prev : Eigen::VectorXd::Zero(n);
    Eigen::VectorXd y = mult_g, zl = mult_lo, zu = mult_hi;
    if (O.fast_target_record) O.fast_target_record->push_back({qp, simtk, x, y, zl, zu});
    // Ipopt's iterations in process (simtk_ipopt_qp.hpp); Ipopt itself where they leave the
    // path followed there
    SimTKIpoptQpResult r = solve_simtk_ipopt_qp(qp, simtk, x, y, zl, zu);
    if (r.status == SimTKIpoptQpResult::Status::Unsupported) {  // x, y, zl, zu as they were
      ++R.fast_target_by_ipopt;
      r = solve_simtk_qp_by_ipopt(qp, simtk, x, y, zl, zu);
    } else {
      ++R.fast_target_in_process;
    }
    if (r.status != SimTKIpoptQpResult::Status::Solved || !x.allFinite()) return false;
    f = x;
    mult_g = y;
    mult_lo = zl;
    mult_hi = zu;
    ipopt_warm = true;
    return true;
  }

  int ny() const { return 2 * nq + 2 * nm; }
  // a Millard muscle with ignore_tendon_compliance: its fiber-length slot is no state
  bool rigid_tendon(int k) const { return mm[k].kind == MuscleKind::Millard2012 && mm[k].ignore_tendon_compliance; }

  void desired(double t, Eigen::VectorXd& q, Eigen::VectorXd& u) const {
    q.resize(nq);
    u.resize(nq);
    for (int i = 0; i < nq; ++i) {
      q[i] = P.q_desired[i] ? P.q_desired[i]->value(t) : model.coordinates[i].default_value;
      u[i] = P.u_desired[i] ? P.u_desired[i]->value(t) : 0.0;
    }
  }

  // musculotendon lengths and lengthening speeds at (q, u) (and at (q, u2) into V2 when given)
  void muscle_lengths(const Eigen::VectorXd& q, const Eigen::VectorXd& u, Eigen::VectorXd& L, Eigen::VectorXd& V,
                      const Eigen::VectorXd* u2 = nullptr, Eigen::VectorXd* V2 = nullptr) {
    forward_kinematics(model, ws, q);
    compute_ground_subspaces(model, ws, q);
    L.resize(nm);
    V.resize(nm);
    if (V2) V2->resize(nm);
    for (int k = 0; k < nm; ++k) {
      const Force& f = model.forces[so.actuators[actuator_of_muscle[k]]];
      compute_path(model, ws, q, f.path, path);
      path_tension_jacobian(model, ws, q, f.path, path, col);
      L[k] = path.length;
      V[k] = col.dot(u);
      if (u2 && V2) (*V2)[k] = col.dot(*u2);
    }
  }

  bool over_budget() const {
    return O.time_budget_s > 0 &&
           std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count() > O.time_budget_s;
  }

  // muscle states held (or along the window's kinematics) under constant controls x
  void settle(Eigen::VectorXd& y, const std::vector<MuscleWindow>& w, const Eigen::VectorXd& x) {
    for (int k = 0; k < nm; ++k) {
      double ym[2] = {y[2 * nq + 2 * k], y[2 * nq + 2 * k + 1]};
      predict_muscle_force(mm[k], w[k], x[actuator_of_muscle[k]], ym, O.predictor_accuracy, O.predictor_max_step);
      y[2 * nq + 2 * k] = ym[0];
      y[2 * nq + 2 * k + 1] = ym[1];
    }
  }

  std::vector<MuscleWindow> held_windows(double t, double dt, const Eigen::VectorXd& q, const Eigen::VectorXd& u) {
    Eigen::VectorXd L, V;
    muscle_lengths(q, u, L, V);
    std::vector<MuscleWindow> w(nm);
    for (int k = 0; k < nm; ++k) w[k] = {t, t + dt, L[k], 0.0, L[k], 0.0};
    return w;
  }

  struct Window {
    double t0 = 0, t1 = 0;
    Eigen::VectorXd q1, u1;  // predicted kinematics at t1
    std::vector<MuscleWindow> mw;
  };

  Window make_window(double t, double T, const Eigen::VectorXd& y) {
    Window W;
    W.t0 = t;
    W.t1 = t + T;
    Eigen::VectorXd qd0, ud0, qd1, ud1;
    desired(t, qd0, ud0);
    desired(W.t1, qd1, ud1);
    const Eigen::VectorXd q = y.head(nq), u = y.segment(nq, nq);
    W.q1 = qd1 + (q - qd0);
    W.u1 = ud1 + (u - ud0);
    // the lengths along q_exp(t') + δq: their rate is ∂L/∂q · q̇_exp(t') (δq is constant); the
    // predictor state's speed at t1, q̇_exp(t1) + δq̇, only for a rigid tendon's force
    Eigen::VectorXd L0, V0, L1, V1, Vs;
    muscle_lengths(q, ud0, L0, V0);
    muscle_lengths(W.q1, ud1, L1, V1, &W.u1, &Vs);
    W.mw.resize(nm);
    for (int k = 0; k < nm; ++k) {
      W.mw[k] = {W.t0, W.t1, L0[k], V0[k], L1[k], V1[k]};
      W.mw[k].force_speed = Vs[k];
    }
    return W;
  }

  // the force of actuator j at the window's end under control x held over the window
  double predicted_force(const Window& W, const Eigen::VectorXd& y, int j, double x, double* state_out = nullptr) {
    const int k = muscle_of_actuator[j];
    if (k < 0) return x * model.forces[so.actuators[j]].optimal_force;
    double ym[2] = {y[2 * nq + 2 * k], y[2 * nq + 2 * k + 1]};
    const double f = predict_muscle_force(mm[k], W.mw[k], x, ym, O.predictor_accuracy, O.predictor_max_step);
    if (state_out) {
      state_out[0] = ym[0];
      state_out[1] = ym[1];
    }
    return f;
  }

  // CMC::computeControls over [t, t + T] from state y; false when the window was infeasible
  // (the controls are then the relaxed solution's), with the reason in `why`
  bool compute_controls(double t, double T, const Eigen::VectorXd& y, Eigen::VectorXd& x, std::string& why) {
    Window W = make_window(t, T, y);
    const Eigen::VectorXd q = y.head(nq), u = y.segment(nq, nq);
    Eigen::VectorXd qd0, ud0;
    desired(t, qd0, ud0);

    // position errors and desired accelerations of the tracked coordinates
    const int nt = static_cast<int>(P.joint_tasks.size());
    Eigen::VectorXd perr(nt), a_des(nt);
    for (int k = 0; k < nt; ++k) {
      const CmcJointTask& task = P.joint_tasks[k];
      const int c = task.coordinate;
      perr[k] = qd0[c] - q[c];
      const double udd = P.udot_desired[c] ? P.udot_desired[c]->value(W.t1) : 0.0;
      a_des[k] = task.ka * udd + task.kv * (ud0[c] - u[c]) + task.kp * perr[k];
    }
    {
      const Eigen::Index r = R.error_time.size();
      R.error_time.conservativeResize(r + 1);
      R.error_time[r] = t;
      R.position_errors.conservativeResize(r + 1, nt);
      R.position_errors.row(r) = perr.transpose();
    }

    // control bounds and the force bounds they give
    Eigen::VectorXd xmin = xmin_default, xmax = xmax_default;
    if (P.control_bounds) P.control_bounds(t, xmin, xmax);
    Eigen::VectorXd fmin(na), fmax(na);
    std::vector<std::array<double, 2>> state_at_max(na);
    for (int j = 0; j < na; ++j) {
      fmin[j] = predicted_force(W, y, j, xmin[j]);
      fmax[j] = predicted_force(W, y, j, xmax[j], state_at_max[j].data());
    }
    for (int j = 0; j < na; ++j)
      if (fmax[j] - fmin[j] < 1.0) {
        xmax[j] = xmin[j];  // as CMC: a muscle that cannot change its force takes its least control
        fmax[j] = fmin[j];
      }

    // the optimization target at the window's end: accelerations linear in the forces
    forward_kinematics(model, ws, W.q1);
    compute_ground_subspaces(model, ws, W.q1);
    const int nf = static_cast<int>(so.free_coordinates.size());
    Eigen::MatrixXd G(nf, na);  // generalized forces per unit of x (x = f / F)
    Eigen::VectorXd F(na), S(na);
    for (int j = 0; j < na; ++j) {
      const Force& f = model.forces[so.actuators[j]];
      const int k = muscle_of_actuator[j];
      if (k >= 0) {
        compute_path(model, ws, W.q1, f.path, path);
        path_tension_jacobian(model, ws, W.q1, f.path, path, col);
        double Fj = rigid_tendon_fiber(mm[k], path.length, col.dot(W.u1), 1.0).active_force;
        if (std::abs(Fj) < 1e-12) Fj = 1e-12;
        F[j] = Fj;
        S[j] = f.max_isometric_force;
        col *= -Fj;
      } else {
        actuator_generalized_force(model, ws, f, col);  // per unit control = optimal force
        F[j] = f.optimal_force;
        S[j] = f.optimal_force;
      }
      for (int r = 0; r < nf; ++r) G(r, j) = col[so.free_coordinates[r]];
    }
    Eigen::VectorXd tau_passive = Eigen::VectorXd::Zero(nq);
    // (ws holds the poses and ground subspaces of q1, from above)
    for (int p : so.passive) add_passive_generalized_force(model, ws, model.forces[p], W.q1, W.u1, tau_passive);
    std::vector<Vec6>* fe = nullptr;
    if (P.loads) {
      for (auto& v : fext) v.setZero();
      P.loads(W.t1, ws, fext);
      fe = &fext;
    }
    const Eigen::VectorXd h = rnea(model, ws, W.q1, W.u1, Eigen::VectorXd::Zero(nq), fe) - tau_passive;
    const Eigen::MatrixXd& M = crba(model, ws, W.q1);
    Eigen::MatrixXd Mff(nf, nf);
    Eigen::VectorXd hf(nf);
    for (int a = 0; a < nf; ++a) {
      hf[a] = h[so.free_coordinates[a]];
      for (int b = 0; b < nf; ++b) Mff(a, b) = M(so.free_coordinates[a], so.free_coordinates[b]);
    }
    const Eigen::LDLT<Eigen::MatrixXd> Mldlt(Mff);
    const Eigen::MatrixXd MinvG = Mldlt.solve(G);
    const Eigen::VectorXd Minvh = Mldlt.solve(hf);
    // task rows: q̈_k = (M⁻¹G x − M⁻¹h)_k = q̈*_k
    Eigen::MatrixXd A(nt, na);
    Eigen::VectorXd b(nt);
    for (int k = 0; k < nt; ++k) {
      const int r = free_index[P.joint_tasks[k].coordinate];
      if (r < 0) throw InputError(model.file, 0, "CMC task '" + P.joint_tasks[k].name + "' tracks a locked coordinate");
      A.row(k) = MinvG.row(r);
      b[k] = a_des[k] + Minvh[r];
    }
    Eigen::VectorXd lo(na), hi(na);
    for (int j = 0; j < na; ++j) {
      lo[j] = std::min(fmin[j], fmax[j]) / F[j];
      hi[j] = std::max(fmin[j], fmax[j]) / F[j];
      if (F[j] < 0) std::swap(lo[j], hi[j]);
    }
    // MuscleStateTrackingTask: OpenSim's gradient term -2 w (a_target − a) on the muscle's force,
    // a at the window's end as the last predictor run (maximum control) left it
    Eigen::VectorXd shift = Eigen::VectorXd::Zero(na);
    for (const CmcActivationTask& task : P.activation_tasks) {
      const int j = task.actuator;
      const double err = task.target->value(W.t1) - state_at_max[j][0];
      shift[j] += err * task.weight * F[j];  // min Σ x² − 2 err w F x_j: x_j pulled toward this
    }

    bool feasible = true;
    Eigen::VectorXd xs;
    bool solved = false;
    if (O.use_fast_target && O.fast_solver == CmcOptions::FastSolver::OpenSimIpopt) {
      Eigen::VectorXd w(nt), linear(na), f;
      for (int k = 0; k < nt; ++k) w[k] = P.joint_tasks[k].weight;
      for (int j = 0; j < na; ++j) linear[j] = -2 * shift[j] / F[j];  // −2 w err on the task's muscle
      if (solve_fast_ipopt(A, b, w, F, lo, hi, linear, f)) {
        xs = f.cwiseQuotient(F);
        solved = true;
      }
    }
    if (solved) {
    } else if (O.use_fast_target) {
      StaticOptimizationProblem qp;
      qp.A = A;
      qp.b = b - A * shift;
      qp.lower = lo - shift;
      qp.upper = hi - shift;
      const double tol = 1e-6 * std::max(1.0, b.lpNorm<Eigen::Infinity>());
      StaticOptimizationFrameResult r = solve_static_optimization_qp(qp, tol, 500);
      xs = r.x + shift;
      if (!r.ok()) {
        // the damped dual Newton stalls on badly scaled windows (the gait models' reserves):
        // the exact line search's Newton then
        Eigen::VectorXd xq;
        if (dual_newton_qp(qp.A, qp.b, qp.lower, qp.upper, tol, xq)) {
          xs = xq + shift;
          r.status = StaticOptimizationFrameResult::Status::Success;
        }
      }
      if (!r.ok() && O.fast_solver == CmcOptions::FastSolver::ExactQP) {
        // and should that fail too, OpenSim's own solver
        Eigen::VectorXd w(nt), linear(na), f;
        for (int k = 0; k < nt; ++k) w[k] = P.joint_tasks[k].weight;
        for (int j = 0; j < na; ++j) linear[j] = -2 * shift[j] / F[j];
        if (solve_fast_ipopt(A, b, w, F, lo, hi, linear, f)) {
          xs = f.cwiseQuotient(F);
          r.status = StaticOptimizationFrameResult::Status::Success;
        }
      }
      if (!r.ok()) {
        feasible = false;
        why = "the desired accelerations are out of reach within the force bounds (" + r.message + ")";
        if (!O.stop_on_infeasible) {
          // relax the bounds of the actuators that are not muscles (reserves, residuals)
          for (int relax = 0; relax < 6 && !r.ok(); ++relax) {
            for (int j = 0; j < na; ++j)
              if (muscle_of_actuator[j] < 0) {
                qp.lower[j] = qp.lower[j] * 10 - 1;
                qp.upper[j] = qp.upper[j] * 10 + 1;
                xmin[j] = std::min(xmin[j], qp.lower[j] * F[j] / model.forces[so.actuators[j]].optimal_force);
                xmax[j] = std::max(xmax[j], qp.upper[j] * F[j] / model.forces[so.actuators[j]].optimal_force);
              }
            r = solve_static_optimization_qp(qp, tol, 500);
          }
          xs = r.x + shift;
        }
      }
    } else {
      // min Σ w_k (A_k x − b_k)² + Σ (F_j x_j / S_j)²  within the bounds
      Eigen::VectorXd w(nt);
      for (int k = 0; k < nt; ++k) w[k] = P.joint_tasks[k].weight;
      Eigen::MatrixXd H = 2 * A.transpose() * w.asDiagonal() * A;
      Eigen::VectorXd g = -2 * A.transpose() * w.asDiagonal() * b;
      for (int j = 0; j < na; ++j) H(j, j) += 2 * (F[j] / S[j]) * (F[j] / S[j]);
      g -= 2 * shift;
      xs = box_qp(H, g, lo, hi);
    }
    const Eigen::VectorXd f_star = xs.cwiseProduct(F);
    f_prev = f_star;  // OpenSim's optimizer starts the next window from these forces

    // excitations: the control whose predicted force at the window's end is f* (a muscle
    // whose tendon is slack at the window's end under its least control: the control that
    // just takes up the slack, as OpenSim's interior-point optimum does; muscle_control_for_force)
    x.resize(na);
    for (int j = 0; j < na; ++j) {
      if (xmax[j] == xmin[j]) {
        x[j] = xmin[j];
        continue;
      }
      auto force = [&](double xc) { return predicted_force(W, y, j, xc); };
      if (muscle_of_actuator[j] >= 0)
        x[j] = muscle_control_for_force(force, f_star[j], fmin[j], xmin[j], xmax[j], O.root_tolerance);
      else
        x[j] = brent_root([&](double xc) { return force(xc) - f_star[j]; }, xmin[j], xmax[j], O.root_tolerance);
    }
    return feasible;
  }

  // ---- the simulation over one window ----

  double control_at(int j, double t) const {
    if (muscle_of_actuator[j] >= 0) return x_now[j];
    const double h = win_t1 - win_t0;
    const double s = h > 0 ? std::clamp((t - win_t0) / h, 0.0, 1.0) : 1.0;
    return x_prev[j] + s * (x_now[j] - x_prev[j]);
  }

  // what depends on q alone, kept for the last q (CVODE's difference-quotient Jacobian
  // perturbs one state at a time: only the q columns need new paths)
  struct QCache {
    Eigen::VectorXd q;
    Eigen::VectorXd L;      // per muscle: musculotendon length
    Eigen::MatrixXd J;      // nq x muscles: the path's tension Jacobian (path_tension_jacobian)
    Eigen::MatrixXd unit;   // nq x actuators: generalized force per unit control (non-muscles)
    Eigen::MatrixXd Mff;    // free-coordinate mass matrix
    Eigen::LDLT<Eigen::MatrixXd> Mldlt;
  } qc;

  void update_q_cache(const Eigen::VectorXd& q) {
    if (qc.q.size() == q.size() && qc.q == q) return;
    qc.q = q;
    forward_kinematics(model, ws, q);
    compute_ground_subspaces(model, ws, q);
    qc.L.resize(nm);
    qc.J.resize(nq, nm);
    qc.unit = Eigen::MatrixXd::Zero(nq, na);
    for (int j = 0; j < na; ++j) {
      const Force& f = model.forces[so.actuators[j]];
      const int k = muscle_of_actuator[j];
      if (k >= 0) {
        compute_path(model, ws, q, f.path, path);
        path_tension_jacobian(model, ws, q, f.path, path, col);
        qc.L[k] = path.length;
        qc.J.col(k) = col;
      } else {
        actuator_generalized_force(model, ws, f, col);
        qc.unit.col(j) = col;
      }
    }
    const Eigen::MatrixXd& M = crba(model, ws, q);
    const int nf = static_cast<int>(so.free_coordinates.size());
    qc.Mff.resize(nf, nf);
    for (int a = 0; a < nf; ++a)
      for (int b = 0; b < nf; ++b) qc.Mff(a, b) = M(so.free_coordinates[a], so.free_coordinates[b]);
    qc.Mldlt.compute(qc.Mff);
  }

  Eigen::VectorXd tau_, h_, qdd_f_, rf_;
  std::vector<double> v_guess_sim;  // per muscle: the last damped fiber velocity (Newton's start)
  void rhs(double t, const Eigen::VectorXd& y, Eigen::VectorXd& ydot, Eigen::VectorXd* actuation = nullptr) {
    const Eigen::VectorXd q = y.head(nq), u = y.segment(nq, nq);
    ydot.resize(ny());
    update_q_cache(q);
    tau_ = Eigen::VectorXd::Zero(nq);
    if (actuation) actuation->resize(na);
    for (int j = 0; j < na; ++j) {
      const int k = muscle_of_actuator[j];
      const double xj = control_at(j, t);
      if (k >= 0) {
        const double a = y[2 * nq + 2 * k], l = y[2 * nq + 2 * k + 1];
        const double v = mm[k].ignore_tendon_compliance ? qc.J.col(k).dot(u) : 0.0;
        if (static_cast<int>(v_guess_sim.size()) != nm) v_guess_sim.assign(nm, std::numeric_limits<double>::quiet_NaN());
        const ElasticTendonFiber fib = elastic_tendon_fiber(mm[k], qc.L[k], v, a, l, &v_guess_sim[k]);
        tau_ -= fib.tendon_force * qc.J.col(k);
        ydot[2 * nq + 2 * k] = activation_rate(mm[k], xj, a);
        ydot[2 * nq + 2 * k + 1] = rigid_tendon(k) ? 0.0 : fib.fiber_velocity;
        if (actuation) (*actuation)[j] = fib.tendon_force;
      } else {
        tau_ += xj * qc.unit.col(j);
        if (actuation) (*actuation)[j] = xj * model.forces[so.actuators[j]].optimal_force;
      }
    }
    if (!so.passive.empty()) {
      // ws may hold another configuration's poses (update_q_cache keeps its results only)
      forward_kinematics(model, ws, q);
      compute_ground_subspaces(model, ws, q);
      for (int p : so.passive) add_passive_generalized_force(model, ws, model.forces[p], q, u, tau_);
    }
    std::vector<Vec6>* fe = nullptr;
    if (P.loads) {
      forward_kinematics(model, ws, q);
      for (auto& v : fext) v.setZero();
      P.loads(t, ws, fext);
      fe = &fext;
    }
    h_ = rnea(model, ws, q, u, Eigen::VectorXd::Zero(nq), fe);
    const int nf = static_cast<int>(so.free_coordinates.size());
    rf_.resize(nf);
    for (int a = 0; a < nf; ++a) rf_[a] = tau_[so.free_coordinates[a]] - h_[so.free_coordinates[a]];
    qdd_f_ = qc.Mldlt.solve(rf_);
    ydot.head(nq) = u;
    ydot.segment(nq, nq).setZero();
    for (int a = 0; a < nf; ++a) ydot[nq + so.free_coordinates[a]] = qdd_f_[a];
  }

  // the rows recorded so far (put into R's matrices once, at the end: growing a matrix row by
  // row copies it every time)
  std::vector<double> rec_t;
  std::vector<Eigen::VectorXd> rec_y, rec_x, rec_f;

  void record(double t, const Eigen::VectorXd& y) {
    rec_t.push_back(t);
    rec_y.push_back(y);
    Eigen::VectorXd ydot, act;
    rhs(t, y, ydot, &act);
    Eigen::VectorXd ctl(na);
    for (int j = 0; j < na; ++j) ctl[j] = control_at(j, t);
    rec_x.push_back(ctl);
    rec_f.push_back(act);
  }

  void finish_records() {
    const Eigen::Index n = static_cast<Eigen::Index>(rec_t.size());
    R.state_time = Eigen::Map<const Eigen::VectorXd>(rec_t.data(), n);
    R.control_time = R.state_time;
    R.force_time = R.state_time;
    R.states.resize(n, ny());
    R.controls.resize(n, na);
    R.forces.resize(n, na);
    for (Eigen::Index r = 0; r < n; ++r) {
      R.states.row(r) = rec_y[r].transpose();
      R.controls.row(r) = rec_x[r].transpose();
      R.forces.row(r) = rec_f[r].transpose();
    }
  }

  void fail(double t, const std::string& why) { R.failures.push_back({t, why}); }

  void run() {
    start = std::chrono::steady_clock::now();
    if (static_cast<int>(P.q_desired.size()) != nq || static_cast<int>(P.u_desired.size()) != nq ||
        static_cast<int>(P.udot_desired.size()) != nq)
      throw std::invalid_argument("CmcProblem: desired functions must be given per model coordinate");
    double ti = P.initial_time;
    const double T = O.time_window;

    // initial state: desired kinematics, default activations, fibers in equilibrium at the
    // model's default pose (CMCTool::run equilibrates the muscles right after initSystem, before
    // it sets the coordinates to the desired kinematics at t0; the settling below forgets that
    // pose except for a slack muscle, whose fiber only creeps toward its minimum length)
    Eigen::VectorXd y(ny());
    {
      Eigen::VectorXd q0, u0, L, V;
      desired(ti, q0, u0);
      y.head(nq) = q0;
      y.segment(nq, nq) = u0;
      Eigen::VectorXd q_default = model.default_q(), u_default(nq);
      for (int i = 0; i < nq; ++i) u_default[i] = model.coordinates[i].default_speed;
      for (const CoordinateCoupler& c : model.couplers)
        if (c.enabled && c.function && c.dependent >= 0 && c.independent.size() == 1)
          q_default[c.dependent] = c.scale_factor * c.function->value(q_default[c.independent[0]]);
      muscle_lengths(q_default, u_default, L, V);
      for (int k = 0; k < nm; ++k) {
        const Force& f = model.forces[so.actuators[actuator_of_muscle[k]]];
        const auto it = f.properties.find("default_activation");
        double a0 = 0.05;
        if (it != f.properties.end()) a0 = std::atof(it->second.c_str());
        y[2 * nq + 2 * k] = a0;
        const auto lit = f.properties.find("default_fiber_length");
        double l0 = lit != f.properties.end() ? std::atof(lit->second.c_str()) : mm[k].optimal_fiber_length;
        if (O.equilibrate_muscles || rigid_tendon(k)) l0 = equilibrium_fiber_length(mm[k], L[k], a0);
        y[2 * nq + 2 * k + 1] = l0;
      }
    }

    // CMC::computeInitialStates
    std::string why;
    if (nm > 0) {
      const Eigen::VectorXd q0 = y.head(nq), u0 = y.segment(nq, nq);
      const Eigen::VectorXd x001 = Eigen::VectorXd::Constant(na, 0.01);
      const auto held = held_windows(ti, 0.2, q0, u0);
      settle(y, held, x001);
      settle(y, held, x001);
      const double T0 = 0.030;
      Eigen::VectorXd xi;
      for (int i = 0; i < 2; ++i) {
        if (!compute_controls(ti, T0, y, xi, why)) fail(ti, why);
        if (i < 1) {
          settle(y, held, xi);
          y.head(nq) = q0;
          y.segment(nq, nq) = u0;
        }
      }
      const Window W = make_window(ti, T0, y);
      settle(y, W.mw, xi);
      y.head(nq) = W.q1;
      y.segment(nq, nq) = W.u1;
      ti += T0;
      x_prev = x_now = xi;
    } else {
      Eigen::VectorXd xi;
      if (!compute_controls(ti, 1e-8, y, xi, why)) fail(ti, why);
      x_prev = x_now = xi;
    }

    // the window loop
    CvodeIntegrator::Options io;
    io.relative_tolerance = O.integrator_tolerance;
    io.absolute_tolerance = O.integrator_tolerance * 1e-1;
    io.max_step = O.max_step;
    io.min_step = O.min_step;
    io.max_steps = O.max_steps;
    CvodeIntegrator integ(ny(), [this](double t, const Eigen::VectorXd& yy, Eigen::VectorXd& yd) { rhs(t, yy, yd); }, io);
    const double t_final = P.final_time - T - 1e-12;
    double t = ti;
    win_t0 = win_t1 = t;
    record(t, y);
    while (t < t_final - 1e-10) {
      if (over_budget()) {
        R.status = CmcResult::Status::Stopped;
        R.message = "the time budget of " + std::to_string(O.time_budget_s) + " s ran out at t = " + std::to_string(t);
        fail(t, R.message);
        break;
      }
      const double t1 = std::min(t + T, t_final);
      const CmcOptions::WindowHooks& hooks = O.window_hooks;
      if (hooks.start) hooks.start(t, y, R);
      Eigen::VectorXd x;
      const bool feasible = compute_controls(t, T, y, x, why);
      if (hooks.controls) hooks.controls(t, t1, x, R);
      if (!feasible) {
        fail(t, why);
        if (O.stop_on_infeasible) {
          R.status = CmcResult::Status::Stopped;
          R.message = "stopped at t = " + std::to_string(t) + ": " + why;
          break;
        }
      }
      x_prev = x_now;
      x_now = x;
      win_t0 = t;
      win_t1 = t + T;
      integ.reset(t, y);
      std::string msg;
      const bool ok = integ.advance(t1, [&](double ts, const Eigen::VectorXd& ys) { record(ts, ys); }, &msg,
                                    &R.integrator_steps);
      ++R.windows;
      if (!ok) {
        R.status = CmcResult::Status::Failure;
        R.message = msg;
        fail(integ.time(), msg);
        break;
      }
      y = integ.state();
      t = integ.time();
      if (hooks.end) hooks.end(t, y, R);
      if (!y.allFinite()) {
        R.status = CmcResult::Status::Failure;
        R.message = "the state is not finite at t = " + std::to_string(t);
        fail(t, R.message);
        break;
      }
    }
    finish_records();
    R.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  }
};

}  // namespace

CmcResult run_computed_muscle_control(const CmcProblem& problem, const CmcOptions& options) {
  const std::string why = options.validate();
  if (!why.empty()) throw std::invalid_argument("CmcOptions: " + why);
  if (!problem.model) throw std::invalid_argument("CmcProblem: no model");
  Runner r(problem, options);
  r.run();
  // rigid-tendon muscles have no fiber-length state: their columns go
  std::vector<int> keep;
  for (int c = 0; c < r.ny(); ++c) {
    const int k = c >= 2 * r.nq ? (c - 2 * r.nq) / 2 : -1;
    if (k >= 0 && (c - 2 * r.nq) % 2 == 1 && r.rigid_tendon(k)) continue;
    keep.push_back(c);
  }
  if (static_cast<int>(keep.size()) < r.ny()) {
    Eigen::MatrixXd states(r.R.states.rows(), static_cast<Eigen::Index>(keep.size()));
    std::vector<std::string> labels;
    for (std::size_t i = 0; i < keep.size(); ++i) {
      states.col(static_cast<Eigen::Index>(i)) = r.R.states.col(keep[i]);
      labels.push_back(r.R.state_labels[keep[i]]);
    }
    r.R.states = std::move(states);
    r.R.state_labels = std::move(labels);
  }
  return std::move(r.R);
}

}  // namespace cohort
