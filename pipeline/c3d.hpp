#pragma once
// C3D motion-capture files (markers, analog channels, force plates, events), read by cohort
// itself (Debian has no C3D library). The layout follows the C3D User Guide (c3d.org):
//
// Sections. The file is 512-byte blocks. Block 1 is the header: byte 1 the block of the
// parameter section, word 2 the number of points, word 3 the analog samples per point frame
// (all channels), words 4-5 the first and last frame, words 7-8 POINT:SCALE (a float), word 9
// the first block of the data, words 11-12 the point rate. The parameter section starts with
// 4 bytes (reserved, 0x50, number of blocks, processor type 84 Intel / 85 DEC / 86 SGI-MIPS),
// then group and parameter records: name length (negative: locked), group id (negative: a
// group; positive: a parameter of that group), the name, a 16-bit offset to the next record
// (counted from the offset's own first byte; 0 ends the list), then a group's description,
// or a parameter's type (-1 char, 1 byte, 2 int16, 4 float), dimensions and values (first
// dimension fastest), and description.
//
// Processors. Intel: little-endian, IEEE floats. DEC: little-endian integers, VAX F floats
// (the two 16-bit halves swapped with respect to IEEE and the exponent biased by 2 more: the
// value is the IEEE value of the word-swapped bits divided by 4). SGI/MIPS: big-endian, IEEE.
//
// Data. Per frame: for each point X Y Z and a residual word, then the analog samples of the
// frame (samples x channels, sample-major). POINT:SCALE > 0: 16-bit integers, positions =
// value x scale; POINT:SCALE < 0: floats, already scaled. The residual word: negative means
// the point is invalid in that frame (it becomes NaN, "missing", as a .trc empty cell); else
// its low byte x |scale| is the residual (file units) and its high byte the camera mask (for
// float data the float's integer value holds the same bits). Analog: value = (raw −
// ANALOG:OFFSET) x ANALOG:SCALE x ANALOG:GEN_SCALE, for integer and float data alike
// (ANALOG:FORMAT "UNSIGNED" reads integer samples and offsets as unsigned).
//
// Counts and rates. POINT:USED, POINT:RATE, POINT:SCALE, ANALOG:USED, ANALOG:RATE and
// POINT:DATA_START win over the header when present (a disagreement is a warning); the frame
// range is TRIAL:ACTUAL_START_FIELD/END_FIELD when present (two 16-bit halves, for more than
// 65535 frames), else the header's. Labels: POINT:LABELS then LABELS2, LABELS3, ... (the
// same for ANALOG). Time of frame f (1-based frame numbers as the file counts them) is
// (f − 1) / POINT:RATE; analog sample s of frame f is at (f − 1) / POINT:RATE + s / ANALOG:RATE.
//
// Events. The EVENT group (USED, LABELS, CONTEXTS, TIMES as (minutes, seconds) pairs) on the
// same time base; event_ranges() turns consecutive events of one label and context into
// trial time ranges (e.g. Right Foot Strike to the next: one gait cycle).
//
// Force plates (FORCE_PLATFORM: USED, TYPE, CORNERS (3,4,USED), ORIGIN (3,USED), CHANNEL
// (n,USED; 1-based analog channels), CAL_MATRIX (6,6,USED)), types 1-4; see plate_loads().
//
// Errors. A truncated file, a record or data block outside the file, an impossible count,
// scale or rate, or labels that do not name every point or channel is an InputError naming
// the file, the byte offset or the parameter, and what was expected.
#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "pipeline/external_loads.hpp"
#include "pipeline/table.hpp"
#include "pipeline/trc.hpp"

namespace cohort {

/// Frames (or samples) x values, row-major as the file stores them, in single precision: C3D
/// data is 16-bit integers or 32-bit floats, so float keeps every digit (and halves the memory
/// of long trials).
using C3dMatrix = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

/// One parameter of the parameter section, values decoded.
struct C3dParameter {
  std::string group, name, description;
  int type = 0;                 ///< -1 char, 1 byte, 2 int16, 4 float
  std::vector<int> dims;        ///< as written (first dimension fastest); empty: a scalar
  std::vector<double> numbers;  ///< type 1, 2, 4: every value in file order
  std::vector<std::string> strings;  ///< type -1: one string per column of the first dimension, trailing blanks cut
  long offset = 0;              ///< byte offset of the record in the file (messages)
};

/// One force plate as the FORCE_PLATFORM group describes it (lengths in POINT:UNITS).
struct C3dForcePlate {
  int type = 0;
  std::array<Eigen::Vector3d, 4> corners;  ///< quadrants +x+y, -x+y, -x-y, +x-y of the plate frame, lab frame
  Eigen::Vector3d origin = Eigen::Vector3d::Zero();  ///< plate origin -> surface centre, plate frame
  std::vector<int> channels;               ///< 0-based analog channels (6, or 8 for type 3)
  Eigen::Matrix<double, 6, 6> cal = Eigen::Matrix<double, 6, 6>::Identity();  ///< type 4: out = cal x in
};

struct C3dEvent {
  std::string label, context;  ///< e.g. "Foot Strike", "Right"
  double time = 0;             ///< s, on the file's time base (see above)
};

/// What a C3D file holds.
struct C3dFile {
  std::string file;
  enum class Processor { Intel = 84, Dec = 85, Sgi = 86 };
  Processor processor = Processor::Intel;
  bool float_data = false;   ///< POINT:SCALE < 0
  double point_scale = 1;    ///< POINT:SCALE as written
  double point_rate = 0;     ///< Hz
  double analog_rate = 0;    ///< Hz (0 without analog channels)
  long first_frame = 1;      ///< 1-based frame number of the first data frame
  int samples_per_frame = 0; ///< analog samples per point frame
  std::string point_units = "mm";  ///< POINT:UNITS (mm when absent)

  std::vector<std::string> point_labels;
  Eigen::VectorXd point_time;  ///< s, one per frame
  C3dMatrix points;            ///< frames x (3 x points), POINT:UNITS, NaN where invalid
  C3dMatrix residuals;         ///< frames x points, POINT:UNITS; -1 where invalid

  std::vector<std::string> analog_labels, analog_units;
  Eigen::VectorXd analog_time;  ///< s, one per analog sample
  C3dMatrix analog;             ///< samples x channels, scaled to ANALOG:UNITS

  std::vector<C3dForcePlate> plates;
  std::vector<C3dEvent> events;
  /// Every parameter by "GROUP:NAME" (upper case, as written).
  std::map<std::string, C3dParameter> parameters;
  std::vector<std::string> warnings;

  Eigen::Index frames() const { return point_time.size(); }
  const C3dParameter* parameter(const std::string& group_name) const;
  /// Index of an analog channel by label, or -1.
  int analog_channel(std::string_view label) const;
};

/// Reads a C3D file (InputError on bad content, see above); the file is memory-mapped.
C3dFile read_c3d(const std::string& path);
/// Parses C3D bytes; `label` names them in errors.
C3dFile parse_c3d(std::string_view bytes, const std::string& label);

/// true when the path ends in .c3d (any case).
bool is_c3d_path(const std::string& path);

/// Consecutive events with this label and context as [start, end] time ranges (s), in time
/// order; an empty context matches every context.
std::vector<std::pair<double, double>> event_ranges(const C3dFile& c3d, const std::string& label,
                                                    const std::string& context = "");

/// How a C3D's lab frame becomes the model's frame and how plates are read.
struct C3dImportOptions {
  /// Lab -> model rotation: p_model = R p_lab. Identity by default; a Z-up lab into OpenSim's
  /// Y-up ground is rotation_from_text("x-90").
  Eigen::Matrix3d lab_to_model = Eigen::Matrix3d::Identity();
  /// Below this force along the plate normal (N) the centre of pressure is undefined: force,
  /// point and torque are written as 0, as OpenSim users expect in a _grf.mot.
  double force_threshold_n = 20;
  /// +1: the plate channels give the force on the subject (what Vicon/AMTI files and ezc3d,
  /// which OpenSim's C3DFileAdapter uses, report); -1: they give the force on the plate.
  double force_sign = 1;
  /// Plate (1-based) -> body; plates not listed are assigned from foot-marker proximity.
  std::map<int, std::string> plate_bodies;
  /// Foot markers of each side (empty: the usual names, see c3d.cpp) and the bodies.
  std::vector<std::string> right_markers, left_markers;
  std::string right_body = "calcn_r", left_body = "calcn_l";
};

/// Rotations as text: "" or "none", or a sequence of axis-angle steps in degrees applied in
/// order, e.g. "x-90" or "x-90,y180" (each step rotates about the fixed model axis).
/// InputError naming `what` when the text is not that.
Eigen::Matrix3d rotation_from_text(const std::string& text, const std::string& what);

/// Ground reaction of one plate at the analog rate, in the lab frame rotated by lab_to_model:
/// force (N), centre of pressure (m) and the free moment about the centre of pressure (N·m).
///
/// Plate frame from the corners: x along c1 − c2, z along x × (c1 − c4), y = z × x; the surface
/// centre C is the mean of the corners and ORIGIN is the vector from the plate origin O to C
/// in the plate frame. Per type, the force F and moment M_O (about O, plate frame):
///   type 2: channels Fx Fy Fz Mx My Mz; type 4: the same after CAL_MATRIX;
///   type 3 (Kistler, channels fx12 fx34 fy14 fy23 fz1..fz4, ORIGIN = (a, b, az0)):
///     F = (fx12+fx34, fy14+fy23, fz1+fz2+fz3+fz4), M_O = (b(fz1+fz2−fz3−fz4),
///     a(fz2+fz3−fz1−fz4), b(fx34−fx12) + a(fy14−fy23)), O at (0, 0, az0) below C;
///   then M_C = M_O + F × ORIGIN, COP = C + (−M_Cy/Fz, M_Cx/Fz, 0), free moment
///   Tz = M_Cz − COPx Fy + COPy Fx (the C3D guide's equations);
///   type 1: channels Fx Fy Fz COPx COPy Tz (COP relative to C in the plate frame).
/// Moments are in ANALOG:UNITS of their channel (Nmm or Nm; else N x POINT:UNITS).
struct PlateLoads {
  int plate = 0;  ///< 1-based
  Eigen::MatrixXd force, point, torque;  ///< samples x 3
  std::vector<bool> contact;             ///< normal force at or above the threshold
};
/// A plate of another type gives zero loads and a warning (in `warnings` when given).
std::vector<PlateLoads> plate_loads(const C3dFile& c3d, const C3dImportOptions& options,
                                    std::vector<std::string>* warnings = nullptr);

/// The markers in metres, rotated into the model frame; `units` = POINT:UNITS.
MarkerTable c3d_markers(const C3dFile& c3d, const C3dImportOptions& options);

/// OpenSim's _grf.mot table: per plate `ground_force_vx vy vz px py pz` (plate 1), then
/// `1_ground_force_...` (plate 2), `2_...`, then `ground_torque_x y z`, `1_ground_torque_...`.
Table grf_table(const C3dFile& c3d, const std::vector<PlateLoads>& loads);

/// The body each plate pushes on (index = plate − 1; "" for a plate never in contact), from
/// options.plate_bodies or else the side whose foot markers are nearest the centre of pressure
/// over the plate's contact. InputError when a plate in contact cannot be assigned.
std::vector<std::string> assign_plates(const C3dFile& c3d, const std::vector<PlateLoads>& loads,
                                       const MarkerTable& markers, const C3dImportOptions& options);

/// An ExternalLoads whose forces are the assigned plates, reading `datafile` (a grf_table()).
ExternalLoads c3d_external_loads(const std::vector<std::string>& bodies, const Table& grf,
                                 const std::string& datafile, const std::string& name);
/// OpenSim ExternalLoads XML text for `loads` (its datafile as given).
std::string format_external_loads(const ExternalLoads& loads);

/// The analog channels that no force plate uses (EMG and the like), at the analog rate; with
/// `labels`, only those (InputError naming a label the file lacks).
Table analog_table(const C3dFile& c3d, const std::vector<std::string>& labels = {});

/// Markers from a .trc or a .c3d (by the extension), for the manifest's `markers`.
MarkerTable read_markers_file(const std::string& path, const C3dImportOptions& options = {});
/// External loads from an ExternalLoads .xml, or from a .c3d: its plates assigned to feet, the
/// plate data written as `grf_path` (a _grf.mot) that the returned loads name, and those loads
/// as an ExternalLoads file beside it (`grf_path` with .xml; the returned `file`).
ExternalLoads read_loads_file(const std::string& path, const std::string& grf_path,
                              const C3dImportOptions& options = {});

}  // namespace cohort
