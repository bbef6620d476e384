#include "solvers/inverse_kinematics.hpp"

#include <ceres/ceres.h>
#include <ceres/tiny_solver.h>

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
};

// The same residuals for Ceres' TinySolver (dense Levenberg-Marquardt without bounds and
// with almost no overhead), used for the warm-started frames.
struct TinyFrameCost {
  typedef double Scalar;
  enum { NUM_RESIDUALS = Eigen::Dynamic, NUM_PARAMETERS = Eigen::Dynamic };
  const FrameCost* cost = nullptr;
  mutable Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> J;
  int NumResiduals() const { return cost->num_residuals(); }
  int NumParameters() const { return cost->parameter_block_sizes()[0]; }
  bool operator()(const double* x, double* residuals, double* jacobian) const {
    double* jr = nullptr;
    if (jacobian) {
      J.resize(NumResiduals(), NumParameters());
      jr = J.data();
    }
    const double* params[1] = {x};
    if (!cost->Evaluate(params, residuals, jacobian ? &jr : nullptr)) return false;
    if (jacobian) Eigen::Map<Eigen::MatrixXd>(jacobian, NumResiduals(), NumParameters()) = J;
    return true;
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

  // a warm-started frame: TinySolver first; Ceres with bounds when it fails or leaves a range
  double run_fast(Stage& s, Eigen::VectorXd& q, const Eigen::VectorXd& targets, int frame, int& iterations,
                  bool& converged) {
    const auto& free = s.cost->free();
    Eigen::VectorXd x(free.size());
    for (std::size_t i = 0; i < free.size(); ++i) x[i] = q[free[i]];
    s.cost->set_frame(&q, &targets, frame);
    TinyFrameCost f;
    f.cost = s.cost;
    ceres::TinySolver<TinyFrameCost> tiny;
    tiny.options.max_num_iterations = opt.max_iterations;
    tiny.options.gradient_tolerance = 1e-14;
    tiny.options.parameter_tolerance = 1e-1 * opt.accuracy;
    tiny.options.function_tolerance = 1e-16;
    // nearly Gauss-Newton from the first step: warm starts are close, so undamped steps converge
    // quadratically (the damping still grows if a step fails)
    tiny.options.initial_trust_region_radius = 1e10;
    const auto summary = tiny.Solve(f, &x);
    iterations += summary.iterations;
    bool ok = summary.status != ceres::TinySolver<TinyFrameCost>::HIT_MAX_ITERATIONS && x.allFinite();
    for (std::size_t i = 0; ok && i < free.size(); ++i) {
      const Coordinate& c = model.coordinates[free[i]];
      if (c.clamped && (x[i] < c.range_min || x[i] > c.range_max)) ok = false;
    }
    if (!ok) return run_stage(s, q, targets, frame, iterations, converged);
    converged = true;
    Eigen::VectorXd qn;
    s.cost->expand(x.data(), qn, false);
    q = qn;
    return summary.final_cost;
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
