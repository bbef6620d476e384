#include "pipeline/scale_setup.hpp"

namespace cohort {

namespace {


std::optional<std::pair<double, double>> range_of(const SetupFile& s, const pugi::xml_node& n) {
  const pugi::xml_node r = n.child("time_range");
  if (!r) return std::nullopt;
  const auto v = xml::numbers(s.doc(), r);
  if (v.empty()) return std::nullopt;
  if (v.size() != 2) throw s.error(r, "time_range needs two numbers (start end)");
  if (v[0] > v[1]) throw s.error(r, "time_range starts after it ends");
  return std::make_pair(v[0], v[1]);
}

std::string text(const pugi::xml_node& n, const char* child) {
  const std::string t = xml::child_text(n, child);
  return is_unassigned(t) ? "" : t;
}

}  // namespace

ScaleToolSetup read_scale_tool_setup(const SetupFile& s) {
  const xml::Document& doc = s.doc();
  const pugi::xml_node tool = s.node();
  ScaleToolSetup o;
  o.name = s.name();
  o.mass = s.number("mass", -1);
  o.height = s.number("height", -1);
  if (const pugi::xml_node g = tool.child("GenericModelMaker")) {
    o.model_file = s.resolve(text(g, "model_file"));
    o.marker_set_file = s.resolve(text(g, "marker_set_file"));
  }
  if (const pugi::xml_node m = tool.child("ModelScaler")) {
    ModelScalerSetup& ms = o.scaler;
    ms.node = m;
    ms.apply = xml::boolean(doc, m, "apply", true);
    ms.scaling_order = xml::split_ws(xml::child_text(m, "scaling_order"));
    for (const auto& e : xml::set_objects(xml::find_child(m, "MeasurementSet"))) {
      if (std::string(e.name()) != "Measurement")
        throw doc.error(e, std::string("unknown element <") + e.name() + "> in <MeasurementSet>");
      MeasurementSpec spec;
      spec.name = e.attribute("name").value();
      spec.node = e;
      spec.apply = xml::boolean(doc, e, "apply", true);
      for (const auto& p : xml::set_objects(xml::find_child(e, "MarkerPairSet"))) {
        const auto names = xml::split_ws(xml::child_text(p, "markers"));
        if (names.size() != 2)
          throw doc.error(p, "a MarkerPair needs two marker names, found " + std::to_string(names.size()));
        spec.pairs.emplace_back(names[0], names[1]);
      }
      for (const auto& b : xml::set_objects(xml::find_child(e, "BodyScaleSet"))) {
        std::array<bool, 3> axes{false, false, false};
        for (const auto& a : xml::split_ws(xml::child_text(b, "axes"))) {
          if (a == "X" || a == "x") axes[0] = true;
          else if (a == "Y" || a == "y") axes[1] = true;
          else if (a == "Z" || a == "z") axes[2] = true;
          else throw doc.error(b, "axes must be X, Y or Z, found '" + a + "'");
        }
        spec.bodies.emplace_back(b.attribute("name").value(), axes);
      }
      ms.measurements.push_back(std::move(spec));
    }
    for (const auto& e : xml::set_objects(xml::find_child(m, "ScaleSet"))) {
      Scale sc;
      sc.segment = xml::child_text(e, "segment");
      const auto v = xml::numbers(doc, e.child("scales"));
      if (v.size() != 3) throw doc.error(e, "a Scale needs three <scales>");
      sc.factors = Vec3(v[0], v[1], v[2]);
      sc.apply = xml::boolean(doc, e, "apply", true);
      if (sc.apply && !(sc.factors.array() > 0).all())
        throw doc.error(e, "the scale factors of '" + sc.segment + "' must be positive");
      ms.manual.push_back(sc);
    }
    ms.marker_file = s.resolve(text(m, "marker_file"));
    ms.time_range = range_of(s, m);
    ms.preserve_mass_distribution = xml::boolean(doc, m, "preserve_mass_distribution", false);
    ms.output_model_file = text(m, "output_model_file");
    ms.output_scale_file = text(m, "output_scale_file");
  }
  if (const pugi::xml_node m = tool.child("MarkerPlacer")) {
    MarkerPlacerSetup& mp = o.placer;
    mp.node = m;
    mp.apply = xml::boolean(doc, m, "apply", true);
    mp.tasks = read_ik_tasks(s, m.child("IKTaskSet"));
    mp.marker_file = s.resolve(text(m, "marker_file"));
    mp.coordinate_file = s.resolve(text(m, "coordinate_file"));
    mp.time_range = range_of(s, m);
    mp.output_motion_file = text(m, "output_motion_file");
    mp.output_model_file = text(m, "output_model_file");
    mp.output_marker_file = text(m, "output_marker_file");
    mp.max_marker_movement = xml::number(doc, m, "max_marker_movement", -1);
    mp.move_model_markers = xml::boolean(doc, m, "move_model_markers", true);
  }
  return o;
}

}  // namespace cohort
