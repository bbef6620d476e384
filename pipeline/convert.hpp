#pragma once
// `cohort convert FILE.c3d --out DIR`: a C3D file as the OpenSim files a trial needs
// (pipeline/c3d.hpp reads it):
//   <stem>.trc          markers in the model's axes, in the file's units (POINT:UNITS)
//   <stem>_grf.mot      per plate ground_force_v*, ground_force_p*, ground_torque_* (OpenSim's
//                       columns; `1_`, `2_` before those of the second, third plate), analog rate
//   <stem>_grf.xml      an ExternalLoads naming the _grf.mot, one ExternalForce per plate in
//                       contact, on the body given or found from foot-marker proximity
//   <stem>_emg.sto      the analog channels no force plate uses (or the channels asked for)
// Files without plates get no _grf files; without other analog channels no _emg.sto.
#include <map>
#include <string>
#include <vector>

#include "pipeline/c3d.hpp"

namespace cohort {

struct ConvertOptions {
  std::string out_dir = ".";
  C3dImportOptions import;
  /// Analog channels for the _emg.sto (empty: every channel that is not a plate's).
  std::vector<std::string> emg_channels;
};

struct ConvertReport {
  std::vector<std::string> outputs;   ///< files written
  std::vector<std::string> warnings;
  std::vector<std::string> plate_bodies;  ///< per plate ("" when never in contact)
};

/// Converts one file; InputError on bad input (exit code 2 at the command line).
ConvertReport convert_c3d(const std::string& path, const ConvertOptions& options);

/// Parses "1=calcn_r" (plate = body) as the --plate option gives it.
void parse_plate_body(const std::string& text, std::map<int, std::string>& into);

}  // namespace cohort
