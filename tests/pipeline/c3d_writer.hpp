#pragma once
// A C3D writer for the tests and the benchmark (header-only): it lays out the header, the
// parameter section and the data section as the C3D User Guide describes (the same layout
// pipeline/c3d.hpp documents), written independently of the reader, in any processor type
// (Intel, DEC, SGI) and data format (16-bit integers x POINT:SCALE, or floats).
#include <Eigen/Core>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

#include "pipeline/c3d.hpp"

namespace cohort::test {

struct C3dWriteSpec {
  C3dFile::Processor processor = C3dFile::Processor::Intel;
  bool float_data = false;
  double point_scale = 0.1;  ///< |POINT:SCALE|; float data writes it negative
  double point_rate = 100;
  long first_frame = 1;
  std::string point_units = "mm";
  std::vector<std::string> point_labels;
  Eigen::MatrixXd points;     ///< frames x 3n, file units; a NaN coordinate marks the point invalid
  Eigen::MatrixXd residuals;  ///< frames x n, file units (empty: 0)
  int samples_per_frame = 0;
  double analog_rate = 0;  ///< ANALOG:RATE (0: point_rate x samples_per_frame)
  std::vector<std::string> analog_labels, analog_units;
  Eigen::MatrixXd analog;               ///< (frames x samples_per_frame) x channels, scaled values
  std::vector<double> analog_scale;     ///< per channel (empty: 1)
  std::vector<int> analog_offset;       ///< per channel (empty: 0)
  double gen_scale = 1;
  std::vector<C3dForcePlate> plates;    ///< corners/origin in point units, 0-based channels
  std::vector<C3dEvent> events;         ///< time = 60 x minutes + seconds
  bool trial_fields = false;            ///< write TRIAL:ACTUAL_START_FIELD/END_FIELD
  std::set<std::string> omit;           ///< "GROUP:NAME" parameters left out (bad-file tests)
};

namespace c3d_detail {

using Proc = C3dFile::Processor;

inline void put16(std::string& s, std::size_t at, int v, Proc p) {
  const auto u = static_cast<std::uint16_t>(v);
  if (p == Proc::Sgi) {
    s[at] = static_cast<char>(u >> 8);
    s[at + 1] = static_cast<char>(u & 0xff);
  } else {
    s[at] = static_cast<char>(u & 0xff);
    s[at + 1] = static_cast<char>(u >> 8);
  }
}

inline void putf(std::string& s, std::size_t at, float v, Proc p) {
  std::uint32_t bits;
  if (p == Proc::Dec) {
    // VAX F: IEEE bits of 4v with the 16-bit halves swapped
    const float w = v * 4.0f;
    std::memcpy(&bits, &w, 4);
    if (v == 0) bits = 0;
    s[at] = static_cast<char>((bits >> 16) & 0xff);
    s[at + 1] = static_cast<char>(bits >> 24);
    s[at + 2] = static_cast<char>(bits & 0xff);
    s[at + 3] = static_cast<char>((bits >> 8) & 0xff);
    return;
  }
  std::memcpy(&bits, &v, 4);
  for (int k = 0; k < 4; ++k) {
    const int shift = p == Proc::Sgi ? 8 * (3 - k) : 8 * k;
    s[at + static_cast<std::size_t>(k)] = static_cast<char>((bits >> shift) & 0xff);
  }
}

inline int to_i16(double v, const char* what) {
  const double r = std::round(v);
  if (!(r >= -32768 && r <= 32767)) throw std::runtime_error(std::string("c3d writer: ") + what + " out of 16-bit range");
  return static_cast<int>(r);
}

struct Param {
  std::string group, name;
  int type = 2;
  std::vector<int> dims;
  std::vector<double> numbers;
  std::vector<std::string> strings;  ///< type -1: padded to the longest
};

inline Param ints(std::string g, std::string n, std::vector<double> v, std::vector<int> dims = {}) {
  Param p{std::move(g), std::move(n), 2, std::move(dims), std::move(v), {}};
  if (p.dims.empty() && p.numbers.size() != 1) p.dims = {static_cast<int>(p.numbers.size())};
  return p;
}
inline Param floats(std::string g, std::string n, std::vector<double> v, std::vector<int> dims = {}) {
  Param p = ints(std::move(g), std::move(n), std::move(v), std::move(dims));
  p.type = 4;
  return p;
}
inline Param chars(std::string g, std::string n, std::vector<std::string> v, bool single = false) {
  Param p{std::move(g), std::move(n), -1, {}, {}, std::move(v)};
  std::size_t len = 1;
  for (const auto& s : p.strings) len = std::max(len, s.size());
  p.dims = single ? std::vector<int>{static_cast<int>(len)}
                  : std::vector<int>{static_cast<int>(len), static_cast<int>(p.strings.size())};
  return p;
}

}  // namespace c3d_detail

/// The bytes of a C3D file holding `spec`.
inline std::string c3d_bytes(const C3dWriteSpec& spec) {
  using namespace c3d_detail;
  const Proc proc = spec.processor;
  const long frames = spec.points.rows() > 0 ? spec.points.rows()
                                             : (spec.samples_per_frame > 0 ? spec.analog.rows() / spec.samples_per_frame : 0);
  const long np = static_cast<long>(spec.point_labels.size());
  const long nch = static_cast<long>(spec.analog_labels.size());
  const long spf = nch > 0 ? spec.samples_per_frame : 0;
  const double scale = spec.float_data ? -std::abs(spec.point_scale) : std::abs(spec.point_scale);
  const double arate = spec.analog_rate != 0 ? spec.analog_rate : spec.point_rate * static_cast<double>(spf);

  // parameters
  std::vector<Param> ps;
  const std::vector<std::string> groups = {"POINT", "ANALOG", "FORCE_PLATFORM", "EVENT", "TRIAL"};
  ps.push_back(ints("POINT", "USED", {static_cast<double>(np)}));
  ps.push_back(floats("POINT", "SCALE", {scale}));
  ps.push_back(floats("POINT", "RATE", {spec.point_rate}));
  ps.push_back(ints("POINT", "FRAMES", {static_cast<double>(static_cast<std::int16_t>(static_cast<std::uint16_t>(frames & 0xffff)))}));
  ps.push_back(chars("POINT", "UNITS", {spec.point_units}, true));
  for (long k = 0, part = 1; k < np || (k == 0 && part == 1); k += 255, ++part) {
    std::vector<std::string> chunk(spec.point_labels.begin() + k,
                                   spec.point_labels.begin() + std::min<long>(np, k + 255));
    ps.push_back(chars("POINT", part == 1 ? "LABELS" : "LABELS" + std::to_string(part), chunk));
    if (np == 0) break;
  }
  ps.push_back(ints("ANALOG", "USED", {static_cast<double>(nch)}));
  if (nch > 0) {
    std::vector<double> sc(static_cast<std::size_t>(nch), 1.0), of(static_cast<std::size_t>(nch), 0.0);
    for (long c = 0; c < nch; ++c) {
      if (!spec.analog_scale.empty()) sc[static_cast<std::size_t>(c)] = spec.analog_scale[static_cast<std::size_t>(c)];
      if (!spec.analog_offset.empty()) of[static_cast<std::size_t>(c)] = spec.analog_offset[static_cast<std::size_t>(c)];
    }
    ps.push_back(chars("ANALOG", "LABELS", spec.analog_labels));
    ps.push_back(floats("ANALOG", "SCALE", sc));
    ps.push_back(ints("ANALOG", "OFFSET", of));
    ps.push_back(floats("ANALOG", "GEN_SCALE", {spec.gen_scale}));
    ps.push_back(floats("ANALOG", "RATE", {arate}));
    std::vector<std::string> units = spec.analog_units;
    units.resize(static_cast<std::size_t>(nch), "V");
    ps.push_back(chars("ANALOG", "UNITS", units));
  }
  if (!spec.plates.empty()) {
    const auto n = static_cast<int>(spec.plates.size());
    std::vector<double> type, corners, origin, channel, cal;
    int per = 6;
    bool any4 = false;
    for (const auto& p : spec.plates) {
      per = std::max(per, static_cast<int>(p.channels.size()));
      any4 = any4 || p.type == 4;
    }
    for (const auto& p : spec.plates) {
      type.push_back(p.type);
      for (int c = 0; c < 4; ++c)
        for (int a = 0; a < 3; ++a) corners.push_back(p.corners[c](a));
      for (int a = 0; a < 3; ++a) origin.push_back(p.origin(a));
      for (int k = 0; k < per; ++k)
        channel.push_back(k < static_cast<int>(p.channels.size()) ? p.channels[static_cast<std::size_t>(k)] + 1 : 0);
      for (int c = 0; c < 6; ++c)
        for (int r = 0; r < 6; ++r) cal.push_back(p.cal(r, c));
    }
    ps.push_back(ints("FORCE_PLATFORM", "USED", {static_cast<double>(n)}));
    ps.push_back(ints("FORCE_PLATFORM", "TYPE", type));
    ps.push_back(floats("FORCE_PLATFORM", "CORNERS", corners, {3, 4, n}));
    ps.push_back(floats("FORCE_PLATFORM", "ORIGIN", origin, {3, n}));
    ps.push_back(ints("FORCE_PLATFORM", "CHANNEL", channel, {per, n}));
    if (any4) ps.push_back(floats("FORCE_PLATFORM", "CAL_MATRIX", cal, {6, 6, n}));
  }
  if (!spec.events.empty()) {
    std::vector<std::string> labels, contexts;
    std::vector<double> times;
    for (const auto& e : spec.events) {
      labels.push_back(e.label);
      contexts.push_back(e.context);
      const double minutes = std::floor(e.time / 60.0);
      times.push_back(minutes);
      times.push_back(e.time - 60.0 * minutes);
    }
    ps.push_back(ints("EVENT", "USED", {static_cast<double>(spec.events.size())}));
    ps.push_back(chars("EVENT", "LABELS", labels));
    ps.push_back(chars("EVENT", "CONTEXTS", contexts));
    ps.push_back(floats("EVENT", "TIMES", times, {2, static_cast<int>(spec.events.size())}));
  }
  const long last = spec.first_frame + frames - 1;
  if (spec.trial_fields || last > 65535) {
    auto halves = [](long v) {
      return std::vector<double>{static_cast<double>(static_cast<std::int16_t>(static_cast<std::uint16_t>(v & 0xffff))),
                                 static_cast<double>(static_cast<std::int16_t>(static_cast<std::uint16_t>(v >> 16)))};
    };
    ps.push_back(ints("TRIAL", "ACTUAL_START_FIELD", halves(spec.first_frame)));
    ps.push_back(ints("TRIAL", "ACTUAL_END_FIELD", halves(last)));
  }
  std::erase_if(ps, [&](const Param& p) { return spec.omit.count(p.group + ":" + p.name) > 0; });

  // the parameter section: groups first, then their parameters
  std::string sec(4, '\0');
  std::vector<std::size_t> offset_fields, starts;
  auto record = [&](int id, const std::string& name, const std::string& body) {
    starts.push_back(sec.size());
    sec.push_back(static_cast<char>(static_cast<int>(name.size())));
    sec.push_back(static_cast<char>(id));
    sec += name;
    offset_fields.push_back(sec.size());
    sec.append(2, '\0');
    sec += body;
  };
  for (std::size_t g = 0; g < groups.size(); ++g) record(-static_cast<int>(g + 1), groups[g], std::string(1, '\0'));
  for (const auto& p : ps) {
    const int gid = static_cast<int>(std::find(groups.begin(), groups.end(), p.group) - groups.begin()) + 1;
    std::string body;
    body.push_back(static_cast<char>(p.type));
    body.push_back(static_cast<char>(p.dims.size()));
    for (int d : p.dims) {
      if (d > 255) throw std::runtime_error("c3d writer: a dimension above 255 in " + p.group + ":" + p.name);
      body.push_back(static_cast<char>(d));
    }
    if (p.type == -1) {
      const std::size_t len = static_cast<std::size_t>(p.dims[0]);
      for (const auto& s : p.strings) {
        std::string padded = s;
        padded.resize(len, ' ');
        body += padded;
      }
    } else {
      const std::size_t at = body.size();
      body.append(p.numbers.size() * static_cast<std::size_t>(p.type), '\0');
      for (std::size_t k = 0; k < p.numbers.size(); ++k) {
        if (p.type == 2) put16(body, at + 2 * k, to_i16(p.numbers[k], "a parameter"), proc);
        else putf(body, at + 4 * k, static_cast<float>(p.numbers[k]), proc);
      }
    }
    body.push_back('\0');  // no description
    record(gid, p.name, body);
  }
  // each offset points from its own first byte to the next record; the last one is 0
  for (std::size_t k = 0; k < offset_fields.size(); ++k)
    put16(sec, offset_fields[k], k + 1 < starts.size() ? static_cast<int>(starts[k + 1] - offset_fields[k]) : 0, proc);
  sec.append(2, '\0');  // end of the records
  const std::size_t nblocks = (sec.size() + 511) / 512;
  sec.resize(nblocks * 512, '\0');
  sec[0] = 1;
  sec[1] = 0x50;
  sec[2] = static_cast<char>(nblocks);
  sec[3] = static_cast<char>(static_cast<int>(proc));
  const long data_block = 2 + static_cast<long>(nblocks);

  // header
  std::string out(512, '\0');
  out[0] = 2;
  out[1] = 0x50;
  put16(out, 2, static_cast<int>(np), proc);
  put16(out, 4, static_cast<int>(nch * spf), proc);
  put16(out, 6, static_cast<int>(std::min<long>(spec.first_frame, 65535)), proc);
  put16(out, 8, static_cast<int>(std::min<long>(last, 65535)), proc);
  put16(out, 10, 10, proc);
  putf(out, 12, static_cast<float>(scale), proc);
  put16(out, 16, static_cast<int>(data_block), proc);
  put16(out, 18, static_cast<int>(spf), proc);
  putf(out, 20, static_cast<float>(spec.point_rate), proc);
  out += sec;

  // data
  const std::size_t word = spec.float_data ? 4 : 2;
  const std::size_t frame_bytes = static_cast<std::size_t>(4 * np + nch * spf) * word;
  const std::size_t base = out.size();
  out.resize(base + frame_bytes * static_cast<std::size_t>(frames), '\0');
  std::vector<double> gain(static_cast<std::size_t>(nch), spec.gen_scale), off(static_cast<std::size_t>(nch), 0.0);
  for (long c = 0; c < nch; ++c) {
    if (!spec.analog_scale.empty()) gain[static_cast<std::size_t>(c)] *= spec.analog_scale[static_cast<std::size_t>(c)];
    if (!spec.analog_offset.empty()) off[static_cast<std::size_t>(c)] = spec.analog_offset[static_cast<std::size_t>(c)];
  }
  for (long f = 0; f < frames; ++f) {
    std::size_t at = base + static_cast<std::size_t>(f) * frame_bytes;
    for (long k = 0; k < np; ++k, at += 4 * word) {
      const double x = spec.points(f, 3 * k), y = spec.points(f, 3 * k + 1), z = spec.points(f, 3 * k + 2);
      const bool valid = !(std::isnan(x) || std::isnan(y) || std::isnan(z));
      const double res = spec.residuals.size() ? spec.residuals(f, k) : 0.0;
      const int rword = valid ? (0x0f << 8) | (to_i16(res / std::abs(scale), "a residual") & 0xff) : -1;
      if (spec.float_data) {
        putf(out, at, valid ? static_cast<float>(x) : 0.f, proc);
        putf(out, at + 4, valid ? static_cast<float>(y) : 0.f, proc);
        putf(out, at + 8, valid ? static_cast<float>(z) : 0.f, proc);
        putf(out, at + 12, static_cast<float>(rword), proc);
      } else {
        put16(out, at, valid ? to_i16(x / scale, "a point coordinate") : 0, proc);
        put16(out, at + 2, valid ? to_i16(y / scale, "a point coordinate") : 0, proc);
        put16(out, at + 4, valid ? to_i16(z / scale, "a point coordinate") : 0, proc);
        put16(out, at + 6, rword, proc);
      }
    }
    for (long s = 0; s < spf; ++s)
      for (long c = 0; c < nch; ++c, at += word) {
        const double raw = spec.analog(f * spf + s, c) / gain[static_cast<std::size_t>(c)] + off[static_cast<std::size_t>(c)];
        if (spec.float_data) putf(out, at, static_cast<float>(raw), proc);
        else put16(out, at, to_i16(raw, "an analog sample"), proc);
      }
  }
  return out;
}

inline void write_c3d(const C3dWriteSpec& spec, const std::string& path) {
  const std::string bytes = c3d_bytes(spec);
  std::ofstream f(path, std::ios::binary);
  f.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  if (!f) throw std::runtime_error("c3d writer: cannot write " + path);
}

}  // namespace cohort::test
