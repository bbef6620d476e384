// Marker cleaning against the model's rigid segments: a spike, a swap, a long gap.
#include "solvers/marker_cleaning.hpp"

#include <gtest/gtest.h>

#include "model/error.hpp"
#include "model/kinematics.hpp"
#include "model/osim_reader.hpp"

using namespace cohort;

namespace {

struct Trial {
  std::vector<std::string> names;
  Eigen::VectorXd time;
  Eigen::MatrixXd xyz;
};

// the upper-limb model's markers over a slow elbow flexion, exact (no noise)
Trial trial(const Model& m, int frames) {
  Trial t;
  for (const auto& mk : m.markers) t.names.push_back(mk.name);
  t.time = Eigen::VectorXd::LinSpaced(frames, 0, (frames - 1) * 0.01);
  t.xyz.resize(frames, 3 * static_cast<Eigen::Index>(m.markers.size()));
  Workspace ws(m);
  for (int f = 0; f < frames; ++f) {
    Eigen::VectorXd q = m.default_q();
    q[m.coordinate_index("elbow_flexion")] = 0.3 + 0.01 * f;
    q[m.coordinate_index("shoulder_flexion")] = 0.2 + 0.005 * f;
    forward_kinematics(m, ws, q);
    compute_markers(m, ws);
    for (std::size_t k = 0; k < m.markers.size(); ++k) t.xyz.block(f, 3 * k, 1, 3) = ws.p_G_markers[k].transpose();
  }
  return t;
}

int col(const Trial& t, const char* name) {
  for (std::size_t k = 0; k < t.names.size(); ++k)
    if (t.names[k] == name) return static_cast<int>(k);
  return -1;
}

}  // namespace

TEST(MarkerCleaning, CleanDataIsLeftAlone) {
  const Model m = read_osim(std::string(COHORT_SOURCE_DIR) + "/datasets/models/upper_limb.osim");
  Trial t = trial(m, 50);
  const Eigen::MatrixXd before = t.xyz;
  const MarkerCleaningReport r = clean_markers(m, t.names, t.time, t.xyz);
  EXPECT_EQ(r.outlier_samples, 0);
  EXPECT_TRUE(r.dropped.empty());
  EXPECT_EQ(t.xyz, before);
}

TEST(MarkerCleaning, FindsASpikeAndASwapAndNothingElse) {
  const Model m = read_osim(std::string(COHORT_SOURCE_DIR) + "/datasets/models/upper_limb.osim");
  Trial t = trial(m, 50);
  const int ua1 = col(t, "R_UA1"), fa1 = col(t, "R_FA1"), fa2 = col(t, "R_FA2");
  t.xyz.block(10, 3 * ua1, 1, 3).array() += 0.05;  // a 5 cm spike on a humerus marker
  for (int f = 20; f < 25; ++f) {                  // two forearm labels swapped over 5 frames
    const Eigen::RowVector3d a = t.xyz.block(f, 3 * fa1, 1, 3);
    t.xyz.block(f, 3 * fa1, 1, 3) = t.xyz.block(f, 3 * fa2, 1, 3);
    t.xyz.block(f, 3 * fa2, 1, 3) = a;
  }
  const MarkerCleaningReport r = clean_markers(m, t.names, t.time, t.xyz);
  EXPECT_EQ(r.outlier_samples, 1 + 2 * 5);
  EXPECT_TRUE(std::isnan(t.xyz(10, 3 * ua1)));
  for (int f = 20; f < 25; ++f) {
    EXPECT_TRUE(std::isnan(t.xyz(f, 3 * fa1)));
    EXPECT_TRUE(std::isnan(t.xyz(f, 3 * fa2)));
  }
  // every other sample is kept
  long nans = 0;
  for (Eigen::Index i = 0; i < t.xyz.size(); ++i) nans += std::isnan(t.xyz.data()[i]);
  EXPECT_EQ(nans, 3 * (1 + 2 * 5));
  ASSERT_EQ(r.outliers.size(), 3u);
}

TEST(MarkerCleaning, DropsAMarkerMissingTooLong) {
  const Model m = read_osim(std::string(COHORT_SOURCE_DIR) + "/datasets/models/upper_limb.osim");
  Trial t = trial(m, 100);
  const int ft = col(t, "R_FT"), c7 = col(t, "C7");
  t.xyz.block(10, 3 * ft, 60, 3).setConstant(std::numeric_limits<double>::quiet_NaN());  // 0.6 s
  t.xyz.block(10, 3 * c7, 30, 3).setConstant(std::numeric_limits<double>::quiet_NaN());  // 0.3 s: kept
  const MarkerCleaningReport r = clean_markers(m, t.names, t.time, t.xyz);
  ASSERT_EQ(r.dropped.size(), 1u);
  EXPECT_EQ(r.dropped[0].rfind("R_FT", 0), 0u);
  EXPECT_TRUE(t.xyz.middleCols(3 * ft, 3).array().isNaN().all());
  EXPECT_TRUE(std::isfinite(t.xyz(0, 3 * c7)));
  MarkerCleaningOptions bad;
  bad.tolerance_m = 0;
  EXPECT_THROW(clean_markers(m, t.names, t.time, t.xyz, bad), InputError);
}
