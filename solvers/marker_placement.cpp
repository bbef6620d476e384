#include "solvers/marker_placement.hpp"

#include <Eigen/Cholesky>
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
        q_(std::move(base)), ws_(model), gq_(model.nq()) {}

  double eval(const Eigen::VectorXd& x, Eigen::VectorXd& g) {
    for (std::size_t i = 0; i < free_.size(); ++i) q_[free_[i]] = x[i];
    forward_kinematics(model_, ws_, q_);
    compute_ground_subspaces(model_, ws_, q_);
    Eigen::VectorXd& gq = gq_;
    gq.setZero();
    double f = 0;
    for (const auto& t : markers_) {
      const Vec3 x_G = targets_.segment<3>(3 * t.marker);
      if (!x_G.allFinite() || t.weight == 0) continue;
      const Marker& mk = model_.markers[t.marker];
      const Vec3 p = ws_.X_GB[mk.body].apply(mk.location);
      const Vec3 e = p - x_G;
      f += 0.5 * t.weight * e.squaredNorm();
      // w Jᵀe over the marker's chain only: d p / d q_k = v_k + ω_k × p for the ancestors' q_k
      // (the dense Jacobian of point_jacobian is zero everywhere else)
      for (int body = mk.body; body > 0; body = model_.bodies[body].parent) {
        const Joint& jt = model_.joints[body];
        for (int k = jt.q_start; k < jt.q_start + jt.nq; ++k) {
          const Vec3 d = ws_.S_G.col(k).tail<3>() + ws_.S_G.col(k).head<3>().cross(p);
          gq[k] += t.weight * d.dot(e);
        }
      }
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
  Eigen::VectorXd gq_;  // the gradient over all coordinates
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

// ---- Simbody's bounded variant (SimTKmath/Optimizers/src/lbfgsb.cpp: L-BFGS-B 2.1 by Byrd, Lu,
// Nocedal and Zhu, with Simbody's scaled projected-gradient test), which Simbody's Optimizer
// (BestAvailable) runs as soon as the Assembler has restricted any free q (OpenSim restricts every
// clamped coordinate to its range). The compact limited-memory matrix B = θI - W M Wᵀ is formed
// densely here (the same BFGS matrix: the stored pairs applied in order to θI); n is small.

// MINPACK-2's dcstep (safeguarded cubic/quadratic step of Moré & Thuente), as in lbfgsb.cpp
void dcstep(double& stx, double& fx, double& dx, double& sty, double& fy, double& dy, double& stp, double fp,
            double dp, bool& brackt, double stpmin, double stpmax) {
  const double sgnd = dp * (dx / std::abs(dx));
  double stpf;
  if (fp > fx) {
    const double theta = (fx - fp) * 3 / (stp - stx) + dx + dp;
    const double s = std::max({std::abs(theta), std::abs(dx), std::abs(dp)});
    double gamma = s * std::sqrt((theta / s) * (theta / s) - dx / s * (dp / s));
    if (stp < stx) gamma = -gamma;
    const double p = gamma - dx + theta, q = gamma - dx + gamma + dp, r = p / q;
    const double stpc = stx + r * (stp - stx);
    const double stpq = stx + dx / ((fx - fp) / (stp - stx) + dx) / 2 * (stp - stx);
    stpf = std::abs(stpc - stx) < std::abs(stpq - stx) ? stpc : stpc + (stpq - stpc) / 2;
    brackt = true;
  } else if (sgnd < 0) {
    const double theta = (fx - fp) * 3 / (stp - stx) + dx + dp;
    const double s = std::max({std::abs(theta), std::abs(dx), std::abs(dp)});
    double gamma = s * std::sqrt((theta / s) * (theta / s) - dx / s * (dp / s));
    if (stp > stx) gamma = -gamma;
    const double p = gamma - dp + theta, q = gamma - dp + gamma + dx, r = p / q;
    const double stpc = stp + r * (stx - stp);
    const double stpq = stp + dp / (dp - dx) * (stx - stp);
    stpf = std::abs(stpc - stp) > std::abs(stpq - stp) ? stpc : stpq;
    brackt = true;
  } else if (std::abs(dp) < std::abs(dx)) {
    const double theta = (fx - fp) * 3 / (stp - stx) + dx + dp;
    const double s = std::max({std::abs(theta), std::abs(dx), std::abs(dp)});
    double gamma = s * std::sqrt(std::max(0.0, (theta / s) * (theta / s) - dx / s * (dp / s)));
    if (stp > stx) gamma = -gamma;
    const double p = gamma - dp + theta, q = gamma + (dx - dp) + gamma, r = p / q;
    double stpc;
    if (r < 0 && gamma != 0) stpc = stp + r * (stx - stp);
    else if (stp > stx) stpc = stpmax;
    else stpc = stpmin;
    const double stpq = stp + dp / (dp - dx) * (stx - stp);
    if (brackt) {
      stpf = std::abs(stpc - stp) < std::abs(stpq - stp) ? stpc : stpq;
      const double lim = stp + (sty - stp) * 0.66;
      stpf = stp > stx ? std::min(lim, stpf) : std::max(lim, stpf);
    } else {
      stpf = std::abs(stpc - stp) > std::abs(stpq - stp) ? stpc : stpq;
      stpf = std::max(stpmin, std::min(stpmax, stpf));
    }
  } else {
    if (brackt) {
      const double theta = (fp - fy) * 3 / (sty - stp) + dy + dp;
      const double s = std::max({std::abs(theta), std::abs(dy), std::abs(dp)});
      double gamma = s * std::sqrt((theta / s) * (theta / s) - dy / s * (dp / s));
      if (stp > sty) gamma = -gamma;
      const double p = gamma - dp + theta, q = gamma - dp + gamma + dy, r = p / q;
      stpf = stp + r * (sty - stp);
    } else {
      stpf = stp > stx ? stpmax : stpmin;
    }
  }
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
  stp = stpf;
}

// MINPACK-2's dcsrch as a state machine: start() then, after each evaluation at stp, next();
// next() returns true while another evaluation is wanted
class Dcsrch {
 public:
  Dcsrch(double ftol, double gtol, double xtol) : ftol_(ftol), gtol_(gtol), xtol_(xtol) {}
  // false on an input error (lbfgsb.cpp then goes on with a stale state; it cannot arise here)
  bool start(double f, double g, double stp, double stpmin, double stpmax) {
    stpmin_ = stpmin;
    stpmax_ = stpmax;
    if (stp < stpmin || stp > stpmax || g >= 0) return false;
    brackt_ = false;
    stage_ = 1;
    finit_ = f;
    ginit_ = g;
    gtest_ = ftol_ * ginit_;
    width_ = stpmax - stpmin;
    width1_ = 2 * width_;
    stx_ = 0;
    fx_ = finit_;
    gx_ = ginit_;
    sty_ = 0;
    fy_ = finit_;
    gy_ = ginit_;
    stmin_ = 0;
    stmax_ = stp + stp * 4;
    return true;
  }
  bool next(double f, double g, double& stp) {
    const double ftest = finit_ + stp * gtest_;
    if (stage_ == 1 && f <= ftest && g >= 0) stage_ = 2;
    bool stop = false;
    if (brackt_ && (stp <= stmin_ || stp >= stmax_)) stop = true;
    if (brackt_ && stmax_ - stmin_ <= xtol_ * stmax_) stop = true;
    if (stp == stpmax_ && f <= ftest && g <= gtest_) stop = true;
    if (stp == stpmin_ && (f > ftest || g >= gtest_)) stop = true;
    if (f <= ftest && std::abs(g) <= gtol_ * (-ginit_)) stop = true;
    if (stop) return false;
    if (stage_ == 1 && f <= fx_ && f > ftest) {
      const double fm = f - stp * gtest_;
      double fxm = fx_ - stx_ * gtest_, fym = fy_ - sty_ * gtest_;
      const double gm = g - gtest_;
      double gxm = gx_ - gtest_, gym = gy_ - gtest_;
      dcstep(stx_, fxm, gxm, sty_, fym, gym, stp, fm, gm, brackt_, stmin_, stmax_);
      fx_ = fxm + stx_ * gtest_;
      fy_ = fym + sty_ * gtest_;
      gx_ = gxm + gtest_;
      gy_ = gym + gtest_;
    } else {
      dcstep(stx_, fx_, gx_, sty_, fy_, gy_, stp, f, g, brackt_, stmin_, stmax_);
    }
    if (brackt_) {
      if (std::abs(sty_ - stx_) >= width1_ * .66) stp = stx_ + (sty_ - stx_) / 2;
      width1_ = width_;
      width_ = std::abs(sty_ - stx_);
    }
    if (brackt_) {
      stmin_ = std::min(stx_, sty_);
      stmax_ = std::max(stx_, sty_);
    } else {
      stmin_ = stp + (stp - stx_) * 1.1;
      stmax_ = stp + (stp - stx_) * 4;
    }
    stp = std::max(stp, stpmin_);
    stp = std::min(stp, stpmax_);
    if ((brackt_ && (stp <= stmin_ || stp >= stmax_)) || (brackt_ && stmax_ - stmin_ <= xtol_ * stmax_)) stp = stx_;
    return true;
  }

 private:
  double ftol_, gtol_, xtol_, stpmin_ = 0, stpmax_ = 0;
  bool brackt_ = false;
  int stage_ = 1;
  double finit_ = 0, ginit_ = 0, gtest_ = 0, width_ = 0, width1_ = 0;
  double stx_ = 0, fx_ = 0, gx_ = 0, sty_ = 0, fy_ = 0, gy_ = 0, stmin_ = 0, stmax_ = 0;
};

// nbd: 0 unbounded, 1 lower only, 2 both, 3 upper only (lbfgsb.cpp's codes)
struct Bounds {
  Eigen::VectorXd l, u;
  std::vector<int> nbd;
};

// Simbody's projgr: infinity norm of the projected gradient, each entry scaled by
// max(1,|x_i|) / max(0.1,|f|)
double projected_gradient_norm(const Bounds& b, const Eigen::VectorXd& x, double f, const Eigen::VectorXd& g) {
  const double fscale = 1 / std::max(0.1, std::abs(f));
  double norm = 0;
  for (Eigen::Index i = 0; i < x.size(); ++i) {
    double gi = g[i];
    const int nbd = b.nbd[i];
    if (nbd != 0) {
      if (gi < 0) {
        if (nbd >= 2) gi = std::max(x[i] - b.u[i], gi);
      } else {
        if (nbd <= 2) gi = std::min(x[i] - b.l[i], gi);
      }
    }
    norm = std::max(norm, std::abs(gi) * fscale * std::max(1.0, std::abs(x[i])));
  }
  return norm;
}

// the limited-memory BFGS matrix: the stored pairs (oldest first) applied to θI
Eigen::MatrixXd bfgs_matrix(Eigen::Index n, double theta, const std::vector<Eigen::VectorXd>& S,
                            const std::vector<Eigen::VectorXd>& Y) {
  Eigen::MatrixXd B = theta * Eigen::MatrixXd::Identity(n, n);
  for (std::size_t k = 0; k < S.size(); ++k) {
    const Eigen::VectorXd Bs = B * S[k];
    B += Y[k] * Y[k].transpose() / Y[k].dot(S[k]) - Bs * Bs.transpose() / S[k].dot(Bs);
  }
  return B;
}

// lbfgsb.cpp's cauchy: the generalized Cauchy point along the projected steepest-descent path
// (iwhere: -1 unbounded, 0 free, 1 at lower, 2 at upper, 3 fixed l = u, -3 zero gradient)
Eigen::VectorXd cauchy_point(const Bounds& b, const Eigen::VectorXd& x, const Eigen::VectorXd& g,
                             const Eigen::MatrixXd& B, double sbgnrm, std::vector<int>& iwhere) {
  const Eigen::Index n = x.size();
  const double epsmch = std::numeric_limits<double>::epsilon();
  Eigen::VectorXd xcp = x;
  if (sbgnrm <= 0) return xcp;
  bool bnded = true;
  int nfree_nobreak = 0;
  std::vector<std::pair<double, int>> breaks;
  Eigen::VectorXd d = Eigen::VectorXd::Zero(n);
  double f1 = 0;
  for (Eigen::Index i = 0; i < n; ++i) {
    const double neggi = -g[i];
    const int nbd = b.nbd[i];
    double tl = 0, tu = 0;
    if (iwhere[i] != 3 && iwhere[i] != -1) {
      if (nbd <= 2) tl = x[i] - b.l[i];
      if (nbd >= 2) tu = b.u[i] - x[i];
      const bool xlower = nbd <= 2 && tl <= 0, xupper = nbd >= 2 && tu <= 0;
      iwhere[i] = 0;
      if (xlower) {
        if (neggi <= 0) iwhere[i] = 1;
      } else if (xupper) {
        if (neggi >= 0) iwhere[i] = 2;
      } else if (std::abs(neggi) <= 0) {
        iwhere[i] = -3;
      }
    }
    if (iwhere[i] != 0 && iwhere[i] != -1) continue;
    d[i] = neggi;
    f1 -= neggi * neggi;
    if (nbd <= 2 && nbd != 0 && neggi < 0) {
      breaks.emplace_back(tl / (-neggi), static_cast<int>(i));
    } else if (nbd >= 2 && neggi > 0) {
      breaks.emplace_back(tu / neggi, static_cast<int>(i));
    } else {
      ++nfree_nobreak;
      if (std::abs(neggi) > 0) bnded = false;
    }
  }
  if (breaks.empty() && nfree_nobreak == 0) return xcp;
  double f2 = d.dot(B * d);
  const double f2_org = f2;
  double dtm = -f1 / f2, tsum = 0;
  if (!breaks.empty()) {
    std::stable_sort(breaks.begin(), breaks.end(),
                     [](const auto& a, const auto& c) { return a.first < c.first; });
    const int nbreak = static_cast<int>(breaks.size());
    double tj = 0;
    for (int k = 0; k < nbreak; ++k) {
      const double tj0 = tj;
      tj = breaks[k].first;
      const int ibp = breaks[k].second;
      const double dt = tj - tj0;
      if (dtm < dt) break;
      tsum += dt;
      const int nleft = nbreak - k - 1;
      const double dibp = d[ibp];
      d[ibp] = 0;
      if (dibp > 0) {
        xcp[ibp] = b.u[ibp];
        iwhere[ibp] = 2;
      } else {
        xcp[ibp] = b.l[ibp];
        iwhere[ibp] = 1;
      }
      if (nleft == 0 && nbreak == n) return xcp;  // every variable at a bound
      // the slope and curvature of the model along the new direction, from the breakpoint
      Eigen::VectorXd z = tsum * d;
      for (int j = 0; j <= k; ++j) z[breaks[j].second] = xcp[breaks[j].second] - x[breaks[j].second];
      const Eigen::VectorXd Bd = B * d;
      f1 = g.dot(d) + z.dot(Bd);
      f2 = std::max(epsmch * f2_org, d.dot(Bd));
      if (nleft > 0) {
        dtm = -f1 / f2;
      } else if (bnded) {
        dtm = 0;
      } else {
        dtm = -f1 / f2;
      }
    }
  }
  if (dtm <= 0) dtm = 0;
  tsum += dtm;
  xcp += tsum * d;
  return xcp;
}

// L-BFGS-B from x as Simbody runs it: history m, pgtol = the Assembler's accuracy, factr 1e7;
// Simbody's wrapper sets no iteration limit
Eigen::VectorXd lbfgsb(PoseObjective& obj, Eigen::VectorXd x, const Bounds& b, int m, double pgtol, double factr,
                       int& iterations, bool& ok) {
  const Eigen::Index n = x.size();
  const double epsmch = std::numeric_limits<double>::epsilon(), tol = factr * epsmch;
  // active: project x onto the bounds
  std::vector<int> iwhere(n);
  bool cnstnd = false, boxed = true;
  for (Eigen::Index i = 0; i < n; ++i) {
    const int nbd = b.nbd[i];
    if (nbd > 0) {
      if (nbd <= 2 && x[i] <= b.l[i]) x[i] = b.l[i];
      else if (nbd >= 2 && x[i] >= b.u[i]) x[i] = b.u[i];
    }
    if (nbd != 2) boxed = false;
    if (nbd == 0) {
      iwhere[i] = -1;
    } else {
      cnstnd = true;
      iwhere[i] = nbd == 2 && b.u[i] - b.l[i] <= 0 ? 3 : 0;
    }
  }
  Eigen::VectorXd g;
  double f = obj.eval(x, g);
  double sbgnrm = projected_gradient_norm(b, x, f, g);
  iterations = 0;
  ok = true;
  if (sbgnrm <= pgtol) return x;
  std::vector<Eigen::VectorXd> S, Y;
  double theta = 1;
  auto reset = [&] {
    S.clear();
    Y.clear();
    theta = 1;
  };
  Dcsrch search(1e-3, 0.9, 0.1);
  for (int guard = 0; guard < 100000; ++guard) {
    const int col = static_cast<int>(S.size());
    const Eigen::MatrixXd B = bfgs_matrix(n, theta, S, Y);
    Eigen::VectorXd z;
    std::vector<int> free;
    if (!cnstnd && col > 0) {
      z = x;
      for (Eigen::Index i = 0; i < n; ++i) free.push_back(static_cast<int>(i));
    } else {
      z = cauchy_point(b, x, g, B, sbgnrm, iwhere);
      for (Eigen::Index i = 0; i < n; ++i)
        if (iwhere[i] <= 0) free.push_back(static_cast<int>(i));
    }
    if (!free.empty() && col > 0) {
      // subsm: the quadratic model minimized over the free variables from the Cauchy point, then
      // the step cut back to the box
      const int nsub = static_cast<int>(free.size());
      const Eigen::VectorXd r = g + B * (z - x);
      Eigen::MatrixXd Bff(nsub, nsub);
      Eigen::VectorXd rf(nsub);
      for (int i = 0; i < nsub; ++i) {
        rf[i] = r[free[i]];
        for (int j = 0; j < nsub; ++j) Bff(i, j) = B(free[i], free[j]);
      }
      const Eigen::LLT<Eigen::MatrixXd> llt(Bff);
      if (llt.info() != Eigen::Success) {
        reset();
        continue;
      }
      Eigen::VectorXd du = llt.solve(-rf);
      double alpha = 1, temp1 = alpha;
      int ibd = -1;
      for (int i = 0; i < nsub; ++i) {
        const int k = free[i], nbd = b.nbd[k];
        const double dk = du[i];
        if (nbd == 0) continue;
        if (dk < 0 && nbd <= 2) {
          const double temp2 = b.l[k] - z[k];
          if (temp2 >= 0) temp1 = 0;
          else if (dk * alpha < temp2) temp1 = temp2 / dk;
        } else if (dk > 0 && nbd >= 2) {
          const double temp2 = b.u[k] - z[k];
          if (temp2 <= 0) temp1 = 0;
          else if (dk * alpha > temp2) temp1 = temp2 / dk;
        }
        if (temp1 < alpha) {
          alpha = temp1;
          ibd = i;
        }
      }
      if (alpha < 1) {
        const double dk = du[ibd];
        const int k = free[ibd];
        if (dk > 0) {
          z[k] = b.u[k];
          du[ibd] = 0;
        } else if (dk < 0) {
          z[k] = b.l[k];
          du[ibd] = 0;
        }
      }
      for (int i = 0; i < nsub; ++i) z[free[i]] += alpha * du[i];
    }
    // lnsrlb: the line search along d = z - x
    Eigen::VectorXd d = z - x;
    const double dnorm = d.norm();
    double stpmx = 1e10;
    if (cnstnd) {
      if (iterations == 0) {
        stpmx = 1;
      } else {
        for (Eigen::Index i = 0; i < n; ++i) {
          const double a1 = d[i];
          const int nbd = b.nbd[i];
          if (nbd == 0) continue;
          if (a1 < 0 && nbd <= 2) {
            const double a2 = b.l[i] - x[i];
            if (a2 >= 0) stpmx = 0;
            else if (a1 * stpmx < a2) stpmx = a2 / a1;
          } else if (a1 > 0 && nbd >= 2) {
            const double a2 = b.u[i] - x[i];
            if (a2 <= 0) stpmx = 0;
            else if (a1 * stpmx > a2) stpmx = a2 / a1;
          }
        }
      }
    }
    double stp = iterations == 0 && !boxed ? std::min(1 / dnorm, stpmx) : 1.0;
    const Eigen::VectorXd t = x, r_old = g;
    const double fold = f;
    double gd = g.dot(d);
    const double gdold = gd;
    bool failed = gd >= 0;  // not a descent direction
    int ifun = 0;
    if (!failed && !search.start(f, gd, stp, 0, stpmx)) failed = true;
    if (!failed) {
      while (true) {
        ++ifun;
        if (ifun - 1 >= 20) {
          failed = true;
          break;
        }
        x = stp == 1 ? z : Eigen::VectorXd(stp * d + t);
        f = obj.eval(x, g);
        gd = g.dot(d);
        if (!search.next(f, gd, stp)) break;
      }
    }
    if (failed) {
      // lbfgsb.cpp restores x and g but keeps f from the last trial point
      x = t;
      g = r_old;
      if (S.empty()) {
        ok = false;
        ++iterations;
        return x;
      }
      reset();
      continue;
    }
    ++iterations;
    sbgnrm = projected_gradient_norm(b, x, f, g);
    if (sbgnrm <= pgtol) return x;
    if (fold - f <= tol * std::max({std::abs(fold), std::abs(f), 1.0})) return x;
    // the BFGS pair
    const Eigen::VectorXd y = g - r_old;
    const double rr = y.dot(y);
    double dr, ddum;
    if (stp == 1) {
      dr = gd - gdold;
      ddum = -gdold;
    } else {
      dr = (gd - gdold) * stp;
      d *= stp;
      ddum = -gdold * stp;
    }
    if (dr <= epsmch * ddum) continue;  // skipped update
    S.push_back(d);
    Y.push_back(y);
    if (static_cast<int>(S.size()) > m) {
      S.erase(S.begin());
      Y.erase(Y.begin());
    }
    theta = rr / dr;
  }
  ok = false;
  return x;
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
  iterations = 0;
  ok = true;
  if (n == 0) return obj.q();
  // a clamped free coordinate is restricted to its range: Simbody then runs L-BFGS-B
  Bounds bounds{Eigen::VectorXd::Constant(n, -std::numeric_limits<double>::infinity()),
                Eigen::VectorXd::Constant(n, std::numeric_limits<double>::infinity()), std::vector<int>(n, 0)};
  bool bounded = false;
  for (int i = 0; i < n; ++i) {
    const Coordinate& c = model.coordinates[free[i]];
    if (!c.clamped) continue;
    bounded = true;
    bounds.l[i] = c.range_min;
    bounds.u[i] = c.range_max;
    bounds.nbd[i] = 2;
  }
  if (bounded) {
    x = lbfgsb(obj, x, bounds, m, eps, 1e7, iterations, ok);
    obj.eval(x, g);
    return obj.q();
  }
  double f = obj.eval(x, g);
  if (converged_by_gradient(x, g, f, eps)) return obj.q();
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
