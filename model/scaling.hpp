#pragma once
// Scaling a Model by per-body scale factors, as OpenSim's Model::scale does (opensim-core
// Model.cpp, Body.cpp, OffsetFrame.h, Station.cpp, PathPoint.cpp, MovingPathPoint.cpp,
// SpatialTransform.cpp, Wrap*.cpp, CoordinateCouplerConstraint.cpp, the muscles' postScale):
//
// - every joint offset: X_PF.p ⊙ s(parent), X_BM.p ⊙ s(child) (rotations unchanged);
// - CustomJoint translations 4-6: every function except LinearFunction(1, 0) becomes
//   MultiplierFunction(f, |axis|·s(parent)) (an existing MultiplierFunction has its scale
//   multiplied instead); EllipsoidJoint radii ⊙ s(parent); ScapulothoracicJoint ellipsoid radii
//   ⊙ s(parent), winging origin (x, y) ⊙ s(child);
// - marker locations, path-point locations ⊙ s(body); MovingPathPoint x/y/z functions wrapped
//   in MultiplierFunction by s_x, s_y, s_z (only those with a coordinate);
// - wrap objects: translation ⊙ s; cylinder radius by the mean of |R.x ⊙ s| and |R.y ⊙ s|,
//   length by |R.z ⊙ s|; ellipsoid dimension i by |R.col(i) ⊙ s|; sphere radius by mean(s);
//   torus radii by the mean of |R.x ⊙ s| and |R.y ⊙ s|  (R = the wrap frame in its body);
// - couplers whose dependent coordinate is translational: scale_factor by s_x of that joint's
//   parent body (uniform factors only, as OpenSim);
// - bodies: centre of mass ⊙ s; mass by s_x s_y s_z unless preserve_mass_distribution; inertia
//   by OpenSim's rule (uniform factors: × s² (× the mass factor); otherwise the cylinder model of
//   Body::scaleInertialProperties); then, when final_mass > 0, every mass and inertia by
//   final_mass / total mass;
// - muscles: optimal_fiber_length and tendon_slack_length by L_scaled / L_generic, the lengths of
//   the geometry path at the default pose of each model.
// A body missing from the scale set, or whose entry has apply = false, is left unscaled.
#include <string>
#include <vector>

#include "model/model.hpp"

namespace cohort {

/// One entry of an OpenSim ScaleSet.
struct Scale {
  std::string segment;            ///< body (or frame) name
  Vec3 factors = Vec3::Ones();    ///< x, y, z scale factors (dimensionless)
  bool apply = true;
};

/// OpenSim's ScaleSet: entries by segment name (the first applied entry of a name wins).
struct ScaleSet {
  std::vector<Scale> scales;
  /// The applied factors for a segment, or nullptr when it has none (or apply = false).
  const Vec3* find(const std::string& segment) const;
  /// The entry for a segment, or nullptr.
  Scale* entry(const std::string& segment);
  /// A set with ground and every body of `model` at 1 1 1 (ModelScaler's starting point).
  static ScaleSet unity(const Model& model);
};

struct ScalingOptions {
  /// Keep each body's mass (true) or scale it by s_x s_y s_z (false, OpenSim's default).
  bool preserve_mass_distribution = false;
  /// Total mass of the scaled model (kg); <= 0 leaves the total as the factors make it.
  double final_mass = -1;
  /// Rescale muscle optimal_fiber_length and tendon_slack_length with the path length change.
  bool scale_muscles = true;
  /// "" when valid, else why not.
  std::string validate() const;
};

/// What scaling changed, for reports and tests.
struct ScalingReport {
  double mass_before = 0, mass_after = 0;   ///< total mass (kg)
  /// Per force: L_scaled / L_generic of its path at the default pose (0 for forces without one).
  std::vector<double> path_length_ratio;
};

/// The scaled copy of `model` (finalized). Throws InputError when the scale set names a body
/// the model lacks (ground and "<body>_offset" frame entries are accepted), or a factor is not
/// finite and positive; std::invalid_argument on invalid options.
Model scale_model(const Model& model, const ScaleSet& scales, const ScalingOptions& options,
                  ScalingReport* report = nullptr);

/// OpenSim's Body::scaleInertialProperties: the inertia about the centre of mass after scaling
/// by `s` (unscaled_mass: the mass before; scaled_mass: after any mass scaling).
Mat3 scale_inertia(const Mat3& inertia, const Vec3& s, double unscaled_mass, double scaled_mass,
                   bool mass_scaled);

}  // namespace cohort
