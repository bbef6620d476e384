#pragma once
// The .osim reader: the "parse + compile" front of the Model (pugixml). Reads OpenSim 4.x
// (JointSet, PhysicalOffsetFrames, sockets) and 3.x (joints inside bodies) layouts. An element
// it cannot model is an InputError naming the element, its name and its line.
#include <string>
#include <vector>

#include "model/model.hpp"

namespace cohort {

struct ReadOptions {
  /// Warnings about elements read approximately (deprecated muscle types, ignored probes).
  std::vector<std::string>* warnings = nullptr;
};

/// Reads a model file.
Model read_osim(const std::string& path, const ReadOptions& options = {});
/// Reads a model from XML text (`label` names it in errors).
Model read_osim_string(const std::string& text, const std::string& label,
                       const ReadOptions& options = {});

/// Appends (or with `replace`, replaces the actuators of) the forces of an OpenSim ForceSet file
/// (force_set_files of SO/CMC setups) to a model, returning the new model.
Model with_force_set(const Model& model, const std::string& force_set_path, bool replace,
                     const ReadOptions& options = {});

/// The element names of the joints, forces, constraints and functions the reader accepts.
const std::vector<std::string>& supported_joint_types();
const std::vector<std::string>& supported_force_types();

}  // namespace cohort
