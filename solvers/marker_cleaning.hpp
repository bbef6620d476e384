#pragma once
// Marker trouble found before inverse kinematics (issue 11): swapped labels and spikes are
// detected against the rigidity of the model's segments and left out of IK (set missing), and
// a marker missing for longer than a threshold is dropped from the trial.
//
// Rigid clusters: the markers that the model fixes on one body (after scaling and marker
// placement, their distances are the subject's). In each frame, a marker whose distances to the
// other visible markers of its body differ from the model's by more than `tolerance_m` for
// most of them (more than half, at least two) is an outlier in that frame (a spike). A swap of
// two labels breaks the distances of both markers and of their partners too: when exchanging
// two markers' positions makes every distance of the body right again, those two are the
// outliers. Both kinds are left out of that frame (set missing). Bodies with fewer than three
// visible markers cannot say which marker is wrong and are not checked in that frame. A marker
// whose longest run of missing (or removed) samples exceeds `max_gap_s` is dropped from the
// whole trial, with a record, rather than gap-filled by IK's frame-by-frame omission.
#include <Eigen/Core>
#include <string>
#include <vector>

#include "model/model.hpp"

namespace cohort {

struct MarkerCleaningOptions {
  double tolerance_m = 0.02;  ///< distance change that marks an outlier (m). Default 2 cm.
  double max_gap_s = 0.5;     ///< a longer gap drops the marker from the trial (s). Default 0.5.
  std::string validate() const;
};

struct MarkerCleaningReport {
  long outlier_samples = 0;              ///< marker samples set missing as outliers
  std::vector<std::string> outliers;     ///< per marker with outliers: "NAME: n frames (t0-t1 s)"
  std::vector<std::string> dropped;      ///< markers dropped for a long gap: "NAME: gap of x s"
};

/// Cleans marker positions in place against `model`'s marker set: `names` per marker, `time` per
/// row (uniformly sampled), `xyz` rows x (3 x markers) in metres, NaN where missing (a
/// MarkerTable's fields). Markers the model lacks are left alone.
MarkerCleaningReport clean_markers(const Model& model, const std::vector<std::string>& names, const Eigen::VectorXd& time,
                                   Eigen::MatrixXd& xyz, const MarkerCleaningOptions& options = {});

}  // namespace cohort
