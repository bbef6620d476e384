#include "solvers/cvode_integrator.hpp"

#include <cvode/cvode.h>
#include <nvector/nvector_serial.h>
#include <sundials/sundials_context.h>
#include <sunlinsol/sunlinsol_dense.h>
#include <sunmatrix/sunmatrix_dense.h>

#include <cstdlib>
#include <stdexcept>

namespace cohort {

struct CvodeIntegrator::Impl {
  int n = 0;
  Rhs rhs;
  Options opt;
  SUNContext ctx = nullptr;
  void* mem = nullptr;
  N_Vector y = nullptr;
  SUNMatrix A = nullptr;
  SUNLinearSolver LS = nullptr;
  Eigen::VectorXd ye, ydot_e, yout;
  double t = 0;
  double last_step = 0;  // the step CVODE would take next, at the end of the last advance
  bool initialised = false;
  std::string error;     // CVODE's last error message

  static int f(realtype t, N_Vector y, N_Vector ydot, void* data) {
    Impl* self = static_cast<Impl*>(data);
    const Eigen::Map<const Eigen::VectorXd> ym(N_VGetArrayPointer(y), self->n);
    self->ye = ym;
    self->rhs(t, self->ye, self->ydot_e);
    if (!self->ydot_e.allFinite()) return 1;  // recoverable: CVODE retries a smaller step
    Eigen::Map<Eigen::VectorXd>(N_VGetArrayPointer(ydot), self->n) = self->ydot_e;
    return 0;
  }
};

CvodeIntegrator::CvodeIntegrator(int n, Rhs rhs, const Options& options) : impl_(std::make_unique<Impl>()) {
  Impl& I = *impl_;
  I.n = n;
  I.rhs = std::move(rhs);
  I.opt = options;
  I.ye.resize(n);
  I.ydot_e.resize(n);
  I.yout = Eigen::VectorXd::Zero(n);
  if (SUNContext_Create(nullptr, &I.ctx) != 0) throw std::runtime_error("SUNContext_Create failed");
  I.y = N_VNew_Serial(n, I.ctx);
  I.A = SUNDenseMatrix(n, n, I.ctx);
  I.LS = SUNLinSol_Dense(I.y, I.A, I.ctx);
  I.mem = CVodeCreate(CV_BDF, I.ctx);
  if (!I.y || !I.A || !I.LS || !I.mem) throw std::runtime_error("CVODE: allocation failed");
  CVodeSetErrHandlerFn(
      I.mem, [](int, const char*, const char*, char* msg, void* data) { static_cast<Impl*>(data)->error = msg; }, &I);
}

CvodeIntegrator::~CvodeIntegrator() {
  Impl& I = *impl_;
  if (I.mem) CVodeFree(&I.mem);
  if (I.LS) SUNLinSolFree(I.LS);
  if (I.A) SUNMatDestroy(I.A);
  if (I.y) N_VDestroy(I.y);
  if (I.ctx) SUNContext_Free(&I.ctx);
}

void CvodeIntegrator::reset(double t0, const Eigen::VectorXd& y0) {
  Impl& I = *impl_;
  Eigen::Map<Eigen::VectorXd>(N_VGetArrayPointer(I.y), I.n) = y0;
  if (!I.initialised) {
    CVodeInit(I.mem, &Impl::f, t0, I.y);
    CVodeSetUserData(I.mem, &I);
    CVodeSetLinearSolver(I.mem, I.LS, I.A);
    I.initialised = true;
  } else {
    CVodeReInit(I.mem, t0, I.y);
  }
  CVodeSStolerances(I.mem, I.opt.relative_tolerance, I.opt.absolute_tolerance);
  if (I.opt.max_step > 0) CVodeSetMaxStep(I.mem, I.opt.max_step);
  if (I.opt.min_step > 0) CVodeSetMinStep(I.mem, I.opt.min_step);
  CVodeSetMaxNumSteps(I.mem, I.opt.max_steps);
  CVodeSetMaxErrTestFails(I.mem, I.opt.max_error_test_fails);
  CVodeSetMaxConvFails(I.mem, I.opt.max_convergence_fails);
  if (I.opt.reuse_last_step && I.last_step > 0) CVodeSetInitStep(I.mem, I.last_step);
  I.t = t0;
  I.yout = y0;
}

bool CvodeIntegrator::advance(double t_end, const std::function<void(double, const Eigen::VectorXd&)>& on_step,
                              std::string* message, long* steps) {
  Impl& I = *impl_;
  if (t_end <= I.t) return true;
  CVodeSetStopTime(I.mem, t_end);
  long taken = 0;
  while (I.t < t_end) {
    realtype tret = I.t;
    const int flag = CVode(I.mem, t_end, I.y, &tret, CV_ONE_STEP);
    if (flag < 0) {
      if (message) {
        char* name = CVodeGetReturnFlagName(flag);
        *message = std::string("CVODE failed at t = ") + std::to_string(I.t) + ": " + (name ? name : "?") +
                   (I.error.empty() ? "" : " (" + I.error + ")");
        free(name);
      }
      if (steps) *steps += taken;
      return false;
    }
    ++taken;
    if (taken > I.opt.max_steps) {
      if (message) *message = "more than " + std::to_string(I.opt.max_steps) + " integrator steps in one window at t = " + std::to_string(tret);
      if (steps) *steps += taken;
      return false;
    }
    I.t = tret;
    realtype hcur = 0;
    if (CVodeGetCurrentStep(I.mem, &hcur) == CV_SUCCESS && hcur > 0) I.last_step = hcur;
    I.yout = Eigen::Map<const Eigen::VectorXd>(N_VGetArrayPointer(I.y), I.n);
    if (on_step) on_step(I.t, I.yout);
    if (flag == CV_TSTOP_RETURN) break;
  }
  if (steps) *steps += taken;
  return true;
}

double CvodeIntegrator::time() const { return impl_->t; }
const Eigen::VectorXd& CvodeIntegrator::state() const { return impl_->yout; }

}  // namespace cohort
