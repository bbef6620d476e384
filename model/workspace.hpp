#pragma once
// Per-thread scratch space and results for one Model (Pinocchio's Data): a Workspace is built
// from a model and holds every per-evaluation quantity. One per thread, one shared const Model.
#include <array>
#include <vector>

#include "model/model.hpp"

namespace cohort {

using Matrix6X = Eigen::Matrix<double, 6, Eigen::Dynamic>;

struct Workspace {
  explicit Workspace(const Model& model);

  // kinematics (per body b; index 0 is ground)
  std::vector<Transform> X_FM;   ///< joint transform, F to M
  std::vector<Transform> X_PB;   ///< pose of body b in its parent body
  std::vector<Transform> X_GB;   ///< pose of body b in ground
  std::vector<Mat6> Xup;         ///< motion transform parent -> b (Featherstone's iXλ); filled by
                                 ///< forward_kinematics with speeds (the algorithms use X_PB)
  Matrix6X S;                    ///< column k: motion subspace of coordinate k, in its child body frame
  Matrix6X S_G;                  ///< the same columns in ground coordinates (about ground's origin)
  std::vector<Vec6> v;           ///< body spatial velocities, body frame
  std::vector<Vec6> a;           ///< body spatial accelerations, body frame
  std::vector<Vec6> c;           ///< velocity-product accelerations (c_J + v x v_J), body frame
  std::vector<Vec6> cJ;          ///< joint velocity-product terms (Ṡ q̇), body frame
  std::vector<Vec6> f;           ///< body forces (RNEA), body frame
  std::vector<Vec3> p_G_markers; ///< marker positions in ground
  Eigen::MatrixXd J_markers;     ///< 3 rows per marker: d p_G / d q

  // dynamics
  Eigen::VectorXd tau;   ///< RNEA result
  Eigen::VectorXd qdd;   ///< ABA result
  Eigen::MatrixXd M;     ///< CRBA result (both triangles filled)
  std::vector<Inertia> Ic_composite;  ///< CRBA: composite rigid-body inertias, body frame
  std::vector<Mat6> Ic;  ///< ABA: articulated inertias, body frame
  std::vector<Vec6> pA;  ///< articulated bias forces
  std::vector<Eigen::Matrix<double, 6, Eigen::Dynamic, 0, 6, 6>> U;
  std::vector<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, 6, 6>> Dinv;
  std::vector<Eigen::Matrix<double, Eigen::Dynamic, 1, 0, 6, 1>> uu;
  Eigen::VectorXd zeros;  ///< nq zeros

  /// How the kinematics evaluates one axis of a function-based joint: a constant (an axis of
  /// no coordinate: its f(0)), a straight line of its coordinate (a LinearFunction), or through
  /// its Function. Saves the virtual calls of the axes that need none; same values.
  struct AxisEval {
    enum class Kind : unsigned char { constant, linear, function };
    Kind kind = Kind::function;
    double slope = 0, intercept = 0;  ///< f(x) = slope x + intercept (constant: intercept)
  };
  /// Model constants that the kinematics reads on every call, cached when the workspace is
  /// built (a Model never changes after finalize()). Per body; index 0 unused.
  struct JointCache {
    std::array<AxisEval, 6> axes;  ///< FunctionBased joints: rotation1..3, translation1..3
    bool M_is_B = false;           ///< X_BM is the identity (the child frame is the body frame)
    bool F_unrotated = false;      ///< R_PF is the identity
  };
  std::vector<JointCache> joint_cache;
};

}  // namespace cohort
