// Muscle-driven forward dynamics with CVODE. See forward_dynamics.hpp.
#include "solvers/forward_dynamics.hpp"

#include "model/passive_forces.hpp"


#include <Eigen/Cholesky>
#include <cmath>
#include <fmt/format.h>

#include "model/dynamics.hpp"
#include "model/error.hpp"
#include "model/geometry_path.hpp"
#include "solvers/cvode_integrator.hpp"
#include "solvers/static_optimization.hpp"

namespace cohort {

ForwardDynamicsModel make_forward_dynamics_model(const Model& model) {
  for (const CoordinateCoupler& c : model.couplers)
    if (c.enabled)
      throw InputError(model.file, c.line,
                       "CoordinateCouplerConstraint '" + c.name + "': forward simulation does not model constraints");
  for (const PointConstraintSpec& c : model.point_constraints)
    if (c.enabled)
      throw InputError(model.file, c.line, "PointConstraint '" + c.name + "': forward simulation does not model constraints");
  // the same classification of force elements as static optimization
  const StaticOptimizationModel so = make_static_optimization_model(model, true);
  ForwardDynamicsModel fd;
  fd.model = &model;
  fd.nq = model.nq();
  for (std::size_t j = 0; j < so.actuators.size(); ++j) {
    if (so.is_muscle[j]) {
      fd.muscles.push_back(so.actuators[j]);
      fd.muscle_models.push_back(so.muscles[j]);
    } else {
      fd.actuators.push_back(so.actuators[j]);
    }
  }
  fd.passive = so.passive;
  for (int i = 0; i < model.nq(); ++i)
    if (!model.coordinates[i].locked) fd.free_coordinates.push_back(i);
  return fd;
}

Eigen::VectorXd forward_dynamics_state(const ForwardDynamicsModel& fd, const Eigen::VectorXd& q,
                                       const Eigen::VectorXd& qd, double activation) {
  Eigen::VectorXd y(fd.state_size());
  y.head(fd.nq) = q;
  y.segment(fd.nq, fd.nq) = qd;
  y.tail(fd.muscle_count()).setConstant(activation);
  return y;
}

void forward_dynamics_derivative(const ForwardDynamicsModel& fd, Workspace& ws, const Eigen::VectorXd& y,
                                 const Eigen::VectorXd& u, const std::vector<Vec6>* f_ext, Eigen::VectorXd& ydot,
                                 MuscleOutputs* out) {
  const Model& model = *fd.model;
  const int nq = fd.nq, nm = fd.muscle_count();
  const Eigen::VectorXd q = y.head(nq), qd = y.segment(nq, nq);
  ydot.resize(fd.state_size());
  forward_kinematics(model, ws, q);
  compute_ground_subspaces(model, ws, q);

  Eigen::VectorXd tau = Eigen::VectorXd::Zero(nq), col(nq);
  if (out) {
    out->tendon_force.resize(nm);
    out->fiber_length.resize(nm);
    out->activation.resize(nm);
  }
  PathState path;
  for (int m = 0; m < nm; ++m) {
    const Force& f = model.forces[fd.muscles[m]];
    const MuscleModel& mm = fd.muscle_models[m];
    const double a = y[2 * nq + m];
    compute_path(model, ws, q, f.path, path);
    path_tension_jacobian(model, ws, q, f.path, path, col);
    const RigidTendonFiber fiber = rigid_tendon_fiber(mm, path.length, col.dot(qd), a);
    const double passive = mm.max_isometric_force *
                           passive_force_multiplier(mm, fiber.fiber_length / mm.optimal_fiber_length) *
                           std::cos(fiber.pennation);
    const double F = fiber.active_force + passive;
    tau.noalias() -= F * col;
    ydot[2 * nq + m] = activation_rate(mm, u[m], a);
    if (out) {
      out->tendon_force[m] = F;
      out->fiber_length[m] = fiber.fiber_length;
      out->activation[m] = std::clamp(a, mm.minimum_activation, 1.0);
    }
  }
  for (std::size_t j = 0; j < fd.actuators.size(); ++j) {
    actuator_generalized_force(model, ws, model.forces[fd.actuators[j]], col);
    tau.noalias() += u[nm + static_cast<Eigen::Index>(j)] * col;
  }
  for (int p : fd.passive) add_passive_generalized_force(model, ws, model.forces[p], q, qd, tau);
  // M_ff q̈_f = (τ − (C + G − Jᵀ f_ext))_f
  const Eigen::VectorXd bias = rnea(model, ws, q, qd, Eigen::VectorXd::Zero(nq), f_ext);
  const Eigen::MatrixXd& M = crba(model, ws, q);
  const Eigen::Index nf = static_cast<Eigen::Index>(fd.free_coordinates.size());
  Eigen::MatrixXd Mff(nf, nf);
  Eigen::VectorXd rhs(nf);
  for (Eigen::Index r = 0; r < nf; ++r) {
    rhs[r] = tau[fd.free_coordinates[r]] - bias[fd.free_coordinates[r]];
    for (Eigen::Index c = 0; c < nf; ++c) Mff(r, c) = M(fd.free_coordinates[r], fd.free_coordinates[c]);
  }
  const Eigen::VectorXd qdd_f = Mff.ldlt().solve(rhs);
  ydot.head(nq) = qd;
  ydot.segment(nq, nq).setZero();
  for (Eigen::Index r = 0; r < nf; ++r) ydot[nq + fd.free_coordinates[r]] = qdd_f[r];
  for (int i = 0; i < nq; ++i)
    if (model.coordinates[i].locked) ydot[i] = 0;
}

std::string IntegratorOptions::validate() const {
  if (!(relative_tolerance > 0)) return fmt::format("relative tolerance must be > 0, not {}", relative_tolerance);
  if (!(absolute_tolerance > 0)) return fmt::format("absolute tolerance must be > 0, not {}", absolute_tolerance);
  if (!(max_step >= 0)) return fmt::format("maximum step must be >= 0 (0: none), not {}", max_step);
  if (!(min_step >= 0)) return fmt::format("minimum step must be >= 0 (0: none), not {}", min_step);
  if (max_step > 0 && min_step > max_step) return "minimum step exceeds the maximum step";
  if (max_steps < 1) return fmt::format("maximum number of steps must be >= 1, not {}", max_steps);
  return {};
}

// CVODE through solvers/cvode_integrator, with CVODE's own defaults for failed steps and a
// fresh initial step at every reset (as a plain CVODE run)
struct ForwardIntegrator::Impl {
  const ForwardDynamicsModel& fd;
  Workspace ws;
  Eigen::VectorXd u;
  std::vector<Vec6> fext;
  const ControlFunction* controls = nullptr;
  const LoadFunction* loads = nullptr;
  CvodeIntegrator cvode;

  static CvodeIntegrator::Options cvode_options(const IntegratorOptions& o) {
    if (const std::string e = o.validate(); !e.empty()) throw InputError("integrator options", 0, e);
    CvodeIntegrator::Options c;
    c.relative_tolerance = o.relative_tolerance;
    c.absolute_tolerance = o.absolute_tolerance;
    c.max_step = o.max_step;
    c.min_step = o.min_step;
    c.max_steps = o.max_steps;
    c.max_error_test_fails = 7;
    c.max_convergence_fails = 10;
    c.reuse_last_step = false;
    return c;
  }
  // ẏ under the controls (and loads) of the current advance
  void rhs(double t, const Eigen::VectorXd& y, Eigen::VectorXd& ydot) {
    u.resize(fd.control_size());
    (*controls)(t, u);
    const std::vector<Vec6>* f_ext = nullptr;
    if (loads) {
      forward_kinematics(*fd.model, ws, y.head(fd.nq));
      fext.assign(fd.model->bodies.size(), Vec6::Zero());
      (*loads)(t, ws, fext);
      f_ext = &fext;
    }
    forward_dynamics_derivative(fd, ws, y, u, f_ext, ydot);
  }
  Impl(const ForwardDynamicsModel& f, const IntegratorOptions& o)
      : fd(f), ws(*f.model),
        cvode(static_cast<int>(f.state_size()),
              [this](double t, const Eigen::VectorXd& y, Eigen::VectorXd& ydot) { rhs(t, y, ydot); }, cvode_options(o)) {
    cvode.reset(0.0, Eigen::VectorXd::Zero(f.state_size()));
  }
};

ForwardIntegrator::ForwardIntegrator(const ForwardDynamicsModel& fd, const IntegratorOptions& options)
    : impl_(std::make_unique<Impl>(fd, options)) {}

ForwardIntegrator::~ForwardIntegrator() = default;

void ForwardIntegrator::reset(double t0, const Eigen::VectorXd& y0) {
  Impl& s = *impl_;
  if (y0.size() != s.fd.state_size())
    throw InputError(s.fd.model->file, 0, fmt::format("forward simulation: the state has {} values, the model needs {}", y0.size(),
                                 s.fd.state_size()));
  s.cvode.reset(t0, y0);
}

ForwardIntegrator::Result ForwardIntegrator::advance(double t_end, const ControlFunction& controls,
                                                     const LoadFunction* loads) {
  Impl& s = *impl_;
  Result r;
  s.controls = &controls;
  s.loads = loads;
  r.ok = s.cvode.advance(t_end, {}, &r.message, &r.steps);
  return r;
}

double ForwardIntegrator::time() const { return impl_->cvode.time(); }
const Eigen::VectorXd& ForwardIntegrator::state() const { return impl_->cvode.state(); }

}  // namespace cohort
