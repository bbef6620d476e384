#include "pipeline/automatic_settings.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <sstream>

#include "model/error.hpp"
#include "model/geometry_path.hpp"
#include "model/kinematics.hpp"
#include "model/workspace.hpp"
#include "solvers/inverse_dynamics.hpp"

namespace cohort {

std::vector<ReserveChoice> automatic_reserves(const Model& model, const Eigen::MatrixXd& q, const Table& id_forces,
                                              const ReserveSizingOptions& options) {
  if (!(options.share > 0 && options.share < 1))
    throw InputError("", 0, fmt::format("the reserves' target share must lie in (0, 1), not {}", options.share));
  const int nq = model.nq();
  std::vector<bool> free(nq, true);
  for (int k = 0; k < nq; ++k) free[k] = !model.coordinates[k].locked && !model.coordinates[k].prescribed;
  for (const auto& c : model.couplers)
    if (c.enabled && c.dependent >= 0) free[c.dependent] = false;
  for (const Force& f : model.forces)
    if (f.enabled && f.type == "CoordinateActuator" && f.coordinate >= 0) free[f.coordinate] = false;

  // S+ and S−: Σ (F0 r)² over the muscles acting in each direction, averaged over poses
  Eigen::VectorXd s_pos = Eigen::VectorXd::Zero(nq), s_neg = Eigen::VectorXd::Zero(nq);
  std::vector<Eigen::VectorXd> poses;
  if (q.rows() == 0) {
    poses.push_back(model.default_q());
  } else {
    const int n = std::max(1, std::min<int>(options.poses, static_cast<int>(q.rows())));
    for (int i = 0; i < n; ++i) {
      const Eigen::Index row = n == 1 ? 0 : static_cast<Eigen::Index>(std::llround(double(i) * (q.rows() - 1) / (n - 1)));
      poses.push_back(q.row(row).transpose());
    }
  }
  Workspace ws(model);
  Eigen::VectorXd partial(nq), r(nq);
  for (const auto& p : poses) {
    forward_kinematics(model, ws, p, Eigen::VectorXd::Zero(nq));
    for (const Force& f : model.forces) {
      if (!f.enabled || f.category != Force::Category::Muscle) continue;
      geometry_path_moment_arms(model, ws, p, f.path, partial);
      coupled_moment_arms(model, p, partial, r);
      const double k0 = f.max_isometric_force * std::cos(f.pennation_angle_at_optimal);
      for (int k = 0; k < nq; ++k) {
        const double k2 = (k0 * r[k]) * (k0 * r[k]);
        if (r[k] > 1e-6) s_pos[k] += k2 / poses.size();
        if (r[k] < -1e-6) s_neg[k] += k2 / poses.size();
      }
    }
  }

  const double weight = model.total_mass() * model.gravity.norm();
  std::vector<ReserveChoice> out;
  for (int k = 0; k < nq; ++k) {
    if (!free[k]) continue;
    const Coordinate& c = model.coordinates[k];
    const bool rot = c.motion == MotionType::Rotational;
    ReserveChoice rc;
    rc.name = c.name + "_reserve";
    rc.coordinate = k;
    const double S = std::min(s_pos[k], s_neg[k]);
    if (S > 0) {
      rc.muscle_actuated = true;
      rc.optimal_force = std::sqrt(options.share / (1 - options.share) * S);
      rc.why = fmt::format("muscles act both ways (sqrt of the smaller sum of (F0 r)^2: {:.3g} {}): {:.3g}% target share",
                           std::sqrt(S), rot ? "N m" : "N", 100 * options.share);
    } else {
      const int col = id_forces.rows() > 0 ? id_forces.column(generalized_force_label(model, k)) : -1;
      const double peak = col >= 0 ? id_forces.data.col(col).cwiseAbs().maxCoeff() : 0;
      if (col >= 0 && std::isfinite(peak) && peak > 0) {
        rc.optimal_force = std::max(peak, 1.0);
        rc.why = fmt::format("{}: the peak inverse-dynamics {}", s_pos[k] + s_neg[k] > 0 ? "muscles act one way only"
                                                                                           : "no muscle acts on it",
                             rot ? "moment" : "force");
      } else {
        rc.optimal_force = std::max(1.0, rot ? 0.1 * weight : weight);
        rc.why = std::string(s_pos[k] + s_neg[k] > 0 ? "muscles act one way only" : "no muscle acts on it") +
                 ", no inverse dynamics: " + (rot ? "body weight x 0.1 m" : "body weight");
      }
    }
    out.push_back(rc);
  }
  return out;
}

std::string reserve_force_set_xml(const Model& model, const std::vector<ReserveChoice>& reserves) {
  std::ostringstream x;
  x << "<?xml version=\"1.0\" encoding=\"UTF-8\" ?>\n<OpenSimDocument Version=\"40000\">\n"
    << "<ForceSet name=\"cohort_automatic_reserves\">\n<objects>\n";
  for (const auto& r : reserves) {
    x << fmt::format("<CoordinateActuator name=\"{}\">\n  <!-- {} -->\n  <min_control>-Inf</min_control>\n"
                     "  <max_control>Inf</max_control>\n  <coordinate>{}</coordinate>\n"
                     "  <optimal_force>{}</optimal_force>\n</CoordinateActuator>\n",
                     r.name, r.why, model.coordinates[r.coordinate].name, r.optimal_force);
  }
  x << "</objects>\n<groups/>\n</ForceSet>\n</OpenSimDocument>\n";
  return x.str();
}

std::string derived_cmc_task_set(const Model& model, const Eigen::MatrixXd& q, double omega,
                                 std::vector<ChoiceRecord>* choices) {
  if (!(omega > 0)) throw InputError("", 0, fmt::format("the closed-loop frequency must be positive, not {}", omega));
  if (choices) {
    choices->push_back({"cmc.kp", omega * omega, fmt::format("closed-loop natural frequency {} rad/s, critically damped: w^2", omega)});
    choices->push_back({"cmc.kv", 2 * omega, "2 w"});
  }
  std::vector<int> free;
  std::vector<double> weight;
  for (int k = 0; k < model.nq(); ++k) {
    const Coordinate& c = model.coordinates[k];
    if (c.locked || c.prescribed) continue;
    const double floor = c.motion == MotionType::Rotational ? M_PI / 180 : 0.01;
    const double range = q.rows() > 0 && k < q.cols() ? q.col(k).maxCoeff() - q.col(k).minCoeff() : 0;
    free.push_back(k);
    weight.push_back(1 / std::pow(std::max(range, floor), 2));
  }
  double mean = 0;
  for (double v : weight) mean += v / weight.size();
  std::ostringstream x;
  x << "<?xml version=\"1.0\" encoding=\"UTF-8\" ?>\n<OpenSimDocument Version=\"40000\">\n"
    << "<CMC_TaskSet name=\"cohort\">\n<objects>\n";
  for (std::size_t i = 0; i < free.size(); ++i) {
    const Coordinate& c = model.coordinates[free[i]];
    const double wi = weight[i] / mean;
    if (choices) choices->push_back({"cmc.weight." + c.name, wi, "1 / range^2 of the coordinate in the trial, mean 1"});
    x << fmt::format("<CMC_Joint name=\"{0}\"><on>true</on><weight>{3} 1 1</weight><active>true false false</active>"
                     "<kp>{1} 1 1</kp><kv>{2} 1 1</kv><ka>1 1 1</ka><coordinate>{0}</coordinate></CMC_Joint>\n",
                     c.name, omega * omega, 2 * omega, wi);
  }
  x << "</objects>\n<groups/>\n</CMC_TaskSet>\n</OpenSimDocument>\n";
  return x.str();
}

}  // namespace cohort
