// Table file formats: .sto/.mot, .trc and ExternalLoads.
//
// The reference tests read every table file under ../shared/reference/opensim and compare the
// rows, columns (time included), time span and header facts with the numbers that folder's
// README lists in its "Table files" sections (parsed from the README at test time, so the
// expected values come from an independent source). Time spans there are printed with about
// six significant digits; they are compared to 1e-5 relative.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <regex>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "model/error.hpp"
#include "pipeline/external_loads.hpp"
#include "pipeline/sto.hpp"
#include "pipeline/table.hpp"
#include "pipeline/trc.hpp"
#include "tests/test_support.hpp"

namespace fs = std::filesystem;
using namespace cohort;

namespace {

const double kNaN = std::numeric_limits<double>::quiet_NaN();

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// One "* `file`: description" line of a README "Table files" section.
struct Listed {
  std::string case_name;
  std::string rel;   // relative to the case folder, as the README writes it
  std::string spec;  // the text after the colon
  fs::path path() const { return cohort::test::reference_dir() / case_name / rel; }
};

std::vector<Listed> readme_tables() {
  const std::string text = slurp(cohort::test::reference_dir() / "README.md");
  static const std::regex case_re(R"(^## Case `([^`]+)`)");
  static const std::regex item_re(R"(^\* `([^`]+)`: (.*)$)");
  std::vector<Listed> out;
  std::string current_case;
  bool in_tables = false;
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line)) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    std::smatch m;
    if (std::regex_search(line, m, case_re)) {
      current_case = m[1];
      in_tables = false;
      continue;
    }
    if (line.rfind("## ", 0) == 0) {  // a section that is not a case
      current_case.clear();
      in_tables = false;
      continue;
    }
    if (line.rfind("Table files", 0) == 0) {
      in_tables = !current_case.empty();
      continue;
    }
    if (!in_tables || line.empty()) continue;
    if (std::regex_match(line, m, item_re)) out.push_back({current_case, m[1], m[2]});
    else in_tables = false;  // the next paragraph
  }
  return out;
}

// README time values carry ~6 significant digits.
void expect_time(double actual, double expected, const std::string& what) {
  EXPECT_NEAR(actual, expected, 1e-5 * std::max(1.0, std::abs(expected)) + 1e-9) << what;
}

double num(const std::string& s) { return std::stod(s); }

// Every .sto/.mot/.trc under the reference folder, relative to it.
std::set<std::string> table_files_on_disk() {
  std::set<std::string> out;
  const fs::path root = cohort::test::reference_dir();
  for (const auto& e : fs::recursive_directory_iterator(root)) {
    if (!e.is_regular_file()) continue;
    const std::string ext = e.path().extension().string();
    if (ext == ".sto" || ext == ".mot" || ext == ".trc")
      out.insert(fs::relative(e.path(), root).generic_string());
  }
  return out;
}

// OpenSim's FileAdapter::tokenize: cells between delimiters, the empty one after a final
// delimiter dropped. Used to check that our .trc rows have the cell count OpenSim expects.
std::vector<std::string> opensim_tokenize(const std::string& s) {
  std::vector<std::string> tokens;
  std::size_t start = 0, end;
  while ((end = s.find('\t', start)) != std::string::npos) {
    tokens.push_back(s.substr(start, end - start));
    start = end + 1;
  }
  if (s.size() > start) tokens.push_back(s.substr(start));
  return tokens;
}

template <class F>
InputError expect_input_error(F&& f) {
  try {
    f();
  } catch (const InputError& e) {
    return e;
  }
  ADD_FAILURE() << "expected an InputError";
  return InputError("", 0, "");
}

}  // namespace

// ---------------------------------------------------------------------------------------
// every table file the README lists
// ---------------------------------------------------------------------------------------

TEST(TablesReference, EveryListedTableFileReadsAsTheReadmeSays) {
  REQUIRE_REFERENCE();
  const std::vector<Listed> listed = readme_tables();
  static const std::regex trc_re(
      R"(^TRC: DataRate=([0-9.]+) Hz, NumFrames=(\d+), NumMarkers=(\d+), Units=(\w+), )"
      R"(t=([-0-9.eE+]+)\.\.([-0-9.eE+]+), (\d+) marker labels, (\d+) data rows, )"
      R"((\d+) empty \+ (\d+) NaN coordinate cells)");
  static const std::regex sto_re(
      R"(^(v1|v3|legacy) \([^)]*\); inDegrees=(yes|no|-); (\d+) rows x (\d+) cols; )"
      R"(t=(\S+?)\.\.([^;\s]+)(?:; OpenSimVersion=(\S+))?)");

  std::set<std::string> seen;
  int checked_sto = 0, checked_trc = 0, repeated_times = 0;
  for (const Listed& item : listed) {
    SCOPED_TRACE(item.case_name + "/" + item.rel);
    seen.insert(item.case_name + "/" + item.rel);
    ASSERT_TRUE(fs::exists(item.path())) << item.path();
    std::smatch m;
    if (std::regex_search(item.spec, m, trc_re)) {
      const MarkerTable t = read_trc(item.path().string());
      EXPECT_DOUBLE_EQ(t.data_rate, num(m[1]));
      EXPECT_EQ(t.declared_frames, std::stol(m[2]));
      EXPECT_EQ(t.declared_markers, std::stol(m[3]));
      EXPECT_EQ(t.units, m[4].str());
      ASSERT_GT(t.num_frames(), 0);
      expect_time(t.time(0), num(m[5]), "first time");
      expect_time(t.time(t.num_frames() - 1), num(m[6]), "last time");
      EXPECT_EQ(t.num_markers(), std::stol(m[7]));
      EXPECT_EQ(t.num_frames(), std::stol(m[8]));
      EXPECT_EQ(t.empty_cells, std::stol(m[9]));
      EXPECT_EQ(t.nan_cells, std::stol(m[10]));
      EXPECT_EQ(t.xyz.rows(), t.num_frames());
      EXPECT_EQ(t.xyz.cols(), 3 * t.num_markers());
      // a header count that disagrees with the data is a warning, never silent
      const bool frames_differ = t.declared_frames != t.num_frames();
      bool warned = false;
      for (const auto& w : t.warnings) warned = warned || w.find("NumFrames") != std::string::npos;
      EXPECT_EQ(warned, frames_differ);
      ++checked_trc;
    } else if (std::regex_search(item.spec, m, sto_re)) {
      const Table t = read_sto(item.path().string());
      EXPECT_EQ(t.rows(), std::stol(m[3]));
      EXPECT_EQ(t.cols() + 1, std::stol(m[4]));  // the README counts time as a column
      ASSERT_GT(t.rows(), 0);
      expect_time(t.time(0), num(m[5]), "first time");
      expect_time(t.time(t.rows() - 1), num(m[6]), "last time");
      const std::string deg = m[2];
      if (deg == "-") {
        EXPECT_FALSE(t.in_degrees_stated);
      } else {
        EXPECT_TRUE(t.in_degrees_stated);
        EXPECT_EQ(t.in_degrees, deg == "yes");
      }
      const std::string style = m[1];
      if (style == "legacy") {
        EXPECT_TRUE(t.metadata.count("datacolumns"));
        EXPECT_EQ(t.version, 0);
      } else if (style == "v3") {
        EXPECT_EQ(t.version, 3);
        EXPECT_EQ(t.metadata.at("DataType"), "double");
      } else {
        EXPECT_TRUE(t.metadata.count("nRows"));
        EXPECT_FALSE(t.metadata.count("datacolumns"));
        EXPECT_LE(t.version, 1);
      }
      if (m[7].matched) {
        EXPECT_EQ(t.metadata.at("OpenSimVersion"), m[7].str());
      }
      // the only warning the reference files earn: OpenSim's RRA output repeats its last row
      // (2.499 twice); header counts all agree with the data
      for (const auto& w : t.warnings) {
        EXPECT_EQ(w.rfind("time repeats at row", 0), 0u) << w;
        if (w.rfind("time repeats at row", 0) == 0) ++repeated_times;
      }
      EXPECT_EQ(t.data.rows(), t.rows());
      EXPECT_EQ(t.data.cols(), t.cols());
      ++checked_sto;
    } else {
      ADD_FAILURE() << "README line not understood: " << item.spec;
    }
  }
  // every table file in the folder is listed, and every listed one was checked
  EXPECT_EQ(seen, table_files_on_disk());
  EXPECT_EQ(checked_sto + checked_trc, static_cast<int>(listed.size()));
  EXPECT_EQ(checked_trc, 8);
  EXPECT_EQ(checked_sto + checked_trc, 66);
  EXPECT_EQ(repeated_times, 3);  // the three copies of the RRA kinematics
}

TEST(TablesReference, AbdbonepinQuirks) {
  REQUIRE_REFERENCE();
  const auto path = cohort::test::reference_dir() / "shoulder_abdbonepin_ik" / "abdbonepin.trc";
  const MarkerTable t = read_trc(path.string());
  EXPECT_EQ(t.header_file_name, "abdbonepin.trc");  // a space, not a tab, before it
  EXPECT_EQ(t.declared_frames, 3514);
  EXPECT_EQ(t.num_frames(), 1991);
  ASSERT_FALSE(t.warnings.empty());
  EXPECT_NE(t.warnings.front().find("3514"), std::string::npos);
  EXPECT_EQ(t.frames.front(), 0);  // frames numbered from 0
  EXPECT_EQ(t.frames.back(), 1990);
  EXPECT_EQ(t.names.front(), "gu");
  EXPECT_EQ(t.names.back(), "ijc");
  // first row: 0 0 246.329 -29.647 -6.82 (mm)
  EXPECT_DOUBLE_EQ(t.position(0, "gu").x(), 0.246329);
  EXPECT_DOUBLE_EQ(t.position(0, "gu").y(), -0.029647);
  EXPECT_DOUBLE_EQ(t.position(0, "gu").z(), -0.00682);
  EXPECT_DOUBLE_EQ(t.time(1990), 19.9);
}

TEST(TablesReference, SyntheticTrcInMetresWithShiftedNames) {
  REQUIRE_REFERENCE();
  const auto path = cohort::test::reference_dir() / "gait2354_core_tests" / "ik" / "subject01_synthetic_marker_data.trc";
  const MarkerTable t = read_trc(path.string());
  EXPECT_EQ(t.units, "m");
  ASSERT_EQ(t.num_markers(), 31);
  EXPECT_EQ(t.names[0], "Sternum");
  EXPECT_EQ(t.names[1], "R.Acromium");
  const Eigen::Vector3d p = t.position(0, "Sternum");
  EXPECT_DOUBLE_EQ(p.x(), 0.67076);
  EXPECT_DOUBLE_EQ(p.y(), 1.3961);
  EXPECT_DOUBLE_EQ(p.z(), -0.025106);
  EXPECT_EQ(t.trajectory("R.Acromium").rows(), 73);
  EXPECT_DOUBLE_EQ(t.trajectory("R.Acromium")(1, 0), 0.55839);
  EXPECT_TRUE(t.warnings.empty());
}

TEST(TablesReference, WalkTrcInMillimetres) {
  REQUIRE_REFERENCE();
  const auto path = cohort::test::reference_dir() / "gait10dof18musc_walk" / "subject01_walk.trc";
  const MarkerTable t = read_trc(path.string());
  EXPECT_EQ(t.units, "mm");
  EXPECT_EQ(t.names[0], "R.ASIS");
  EXPECT_NEAR(t.position(0, "R.ASIS").x(), 0.61724762, 1e-15);
  EXPECT_NEAR(t.position(0, "L.ASIS").z(), -0.08890979, 1e-15);
  EXPECT_EQ(t.metadata.at("OrigDataStartFrame"), "1");
  EXPECT_EQ(t.marker("nope"), -1);
  EXPECT_THROW(t.trajectory("nope"), InputError);
}

TEST(TablesReference, LegacyMotionHeader) {
  REQUIRE_REFERENCE();
  const auto path = cohort::test::reference_dir() / "arm26_core_tests" / "id" / "arm26_InverseKinematics.mot";
  const Table t = read_sto(path.string());
  EXPECT_EQ(t.name, "inverse kinematics");
  EXPECT_EQ(t.version, 0);
  EXPECT_TRUE(t.in_degrees);  // an unversioned .mot: SIMM motion, degrees (OpenSim's rule)
  EXPECT_FALSE(t.in_degrees_stated);
  EXPECT_EQ(t.metadata.at("datacolumns"), "12");
  EXPECT_EQ(t.metadata.at("range"), "0.000000 1.000000");
  EXPECT_EQ(t.metadata.at("otherdata"), "1");
  ASSERT_EQ(t.header_text.size(), 1u);
  EXPECT_EQ(t.header_text[0], "# SIMM Motion File Header:");
  EXPECT_EQ(t.labels[0], "r_shoulder_elev");
  EXPECT_DOUBLE_EQ(t.data(0, 0), -0.36571172);
  EXPECT_DOUBLE_EQ(t.time(1), 0.00833333);

  // the legacy GRF file: labels padded with spaces, a header with only datacolumns/datarows
  const Table grf = read_sto(
      (cohort::test::reference_dir() / "gait10dof18musc_core_tests" / "so_spring" / "subject01_walk1_grf.mot").string());
  EXPECT_EQ(grf.name, "subject01_walk1_grf.mot");
  EXPECT_EQ(grf.time_label, "time");
  EXPECT_EQ(grf.labels[0], "ground_force_vx");
  EXPECT_TRUE(grf.has_column("l_ground_torque_z"));
  EXPECT_DOUBLE_EQ(grf.data(0, 0), 101.51197668);

  // an unversioned .sto stays in radians
  const Table id = read_sto(
      (cohort::test::reference_dir() / "arm26_core_tests" / "id" / "std_arm26_InverseDynamics.sto").string());
  EXPECT_FALSE(id.in_degrees);
  EXPECT_FALSE(id.in_degrees_stated);
  EXPECT_DOUBLE_EQ(id.time(0), -0.00000020000000500175);
  ASSERT_EQ(id.header_text.size(), 1u);
  EXPECT_EQ(id.header_text[0], "This file contains inverse dynamics results.");
}

TEST(TablesReference, Version3Header) {
  REQUIRE_REFERENCE();
  const Table t = read_sto((cohort::test::reference_dir() / "walk_armless18musc_emg" / "emg.sto").string());
  EXPECT_EQ(t.name, "");  // the first header line is empty
  EXPECT_EQ(t.version, 3);
  EXPECT_EQ(t.metadata.at("OpenSimVersion"), "4.3-2021-05-18-bc260d303");
  EXPECT_FALSE(t.in_degrees);
  EXPECT_EQ(t.labels.front(), "soleus");
  EXPECT_EQ(t.labels.back(), "gluteus");
  EXPECT_DOUBLE_EQ(t.data(0, 0), 0.01278956271912855);
}

TEST(TablesReference, StatePathsAnd3xLabelsNameTheSameStates) {
  REQUIRE_REFERENCE();
  const auto dir = cohort::test::reference_dir();
  const Table v4 = read_sto((dir / "gait10dof18musc_core_tests" / "cmc" / "gait10dof18musc_std_walk_subject_states_unix.sto").string());
  const Table v3 = read_sto((dir / "gait10dof18musc_walk" / "CMC" / "ResultsCMC" / "walk_subject_states.sto").string());
  ASSERT_EQ(v4.cols(), v3.cols());
  std::set<int> matched;
  for (Eigen::Index j = 0; j < v4.cols(); ++j) {
    const LabelKey key = canonical_label(v4.labels[static_cast<std::size_t>(j)]);
    ASSERT_FALSE(key.quantity.empty()) << v4.labels[static_cast<std::size_t>(j)];
    EXPECT_EQ(v4.find(key.name, key.quantity), j);
    const int k = v3.find(key.name, key.quantity);
    EXPECT_GE(k, 0) << key.name << " " << key.quantity;
    matched.insert(k);
  }
  EXPECT_EQ(static_cast<Eigen::Index>(matched.size()), v3.cols());  // one to one
  EXPECT_EQ(v3.labels[static_cast<std::size_t>(v3.find("hip_flexion_r", "speed"))], "hip_flexion_r_u");
  EXPECT_EQ(v3.labels[static_cast<std::size_t>(v3.find("soleus_r", "activation"))], "soleus_r.activation");
  EXPECT_EQ(v4.labels[static_cast<std::size_t>(v4.find("soleus_r", "fiber_length"))], "/forceset/soleus_r/fiber_length");
  EXPECT_DOUBLE_EQ(v4.time(0), v3.time(0));  // both CMC runs start at 0.63 s
}

// ---------------------------------------------------------------------------------------
// ExternalLoads
// ---------------------------------------------------------------------------------------

TEST(TablesReference, EveryExternalLoadsFileResolvesItsColumns) {
  REQUIRE_REFERENCE();
  int files = 0;
  for (const auto& e : fs::recursive_directory_iterator(cohort::test::reference_dir())) {
    if (!e.is_regular_file() || e.path().extension() != ".xml") continue;
    if (slurp(e.path()).find("<ExternalLoads") == std::string::npos) continue;
    SCOPED_TRACE(e.path().string());
    const ExternalLoads loads = read_external_loads(e.path().string());
    ASSERT_EQ(loads.forces.size(), 2u);
    ASSERT_FALSE(loads.datafile_path.empty());
    EXPECT_EQ(fs::path(loads.datafile_path).parent_path(), e.path().parent_path().lexically_normal());
    const Table data = read_external_loads_data(loads);
    const auto cols = resolve_external_load_columns(loads, data);
    ASSERT_EQ(cols.size(), loads.forces.size());
    for (std::size_t i = 0; i < cols.size(); ++i) {
      const ExternalForce& f = loads.forces[i];
      EXPECT_TRUE(f.enabled);
      EXPECT_EQ(f.force_expressed_in_body, "ground");
      EXPECT_TRUE(f.applied_to_body == "calcn_r" || f.applied_to_body == "calcn_l") << f.applied_to_body;
      ASSERT_TRUE(cols[i].has_force() && cols[i].has_point() && cols[i].has_torque());
      for (int k = 0; k < 3; ++k) {
        const char axis = "xyz"[k];
        EXPECT_EQ(data.labels[static_cast<std::size_t>(cols[i].force[static_cast<std::size_t>(k)])], f.force_identifier + axis);
        EXPECT_EQ(data.labels[static_cast<std::size_t>(cols[i].point[static_cast<std::size_t>(k)])], f.point_identifier + axis);
        EXPECT_EQ(data.labels[static_cast<std::size_t>(cols[i].torque[static_cast<std::size_t>(k)])], f.torque_identifier + axis);
      }
    }
    ++files;
  }
  EXPECT_EQ(files, 5);
}

TEST(TablesReference, ExternalLoadsFields) {
  REQUIRE_REFERENCE();
  const ExternalLoads a = read_external_loads(
      (cohort::test::reference_dir() / "walk_armless18musc_emg" / "external_loads.xml").string());
  EXPECT_EQ(a.name, "grf_walk");
  EXPECT_EQ(a.forces[0].name, "Right_GRF");
  EXPECT_EQ(a.forces[0].force_identifier, "ground_force_r_v");
  EXPECT_EQ(a.forces[1].torque_identifier, "ground_torque_l_");
  EXPECT_EQ(a.datafile, "grf.mot");
  EXPECT_EQ(a.model_kinematics_file, "");
  EXPECT_DOUBLE_EQ(a.lowpass_cutoff_frequency_for_load_kinematics, 6.0);
  const ExternalLoads b = read_external_loads(
      (cohort::test::reference_dir() / "gait2354_walk" / "subject01_walk1_grf.xml").string());
  EXPECT_EQ(b.forces[1].force_identifier, "1_ground_force_v");  // padded with spaces in the file
  EXPECT_EQ(b.forces[1].data_source_name, "Unassigned");
  EXPECT_EQ(b.datafile, "subject01_walk1_grf.mot");
  EXPECT_DOUBLE_EQ(b.lowpass_cutoff_frequency_for_load_kinematics, -1.0);
  EXPECT_GT(b.forces[0].line, 0);
}

TEST(ExternalLoads, BareRootDisabledForcesAndPaths) {
  const std::string xml = R"(<?xml version="1.0"?>
<ExternalLoads name="x">
  <objects>
    <ExternalForce name="a">
      <isDisabled>true</isDisabled>
      <applied_to_body>calcn_r</applied_to_body>
      <force_identifier>F</force_identifier>
    </ExternalForce>
    <ExternalForce name="b">
      <appliesForce>false</appliesForce>
      <applied_to_body>calcn_l</applied_to_body>
      <force_expressed_in_body>calcn_l</force_expressed_in_body>
      <torque_identifier>T_</torque_identifier>
    </ExternalForce>
  </objects>
  <datafile>data\grf.mot</datafile>
  <external_loads_model_kinematics_file>../ik.mot</external_loads_model_kinematics_file>
</ExternalLoads>)";
  const ExternalLoads l = parse_external_loads(xml, "loads.xml", "/tmp/trial");
  ASSERT_EQ(l.forces.size(), 2u);
  EXPECT_FALSE(l.forces[0].enabled);
  EXPECT_FALSE(l.forces[1].enabled);
  EXPECT_EQ(l.forces[0].line, 4);
  EXPECT_TRUE(l.forces[0].applies_force());
  EXPECT_FALSE(l.forces[0].specifies_point());
  EXPECT_FALSE(l.forces[1].applies_force());
  EXPECT_TRUE(l.forces[1].applies_torque());
  EXPECT_EQ(l.forces[1].force_expressed_in_body, "calcn_l");
  EXPECT_EQ(l.forces[1].point_expressed_in_body, "ground");
  EXPECT_EQ(l.datafile_path, "/tmp/trial/data/grf.mot");
  EXPECT_EQ(l.model_kinematics_path, "/tmp/ik.mot");

  // columns: F by x/y/z, T_ by OpenSim's prefix rule (three columns starting with it)
  Table data;
  data.labels = {"Fx", "Fy", "Fz", "T_1", "T_2", "T_3"};
  data.time = Eigen::VectorXd::Zero(1);
  data.data = Eigen::MatrixXd::Zero(1, 6);
  const auto cols = resolve_external_load_columns(l, data);
  EXPECT_EQ(cols[0].force, (std::array<int, 3>{0, 1, 2}));
  EXPECT_FALSE(cols[0].has_point());
  EXPECT_FALSE(cols[0].has_torque());
  EXPECT_EQ(cols[1].torque, (std::array<int, 3>{3, 4, 5}));
  EXPECT_FALSE(cols[1].has_force());
}

TEST(ExternalLoads, IdentifierWithoutColumnsIsAnErrorNamingItAndTheFile) {
  const std::string xml = R"(<OpenSimDocument Version="40000"><ExternalLoads name="g"><objects>
    <ExternalForce name="left">
      <applied_to_body>calcn_l</applied_to_body>
      <force_identifier>1_ground_force_v</force_identifier>
      <point_identifier>1_ground_force_q</point_identifier>
    </ExternalForce></objects><datafile>grf.mot</datafile></ExternalLoads></OpenSimDocument>)";
  const ExternalLoads l = parse_external_loads(xml, "trial_grf.xml", "/data");
  Table data;
  data.file = "/data/grf.mot";
  data.labels = {"1_ground_force_vx", "1_ground_force_vy", "1_ground_force_vz",
                 "1_ground_force_px", "1_ground_force_py", "1_ground_force_pz"};
  data.time = Eigen::VectorXd::Zero(2);
  data.data = Eigen::MatrixXd::Zero(2, 6);
  const InputError e = expect_input_error([&] { resolve_external_load_columns(l, data); });
  EXPECT_EQ(e.file(), "trial_grf.xml");
  EXPECT_EQ(e.line(), 2);
  const std::string what = e.what();
  EXPECT_NE(what.find("1_ground_force_q"), std::string::npos) << what;
  EXPECT_NE(what.find("/data/grf.mot"), std::string::npos) << what;
  EXPECT_NE(what.find("left"), std::string::npos) << what;
}

TEST(ExternalLoads, BadDocuments) {
  EXPECT_THROW(parse_external_loads("<ForceSet/>", "x.xml"), InputError);
  // neither force nor torque
  const InputError e = expect_input_error([] {
    parse_external_loads("<ExternalLoads>\n<objects>\n<ExternalForce name=\"a\"><applied_to_body>b</applied_to_body>"
                         "</ExternalForce></objects></ExternalLoads>",
                         "x.xml");
  });
  EXPECT_EQ(e.line(), 3);
  // an object we cannot model is not dropped
  EXPECT_THROW(parse_external_loads("<ExternalLoads><objects><PrescribedForce name=\"p\"/></objects></ExternalLoads>", "x.xml"),
               InputError);
  const InputError missing = expect_input_error([] { read_external_loads("/nonexistent/loads.xml"); });
  EXPECT_EQ(missing.file(), "/nonexistent/loads.xml");
  ExternalLoads none;
  none.file = "n.xml";
  EXPECT_THROW(read_external_loads_data(none), InputError);
}

// ---------------------------------------------------------------------------------------
// labels
// ---------------------------------------------------------------------------------------

TEST(TableLabels, CanonicalLabel) {
  EXPECT_EQ(canonical_label("/jointset/hip_r/hip_flexion_r/value"), (LabelKey{"hip_flexion_r", "value"}));
  EXPECT_EQ(canonical_label("/jointset/hip_r/hip_flexion_r/speed"), (LabelKey{"hip_flexion_r", "speed"}));
  EXPECT_EQ(canonical_label("/forceset/soleus_r/activation"), (LabelKey{"soleus_r", "activation"}));
  EXPECT_EQ(canonical_label("soleus_r.activation"), (LabelKey{"soleus_r", "activation"}));
  EXPECT_EQ(canonical_label("soleus_r.fiber_length"), (LabelKey{"soleus_r", "fiber_length"}));
  EXPECT_EQ(canonical_label("hip_flexion_r_u"), (LabelKey{"hip_flexion_r_u", ""}));
  EXPECT_EQ(canonical_label("hip_flexion_r"), (LabelKey{"hip_flexion_r", ""}));
  EXPECT_EQ(canonical_label("R.ASIS_tx"), (LabelKey{"R.ASIS_tx", ""}));
  EXPECT_EQ(canonical_label("/soleus_r"), (LabelKey{"soleus_r", ""}));
  EXPECT_EQ(canonical_label("time"), (LabelKey{"time", ""}));
}

TEST(TableLabels, ColumnLookup) {
  Table t;
  t.file = "x.sto";
  t.labels = {"a", "b_u", "m.activation"};
  t.time = Eigen::VectorXd::LinSpaced(3, 0, 1);
  t.data = Eigen::MatrixXd::Random(3, 3);
  EXPECT_EQ(t.column("b_u"), 1);
  EXPECT_EQ(t.column("zz"), -1);
  EXPECT_EQ(t.find("a", "value"), 0);
  EXPECT_EQ(t.find("b", "speed"), 1);
  EXPECT_EQ(t.find("m", "activation"), 2);
  EXPECT_EQ(t.find("a", ""), 0);
  EXPECT_EQ(t.find("m", "fiber_length"), -1);
  const InputError e = expect_input_error([&] { t.require_column("zz"); });
  EXPECT_EQ(e.file(), "x.sto");
  EXPECT_NE(std::string(e.what()).find("zz"), std::string::npos);
  t.add_column("c", Eigen::VectorXd::Constant(3, 2.0));
  EXPECT_EQ(t.cols(), 4);
  EXPECT_EQ(t.column_values("c")(2), 2.0);
}

// ---------------------------------------------------------------------------------------
// .sto/.mot reading details and errors
// ---------------------------------------------------------------------------------------

TEST(Sto, SpaceSeparatedAndHeaderCountsThatDisagree) {
  const std::string text =
      "walk\nversion=1\nnRows=5\nnColumns=4\ninDegrees=yes\nendheader\n"
      "time q1 q2\n"
      "0 1 2\n"
      "0.5   1.5 2.5\n"
      "\n"
      "1.0 1e-005 -Inf\n";
  const Table t = parse_sto(text, "walk.sto");
  EXPECT_EQ(t.rows(), 3);
  EXPECT_EQ(t.cols(), 2);
  EXPECT_TRUE(t.in_degrees);
  EXPECT_DOUBLE_EQ(t.data(2, 0), 1e-5);
  EXPECT_TRUE(std::isinf(t.data(2, 1)) && t.data(2, 1) < 0);
  ASSERT_EQ(t.warnings.size(), 2u);  // nRows and nColumns
  EXPECT_NE(t.warnings[0].find("nRows=5"), std::string::npos) << t.warnings[0];
  EXPECT_NE(t.warnings[1].find("nColumns=4"), std::string::npos) << t.warnings[1];
}

TEST(Sto, DegreesRules) {
  const std::string legacy = "m\nnRows=1\nnColumns=2\nendheader\ntime\tq\n0\t1\n";
  EXPECT_TRUE(parse_sto(legacy, "a.mot").in_degrees);    // unversioned .mot: SIMM, degrees
  EXPECT_FALSE(parse_sto(legacy, "a.sto").in_degrees);   // unversioned .sto: radians
  EXPECT_FALSE(parse_sto("m\nversion=1\nendheader\ntime\tq\n0\t1\n", "a.mot").in_degrees);
  const Table said = parse_sto("m\nnRows=1\nnColumns=2\nAngles are in degrees.\nendheader\ntime\tq\n0\t1\n", "a.sto");
  EXPECT_TRUE(said.in_degrees);
  EXPECT_TRUE(said.in_degrees_stated);
  EXPECT_FALSE(parse_sto("m\ninDegrees=No\nendheader\ntime\tq\n0\t1\n", "a.mot").in_degrees);
  EXPECT_TRUE(parse_sto("m\ninDegrees=Y\nendheader\ntime\tq\n0\t1\n", "a.sto").in_degrees);
}

TEST(Sto, EmptyCellsAreNaNAndOtherTimeLabels) {
  const Table t = parse_sto("x\nendheader\nTime\ta\tb\n0\t\t2\n1\tNaN\t3\t\t\n", "x.sto");
  EXPECT_EQ(t.time_label, "Time");
  EXPECT_TRUE(std::isnan(t.data(0, 0)));
  EXPECT_TRUE(std::isnan(t.data(1, 0)));
  EXPECT_EQ(t.data(1, 1), 3.0);
  EXPECT_TRUE(t.warnings.empty());
  const Table f = parse_sto("x\nendheader\nframe\ta\n0\t1\n", "x.sto");
  ASSERT_EQ(f.warnings.size(), 1u);
  EXPECT_NE(f.warnings[0].find("frame"), std::string::npos);
}

TEST(Sto, NonNumericCellNamesLineAndColumn) {
  const std::string text = "ik\nversion=1\nnRows=2\nnColumns=3\ninDegrees=yes\nendheader\n"
                           "time\thip\tknee\n0\t1\t2\n0.1\t1.1\tabc\n";
  const InputError e = expect_input_error([&] { parse_sto(text, "ik.mot"); });
  EXPECT_EQ(e.file(), "ik.mot");
  EXPECT_EQ(e.line(), 9);
  EXPECT_NE(e.detail().find("column 3"), std::string::npos) << e.detail();
  EXPECT_NE(e.detail().find("knee"), std::string::npos) << e.detail();
  EXPECT_NE(e.detail().find("abc"), std::string::npos) << e.detail();
}

TEST(Sto, TruncatedRowAndMissingHeaderEnd) {
  const InputError e = expect_input_error([] { parse_sto("x\nendheader\ntime\ta\tb\n0\t1\t2\n1\t1\n", "x.sto"); });
  EXPECT_EQ(e.line(), 5);
  EXPECT_NE(e.detail().find("expected 3"), std::string::npos) << e.detail();
  EXPECT_THROW(parse_sto("x\nendheader\ntime\ta\n0\t1\t2\n", "x.sto"), InputError);  // too many
  const InputError h = expect_input_error([] { parse_sto("x\nversion=1\ntime\ta\n0\t1\n", "x.sto"); });
  EXPECT_NE(h.detail().find("endheader"), std::string::npos);
  EXPECT_THROW(parse_sto("", "x.sto"), InputError);
}

TEST(Sto, MissingFile) {
  const InputError e = expect_input_error([] { read_sto("/nonexistent/folder/ik.mot"); });
  EXPECT_EQ(e.file(), "/nonexistent/folder/ik.mot");
  EXPECT_EQ(e.line(), 0);
}

// ---------------------------------------------------------------------------------------
// .sto writer
// ---------------------------------------------------------------------------------------

TEST(Sto, WriterRoundTripsExactly) {
  Table t;
  t.name = "Coordinates";
  t.in_degrees = true;
  t.labels = {"hip_flexion_r", "/forceset/soleus_r/activation", "x"};
  t.time = Eigen::VectorXd(4);
  t.time << -5e-07, 0.1, 1.0 / 3.0, 2.5;
  t.data = Eigen::MatrixXd(4, 3);
  t.data << 1.0 / 3.0, 1e-300, -0.0,             //
      123456789.123456789, -2.718281828459045, 5e-324,  //
      kNaN, std::numeric_limits<double>::max(), 0.1 + 0.2, //
      -1e22, 7.0, std::numeric_limits<double>::infinity();
  t.header_text = {"Units are S.I. units (second, meters, Newtons, ...)", "Angles are in degrees."};
  t.metadata["nRows"] = "999";  // regenerated, not copied
  t.metadata["DataType"] = "double";
  t.metadata["filter"] = "6Hz";

  const fs::path dir = cohort::test::temp_dir("sto-roundtrip");
  const std::string path = (dir / "out.mot").string();
  write_sto(t, path);
  const Table r = read_sto(path);
  EXPECT_TRUE(r.warnings.empty());
  EXPECT_EQ(r.name, t.name);
  EXPECT_EQ(r.version, 1);
  EXPECT_TRUE(r.in_degrees);
  EXPECT_TRUE(r.in_degrees_stated);
  EXPECT_EQ(r.labels, t.labels);
  EXPECT_EQ(r.header_text, t.header_text);
  EXPECT_EQ(r.metadata.at("nRows"), "4");
  EXPECT_EQ(r.metadata.at("nColumns"), "4");
  EXPECT_EQ(r.metadata.at("filter"), "6Hz");
  EXPECT_FALSE(r.metadata.count("DataType"));
  ASSERT_EQ(r.rows(), 4);
  for (Eigen::Index i = 0; i < 4; ++i) {
    EXPECT_EQ(r.time(i), t.time(i));
    for (Eigen::Index j = 0; j < 3; ++j) {
      if (std::isnan(t.data(i, j))) EXPECT_TRUE(std::isnan(r.data(i, j)));
      else EXPECT_EQ(r.data(i, j), t.data(i, j)) << i << "," << j;
    }
  }
  EXPECT_TRUE(std::signbit(r.data(0, 2)));  // -0 stays -0

  // the layout OpenSim reads: name, version=1, nRows, nColumns, inDegrees, ..., endheader, labels
  const std::string text = format_sto(t);
  EXPECT_EQ(text.rfind("Coordinates\nversion=1\nnRows=4\nnColumns=4\ninDegrees=yes\n", 0), 0u) << text;
  EXPECT_NE(text.find("endheader\ntime\thip_flexion_r\t/forceset/soleus_r/activation\tx\n"), std::string::npos);
}

TEST(TablesReference, StoFilesRoundTripThroughTheWriter) {
  REQUIRE_REFERENCE();
  const fs::path dir = cohort::test::temp_dir("sto-ref-roundtrip");
  for (const char* rel : {"gait10dof18musc_walk/CMC/ResultsCMC/walk_subject_states.sto",
                          "gait10dof18musc_core_tests/so_spring/subject01_walk1_grf.mot",
                          "walk_armless18musc_emg/emg.sto", "arm26_core_tests/id/std_arm26_InverseDynamics.sto"}) {
    SCOPED_TRACE(rel);
    const Table a = read_sto((cohort::test::reference_dir() / rel).string());
    const std::string out = (dir / fs::path(rel).filename()).string();
    write_sto(a, out);
    const Table b = read_sto(out);
    EXPECT_EQ(b.labels, a.labels);
    EXPECT_EQ(b.in_degrees, a.in_degrees);
    EXPECT_EQ(b.name, a.name);
    EXPECT_TRUE(b.time == a.time);
    EXPECT_TRUE(b.data == a.data);
    EXPECT_TRUE(b.warnings.empty());
  }
}

// ---------------------------------------------------------------------------------------
// .trc reading details, errors, writer
// ---------------------------------------------------------------------------------------

namespace {
// A 3-marker trc; `rows` are the data lines (line 7 onwards).
std::string trc_text(const std::string& rows, const std::string& units = "mm", int num_frames = 2) {
  return "PathFileType\t4\t(X/Y/Z)\tt.trc\n"
         "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n"
         "100\t100\t" + std::to_string(num_frames) + "\t3\t" + units + "\t100\t1\t2\n"
         "Frame#\tTime\tA\t\t\tB\t\t\tC\t\t\n"
         "\t\tX1\tY1\tZ1\tX2\tY2\tZ2\tX3\tY3\tZ3\n"
         "\n" + rows;
}
}  // namespace

TEST(Trc, TruncatedRowIsAnErrorWithItsLine) {
  // line 8 stops after marker B, with no tab after its last value
  const std::string text = trc_text("1\t0\t1\t2\t3\t4\t5\t6\t7\t8\t9\n"
                                    "2\t0.01\t1\t2\t3\t4\t5\t6\n");
  const InputError e = expect_input_error([&] { parse_trc(text, "t.trc"); });
  EXPECT_EQ(e.file(), "t.trc");
  EXPECT_EQ(e.line(), 8);
  EXPECT_NE(e.detail().find("8 of 11"), std::string::npos) << e.detail();
  EXPECT_NE(e.detail().find("3 markers"), std::string::npos) << e.detail();
  // too many values
  EXPECT_THROW(parse_trc(trc_text("1\t0\t1\t2\t3\t4\t5\t6\t7\t8\t9\t10\n"), "t.trc"), InputError);
}

TEST(Trc, EmptyCellsAndTrailingEmptyCellsAreMissingMarkers) {
  // row 1: marker B empty between tabs; row 2: marker C missing at the end of the line
  const MarkerTable m = parse_trc(trc_text("1\t0\t1\t2\t3\t\t\t\t7\t8\t9\n"
                                           "2\t0.01\t1\t2\t3\t4\t5\t6\t\t\t\n"),
                                  "t.trc");
  ASSERT_EQ(m.num_frames(), 2);
  EXPECT_FALSE(m.present(0, 1));
  EXPECT_TRUE(m.present(0, 2));
  EXPECT_FALSE(m.present(1, 2));
  EXPECT_TRUE(m.position(1, "C").hasNaN());
  EXPECT_DOUBLE_EQ(m.position(1, "B").y(), 0.005);
  EXPECT_EQ(m.empty_cells, 6);
  EXPECT_EQ(m.nan_cells, 0);
  EXPECT_TRUE(m.warnings.empty());
  // a NaN coordinate makes the whole marker missing, as in OpenSim
  const MarkerTable n = parse_trc(trc_text("1\t0\t1\tNaN\t3\t4\t5\t6\t7\t8\t9\n2\t0.01\t1\t2\t3\t4\t5\t6\t7\t8\t9\n"), "t.trc");
  EXPECT_EQ(n.nan_cells, 1);
  EXPECT_TRUE(std::isnan(n.position(0, "A").x()));
  EXPECT_TRUE(n.present(1, 0));
}

TEST(Trc, NonNumericCellNamesLineColumnAndMarker) {
  const InputError e = expect_input_error(
      [] { parse_trc(trc_text("1\t0\t1\t2\t3\t4\tx5\t6\t7\t8\t9\n"), "t.trc"); });
  EXPECT_EQ(e.line(), 7);
  EXPECT_NE(e.detail().find("column 7"), std::string::npos) << e.detail();
  EXPECT_NE(e.detail().find("'B'"), std::string::npos) << e.detail();
  EXPECT_NE(e.detail().find("x5"), std::string::npos) << e.detail();
  const InputError t = expect_input_error([] { parse_trc(trc_text("1\tzero\t1\t2\t3\t4\t5\t6\t7\t8\t9\n"), "t.trc"); });
  EXPECT_NE(t.detail().find("Time"), std::string::npos);
}

TEST(Trc, HeaderProblems) {
  EXPECT_THROW(parse_trc("Frame#\tTime\n", "t.trc"), InputError);
  EXPECT_THROW(parse_trc(trc_text("1\t0\t1\t2\t3\t4\t5\t6\t7\t8\t9\n", "inch"), "t.trc"), InputError);
  // NumFrames that disagrees: follow the data, warn
  const MarkerTable m = parse_trc(trc_text("0\t0\t1\t2\t3\t4\t5\t6\t7\t8\t9\n", "m", 50), "t.trc");
  EXPECT_EQ(m.num_frames(), 1);
  EXPECT_EQ(m.frames[0], 0);
  ASSERT_EQ(m.warnings.size(), 1u);
  EXPECT_NE(m.warnings[0].find("NumFrames=50"), std::string::npos);
  EXPECT_DOUBLE_EQ(m.position(0, "C").z(), 9.0);
  const InputError missing = expect_input_error([] { read_trc("/nonexistent/walk.trc"); });
  EXPECT_EQ(missing.file(), "/nonexistent/walk.trc");
}

TEST(Trc, WriterRoundTrips) {
  MarkerTable m;
  m.names = {"R.ASIS", "L ASIS", "Top.Head"};
  m.data_rate = 60;
  m.time = Eigen::VectorXd(3);
  m.time << 0.0, 1.0 / 60.0, 2.0 / 60.0;
  m.xyz = Eigen::MatrixXd::Random(3, 9);
  m.xyz(1, 3) = m.xyz(1, 4) = m.xyz(1, 5) = kNaN;  // a gap in the middle
  m.xyz(2, 6) = m.xyz(2, 7) = m.xyz(2, 8) = kNaN;  // missing at the end of the line
  const fs::path dir = cohort::test::temp_dir("trc-roundtrip");

  // metres: exact
  write_trc(m, (dir / "m.trc").string(), "m");
  const MarkerTable a = read_trc((dir / "m.trc").string());
  EXPECT_EQ(a.names, m.names);
  EXPECT_EQ(a.units, "m");
  EXPECT_EQ(a.header_file_name, "m.trc");
  EXPECT_EQ(a.frames, (std::vector<long>{1, 2, 3}));
  EXPECT_TRUE(a.warnings.empty());
  EXPECT_EQ(a.empty_cells, 6);
  ASSERT_EQ(a.xyz.rows(), 3);
  for (Eigen::Index i = 0; i < 3; ++i) {
    EXPECT_EQ(a.time(i), m.time(i));
    for (Eigen::Index j = 0; j < 9; ++j) {
      if (std::isnan(m.xyz(i, j))) EXPECT_TRUE(std::isnan(a.xyz(i, j)));
      else EXPECT_EQ(a.xyz(i, j), m.xyz(i, j));
    }
  }
  // millimetres: equal to rounding
  write_trc(m, (dir / "mm.trc").string(), "mm");
  const MarkerTable b = read_trc((dir / "mm.trc").string());
  EXPECT_EQ(b.units, "mm");
  for (Eigen::Index i = 0; i < 3; ++i)
    for (Eigen::Index j = 0; j < 9; ++j)
      if (!std::isnan(m.xyz(i, j))) {
        EXPECT_NEAR(b.xyz(i, j), m.xyz(i, j), 1e-15);
      }

  // OpenSim's TRC reader counts exactly 2 + 3 x markers cells per row
  std::istringstream in(format_trc(m, "mm"));
  std::string line;
  int lineno = 0;
  while (std::getline(in, line)) {
    if (++lineno < 7) continue;
    EXPECT_EQ(opensim_tokenize(line).size(), 11u) << "line " << lineno << ": " << line;
  }
  EXPECT_EQ(lineno, 9);
}

TEST(TablesReference, TrcFilesRoundTripThroughTheWriter) {
  REQUIRE_REFERENCE();
  const fs::path dir = cohort::test::temp_dir("trc-ref-roundtrip");
  for (const char* rel : {"gait10dof18musc_walk/subject01_walk.trc", "shoulder_abdbonepin_ik/abdbonepin.trc",
                          "gait2354_core_tests/ik/subject01_synthetic_marker_data.trc"}) {
    SCOPED_TRACE(rel);
    const MarkerTable a = read_trc((cohort::test::reference_dir() / rel).string());
    const std::string out = (dir / fs::path(rel).filename()).string();
    write_trc(a, out);  // in the file's own units
    const MarkerTable b = read_trc(out);
    EXPECT_EQ(b.names, a.names);
    EXPECT_EQ(b.units, a.units);
    EXPECT_EQ(b.frames, a.frames);
    EXPECT_DOUBLE_EQ(b.data_rate, a.data_rate);
    EXPECT_EQ(b.orig_num_frames, a.orig_num_frames);
    EXPECT_TRUE(b.time == a.time);
    EXPECT_LE((b.xyz - a.xyz).cwiseAbs().maxCoeff(), 1e-15);  // mm -> m -> mm rounding only
    EXPECT_TRUE(b.warnings.empty());  // NumFrames now matches the rows
  }
}

TEST(Tables, WindowsLineEndsAndByteOrderMark) {
  const Table t = parse_sto("\xEF\xBB\xBFik\r\nversion=1\r\nnRows=1\r\nnColumns=2\r\ninDegrees=no\r\nendheader\r\ntime\tq\r\n0\t1.5\r\n",
                            "ik.sto");
  EXPECT_EQ(t.name, "ik");
  EXPECT_EQ(t.labels, (std::vector<std::string>{"q"}));
  EXPECT_EQ(t.data(0, 0), 1.5);
  EXPECT_TRUE(t.warnings.empty());
  std::string trc = trc_text("1\t0\t1\t2\t3\t4\t5\t6\t7\t8\t9\n2\t0.01\t1\t2\t3\t4\t5\t6\t7\t8\t9\t\n");
  std::string crlf;
  for (char c : trc) crlf += c == '\n' ? std::string("\r\n") : std::string(1, c);
  const MarkerTable m = parse_trc(crlf, "t.trc");
  EXPECT_EQ(m.num_frames(), 2);
  EXPECT_EQ(m.names.back(), "C");
  EXPECT_DOUBLE_EQ(m.position(1, "C").z(), 0.009);
  EXPECT_EQ(m.empty_cells, 0);
}
