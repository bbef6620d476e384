#include "model/xml.hpp"

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <limits>
#include <sstream>

namespace cohort::xml {

// the text's line starts (for line_of) in one pass
static void line_starts_of(const char* text, std::size_t size, std::vector<std::ptrdiff_t>& starts) {
  starts.clear();
  starts.push_back(0);
  for (const char* p = text; (p = static_cast<const char*>(std::memchr(p, '\n', size - (p - text)))); ++p)
    starts.push_back(p - text + 1);
}

// a syntax error as an InputError at its line
static void checked(const pugi::xml_parse_result& r, const pugi::xml_document& doc,
                    const std::vector<std::ptrdiff_t>& starts, const std::string& label) {
  if (!r) {
    auto it = std::upper_bound(starts.begin(), starts.end(), r.offset);
    const int line = static_cast<int>(it - starts.begin());
    throw InputError(label, line, std::string("malformed XML: ") + r.description());
  }
  if (!doc.document_element()) throw InputError(label, 0, "the file holds no XML element");
}

constexpr unsigned kParseOptions = pugi::parse_default | pugi::parse_ws_pcdata_single;

Document::Document(const std::string& path) : path_(path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path, 0, "cannot open the file for reading");
  // a regular file: read at once into a buffer that pugixml then parses in place and owns (no
  // copies of the text; models are a few hundred kB and read at every start)
  in.seekg(0, std::ios::end);
  const std::streamoff size = in ? static_cast<std::streamoff>(in.tellg()) : -1;
  if (size > 0 && in.seekg(0)) {
    char* buf = static_cast<char*>(pugi::get_memory_allocation_function()(static_cast<std::size_t>(size)));
    if (!buf) throw InputError(path, 0, "out of memory reading the file");
    if (!in.read(buf, size)) {
      pugi::get_memory_deallocation_function()(buf);
      throw InputError(path, 0, "cannot read the file");
    }
    line_starts_of(buf, static_cast<std::size_t>(size), line_starts_);
    checked(doc_.load_buffer_inplace_own(buf, static_cast<std::size_t>(size), kParseOptions), doc_, line_starts_, path);
    return;
  }
  // anything else (an empty file, a pipe): through a string
  in.clear();
  std::ostringstream ss;
  ss << in.rdbuf();
  text_ = ss.str();
  parse(path);
}

Document Document::from_string(const std::string& text, const std::string& label) {
  Document d;
  d.path_ = label;
  d.text_ = text;
  d.parse(label);
  return d;
}

void Document::parse(const std::string& label) {
  line_starts_of(text_.data(), text_.size(), line_starts_);
  checked(doc_.load_buffer(text_.data(), text_.size(), kParseOptions), doc_, line_starts_, label);
}

std::string Document::folder() const {
  const auto slash = path_.find_last_of('/');
  if (slash == std::string::npos) return ".";
  return path_.substr(0, slash == 0 ? 1 : slash);
}

int Document::line_of(const pugi::xml_node& node) const {
  const std::ptrdiff_t off = node.offset_debug();
  if (off < 0) return 0;
  auto it = std::upper_bound(line_starts_.begin(), line_starts_.end(), off);
  return static_cast<int>(it - line_starts_.begin());
}

InputError Document::error(const pugi::xml_node& node, const std::string& message) const {
  std::string where;
  if (node) {
    where = std::string("<") + node.name();
    if (const auto n = node.attribute("name")) where += std::string(" name=\"") + n.value() + "\"";
    where += ">: ";
  }
  return InputError(path_, node ? line_of(node) : 0, where + message);
}

static std::string trim(const std::string& s) {
  std::size_t b = 0, e = s.size();
  while (b < e && std::isspace(static_cast<unsigned char>(s[b]))) ++b;
  while (e > b && std::isspace(static_cast<unsigned char>(s[e - 1]))) --e;
  return s.substr(b, e - b);
}

std::string text(const pugi::xml_node& node) { return trim(node.text().get()); }

std::string child_text(const pugi::xml_node& node, const char* name) {
  return trim(node.child(name).text().get());
}

// the characters std::istream >> skips in the classic locale
static bool is_ws(char c) { return c == ' ' || c == '\t' || c == '\n' || c == '\v' || c == '\f' || c == '\r'; }

std::vector<std::string> split_ws(const std::string& s) {
  std::vector<std::string> out;
  const char* p = s.data();
  const char* const end = p + s.size();
  while (true) {
    while (p < end && is_ws(*p)) ++p;
    if (p == end) break;
    const char* b = p;
    while (p < end && !is_ws(*p)) ++p;
    out.emplace_back(b, p);
  }
  return out;
}

bool parse_double(const std::string& token, double& out) {
  const std::string& t = token;
  // OpenSim's special spellings all hold an 'i', an 'n' or a '#': only those need the
  // case-insensitive comparisons, every other token goes to strtod directly
  if (t.find_first_of("iInN#") != std::string::npos) {
    std::string lower;
    lower.reserve(t.size());
    for (char c : t) lower.push_back(static_cast<char>(std::tolower(static_cast<unsigned char>(c))));
    bool neg = false;
    std::string body = lower;
    if (!body.empty() && (body[0] == '-' || body[0] == '+')) {
      neg = body[0] == '-';
      body = body.substr(1);
    }
    if (body == "inf" || body == "infinity") {
      out = neg ? -std::numeric_limits<double>::infinity() : std::numeric_limits<double>::infinity();
      return true;
    }
    if (body == "nan" || body == "1.#qnan" || body == "-1.#ind" || body == "1.#ind") {
      out = std::numeric_limits<double>::quiet_NaN();
      return true;
    }
  }
  if (t.empty()) return false;
  char* end = nullptr;
  errno = 0;
  const double v = std::strtod(t.c_str(), &end);
  if (end == t.c_str() || *end != '\0') return false;
  out = v;
  return true;
}

std::vector<double> numbers(const Document& doc, const pugi::xml_node& node) {
  std::vector<double> out;
  // tokens straight from the node's text: plain decimal numbers through from_chars (correctly
  // rounded, as strtod), anything else (a sign '+', OpenSim's Inf/NaN spellings, ...) through
  // parse_double
  const char* p = node.text().get();
  while (true) {
    while (*p && is_ws(*p)) ++p;
    if (!*p) break;
    const char* b = p;
    while (*p && !is_ws(*p)) ++p;
    double v;
    const auto r = std::from_chars(b, p, v);
    if (r.ec != std::errc() || r.ptr != p) {
      const std::string tok(b, p);
      if (!parse_double(tok, v)) throw doc.error(node, "expected numbers, found '" + tok + "'");
    }
    out.push_back(v);
  }
  return out;
}

double number(const Document& doc, const pugi::xml_node& node, const char* child, double fallback) {
  const pugi::xml_node c = node.child(child);
  if (!c) return fallback;
  const auto v = numbers(doc, c);
  if (v.empty()) return fallback;
  if (v.size() != 1) throw doc.error(c, "expected one number, found " + std::to_string(v.size()));
  return v[0];
}

double required_number(const Document& doc, const pugi::xml_node& node, const char* child) {
  const pugi::xml_node c = node.child(child);
  if (!c) throw doc.error(node, std::string("missing <") + child + ">");
  const auto v = numbers(doc, c);
  if (v.size() != 1) throw doc.error(c, "expected one number, found " + std::to_string(v.size()));
  return v[0];
}

Eigen::Vector3d vec3(const Document& doc, const pugi::xml_node& node, const char* child,
                     const Eigen::Vector3d& fallback) {
  const pugi::xml_node c = node.child(child);
  if (!c) return fallback;
  const auto v = numbers(doc, c);
  if (v.empty()) return fallback;
  if (v.size() != 3) throw doc.error(c, "expected 3 numbers, found " + std::to_string(v.size()));
  return {v[0], v[1], v[2]};
}

bool boolean(const Document& doc, const pugi::xml_node& node, const char* child, bool fallback) {
  const pugi::xml_node c = node.child(child);
  if (!c) return fallback;
  std::string t = text(c);
  for (auto& ch : t) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
  if (t.empty()) return fallback;
  if (t == "true" || t == "1" || t == "yes") return true;
  if (t == "false" || t == "0" || t == "no") return false;
  throw doc.error(c, "expected true or false, found '" + t + "'");
}

std::vector<pugi::xml_node> set_objects(const pugi::xml_node& set) {
  std::vector<pugi::xml_node> out;
  if (!set) return out;
  pugi::xml_node holder = set.child("objects");
  if (!holder) holder = set;
  for (pugi::xml_node c = holder.first_child(); c; c = c.next_sibling())
    if (c.type() == pugi::node_element && std::string(c.name()) != "groups") out.push_back(c);
  return out;
}

pugi::xml_node find_child(const pugi::xml_node& node, const char* name) {
  if (auto c = node.child(name)) return c;
  if (auto objs = node.child("objects")) return objs.child(name);
  return {};
}

}  // namespace cohort::xml
