#pragma once
// OpenSim's ExternalLoads XML (ground reaction forces and other applied loads) and the
// matching of its identifiers to the columns of its data file.
//
// Accepted: <OpenSimDocument><ExternalLoads> or a bare <ExternalLoads> root; <ExternalForce>
// elements inside <objects> (or directly inside <ExternalLoads>); 3.x <isDisabled> and 4.x
// <appliesForce>; <datafile>, <external_loads_model_kinematics_file>,
// <lowpass_cutoff_frequency_for_load_kinematics>. Any other element inside <objects> is an
// InputError naming it and its line (we never drop a load silently).
//
// Identifiers (OpenSim's ExternalForce): a force applies when force_identifier is given, a
// point of application when point_identifier is given (else the body's origin), a torque when
// torque_identifier is given; at least a force or a torque is required, and a point without a
// force is an error. Columns are matched as identifier + "x", "y", "z" (e.g. ground_force_v ->
// ground_force_vx/vy/vz, 1_ground_force_p -> 1_ground_force_px/py/pz, ground_torque_ ->
// ground_torque_x/y/z), then X/Y/Z; failing that, by OpenSim's own rule: exactly three
// columns whose labels start with the identifier, in file order.
#include <array>
#include <string>
#include <vector>

#include "pipeline/table.hpp"

namespace cohort {

/// One <ExternalForce>.
struct ExternalForce {
  std::string name;
  /// false when 3.x <isDisabled>true or 4.x <appliesForce>false; true otherwise.
  bool enabled = true;
  /// Body (or frame) the load acts on.
  std::string applied_to_body;
  /// Frame the force (and torque) components are expressed in; "ground" by default.
  std::string force_expressed_in_body = "ground";
  /// Frame the point of application is expressed in; "ground" by default.
  std::string point_expressed_in_body = "ground";
  /// Column-name stems in the data file ("" when not given).
  std::string force_identifier;
  std::string point_identifier;
  std::string torque_identifier;
  /// <data_source_name> as written ("Unassigned" in most files; informational).
  std::string data_source_name;
  /// Line of the <ExternalForce> element in the XML.
  int line = 0;

  bool applies_force() const { return !force_identifier.empty(); }
  bool specifies_point() const { return !point_identifier.empty(); }
  bool applies_torque() const { return !torque_identifier.empty(); }
};

/// An ExternalLoads file.
struct ExternalLoads {
  /// The XML file read ("" when parsed from text).
  std::string file;
  /// The name attribute of <ExternalLoads>.
  std::string name;
  std::vector<ExternalForce> forces;
  /// <datafile> as written, and resolved against the XML file's folder as OpenSim does
  /// ("" when absent or "Unassigned"). Backslashes are read as folder separators.
  std::string datafile;
  std::string datafile_path;
  /// <external_loads_model_kinematics_file> as written and resolved ("" when absent/empty/
  /// "Unassigned"). OpenSim 4 ignores it (with a warning); kept for 3.x setups.
  std::string model_kinematics_file;
  std::string model_kinematics_path;
  /// <lowpass_cutoff_frequency_for_load_kinematics> (Hz); negative means no filtering (-1 default).
  double lowpass_cutoff_frequency_for_load_kinematics = -1.0;
};

/// Reads an ExternalLoads XML file. InputError (file, line, element) on bad content.
ExternalLoads read_external_loads(const std::string& path);
/// Parses ExternalLoads XML text; `label` names it in errors, `folder` resolves relative paths.
ExternalLoads parse_external_loads(const std::string& text, const std::string& label,
                                   const std::string& folder = ".");

/// Reads the data file an ExternalLoads names (InputError when it names none).
Table read_external_loads_data(const ExternalLoads& loads);

/// The data-file columns of one ExternalForce: indices into Table::labels / Table::data
/// (time excluded), in x, y, z order; -1 for a quantity the force does not use.
struct ExternalForceColumns {
  std::string name;
  std::array<int, 3> force{-1, -1, -1};
  std::array<int, 3> point{-1, -1, -1};
  std::array<int, 3> torque{-1, -1, -1};
  bool has_force() const { return force[0] >= 0; }
  bool has_point() const { return point[0] >= 0; }
  bool has_torque() const { return torque[0] >= 0; }
};

/// The x/y/z columns (indices into data.labels) that `identifier` names, by the rules above;
/// false when they cannot be found.
bool match_identifier(const Table& data, const std::string& identifier, std::array<int, 3>& columns);

/// Columns of every ExternalForce (disabled ones included, in file order). InputError naming
/// the force, the identifier, the XML file and line, and the data file when a column is missing.
std::vector<ExternalForceColumns> resolve_external_load_columns(const ExternalLoads& loads, const Table& data);

}  // namespace cohort
