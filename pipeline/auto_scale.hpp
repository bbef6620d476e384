#pragma once
// A ScaleTool setup made from the generic model and the static trial alone (issue 11), for
// subjects whose experiment names no scale setup: no hand-made measurement set is needed.
//
// Measurements: each body with markers is scaled uniformly (X Y Z) by the marker pairs that lie
// on that body — their distance does not depend on the pose, so the static trial's posture
// does not matter — whose generic-model distance is at least min_pair_m and at least half of
// the body's longest pair (the long pairs; a short pair's ratio is mostly noise), among the
// markers that the static trial has in most frames of its span. The ScaleTool averages
// the pairs' distance ratios (OpenSim's measurement scale factor).
// A body without such a pair (no markers, or markers too close together) takes the measurement
// of its nearest scaled ancestor, else of its nearest scaled descendant, so chains of small
// bodies scale with the segment they belong to; one with none keeps its size (reported).
// Marker placement: every model marker the static trial has, weight 1, over the same time
// range; OpenSim's MarkerPlacer then moves the markers whose <fixed> is false.
// Mass: preserve_mass_distribution (the subject's mass shared as in the generic model).
#include <string>
#include <vector>

#include "model/model.hpp"
#include "pipeline/trc.hpp"

namespace cohort {

struct AutomaticScaleOptions {
  double min_pair_m = 0.05;  ///< shortest marker-pair distance used, in the generic model (m)
};

struct AutomaticScaleSetup {
  std::string xml;                  ///< the ScaleTool document
  std::vector<std::string> notes;   ///< per body: its pairs, or whose measurement it takes
  int measured_bodies = 0;          ///< bodies with their own marker pairs
};

/// The setup for `generic` and the static trial `static_trial` (read from `static_path`,
/// which the setup names). Throws InputError when no body has a usable pair.
AutomaticScaleSetup automatic_scale_setup(const Model& generic, const MarkerTable& static_trial,
                                          const std::string& static_path, const AutomaticScaleOptions& options = {});

}  // namespace cohort
