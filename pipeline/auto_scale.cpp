#include "pipeline/auto_scale.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <map>

#include "model/error.hpp"
#include "pipeline/svg.hpp"

namespace cohort {


AutomaticScaleSetup automatic_scale_setup(const Model& generic, const MarkerTable& trc, const std::string& static_path,
                                          const AutomaticScaleOptions& options) {
  if (trc.num_frames() == 0) throw InputError(static_path, 0, "the static trial holds no frame");
  // the model markers the static trial has in most of its frames
  std::vector<int> usable;  // model marker indices
  for (int k = 0; k < trc.num_markers(); ++k) {
    const int im = generic.marker_index(trc.names[k]);
    if (im < 0) continue;
    int present = 0;
    for (Eigen::Index r = 0; r < trc.num_frames(); ++r) present += trc.xyz.block<1, 3>(r, 3 * k).allFinite();
    if (2 * present > trc.num_frames()) usable.push_back(im);
  }
  const int nb = generic.nbodies();
  // each body's long same-body pairs
  std::vector<std::vector<std::pair<int, int>>> pairs(nb);
  for (int b = 1; b < nb; ++b) {
    std::vector<int> on;
    for (int im : usable)
      if (generic.markers[im].body == b) on.push_back(im);
    double longest = 0;
    for (std::size_t i = 0; i < on.size(); ++i)
      for (std::size_t j = i + 1; j < on.size(); ++j)
        longest = std::max(longest, (generic.markers[on[i]].location - generic.markers[on[j]].location).norm());
    for (std::size_t i = 0; i < on.size(); ++i)
      for (std::size_t j = i + 1; j < on.size(); ++j) {
        const double d = (generic.markers[on[i]].location - generic.markers[on[j]].location).norm();
        if (d >= options.min_pair_m && d >= 0.5 * longest) pairs[b].emplace_back(on[i], on[j]);
      }
  }
  AutomaticScaleSetup out;
  // the measurement that scales each body: its own, else its nearest scaled ancestor's, else
  // its nearest scaled descendant's (breadth first)
  std::vector<int> source(nb, -1);
  for (int b = 1; b < nb; ++b)
    if (!pairs[b].empty()) {
      source[b] = b;
      ++out.measured_bodies;
    }
  if (out.measured_bodies == 0)
    throw InputError(static_path, 0,
                     fmt::format("no body of the model {} has two markers of the static trial at least {} m apart, so it "
                                 "cannot be scaled automatically; give a ScaleTool setup (parameters.scale.setup)",
                                 generic.file, options.min_pair_m));
  for (int b = 1; b < nb; ++b) {
    if (source[b] >= 0) continue;
    for (int a = generic.bodies[b].parent; a > 0 && source[b] < 0; a = generic.bodies[a].parent)
      if (!pairs[a].empty()) source[b] = a;
  }
  for (int b = 1; b < nb; ++b) {
    if (source[b] >= 0) continue;
    std::vector<int> frontier = {b};
    while (!frontier.empty() && source[b] < 0) {
      std::vector<int> next;
      for (int f : frontier)
        for (int c = 1; c < nb; ++c)
          if (generic.bodies[c].parent == f) {
            if (!pairs[c].empty() && source[b] < 0) source[b] = c;
            next.push_back(c);
          }
      frontier = next;
    }
  }
  std::map<int, std::vector<int>> scaled_by;  // measured body -> bodies it scales
  for (int b = 1; b < nb; ++b) {
    if (source[b] >= 0) scaled_by[source[b]].push_back(b);
    if (source[b] == b) {
      std::string list;
      for (const auto& [i, j] : pairs[b]) list += (list.empty() ? "" : ", ") + generic.markers[i].name + "-" + generic.markers[j].name;
      out.notes.push_back(generic.bodies[b].name + ": " + list);
    } else if (source[b] > 0) {
      out.notes.push_back(generic.bodies[b].name + ": as " + generic.bodies[source[b]].name);
    } else {
      out.notes.push_back(generic.bodies[b].name + ": not scaled (no marker pair on it or its chain)");
    }
  }

  const std::string range = fmt::format("{} {}", trc.time[0], trc.time[trc.num_frames() - 1]);
  std::string x = "<?xml version=\"1.0\" encoding=\"UTF-8\" ?>\n<OpenSimDocument Version=\"40000\">\n"
                  "<ScaleTool name=\"automatic\">\n  <mass>-1</mass>\n"
                  "  <GenericModelMaker>\n    <model_file>Unassigned</model_file>\n"
                  "    <marker_set_file>Unassigned</marker_set_file>\n  </GenericModelMaker>\n"
                  "  <ModelScaler>\n    <apply>true</apply>\n    <scaling_order> measurements</scaling_order>\n"
                  "    <MeasurementSet>\n      <objects>\n";
  for (const auto& [b, bodies] : scaled_by) {
    x += fmt::format("        <Measurement name=\"{}\">\n          <apply>true</apply>\n          <MarkerPairSet>\n"
                     "            <objects>\n",
                     svg::escape(generic.bodies[b].name));
    for (const auto& [i, j] : pairs[b])
      x += fmt::format("              <MarkerPair><markers> {} {}</markers></MarkerPair>\n", svg::escape(generic.markers[i].name),
                       svg::escape(generic.markers[j].name));
    x += "            </objects>\n          </MarkerPairSet>\n          <BodyScaleSet>\n            <objects>\n";
    for (int s : bodies)
      x += fmt::format("              <BodyScale name=\"{}\"><axes> X Y Z</axes></BodyScale>\n", svg::escape(generic.bodies[s].name));
    x += "            </objects>\n          </BodyScaleSet>\n        </Measurement>\n";
  }
  x += fmt::format("      </objects>\n    </MeasurementSet>\n    <marker_file>{}</marker_file>\n"
                   "    <time_range> {}</time_range>\n    <preserve_mass_distribution>true</preserve_mass_distribution>\n"
                   "  </ModelScaler>\n  <MarkerPlacer>\n    <apply>true</apply>\n    <IKTaskSet>\n      <objects>\n",
                   svg::escape(static_path), range);
  for (int im : usable)
    x += fmt::format("        <IKMarkerTask name=\"{}\"><apply>true</apply><weight>1</weight></IKMarkerTask>\n",
                     svg::escape(generic.markers[im].name));
  x += fmt::format("      </objects>\n    </IKTaskSet>\n    <marker_file>{}</marker_file>\n    <time_range> {}</time_range>\n"
                   "  </MarkerPlacer>\n</ScaleTool>\n</OpenSimDocument>\n",
                   svg::escape(static_path), range);
  out.xml = x;
  return out;
}

}  // namespace cohort
