#pragma once
// SUNDIALS' CVODE behind a small interface: BDF with a dense Newton solver and a
// difference-quotient Jacobian, for the stiff musculoskeletal state (activation and fiber
// dynamics beside the multibody). Computed muscle control integrates each window with it, and
// forward simulation (solvers/forward_dynamics) its whole span. CVODE's own error messages are
// kept for the failure message instead of going to stderr.
#include <Eigen/Core>

#include <functional>
#include <memory>
#include <string>

namespace cohort {

/// A stiff ODE integrator (CVODE BDF, dense Newton with difference-quotient Jacobian) on
/// ẏ = f(t, y). One per thread; it owns its SUNDIALS context.
class CvodeIntegrator {
 public:
  using Rhs = std::function<void(double t, const Eigen::VectorXd& y, Eigen::VectorXd& ydot)>;
  struct Options {
    double relative_tolerance = 1e-6, absolute_tolerance = 1e-8;
    double max_step = 0, min_step = 0;  ///< 0: none
    int max_steps = 20000;              ///< per advance
    /// CVODE's limits of error-test and corrector failures per step (its defaults: 7, 10).
    int max_error_test_fails = 20, max_convergence_fails = 50;
    /// After reset(), start from the step the last advance ended with (CMC restarts every
    /// window, and CVODE would otherwise ramp up from a tiny step each time).
    bool reuse_last_step = true;
  };
  CvodeIntegrator(int n, Rhs rhs, const Options& options);
  ~CvodeIntegrator();
  CvodeIntegrator(const CvodeIntegrator&) = delete;
  CvodeIntegrator& operator=(const CvodeIntegrator&) = delete;
  /// Restarts at t0 from y0 (needed after a discontinuity of the right-hand side).
  void reset(double t0, const Eigen::VectorXd& y0);
  /// Integrates to t_end; `on_step` (may be empty) sees every internal step (t, y).
  /// false with `message` on failure (the state is that of the last good step).
  bool advance(double t_end, const std::function<void(double, const Eigen::VectorXd&)>& on_step,
               std::string* message = nullptr, long* steps = nullptr);
  double time() const;
  const Eigen::VectorXd& state() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace cohort
