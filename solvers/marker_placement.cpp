#include "solvers/marker_placement.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "model/kinematics.hpp"
#include "model/workspace.hpp"

namespace cohort {

namespace {

// f(q) = ½ Σ w_i |p_i - x_i|² + ½ Σ w_j (q_j - r_j)² over the free coordinates, and its gradient
// (Simbody's Markers and QValue goals both carry the ½, which the stopping test sees)
class PoseObjective {
 public:
  PoseObjective(const Model& model, const std::vector<IKMarkerTask>& markers,
                const std::vector<IKCoordinateTask>& coords, const Eigen::VectorXd& targets, std::vector<int> free,
                Eigen::VectorXd base)
      : model_(model), markers_(markers), coords_(coords), targets_(targets), free_(std::move(free)),
        q_(std::move(base)), ws_(model), J_(3, model.nq()) {}

  double eval(const Eigen::VectorXd& x, Eigen::VectorXd& g) {
    for (std::size_t i = 0; i < free_.size(); ++i) q_[free_[i]] = x[i];
    forward_kinematics(model_, ws_, q_);
    compute_ground_subspaces(model_, ws_, q_);
    Eigen::VectorXd gq = Eigen::VectorXd::Zero(model_.nq());
    double f = 0;
    for (const auto& t : markers_) {
      const Vec3 x_G = targets_.segment<3>(3 * t.marker);
      if (!x_G.allFinite() || t.weight == 0) continue;
      const Marker& mk = model_.markers[t.marker];
      const Vec3 p = ws_.X_GB[mk.body].apply(mk.location);
      const Vec3 e = p - x_G;
      f += 0.5 * t.weight * e.squaredNorm();
      point_jacobian(model_, ws_, mk.body, p, J_);
      gq.noalias() += t.weight * J_.transpose() * e;
    }
    for (const auto& t : coords_) {
      const double d = q_[t.coordinate] - t.value;
      f += 0.5 * t.weight * d * d;
      gq[t.coordinate] += t.weight * d;
    }
    g.resize(static_cast<Eigen::Index>(free_.size()));
    for (std::size_t i = 0; i < free_.size(); ++i) g[i] = gq[free_[i]];
    return f;
  }
  const Eigen::VectorXd& q() const { return q_; }

 private:
  const Model& model_;
  const std::vector<IKMarkerTask>& markers_;
  const std::vector<IKCoordinateTask>& coords_;
  const Eigen::VectorXd& targets_;
  std::vector<int> free_;
  Eigen::VectorXd q_;
  Workspace ws_;
  Eigen::MatrixXd J_;
};

// Moré & Thuente's safeguarded cubic/quadratic step (MINPACK's mcstep, as in Simbody's lbfgs)
void more_thuente_step(double& stx, double& fx, double& dx, double& sty, double& fy, double& dy, double& stp,
                       double fp, double dp, bool& brackt, double stpmin, double stpmax) {
  const double sgnd = dp * (dx / std::abs(dx));
  double stpf = stp;
  bool bound = false;
  auto cubic_gamma = [](double theta, double a, double b, double s, bool clamp) {
    double v = (theta / s) * (theta / s) - (a / s) * (b / s);
    if (clamp) v = std::max(0.0, v);
    return s * std::sqrt(v);
  };
  if (fp > fx) {
    // higher function value: the minimum is bracketed
    bound = true;
    const double theta = (fx - fp) * 3 / (stp - stx) + dx + dp;
    const double s = std::max({std::abs(theta), std::abs(dx), std::abs(dp)});
    double gamma = cubic_gamma(theta, dx, dp, s, false);
    if (stp < stx) gamma = -gamma;
    const double p = gamma - dx + theta, q = gamma - dx + gamma + dp;
    const double stpc = stx + p / q * (stp - stx);
    const double stpq = stx + dx / ((fx - fp) / (stp - stx) + dx) / 2 * (stp - stx);
    stpf = std::abs(stpc - stx) < std::abs(stpq - stx) ? stpc : stpc + (stpq - stpc) / 2;
    brackt = true;
  } else if (sgnd < 0) {
    // derivatives of opposite sign: bracketed
    const double theta = (fx - fp) * 3 / (stp - stx) + dx + dp;
    const double s = std::max({std::abs(theta), std::abs(dx), std::abs(dp)});
    double gamma = cubic_gamma(theta, dx, dp, s, false);
    if (stp > stx) gamma = -gamma;
    const double p = gamma - dp + theta, q = gamma - dp + gamma + dx;
    const double stpc = stp + p / q * (stx - stp);
    const double stpq = stp + dp / (dp - dx) * (stx - stp);
    stpf = std::abs(stpc - stp) > std::abs(stpq - stp) ? stpc : stpq;
    brackt = true;
  } else if (std::abs(dp) < std::abs(dx)) {
    // same sign, derivative decreasing in magnitude
    bound = true;
    const double theta = (fx - fp) * 3 / (stp - stx) + dx + dp;
    const double s = std::max({std::abs(theta), std::abs(dx), std::abs(dp)});
    double gamma = cubic_gamma(theta, dx, dp, s, true);
    if (stp > stx) gamma = -gamma;
    const double p = gamma - dp + theta, q = gamma + (dx - dp) + gamma;
    const double r = p / q;
    double stpc;
    if (r < 0 && gamma != 0) stpc = stp + r * (stx - stp);
    else if (stp > stx) stpc = stpmax;
    else stpc = stpmin;
    const double stpq = stp + dp / (dp - dx) * (stx - stp);
    if (brackt) stpf = std::abs(stp - stpc) < std::abs(stp - stpq) ? stpc : stpq;
    else stpf = std::abs(stp - stpc) > std::abs(stp - stpq) ? stpc : stpq;
  } else {
    // same sign, derivative not decreasing
    if (brackt) {
      const double theta = (fp - fy) * 3 / (sty - stp) + dy + dp;
      const double s = std::max({std::abs(theta), std::abs(dy), std::abs(dp)});
      double gamma = cubic_gamma(theta, dy, dp, s, false);
      if (stp > sty) gamma = -gamma;
      const double p = gamma - dp + theta, q = gamma - dp + gamma + dy;
      stpf = stp + p / q * (sty - stp);
    } else {
      stpf = stp > stx ? stpmax : stpmin;
    }
  }
  // update the interval of uncertainty
  if (fp > fx) {
    sty = stp;
    fy = fp;
    dy = dp;
  } else {
    if (sgnd < 0) {
      sty = stx;
      fy = fx;
      dy = dx;
    }
    stx = stp;
    fx = fp;
    dx = dp;
  }
  stpf = std::clamp(stpf, stpmin, stpmax);
  stp = stpf;
  if (brackt && bound) {
    const double lim = stx + (sty - stx) * static_cast<double>(0.66f);
    stp = sty > stx ? std::min(lim, stp) : std::max(lim, stp);
  }
}

// Moré-Thuente line search along d from x (MINPACK's mcsrch with Simbody's constants); returns
// false when it fails
bool line_search(PoseObjective& obj, Eigen::VectorXd& x, double& f, Eigen::VectorXd& g, const Eigen::VectorXd& d,
                 double& stp) {
  const double ftol = 1e-4, gtol = 0.9, stpmin = 1e-20, stpmax = 1e20, xtrapf = 4;
  const double xtol = std::pow(std::numeric_limits<double>::epsilon(), 7.0 / 8.0);
  const int maxfev = 20;
  const double dginit = g.dot(d);
  if (dginit >= 0) return false;
  bool brackt = false, stage1 = true;
  const double finit = f, dgtest = ftol * dginit;
  double width = stpmax - stpmin, width1 = 2 * width;
  const Eigen::VectorXd x0 = x;
  double stx = 0, fx = finit, dgx = dginit, sty = 0, fy = finit, dgy = dginit;
  int nfev = 0;
  bool infoc_ok = true;
  while (true) {
    double stmin, stmax;
    if (brackt) {
      stmin = std::min(stx, sty);
      stmax = std::max(stx, sty);
    } else {
      stmin = stx;
      stmax = stp + xtrapf * (stp - stx);
    }
    stp = std::clamp(stp, stpmin, stpmax);
    if ((brackt && (stp <= stmin || stp >= stmax)) || nfev >= maxfev - 1 || !infoc_ok ||
        (brackt && stmax - stmin <= xtol * stmax))
      stp = stx;
    x = x0 + stp * d;
    f = obj.eval(x, g);
    ++nfev;
    const double dg = g.dot(d);
    const double ftest1 = finit + stp * dgtest;
    int info = 0;
    if ((brackt && (stp <= stmin || stp >= stmax)) || !infoc_ok) info = 6;
    if (stp == stpmax && f <= ftest1 && dg <= dgtest) info = 5;
    if (stp == stpmin && (f > ftest1 || dg >= dgtest)) info = 4;
    if (nfev >= maxfev) info = 3;
    if (brackt && stmax - stmin <= xtol * stmax) info = 2;
    if (f <= ftest1 && std::abs(dg) <= gtol * (-dginit)) info = 1;
    if (info != 0) return info == 1;
    if (stage1 && f <= ftest1 && dg >= std::min(ftol, gtol) * dginit) stage1 = false;
    if (stage1 && f <= fx && f > ftest1) {
      // the modified function
      double fm = f - stp * dgtest, fxm = fx - stx * dgtest, fym = fy - sty * dgtest;
      double dgm = dg - dgtest, dgxm = dgx - dgtest, dgym = dgy - dgtest;
      more_thuente_step(stx, fxm, dgxm, sty, fym, dgym, stp, fm, dgm, brackt, stmin, stmax);
      fx = fxm + stx * dgtest;
      fy = fym + sty * dgtest;
      dgx = dgxm + dgtest;
      dgy = dgym + dgtest;
    } else {
      more_thuente_step(stx, fx, dgx, sty, fy, dgy, stp, f, dg, brackt, stmin, stmax);
    }
    if (brackt) {
      if (std::abs(sty - stx) >= 0.66 * width1) stp = stx + (sty - stx) / 2;
      width1 = width;
      width = std::abs(sty - stx);
    }
  }
}

bool converged_by_gradient(const Eigen::VectorXd& x, const Eigen::VectorXd& g, double f, double eps) {
  const double fscale = 1 / std::max(0.1, std::abs(f));
  for (Eigen::Index i = 0; i < x.size(); ++i)
    if (std::abs(g[i]) * fscale * std::max(1.0, std::abs(x[i])) > eps) return false;
  return true;
}

// Simbody's Assembler with no constraints: limited-memory BFGS (history 50) from q0
Eigen::VectorXd assemble_like_simbody(const Model& model, const std::vector<IKMarkerTask>& markers,
                                      const std::vector<IKCoordinateTask>& coords, const Eigen::VectorXd& targets,
                                      const Eigen::VectorXd& q0, double eps, int& iterations, bool& ok) {
  std::vector<int> free;
  for (int i = 0; i < model.nq(); ++i)
    if (!model.coordinates[i].locked) free.push_back(i);
  PoseObjective obj(model, markers, coords, targets, free, q0);
  const int n = static_cast<int>(free.size()), m = 50;
  Eigen::VectorXd x(n), g;
  for (int i = 0; i < n; ++i) x[i] = q0[free[i]];
  double f = obj.eval(x, g);
  iterations = 0;
  ok = true;
  if (n == 0 || converged_by_gradient(x, g, f, eps)) return obj.q();
  std::vector<Eigen::VectorXd> S, Y;
  std::vector<double> rho;
  Eigen::VectorXd d = -g;
  double stp = 1 / g.norm();
  for (iterations = 1; iterations <= 3000; ++iterations) {
    if (iterations > 1) {
      // two-loop recursion over the stored pairs, H0 = s'y / y'y of the latest
      const int k = static_cast<int>(S.size());
      Eigen::VectorXd q = -g;
      std::vector<double> alpha(k);
      for (int i = k - 1; i >= 0; --i) {
        alpha[i] = rho[i] * S[i].dot(q);
        q -= alpha[i] * Y[i];
      }
      q *= S.back().dot(Y.back()) / Y.back().dot(Y.back());
      for (int i = 0; i < k; ++i) {
        const double beta = rho[i] * Y[i].dot(q);
        q += (alpha[i] - beta) * S[i];
      }
      d = q;
      stp = 1;
    }
    const Eigen::VectorXd x_old = x, g_old = g;
    if (!line_search(obj, x, f, g, d, stp)) {
      ok = false;
      break;
    }
    S.push_back(x - x_old);
    Y.push_back(g - g_old);
    rho.push_back(1 / Y.back().dot(S.back()));
    if (static_cast<int>(S.size()) > m) {
      S.erase(S.begin());
      Y.erase(Y.begin());
      rho.erase(rho.begin());
    }
    if (converged_by_gradient(x, g, f, eps)) break;
  }
  obj.eval(x, g);
  return obj.q();
}

}  // namespace

MarkerPlacementResult place_markers(const Model& model, const std::vector<IKMarkerTask>& marker_tasks,
                                    const std::vector<IKCoordinateTask>& coordinate_tasks,
                                    const Eigen::VectorXd& pose_targets, const Eigen::VectorXd& marker_targets,
                                    const MarkerPlacementOptions& options, const Eigen::VectorXd& q_start) {
  if (const std::string e = options.validate(); !e.empty()) throw std::invalid_argument("MarkerPlacementOptions: " + e);
  const Eigen::Index n3 = 3 * static_cast<Eigen::Index>(model.markers.size());
  if (pose_targets.size() != n3 || marker_targets.size() != n3)
    throw std::invalid_argument("place_markers: targets need 3 values per model marker");
  if (q_start.size() != 0 && q_start.size() != model.nq())
    throw std::invalid_argument("place_markers: q_start needs one value per coordinate");
  const auto t0 = std::chrono::steady_clock::now();

  // the static pose: one IK frame, constraints enforced (MarkerPlacer's infinite weight)
  InverseKinematicsOptions io = options.ik;
  io.constraint_weight = std::numeric_limits<double>::infinity();
  InverseKinematicsSolver solver(model, marker_tasks, coordinate_tasks, io);
  const Eigen::MatrixXd frame = pose_targets.transpose();
  MarkerPlacementResult res;
  const bool constrained = !model.couplers.empty() || !model.point_constraints.empty();
  if (options.method == MarkerPlacementOptions::Method::opensim_assembler && !constrained) {
    int iterations = 0;
    bool ok = true;
    const Eigen::VectorXd q0 = q_start.size() ? q_start : model.default_q();
    res.q = assemble_like_simbody(model, marker_tasks, coordinate_tasks, pose_targets, q0,
                                  options.assembler_accuracy, iterations, ok);
    // the marker errors at that pose
    Workspace ws(model);
    forward_kinematics(model, ws, res.q);
    double sum = 0;
    for (const auto& t : marker_tasks) {
      const Vec3 x_G = pose_targets.segment<3>(3 * t.marker);
      if (!x_G.allFinite()) continue;
      const Marker& mk = model.markers[t.marker];
      const double e2 = (ws.X_GB[mk.body].apply(mk.location) - x_G).squaredNorm();
      sum += e2;
      res.pose.cost += t.weight * e2;
      ++res.pose.markers_used;
      if (std::sqrt(e2) > res.pose.max_error) {
        res.pose.max_error = std::sqrt(e2);
        res.pose.max_error_marker = t.marker;
      }
    }
    for (const auto& t : coordinate_tasks)
      res.pose.cost += t.weight * (res.q[t.coordinate] - t.value) * (res.q[t.coordinate] - t.value);
    res.pose.total_squared_error = sum;
    res.pose.rms_error = res.pose.markers_used ? std::sqrt(sum / res.pose.markers_used) : 0;
    res.pose.iterations = iterations;
    res.pose.converged = ok;
    if (!ok) {
      res.status = MarkerPlacementResult::Status::NotConverged;
      res.message = "the static pose's line search failed after " + std::to_string(iterations) + " iterations";
    }
  } else {
    const InverseKinematicsResult ik = solver.solve(frame, q_start);
    res.q = ik.q.row(0).transpose();
    res.pose = ik.frames[0];
    if (!res.pose.converged) {
      res.status = MarkerPlacementResult::Status::NotConverged;
      res.message = "the static pose did not converge (" + ik.message + ")";
    }
  }
  res.model = model;

  // every non-fixed marker onto its target, in its body frame
  if (options.move_markers) {
    Workspace ws(model);
    forward_kinematics(model, ws, res.q);
    for (int k = 0; k < static_cast<int>(model.markers.size()); ++k) {
      Marker& mk = res.model.markers[k];
      if (mk.fixed) continue;
      const Vec3 x_G = marker_targets.segment<3>(3 * k);
      if (!x_G.allFinite()) {
        res.not_moved.push_back(k);
        continue;
      }
      mk.location = ws.X_GB[mk.body].inverse().apply(x_G);
      res.moved.push_back(k);
    }
  }
  res.model.finalize();
  res.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return res;
}

}  // namespace cohort
