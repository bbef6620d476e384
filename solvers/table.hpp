#pragma once
// A time-series table as OpenSim's .sto/.mot files hold it (in memory; the solvers work on it,
// the file formats in pipeline/ read and write it): one time column, labelled data
// columns, the header's key/values and whether angles are in degrees. The readers and writers
// of the file formats live in sto.hpp (.sto/.mot), trc.hpp (markers) and external_loads.hpp.
#include <Eigen/Core>
#include <map>
#include <string>
#include <string_view>
#include <vector>

namespace cohort {

/// A time series: `time` (one entry per row) and `data` (rows x labels), column `j` of `data`
/// being labelled `labels[j]`. The time column is not part of `labels` or `data`.
struct Table {
  /// The table's name: the first header line of a .sto/.mot ("Coordinates", "controls", ...).
  std::string name;
  /// Label of the time column as written in the file ("time" unless the file says otherwise).
  std::string time_label = "time";
  /// Data column labels, without the time column, in file order.
  std::vector<std::string> labels;
  /// Time of each row (s).
  Eigen::VectorXd time;
  /// Values: rows x labels.size(). NaN where a file had an empty cell or NaN.
  Eigen::MatrixXd data;

  /// Whether rotational values are in degrees. See `in_degrees_stated` and sto.hpp for the rule
  /// used when a file does not say.
  bool in_degrees = false;
  /// true when the header had an `inDegrees=` line (or OpenSim's "Angles are in ..." line).
  bool in_degrees_stated = false;
  /// Header version read: 0 when the header has no `version=` line (legacy SIMM-style and
  /// unversioned files), else the number given (1 or 3 in practice). The writer writes 1.
  int version = 0;
  /// Header keys and values: `key=value` lines (nRows, nColumns, inDegrees, DataType,
  /// OpenSimVersion, ...) and legacy SIMM `key value` lines (datacolumns, datarows, range,
  /// otherdata, units, ...), values trimmed, as written.
  std::map<std::string, std::string> metadata;
  /// Free-text header lines (descriptions, `# SIMM Motion File Header:`), trimmed, in order.
  std::vector<std::string> header_text;
  /// What the reader noticed but followed the data for (header counts that disagree, ...).
  std::vector<std::string> warnings;
  /// The file it was read from ("" when built in memory); used in error messages.
  std::string file;

  /// Number of rows (time points).
  Eigen::Index rows() const { return time.size(); }
  /// Number of data columns, without the time column.
  Eigen::Index cols() const { return static_cast<Eigen::Index>(labels.size()); }

  /// Index into `labels`/`data` of the column with exactly this label, or -1.
  int column(std::string_view label) const;
  bool has_column(std::string_view label) const { return column(label) >= 0; }
  /// Like column(), but throws InputError naming the file and the label when it is absent.
  int require_column(std::string_view label) const;
  /// The values of a column by label (InputError when absent).
  Eigen::VectorXd column_values(std::string_view label) const;

  /// Index of the column holding `quantity` of `name`, whatever the labelling convention:
  /// 4.x state paths (`/jointset/hip_r/hip_flexion_r/value`, `/forceset/soleus_r/activation`),
  /// 3.x labels (`soleus_r.activation`), and the 3.x coordinate forms: for quantity "value"
  /// also the bare name (`hip_flexion_r`), for quantity "speed" also `<name>_u`. With an
  /// empty quantity only the bare label matches. -1 when none matches; the first match wins.
  int find(std::string_view name, std::string_view quantity) const;

  /// Appends a data column (its size must equal rows()).
  void add_column(const std::string& label, const Eigen::VectorXd& values);
  /// Checks that time, data and labels agree in size (asserts; our own bug otherwise).
  void check_shape() const;
};

/// One column of OpenSim's CHECK_STORAGE_AGAINST_STANDARD: the standard splined (cubic,
/// interpolating), evaluated at the result's times within the common range, and
/// sqrt(Σd²/(N−1)) in the files' units.
struct ColumnRms {
  std::string label;
  double rms = 0, range = 0;  ///< range: the standard column's peak to peak
  int n = 0;
};
/// Every column of `standard` that `result` has (same label), compared as above.
std::vector<ColumnRms> compare_columns(const Table& result, const Table& standard);

/// A column label reduced to what it is about: a coordinate or component name and a quantity.
struct LabelKey {
  std::string name;
  /// "value", "speed", "activation", "fiber_length", ... or "" when the label does not say.
  std::string quantity;
  bool operator==(const LabelKey&) const = default;
};

/// Maps a column label to (name, quantity):
///   `/jointset/hip_r/hip_flexion_r/value`  -> ("hip_flexion_r", "value")
///   `/forceset/soleus_r/activation`        -> ("soleus_r", "activation")
///   `soleus_r.activation`                  -> ("soleus_r", "activation")
///   `hip_flexion_r`, `hip_flexion_r_u`     -> (label, "")   stays as is
/// A path (leading '/') gives its last two segments; a one-segment path gives (segment, "").
/// The 3.x dot form is split only when the part after the last '.' is a known state or
/// output quantity (activation, fiber_length, fiber_velocity, excitation, control, value,
/// speed, tendon_force, fiber_force, normalized_fiber_length, normalized_tendon_force,
/// pennation_angle), so marker-derived labels such as `R.ASIS_tx` stay whole. Suffix
/// conventions without a separator (`_u` for speeds, `_moment`, `_force`) are not decoded:
/// they are ambiguous (a coordinate may itself end in `_u`), so the label stays as is and
/// Table::find() handles the `_u` speed form where the caller asks for a speed.
LabelKey canonical_label(std::string_view label);



}  // namespace cohort
