// Marker placement (solvers/marker_placement.hpp) on synthetic data: markers seen at a known
// pose q* of gait2354. The converged method recovers q* and leaves every marker where it was;
// the OpenSim-assembler method stops near q*; a marker whose data are offset moves by exactly that
// offset (in its body frame); fixed markers and markers without data stay.
#include <gtest/gtest.h>

#include <cmath>

#include "model/kinematics.hpp"
#include "model/osim_reader.hpp"
#include "model/workspace.hpp"
#include "solvers/marker_placement.hpp"
#include "tests/test_support.hpp"

namespace cohort {
namespace {

struct Synthetic {
  Model model;
  Eigen::VectorXd q_true, targets;
  std::vector<IKMarkerTask> tasks;
};

Synthetic synthetic() {
  Synthetic s;
  s.model = read_osim((test::reference_dir() / "gait2354_core_tests/ik/subject01_simbody.osim").string());
  s.q_true = s.model.default_q();
  for (int i = 0; i < s.model.nq(); ++i)
    // (no marker sits on the toes: the mtp angles stay at their defaults)
    if (s.model.coordinates[i].motion == MotionType::Rotational && s.model.coordinates[i].name.rfind("mtp", 0) != 0)
      s.q_true[i] += 0.08 * std::sin(2.0 + 3 * i);
  Workspace ws(s.model);
  forward_kinematics(s.model, ws, s.q_true);
  compute_markers(s.model, ws);
  s.targets.resize(3 * s.model.markers.size());
  for (std::size_t k = 0; k < s.model.markers.size(); ++k) {
    s.targets.segment<3>(3 * k) = ws.p_G_markers[k];
    s.tasks.push_back({static_cast<int>(k), 1.0 / s.model.markers.size()});
  }
  return s;
}

TEST(MarkerPlacement, ConvergedPoseRecoversTheTruthAndMovesOnlyOffsetMarkers) {
  REQUIRE_REFERENCE();
  Synthetic s = synthetic();
  // one marker's data 2 cm off along ground x: the pose hardly changes, that marker moves
  const int moved = s.model.marker_index("R.Thigh.Front");
  ASSERT_GE(moved, 0);
  Eigen::VectorXd marker_targets = s.targets;
  marker_targets[3 * moved] += 0.02;
  // a fixed marker and a marker without data
  const int fixed = s.model.marker_index("Sternum"), missing = s.model.marker_index("L.Toe.Tip");
  s.model.markers[fixed].fixed = true;
  marker_targets.segment<3>(3 * missing).setConstant(std::nan(""));
  MarkerPlacementOptions o;
  o.method = MarkerPlacementOptions::Method::converged;
  o.ik.accuracy = 1e-10;
  const MarkerPlacementResult r = place_markers(s.model, s.tasks, {}, s.targets, marker_targets, o);
  ASSERT_EQ(r.status, MarkerPlacementResult::Status::Success) << r.message;
  EXPECT_LT((r.q - s.q_true).cwiseAbs().maxCoeff(), 1e-6);
  EXPECT_LT(r.pose.max_error, 1e-7);
  Workspace ws(s.model);
  forward_kinematics(s.model, ws, r.q);
  for (std::size_t k = 0; k < s.model.markers.size(); ++k) {
    const Marker &a = s.model.markers[k], &b = r.model.markers[k];
    const int ik = static_cast<int>(k);
    if (ik == fixed || ik == missing) {
      EXPECT_EQ(a.location, b.location) << a.name;
      continue;
    }
    // the moved marker sits on its target in ground
    EXPECT_LT((ws.X_GB[b.body].apply(b.location) - marker_targets.segment<3>(3 * k)).norm(), 1e-9) << a.name;
    if (ik != moved) {
      EXPECT_LT((b.location - a.location).norm(), 1e-6) << a.name;
    }
  }
  EXPECT_NEAR((r.model.markers[moved].location - s.model.markers[moved].location).norm(), 0.02, 1e-6);
  ASSERT_EQ(r.not_moved.size(), 1u);
  EXPECT_EQ(r.not_moved[0], missing);
}

TEST(MarkerPlacement, AssemblerMethodStopsNearTheTruth) {
  REQUIRE_REFERENCE();
  const Synthetic s = synthetic();
  const MarkerPlacementResult r = place_markers(s.model, s.tasks, {}, s.targets, s.targets, MarkerPlacementOptions{});
  ASSERT_EQ(r.status, MarkerPlacementResult::Status::Success) << r.message;
  EXPECT_GT(r.pose.iterations, 0);
  // accuracy 1e-4 on the gradient: a few millimetres of marker error at most
  EXPECT_LT(r.pose.rms_error, 5e-3);
  // a tighter accuracy gets closer
  MarkerPlacementOptions tight;
  tight.assembler_accuracy = 1e-9;
  const MarkerPlacementResult t = place_markers(s.model, s.tasks, {}, s.targets, s.targets, tight);
  EXPECT_LT(t.pose.rms_error, r.pose.rms_error + 1e-12);
  EXPECT_LT(t.pose.rms_error, 1e-4);
}

TEST(MarkerPlacement, RejectsWrongSizes) {
  REQUIRE_REFERENCE();
  const Synthetic s = synthetic();
  EXPECT_THROW(place_markers(s.model, s.tasks, {}, s.targets.head(6), s.targets, MarkerPlacementOptions{}),
               std::invalid_argument);
}

}  // namespace
}  // namespace cohort
