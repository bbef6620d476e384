#pragma once
// Marker trajectories in the .trc format (PathFileType 4) that OpenSim reads.
//
// Reading. Line 1: `PathFileType 4 (X/Y/Z) <file name>` (tabs or spaces). Line 2: header keys
// (DataRate CameraRate NumFrames NumMarkers Units OrigDataRate OrigDataStartFrame
// OrigNumFrames, any order, others kept as metadata), line 3: their values. Line 4:
// `Frame# Time <marker> ...` with any tab padding (empty cells are skipped, so the usual
// triple tabs and the doubled tabs of some writers both work). Line 5: `X1 Y1 Z1 X2 ...`.
// Then blank lines, then one row per frame: frame number, time, X Y Z per marker.
//
// Missing data. An empty cell or NaN is missing; a marker with any missing coordinate is
// missing as a whole (all three NaN), as in OpenSim. A row that stops early but ends with a
// tab after its last value has its remaining cells empty: those markers are missing. A row
// that stops early with no tab after its last value was cut off: InputError naming the file,
// the line, the cells expected (2 + 3 x markers) and found. So does a row with too many
// values, and a cell that is not a number (with its column and marker).
//
// Counts. NumFrames or NumMarkers that disagree with the data (abdbonepin.trc says 3514
// frames but holds 1991) do not stop the reader: it follows the data (the marker-name row
// and the data rows) and records a warning. Frame numbers are kept as written (they may
// start at 0).
//
// Units. Positions are converted to metres on reading (`mm`, `cm`, `m`, also spelled out);
// `units` remembers what the file used. Other units are an InputError.
#include <Eigen/Core>
#include <limits>
#include <map>
#include <string>
#include <string_view>
#include <vector>

namespace cohort {

/// Marker positions over time, in metres, in the laboratory frame of the file.
struct MarkerTable {
  /// The file it was read from ("" when built in memory).
  std::string file;
  /// Marker names, in file order.
  std::vector<std::string> names;
  /// Frame number of each row as written (rows without a frame number get row index + 1).
  std::vector<long> frames;
  /// Time of each row (s).
  Eigen::VectorXd time;
  /// Positions (m): frames x (3 * markers), columns 3k, 3k+1, 3k+2 = X, Y, Z of marker k.
  /// NaN where a marker is missing.
  Eigen::MatrixXd xyz;

  /// Units the file used ("mm", "m", ...); the writer uses them by default.
  std::string units = "m";
  /// DataRate, CameraRate, OrigDataRate (Hz; NaN when absent).
  double data_rate = std::numeric_limits<double>::quiet_NaN();
  double camera_rate = std::numeric_limits<double>::quiet_NaN();
  double orig_data_rate = std::numeric_limits<double>::quiet_NaN();
  /// OrigDataStartFrame and OrigNumFrames (0 when absent; the writer then writes 1 and the
  /// row count).
  long orig_data_start_frame = 0;
  long orig_num_frames = 0;
  /// NumFrames and NumMarkers as the header states them (-1 when absent).
  long declared_frames = -1;
  long declared_markers = -1;
  /// The name given on line 1 after `(X/Y/Z)`.
  std::string header_file_name;
  /// Every key of lines 2-3 with its value as written.
  std::map<std::string, std::string> metadata;
  /// Coordinate cells that were empty, and that held NaN, in the file (README-style counts).
  long empty_cells = 0;
  long nan_cells = 0;
  /// What the reader noticed but followed the data for.
  std::vector<std::string> warnings;

  Eigen::Index num_frames() const { return time.size(); }
  Eigen::Index num_markers() const { return static_cast<Eigen::Index>(names.size()); }
  /// Index of a marker by name, or -1.
  int marker(std::string_view name) const;
  /// Like marker(), but InputError naming the file and the marker when absent.
  int require_marker(std::string_view name) const;
  /// Position (m) of marker `k` at row `frame`.
  Eigen::Vector3d position(Eigen::Index frame, int k) const {
    return xyz.block<1, 3>(frame, 3 * k).transpose();
  }
  /// Position (m) of a named marker at row `frame` (InputError when the marker is absent).
  Eigen::Vector3d position(Eigen::Index frame, std::string_view name) const {
    return position(frame, require_marker(name));
  }
  /// frames x 3 trajectory (m) of a named marker.
  Eigen::MatrixXd trajectory(std::string_view name) const {
    return xyz.middleCols(3 * require_marker(name), 3);
  }
  /// true when marker `k` is present (no NaN) at row `frame`.
  bool present(Eigen::Index frame, int k) const { return !xyz.block<1, 3>(frame, 3 * k).hasNaN(); }
};

/// How many of `units` make a metre ("mm" -> 1000, "m" -> 1); false when it is not a length
/// unit we know: m, cm, mm, also spelled out (metres, millimeters, ...), case-insensitive.
bool trc_units_per_metre(std::string_view units, double& units_per_metre);

/// Reads a .trc file (see the rules above). InputError with file and line on bad content.
MarkerTable read_trc(const std::string& path);
/// Parses .trc text; `path` names it in errors.
MarkerTable parse_trc(const std::string& text, const std::string& path);

/// .trc text in OpenSim's layout (TRCFileAdapter): header lines, names row with three tabs per
/// marker, X1 Y1 Z1 row, a blank line, then the rows; positions in `units` (empty: the table's
/// own units), numbers in the shortest round-trip form, missing markers as empty cells.
/// NumFrames is the row count; CameraRate/OrigDataRate default to DataRate, OrigDataStartFrame
/// to 1, OrigNumFrames to the row count. Frame numbers are the table's (1.. if it has none).
std::string format_trc(const MarkerTable& markers, const std::string& units = "");
/// Writes format_trc() to `path` (its file name goes on line 1).
void write_trc(const MarkerTable& markers, const std::string& path, const std::string& units = "");

}  // namespace cohort
