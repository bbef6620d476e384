#pragma once
// External loads of a trial at the times of its kinematics: the ExternalLoads data file
// splined per column (cubic interpolating GCV splines when there are 4 rows or more, linear
// for 2-3, constant for 1, as OpenSim's ExternalForce), the force (and torque) rotated from
// force_expressed_in_body and the point carried from point_expressed_in_body into ground at
// each frame's pose.
#include <vector>

#include "model/model.hpp"
#include "pipeline/external_loads.hpp"
#include "solvers/inverse_dynamics.hpp"

namespace cohort {

/// `q` holds the coordinates (frames x nq, model units) at `times`.
std::vector<ExternalLoadSeries> external_load_series(const Model& model, const ExternalLoads& loads,
                                                     const Eigen::VectorXd& times, const Eigen::MatrixXd& q);

/// Which forces `forces_to_exclude` removes: "All", "Actuators", "Muscles" (any case) and
/// force names; names that match nothing are reported in `warnings`.
std::vector<bool> forces_excluded(const Model& model, const std::vector<std::string>& exclude,
                                  std::vector<std::string>* warnings);

}  // namespace cohort
