// Inverse kinematics: exact recovery of known coordinates from markers the model itself makes
// (an analytic case: the global minimum has zero cost), and OpenSim's own IK test.
#include <gtest/gtest.h>

#include <random>

#include "model/kinematics.hpp"
#include "model/osim_reader.hpp"
#include "pipeline/sto.hpp"
#include "pipeline/trc.hpp"
#include "solvers/inverse_kinematics.hpp"
#include "tests/test_support.hpp"

namespace cohort {
namespace {

TEST(InverseKinematics, RecoversTheCoordinatesThatMadeTheMarkers) {
  REQUIRE_REFERENCE();
  const Model m = read_osim((test::reference_dir() / "gait2354_core_tests/ik/subject01_simbody.osim").string());
  Workspace ws(m);
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-1, 1);
  // a smooth motion: each coordinate a slow sine about its default, 20 frames
  const int frames = 20;
  Eigen::MatrixXd q_true(frames, m.nq()), xyz(frames, 3 * m.markers.size());
  Eigen::VectorXd amp(m.nq()), phase(m.nq());
  for (int i = 0; i < m.nq(); ++i) {
    amp[i] = m.coordinates[i].motion == MotionType::Translational ? 0.05 : 0.3;
    phase[i] = 3 * u(rng);
  }
  for (int f = 0; f < frames; ++f) {
    Eigen::VectorXd q = m.default_q();
    for (int i = 0; i < m.nq(); ++i) {
      q[i] += amp[i] * std::sin(0.2 * f + phase[i]);
      q[i] = std::clamp(q[i], m.coordinates[i].range_min, m.coordinates[i].range_max);
    }
    q_true.row(f) = q.transpose();
    forward_kinematics(m, ws, q);
    compute_markers(m, ws);
    for (std::size_t k = 0; k < m.markers.size(); ++k) xyz.block<1, 3>(f, 3 * k) = ws.p_G_markers[k].transpose();
  }
  std::vector<IKMarkerTask> tasks;
  for (int k = 0; k < static_cast<int>(m.markers.size()); ++k) tasks.push_back({k, 1.0});
  InverseKinematicsOptions opt;
  opt.accuracy = 1e-8;
  InverseKinematicsSolver solver(m, tasks, {}, opt);
  const auto res = solver.solve(xyz);
  EXPECT_EQ(res.status, InverseKinematicsResult::Status::Success) << res.message;
  // a coordinate is observable when some marker rides on its joint's child body or beyond
  // (gait2354 has no marker on the toes, so mtp_angle stays where it starts)
  std::vector<bool> observable(m.nq(), false);
  for (int i = 0; i < m.nq(); ++i)
    for (const auto& mk : m.markers) observable[i] = observable[i] || is_ancestor(m, m.coordinates[i].joint, mk.body);
  int checked = 0;
  for (int f = 0; f < frames; ++f) {
    EXPECT_LT(res.frames[f].rms_error, 1e-7) << "frame " << f;
    for (int i = 0; i < m.nq(); ++i) {
      if (!observable[i]) continue;
      EXPECT_NEAR(res.q(f, i), q_true(f, i), 1e-5) << "frame " << f << " " << m.coordinates[i].name;
      ++checked;
    }
  }
  EXPECT_GE(checked, frames * 21);
}

TEST(InverseKinematics, LeavesOutMissingMarkers) {
  REQUIRE_REFERENCE();
  const Model m = read_osim((test::reference_dir() / "gait2354_core_tests/ik/subject01_simbody.osim").string());
  Workspace ws(m);
  Eigen::VectorXd q = m.default_q();
  q[m.coordinate_index("knee_angle_r")] = -0.6;
  q[m.coordinate_index("hip_flexion_l")] = 0.4;
  forward_kinematics(m, ws, q);
  compute_markers(m, ws);
  Eigen::MatrixXd xyz(1, 3 * m.markers.size());
  for (std::size_t k = 0; k < m.markers.size(); ++k) xyz.block<1, 3>(0, 3 * k) = ws.p_G_markers[k].transpose();
  std::vector<IKMarkerTask> tasks;
  for (int k = 0; k < static_cast<int>(m.markers.size()); ++k) tasks.push_back({k, 1.0});
  // one marker gone, another replaced by garbage that must not be seen: NaN
  xyz.block<1, 3>(0, 3 * m.marker_index("R.Shank.Front")).setConstant(std::nan(""));
  InverseKinematicsSolver solver(m, tasks, {}, {});
  const auto res = solver.solve(xyz);
  EXPECT_EQ(res.frames[0].markers_used, static_cast<int>(m.markers.size()) - 1);
  EXPECT_LT(res.frames[0].rms_error, 1e-6);
  EXPECT_NEAR(res.q(0, m.coordinate_index("knee_angle_r")), -0.6, 1e-4);
}

TEST(InverseKinematics, OpenSimGait2354SyntheticMarkers) {
  // OpenSim's testInverseKinematicsGait2354: per-column RMS vs std_subject01_walk1_ik.mot
  // below 0.2 (degrees; metres for translations). Uniform weights, constraint weight 10.
  REQUIRE_REFERENCE();
  const auto dir = test::reference_dir() / "gait2354_core_tests/ik";
  const Model m = read_osim((dir / "subject01_simbody.osim").string());
  const MarkerTable trc = read_trc((dir / "subject01_synthetic_marker_data.trc").string());
  const Table stdmot = read_sto((dir / "std_subject01_walk1_ik.mot").string());
  Eigen::MatrixXd xyz = Eigen::MatrixXd::Constant(trc.num_frames(), 3 * m.markers.size(), std::nan(""));
  std::vector<IKMarkerTask> tasks;
  for (int k = 0; k < trc.num_markers(); ++k) {
    const int im = m.marker_index(trc.names[k]);
    ASSERT_GE(im, 0);
    xyz.middleCols(3 * im, 3) = trc.xyz.middleCols(3 * k, 3);
    tasks.push_back({im, 1.0});
  }
  InverseKinematicsOptions opt;
  opt.constraint_weight = 10;
  InverseKinematicsSolver solver(m, tasks, {}, opt);
  const auto res = solver.solve(xyz);
  ASSERT_EQ(res.q.rows(), stdmot.rows());
  double worst = 0;
  for (int i = 0; i < m.nq(); ++i) {
    const int col = stdmot.column(m.coordinates[i].name);
    ASSERT_GE(col, 0);
    const bool rot = m.coordinates[i].motion == MotionType::Rotational;
    double s = 0;
    for (Eigen::Index f = 0; f < res.q.rows(); ++f) {
      const double d = res.q(f, i) * (rot ? 180 / M_PI : 1.0) - stdmot.data(f, col);
      s += d * d;
    }
    const double rms = std::sqrt(s / (res.q.rows() - 1));
    worst = std::max(worst, rms);
    EXPECT_LT(rms, 0.2) << m.coordinates[i].name;
  }
  std::printf("gait2354 synthetic IK: worst column RMS %.4f, %.3f ms per frame\n", worst,
              1e3 * res.solve_seconds / res.q.rows());
}

}  // namespace
}  // namespace cohort
