#pragma once
// Settings that experts make by hand per trial, made from the model and the trial's data
// (issue 11): reserve actuators for static optimization and CMC, and CMC's task set.
//
// Reserve actuators sized automatically, so that static optimization and CMC run without a
// hand-made reserve file.
//
// A CoordinateActuator is put on every free coordinate (not locked, not prescribed, not the
// dependent of a coupler, not already actuated by a CoordinateActuator of the model): whether
// muscles can fully actuate a coordinate depends on their force-length-velocity state, which
// only the optimization knows, so every coordinate keeps a way out and the reserve share (the
// quality metric so_reserve_share) says how much it was used.
//
// Its optimal force F_r is chosen so that the reserve carries a small share s of the joint
// moment. With OpenSim's objective Σ a_i² + Σ c_j² and a muscle's moment a_i k_i, k_i =
// F0_i r_i (maximum isometric force × moment arm), the optimum for a moment τ on one
// coordinate has a_i = λ k_i and c = λ F_r, so the reserve's share of τ is F_r² / (F_r² + S),
// S = Σ k_i² over the muscles that act in τ's direction. F_r = sqrt(s / (1 − s) · S), with S
// the smaller of the two directions' sums (averaged over poses of the trial), gives at most
// the share s where muscles are far from their bounds; near saturation the reserve takes more,
// and the quality flag reports it.
// Where no muscle acts in one direction (or none at all: the residuals of a floating root), the
// reserve must produce the moment alone: F_r = the coordinate's peak inverse-dynamics moment,
// so its control stays within ±1 (a mass-based scale without ID: m g × 0.1 m, or m g).
// Controls are unbounded (−Inf, Inf) so the reserves never make a frame infeasible.
#include <Eigen/Core>

#include <string>
#include <vector>

#include "model/model.hpp"
#include "pipeline/store.hpp"
#include "solvers/table.hpp"

namespace cohort {

struct ReserveChoice {
  std::string name;        ///< "<coordinate>_reserve"
  int coordinate = -1;
  double optimal_force = 1;
  bool muscle_actuated = false;  ///< muscles act in both directions (the share metric applies)
  std::string why;               ///< how the optimal force was chosen, for the trial's record
};

struct ReserveSizingOptions {
  double share = 0.01;  ///< target share s of the joint moment where muscles act, in (0, 1)
  int poses = 10;       ///< poses of the trial over which S is averaged
};

/// The reserves of a model for a trial: `q` its coordinates (frames × nq, model units; empty:
/// the default pose), `id_forces` its inverse-dynamics generalized forces (columns named as
/// generalized_force_label; empty: the mass-based scale).
std::vector<ReserveChoice> automatic_reserves(const Model& model, const Eigen::MatrixXd& q, const Table& id_forces,
                                              const ReserveSizingOptions& options = {});

/// The reserves as an OpenSim ForceSet document (CoordinateActuators), as hand-made reserve
/// files are written, for force_set_files.
std::string reserve_force_set_xml(const Model& model, const std::vector<ReserveChoice>& reserves);

/// CMC's task set without a hand-made file (OpenSim's CMC_TaskSet document): one CMC_Joint per
/// free coordinate (not locked, not prescribed), gains from the closed-loop natural frequency
/// ω: kp = ω², kv = 2ω (critically damped; ω = 10 gives the tutorials' kp = 100, kv = 20), and
/// tracking weights normalised by each coordinate's range in the trial's coordinates `q`
/// (frames × nq, model units), w_j ∝ 1 / max(range_j, 1° or 1 cm)², scaled to a mean of 1, so that
/// a tracking error counts relative to the motion (the weights act with the slow target; the
/// fast target meets every task exactly). Each choice is appended to `choices` when given.
std::string derived_cmc_task_set(const Model& model, const Eigen::MatrixXd& q, double omega,
                                 std::vector<ChoiceRecord>* choices = nullptr);

}  // namespace cohort
