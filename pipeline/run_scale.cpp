#include "pipeline/run_scale.hpp"

#include "pipeline/stages.hpp"

#include <fmt/format.h>

#include <chrono>
#include <map>
#include <cmath>
#include <filesystem>
#include <set>

#include "model/error.hpp"
#include "model/kinematics.hpp"
#include "model/osim_writer.hpp"
#include "model/scaling.hpp"
#include "model/workspace.hpp"
#include "pipeline/scale_setup.hpp"
#include "pipeline/sto.hpp"
#include "pipeline/table.hpp"
#include "pipeline/tool_common.hpp"
#include "pipeline/trc.hpp"
#include "solvers/marker_placement.hpp"

namespace cohort {

namespace fs = std::filesystem;

namespace {

std::string last_path_part(const std::string& path) {
  const auto k = path.find_last_of('/');
  return k == std::string::npos ? path : path.substr(k + 1);
}

// GenericModelMaker's marker set: markers of the same name are replaced (and move to the end),
// others appended, as Model::updateMarkerSet
void update_marker_set(Model& model, const std::string& path) {
  if (!fs::exists(path)) throw InputError(path, 0, "the marker set file does not exist");
  const xml::Document doc(path);
  pugi::xml_node set = doc.root();
  if (std::string(set.name()) == "OpenSimDocument") set = set.child("MarkerSet");
  if (!set || std::string(set.name()) != "MarkerSet") throw doc.error(doc.root(), "expected a <MarkerSet>");
  pugi::xml_node objs = set.child("objects");
  if (!objs) objs = set;
  for (pugi::xml_node m = objs.first_child(); m; m = m.next_sibling()) {
    if (m.type() != pugi::node_element) continue;
    if (std::string(m.name()) != "Marker")
      throw doc.error(m, std::string("unknown element <") + m.name() + "> in <MarkerSet> (expected Marker)");
    Marker mk;
    mk.name = m.attribute("name").value();
    std::string body = xml::child_text(m, "socket_parent_frame");
    if (body.empty()) body = xml::child_text(m, "body");
    body = last_path_part(body);
    mk.body = model.body_index(body);
    if (mk.body < 0) throw doc.error(m, "marker '" + mk.name + "' is on body '" + body + "', which the model does not have");
    mk.location = xml::vec3(doc, m, "location");
    mk.fixed = xml::boolean(doc, m, "fixed", false);
    std::erase_if(model.markers, [&](const Marker& x) { return x.name == mk.name; });
    model.markers.push_back(mk);
  }
  model.finalize();
}

// MarkerData::findFrameRange: from the last row at or before t0 to the first row at or after t1
std::pair<Eigen::Index, Eigen::Index> frame_range(const Eigen::VectorXd& time, double t0, double t1) {
  const Eigen::Index n = time.size();
  Eigen::Index start = 0, end = n - 1;
  for (Eigen::Index i = n - 1; i >= 0; --i)
    if (time[i] <= t0) {
      start = i;
      break;
    }
  for (Eigen::Index i = start; i < n; ++i)
    if (time[i] >= t1) {
      end = i;
      break;
    }
  return {start, end};
}

// per marker, the mean position over rows [i0, i1] that have it (NaN when none has)
Eigen::VectorXd average_rows(const MarkerTable& trc, const std::vector<Eigen::Index>& rows) {
  Eigen::VectorXd avg = Eigen::VectorXd::Constant(3 * trc.num_markers(), std::nan(""));
  for (int k = 0; k < trc.num_markers(); ++k) {
    Vec3 sum = Vec3::Zero();
    int n = 0;
    for (Eigen::Index r : rows)
      if (trc.present(r, k)) {
        sum += trc.position(r, k);
        ++n;
      }
    if (n > 0) avg.segment<3>(3 * k) = sum / n;
  }
  return avg;
}

void check_time_range(const SetupFile& setup, const pugi::xml_node& at, const MarkerTable& trc, double t0, double t1) {
  const double first = trc.time[0], last = trc.time[trc.num_frames() - 1];
  if (t0 > last || t1 < first)
    throw setup.error(at, fmt::format("time_range {} {} lies outside the marker data ({} to {} s in {})", t0, t1,
                                      first, last, trc.file));
}

std::string fmt_num(double v) { return table_io::format_number(v); }

void write_scale_set(const Model& model, const ScaleSet& set, const std::string& path) {
  pugi::xml_document doc;
  auto decl = doc.append_child(pugi::node_declaration);
  decl.append_attribute("version") = "1.0";
  decl.append_attribute("encoding") = "UTF-8";
  auto root = doc.append_child("OpenSimDocument");
  root.append_attribute("Version") = "40000";
  auto ss = root.append_child("ScaleSet");
  ss.append_attribute("name") = "ScaleSet";
  auto objs = ss.append_child("objects");
  auto add = [&](const std::string& segment, const Vec3& f, bool apply) {
    auto s = objs.append_child("Scale");
    s.append_child("scales").text().set((" " + fmt_num(f[0]) + " " + fmt_num(f[1]) + " " + fmt_num(f[2])).c_str());
    s.append_child("segment").text().set(segment.c_str());
    s.append_child("apply").text().set(apply ? "true" : "false");
  };
  for (const auto& s : set.scales) add(s.segment, s.factors, s.apply);
  // OpenSim lists every physical frame: the joints' offset frames, at 1 1 1
  for (int b = 1; b < model.nbodies(); ++b) {
    add(model.bodies[model.joints[b].parent].name + "_offset", Vec3::Ones(), true);
    add(model.bodies[b].name + "_offset", Vec3::Ones(), true);
  }
  ss.append_child("groups");
  if (!doc.save_file(path.c_str(), "\t")) throw InputError(path, 0, "cannot write the scale set file");
}

void write_marker_set(const Model& model, const std::string& path) {
  pugi::xml_document doc;
  auto decl = doc.append_child(pugi::node_declaration);
  decl.append_attribute("version") = "1.0";
  decl.append_attribute("encoding") = "UTF-8";
  auto root = doc.append_child("OpenSimDocument");
  root.append_attribute("Version") = "40000";
  auto ms = root.append_child("MarkerSet");
  ms.append_attribute("name") = "markerset";
  auto objs = ms.append_child("objects");
  for (const auto& m : model.markers) {
    auto e = objs.append_child("Marker");
    e.append_attribute("name") = m.name.c_str();
    e.append_child("socket_parent_frame").text().set(("/bodyset/" + model.bodies[m.body].name).c_str());
    e.append_child("location").text().set(
        (fmt_num(m.location[0]) + " " + fmt_num(m.location[1]) + " " + fmt_num(m.location[2])).c_str());
    e.append_child("fixed").text().set(m.fixed ? "true" : "false");
  }
  ms.append_child("groups");
  if (!doc.save_file(path.c_str(), "\t")) throw InputError(path, 0, "cannot write the marker file");
}

// the static pose as OpenSim 4.x's StatesReporter writes it: coordinate value and speed, then
// each muscle's activation and fibre length (their defaults)
Table static_pose_table(const Model& model, double time, const Eigen::VectorXd& q) {
  Table t;
  t.name = "static pose";
  t.in_degrees = false;
  t.in_degrees_stated = true;
  t.time = Eigen::VectorXd::Constant(1, time);
  std::vector<double> row;
  for (int i = 0; i < model.nq(); ++i) {
    const Coordinate& c = model.coordinates[i];
    const std::string base = "/jointset/" + model.joints[c.joint].name + "/" + c.name + "/";
    t.labels.push_back(base + "value");
    row.push_back(q[i]);
    t.labels.push_back(base + "speed");
    row.push_back(0.0);
  }
  auto prop = [](const Force& f, const char* key, double fallback) {
    const auto it = f.properties.find(key);
    double v = fallback;
    if (it != f.properties.end() && xml::parse_double(it->second, v)) return v;
    return fallback;
  };
  for (const auto& f : model.forces) {
    if (f.category != Force::Category::Muscle || !f.enabled) continue;
    t.labels.push_back("/forceset/" + f.name + "/activation");
    row.push_back(prop(f, "default_activation", 0.05));
    t.labels.push_back("/forceset/" + f.name + "/fiber_length");
    row.push_back(prop(f, "default_fiber_length", 0.1));
  }
  t.data = Eigen::Map<Eigen::MatrixXd>(row.data(), 1, static_cast<Eigen::Index>(row.size()));
  return t;
}

}  // namespace

ScaleToolOutcome scale_tool(const SetupFile& setup, const RunToolOptions& opt) {
  ScaleToolOutcome out;
  RunToolReport& rep = out.report;
  rep.tool = setup.tool();
  ToolContext ctx(setup, opt, rep);
  const ScaleToolSetup s = read_scale_tool_setup(setup);

  // 1. the generic model and its marker set
  Model model = ctx.load_model(s.model_file);
  if (!s.marker_set_file.empty()) update_marker_set(model, s.marker_set_file);
  const auto t_start = std::chrono::steady_clock::now();

  // the static trial, read once when the scaler and the placer name the same file
  std::map<std::string, MarkerTable> trials;
  auto trial = [&](const std::string& path) -> const MarkerTable& {
    auto it = trials.find(path);
    if (it == trials.end()) it = trials.emplace(path, read_trc(path)).first;
    return it->second;
  };

  // 2. scaling
  out.applied = ScaleSet::unity(model);
  if (s.scaler.apply) {
    const ModelScalerSetup& ms = s.scaler;
    bool has_measurements = false;
    for (const auto& step : ms.scaling_order) has_measurements = has_measurements || step == "measurements";
    static const MarkerTable no_trial;
    const MarkerTable* trc_ptr = &no_trial;
    std::pair<Eigen::Index, Eigen::Index> range{0, 0};
    if (has_measurements && !ms.measurements.empty()) {
      if (ms.marker_file.empty()) throw setup.error(ms.node, "the ModelScaler uses measurements but names no <marker_file>");
      trc_ptr = &trial(ms.marker_file);
      if (!ms.time_range) throw setup.error(ms.node, "the ModelScaler uses measurements but gives no <time_range>");
      check_time_range(setup, ms.node.child("time_range"), *trc_ptr, ms.time_range->first, ms.time_range->second);
      range = frame_range(trc_ptr->time, ms.time_range->first, ms.time_range->second);
    }
    const MarkerTable& trc = *trc_ptr;
    Workspace ws(model);
    forward_kinematics(model, ws, model.default_q());
    compute_markers(model, ws);
    for (const auto& step : ms.scaling_order) {
      if (step == "measurements") {
        for (const auto& m : ms.measurements) {
          if (!m.apply) continue;
          if (m.pairs.empty()) {
            ctx.warn(fmt::format("measurement '{}' has no marker pairs; not used", m.name));
            continue;
          }
          double factor = 0;
          for (const auto& [a, b] : m.pairs) {
            for (const std::string& name : {a, b}) {
              if (model.marker_index(name) < 0)
                throw setup.error(m.node, fmt::format("measurement '{}' names marker '{}', which the model {} does not "
                                                      "have", m.name, name, model.file));
              if (trc.marker(name) < 0)
                throw setup.error(m.node, fmt::format("measurement '{}' names marker '{}', which the static trial {} "
                                                      "does not have", m.name, name, trc.file));
            }
            const double model_length =
                (ws.p_G_markers[model.marker_index(a)] - ws.p_G_markers[model.marker_index(b)]).norm();
            const int ka = trc.marker(a), kb = trc.marker(b);
            double sum = 0;
            for (Eigen::Index r = range.first; r <= range.second; ++r) sum += (trc.position(r, kb) - trc.position(r, ka)).norm();
            const double experimental = sum / static_cast<double>(range.second - range.first + 1);
            if (!std::isfinite(experimental))
              throw setup.error(m.node, fmt::format("measurement '{}': markers '{}' and '{}' are missing in some rows of "
                                                    "the time range in {}", m.name, a, b, trc.file));
            factor += experimental / model_length;
          }
          factor /= static_cast<double>(m.pairs.size());
          ctx.log(fmt::format("measurement '{}': scale factor {}", m.name, factor));
          out.measured.emplace_back(m.name, factor);
          for (const auto& [body, axes] : m.bodies) {
            Scale* e = out.applied.entry(body);
            if (!e) {
              ctx.warn(fmt::format("measurement '{}' scales body '{}', which the model does not have; ignored", m.name,
                                   body));
              continue;
            }
            for (int k = 0; k < 3; ++k)
              if (axes[k]) e->factors[k] = factor;
          }
        }
      } else if (step == "manualScale") {
        for (const auto& sc : ms.manual) {
          if (!sc.apply) continue;
          Scale* e = out.applied.entry(sc.segment);
          if (!e)
            throw setup.error(ms.node, fmt::format("the ModelScaler's ScaleSet scales body '{}', which the model {} "
                                                   "does not have", sc.segment, model.file));
          e->factors = sc.factors;
        }
      } else {
        throw setup.error(ms.node.child("scaling_order"),
                          "unknown scaling_order step '" + step + "' (expected measurements or manualScale)");
      }
    }
    if (ms.preserve_mass_distribution && !(s.mass > 0))
      throw setup.error(setup.node(), "preserve_mass_distribution is true but the setup gives no subject <mass> (kg)");
    ScalingOptions so;
    so.preserve_mass_distribution = ms.preserve_mass_distribution;
    so.final_mass = s.mass;
    model = scale_model(model, out.applied, so);
    model.name = setup.name().empty() ? model.name : setup.name();
    out.scaled = model;
    out.scaled_applied = true;
    if (!ms.output_model_file.empty()) {
      const std::string p = ctx.output_path(ms.output_model_file, setup.folder());
      write_osim(model, p);
      rep.outputs.push_back(p);
    }
    if (!ms.output_scale_file.empty()) {
      const std::string p = ctx.output_path(ms.output_scale_file, setup.folder());
      write_scale_set(model, out.applied, p);
      rep.outputs.push_back(p);
    }
  } else {
    ctx.warn("the ModelScaler is not applied: the model is not scaled");
    out.scaled = model;
  }

  // 3. marker placement
  if (s.placer.apply) {
    const MarkerPlacerSetup& mp = s.placer;
    if (mp.marker_file.empty()) throw setup.error(mp.node, "the MarkerPlacer names no <marker_file>");
    if (!mp.time_range) throw setup.error(mp.node, "the MarkerPlacer gives no <time_range>");
    const MarkerTable& trc = trial(mp.marker_file);
    double t0 = mp.time_range->first, t1 = mp.time_range->second;
    check_time_range(setup, mp.node.child("time_range"), trc, t0, t1);
    t0 = std::max(t0, trc.time[0]);
    t1 = std::min(t1, trc.time[trc.num_frames() - 1]);
    // the pose from the rows inside [t0, t1]; the markers from MarkerData's frame range
    std::vector<Eigen::Index> pose_rows, marker_rows;
    for (Eigen::Index r = 0; r < trc.num_frames(); ++r)
      if (trc.time[r] >= t0 && trc.time[r] <= t1) pose_rows.push_back(r);
    if (pose_rows.empty()) pose_rows.push_back(nearest_row(trc.time, t0));
    const auto fr = frame_range(trc.time, t0, t1);
    for (Eigen::Index r = fr.first; r <= fr.second; ++r) marker_rows.push_back(r);
    const Eigen::VectorXd pose_avg = average_rows(trc, pose_rows), marker_avg = average_rows(trc, marker_rows);

    // markers the static trial lacks are deleted (Model::deleteUnusedMarkers)
    const std::size_t before = model.markers.size();
    std::erase_if(model.markers, [&](const Marker& m) { return trc.marker(m.name) < 0; });
    if (model.markers.size() != before)
      ctx.warn(fmt::format("{} model marker(s) are not in {} and were deleted", before - model.markers.size(), trc.file));
    model.finalize();

    if (mp.max_marker_movement > 0) {
      for (int k = 0; k < trc.num_markers(); ++k) {
        Vec3 lo = Vec3::Constant(1e300), hi = Vec3::Constant(-1e300);
        for (Eigen::Index r : marker_rows)
          if (trc.present(r, k)) {
            lo = lo.cwiseMin(trc.position(r, k));
            hi = hi.cwiseMax(trc.position(r, k));
          }
        const double moved = (hi - lo).maxCoeff();
        if (moved > mp.max_marker_movement)
          ctx.warn(fmt::format("movement of marker {} in {} is {} (threshold = {})", trc.names[k], trc.file, moved,
                               mp.max_marker_movement));
      }
    }

    // tasks
    std::vector<IKMarkerTask> tasks;
    bool any_marker_task = false;
    for (const auto& t : mp.tasks) {
      if (!t.marker || !t.apply) continue;
      any_marker_task = true;
      const int im = model.marker_index(t.name);
      if (im < 0) {
        ctx.warn(fmt::format("{}:{}: IK task marker '{}' is not in the model (or not in {}); left out", setup.path(),
                             t.line, t.name, trc.file));
        continue;
      }
      tasks.push_back({im, t.weight});
    }
    if (!any_marker_task)
      for (int k = 0; k < static_cast<int>(model.markers.size()); ++k) tasks.push_back({k, 1.0});
    if (tasks.empty()) throw InputError(trc.file, 0, "no marker of the static trial is a marker of the model");
    // Simbody's Markers goal is the weighted sum of squared errors divided by the total weight;
    // the coordinate goals are not divided (this balances the two as OpenSim does)
    double total_weight = 0;
    for (const auto& t : tasks) total_weight += t.weight;
    if (total_weight > 0)
      for (auto& t : tasks) t.weight /= total_weight;
    // one frame: a from_file reference is its value at the static pose's time
    std::vector<IKCoordinateTask> ctasks =
        ik_coordinate_tasks(model, mp.tasks, setup.path(), mp.coordinate_file, Eigen::VectorXd::Constant(1, t0));
    for (auto& ct : ctasks)
      if (ct.values.size() == 1) {
        ct.value = ct.values[0];
        ct.values.resize(0);
      }

    // targets in model marker order
    const Eigen::Index n3 = 3 * static_cast<Eigen::Index>(model.markers.size());
    Eigen::VectorXd pose_targets = Eigen::VectorXd::Constant(n3, std::nan(""));
    Eigen::VectorXd marker_targets = pose_targets;
    std::vector<bool> tracked(model.markers.size(), false);
    for (const auto& t : tasks) tracked[t.marker] = true;
    for (int k = 0; k < static_cast<int>(model.markers.size()); ++k) {
      const int c = trc.marker(model.markers[k].name);
      if (tracked[k]) pose_targets.segment<3>(3 * k) = pose_avg.segment<3>(3 * c);
      marker_targets.segment<3>(3 * k) = marker_avg.segment<3>(3 * c);
    }
    MarkerPlacementOptions po;
    po.ik.accuracy = 1e-8;
    po.ik.max_iterations = 500;
    po.move_markers = mp.move_model_markers;
    ctx.log(fmt::format("marker placement: static pose from {} row(s) ({} to {} s), {} markers, {} coordinate tasks",
                        pose_rows.size(), t0, t1, tasks.size(), ctasks.size()));
    MarkerPlacementResult res = place_markers(model, tasks, ctasks, pose_targets, marker_targets, po);
    if (res.status != MarkerPlacementResult::Status::Success) ctx.warn(res.message);
    for (int k : res.not_moved)
      ctx.warn(fmt::format("marker {} has no valid coordinates in {}; it is not moved", model.markers[k].name, trc.file));
    ctx.log(fmt::format("static pose: marker RMS error {:.2f} mm, largest {:.2f} mm", 1e3 * res.pose.rms_error,
                        1e3 * res.pose.max_error));
    model = std::move(res.model);
    out.static_pose = res.q;
    out.static_time = t0;
    out.pose = res.pose;
    out.placed = model;
    out.placed_applied = true;
    if (!mp.output_model_file.empty()) {
      const std::string p = ctx.output_path(mp.output_model_file, setup.folder());
      write_osim(model, p);
      rep.outputs.push_back(p);
    }
    if (!mp.output_motion_file.empty()) {
      const std::string p = ctx.output_path(mp.output_motion_file, setup.folder());
      write_sto(static_pose_table(model, t0, res.q), p);
      rep.outputs.push_back(p);
    }
    if (!mp.output_marker_file.empty()) {
      const std::string p = ctx.output_path(mp.output_marker_file, setup.folder());
      write_marker_set(model, p);
      rep.outputs.push_back(p);
    }
  } else {
    out.placed = model;
  }
  rep.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
  return out;
}

RunToolReport run_scale_tool(const SetupFile& setup, const RunToolOptions& options) {
  return scale_tool(setup, options).report;
}

}  // namespace cohort
