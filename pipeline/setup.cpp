#include "pipeline/setup.hpp"

#include <filesystem>

namespace cohort {

namespace fs = std::filesystem;

namespace {

std::string normalize_tool(const std::string& tag) {
  if (tag == "InverseKinemtaticsTool") return "InverseKinematicsTool";  // a real file's spelling
  return tag;
}


std::string slashes(std::string s) {
  for (auto& c : s)
    if (c == '\\') c = '/';
  return s;
}

}  // namespace

bool is_unassigned(const std::string& s) { return s.empty() || s == "Unassigned" || s == "unassigned"; }

SetupFile::SetupFile(const std::string& path) : path_(path) {
  doc_ = std::make_shared<xml::Document>(path);
  pugi::xml_node root = doc_->root();
  if (std::string(root.name()) == "OpenSimDocument") {
    for (pugi::xml_node c = root.first_child(); c; c = c.next_sibling())
      if (c.type() == pugi::node_element) {
        node_ = c;
        break;
      }
    if (!node_) throw doc_->error(root, "the OpenSimDocument holds no tool");
  } else {
    node_ = root;
  }
  tool_ = normalize_tool(node_.name());
  name_ = node_.attribute("name").value();
}

std::string SetupFile::folder() const {
  const fs::path p = fs::path(path_).parent_path();
  return p.empty() ? "." : p.string();
}

std::string SetupFile::resolve(const std::string& relative) const {
  if (is_unassigned(relative)) return "";
  const fs::path r(slashes(relative));
  if (r.is_absolute()) return r.lexically_normal().string();
  return (fs::path(folder()) / r).lexically_normal().string();
}

std::string SetupFile::text(const char* property) const {
  const std::string t = xml::child_text(node_, property);
  return is_unassigned(t) ? "" : t;
}

std::string SetupFile::file(const char* property) const { return resolve(text(property)); }

double SetupFile::number(const char* property, double fallback) const {
  return xml::number(*doc_, node_, property, fallback);
}

bool SetupFile::boolean(const char* property, bool fallback) const {
  return xml::boolean(*doc_, node_, property, fallback);
}

std::vector<double> SetupFile::numbers(const char* property) const {
  const pugi::xml_node c = node_.child(property);
  if (!c) return {};
  return xml::numbers(*doc_, c);
}

static std::optional<std::pair<double, double>> time_range_of(const SetupFile& s) {
  const auto v = s.numbers("time_range");
  if (v.empty()) return std::nullopt;
  if (v.size() != 2) throw s.error(s.node().child("time_range"), "time_range needs two numbers (start end)");
  if (v[0] > v[1]) throw s.error(s.node().child("time_range"), "time_range starts after it ends");
  return std::make_pair(v[0], v[1]);
}

std::vector<IKTaskSpec> read_ik_tasks(const SetupFile& setup, const pugi::xml_node& holder) {
  std::vector<IKTaskSpec> out;
  if (!holder) return out;
  const xml::Document* doc = &setup.doc();
  std::unique_ptr<xml::Document> external;
  pugi::xml_node set = holder;
  if (const auto f = holder.attribute("file"); f && !is_unassigned(f.value())) {
    const std::string path = setup.resolve(f.value());
    if (!fs::exists(path)) throw setup.error(holder, "the task set file '" + path + "' does not exist");
    external = std::make_unique<xml::Document>(path);
    doc = external.get();
    set = external->root();
    if (std::string(set.name()) == "OpenSimDocument") set = set.first_element_by_path("IKTaskSet");
    if (!set) throw external->error(external->root(), "expected an <IKTaskSet>");
  }
  pugi::xml_node objs = set.child("objects");
  if (!objs) objs = set;
  for (pugi::xml_node t = objs.first_child(); t; t = t.next_sibling()) {
    if (t.type() != pugi::node_element) continue;
    const std::string tag = t.name();
    if (tag == "groups") continue;
    IKTaskSpec spec;
    spec.name = t.attribute("name").value();
    spec.line = doc->line_of(t);
    if (tag == "IKMarkerTask") {
      spec.marker = true;
    } else if (tag == "IKCoordinateTask") {
      spec.marker = false;
      spec.value_type = xml::child_text(t, "value_type");
      if (spec.value_type.empty()) spec.value_type = "default_value";
      if (spec.value_type != "default_value" && spec.value_type != "manual_value" && spec.value_type != "from_file")
        throw doc->error(t, "value_type must be default_value, manual_value or from_file, found '" + spec.value_type + "'");
      spec.value = xml::number(*doc, t, "value", 0.0);
    } else {
      throw doc->error(t, "unknown task type <" + tag + "> (expected IKMarkerTask or IKCoordinateTask)");
    }
    spec.apply = xml::boolean(*doc, t, "apply", true);
    spec.weight = xml::number(*doc, t, "weight", 1.0);
    if (!(spec.weight >= 0)) throw doc->error(t, "a task weight must be zero or positive");
    out.push_back(spec);
  }
  return out;
}

InverseKinematicsSetup read_inverse_kinematics_setup(const SetupFile& s) {
  InverseKinematicsSetup o;
  o.name = s.name();
  o.model_file = s.file("model_file");
  o.marker_file = s.file("marker_file");
  o.coordinate_file = s.file("coordinate_file");
  o.results_directory = s.file("results_directory");
  o.output_motion_file = s.text("output_motion_file");
  o.constraint_weight = s.number("constraint_weight", std::numeric_limits<double>::infinity());
  o.accuracy = s.number("accuracy", 1e-5);
  o.tasks = read_ik_tasks(s, s.node().child("IKTaskSet"));
  o.time_range = time_range_of(s);
  o.report_errors = s.boolean("report_errors", true);
  o.report_marker_locations = s.boolean("report_marker_locations", false);
  if (o.marker_file.empty()) throw s.error(s.node(), "the setup names no <marker_file>");
  return o;
}

InverseDynamicsSetup read_inverse_dynamics_setup(const SetupFile& s) {
  InverseDynamicsSetup o;
  o.name = s.name();
  o.model_file = s.file("model_file");
  o.coordinates_file = s.file("coordinates_file");
  o.external_loads_file = s.file("external_loads_file");
  o.results_directory = s.file("results_directory");
  o.output_gen_force_file = s.text("output_gen_force_file");
  o.forces_to_exclude = xml::split_ws(s.text("forces_to_exclude"));
  o.lowpass_cutoff = s.number("lowpass_cutoff_frequency_for_coordinates", -1);
  o.time_range = time_range_of(s);
  if (s.node().child("coordinates_in_degrees")) {
    o.coordinates_in_degrees_given = true;
    o.coordinates_in_degrees = s.boolean("coordinates_in_degrees", true);
  }
  if (o.coordinates_file.empty()) throw s.error(s.node(), "the setup names no <coordinates_file>");
  return o;
}

}  // namespace cohort
