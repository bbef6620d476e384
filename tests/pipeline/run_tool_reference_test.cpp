// `cohort run-tool` on OpenSim's own setup files, against OpenSim's results, with the
// tolerances of issue 3 (OpenSim's own regression tolerances where it has them). Each
// comparison follows OpenSim's CHECK_STORAGE_AGAINST_STANDARD: the standard is splined
// (cubic interpolating), evaluated at our times within the common range, and the RMS
// difference is sqrt(Σd²/(N−1)) in the files' units (degrees where inDegrees=yes).
#include <gtest/gtest.h>

#include <pugixml.hpp>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "model/error.hpp"
#include "model/function.hpp"
#include "pipeline/run_tool.hpp"
#include "pipeline/sto.hpp"
#include "tests/test_support.hpp"

namespace cohort {
namespace {

namespace fs = std::filesystem;

using test::ColumnRms;

std::vector<ColumnRms> compare(const Table& result, const Table& standard) {
  return test::compare_columns(result, standard);
}

// a copy of a setup with some properties replaced (absolute paths), written to a temp folder
std::string patched_setup(const fs::path& setup, const std::vector<std::pair<std::string, std::string>>& props,
                          const fs::path& dir) {
  pugi::xml_document doc;
  EXPECT_TRUE(doc.load_file(setup.c_str()));
  pugi::xml_node tool = doc.document_element();
  if (std::string(tool.name()) == "OpenSimDocument") tool = tool.first_child();
  while (tool && tool.type() != pugi::node_element) tool = tool.next_sibling();
  for (const auto& [k, v] : props) {
    pugi::xml_node n = tool.child(k.c_str());
    if (!n) n = tool.append_child(k.c_str());
    n.text().set(v.c_str());
  }
  // relative paths the setup keeps resolve against its own folder: make them absolute
  for (const char* k : {"model_file", "marker_file", "coordinates_file", "external_loads_file", "coordinate_file"}) {
    pugi::xml_node n = tool.child(k);
    if (!n) continue;
    std::string v = n.text().get();
    v.erase(0, v.find_first_not_of(" \t"));
    v.erase(v.find_last_not_of(" \t") + 1);
    if (!v.empty() && v != "Unassigned" && fs::path(v).is_relative())
      n.text().set((setup.parent_path() / v).lexically_normal().c_str());
  }
  if (auto ts = tool.child("IKTaskSet"); ts && ts.attribute("file"))
    ts.attribute("file").set_value((setup.parent_path() / ts.attribute("file").value()).c_str());
  const fs::path out = dir / setup.filename();
  EXPECT_TRUE(doc.save_file(out.c_str()));
  return out.string();
}

RunToolReport run(const std::string& setup, const fs::path& out, const std::string& model = "") {
  RunToolOptions o;
  o.out_dir = out.string();
  o.model = model;
  return run_tool(setup, o);
}

void expect_columns_within(const Table& result, const Table& standard, double tol, bool relative_to_range,
                           int min_columns, const char* what) {
  const auto cols = compare(result, standard);
  ASSERT_GE(static_cast<int>(cols.size()), min_columns) << what;
  double worst = 0;
  std::string worst_label;
  for (const auto& c : cols) {
    const double limit = relative_to_range ? tol * c.range : tol;
    EXPECT_LT(c.rms, limit) << what << ": " << c.label << " (range " << c.range << ", " << c.n << " points)";
    EXPECT_GT(c.n, 10) << c.label;
    const double score = relative_to_range ? c.rms / std::max(c.range, 1e-12) : c.rms;
    if (score > worst) {
      worst = score;
      worst_label = c.label;
    }
  }
  std::printf("%s: %zu columns, worst %s %.4g%s\n", what, cols.size(), worst_label.c_str(),
              relative_to_range ? 100 * worst : worst, relative_to_range ? "% of range" : "");
}

// rotational columns (deg) within `deg`, translational (m) within `m`
void expect_ik_within(const Table& result, const Table& standard, double deg, double m, const char* what) {
  const auto cols = compare(result, standard);
  ASSERT_GE(cols.size(), 10u) << what;
  double worst = 0;
  for (const auto& c : cols) {
    const bool translation = c.label.find("_tx") != std::string::npos || c.label.find("_ty") != std::string::npos ||
                             c.label.find("_tz") != std::string::npos;
    EXPECT_LT(c.rms, translation ? m : deg) << what << ": " << c.label;
    if (!translation) worst = std::max(worst, c.rms);
  }
  std::printf("%s: worst rotational column RMS %.4f deg\n", what, worst);
}

// ---- inverse kinematics -------------------------------------------------------------------

TEST(RunToolIK, Gait2354CoreTestMatchesOpenSimsStandard) {
  // OpenSim's testInverseKinematicsGait2354: every column RMS < 0.2 (deg; m for translations)
  REQUIRE_REFERENCE();
  const auto dir = test::reference_dir() / "gait2354_core_tests/ik";
  const auto out = test::temp_dir("ik2354");
  const auto rep = run((dir / "subject01_Setup_InverseKinematics.xml").string(), out);
  const Table res = read_sto((out / "subject01_walk1_ik_test.mot").string());
  EXPECT_TRUE(res.in_degrees);
  EXPECT_EQ(res.rows(), 73);
  expect_columns_within(res, read_sto((dir / "std_subject01_walk1_ik.mot").string()), 0.2, false, 23,
                        "gait2354_core_tests IK");
  // report_marker_locations is set in this setup; report_errors is false
  EXPECT_TRUE(fs::exists(out / "subject01_ik_model_marker_locations.sto"));
  EXPECT_FALSE(fs::exists(out / "subject01_ik_marker_errors.sto"));
}

TEST(RunToolIK, ShoulderScapulothoracicModelMatchesOpenSimsStandard) {
  // the ScapulothoracicJoint model with its PointConstraint: every column RMS < 0.2
  REQUIRE_REFERENCE();
  const auto dir = test::reference_dir() / "shoulder_abdbonepin_ik";
  const auto out = test::temp_dir("ikshoulder");
  run((dir / "setup_ik_abdbonepin.xml").string(), out);
  const Table res = read_sto((out / "subject1_abdbonepin_IK.mot").string());
  expect_columns_within(res, read_sto((dir / "std_subject1_abdbonepin_IK.mot").string()), 0.2, false, 17,
                        "shoulder_abdbonepin IK");
}

TEST(RunToolIK, Gait2354WalkMatchesTheTutorialsResult) {
  // subject01_Setup_IK.xml with OutputReference/subject01_simbody.osim vs
  // OutputReference/subject01_walk1_ik.mot: rotations <= 0.5 deg, translations <= 2 mm
  REQUIRE_REFERENCE();
  const auto dir = test::reference_dir() / "gait2354_walk";
  const auto out = test::temp_dir("ik2354w");
  const std::string setup = patched_setup(
      dir / "subject01_Setup_IK.xml", {{"model_file", (dir / "OutputReference/subject01_simbody.osim").string()}}, out);
  const auto rep = run(setup, out);
  const Table res = read_sto((out / "subject01_walk1_ik.mot").string());
  expect_ik_within(res, read_sto((dir / "OutputReference/subject01_walk1_ik.mot").string()), 0.5, 0.002,
                   "gait2354_walk IK");
  // the marker errors file: OpenSim's columns
  const Table err = read_sto((out / "subject01_ik_marker_errors.sto").string());
  ASSERT_EQ(err.labels, (std::vector<std::string>{"total_squared_error", "marker_error_RMS", "marker_error_max"}));
  EXPECT_EQ(err.rows(), res.rows());
  EXPECT_LT(err.data.col(1).maxCoeff(), 0.03);
}

TEST(RunToolIK, Gait10dofWalkWithTheModelGivenOnTheCommandLine) {
  // IK/walk_Setup_IK.xml has an empty <model_file/>: --model fills it
  REQUIRE_REFERENCE();
  const auto dir = test::reference_dir() / "gait10dof18musc_walk";
  const auto out = test::temp_dir("ik10");
  run((dir / "IK/walk_Setup_IK.xml").string(), out, (dir / "subject01.osim").string());
  const Table res = read_sto((out / "subject01_walk_IK.mot").string());
  expect_ik_within(res, read_sto((dir / "IK/subject01_walk_IK.mot").string()), 0.5, 0.002, "gait10dof18musc_walk IK");
  // without --model the empty model_file is an error naming the setup
  try {
    run((dir / "IK/walk_Setup_IK.xml").string(), out);
    ADD_FAILURE() << "an empty model_file was accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("--model"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("walk_Setup_IK.xml"), std::string::npos) << e.what();
  }
}

// ---- inverse dynamics ---------------------------------------------------------------------

TEST(RunToolID, Gait10dofWalkWithinThreePercentOfRange) {
  REQUIRE_REFERENCE();
  const auto dir = test::reference_dir() / "gait10dof18musc_walk";
  const auto out = test::temp_dir("id10");
  run((dir / "ID/walk_Setup_ID.xml").string(), out, (dir / "subject01.osim").string());
  const Table res = read_sto((out / "subject01_walk_ID.sto").string());
  const Table ref = read_sto((dir / "ID/ResultsID/subject01_walk_ID.sto").string());
  EXPECT_EQ(res.labels, ref.labels);  // every column present, OpenSim's names and order
  expect_columns_within(res, ref, 0.03, true, 10, "gait10dof18musc_walk ID");
}

TEST(RunToolID, Gait2354WalkFromTheReferenceKinematics) {
  // the reference came from OutputReference/subject01_walk1_ik.mot (not the .mot beside the
  // setup, which differs by up to 15 deg)
  REQUIRE_REFERENCE();
  const auto dir = test::reference_dir() / "gait2354_walk";
  const auto out = test::temp_dir("id2354");
  const std::string setup = patched_setup(
      dir / "subject01_Setup_InverseDynamics.xml",
      {{"model_file", (dir / "OutputReference/subject01_simbody.osim").string()},
       {"coordinates_file", (dir / "OutputReference/subject01_walk1_ik.mot").string()}},
      out);
  run(setup, out);
  const Table res = read_sto((out / "inverse_dynamics.sto").string());
  const Table ref = read_sto((dir / "OutputReference/ResultsInverseDynamics/inverse_dynamics.sto").string());
  for (const auto& l : ref.labels) EXPECT_TRUE(res.has_column(l)) << l;
  expect_columns_within(res, ref, 0.03, true, 23, "gait2354_walk ID");
}

TEST(RunToolID, Arm26FilteredAndUnfiltered) {
  REQUIRE_REFERENCE();
  const auto dir = test::reference_dir() / "arm26_elbow_flex/OutputReference";
  const auto out = test::temp_dir("idarm");
  const std::vector<std::pair<std::string, std::string>> paths{
      {"model_file", (dir / "arm26.osim").string()},
      {"coordinates_file", (dir / "InverseKinematics/arm26_InverseKinematics.mot").string()}};
  run(patched_setup(dir / "InverseDynamics/arm26_Setup_InverseDynamics.xml", paths, out), out);
  const Table filtered = read_sto((out / "arm26_InverseDynamics.sto").string());
  expect_columns_within(filtered, read_sto((dir / "InverseDynamics/FilteredResults/arm26_InverseDynamics.sto").string()),
                        0.02, true, 2, "arm26 ID filtered");
  auto p2 = paths;
  p2.push_back({"lowpass_cutoff_frequency_for_coordinates", "-1"});
  const auto out2 = test::temp_dir("idarm-unf");
  run(patched_setup(dir / "InverseDynamics/arm26_Setup_InverseDynamics.xml", p2, out2), out2);
  const Table unfiltered = read_sto((out2 / "arm26_InverseDynamics.sto").string());
  expect_columns_within(unfiltered,
                        read_sto((dir / "InverseDynamics/UnfilteredResults/arm26_InverseDynamics.sto").string()), 1e-2,
                        false, 2, "arm26 ID unfiltered (N m)");
}

// ---- bad input ----------------------------------------------------------------------------

TEST(RunToolErrors, TaskMarkerMissingFromTheDataIsLeftOutWithAWarning) {
  REQUIRE_REFERENCE();
  const auto dir = test::reference_dir() / "gait2354_walk";
  const auto out = test::temp_dir("ikwarn");
  std::string setup = patched_setup(dir / "subject01_Setup_IK.xml",
                                    {{"model_file", (dir / "OutputReference/subject01_simbody.osim").string()},
                                     {"time_range", "0.5 0.6"}},
                                    out);
  // add a task for a marker the data lacks, and one the model lacks
  pugi::xml_document doc;
  doc.load_file(setup.c_str());
  auto objs = doc.select_node("//IKTaskSet/objects").node();
  // Not.In.Data is in neither; R.Elbow is in the data but not in the model
  for (const char* name : {"Not.In.Data", "R.Elbow"}) {
    auto t = objs.append_child("IKMarkerTask");
    t.append_attribute("name") = name;
    t.append_child("apply").text().set("true");
    t.append_child("weight").text().set("1");
  }
  doc.save_file(setup.c_str());
  const auto rep = run(setup, out);
  bool warned = false;
  for (const auto& w : rep.warnings) warned = warned || (w.find("Not.In.Data") != std::string::npos &&
                                                          w.find("left out") != std::string::npos);
  EXPECT_TRUE(warned);
  bool warned_model = false;
  for (const auto& w : rep.warnings)
    warned_model = warned_model || (w.find("R.Elbow") != std::string::npos && w.find("not in the model") != std::string::npos);
  EXPECT_TRUE(warned_model);
  EXPECT_TRUE(fs::exists(out / "subject01_walk1_ik.mot"));
}

TEST(RunToolErrors, TimeRangeOutsideTheData) {
  REQUIRE_REFERENCE();
  const auto dir = test::reference_dir() / "gait2354_walk";
  const auto out = test::temp_dir("ikrange");
  const std::string setup = patched_setup(dir / "subject01_Setup_IK.xml",
                                          {{"model_file", (dir / "OutputReference/subject01_simbody.osim").string()},
                                           {"time_range", "30 31"}},
                                          out);
  try {
    run(setup, out);
    ADD_FAILURE() << "no error";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("outside the marker data"), std::string::npos) << e.what();
    EXPECT_GT(e.line(), 0);
  }
}

TEST(RunToolErrors, ExternalLoadsIdentifierWithoutAColumn) {
  REQUIRE_REFERENCE();
  const auto dir = test::reference_dir() / "gait10dof18musc_walk";
  const auto out = test::temp_dir("idgrf");
  // an ExternalLoads copy whose right force names a column stem the data lacks
  pugi::xml_document el;
  el.load_file((dir / "subject01_walk_grf.xml").c_str());
  el.select_node("//ExternalForce[@name='right']/force_identifier").node().text().set("no_such_force_v");
  el.select_node("//datafile").node().text().set((dir / "subject01_walk_grf.mot").c_str());
  el.save_file((out / "grf.xml").c_str());
  const std::string setup = patched_setup(dir / "ID/walk_Setup_ID.xml",
                                          {{"model_file", (dir / "subject01.osim").string()},
                                           {"external_loads_file", (out / "grf.xml").string()}},
                                          out);
  try {
    run(setup, out);
    ADD_FAILURE() << "no error";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("no_such_force_v"), std::string::npos) << e.what();
  }
}

TEST(RunToolErrors, CoordinatesFileMissingAModelCoordinate) {
  // OpenSim's behaviour: the coordinate keeps its default value, with a message saying so
  REQUIRE_REFERENCE();
  const auto dir = test::reference_dir() / "gait10dof18musc_walk";
  const auto out = test::temp_dir("idcoord");
  Table ik = read_sto((dir / "IK/subject01_walk_IK.mot").string());
  const int c = ik.column("lumbar_extension");
  ASSERT_GE(c, 0);
  Table cut = ik;
  cut.labels.erase(cut.labels.begin() + c);
  Eigen::MatrixXd d(ik.rows(), ik.cols() - 1);
  d << ik.data.leftCols(c), ik.data.rightCols(ik.cols() - c - 1);
  cut.data = d;
  write_sto(cut, (out / "ik.mot").string());
  const std::string setup = patched_setup(dir / "ID/walk_Setup_ID.xml",
                                          {{"model_file", (dir / "subject01.osim").string()},
                                           {"coordinates_file", (out / "ik.mot").string()}},
                                          out);
  const auto rep = run(setup, out);
  bool warned = false;
  for (const auto& w : rep.warnings) warned = warned || w.find("lumbar_extension") != std::string::npos;
  EXPECT_TRUE(warned);
}

TEST(RunToolErrors, UnknownToolAndMissingSetup) {
  const auto out = test::temp_dir("badtool");
  std::ofstream((out / "x.xml").string()) << "<OpenSimDocument Version=\"40000\"><ForwardTool name=\"f\"/></OpenSimDocument>";
  EXPECT_THROW(run((out / "x.xml").string(), out), InputError);
  EXPECT_THROW(run((out / "missing.xml").string(), out), InputError);
}

TEST(RunToolCli, WritesTheOutputsAndReturnsTwoOnBadInput) {
  REQUIRE_REFERENCE();
  const auto dir = test::reference_dir() / "gait2354_core_tests/ik";
  const auto out = test::temp_dir("cli");
  const std::string cmd = std::string(COHORT_BINARY) + " run-tool " + (dir / "subject01_Setup_InverseKinematics.xml").string() +
                          " --out " + out.string() + " > " + (out / "log.txt").string() + " 2>&1";
  EXPECT_EQ(std::system(cmd.c_str()), 0);
  EXPECT_TRUE(fs::exists(out / "subject01_walk1_ik_test.mot"));
  const std::string bad = std::string(COHORT_BINARY) + " run-tool " + (out / "nope.xml").string() + " > /dev/null 2>&1";
  const int rc = std::system(bad.c_str());
  EXPECT_EQ(WEXITSTATUS(rc), 2);
}

}  // namespace
}  // namespace cohort
