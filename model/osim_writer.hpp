#pragma once
// The .osim writer: a Model as an OpenSim 4.x document (Version 40000): Ground, BodySet (with
// each body's WrapObjectSet), JointSet (every joint with its two PhysicalOffsetFrames
// "<parent>_offset" / "<child>_offset" and sockets; CustomJoint with its SpatialTransform; the
// other joint types by their own properties), ConstraintSet, ForceSet (every leaf property the
// reader kept in Force::properties, with the typed values written over them; GeometryPath with
// PathPoint / ConditionalPathPoint / MovingPathPoint and PathWraps) and MarkerSet. Numbers are
// written in the shortest form that reads back to the same double. OpenSim 4.x reads the result,
// and read_osim reads it back to the same model.
#include <string>

#include "model/model.hpp"

namespace cohort {

/// The model as the text of a 4.x .osim file.
std::string format_osim(const Model& model);

/// Writes format_osim(model) to `path`; InputError when the file cannot be written.
void write_osim(const Model& model, const std::string& path);

}  // namespace cohort
