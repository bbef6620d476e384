#pragma once
// Muscle-driven forward dynamics, integrated with SUNDIALS CVODE.
//
// State y = [q (nq), q̇ (nq), a (muscles)]: the multibody coordinates and speeds and one
// activation per muscle. Controls u = [excitations (muscles), controls (other actuators)].
//
//   da/dt = activation_rate(u, a)                      (first-order activation dynamics,
//                                                       model/muscle.hpp, as OpenSim's Thelen2003Muscle)
//   F_m   = F_active(a, l_MT, v_MT) + F_max f_PE(l̃) cos α   (rigid tendon: the fiber follows the
//                                                       musculotendon length; model/muscle.hpp)
//   τ     = Σ_m −F_m ∂L_m/∂q + Σ_j u_j F_opt,j e_j + τ_passive
//   M_ff q̈_f = (τ − C − G + Σ Jᵀ f_ext)_f,  q̈ = 0 on locked coordinates
//
// The reduced system on the free coordinates uses CRBA and RNEA (M is small here), which also
// serves locked coordinates; kinematic constraints (couplers, point constraints) are not
// modelled and a model that has enabled ones is refused.
#include <Eigen/Core>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "model/muscle.hpp"
#include "model/workspace.hpp"

namespace cohort {

/// What acts in a forward simulation, built once per model.
struct ForwardDynamicsModel {
  const Model* model = nullptr;
  std::vector<int> muscles;                ///< force indices of the muscles, ForceSet order
  std::vector<MuscleModel> muscle_models;  ///< per muscle
  std::vector<int> actuators;              ///< CoordinateActuator / PointActuator / TorqueActuator
  std::vector<int> passive;                ///< CoordinateLimitForce
  std::vector<int> free_coordinates;       ///< not locked
  int nq = 0;
  int muscle_count() const { return static_cast<int>(muscles.size()); }
  int state_size() const { return 2 * nq + muscle_count(); }
  int control_size() const { return muscle_count() + static_cast<int>(actuators.size()); }
};

/// The enabled muscles, actuators and passive elements of `model`. InputError on a force
/// element that would act and is not modelled, or on enabled kinematic constraints.
ForwardDynamicsModel make_forward_dynamics_model(const Model& model);

/// The state at rest in a pose: y = [q, 0, a] with every activation `activation`.
Eigen::VectorXd forward_dynamics_state(const ForwardDynamicsModel& fd, const Eigen::VectorXd& q,
                                       const Eigen::VectorXd& qd, double activation);

/// Per-muscle quantities of one evaluation (filled on request).
struct MuscleOutputs {
  Eigen::VectorXd tendon_force;   ///< N, along the tendon
  Eigen::VectorXd fiber_length;   ///< m
  Eigen::VectorXd activation;     ///< clamped as the force uses it
};

/// ẏ at state y under controls u (size control_size()) and external spatial forces per body
/// (body frame, about the origin; may be null). `muscles` (optional) receives the forces.
void forward_dynamics_derivative(const ForwardDynamicsModel& fd, Workspace& ws, const Eigen::VectorXd& y,
                                 const Eigen::VectorXd& u, const std::vector<Vec6>* f_ext,
                                 Eigen::VectorXd& ydot, MuscleOutputs* muscles = nullptr);

struct IntegratorOptions {
  double relative_tolerance = 1e-6;  ///< CVODE's reltol. Default 1e-6.
  double absolute_tolerance = 1e-8;  ///< CVODE's abstol on every state. Default 1e-8.
  double max_step = 0;               ///< s; 0: no bound. Default 0.
  double min_step = 0;               ///< s; 0: no bound. Default 0.
  int max_steps = 20000;             ///< per advance() call. Default 20000.
  /// Empty when valid, else why not.
  std::string validate() const;
};

/// Controls as functions of time: fills u (already sized control_size()).
using ControlFunction = std::function<void(double t, Eigen::VectorXd& u)>;
/// External loads at time t, the poses of the state in ws: fills f_ext (sized to the bodies,
/// zeroed on entry) as spatial forces per body.
using LoadFunction = std::function<void(double t, const Workspace& ws, std::vector<Vec6>& f_ext)>;

/// CVODE (BDF, Newton with a dense linear solver and difference-quotient Jacobian) on the
/// state of a ForwardDynamicsModel. One per thread.
class ForwardIntegrator {
 public:
  ForwardIntegrator(const ForwardDynamicsModel& fd, const IntegratorOptions& options = {});
  ~ForwardIntegrator();
  ForwardIntegrator(const ForwardIntegrator&) = delete;
  ForwardIntegrator& operator=(const ForwardIntegrator&) = delete;

  /// Starts (again) at time t0 from y0.
  void reset(double t0, const Eigen::VectorXd& y0);

  struct Result {
    bool ok = true;
    std::string message;  ///< CVODE's failure, with the time it stopped at
    long steps = 0;       ///< internal steps taken in this call
  };
  /// Integrates from the current time to t_end under `controls` (and `loads`, may be null).
  Result advance(double t_end, const ControlFunction& controls, const LoadFunction* loads = nullptr);

  double time() const;
  const Eigen::VectorXd& state() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace cohort
