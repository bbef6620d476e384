#pragma once
// OpenSim tool setup files (what `opensim-cmd run-tool` reads). Paths inside a setup resolve
// against the setup file's folder, as OpenSim does. Quirks of real files are accepted: the
// misspelled root tag InverseKinemtaticsTool, no OpenSimDocument wrapper, Inf/infinity,
// task sets in external files (<IKTaskSet file="...">), empty <model_file/> (the GUI's
// "current model": cohort takes it from --model), "Unassigned" for no file.
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "model/xml.hpp"

namespace cohort {

/// OpenSim's "no file": empty or "Unassigned".
bool is_unassigned(const std::string& s);

/// A setup file: its parsed document, the tool element, and path resolution.
class SetupFile {
 public:
  explicit SetupFile(const std::string& path);
  /// The tool's element name (InverseKinematicsTool, ..., with the misspelling normalised).
  const std::string& tool() const { return tool_; }
  /// The tool's name attribute ("" when absent).
  const std::string& name() const { return name_; }
  const xml::Document& doc() const { return *doc_; }
  pugi::xml_node node() const { return node_; }
  const std::string& path() const { return path_; }
  std::string folder() const;
  /// A file property resolved against the setup's folder; "" when empty or "Unassigned".
  std::string file(const char* property) const;
  /// A path (already read from somewhere in this setup) resolved against the setup's folder.
  std::string resolve(const std::string& relative) const;
  /// Raw text of a property ("" when absent; "Unassigned" kept as "").
  std::string text(const char* property) const;
  double number(const char* property, double fallback) const;
  bool boolean(const char* property, bool fallback) const;
  std::vector<double> numbers(const char* property) const;
  InputError error(const pugi::xml_node& at, const std::string& message) const { return doc_->error(at, message); }

 private:
  std::string path_, tool_, name_;
  std::shared_ptr<xml::Document> doc_;
  pugi::xml_node node_;
};

struct IKTaskSpec {
  std::string name;
  bool marker = true;  ///< IKMarkerTask (true) or IKCoordinateTask
  bool apply = true;
  double weight = 1;
  /// IKCoordinateTask: "default_value", "manual_value" or "from_file"
  std::string value_type = "default_value";
  double value = 0;
  int line = 0;
};

/// The IKTaskSet of a setup (inline, or the file its `file` attribute names).
std::vector<IKTaskSpec> read_ik_tasks(const SetupFile& setup, const pugi::xml_node& holder);

struct InverseKinematicsSetup {
  std::string name;
  std::string model_file;
  std::string marker_file;
  std::string coordinate_file;
  std::string results_directory;
  std::string output_motion_file;
  double constraint_weight = std::numeric_limits<double>::infinity();
  double accuracy = 1e-5;
  std::vector<IKTaskSpec> tasks;
  std::optional<std::pair<double, double>> time_range;
  bool report_errors = true;
  bool report_marker_locations = false;
};
InverseKinematicsSetup read_inverse_kinematics_setup(const SetupFile& setup);

struct InverseDynamicsSetup {
  std::string name;
  std::string model_file;
  std::string coordinates_file;
  std::string external_loads_file;
  std::string results_directory;
  std::string output_gen_force_file;
  std::vector<std::string> forces_to_exclude;
  double lowpass_cutoff = -1;
  std::optional<std::pair<double, double>> time_range;
  bool coordinates_in_degrees_given = false;
  bool coordinates_in_degrees = true;
};
InverseDynamicsSetup read_inverse_dynamics_setup(const SetupFile& setup);

}  // namespace cohort
