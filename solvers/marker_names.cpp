// Marker names matched by their normal form. See marker_names.hpp.
#include "solvers/marker_names.hpp"

#include <cctype>
#include <map>
#include <set>

namespace cohort {

std::string marker_name_key(const std::string& name) {
  std::string s = name.substr(name.rfind(':') == std::string::npos ? 0 : name.rfind(':') + 1);
  std::string k;
  for (char c : s)
    if (c != '.' && c != '_' && c != '-' && c != ' ') k += static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  if (k.rfind("right", 0) == 0 && k.size() > 5) k = "r" + k.substr(5);
  else if (k.rfind("left", 0) == 0 && k.size() > 4) k = "l" + k.substr(4);
  return k;
}

std::vector<std::pair<std::string, std::string>> match_marker_names(const Model& model,
                                                                    const std::vector<std::string>& data) {
  std::set<std::string> in_data(data.begin(), data.end());
  std::map<std::string, std::vector<std::string>> model_by_key, data_by_key;
  for (const Marker& m : model.markers)
    if (!in_data.count(m.name)) model_by_key[marker_name_key(m.name)].push_back(m.name);
  for (const std::string& d : data)
    if (model.marker_index(d) < 0) data_by_key[marker_name_key(d)].push_back(d);
  std::vector<std::pair<std::string, std::string>> out;
  for (const auto& [key, names] : data_by_key) {
    const auto it = model_by_key.find(key);
    if (names.size() == 1 && it != model_by_key.end() && it->second.size() == 1) out.emplace_back(names[0], it->second[0]);
  }
  return out;
}

}  // namespace cohort
