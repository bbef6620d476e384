// Forward kinematics against OpenSim itself. In gait2354_core_tests/ik the markers of
// subject01_synthetic_marker_data.trc were made by OpenSim from a motion (README of the
// reference folder); our marker positions for the coordinates of std_subject01_walk1_ik.mot
// (OpenSim's IK result on those markers) on subject01_simbody.osim must reproduce them within
// 1 mm RMS. This checks every joint convention of the gait model: CustomJoint axis order,
// splines of the knee, 3.x frames.
#include <gtest/gtest.h>

#include <cmath>

#include "model/kinematics.hpp"
#include "model/osim_reader.hpp"
#include "pipeline/sto.hpp"
#include "pipeline/trc.hpp"
#include "tests/test_support.hpp"

namespace cohort {
namespace {

TEST(ForwardKinematicsReference, Gait2354SyntheticMarkersWithinOneMillimetre) {
  REQUIRE_REFERENCE();
  const auto dir = test::reference_dir() / "gait2354_core_tests/ik";
  const Model m = read_osim((dir / "subject01_simbody.osim").string());
  const Table ik = read_sto((dir / "std_subject01_walk1_ik.mot").string());
  const MarkerTable trc = read_trc((dir / "subject01_synthetic_marker_data.trc").string());
  ASSERT_TRUE(ik.in_degrees);
  // coordinate columns of the motion, by name
  std::vector<int> col(m.nq(), -1);
  for (int i = 0; i < m.nq(); ++i) {
    col[i] = ik.column(m.coordinates[i].name);
    ASSERT_GE(col[i], 0) << "the motion lacks " << m.coordinates[i].name;
  }
  Workspace ws(m);
  double sum2 = 0, worst = 0;
  long n = 0;
  int rows_checked = 0;
  for (Eigen::Index r = 0; r < trc.num_frames(); ++r) {
    // the motion's row at the same time
    Eigen::Index k = -1;
    for (Eigen::Index i = 0; i < ik.rows(); ++i)
      if (std::abs(ik.time[i] - trc.time[r]) < 1e-6) k = i;
    if (k < 0) continue;
    Eigen::VectorXd q(m.nq());
    for (int i = 0; i < m.nq(); ++i) {
      const double v = ik.data(k, col[i]);
      q[i] = m.coordinates[i].motion == MotionType::Rotational ? v * M_PI / 180.0 : v;  // as OpenSim: only Rotational in degrees
    }
    forward_kinematics(m, ws, q);
    compute_markers(m, ws);
    for (int mk = 0; mk < trc.num_markers(); ++mk) {
      const int im = m.marker_index(trc.names[mk]);
      ASSERT_GE(im, 0) << trc.names[mk];
      const double e = (ws.p_G_markers[im] - trc.position(r, mk)).norm();
      sum2 += e * e;
      worst = std::max(worst, e);
      ++n;
    }
    ++rows_checked;
  }
  ASSERT_GT(rows_checked, 60);
  const double rms = std::sqrt(sum2 / n);
  RecordProperty("marker_rms_m", std::to_string(rms));
  std::printf("gait2354 synthetic markers: RMS %.4f mm, worst %.4f mm over %ld positions\n", rms * 1000, worst * 1000, n);
  EXPECT_LT(rms, 1e-3) << "RMS " << rms * 1000 << " mm, worst " << worst * 1000 << " mm over " << n << " marker positions";
}

}  // namespace
}  // namespace cohort
