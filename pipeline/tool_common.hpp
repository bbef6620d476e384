#pragma once
// Shared pieces of the run-tool implementations (pipeline/run_tool.cpp, run_id.cpp, ...).
#include <string>

#include "model/model.hpp"
#include "pipeline/run_tool.hpp"
#include "pipeline/setup.hpp"
#include "pipeline/table.hpp"

namespace cohort {

class ToolContext {
 public:
  ToolContext(const SetupFile& setup, const RunToolOptions& opt, RunToolReport& report)
      : setup_(setup), opt_(opt), report_(report) {}
  /// The model: --model when given (it fills an empty <model_file/>, and overrides a given
  /// one), else the setup's; an error naming the setup when neither exists.
  Model load_model(const std::string& model_file);
  /// load_model, then the setup's force_set_files appended (the first replacing the model's
  /// force set when `replace`), the first force of every name kept (a warning per duplicate).
  Model load_model(const std::string& model_file, const std::vector<std::string>& force_set_files, bool replace);
  /// Where an output goes: with --out, that folder and the file's own name; else the file
  /// relative to `folder` (the setup's folder or its results directory). Creates the folder.
  std::string output_path(const std::string& file, const std::string& folder) const;
  void warn(const std::string& w);
  void log(const std::string& line) const;

 private:
  const SetupFile& setup_;
  const RunToolOptions& opt_;
  RunToolReport& report_;
};

/// Index of the row whose time is nearest t (the later row on an exact tie), as OpenSim's
/// getNearestRowIndexForTime.
Eigen::Index nearest_row(const Eigen::VectorXd& time, double t);

/// A motion table of coordinates (model order, rotational ones in degrees, OpenSim's header).
Table motion_table(const Model& model, const Eigen::VectorXd& time, const Eigen::MatrixXd& q);

/// A coordinate's values from a coordinates file at `times` (quintic interpolating spline, as
/// OpenSim's GCVSplineSet(5)); rotational columns converted from degrees when the file is.
Eigen::VectorXd coordinate_reference(const Model& model, const Table& file, int coordinate,
                                     const Eigen::VectorXd& times);

/// Value multiplier from the file's units to the model's (π/180 for rotational coordinates of
/// a file in degrees, else 1).
double to_model_units(const Model& model, int coordinate, bool file_in_degrees);

/// The coordinates of a motion in model units: one column per model coordinate the file has
/// (rotational ones converted when the file is in degrees); `columns[k]` is the model coordinate
/// of column k, `missing` the coordinates the file lacks. InputError when it has none.
Table coordinates_in_model_units(const Model& model, const Table& file, std::vector<int>& columns,
                                 std::vector<int>& missing);

/// `cohort run-tool` for InverseDynamicsTool setups (pipeline/run_id.cpp).
RunToolReport run_inverse_dynamics_tool(const SetupFile& setup, const RunToolOptions& options);

/// The model with the first force of every name kept (force_set_files appended to a model may
/// repeat its reserves); a warning per dropped duplicate.
Model without_duplicate_forces(const Model& model, std::vector<std::string>& warnings);

}  // namespace cohort
