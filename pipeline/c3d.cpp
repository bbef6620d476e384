#include "pipeline/c3d.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <limits>
#include <set>

#include <Eigen/Geometry>

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include "model/error.hpp"
#include "pipeline/sto.hpp"

namespace cohort {

namespace {

using Proc = C3dFile::Processor;

// ---- byte decoding -------------------------------------------------------------------------

inline std::uint16_t le16(const unsigned char* p) { return static_cast<std::uint16_t>(p[0] | (p[1] << 8)); }
inline std::uint16_t be16(const unsigned char* p) { return static_cast<std::uint16_t>((p[0] << 8) | p[1]); }

inline float bits_to_float(std::uint32_t bits) {
  float f;
  std::memcpy(&f, &bits, 4);
  return f;
}

// 16-bit words and 32-bit floats of one processor type
template <Proc P>
inline std::int16_t read_i16(const unsigned char* p) {
  return static_cast<std::int16_t>(P == Proc::Sgi ? be16(p) : le16(p));
}

template <Proc P>
inline float read_f32(const unsigned char* p) {
  if constexpr (P == Proc::Intel) {
    return bits_to_float(static_cast<std::uint32_t>(p[0]) | (static_cast<std::uint32_t>(p[1]) << 8) |
                         (static_cast<std::uint32_t>(p[2]) << 16) | (static_cast<std::uint32_t>(p[3]) << 24));
  } else if constexpr (P == Proc::Sgi) {
    return bits_to_float(static_cast<std::uint32_t>(p[3]) | (static_cast<std::uint32_t>(p[2]) << 8) |
                         (static_cast<std::uint32_t>(p[1]) << 16) | (static_cast<std::uint32_t>(p[0]) << 24));
  } else {
    // VAX F: the 16-bit halves swapped with respect to IEEE, exponent bias 129 (IEEE 127)
    const std::uint32_t bits = (static_cast<std::uint32_t>(p[1]) << 24) | (static_cast<std::uint32_t>(p[0]) << 16) |
                               (static_cast<std::uint32_t>(p[3]) << 8) | static_cast<std::uint32_t>(p[2]);
    if ((bits & 0x7f800000u) == 0) return 0.0f;  // exponent 0: zero (VAX has no denormals)
    return bits_to_float(bits) * 0.25f;
  }
}

// bounds-checked reads of the header and the parameter section
struct Bytes {
  const unsigned char* data;
  std::size_t size;
  const std::string& label;
  Proc proc = Proc::Intel;

  void need(std::size_t offset, std::size_t n, const std::string& what) const {
    if (offset > size || n > size - offset)
      throw InputError(label, 0,
                       fmt::format("{} at byte offset {} ({} bytes) lies past the end of the file ({} bytes): "
                                   "truncated file?",
                                   what, offset, n, size));
  }
  int u8(std::size_t o, const std::string& what) const {
    need(o, 1, what);
    return data[o];
  }
  int i8(std::size_t o, const std::string& what) const {
    need(o, 1, what);
    return static_cast<signed char>(data[o]);
  }
  int i16(std::size_t o, const std::string& what) const {
    need(o, 2, what);
    switch (proc) {
      case Proc::Sgi: return read_i16<Proc::Sgi>(data + o);
      default: return read_i16<Proc::Intel>(data + o);
    }
  }
  int u16(std::size_t o, const std::string& what) const { return static_cast<std::uint16_t>(i16(o, what)); }
  double f32(std::size_t o, const std::string& what) const {
    need(o, 4, what);
    switch (proc) {
      case Proc::Sgi: return read_f32<Proc::Sgi>(data + o);
      case Proc::Dec: return read_f32<Proc::Dec>(data + o);
      default: return read_f32<Proc::Intel>(data + o);
    }
  }
};

// a parameter value as an int without undefined behaviour on garbage (out of range: -1)
int to_int(double v) { return std::isfinite(v) && std::abs(v) < 1e9 ? static_cast<int>(v) : -1; }

std::string upper(std::string s) {
  for (char& c : s) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
  return s;
}

std::string rtrim(std::string s) {
  while (!s.empty() && (s.back() == ' ' || s.back() == '\0' || s.back() == '\t')) s.pop_back();
  std::size_t b = 0;
  while (b < s.size() && s[b] == ' ') ++b;
  return s.substr(b);
}

// ---- the parameter section -----------------------------------------------------------------

void read_parameters(const Bytes& b, std::size_t start, std::size_t end, C3dFile& out) {
  std::map<int, std::string> group_names;
  struct Pending {
    int group;
    C3dParameter p;
  };
  std::vector<Pending> params;
  std::size_t pos = start + 4;
  while (pos + 2 <= end) {
    const int n = b.i8(pos, "parameter record");
    if (n == 0) break;
    const int id = b.i8(pos + 1, "parameter record");
    const std::size_t len = static_cast<std::size_t>(std::abs(n));
    const std::string where = fmt::format("parameter record at byte offset {}", pos);
    if (pos + 2 + len + 2 > end)
      throw InputError(b.label, 0, where + ": its name runs past the end of the parameter section (byte " +
                                       std::to_string(end) + ")");
    b.need(pos + 2, len + 2, where);
    std::string name(reinterpret_cast<const char*>(b.data + pos + 2), len);
    name = upper(rtrim(name));
    const std::size_t off_pos = pos + 2 + len;
    const int next = b.i16(off_pos, where);
    std::size_t c = off_pos + 2;
    auto check = [&](std::size_t upto, const char* what) {
      if (upto > end)
        throw InputError(b.label, 0,
                         fmt::format("{} ('{}'): its {} runs past the end of the parameter section (byte {})", where,
                                     name, what, end));
    };
    if (id < 0) {
      group_names[-id] = name;
    } else if (id > 0) {
      C3dParameter p;
      p.name = name;
      p.offset = static_cast<long>(pos);
      check(c + 2, "type");
      p.type = b.i8(c, where);
      const int ndims = b.u8(c + 1, where);
      c += 2;
      if (p.type != -1 && p.type != 1 && p.type != 2 && p.type != 4)
        throw InputError(b.label, 0,
                         fmt::format("{} ('{}'): data type {} (expected -1 char, 1 byte, 2 integer or 4 float)",
                                     where, name, p.type));
      if (ndims > 7)
        throw InputError(b.label, 0, fmt::format("{} ('{}'): {} dimensions (at most 7)", where, name, ndims));
      check(c + static_cast<std::size_t>(ndims), "dimensions");
      std::size_t count = 1;
      for (int d = 0; d < ndims; ++d) {
        p.dims.push_back(b.u8(c + static_cast<std::size_t>(d), where));
        count *= static_cast<std::size_t>(p.dims.back());
      }
      c += static_cast<std::size_t>(ndims);
      const std::size_t elem = static_cast<std::size_t>(std::abs(p.type));
      check(c + count * elem, "values");
      b.need(c, count * elem, where);
      if (p.type == -1) {
        const std::size_t slen = ndims == 0 ? 1 : static_cast<std::size_t>(p.dims[0]);
        const std::size_t nstr = slen == 0 ? 0 : count / slen;
        for (std::size_t s = 0; s < nstr; ++s)
          p.strings.push_back(rtrim(std::string(reinterpret_cast<const char*>(b.data + c + s * slen), slen)));
      } else {
        p.numbers.reserve(count);
        for (std::size_t k = 0; k < count; ++k) {
          const std::size_t o = c + k * elem;
          if (p.type == 1) p.numbers.push_back(b.data[o]);
          else if (p.type == 2) p.numbers.push_back(b.i16(o, where));
          else p.numbers.push_back(b.f32(o, where));
        }
      }
      c += count * elem;
      if (c < end) {
        const int dlen = b.u8(c, where);
        if (c + 1 + static_cast<std::size_t>(dlen) <= end && c + 1 + static_cast<std::size_t>(dlen) <= b.size)
          p.description = rtrim(std::string(reinterpret_cast<const char*>(b.data + c + 1), static_cast<std::size_t>(dlen)));
      }
      params.push_back({id, std::move(p)});
    }
    if (next == 0) break;
    const long np = static_cast<long>(off_pos) + next;
    if (np <= static_cast<long>(pos))
      throw InputError(b.label, 0,
                       fmt::format("{} ('{}'): the offset to the next record ({}) points backwards", where, name, next));
    pos = static_cast<std::size_t>(np);
  }
  for (auto& [gid, p] : params) {
    const auto it = group_names.find(gid);
    p.group = it == group_names.end() ? fmt::format("GROUP{}", gid) : it->second;
    out.parameters[p.group + ":" + p.name] = std::move(p);
  }
}

// ---- typed access to parameters ------------------------------------------------------------

struct Params {
  const C3dFile& f;
  const C3dParameter* get(const std::string& key) const { return f.parameter(key); }
  std::string at(const C3dParameter& p) const { return fmt::format("{}:{} (byte offset {})", p.group, p.name, p.offset); }
  bool number(const std::string& key, double& v) const {
    const C3dParameter* p = get(key);
    if (!p || p->numbers.empty()) return false;
    v = p->numbers[0];
    return true;
  }
  // a count that writers store as a signed 16-bit word (>32767 wraps negative)
  bool count(const std::string& key, long& v) const {
    double d;
    if (!number(key, d)) return false;
    const C3dParameter* p = get(key);
    if (p->type == 2 && d < 0) d += 65536;
    if (!std::isfinite(d) || d < 0 || d != std::floor(d) || d > 1e9)
      throw InputError(f.file, 0, fmt::format("{} is {} (expected a count, 0 or more)", at(*p), d));
    v = static_cast<long>(d);
    return true;
  }
  // LABELS, LABELS2, LABELS3 ...
  std::vector<std::string> labels(const std::string& group, const std::string& base) const {
    std::vector<std::string> out;
    for (int k = 1; k < 100; ++k) {
      const C3dParameter* p = get(group + ":" + base + (k == 1 ? std::string() : std::to_string(k)));
      if (!p) {
        if (k > 1) break;
        continue;
      }
      out.insert(out.end(), p->strings.begin(), p->strings.end());
    }
    return out;
  }
};

std::vector<std::string> required_labels(C3dFile& f, const Params& P, const std::string& group, std::size_t n,
                                         const char* what) {
  std::vector<std::string> l = P.labels(group, "LABELS");
  if (l.size() < n)
    throw InputError(f.file, 0,
                     fmt::format("{}:LABELS (with LABELS2...) names {} {} but {}:USED is {}: every {} needs a label",
                                 group, l.size(), what, group, n, std::string(what).substr(0, std::strlen(what) - 1)));
  l.resize(n);
  std::set<std::string> seen;
  for (std::size_t k = 0; k < n; ++k) {
    if (l[k].empty()) {
      l[k] = fmt::format("{}{}", group == "POINT" ? "point" : "channel", k + 1);
      f.warnings.push_back(fmt::format("{}:LABELS: {} {} has an empty label; named '{}'", group,
                                       group == "POINT" ? "point" : "channel", k + 1, l[k]));
    }
    std::string name = l[k];
    for (int s = 2; !seen.insert(name).second; ++s) name = fmt::format("{}_{}", l[k], s);
    if (name != l[k]) f.warnings.push_back(fmt::format("{}:LABELS: '{}' is repeated; renamed '{}'", group, l[k], name));
    l[k] = name;
  }
  return l;
}

// ---- the data section ----------------------------------------------------------------------

struct Layout {
  long frames = 0;
  long points = 0;
  long channels = 0;
  long spf = 0;
  double scale = 1;
  std::vector<double> aoffset, ascale;
  double gen_scale = 1;
  bool unsigned_analog = false;
};

// Long trials fill hundreds of MB: ask for transparent huge pages so that writing them costs
// a page fault per 2 MB, not per 4 kB (a hint; ignored where unsupported).
void advise_huge_pages(void* p, std::size_t bytes) {
  const std::size_t page = 4096;
  const auto begin = (reinterpret_cast<std::uintptr_t>(p) + page - 1) & ~(page - 1);
  const auto end = (reinterpret_cast<std::uintptr_t>(p) + bytes) & ~(page - 1);
  if (end > begin + (2u << 20)) ::madvise(reinterpret_cast<void*>(begin), end - begin, MADV_HUGEPAGE);
}

template <Proc P, bool Float>
void decode(const unsigned char* base, const Layout& L, C3dFile& out) {
  const std::size_t word = Float ? 4 : 2;
  const std::size_t frame_bytes = static_cast<std::size_t>(4 * L.points + L.channels * L.spf) * word;
  const double scale = L.scale;
  const double ascale = std::abs(scale);
  std::vector<double> gain(static_cast<std::size_t>(L.channels));
  for (long c = 0; c < L.channels; ++c) gain[static_cast<std::size_t>(c)] = L.ascale[static_cast<std::size_t>(c)] * L.gen_scale;
  for (long f = 0; f < L.frames; ++f) {
    const unsigned char* p = base + static_cast<std::size_t>(f) * frame_bytes;
    float* xyz = out.points.row(f).data();
    float* res = out.residuals.row(f).data();
    for (long k = 0; k < L.points; ++k, p += 4 * word) {
      double x, y, z, r;
      bool valid;
      if constexpr (Float) {
        x = read_f32<P>(p);
        y = read_f32<P>(p + 4);
        z = read_f32<P>(p + 8);
        const float w = read_f32<P>(p + 12);
        valid = w >= 0;  // NaN: invalid too
        r = !valid ? -1.0 : w < 65536.0f ? static_cast<double>(static_cast<int>(w) & 0xff) * ascale : 0.0;
      } else {
        x = read_i16<P>(p) * scale;
        y = read_i16<P>(p + 2) * scale;
        z = read_i16<P>(p + 4) * scale;
        const int w = read_i16<P>(p + 6);
        valid = w >= 0;
        r = valid ? static_cast<double>(w & 0xff) * ascale : -1.0;
      }
      if (valid) {
        xyz[3 * k] = static_cast<float>(x);
        xyz[3 * k + 1] = static_cast<float>(y);
        xyz[3 * k + 2] = static_cast<float>(z);
      } else {
        xyz[3 * k] = xyz[3 * k + 1] = xyz[3 * k + 2] = std::numeric_limits<float>::quiet_NaN();
      }
      res[k] = static_cast<float>(r);
    }
    for (long s = 0; s < L.spf; ++s) {
      float* a = out.analog.row(f * L.spf + s).data();
      for (long c = 0; c < L.channels; ++c, p += word) {
        double raw;
        if constexpr (Float) raw = read_f32<P>(p);
        else raw = L.unsigned_analog ? static_cast<double>(static_cast<std::uint16_t>(read_i16<P>(p))) : read_i16<P>(p);
        a[c] = static_cast<float>((raw - L.aoffset[static_cast<std::size_t>(c)]) * gain[static_cast<std::size_t>(c)]);
      }
    }
  }
}

template <Proc P>
void decode_proc(const unsigned char* base, const Layout& L, C3dFile& out) {
  if (out.float_data) decode<P, true>(base, L, out);
  else decode<P, false>(base, L, out);
}

// ---- force plates --------------------------------------------------------------------------

void read_plates(C3dFile& f, const Params& P, long channels) {
  long used = 0;
  if (!P.count("FORCE_PLATFORM:USED", used) || used == 0) return;
  auto need = [&](const char* key, std::size_t n) -> const C3dParameter& {
    const C3dParameter* p = P.get(std::string("FORCE_PLATFORM:") + key);
    if (!p) throw InputError(f.file, 0, fmt::format("FORCE_PLATFORM:USED is {} but FORCE_PLATFORM:{} is missing", used, key));
    if (p->numbers.size() < n)
      throw InputError(f.file, 0,
                       fmt::format("{} holds {} values, {} needed for {} plates", P.at(*p), p->numbers.size(), n, used));
    return *p;
  };
  const auto u = static_cast<std::size_t>(used);
  const C3dParameter& type = need("TYPE", u);
  const C3dParameter& corners = need("CORNERS", 12 * u);
  const C3dParameter& origin = need("ORIGIN", 3 * u);
  const C3dParameter& channel = need("CHANNEL", 6 * u);
  const std::size_t per = channel.dims.empty() ? 6 : static_cast<std::size_t>(channel.dims[0]);
  if (per == 0 || channel.numbers.size() < per * u)
    throw InputError(f.file, 0, fmt::format("{} has {} values, not ({} x {})", P.at(channel), channel.numbers.size(), per, used));
  for (std::size_t i = 0; i < u; ++i) {
    C3dForcePlate pl;
    pl.type = to_int(type.numbers[i]);
    for (int c = 0; c < 4; ++c)
      for (int a = 0; a < 3; ++a) pl.corners[c](a) = corners.numbers[i * 12 + static_cast<std::size_t>(c * 3 + a)];
    for (int a = 0; a < 3; ++a) pl.origin(a) = origin.numbers[i * 3 + static_cast<std::size_t>(a)];
    const std::size_t nch = pl.type == 3 ? 8 : 6;
    if (pl.type >= 1 && pl.type <= 4 && per < nch)
      throw InputError(f.file, 0, fmt::format("{}: plate {} of type {} needs {} channels, the parameter has {} per plate",
                                              P.at(channel), i + 1, pl.type, nch, per));
    for (std::size_t k = 0; k < std::min(per, nch); ++k) {
      const double ch = channel.numbers[i * per + k];
      if (!(ch >= 1 && ch <= static_cast<double>(channels)))
        throw InputError(f.file, 0, fmt::format("{}: plate {} channel {} is {} (expected 1..{}, the analog channels)",
                                                P.at(channel), i + 1, k + 1, ch, channels));
      pl.channels.push_back(static_cast<int>(ch) - 1);
    }
    if (pl.type == 4) {
      const C3dParameter& cal = need("CAL_MATRIX", 36 * (i + 1));
      for (int r = 0; r < 6; ++r)
        for (int c = 0; c < 6; ++c) pl.cal(r, c) = cal.numbers[i * 36 + static_cast<std::size_t>(c * 6 + r)];
    }
    f.plates.push_back(pl);
  }
}

double length_per_metre(const std::string& units, const std::string& file, const std::string& what) {
  double k = 1;
  if (!trc_units_per_metre(units, k))
    throw InputError(file, 0, fmt::format("{} '{}' is not a length unit we know (m, cm, mm)", what, units));
  return k;
}

// metres per moment unit of a channel: Nmm / N.mm -> 1e-3, Nm / N.m -> 1; else N x POINT:UNITS
double moment_unit(const C3dFile& f, int channel, double point_metres) {
  std::string u;
  if (channel >= 0 && static_cast<std::size_t>(channel) < f.analog_units.size())
    for (char c : table_io::lower(f.analog_units[static_cast<std::size_t>(channel)]))
      if (c != ' ' && c != '.' && c != '*' && c != '-') u.push_back(c);
  if (u == "nmm") return 1e-3;
  if (u == "nm") return 1.0;
  return point_metres;
}

double length_unit(const C3dFile& f, int channel, double point_metres) {
  std::string u;
  if (channel >= 0 && static_cast<std::size_t>(channel) < f.analog_units.size())
    u = table_io::lower(table_io::trim(f.analog_units[static_cast<std::size_t>(channel)]));
  double k;
  if (!u.empty() && trc_units_per_metre(u, k)) return 1.0 / k;
  return point_metres;
}

}  // namespace

// ---- C3dFile -------------------------------------------------------------------------------

const C3dParameter* C3dFile::parameter(const std::string& group_name) const {
  const auto it = parameters.find(group_name);
  return it == parameters.end() ? nullptr : &it->second;
}

int C3dFile::analog_channel(std::string_view label) const {
  for (std::size_t k = 0; k < analog_labels.size(); ++k)
    if (analog_labels[k] == label) return static_cast<int>(k);
  return -1;
}

bool is_c3d_path(const std::string& path) {
  return table_io::lower(std::filesystem::path(path).extension().string()) == ".c3d";
}

C3dFile read_c3d(const std::string& path) {
  // memory-mapped: the pages come from the page cache, no copy of a long trial
  const int fd = ::open(path.c_str(), O_RDONLY);
  if (fd < 0) throw InputError(path, 0, "cannot open the file for reading (missing or unreadable)");
  struct stat st {};
  if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    ::close(fd);
    throw InputError(path, 0, "not a regular file");
  }
  const auto size = static_cast<std::size_t>(st.st_size);
  if (size == 0) {
    ::close(fd);
    return parse_c3d(std::string_view(), path);
  }
  void* map = ::mmap(nullptr, size, PROT_READ, MAP_PRIVATE, fd, 0);
  ::close(fd);
  if (map == MAP_FAILED) return parse_c3d(table_io::read_file(path), path);
  struct Unmap {
    void* p;
    std::size_t n;
    ~Unmap() { ::munmap(p, n); }
  } unmap{map, size};
  ::madvise(map, size, MADV_SEQUENTIAL);
  return parse_c3d(std::string_view(static_cast<const char*>(map), size), path);
}

C3dFile parse_c3d(std::string_view bytes, const std::string& label) {
  C3dFile f;
  f.file = label;
  Bytes b{reinterpret_cast<const unsigned char*>(bytes.data()), bytes.size(), label};
  if (bytes.size() < 512)
    throw InputError(label, 0, fmt::format("the file has {} bytes, less than the 512-byte C3D header", bytes.size()));
  if (b.data[1] != 0x50)
    throw InputError(label, 0, fmt::format("byte offset 1 holds 0x{:02x}, not the C3D key 0x50: not a C3D file", b.data[1]));
  const int param_block = b.data[0];
  if (param_block < 2)
    throw InputError(label, 0, fmt::format("byte offset 0: the parameter section starts at block {} (expected 2 or more)", param_block));
  const std::size_t pstart = static_cast<std::size_t>(param_block - 1) * 512;
  b.need(pstart, 4, fmt::format("the parameter section (block {})", param_block));
  const int proc = b.data[pstart + 3];
  if (proc < 84 || proc > 86)
    throw InputError(label, 0, fmt::format("byte offset {}: processor type {} (expected 84 Intel, 85 DEC or 86 SGI/MIPS)",
                                           pstart + 3, proc));
  f.processor = static_cast<Proc>(proc);
  b.proc = f.processor;
  const int nblocks = b.data[pstart + 2];
  const std::size_t pend = pstart + static_cast<std::size_t>(nblocks) * 512;
  if (nblocks == 0 || pend > bytes.size())
    throw InputError(label, 0,
                     fmt::format("byte offset {}: the parameter section of {} blocks from byte {} ends at byte {}, "
                                 "past the end of the file ({} bytes)",
                                 pstart + 2, nblocks, pstart, pend, bytes.size()));
  read_parameters(b, pstart, pend, f);
  const Params P{f};

  // the header's values, overridden by the parameters
  const long h_points = b.u16(2, "header");
  const long h_analog = b.u16(4, "header");
  const long h_first = b.u16(6, "header");
  const long h_last = b.u16(8, "header");
  const double h_scale = b.f32(12, "header");
  const long h_start = b.u16(16, "header");
  const double h_rate = b.f32(20, "header");

  long points = h_points;
  if (long v; P.count("POINT:USED", v)) {
    if (v != h_points) f.warnings.push_back(fmt::format("POINT:USED {} differs from the header's {}; using POINT:USED", v, h_points));
    points = v;
  }
  double scale = h_scale;
  if (double v; P.number("POINT:SCALE", v)) scale = v;
  if (!std::isfinite(scale) || scale == 0)
    throw InputError(label, 0, fmt::format("POINT:SCALE is {} (byte offset 12 of the header or the parameter): it must be "
                                           "non-zero (negative: float data, positive: integer data x scale)",
                                           scale));
  f.point_scale = scale;
  f.float_data = scale < 0;
  double rate = h_rate;
  if (double v; P.number("POINT:RATE", v)) rate = v;
  f.point_rate = rate;
  long start = h_start;
  if (long v; P.count("POINT:DATA_START", v) && v > 0) start = v;

  long first = h_first, last = h_last;
  const C3dParameter* s_field = P.get("TRIAL:ACTUAL_START_FIELD");
  const C3dParameter* e_field = P.get("TRIAL:ACTUAL_END_FIELD");
  auto field = [](const C3dParameter& p) {
    auto w = [&](std::size_t k) { return static_cast<long>(static_cast<std::uint16_t>(to_int(p.numbers[k]))); };
    return p.numbers.size() >= 2 ? w(0) + 65536 * w(1) : w(0);
  };
  if (s_field && e_field && !s_field->numbers.empty() && !e_field->numbers.empty()) {
    first = field(*s_field);
    last = field(*e_field);
  } else if (h_last < h_first) {
    long frames = 0;
    if (!P.count("POINT:FRAMES", frames))
      throw InputError(label, 0, fmt::format("header bytes 6-9: last frame {} before first frame {}, and no POINT:FRAMES", h_last, h_first));
    last = h_first + frames - 1;
  }
  f.first_frame = first;
  const long frames = last >= first ? last - first + 1 : 0;
  if (frames > 0 && (!std::isfinite(rate) || rate <= 0))
    throw InputError(label, 0, fmt::format("POINT:RATE is {} (expected a rate above 0 Hz)", rate));

  // analog layout
  long channels = 0;
  if (long v; P.count("ANALOG:USED", v)) channels = v;
  long spf = 0;
  if (channels > 0) {
    if (h_analog % channels != 0)
      throw InputError(label, 0, fmt::format("header word 3 (byte offset 4): {} analog samples per frame is not a multiple "
                                             "of ANALOG:USED ({})",
                                             h_analog, channels));
    spf = h_analog / channels;
    double arate = rate * static_cast<double>(spf);
    if (double v; P.number("ANALOG:RATE", v)) arate = v;
    if (spf > 0 && (!std::isfinite(arate) || arate <= 0))
      throw InputError(label, 0, fmt::format("ANALOG:RATE is {} (expected a rate above 0 Hz)", arate));
    if (spf > 0 && std::abs(arate - rate * static_cast<double>(spf)) > 1e-3 * arate)
      f.warnings.push_back(fmt::format("ANALOG:RATE {} Hz is not {} samples per frame x POINT:RATE {} Hz; the data "
                                       "layout follows the samples per frame",
                                       arate, spf, rate));
    f.analog_rate = arate;
  }
  f.samples_per_frame = static_cast<int>(spf);

  // labels, units, analog scaling
  f.point_labels = required_labels(f, P, "POINT", static_cast<std::size_t>(points), "points");
  if (const C3dParameter* u = P.get("POINT:UNITS"); u && !u->strings.empty() && !u->strings[0].empty())
    f.point_units = u->strings[0];
  Layout L;
  L.frames = frames;
  L.points = points;
  L.channels = spf > 0 ? channels : 0;
  L.spf = spf;
  L.scale = scale;
  if (L.channels > 0) {
    const auto n = static_cast<std::size_t>(channels);
    f.analog_labels = required_labels(f, P, "ANALOG", n, "channels");
    if (const C3dParameter* u = P.get("ANALOG:UNITS")) f.analog_units = u->strings;
    f.analog_units.resize(n);
    if (const C3dParameter* fm = P.get("ANALOG:FORMAT"); fm && !fm->strings.empty())
      L.unsigned_analog = upper(fm->strings[0]) == "UNSIGNED";
    auto per_channel = [&](const char* key, double fallback) {
      const C3dParameter* p = P.get(std::string("ANALOG:") + key);
      std::vector<double> v(n, fallback);
      if (!p) {
        f.warnings.push_back(fmt::format("no ANALOG:{}; {} used for every channel", key, fallback));
        return v;
      }
      if (p->numbers.size() < n)
        throw InputError(label, 0, fmt::format("{} holds {} values for {} analog channels", P.at(*p), p->numbers.size(), n));
      for (std::size_t c = 0; c < n; ++c) {
        double x = p->numbers[c];
        if (L.unsigned_analog && p->type == 2 && x < 0) x += 65536;
        if (!std::isfinite(x))
          throw InputError(label, 0, fmt::format("{}: channel {} ('{}') is {}", P.at(*p), c + 1, f.analog_labels[c], x));
        v[c] = x;
      }
      return v;
    };
    L.ascale = per_channel("SCALE", 1.0);
    L.aoffset = per_channel("OFFSET", 0.0);
    for (std::size_t c = 0; c < n; ++c)
      if (L.ascale[c] == 0)
        f.warnings.push_back(fmt::format("ANALOG:SCALE of channel {} ('{}') is 0: its values are all 0", c + 1, f.analog_labels[c]));
    if (double g; P.number("ANALOG:GEN_SCALE", g)) {
      if (!std::isfinite(g) || g == 0)
        throw InputError(label, 0, fmt::format("{} is {} (expected a non-zero factor)", P.at(*P.get("ANALOG:GEN_SCALE")), g));
      L.gen_scale = g;
    }
  }

  // the data block
  const std::size_t word = f.float_data ? 4 : 2;
  const std::size_t frame_bytes = static_cast<std::size_t>(4 * points + L.channels * spf) * word;
  if (start < 1)
    throw InputError(label, 0, fmt::format("header word 9 (byte offset 16): the data starts at block {} (expected 1 or more)", start));
  const std::size_t dstart = static_cast<std::size_t>(start - 1) * 512;
  if (frames > 0 && dstart < pend && frame_bytes > 0)
    throw InputError(label, 0, fmt::format("the data section (block {}, byte offset {}) starts inside the parameter section "
                                           "(bytes {} to {})",
                                           start, dstart, pstart, pend));
  if (frame_bytes == 0 && frames > 1'000'000)
    throw InputError(label, 0, fmt::format("{} frames with neither points nor analog channels", frames));
  const double need = static_cast<double>(frames) * static_cast<double>(frame_bytes);
  if (dstart > bytes.size() || need > static_cast<double>(bytes.size() - dstart))
    throw InputError(label, 0,
                     fmt::format("the data section from byte offset {} needs {} frames x {} bytes = {:.0f} bytes, but the "
                                 "file ends after {} bytes there: truncated file?",
                                 dstart, frames, frame_bytes, need, dstart > bytes.size() ? 0 : bytes.size() - dstart));

  f.point_time.resize(frames);
  for (long k = 0; k < frames; ++k) f.point_time(k) = static_cast<double>(first - 1 + k) / rate;
  f.points.resize(frames, 3 * points);
  f.residuals.resize(frames, points);
  f.analog.resize(frames * spf, L.channels);
  f.analog_time.resize(frames * spf);
  advise_huge_pages(f.points.data(), static_cast<std::size_t>(f.points.size()) * sizeof(float));
  advise_huge_pages(f.residuals.data(), static_cast<std::size_t>(f.residuals.size()) * sizeof(float));
  advise_huge_pages(f.analog.data(), static_cast<std::size_t>(f.analog.size()) * sizeof(float));
  for (long k = 0; k < frames * spf; ++k)
    f.analog_time(k) = static_cast<double>(first - 1) / rate + static_cast<double>(k) / f.analog_rate;
  const unsigned char* base = b.data + dstart;
  switch (f.processor) {
    case Proc::Intel: decode_proc<Proc::Intel>(base, L, f); break;
    case Proc::Dec: decode_proc<Proc::Dec>(base, L, f); break;
    case Proc::Sgi: decode_proc<Proc::Sgi>(base, L, f); break;
  }

  read_plates(f, P, L.channels);

  // events
  if (long used = 0; P.count("EVENT:USED", used) && used > 0) {
    const C3dParameter* times = P.get("EVENT:TIMES");
    if (!times || times->numbers.size() < 2 * static_cast<std::size_t>(used))
      throw InputError(label, 0, fmt::format("EVENT:USED is {} but EVENT:TIMES holds {} values (2 per event: minutes, seconds)",
                                             used, times ? times->numbers.size() : 0));
    const std::vector<std::string> labels = P.labels("EVENT", "LABELS");
    const C3dParameter* ctx = P.get("EVENT:CONTEXTS");
    for (long e = 0; e < used; ++e) {
      C3dEvent ev;
      const auto k = static_cast<std::size_t>(e);
      ev.time = 60.0 * times->numbers[2 * k] + times->numbers[2 * k + 1];
      ev.label = k < labels.size() ? labels[k] : fmt::format("event{}", e + 1);
      if (ctx && k < ctx->strings.size()) ev.context = ctx->strings[k];
      f.events.push_back(ev);
    }
    if (labels.size() < static_cast<std::size_t>(used))
      f.warnings.push_back(fmt::format("EVENT:LABELS names {} of {} events", labels.size(), used));
  }
  return f;
}

std::vector<std::pair<double, double>> event_ranges(const C3dFile& c3d, const std::string& label,
                                                    const std::string& context) {
  std::vector<double> t;
  for (const auto& e : c3d.events)
    if (e.label == label && (context.empty() || e.context == context)) t.push_back(e.time);
  std::sort(t.begin(), t.end());
  std::vector<std::pair<double, double>> out;
  for (std::size_t k = 1; k < t.size(); ++k) out.emplace_back(t[k - 1], t[k]);
  return out;
}

Eigen::Matrix3d rotation_from_text(const std::string& text, const std::string& what) {
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  const std::string t = table_io::lower(table_io::trim(text));
  if (t.empty() || t == "none") return R;
  std::size_t i = 0;
  auto bad = [&]() {
    return InputError(what, 0, "rotation '" + text + "': expected steps like 'x-90' or 'x-90,y180' (axis x, y or z, then degrees)");
  };
  while (i < t.size()) {
    while (i < t.size() && (t[i] == ',' || t[i] == ' ' || t[i] == ';')) ++i;
    if (i >= t.size()) break;
    const char axis = t[i++];
    if (axis != 'x' && axis != 'y' && axis != 'z') throw bad();
    if (i < t.size() && (t[i] == ':' || t[i] == '=')) ++i;
    std::size_t j = i;
    while (j < t.size() && t[j] != ',' && t[j] != ' ' && t[j] != ';') ++j;
    double deg;
    if (!table_io::parse_number(t.substr(i, j - i), deg) || !std::isfinite(deg)) throw bad();
    i = j;
    const Eigen::Vector3d ax = axis == 'x' ? Eigen::Vector3d::UnitX() : axis == 'y' ? Eigen::Vector3d::UnitY() : Eigen::Vector3d::UnitZ();
    Eigen::Matrix3d step = Eigen::AngleAxisd(deg * M_PI / 180.0, ax).toRotationMatrix();
    // exact quarter turns stay exact
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c)
        if (std::abs(step(r, c)) < 1e-15) step(r, c) = 0;
    R = step * R;
  }
  return R;
}

// ---- plates to loads -----------------------------------------------------------------------

std::vector<PlateLoads> plate_loads(const C3dFile& c3d, const C3dImportOptions& o, std::vector<std::string>* warnings) {
  std::vector<PlateLoads> out;
  const double L = 1.0 / length_per_metre(c3d.point_units, c3d.file, "POINT:UNITS");
  const Eigen::Index n = c3d.analog.rows();
  for (std::size_t i = 0; i < c3d.plates.size(); ++i) {
    const C3dForcePlate& pl = c3d.plates[i];
    PlateLoads pd;
    pd.plate = static_cast<int>(i) + 1;
    pd.force = Eigen::MatrixXd::Zero(n, 3);
    pd.point = Eigen::MatrixXd::Zero(n, 3);
    pd.torque = Eigen::MatrixXd::Zero(n, 3);
    pd.contact.assign(static_cast<std::size_t>(n), false);
    if (pl.type < 1 || pl.type > 4) {
      if (warnings)
        warnings->push_back(fmt::format("force plate {} is of type {}: only types 1-4 are read; its loads are 0", i + 1, pl.type));
      out.push_back(std::move(pd));
      continue;
    }
    // plate frame in the lab (m)
    std::array<Eigen::Vector3d, 4> c;
    for (int k = 0; k < 4; ++k) c[k] = pl.corners[k] * L;
    for (int k = 0; k < 4; ++k)
      if (!c[k].allFinite())
        throw InputError(c3d.file, 0, fmt::format("FORCE_PLATFORM:CORNERS of plate {}: corner {} is not finite", i + 1, k + 1));
    if (!pl.origin.allFinite())
      throw InputError(c3d.file, 0, fmt::format("FORCE_PLATFORM:ORIGIN of plate {} is not finite", i + 1));
    const Eigen::Vector3d centre = (c[0] + c[1] + c[2] + c[3]) / 4.0;
    Eigen::Vector3d x = c[0] - c[1];
    const Eigen::Vector3d yy = c[0] - c[3];
    Eigen::Vector3d z = x.cross(yy);
    if (x.norm() == 0 || z.norm() == 0)
      throw InputError(c3d.file, 0, fmt::format("FORCE_PLATFORM:CORNERS of plate {} do not span a plane", i + 1));
    x.normalize();
    z.normalize();
    const Eigen::Vector3d y = z.cross(x);
    Eigen::Matrix3d R_lp;
    R_lp << x, y, z;
    const Eigen::Matrix3d R = o.lab_to_model * R_lp;
    const Eigen::Vector3d centre_m = o.lab_to_model * centre;
    const Eigen::Vector3d origin = pl.origin * L;
    const double mu = moment_unit(c3d, pl.channels.size() > 3 ? pl.channels[3] : -1, L);
    for (Eigen::Index s = 0; s < n; ++s) {
      const float* a = c3d.analog.row(s).data();
      auto ch = [&](int k) { return static_cast<double>(a[pl.channels[static_cast<std::size_t>(k)]]); };
      Eigen::Vector3d F, cop = Eigen::Vector3d::Zero();
      double Tz;
      if (pl.type == 1) {
        F << ch(0), ch(1), ch(2);
        const double lu = length_unit(c3d, pl.channels[3], L);
        cop << ch(3) * lu, ch(4) * lu, 0;
        Tz = ch(5) * moment_unit(c3d, pl.channels[5], L);
      } else {
        Eigen::Vector3d M, org = origin;
        if (pl.type == 3) {
          const double a_ = origin(0), b_ = origin(1);
          const double fx12 = ch(0), fx34 = ch(1), fy14 = ch(2), fy23 = ch(3);
          const double fz1 = ch(4), fz2 = ch(5), fz3 = ch(6), fz4 = ch(7);
          F << fx12 + fx34, fy14 + fy23, fz1 + fz2 + fz3 + fz4;
          M << b_ * (fz1 + fz2 - fz3 - fz4), a_ * (fz2 + fz3 - fz1 - fz4), b_ * (fx34 - fx12) + a_ * (fy14 - fy23);
          org << 0, 0, origin(2);  // the sensors' plane lies az0 below the surface
        } else {
          Eigen::Matrix<double, 6, 1> w;
          for (int k = 0; k < 6; ++k) w(k) = ch(k);
          if (pl.type == 4) w = pl.cal * w;
          F = w.head<3>();
          M = w.tail<3>() * mu;
        }
        const Eigen::Vector3d Mc = M + F.cross(org);
        if (std::abs(F(2)) >= o.force_threshold_n && F(2) != 0) {
          cop << -Mc(1) / F(2), Mc(0) / F(2), 0;
        }
        Tz = Mc(2) - cop(0) * F(1) + cop(1) * F(0);
      }
      const bool on = std::isfinite(F(2)) && std::abs(F(2)) >= o.force_threshold_n && F(2) != 0 && cop.allFinite() &&
                      std::isfinite(Tz);
      if (!on) continue;  // force, point and torque stay 0
      pd.contact[static_cast<std::size_t>(s)] = true;
      pd.force.row(s) = (o.force_sign * (R * F)).transpose();
      pd.point.row(s) = (centre_m + R * cop).transpose();
      pd.torque.row(s) = (o.force_sign * Tz * R.col(2)).transpose();
    }
    out.push_back(std::move(pd));
  }
  return out;
}

MarkerTable c3d_markers(const C3dFile& c3d, const C3dImportOptions& o) {
  MarkerTable m;
  m.file = c3d.file;
  m.names = c3d.point_labels;
  const double per_metre = length_per_metre(c3d.point_units, c3d.file, "POINT:UNITS");
  m.units = c3d.point_units;
  m.time = c3d.point_time;
  const Eigen::Index nf = c3d.frames();
  const Eigen::Index nm = static_cast<Eigen::Index>(c3d.point_labels.size());
  m.frames.resize(static_cast<std::size_t>(nf));
  for (Eigen::Index f = 0; f < nf; ++f) m.frames[static_cast<std::size_t>(f)] = c3d.first_frame + f;
  m.xyz.resize(nf, 3 * nm);
  const Eigen::Matrix3d R = o.lab_to_model / per_metre;
  for (Eigen::Index f = 0; f < nf; ++f)
    for (Eigen::Index k = 0; k < nm; ++k) {
      const Eigen::Vector3d p(c3d.points(f, 3 * k), c3d.points(f, 3 * k + 1), c3d.points(f, 3 * k + 2));
      m.xyz.block<1, 3>(f, 3 * k) = (R * p).transpose();
    }
  m.data_rate = m.camera_rate = m.orig_data_rate = c3d.point_rate;
  m.orig_data_start_frame = c3d.first_frame;
  m.orig_num_frames = static_cast<long>(nf);
  m.declared_frames = static_cast<long>(nf);
  m.declared_markers = static_cast<long>(nm);
  m.warnings = c3d.warnings;
  return m;
}

namespace {
std::string plate_prefix(int plate) { return plate <= 1 ? std::string() : std::to_string(plate - 1) + "_"; }
}  // namespace

Table grf_table(const C3dFile& c3d, const std::vector<PlateLoads>& loads) {
  Table t;
  t.name = std::filesystem::path(c3d.file).stem().string() + "_grf.mot";
  t.time = c3d.analog_time;
  t.data.resize(c3d.analog_time.size(), static_cast<Eigen::Index>(9 * loads.size()));
  Eigen::Index col = 0;
  for (const auto& l : loads) {
    const std::string p = plate_prefix(l.plate);
    for (const char* a : {"vx", "vy", "vz"}) t.labels.push_back(p + "ground_force_" + a);
    for (const char* a : {"px", "py", "pz"}) t.labels.push_back(p + "ground_force_" + a);
    t.data.middleCols(col, 3) = l.force;
    t.data.middleCols(col + 3, 3) = l.point;
    col += 6;
  }
  for (const auto& l : loads) {
    const std::string p = plate_prefix(l.plate);
    for (const char* a : {"x", "y", "z"}) t.labels.push_back(p + "ground_torque_" + a);
    t.data.middleCols(col, 3) = l.torque;
    col += 3;
  }
  t.in_degrees = false;
  t.in_degrees_stated = true;
  return t;
}

std::vector<std::string> assign_plates(const C3dFile& c3d, const std::vector<PlateLoads>& loads,
                                       const MarkerTable& markers, const C3dImportOptions& o) {
  static const std::vector<std::string> kRight = {"RHEE", "RTOE", "RCAL", "RMT1", "RMT5", "RANK", "RHEEL",
                                                  "R.Heel", "R.Toe.Tip", "R.Toe", "R_Heel", "R_Toe", "RHeel", "RToe",
                                                  "R.Midfoot.Lat", "R.Midfoot.Sup"};
  static const std::vector<std::string> kLeft = {"LHEE", "LTOE", "LCAL", "LMT1", "LMT5", "LANK", "LHEEL",
                                                 "L.Heel", "L.Toe.Tip", "L.Toe", "L_Heel", "L_Toe", "LHeel", "LToe",
                                                 "L.Midfoot.Lat", "L.Midfoot.Sup"};
  auto present = [&](const std::vector<std::string>& given, const std::vector<std::string>& fallback) {
    std::vector<int> idx;
    for (const auto& n : given.empty() ? fallback : given) {
      const int k = markers.marker(n);
      if (k >= 0) idx.push_back(k);
      else if (!given.empty())
        throw InputError(c3d.file, 0, "foot marker '" + n + "' is not among the file's points");
    }
    return idx;
  };
  const std::vector<int> right = present(o.right_markers, kRight), left = present(o.left_markers, kLeft);
  std::vector<std::string> bodies(loads.size());
  for (std::size_t i = 0; i < loads.size(); ++i) {
    const PlateLoads& l = loads[i];
    if (const auto it = o.plate_bodies.find(l.plate); it != o.plate_bodies.end()) {
      bodies[i] = it->second;
      continue;
    }
    const bool any = std::any_of(l.contact.begin(), l.contact.end(), [](bool b) { return b; });
    if (!any) continue;
    if (right.empty() || left.empty())
      throw InputError(c3d.file, 0,
                       fmt::format("force plate {} is in contact but the file lacks {} foot markers to tell which foot: "
                                   "name the plate's body (--plate {}=BODY) or the foot markers",
                                   l.plate, right.empty() ? "right" : "left", l.plate));
    double sum[2] = {0, 0};
    long count[2] = {0, 0};
    const long stride = std::max(1, c3d.samples_per_frame);
    for (Eigen::Index s = 0; s < static_cast<Eigen::Index>(l.contact.size()); s += stride) {
      if (!l.contact[static_cast<std::size_t>(s)]) continue;
      const double t = c3d.analog_time(s);
      if (!std::isfinite(t) || markers.num_frames() == 0) continue;
      Eigen::Index f = static_cast<Eigen::Index>(std::lround((t - markers.time(0)) * c3d.point_rate));
      f = std::clamp<Eigen::Index>(f, 0, markers.num_frames() - 1);
      const Eigen::Vector3d cop = l.point.row(s).transpose();
      const std::vector<int>* side[2] = {&right, &left};
      for (int k = 0; k < 2; ++k) {
        double best = std::numeric_limits<double>::infinity();
        for (int m : *side[k])
          if (markers.present(f, m)) best = std::min(best, (markers.position(f, m) - cop).norm());
        if (std::isfinite(best)) {
          sum[k] += best;
          ++count[k];
        }
      }
    }
    if (count[0] == 0 || count[1] == 0)
      throw InputError(c3d.file, 0,
                       fmt::format("force plate {}: the {} foot markers are missing during its contact; name the plate's "
                                   "body (--plate {}=BODY)",
                                   l.plate, count[0] == 0 ? "right" : "left", l.plate));
    bodies[i] = sum[0] / static_cast<double>(count[0]) <= sum[1] / static_cast<double>(count[1]) ? o.right_body : o.left_body;
  }
  return bodies;
}

ExternalLoads c3d_external_loads(const std::vector<std::string>& bodies, const Table& grf, const std::string& datafile,
                                 const std::string& name) {
  ExternalLoads el;
  el.name = name;
  el.datafile = std::filesystem::path(datafile).filename().string();
  el.datafile_path = datafile;
  for (std::size_t i = 0; i < bodies.size(); ++i) {
    if (bodies[i].empty()) continue;
    const std::string p = plate_prefix(static_cast<int>(i) + 1);
    ExternalForce f;
    f.name = fmt::format("plate{}", i + 1);
    f.applied_to_body = bodies[i];
    f.force_identifier = p + "ground_force_v";
    f.point_identifier = p + "ground_force_p";
    f.torque_identifier = p + "ground_torque_";
    f.data_source_name = grf.name;
    el.forces.push_back(f);
  }
  return el;
}

std::string format_external_loads(const ExternalLoads& el) {
  std::string s = "<?xml version=\"1.0\" encoding=\"UTF-8\" ?>\n<OpenSimDocument Version=\"40000\">\n";
  s += fmt::format("\t<ExternalLoads name=\"{}\">\n\t\t<objects>\n", el.name);
  for (const auto& f : el.forces) {
    s += fmt::format("\t\t\t<ExternalForce name=\"{}\">\n", f.name);
    s += fmt::format("\t\t\t\t<appliesForce>{}</appliesForce>\n", f.enabled ? "true" : "false");
    s += fmt::format("\t\t\t\t<applied_to_body>{}</applied_to_body>\n", f.applied_to_body);
    s += fmt::format("\t\t\t\t<force_expressed_in_body>{}</force_expressed_in_body>\n", f.force_expressed_in_body);
    s += fmt::format("\t\t\t\t<point_expressed_in_body>{}</point_expressed_in_body>\n", f.point_expressed_in_body);
    s += fmt::format("\t\t\t\t<force_identifier>{}</force_identifier>\n", f.force_identifier);
    s += fmt::format("\t\t\t\t<point_identifier>{}</point_identifier>\n", f.point_identifier);
    s += fmt::format("\t\t\t\t<torque_identifier>{}</torque_identifier>\n", f.torque_identifier);
    s += fmt::format("\t\t\t\t<data_source_name>{}</data_source_name>\n", f.data_source_name.empty() ? "Unassigned" : f.data_source_name);
    s += "\t\t\t</ExternalForce>\n";
  }
  s += "\t\t</objects>\n\t\t<groups />\n";
  s += fmt::format("\t\t<datafile>{}</datafile>\n", el.datafile);
  s += "\t\t<external_loads_model_kinematics_file />\n";
  s += fmt::format("\t\t<lowpass_cutoff_frequency_for_load_kinematics>{}</lowpass_cutoff_frequency_for_load_kinematics>\n",
                   table_io::format_number(el.lowpass_cutoff_frequency_for_load_kinematics));
  s += "\t</ExternalLoads>\n</OpenSimDocument>\n";
  return s;
}

Table analog_table(const C3dFile& c3d, const std::vector<std::string>& labels) {
  std::vector<int> cols;
  if (!labels.empty()) {
    for (const auto& l : labels) {
      const int k = c3d.analog_channel(l);
      if (k < 0) throw InputError(c3d.file, 0, "no analog channel labelled '" + l + "' (ANALOG:LABELS)");
      cols.push_back(k);
    }
  } else {
    std::set<int> plate;
    for (const auto& p : c3d.plates) plate.insert(p.channels.begin(), p.channels.end());
    for (int k = 0; k < static_cast<int>(c3d.analog_labels.size()); ++k)
      if (!plate.count(k)) cols.push_back(k);
  }
  Table t;
  t.name = std::filesystem::path(c3d.file).stem().string() + "_emg.sto";
  t.time = c3d.analog_time;
  t.data.resize(t.time.size(), static_cast<Eigen::Index>(cols.size()));
  for (std::size_t j = 0; j < cols.size(); ++j) {
    t.labels.push_back(c3d.analog_labels[static_cast<std::size_t>(cols[j])]);
    t.data.col(static_cast<Eigen::Index>(j)) = c3d.analog.col(cols[j]).cast<double>();
  }
  t.in_degrees = false;
  t.in_degrees_stated = true;
  return t;
}

MarkerTable read_markers_file(const std::string& path, const C3dImportOptions& options) {
  if (!is_c3d_path(path)) return read_trc(path);
  return c3d_markers(read_c3d(path), options);
}

ExternalLoads read_loads_file(const std::string& path, const std::string& grf_path, const C3dImportOptions& options) {
  if (!is_c3d_path(path)) return read_external_loads(path);
  const C3dFile c3d = read_c3d(path);
  if (c3d.plates.empty()) throw InputError(path, 0, "the C3D file has no force plates (FORCE_PLATFORM:USED is 0)");
  std::vector<std::string> warnings;
  const std::vector<PlateLoads> loads = plate_loads(c3d, options, &warnings);
  const MarkerTable markers = c3d_markers(c3d, options);
  const std::vector<std::string> bodies = assign_plates(c3d, loads, markers, options);
  const Table grf = grf_table(c3d, loads);
  std::error_code ec;
  std::filesystem::create_directories(std::filesystem::path(grf_path).parent_path(), ec);
  write_sto(grf, grf_path);
  ExternalLoads el = c3d_external_loads(bodies, grf, grf_path, std::filesystem::path(path).stem().string());
  // the same loads as an ExternalLoads file beside the data (for tools that read a setup)
  el.file = std::filesystem::path(grf_path).replace_extension(".xml").string();
  table_io::write_file(el.file, format_external_loads(el));
  return el;
}

}  // namespace cohort
