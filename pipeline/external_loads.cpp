#include "pipeline/external_loads.hpp"

#include <algorithm>
#include <cstring>
#include <filesystem>

#include "model/error.hpp"
#include "model/xml.hpp"
#include "pipeline/sto.hpp"

namespace cohort {

namespace {

// A file named in the XML, resolved against the XML's folder ("" for none / "Unassigned").
std::string resolve(const std::string& folder, std::string written) {
  if (written.empty() || written == "Unassigned") return "";
  std::replace(written.begin(), written.end(), '\\', '/');
  const std::filesystem::path p(written);
  if (p.is_absolute()) return p.lexically_normal().string();
  return (std::filesystem::path(folder.empty() ? "." : folder) / p).lexically_normal().string();
}

ExternalLoads from_document(const xml::Document& doc, const std::string& file, const std::string& folder) {
  pugi::xml_node root = doc.root();
  pugi::xml_node el;
  if (std::strcmp(root.name(), "ExternalLoads") == 0) el = root;
  else if (std::strcmp(root.name(), "OpenSimDocument") == 0) el = root.child("ExternalLoads");
  if (!el)
    throw doc.error(root, "expected <ExternalLoads> (bare or inside <OpenSimDocument>)");

  ExternalLoads loads;
  loads.file = file;
  loads.name = el.attribute("name").value();

  auto read_force = [&](const pugi::xml_node& node) {
    ExternalForce f;
    f.name = node.attribute("name").value();
    f.line = doc.line_of(node);
    if (node.child("appliesForce")) f.enabled = xml::boolean(doc, node, "appliesForce", true);
    else f.enabled = !xml::boolean(doc, node, "isDisabled", false);
    f.applied_to_body = xml::child_text(node, "applied_to_body");
    if (node.child("force_expressed_in_body")) {
      f.force_expressed_in_body = xml::child_text(node, "force_expressed_in_body");
      if (f.force_expressed_in_body.empty()) f.force_expressed_in_body = "ground";
    }
    if (node.child("point_expressed_in_body")) {
      f.point_expressed_in_body = xml::child_text(node, "point_expressed_in_body");
      if (f.point_expressed_in_body.empty()) f.point_expressed_in_body = "ground";
    }
    f.force_identifier = xml::child_text(node, "force_identifier");
    f.point_identifier = xml::child_text(node, "point_identifier");
    f.torque_identifier = xml::child_text(node, "torque_identifier");
    f.data_source_name = xml::child_text(node, "data_source_name");
    if (f.applied_to_body.empty()) throw doc.error(node, "no <applied_to_body>");
    if (!f.applies_force() && !f.applies_torque())
      throw doc.error(node, "neither <force_identifier> nor <torque_identifier> is given");
    if (!f.applies_force() && f.specifies_point())
      throw doc.error(node, "<point_identifier> is given without a <force_identifier>");
    loads.forces.push_back(std::move(f));
  };

  for (const pugi::xml_node& child : el.children()) {
    if (child.type() != pugi::node_element) continue;
    if (std::strcmp(child.name(), "ExternalForce") == 0) {
      read_force(child);
    } else if (std::strcmp(child.name(), "objects") == 0) {
      for (const pugi::xml_node& obj : child.children()) {
        if (obj.type() != pugi::node_element) continue;
        if (std::strcmp(obj.name(), "ExternalForce") != 0)
          throw doc.error(obj, "only <ExternalForce> is supported inside <ExternalLoads><objects>");
        read_force(obj);
      }
    }
  }

  loads.datafile = xml::child_text(el, "datafile");
  loads.datafile_path = resolve(folder, loads.datafile);
  loads.model_kinematics_file = xml::child_text(el, "external_loads_model_kinematics_file");
  loads.model_kinematics_path = resolve(folder, loads.model_kinematics_file);
  loads.lowpass_cutoff_frequency_for_load_kinematics =
      xml::number(doc, el, "lowpass_cutoff_frequency_for_load_kinematics", -1.0);
  return loads;
}

}  // namespace

ExternalLoads read_external_loads(const std::string& path) {
  const xml::Document doc(path);
  return from_document(doc, path, doc.folder());
}

ExternalLoads parse_external_loads(const std::string& text, const std::string& label, const std::string& folder) {
  const xml::Document doc = xml::Document::from_string(text, label);
  return from_document(doc, label, folder);
}

Table read_external_loads_data(const ExternalLoads& loads) {
  if (loads.datafile_path.empty())
    throw InputError(loads.file, 0, "the ExternalLoads names no <datafile>");
  return read_sto(loads.datafile_path);
}

bool match_identifier(const Table& data, const std::string& identifier, std::array<int, 3>& columns) {
  if (identifier.empty()) return false;
  // identifier + x, y, z (then X, Y, Z)
  for (const char* axes : {"xyz", "XYZ"}) {
    std::array<int, 3> c{};
    bool all = true;
    for (int k = 0; k < 3; ++k) {
      c[static_cast<std::size_t>(k)] = data.column(identifier + axes[k]);
      all = all && c[static_cast<std::size_t>(k)] >= 0;
    }
    if (all) {
      columns = c;
      return true;
    }
  }
  // OpenSim's rule: exactly three labels that start with the identifier
  std::vector<int> found;
  for (std::size_t j = 0; j < data.labels.size(); ++j)
    if (data.labels[j].compare(0, identifier.size(), identifier) == 0) found.push_back(static_cast<int>(j));
  if (found.size() != 3) return false;
  columns = {found[0], found[1], found[2]};
  return true;
}

std::vector<ExternalForceColumns> resolve_external_load_columns(const ExternalLoads& loads, const Table& data) {
  const std::string datafile = !data.file.empty() ? data.file : loads.datafile_path;
  std::vector<ExternalForceColumns> out;
  for (const ExternalForce& f : loads.forces) {
    ExternalForceColumns c;
    c.name = f.name;
    auto need = [&](const char* kind, const std::string& id, std::array<int, 3>& cols) {
      if (id.empty()) return;
      if (match_identifier(data, id, cols)) return;
      std::string starting;
      int n = 0;
      for (const auto& l : data.labels)
        if (l.compare(0, id.size(), id) == 0) {
          if (n < 6) starting += (n ? ", " : "") + l;
          ++n;
        }
      throw InputError(loads.file, f.line,
                       "ExternalForce '" + f.name + "': " + kind + "_identifier '" + id +
                           "' matches no x/y/z columns in data file '" + datafile + "' (looked for " + id +
                           "x, " + id + "y, " + id + "z; " + std::to_string(n) +
                           " labels start with it" + (n ? ": " + starting : std::string()) + ")");
    };
    need("force", f.force_identifier, c.force);
    need("point", f.point_identifier, c.point);
    need("torque", f.torque_identifier, c.torque);
    out.push_back(std::move(c));
  }
  return out;
}

}  // namespace cohort
