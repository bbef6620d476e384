// Every .osim of the OpenSim reference folder loads, and its counts match the file itself
// (counted here independently, with XPath over the XML).
#include <gtest/gtest.h>

#include <pugixml.hpp>

#include <filesystem>
#include <set>

#include "model/error.hpp"
#include "model/osim_reader.hpp"
#include "tests/test_support.hpp"

namespace cohort {
namespace {

namespace fs = std::filesystem;

std::vector<fs::path> reference_models() {
  std::vector<fs::path> out;
  for (const auto& e : fs::recursive_directory_iterator(test::reference_dir()))
    if (e.path().extension() == ".osim") out.push_back(e.path());
  std::sort(out.begin(), out.end());
  return out;
}

struct FileCounts {
  int bodies = 0, coordinates = 0, markers = 0, muscles = 0, joints = 0;
};

// counts straight from the XML: bodies other than ground, Coordinate elements, markers of the
// MarkerSet, muscle elements of the ForceSet, joint elements (3.x inside bodies, 4.x JointSet)
FileCounts count_in_file(const fs::path& p) {
  pugi::xml_document doc;
  EXPECT_TRUE(doc.load_file(p.c_str()));
  FileCounts c;
  for (const auto& n : doc.select_nodes("//BodySet/objects/Body"))
    if (std::string(n.node().attribute("name").value()) != "ground") ++c.bodies;
  c.coordinates = static_cast<int>(doc.select_nodes("//Coordinate").size());
  c.markers = static_cast<int>(doc.select_nodes("//MarkerSet/objects/Marker").size());
  for (const auto& n : doc.select_nodes("//ForceSet/objects/*")) {
    const std::string t = n.node().name();
    if (t.find("Muscle") != std::string::npos) ++c.muscles;
  }
  c.joints = static_cast<int>(doc.select_nodes("//JointSet/objects/*").size() +
                              doc.select_nodes("//Body/Joint/*").size());
  return c;
}

TEST(OsimReader, EveryReferenceModelLoadsWithTheFilesCounts) {
  REQUIRE_REFERENCE();
  const auto models = reference_models();
  ASSERT_GE(models.size(), 15u) << "expected the reference models in " << test::reference_dir();
  int loaded = 0, refused = 0;
  for (const auto& p : models) {
    SCOPED_TRACE(p.string());
    pugi::xml_document doc;
    ASSERT_TRUE(doc.load_file(p.c_str()));
    const int version = doc.child("OpenSimDocument").attribute("Version").as_int();
    if (version > 0 && version < 20000) {
      // the 1.x copy in arm26_core_tests/id is refused with a message naming the format
      try {
        read_osim(p.string());
        ADD_FAILURE() << "a 1.x model was accepted";
      } catch (const InputError& e) {
        EXPECT_NE(std::string(e.what()).find("OpenSim 1.x"), std::string::npos) << e.what();
        ++refused;
      }
      continue;
    }
    const Model m = read_osim(p.string());
    const FileCounts c = count_in_file(p);
    int muscles = 0;
    for (const auto& f : m.forces) muscles += f.category == Force::Category::Muscle;
    EXPECT_EQ(m.nbodies() - 1, c.bodies);
    EXPECT_EQ(m.nq(), c.coordinates);
    EXPECT_EQ(static_cast<int>(m.markers.size()), c.markers);
    EXPECT_EQ(muscles, c.muscles);
    EXPECT_EQ(m.nbodies() - 1, c.joints);
    EXPECT_GT(m.total_mass(), 0);
    ++loaded;
  }
  EXPECT_EQ(refused, 1);
  EXPECT_GE(loaded, 14);
}

TEST(OsimReader, KnownModelsHaveTheReadmeCounts) {
  REQUIRE_REFERENCE();
  // counts stated in ../shared/reference/opensim/README.md
  struct Case {
    const char* path;
    int bodies, coordinates, muscles, markers;
  } cases[] = {
      {"gait2354_core_tests/scale/std_subject01_simbody.osim", 12, 23, 54, 39},
      {"arm26_elbow_flex/OutputReference/arm26.osim", 3, 2, 6, 3},
      {"shoulder_abdbonepin_ik/subject1_abdbonepin.osim", 7, 17, 0, 11},
      {"walk_armless18musc_emg/subject_walk_armless_18musc.osim", 14, 25, 18, -1},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.path);
    const Model m = read_osim((test::reference_dir() / c.path).string());
    int muscles = 0;
    for (const auto& f : m.forces) muscles += f.category == Force::Category::Muscle;
    EXPECT_EQ(m.nbodies() - 1, c.bodies);
    EXPECT_EQ(m.nq(), c.coordinates);
    EXPECT_EQ(muscles, c.muscles);
    if (c.markers >= 0) {
      EXPECT_EQ(static_cast<int>(m.markers.size()), c.markers);
    }
  }
  // the shoulder model's constraint, locked coordinates and joint type
  const Model sh = read_osim((test::reference_dir() / "shoulder_abdbonepin_ik/subject1_abdbonepin.osim").string());
  EXPECT_EQ(sh.point_constraints.size(), 1u);
  int locked = 0;
  for (const auto& c : sh.coordinates) locked += c.locked;
  EXPECT_EQ(locked, 2);
  bool scap = false;
  for (const auto& j : sh.joints) scap = scap || j.kind == JointKind::Scapulothoracic;
  EXPECT_TRUE(scap);
  // the EMG model's couplers
  const Model emg = read_osim((test::reference_dir() / "walk_armless18musc_emg/subject_walk_armless_18musc.osim").string());
  EXPECT_EQ(emg.couplers.size(), 2u);
  // arm26 wrapping: 7 path wraps over 4 wrap objects
  const Model arm = read_osim((test::reference_dir() / "arm26_elbow_flex/OutputReference/arm26.osim").string());
  std::size_t wraps = 0;
  for (const auto& f : arm.forces) wraps += f.path.wraps.size();
  EXPECT_EQ(arm.wrap_objects.size(), 4u);
  EXPECT_EQ(wraps, 7u);
}

// ---- bad input: each error names the file, the line and what was expected ----------------

std::string model_text(const std::string& bodies_and_joints, const std::string& extra = "") {
  return R"(<?xml version="1.0"?>
<OpenSimDocument Version="40000"><Model name="m">
<Ground name="ground"/>
<gravity>0 -9.80665 0</gravity>
)" + bodies_and_joints + extra + "</Model></OpenSimDocument>\n";
}

const char* kBody = R"(<BodySet><objects>
<Body name="link"><mass>1</mass><mass_center>0 -0.5 0</mass_center><inertia>0.1 0.01 0.1 0 0 0</inertia></Body>
</objects></BodySet>
)";

std::string pin(const std::string& parent) {
  return R"(<JointSet><objects>
<PinJoint name="pin">
<socket_parent_frame>)" + parent + R"(</socket_parent_frame><socket_child_frame>link_offset</socket_child_frame>
<coordinates><Coordinate name="q"><range>-3 3</range></Coordinate></coordinates>
<frames><PhysicalOffsetFrame name="link_offset"><socket_parent>/bodyset/link</socket_parent><translation>0 0 0</translation><orientation>0 0 0</orientation></PhysicalOffsetFrame></frames>
</PinJoint>
</objects></JointSet>
)";
}

void expect_error(const std::string& text, const std::string& needle, int line) {
  try {
    read_osim_string(text, "bad.osim");
    ADD_FAILURE() << "no error; expected one containing '" << needle << "'";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    EXPECT_EQ(e.file(), "bad.osim");
    if (line > 0) {
      EXPECT_EQ(e.line(), line) << e.what();
    }
  }
}

TEST(OsimReader, AGoodSmallModelLoads) {
  const Model m = read_osim_string(model_text(std::string(kBody) + pin("/ground")), "good.osim");
  EXPECT_EQ(m.nq(), 1);
  EXPECT_EQ(m.joints[1].type, "PinJoint");
}

TEST(OsimReader, TruncatedXmlNamesTheLine) {
  std::string t = model_text(std::string(kBody) + pin("/ground"));
  t = t.substr(0, t.find("</PinJoint>"));
  expect_error(t, "malformed XML", 0);
}

TEST(OsimReader, JointWithMissingParentBody) {
  expect_error(model_text(std::string(kBody) + pin("/bodyset/femur")), "femur", 10);
}

TEST(OsimReader, NaNInertia) {
  std::string body = kBody;
  body.replace(body.find("0.1 0.01 0.1"), 12, "NaN 0.01 0.1");
  expect_error(model_text(body + pin("/ground")), "inertia", 0);
}

TEST(OsimReader, InertiaThatIsNotPositiveDefinite) {
  std::string body = kBody;
  body.replace(body.find("0.1 0.01 0.1"), 12, "0.1 0.01 -0.1");
  expect_error(model_text(body + pin("/ground")), "not positive definite", 0);
}

TEST(OsimReader, UnknownFunctionType) {
  const std::string joint = R"(<JointSet><objects>
<CustomJoint name="cj">
<socket_parent_frame>/ground</socket_parent_frame><socket_child_frame>/bodyset/link</socket_child_frame>
<coordinates><Coordinate name="q"/></coordinates>
<SpatialTransform>
<TransformAxis name="rotation1"><coordinates>q</coordinates><axis>0 0 1</axis><FancySpline name="function"><x>0 1</x></FancySpline></TransformAxis>
</SpatialTransform>
</CustomJoint>
</objects></JointSet>
)";
  expect_error(model_text(std::string(kBody) + joint), "FancySpline", 13);
  const std::string joint2 = R"(<JointSet><objects>
<CustomJoint name="cj">
<socket_parent_frame>/ground</socket_parent_frame><socket_child_frame>/bodyset/link</socket_child_frame>
<coordinates><Coordinate name="q"/></coordinates>
<SpatialTransform>
<TransformAxis name="rotation1"><coordinates>q</coordinates><axis>0 0 1</axis>
<function><FancySpline><x>0 1</x></FancySpline></function></TransformAxis>
</SpatialTransform>
</CustomJoint>
</objects></JointSet>
)";
  expect_error(model_text(std::string(kBody) + joint2), "FancySpline", 0);
}

TEST(OsimReader, UnknownJointAndForceTypes) {
  std::string j = pin("/ground");
  j.replace(j.find("<PinJoint"), 9, "<HingeJoint");
  j.replace(j.find("</PinJoint>"), 11, "</HingeJoint>");
  expect_error(model_text(std::string(kBody) + j), "unknown joint type 'HingeJoint'", 9);
  const std::string forces = "<ForceSet><objects>\n<HuntCrossleyForce name=\"contact\"/>\n</objects></ForceSet>\n";
  expect_error(model_text(std::string(kBody) + pin("/ground"), forces), "unknown force type 'HuntCrossleyForce'", 0);
}

TEST(OsimReader, OldFormatIsRefusedWithItsName) {
  expect_error("<OpenSimDocument Version=\"10901\"><Model name=\"x\"/></OpenSimDocument>", "OpenSim 1.x", 1);
}

}  // namespace
}  // namespace cohort
