// Marker outliers against the model's rigid segments, and long gaps. See marker_cleaning.hpp.
#include "solvers/marker_cleaning.hpp"

#include <fmt/format.h>

#include <cmath>
#include <limits>
#include <map>

#include "model/error.hpp"

namespace cohort {

std::string MarkerCleaningOptions::validate() const {
  if (!(tolerance_m > 0)) return fmt::format("the outlier tolerance must be > 0, not {} m", tolerance_m);
  if (!(max_gap_s > 0)) return fmt::format("the longest gap must be > 0, not {} s", max_gap_s);
  return {};
}

MarkerCleaningReport clean_markers(const Model& model, const std::vector<std::string>& names, const Eigen::VectorXd& time,
                                   Eigen::MatrixXd& xyz, const MarkerCleaningOptions& o) {
  if (const std::string e = o.validate(); !e.empty()) throw InputError("marker cleaning", 0, e);
  if (xyz.cols() != 3 * static_cast<Eigen::Index>(names.size()) || xyz.rows() != time.size())
    throw InputError("marker cleaning", 0, fmt::format("{} x {} positions for {} markers and {} times", xyz.rows(),
                                                       xyz.cols(), names.size(), time.size()));
  struct View {
    const std::vector<std::string>& names;
    const Eigen::VectorXd& time;
    Eigen::MatrixXd& xyz;
    Eigen::Index num_markers() const { return static_cast<Eigen::Index>(names.size()); }
    Eigen::Index num_frames() const { return time.size(); }
  } t{names, time, xyz};
  MarkerCleaningReport rep;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  // the data's markers per model body, with their model index
  std::map<int, std::vector<std::pair<int, int>>> by_body;  // body -> (column marker, model marker)
  for (Eigen::Index k = 0; k < t.num_markers(); ++k) {
    const int mi = model.marker_index(t.names[k]);
    if (mi >= 0) by_body[model.markers[mi].body].push_back({static_cast<int>(k), mi});
  }
  std::vector<long> count(t.num_markers(), 0);
  std::vector<double> first(t.num_markers(), nan), last(t.num_markers(), nan);
  for (Eigen::Index f = 0; f < t.num_frames(); ++f) {
    for (const auto& [body, ms] : by_body) {
      std::vector<std::pair<int, int>> vis;
      for (const auto& m : ms)
        if (std::isfinite(t.xyz(f, 3 * m.first))) vis.push_back(m);
      if (vis.size() < 3) continue;
      // positions of the visible markers (a copy, so a label exchange can be tried)
      std::vector<Eigen::Vector3d> p(vis.size());
      for (std::size_t i = 0; i < vis.size(); ++i) p[i] = t.xyz.block(f, 3 * vis[i].first, 1, 3).transpose();
      auto bad = [&](const std::vector<Eigen::Vector3d>& pos, std::vector<int>& per) {
        per.assign(vis.size(), 0);
        int total = 0;
        for (std::size_t i = 0; i < vis.size(); ++i)
          for (std::size_t j = i + 1; j < vis.size(); ++j) {
            const double d = (pos[i] - pos[j]).norm();
            const double d0 = (model.markers[vis[i].second].location - model.markers[vis[j].second].location).norm();
            if (std::abs(d - d0) > o.tolerance_m) {
              ++per[i];
              ++per[j];
              ++total;
            }
          }
        return total;
      };
      std::vector<int> per;
      if (bad(p, per) == 0) continue;
      const int partners = static_cast<int>(vis.size()) - 1;
      std::vector<bool> out(vis.size(), false);
      bool any = false;
      for (std::size_t i = 0; i < vis.size(); ++i)
        if (per[i] >= 2 && 2 * per[i] > partners) out[i] = any = true;
      if (!any) continue;
      // a swap of two labels breaks the distances of both markers, and of their partners: the
      // exchange that makes every distance right again names the two
      std::vector<int> scratch;
      for (std::size_t a = 0; a < vis.size() && any; ++a)
        for (std::size_t b = a + 1; b < vis.size(); ++b) {
          std::swap(p[a], p[b]);
          const bool fixes = bad(p, scratch) == 0;
          std::swap(p[a], p[b]);
          if (fixes) {
            std::fill(out.begin(), out.end(), false);
            out[a] = out[b] = true;
            any = false;
            break;
          }
        }
      for (std::size_t i = 0; i < vis.size(); ++i)
        if (out[i]) {
          const int k = vis[i].first;
          t.xyz.block(f, 3 * k, 1, 3).setConstant(nan);
          ++rep.outlier_samples;
          if (count[k]++ == 0) first[k] = t.time[f];
          last[k] = t.time[f];
        }
    }
  }
  for (Eigen::Index k = 0; k < t.num_markers(); ++k)
    if (count[k] > 0) rep.outliers.push_back(fmt::format("{}: {} frames ({:.3f}-{:.3f} s)", t.names[k], count[k], first[k], last[k]));
  // long gaps (outliers included)
  if (t.num_frames() > 1) {
    const double dt = (t.time[t.num_frames() - 1] - t.time[0]) / static_cast<double>(t.num_frames() - 1);
    for (Eigen::Index k = 0; k < t.num_markers(); ++k) {
      Eigen::Index run = 0, longest = 0;
      for (Eigen::Index f = 0; f < t.num_frames(); ++f) {
        run = std::isfinite(t.xyz(f, 3 * k)) ? 0 : run + 1;
        longest = std::max(longest, run);
      }
      if (longest * dt > o.max_gap_s) {
        t.xyz.middleCols(3 * k, 3).setConstant(nan);
        rep.dropped.push_back(fmt::format("{}: gap of {:.2f} s", t.names[k], longest * dt));
      }
    }
  }
  return rep;
}

}  // namespace cohort
