#pragma once
// A parsed XML file that remembers its text, so every element can be reported with its line.
// Shared by the .osim reader, ExternalLoads and the OpenSim setup files.
#include <pugixml.hpp>

#include <Eigen/Core>
#include <string>
#include <vector>

#include "model/error.hpp"

namespace cohort::xml {

class Document {
 public:
  /// Reads and parses `path`; throws InputError naming the file and the line of a syntax error.
  explicit Document(const std::string& path);
  /// Parses XML text that did not come from a file (`label` names it in errors).
  static Document from_string(const std::string& text, const std::string& label);

  const pugi::xml_document& doc() const { return doc_; }
  pugi::xml_node root() const { return doc_.document_element(); }
  const std::string& path() const { return path_; }
  /// Folder of the file ("" for text), for resolving relative paths as OpenSim does.
  std::string folder() const;

  /// 1-based line of a node in the file (0 if unknown).
  int line_of(const pugi::xml_node& node) const;
  /// An InputError located at `node`.
  InputError error(const pugi::xml_node& node, const std::string& message) const;

 private:
  Document() = default;
  void parse(const std::string& label);
  std::string path_;
  std::string text_;
  std::vector<std::ptrdiff_t> line_starts_;
  pugi::xml_document doc_;
};

/// Text of a child element, trimmed ("" when absent).
std::string child_text(const pugi::xml_node& node, const char* name);
/// Trimmed text of a node.
std::string text(const pugi::xml_node& node);
/// Whitespace-separated numbers. Accepts OpenSim's spellings: Inf, inf, infinity, -Infinity, NaN,
/// 1e-005. Throws (through `doc`) naming `node` when a token is not a number.
std::vector<double> numbers(const Document& doc, const pugi::xml_node& node);
/// One number from a child element; `fallback` when the child is absent or empty.
double number(const Document& doc, const pugi::xml_node& node, const char* child, double fallback);
/// A required number: error naming the element when absent.
double required_number(const Document& doc, const pugi::xml_node& node, const char* child);
/// Exactly three numbers from a child element (`fallback` when absent).
Eigen::Vector3d vec3(const Document& doc, const pugi::xml_node& node, const char* child,
                     const Eigen::Vector3d& fallback = Eigen::Vector3d::Zero());
/// true/false (also 1/0, yes/no) from a child element.
bool boolean(const Document& doc, const pugi::xml_node& node, const char* child, bool fallback);
/// Parses one OpenSim number token; returns false when it is not a number.
bool parse_double(const std::string& token, double& out);
/// Whitespace-separated tokens of a string.
std::vector<std::string> split_ws(const std::string& s);
/// The element children of an OpenSim set: those of its <objects> (or of the set itself in old
/// files), <groups> left out.
std::vector<pugi::xml_node> set_objects(const pugi::xml_node& set);
/// Finds the first direct child element with this tag, or inside an <objects> child.
pugi::xml_node find_child(const pugi::xml_node& node, const char* name);

}  // namespace cohort::xml
