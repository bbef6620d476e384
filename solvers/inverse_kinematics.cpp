#include "solvers/inverse_kinematics.hpp"

#include <Eigen/Cholesky>
#include <ceres/ceres.h>

#include <chrono>
#include <cmath>

#include "model/kinematics.hpp"

namespace cohort {

std::string InverseKinematicsOptions::validate() const {
  if (!(accuracy > 0) || !std::isfinite(accuracy)) return "accuracy must be a positive number";
  if (!(constraint_weight > 0)) return "constraint_weight must be positive (or infinity)";
  if (max_iterations < 1) return "max_iterations must be at least 1";
  return "";
}

namespace {

// The weighted residuals of one frame over a chosen set of free coordinates.
class FrameCost final : public ceres::CostFunction {
 public:
  FrameCost(const Model& model, const std::vector<IKMarkerTask>& markers,
            const std::vector<IKCoordinateTask>& ctasks, double constraint_weight,
            std::vector<int> free, std::vector<int> eliminated_couplers)
      : model_(model), markers_(markers), ctasks_(ctasks), free_(std::move(free)),
        eliminated_(std::move(eliminated_couplers)), ws_(model) {
    penalize_couplers_ = std::isfinite(constraint_weight);
    // an infinite weight on point constraints becomes a stiff penalty, far above the markers'
    double wmax = 1;
    for (const auto& m : markers_) wmax = std::max(wmax, m.weight);
    w_constraint_ = std::isfinite(constraint_weight) ? constraint_weight : 1e8 * wmax;
    for (const auto& c : model_.couplers)
      if (c.enabled && penalize_couplers_) coupler_rows_.push_back(&c);
    for (const auto& p : model_.point_constraints)
      if (p.enabled) points_.push_back(&p);
    set_num_residuals(static_cast<int>(3 * markers_.size() + ctasks_.size() + coupler_rows_.size() + 3 * points_.size()));
    mutable_parameter_block_sizes()->push_back(static_cast<int>(free_.size()));
    T_ = Eigen::MatrixXd::Zero(model.nq(), free_.size());
    free_col_.assign(model.nq(), -1);
    for (std::size_t i = 0; i < free_.size(); ++i) free_col_[free_[i]] = static_cast<int>(i);
    Jp_ = Eigen::MatrixXd::Zero(3, model.nq());
    Jp2_ = Eigen::MatrixXd::Zero(3, model.nq());
    marker_chain_.resize(markers_.size());
    for (std::size_t m = 0; m < markers_.size(); ++m)
      for (int body = model_.markers[markers_[m].marker].body; body > 0; body = model_.bodies[body].parent) {
        const Joint& jt = model_.joints[body];
        for (int k = jt.q_start; k < jt.q_start + jt.nq; ++k)
          if (free_col_[k] >= 0) marker_chain_[m].emplace_back(k, free_col_[k]);
      }
    D_.resize(3, free_.size());
  }

  void set_frame(const Eigen::VectorXd* base_q, const Eigen::VectorXd* targets, int frame) {
    base_ = base_q;
    targets_ = targets;
    frame_ = frame;
    // OpenSim's marker goal is Σ w_i |e_i|² / Σ w_i over the markers present in the frame
    double wsum = 0;
    for (const auto& t : markers_)
      if (t.weight > 0 && !targets->segment<3>(3 * t.marker).hasNaN()) wsum += t.weight;
    marker_scale_ = wsum > 0 ? 1.0 / wsum : 1.0;
  }

  // full q from the free values (couplers applied), and dq/dx in T_
  void expand(const double* x, Eigen::VectorXd& q, bool with_T) const {
    q = *base_;
    for (std::size_t i = 0; i < free_.size(); ++i) q[free_[i]] = x[i];
    if (with_T) {
      T_.setZero();
      for (std::size_t i = 0; i < free_.size(); ++i) T_(free_[i], static_cast<Eigen::Index>(i)) = 1;
    }
    for (int k : eliminated_) {
      const CoordinateCoupler& c = model_.couplers[k];
      const FunctionValue fv = c.function->eval(q[c.independent[0]]);
      q[c.dependent] = c.scale_factor * fv.f;
      if (with_T) T_.row(c.dependent) = c.scale_factor * fv.df * T_.row(c.independent[0]);
    }
  }

  bool Evaluate(double const* const* parameters, double* residuals, double** jacobians) const override {
    const bool jac = jacobians && jacobians[0];
    const bool need_T = !eliminated_.empty();
    expand(parameters[0], q_, jac && need_T);
    const int nf = static_cast<int>(free_.size());
    Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> J(
        jac ? jacobians[0] : nullptr, jac ? num_residuals() : 0, jac ? nf : 0);
    forward_kinematics(model_, ws_, q_);
    if (jac) compute_ground_subspaces(model_, ws_, q_);
    int r = 0;
    // markers
    for (const auto& t : markers_) {
      const Marker& mk = model_.markers[t.marker];
      const Vec3 x = targets_->segment<3>(3 * t.marker);
      if (x.hasNaN() || t.weight == 0) {
        residuals[r] = residuals[r + 1] = residuals[r + 2] = 0;
        if (jac) J.middleRows(r, 3).setZero();
      } else {
        const double sw = std::sqrt(t.weight * marker_scale_);
        const Vec3 p = ws_.X_GB[mk.body].apply(mk.location);
        const Vec3 e = sw * (p - x);
        residuals[r] = e.x();
        residuals[r + 1] = e.y();
        residuals[r + 2] = e.z();
        if (jac) {
          if (eliminated_.empty()) {
            // straight into the free columns: d p / d q_k = v_k + w_k x p over the ancestors
            J.middleRows(r, 3).setZero();
            for (int body = mk.body; body > 0; body = model_.bodies[body].parent) {
              const Joint& jt = model_.joints[body];
              for (int k = jt.q_start; k < jt.q_start + jt.nq; ++k) {
                const int c = free_col_[k];
                if (c < 0) continue;
                const Vec3 d = ws_.S_G.col(k).tail<3>() + ws_.S_G.col(k).head<3>().cross(p);
                J(r, c) = sw * d.x();
                J(r + 1, c) = sw * d.y();
                J(r + 2, c) = sw * d.z();
              }
            }
          } else {
            point_jacobian(model_, ws_, mk.body, p, Jp_);
            chain(Jp_, sw, J.middleRows(r, 3));
          }
        }
      }
      r += 3;
    }
    // coordinate tasks
    for (const auto& t : ctasks_) {
      const double ref = t.values.size() ? t.values[frame_] : t.value;
      const double sw = std::sqrt(t.weight);
      residuals[r] = std::isnan(ref) ? 0.0 : sw * (q_[t.coordinate] - ref);
      if (jac) {
        J.row(r).setZero();
        if (!std::isnan(ref)) add_row(J, r, t.coordinate, sw, need_T);
      }
      ++r;
    }
    // constraint penalties
    const double sc = std::sqrt(w_constraint_);
    for (const CoordinateCoupler* c : coupler_rows_) {
      const FunctionValue fv = c->function->eval(q_[c->independent[0]]);
      residuals[r] = sc * (q_[c->dependent] - c->scale_factor * fv.f);
      if (jac) {
        J.row(r).setZero();
        add_row(J, r, c->dependent, sc, need_T);
        add_row(J, r, c->independent[0], -sc * c->scale_factor * fv.df, need_T);
      }
      ++r;
    }
    for (const PointConstraintSpec* pc : points_) {
      const Vec3 p1 = ws_.X_GB[pc->body1].apply(pc->p1), p2 = ws_.X_GB[pc->body2].apply(pc->p2);
      const Vec3 e = sc * (p1 - p2);
      residuals[r] = e.x();
      residuals[r + 1] = e.y();
      residuals[r + 2] = e.z();
      if (jac) {
        point_jacobian(model_, ws_, pc->body1, p1, Jp_);
        point_jacobian(model_, ws_, pc->body2, p2, Jp2_);
        Jp_ -= Jp2_;
        chain(Jp_, sc, J.middleRows(r, 3));
      }
      r += 3;
    }
    return true;
  }

  // Half the squared residual norm at x; when JtJ and Jtr are given, also the normal equations
  // of the residuals, JᵀJ (nf x nf) and Jᵀr, accumulated row block by row block. A marker's
  // residuals depend only on the coordinates of its body's ancestors, so without eliminated
  // couplers each marker adds a k x k block (k = its chain's free coordinates, at most a dozen)
  // instead of the dense product of the whole residual Jacobian (what Evaluate() gives Ceres).
  double normal_equations(const double* x, Eigen::MatrixXd* JtJ, Eigen::VectorXd* Jtr) const {
    const bool normal = JtJ != nullptr;
    const bool need_T = !eliminated_.empty();
    const int nf = static_cast<int>(free_.size());
    expand(x, q_, normal && need_T);
    forward_kinematics(model_, ws_, q_);
    if (normal) {
      compute_ground_subspaces(model_, ws_, q_);
      JtJ->setZero(nf, nf);
      Jtr->setZero(nf);
      rows_.resize(3, nf);
    }
    double sum = 0;
    // a dense block of rows: JtJ += Rᵀ R, Jtr += Rᵀ e
    auto add_dense = [&](int n, const double* e) {
      for (int i = 0; i < n; ++i) {
        JtJ->selfadjointView<Eigen::Lower>().rankUpdate(rows_.row(i).transpose());
        Jtr->noalias() += e[i] * rows_.row(i).transpose();
      }
    };
    // markers
    for (std::size_t m = 0; m < markers_.size(); ++m) {
      const IKMarkerTask& t = markers_[m];
      const Vec3 x_G = targets_->segment<3>(3 * t.marker);
      if (x_G.hasNaN() || t.weight == 0) continue;
      const Marker& mk = model_.markers[t.marker];
      const double sw = std::sqrt(t.weight * marker_scale_);
      const Vec3 p = ws_.X_GB[mk.body].apply(mk.location);
      const Vec3 e = sw * (p - x_G);
      sum += e.squaredNorm();
      if (!normal) continue;
      if (!need_T) {
        // d p / d q_k = v_k + w_k x p, over the chain's free coordinates only
        const std::vector<std::pair<int, int>>& chain = marker_chain_[m];
        const int k = static_cast<int>(chain.size());
        for (int a = 0; a < k; ++a) {
          const int qa = chain[a].first;
          D_.col(a) = sw * (ws_.S_G.col(qa).tail<3>() + ws_.S_G.col(qa).head<3>().cross(p));
        }
        for (int a = 0; a < k; ++a) {
          const int ca = chain[a].second;
          const Vec3 da = D_.col(a);
          (*Jtr)[ca] += da.dot(e);
          for (int b = a; b < k; ++b) {
            const int cb = chain[b].second;
            // the lower triangle: (row, col) with row >= col
            (*JtJ)(std::max(ca, cb), std::min(ca, cb)) += da.dot(D_.col(b));
          }
        }
      } else {
        point_jacobian(model_, ws_, mk.body, p, Jp_);
        chain(Jp_, sw, rows_);
        add_dense(3, e.data());
      }
    }
    // coordinate tasks
    for (const auto& t : ctasks_) {
      const double ref = t.values.size() ? t.values[frame_] : t.value;
      if (std::isnan(ref)) continue;
      const double sw = std::sqrt(t.weight);
      const double r = sw * (q_[t.coordinate] - ref);
      sum += r * r;
      if (!normal) continue;
      if (!need_T) {
        const int c = free_col_[t.coordinate];
        if (c < 0) continue;
        (*JtJ)(c, c) += sw * sw;
        (*Jtr)[c] += sw * r;
      } else {
        rows_.row(0).setZero();
        add_row(rows_, 0, t.coordinate, sw, need_T);
        add_dense(1, &r);
      }
    }
    // constraint penalties
    const double sc = std::sqrt(w_constraint_);
    for (const CoordinateCoupler* c : coupler_rows_) {
      const FunctionValue fv = c->function->eval(q_[c->independent[0]]);
      const double r = sc * (q_[c->dependent] - c->scale_factor * fv.f);
      sum += r * r;
      if (!normal) continue;
      rows_.row(0).setZero();
      add_row(rows_, 0, c->dependent, sc, need_T);
      add_row(rows_, 0, c->independent[0], -sc * c->scale_factor * fv.df, need_T);
      add_dense(1, &r);
    }
    for (const PointConstraintSpec* pc : points_) {
      const Vec3 p1 = ws_.X_GB[pc->body1].apply(pc->p1), p2 = ws_.X_GB[pc->body2].apply(pc->p2);
      const Vec3 e = sc * (p1 - p2);
      sum += e.squaredNorm();
      if (!normal) continue;
      point_jacobian(model_, ws_, pc->body1, p1, Jp_);
      point_jacobian(model_, ws_, pc->body2, p2, Jp2_);
      Jp_ -= Jp2_;
      chain(Jp_, sc, rows_);
      add_dense(3, e.data());
    }
    // the upper triangle from the lower
    if (normal)
      for (int c = 1; c < nf; ++c)
        for (int r = 0; r < c; ++r) (*JtJ)(r, c) = (*JtJ)(c, r);
    return 0.5 * sum;
  }

  const std::vector<int>& free() const { return free_; }

 private:
  // J(r, :) += scale * dq_coord/dx
  template <class M>
  void add_row(M& J, int r, int coord, double scale, bool need_T) const {
    if (need_T) J.row(r) += scale * T_.row(coord);
    else if (free_col_[coord] >= 0) J(r, free_col_[coord]) += scale;
  }

  // rows of d(residual)/dx from d(residual)/dq: a column gather when nothing is eliminated,
  // else the product with T = dq/dx
  template <class Out>
  void chain(const Eigen::MatrixXd& Jq, double scale, Out&& out) const {
    if (eliminated_.empty()) {
      for (std::size_t i = 0; i < free_.size(); ++i) out.col(static_cast<Eigen::Index>(i)) = scale * Jq.col(free_[i]);
    } else {
      out.noalias() = scale * Jq * T_;
    }
  }

  const Model& model_;
  const std::vector<IKMarkerTask>& markers_;
  const std::vector<IKCoordinateTask>& ctasks_;
  std::vector<int> free_, eliminated_;
  std::vector<int> free_col_;  // per coordinate: its column among the free ones, or -1
  std::vector<const CoordinateCoupler*> coupler_rows_;
  std::vector<const PointConstraintSpec*> points_;
  bool penalize_couplers_ = false;
  double w_constraint_ = 1;
  double marker_scale_ = 1;
  const Eigen::VectorXd* base_ = nullptr;
  const Eigen::VectorXd* targets_ = nullptr;
  int frame_ = 0;
  mutable Workspace ws_;
  mutable Eigen::VectorXd q_;
  mutable Eigen::MatrixXd T_, Jp_, Jp2_;
  // per marker task: (coordinate, free column) of its body's ancestors that are free
  std::vector<std::vector<std::pair<int, int>>> marker_chain_;
  mutable Eigen::Matrix<double, 3, Eigen::Dynamic> D_;                  // a marker's chain columns
  mutable Eigen::Matrix<double, 3, Eigen::Dynamic, Eigen::RowMajor> rows_;  // dense rows of J
};

// Levenberg-Marquardt on the normal equations for the warm-started frames, step for step the
// algorithm of Ceres' TinySolver (Jacobi scaling from the first Jacobian, Nielsen's update of
// the damping, the same stopping rules: relative step, cost change, gradient), with JᵀJ
// accumulated per marker (FrameCost::normal_equations) instead of a dense product, and the
// normal equations of a trial point computed with its residuals (one kinematics pass per
// iteration: warm-started steps are nearly always accepted).
struct NormalLM {
  struct Options {
    int max_iterations = 200;
    double gradient_tolerance = 1e-14;    // on the largest scaled gradient component
    double parameter_tolerance = 1e-6;    // |dx| < tol (|x| + tol)
    double function_tolerance = 1e-16;    // on the change of |r|²
    double initial_trust_region_radius = 1e10;  // 1/(initial damping)
  };
  Options options;
  int iterations = 0;
  bool hit_max_iterations = false;
  double cost = 0;  // |r|²/2 at the solution

  Eigen::MatrixXd A, A_new, As, R;  // JᵀJ: unscaled, at the trial point, scaled, damped
  Eigen::VectorXd b, b_new, s, g, step, dx, x_new;
  Eigen::LDLT<Eigen::MatrixXd> ldlt;

  void solve(const FrameCost& f, Eigen::VectorXd& x) {
    const Eigen::Index n = x.size();
    iterations = 0;
    hit_max_iterations = false;
    cost = f.normal_equations(x.data(), &A, &b);
    s = (1.0 + A.diagonal().array().max(0.0).sqrt()).inverse();
    auto scale = [&] {
      As = s.asDiagonal() * A * s.asDiagonal();
      g = -(s.array() * b.array()).matrix();
    };
    scale();
    if (g.size() == 0 || g.cwiseAbs().maxCoeff() < options.gradient_tolerance) return;
    if (cost < std::numeric_limits<double>::epsilon()) return;
    double u = 1.0 / options.initial_trust_region_radius, v = 2;
    for (iterations = 1; iterations < options.max_iterations; ++iterations) {
      R = As;
      for (Eigen::Index i = 0; i < n; ++i) R(i, i) += u * std::min(std::max(As(i, i), 1e-6), 1e32);
      ldlt.compute(R);
      step = ldlt.solve(g);
      dx = s.asDiagonal() * step;
      if (dx.norm() < options.parameter_tolerance * (x.norm() + options.parameter_tolerance)) return;
      x_new = x + dx;
      const double cost_new = f.normal_equations(x_new.data(), &A_new, &b_new);
      const double cost_change = 2 * cost - 2 * cost_new;
      const double model_change = step.dot(2 * g - As * step);
      const double rho = cost_change / model_change;
      if (rho > 0) {
        x = x_new;
        cost = cost_new;
        if (std::abs(cost_change) < options.function_tolerance) return;
        A.swap(A_new);
        b.swap(b_new);
        scale();
        if (g.cwiseAbs().maxCoeff() < options.gradient_tolerance) return;
        if (cost < std::numeric_limits<double>::epsilon()) return;
        const double t = 2 * rho - 1;
        u *= std::max(1.0 / 3.0, 1.0 - t * t * t);
        v = 2;
      } else {
        if (std::abs(cost_change) < options.function_tolerance) return;
        u *= v;
        v *= 2;
      }
    }
    hit_max_iterations = true;
  }
};

// A Ceres problem over one set of free coordinates, reused frame after frame.
struct Stage {
  FrameCost* cost = nullptr;  // owned by the problem
  std::unique_ptr<ceres::Problem> problem;
  std::vector<double> x;
};

}  // namespace

struct InverseKinematicsSolver::Impl {
  const Model& model;
  std::vector<IKMarkerTask> markers;
  std::vector<IKCoordinateTask> ctasks;
  InverseKinematicsOptions opt;
  std::vector<int> eliminated;       // couplers whose dependent coordinate is eliminated
  std::vector<bool> dependent;       // per coordinate: follows a coupler
  Stage full, root;
  bool have_root = false;
  ceres::Solver::Options solver_options;
  NormalLM lm;
  Workspace ws;

  Impl(const Model& m, std::vector<IKMarkerTask> mk, std::vector<IKCoordinateTask> ct, InverseKinematicsOptions o)
      : model(m), markers(std::move(mk)), ctasks(std::move(ct)), opt(o), ws(m) {
    dependent.assign(model.nq(), false);
    if (!std::isfinite(opt.constraint_weight))
      for (std::size_t k = 0; k < model.couplers.size(); ++k)
        if (model.couplers[k].enabled) {
          eliminated.push_back(static_cast<int>(k));
          dependent[model.couplers[k].dependent] = true;
        }
    std::vector<int> free_all, free_root;
    for (int i = 0; i < model.nq(); ++i) {
      if (model.coordinates[i].locked || dependent[i]) continue;
      free_all.push_back(i);
      if (model.joints[model.coordinates[i].joint].parent == 0) free_root.push_back(i);
    }
    make_stage(full, free_all);
    have_root = !free_root.empty() && free_root.size() < free_all.size();
    if (have_root) make_stage(root, free_root);
    solver_options.linear_solver_type = ceres::DENSE_QR;
    solver_options.max_num_iterations = opt.max_iterations;
    solver_options.function_tolerance = 1e-3 * opt.accuracy;
    solver_options.parameter_tolerance = 1e-2 * opt.accuracy;
    solver_options.gradient_tolerance = 1e-14;
    solver_options.logging_type = ceres::SILENT;
    solver_options.minimizer_progress_to_stdout = false;
    solver_options.num_threads = 1;
  }

  void make_stage(Stage& s, const std::vector<int>& free) {
    s.x.assign(free.size(), 0.0);
    s.cost = new FrameCost(model, markers, ctasks, opt.constraint_weight, free, eliminated);
    ceres::Problem::Options po;
    po.enable_fast_removal = false;
    s.problem = std::make_unique<ceres::Problem>(po);
    s.problem->AddResidualBlock(s.cost, nullptr, s.x.data());
    for (std::size_t i = 0; i < free.size(); ++i) {
      const Coordinate& c = model.coordinates[free[i]];
      if (!c.clamped) continue;
      s.problem->SetParameterLowerBound(s.x.data(), static_cast<int>(i), c.range_min);
      s.problem->SetParameterUpperBound(s.x.data(), static_cast<int>(i), c.range_max);
    }
  }

  // a warm-started frame: NormalLM first (nearly Gauss-Newton from the first step: warm starts
  // are close, so undamped steps converge quadratically, and the damping still grows if a step
  // fails); Ceres with bounds when it fails or leaves a range
  double run_fast(Stage& s, Eigen::VectorXd& q, const Eigen::VectorXd& targets, int frame, int& iterations,
                  bool& converged) {
    const auto& free = s.cost->free();
    Eigen::VectorXd x(free.size());
    for (std::size_t i = 0; i < free.size(); ++i) x[i] = q[free[i]];
    s.cost->set_frame(&q, &targets, frame);
    lm.options.max_iterations = opt.max_iterations;
    // the relative step at which a frame stops: a hundredth of `accuracy`, as the Ceres stages
    // below. (With a tenth, as the TinySolver that this replaced had, a weakly observed
    // coordinate stops where rounding leaves it: gait2354's lumbar rotation from float and
    // double copies of the same markers differed by 0.016 or 0.05 deg depending on the order
    // of the sums; with a hundredth, and a thousandth alike, by 0.042 deg, the data's own
    // sensitivity. About 10% more iterations.)
    lm.options.parameter_tolerance = 1e-2 * opt.accuracy;
    lm.solve(*s.cost, x);
    iterations += lm.iterations;
    bool ok = !lm.hit_max_iterations && x.allFinite();
    for (std::size_t i = 0; ok && i < free.size(); ++i) {
      const Coordinate& c = model.coordinates[free[i]];
      if (c.clamped && (x[i] < c.range_min || x[i] > c.range_max)) ok = false;
    }
    if (!ok) return run_stage(s, q, targets, frame, iterations, converged);
    converged = true;
    Eigen::VectorXd qn;
    s.cost->expand(x.data(), qn, false);
    q = qn;
    return lm.cost;
  }

  double run_stage(Stage& s, Eigen::VectorXd& q, const Eigen::VectorXd& targets, int frame, int& iterations, bool& converged) {
    const auto& free = s.cost->free();
    for (std::size_t i = 0; i < free.size(); ++i) {
      const Coordinate& c = model.coordinates[free[i]];
      double v = q[free[i]];
      if (c.clamped) v = std::min(std::max(v, c.range_min), c.range_max);
      s.x[i] = v;
    }
    s.cost->set_frame(&q, &targets, frame);
    ceres::Solver::Summary summary;
    ceres::Solve(solver_options, s.problem.get(), &summary);
    iterations += static_cast<int>(summary.iterations.size());
    converged = summary.termination_type == ceres::CONVERGENCE;
    Eigen::VectorXd qn;
    s.cost->expand(s.x.data(), qn, false);
    q = qn;
    return summary.final_cost;
  }

  IKFrameStatus solve_frame(Eigen::VectorXd& q, const Eigen::VectorXd& targets, int frame, bool robust) {
    IKFrameStatus st;
    // locked coordinates stay at their defaults; dependent ones follow their couplers
    for (int i = 0; i < model.nq(); ++i)
      if (model.coordinates[i].locked) q[i] = model.coordinates[i].default_value;
    int markers_present = 0;
    for (const auto& t : markers)
      if (!targets.segment<3>(3 * t.marker).hasNaN() && t.weight > 0) ++markers_present;
    st.markers_used = markers_present;
    if (markers_present == 0 && ctasks.empty()) {
      st.converged = false;
      return st;
    }
    bool conv = false;
    Eigen::VectorXd q_a = q;
    double cost = robust ? run_stage(full, q_a, targets, frame, st.iterations, conv)
                         : run_fast(full, q_a, targets, frame, st.iterations, conv);
    if (robust && have_root) {
      // second start: fit the root joint alone from the same pose, then everything
      Eigen::VectorXd q_b = q;
      bool conv_b = false;
      run_stage(root, q_b, targets, frame, st.iterations, conv_b);
      const double cost_b = run_stage(full, q_b, targets, frame, st.iterations, conv_b);
      if (cost_b < cost) {
        cost = cost_b;
        q_a = q_b;
        conv = conv_b;
      }
    }
    q = q_a;
    st.converged = conv;
    st.cost = cost;
    // unweighted marker errors at the solution
    forward_kinematics(model, ws, q);
    double sum = 0, worst = 0;
    for (const auto& t : markers) {
      const Vec3 x = targets.segment<3>(3 * t.marker);
      if (x.hasNaN() || t.weight <= 0) continue;
      const Marker& mk = model.markers[t.marker];
      const double e = (ws.X_GB[mk.body].apply(mk.location) - x).norm();
      sum += e * e;
      if (e > worst) {
        worst = e;
        st.max_error_marker = t.marker;
      }
    }
    st.total_squared_error = sum;
    st.rms_error = markers_present ? std::sqrt(sum / markers_present) : 0;
    st.max_error = worst;
    double cerr = 0;
    for (const auto& c : model.couplers)
      if (c.enabled) cerr = std::max(cerr, std::abs(q[c.dependent] - c.scale_factor * c.function->value(q[c.independent[0]])));
    for (const auto& p : model.point_constraints)
      if (p.enabled) cerr = std::max(cerr, (ws.X_GB[p.body1].apply(p.p1) - ws.X_GB[p.body2].apply(p.p2)).norm());
    st.constraint_error = cerr;
    return st;
  }
};

InverseKinematicsSolver::InverseKinematicsSolver(const Model& model, std::vector<IKMarkerTask> markers,
                                                 std::vector<IKCoordinateTask> coordinates,
                                                 InverseKinematicsOptions options)
    : impl_(std::make_unique<Impl>(model, std::move(markers), std::move(coordinates), options)) {}

InverseKinematicsSolver::~InverseKinematicsSolver() = default;

IKFrameStatus InverseKinematicsSolver::solve_frame(Eigen::VectorXd& q, const Eigen::VectorXd& targets, int frame) {
  return impl_->solve_frame(q, targets, frame, false);
}

InverseKinematicsResult InverseKinematicsSolver::solve(const Eigen::MatrixXd& marker_xyz, const Eigen::VectorXd& q_start) {
  const auto t0 = std::chrono::steady_clock::now();
  InverseKinematicsResult res;
  const Model& m = impl_->model;
  const Eigen::Index frames = marker_xyz.rows();
  res.q.resize(frames, m.nq());
  res.frames.resize(frames);
  Eigen::VectorXd q = q_start.size() == m.nq() ? q_start : m.default_q();
  int failed = 0;
  for (Eigen::Index f = 0; f < frames; ++f) {
    const Eigen::VectorXd targets = marker_xyz.row(f).transpose();
    res.frames[f] = impl_->solve_frame(q, targets, static_cast<int>(f), f == 0 && impl_->opt.robust_first_frame);
    res.q.row(f) = q.transpose();
    if (!res.frames[f].converged) ++failed;
  }
  if (failed) {
    res.status = failed == frames ? InverseKinematicsResult::Status::Failure : InverseKinematicsResult::Status::PartialFailure;
    res.message = std::to_string(failed) + " of " + std::to_string(frames) + " frames did not converge";
  }
  res.solve_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return res;
}

}  // namespace cohort
