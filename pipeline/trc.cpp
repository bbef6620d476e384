#include "pipeline/trc.hpp"

#include <cmath>
#include <filesystem>
#include <set>

#include "model/error.hpp"
#include "pipeline/table.hpp"

namespace cohort {

using table_io::format_number;
using table_io::lower;
using table_io::parse_number;
using table_io::split_cells;
using table_io::trim;

namespace {

// Whitespace-separated tokens, empty ones dropped.
std::vector<std::string_view> tokens(std::string_view line) {
  std::vector<std::string_view> out;
  for (const auto c : split_cells(line))
    if (!c.empty()) out.push_back(c);
  return out;
}

long parse_whole(const std::string& path, int line, const std::string& key, const std::string& value) {
  double v;
  if (!parse_number(value, v) || !std::isfinite(v) || v != std::floor(v))
    throw InputError(path, line, key + " '" + value + "' is not a whole number");
  return static_cast<long>(v);
}

double parse_rate(const std::string& path, int line, const std::string& key, const std::string& value) {
  double v;
  if (!parse_number(value, v)) throw InputError(path, line, key + " '" + value + "' is not a number");
  return v;
}

bool looks_numeric(std::string_view cell) {
  double v;
  return parse_number(cell, v);
}

}  // namespace

int MarkerTable::marker(std::string_view name) const {
  for (std::size_t k = 0; k < names.size(); ++k)
    if (names[k] == name) return static_cast<int>(k);
  return -1;
}

int MarkerTable::require_marker(std::string_view name) const {
  const int k = marker(name);
  if (k < 0)
    throw InputError(file, 0, "no marker named '" + std::string(name) + "' (the file has " +
                                  std::to_string(names.size()) + " markers)");
  return k;
}

bool trc_units_per_metre(std::string_view units, double& units_per_metre) {
  const std::string u = lower(trim(units));
  if (u == "m" || u == "meter" || u == "meters" || u == "metre" || u == "metres") {
    units_per_metre = 1.0;
  } else if (u == "mm" || u == "millimeter" || u == "millimeters" || u == "millimetre" ||
             u == "millimetres") {
    units_per_metre = 1000.0;
  } else if (u == "cm" || u == "centimeter" || u == "centimeters" || u == "centimetre" ||
             u == "centimetres") {
    units_per_metre = 100.0;
  } else {
    return false;
  }
  return true;
}

MarkerTable parse_trc(const std::string& text, const std::string& path) {
  MarkerTable m;
  m.file = path;
  const std::vector<std::string_view> lines = table_io::split_lines(text);
  if (lines.empty()) throw InputError(path, 0, "the file is empty (expected a .trc header)");

  // line 1: PathFileType 4 (X/Y/Z) <name>
  {
    const auto t = tokens(lines[0]);
    if (t.empty() || t[0] != "PathFileType")
      throw InputError(path, 1, "expected 'PathFileType' at the start of a .trc file, found '" +
                                    std::string(trim(lines[0]).substr(0, 40)) + "'");
    if (t.size() < 2 || t[1] != "4")
      m.warnings.push_back("PathFileType is '" + (t.size() < 2 ? std::string() : std::string(t[1])) +
                           "', not 4; read as PathFileType 4");
    const std::string_view first = trim(lines[0]);
    const std::size_t xyz = first.find("(X/Y/Z)");
    if (xyz != std::string_view::npos) m.header_file_name = std::string(trim(first.substr(xyz + 7)));
  }
  if (lines.size() < 5)
    throw InputError(path, static_cast<int>(lines.size()),
                     "the .trc header is cut short: expected 5 header lines (PathFileType, keys, "
                     "values, marker names, X1 Y1 Z1)");

  // lines 2-3: keys and their values
  const auto keys = tokens(lines[1]);
  const auto values = tokens(lines[2]);
  if (keys.empty()) throw InputError(path, 2, "expected the header keys (DataRate CameraRate NumFrames ...)");
  if (values.size() < keys.size())
    throw InputError(path, 3,
                     "header key '" + std::string(keys[values.size()]) + "' (line 2) has no value: " +
                         std::to_string(keys.size()) + " keys but " + std::to_string(values.size()) +
                         " values");
  if (values.size() > keys.size())
    m.warnings.push_back("line 3 has " + std::to_string(values.size()) + " values for " +
                         std::to_string(keys.size()) + " keys; the extra values are ignored");
  for (std::size_t j = 0; j < keys.size(); ++j) m.metadata[std::string(keys[j])] = std::string(values[j]);
  auto has = [&](const char* k) { return m.metadata.count(k) > 0; };
  if (has("DataRate")) m.data_rate = parse_rate(path, 3, "DataRate", m.metadata["DataRate"]);
  if (has("CameraRate")) m.camera_rate = parse_rate(path, 3, "CameraRate", m.metadata["CameraRate"]);
  if (has("OrigDataRate")) m.orig_data_rate = parse_rate(path, 3, "OrigDataRate", m.metadata["OrigDataRate"]);
  if (has("NumFrames")) m.declared_frames = parse_whole(path, 3, "NumFrames", m.metadata["NumFrames"]);
  if (has("NumMarkers")) m.declared_markers = parse_whole(path, 3, "NumMarkers", m.metadata["NumMarkers"]);
  if (has("OrigDataStartFrame"))
    m.orig_data_start_frame = parse_whole(path, 3, "OrigDataStartFrame", m.metadata["OrigDataStartFrame"]);
  if (has("OrigNumFrames")) m.orig_num_frames = parse_whole(path, 3, "OrigNumFrames", m.metadata["OrigNumFrames"]);
  if (!has("Units"))
    throw InputError(path, 2, "no Units key in the header (needed to know whether positions are mm or m)");
  m.units = m.metadata["Units"];
  double per_metre = 1.0;
  if (!trc_units_per_metre(m.units, per_metre))
    throw InputError(path, 3, "Units '" + m.units + "' is not a length unit we know (m, cm, mm)");

  // line 4: Frame# Time <names> (tab-separated names may hold spaces)
  {
    std::vector<std::string_view> t;
    for (const auto c : table_io::split_label_cells(lines[3]))
      if (!c.empty()) t.push_back(c);
    if (t.size() < 2 || lower(t[0]) != "frame#" || lower(t[1]) != "time")
      throw InputError(path, 4, "expected the marker-name row 'Frame#<tab>Time<tab><marker>...', found '" +
                                    std::string(trim(lines[3]).substr(0, 40)) + "'");
    std::set<std::string_view> seen;
    for (std::size_t j = 2; j < t.size(); ++j) {
      if (!seen.insert(t[j]).second)
        throw InputError(path, 4, "marker '" + std::string(t[j]) + "' is named twice");
      m.names.emplace_back(t[j]);
    }
  }
  const std::size_t nm = m.names.size();
  if (m.declared_markers >= 0 && m.declared_markers != static_cast<long>(nm))
    m.warnings.push_back("header says NumMarkers=" + std::to_string(m.declared_markers) + " but line 4 names " +
                         std::to_string(nm) + " markers; following the names");

  // line 5: X1 Y1 Z1 ... (absent in some files: then data starts here)
  std::size_t i = 4;
  {
    const auto t = tokens(lines[4]);
    if (!t.empty() && looks_numeric(t[0])) {
      m.warnings.push_back("no X1 Y1 Z1 row on line 5; data starts there");
    } else {
      if (!t.empty() && t.size() != 3 * nm)
        m.warnings.push_back("line 5 has " + std::to_string(t.size()) + " coordinate labels for " +
                             std::to_string(nm) + " markers (expected " + std::to_string(3 * nm) + ")");
      ++i;
    }
  }

  // data rows
  const std::size_t expected = 2 + 3 * nm;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  std::vector<double> pos;
  std::vector<double> times;
  pos.reserve((lines.size() - i) * 3 * nm);
  for (; i < lines.size(); ++i) {
    if (trim(lines[i]).empty()) continue;
    const int line_no = static_cast<int>(i) + 1;
    const std::vector<std::string_view> cells = split_cells(lines[i]);
    std::size_t n = cells.size();
    while (n > 0 && cells[n - 1].empty()) --n;
    const bool trailing_tab = n < cells.size();
    if (n > expected)
      throw InputError(path, line_no,
                       "expected " + std::to_string(expected) + " cells (frame, time and X Y Z for " +
                           std::to_string(nm) + " markers), found " + std::to_string(n));
    if (n < expected && !trailing_tab)
      throw InputError(path, line_no,
                       "the row stops after " + std::to_string(n) + " of " + std::to_string(expected) +
                           " cells (frame, time and X Y Z for " + std::to_string(nm) +
                           " markers): truncated row? (missing values must be empty cells between tabs)");
    const std::size_t row = times.size();
    // frame number and time
    long frame = static_cast<long>(row) + 1;
    if (n > 0 && !cells[0].empty()) {
      double f;
      if (!parse_number(cells[0], f) || !std::isfinite(f) || f != std::floor(f))
        throw InputError(path, line_no, "column 1 (Frame#): '" + std::string(cells[0]) + "' is not a frame number");
      frame = static_cast<long>(f);
    }
    if (n < 2 || cells[1].empty()) throw InputError(path, line_no, "column 2 (Time): empty time cell");
    double t;
    if (!parse_number(cells[1], t))
      throw InputError(path, line_no, "column 2 (Time): '" + std::string(cells[1]) + "' is not a number");
    m.frames.push_back(frame);
    times.push_back(t);
    // markers
    for (std::size_t k = 0; k < nm; ++k) {
      double v[3];
      bool missing = false;
      for (std::size_t c = 0; c < 3; ++c) {
        const std::size_t col = 2 + 3 * k + c;
        const std::string_view cell = col < n ? cells[col] : std::string_view();
        if (cell.empty()) {
          ++m.empty_cells;
          missing = true;
          continue;
        }
        if (!parse_number(cell, v[c]))
          throw InputError(path, line_no,
                           "column " + std::to_string(col + 1) + " (" + "XYZ"[c] + std::to_string(k + 1) +
                               ", marker '" + m.names[k] + "'): '" + std::string(cell) + "' is not a number");
        if (std::isnan(v[c])) {
          ++m.nan_cells;
          missing = true;
        }
      }
      for (std::size_t c = 0; c < 3; ++c) pos.push_back(missing ? nan : v[c] / per_metre);
    }
  }

  const auto nf = static_cast<Eigen::Index>(times.size());
  m.time = Eigen::Map<const Eigen::VectorXd>(times.data(), nf);
  m.xyz.resize(nf, static_cast<Eigen::Index>(3 * nm));
  for (Eigen::Index r = 0; r < nf; ++r)
    for (Eigen::Index c = 0; c < m.xyz.cols(); ++c)
      m.xyz(r, c) = pos[static_cast<std::size_t>(r) * 3 * nm + static_cast<std::size_t>(c)];

  if (m.declared_frames >= 0 && m.declared_frames != static_cast<long>(nf))
    m.warnings.push_back("header says NumFrames=" + std::to_string(m.declared_frames) + " but the file holds " +
                         std::to_string(nf) + " data rows; following the data");
  for (Eigen::Index r = 1; r < m.time.size(); ++r)
    if (!(m.time(r) > m.time(r - 1))) {
      // a repeated or decreasing time: followed, but said
      m.warnings.push_back(std::string("time ") + (m.time(r) == m.time(r - 1) ? "repeats" : "decreases") +
                           " at data row " + std::to_string(r + 1) + " (" + format_number(m.time(r - 1)) +
                           " then " + format_number(m.time(r)) + ")");
      break;
    }
  return m;
}

MarkerTable read_trc(const std::string& path) { return parse_trc(table_io::read_file(path), path); }

static std::string format_trc_named(const MarkerTable& m, const std::string& units_in,
                                    const std::string& file_name) {
  const std::string units = units_in.empty() ? m.units : units_in;
  double per_metre = 1.0;
  if (!trc_units_per_metre(units, per_metre))
    throw InputError(file_name, 0, "cannot write .trc in units '" + units + "' (use m, cm or mm)");
  const Eigen::Index nf = m.num_frames();
  const Eigen::Index nm = m.num_markers();
  if (m.xyz.rows() != nf || m.xyz.cols() != 3 * nm)
    throw InputError(file_name, 0,
                     "marker table shape: xyz is " + std::to_string(m.xyz.rows()) + " x " +
                         std::to_string(m.xyz.cols()) + ", expected " + std::to_string(nf) + " x " +
                         std::to_string(3 * nm));

  double rate = m.data_rate;
  if (!std::isfinite(rate)) rate = nf > 1 ? static_cast<double>(nf - 1) / (m.time(nf - 1) - m.time(0)) : 0.0;
  const double camera = std::isfinite(m.camera_rate) ? m.camera_rate : rate;
  const double orig = std::isfinite(m.orig_data_rate) ? m.orig_data_rate : rate;
  const long start = m.orig_data_start_frame > 0 ? m.orig_data_start_frame : 1;
  const long orig_frames = m.orig_num_frames > 0 ? m.orig_num_frames : static_cast<long>(nf);

  std::string out;
  out += "PathFileType\t4\t(X/Y/Z)\t" + file_name + "\n";
  out += "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n";
  out += format_number(rate) + "\t" + format_number(camera) + "\t" + std::to_string(nf) + "\t" +
         std::to_string(nm) + "\t" + units + "\t" + format_number(orig) + "\t" + std::to_string(start) + "\t" +
         std::to_string(orig_frames) + "\n";
  out += "Frame#\tTime";
  for (const auto& name : m.names) out += "\t" + name + "\t\t";
  out += "\n\t";
  for (Eigen::Index k = 1; k <= nm; ++k) {
    const std::string s = std::to_string(k);
    for (const char* axis : {"\tX", "\tY", "\tZ"}) {
      out += axis;
      out += s;
    }
  }
  out += "\n\n";
  const bool own_frames = static_cast<Eigen::Index>(m.frames.size()) == nf;
  for (Eigen::Index r = 0; r < nf; ++r) {
    out += std::to_string(own_frames ? m.frames[static_cast<std::size_t>(r)] : static_cast<long>(r) + 1);
    out += '\t';
    out += format_number(m.time(r));
    out += '\t';
    // a tab after every value, as OpenSim writes: its reader counts the cells that way
    for (Eigen::Index c = 0; c < 3 * nm; ++c) {
      const double v = m.xyz(r, c);
      if (!std::isnan(v)) out += format_number(v * per_metre);
      out += '\t';
    }
    out += '\n';
  }
  return out;
}

std::string format_trc(const MarkerTable& markers, const std::string& units) {
  const std::string name = markers.header_file_name.empty()
                               ? (markers.file.empty() ? std::string("markers.trc")
                                                       : std::filesystem::path(markers.file).filename().string())
                               : markers.header_file_name;
  return format_trc_named(markers, units, name);
}

void write_trc(const MarkerTable& markers, const std::string& path, const std::string& units) {
  table_io::write_file(path, format_trc_named(markers, units, std::filesystem::path(path).filename().string()));
}

}  // namespace cohort
