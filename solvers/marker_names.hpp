#pragma once
// Marker names in the data matched to the model's (issue 11): labs' tracking software writes
// "Subject01:RASI", "r.asis", "R_ASIS" or "RightASIS" for the model's "R.ASIS". A data name that
// is not a model marker is matched by its normal form: the part after the last ':' (Vicon's
// subject prefix), lower case, separators ('.', '_', '-', ' ') removed, and a leading
// "right"/"left" written "r"/"l". A match is taken only when it is unique both ways (one data
// marker and one model marker share that form, and the model marker is not already in the
// data); everything else is left as it is.
#include <string>
#include <utility>
#include <vector>

#include "model/model.hpp"

namespace cohort {

/// The normal form of a marker name (see above).
std::string marker_name_key(const std::string& name);

/// The renames (data name, model name) that make `data` names the model's.
std::vector<std::pair<std::string, std::string>> match_marker_names(const Model& model,
                                                                    const std::vector<std::string>& data);

}  // namespace cohort
