#pragma once
// The ScaleTool setup file (OpenSim's ScaleTool with GenericModelMaker, ModelScaler and
// MarkerPlacer). Paths resolve against the setup's folder.
#include <array>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "model/scaling.hpp"
#include "pipeline/setup.hpp"

namespace cohort {

struct MeasurementSpec {
  std::string name;
  bool apply = true;
  std::vector<std::pair<std::string, std::string>> pairs;        ///< marker pairs
  std::vector<std::pair<std::string, std::array<bool, 3>>> bodies;  ///< body, axes X Y Z it scales
  pugi::xml_node node;
};

struct ModelScalerSetup {
  bool apply = false;  ///< false too when the setup has no <ModelScaler>
  std::vector<std::string> scaling_order;
  std::vector<MeasurementSpec> measurements;
  std::vector<Scale> manual;
  std::string marker_file;
  std::optional<std::pair<double, double>> time_range;
  bool preserve_mass_distribution = false;
  std::string output_model_file, output_scale_file;  ///< as written (relative to the setup)
  pugi::xml_node node;
};

struct MarkerPlacerSetup {
  bool apply = false;  ///< false too when the setup has no <MarkerPlacer>
  std::vector<IKTaskSpec> tasks;
  std::string marker_file, coordinate_file;
  std::optional<std::pair<double, double>> time_range;
  std::string output_motion_file, output_model_file, output_marker_file;  ///< as written
  double max_marker_movement = -1;
  bool move_model_markers = true;
  pugi::xml_node node;
};

struct ScaleToolSetup {
  std::string name;
  double mass = -1;     ///< subject mass (kg), -1 when absent
  double height = -1;   ///< as written (OpenSim does not use it)
  std::string model_file, marker_set_file;
  ModelScalerSetup scaler;
  MarkerPlacerSetup placer;
};

ScaleToolSetup read_scale_tool_setup(const SetupFile& setup);

}  // namespace cohort
