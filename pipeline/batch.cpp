#include "pipeline/batch.hpp"

#include <fcntl.h>
#include <fmt/format.h>
#include <omp.h>
#include <sys/file.h>
#include <unistd.h>

#include <chrono>
#include <cerrno>
#include <cstring>
#include <cmath>
#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <ostream>
#include <fstream>
#include <sstream>
#include <pugixml.hpp>
#include <algorithm>

#include "model/error.hpp"
#include "model/geometry_path.hpp"
#include "model/kinematics.hpp"
#include "model/muscle.hpp"
#include "model/osim_reader.hpp"
#include "solvers/inverse_dynamics.hpp"
#include "pipeline/auto_scale.hpp"
#include "pipeline/c3d.hpp"
#include "pipeline/emg_io.hpp"
#include "solvers/emg.hpp"
#include "solvers/marker_cleaning.hpp"
#include "solvers/marker_names.hpp"
#include "solvers/residual_analysis.hpp"
#include "pipeline/external_loads.hpp"
#include "pipeline/automatic_settings.hpp"
#include "pipeline/run_scale.hpp"
#include "pipeline/run_cmc.hpp"
#include "pipeline/run_so.hpp"
#include "pipeline/sha256.hpp"
#include "pipeline/stages.hpp"
#include "pipeline/sto.hpp"
#include "pipeline/store.hpp"
#include "pipeline/trc.hpp"

namespace cohort {

namespace fs = std::filesystem;

int shard_of(const std::string& subject, int n) {
  // FNV-1a: stable across machines and versions
  std::uint64_t h = 1469598103934665603ull;
  for (unsigned char c : subject) {
    h ^= c;
    h *= 1099511628211ull;
  }
  return static_cast<int>(h % static_cast<std::uint64_t>(n));
}

std::string database_path(const Manifest& m, const BatchOptions& o) {
  std::string db = o.db.empty() ? (fs::path(m.output) / "results.db").string() : o.db;
  if (o.shard) db += fmt::format(".shard-{}-of-{}", o.shard->first, o.shard->second);
  return db;
}

namespace {

using Clock = std::chrono::steady_clock;
double since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// the identity of a trial's inputs: every file it reads, the subject's model, its time range
// digests of files, each file hashed once per run (trials share models and load files)
class FileHashes {
 public:
  std::string get(const std::string& path) {
    {
      std::lock_guard<std::mutex> lock(m_);
      if (auto it = cache_.find(path); it != cache_.end()) return it->second;
    }
    const std::string h = fs::exists(path) ? sha256_file(path) : std::string("missing");
    std::lock_guard<std::mutex> lock(m_);
    cache_[path] = h;
    return h;
  }

 private:
  std::mutex m_;
  std::map<std::string, std::string> cache_;
};

std::string inputs_sha256(const Manifest& m, const TrialSpec& t, const std::string& model_path, FileHashes& hashes) {
  std::string s;
  auto add = [&](const std::string& label, const std::string& path) {
    if (path.empty()) return;
    s += label + "=" + hashes.get(path) + "\n";
  };
  add("model", model_path);
  add("markers", t.markers);
  add("external_loads", t.external_loads);
  if (!t.external_loads.empty() && !is_c3d_path(t.external_loads) && fs::exists(t.external_loads)) {
    try {
      add("external_loads_data", read_external_loads(t.external_loads).datafile_path);
    } catch (const InputError&) {
      s += "external_loads_data=unreadable\n";
    }
  }
  add("emg", t.emg);
  if (const SubjectSpec* sub = m.subject(t.subject); sub && !sub->emg_mvc.empty()) add("emg_mvc", sub->emg_mvc);
  if (const SubjectSpec* sub = m.subject(t.subject); sub && m.has_stage("scale") && sub->model.empty()) {
    add("static", sub->static_trial);
    const std::string setup = sub->scale_setup.empty() ? m.parameters.path("scale", "setup") : sub->scale_setup;
    if (!setup.empty()) add("scale_setup", setup);
    else if (m.parameters.boolean("scale", "automatic")) s += "scale_setup=automatic\n";
    s += fmt::format("mass={} height={}\n", sub->mass_kg, sub->height_m);
  }
  if (t.time) s += fmt::format("time={} {}\n", t.time->first, t.time->second);
  if (!t.time_event.empty()) s += "time_event=" + t.time_event + "\n";
  s += "stages=";
  for (const auto& st : m.stages) s += st + ",";
  return sha256(s);
}

struct SubjectModel {
  std::shared_ptr<const Model> model;
  std::string path;        ///< the model file read (the generic one when the subject is scaled)
  std::string scale_setup; ///< the ScaleTool setup when the subject is scaled here
  bool automatic_scale = false;  ///< scale_setup is made from the model and the static trial
  std::string error;
  StageRecord scale;       ///< the scale stage, shared by the subject's trials
  std::vector<QualityRecord> quality;
  /// SO's coordinate reserves on coordinates some muscle spans, with the ID column of their
  /// coordinate (the reserve share's terms; the same for every trial of the subject)
  std::vector<std::pair<std::string, std::string>> reserves;
  /// The envelopes of the subject's EMG files (by trial id) and the per-channel normaliser:
  /// the subject's peak over all its trials in the manifest (issue 8), so that a rerun of one
  /// trial normalises as the whole run did
  std::map<std::string, std::shared_ptr<const EmgProcessingResult>> emg;
  std::map<std::string, std::string> emg_error;  ///< trial id -> why its EMG could not be processed
  EmgNormaliser emg_normaliser;
};

EmgProcessingOptions emg_processing_options(const ParameterSet& P) {
  EmgProcessingOptions o;
  o.bandpass_low_hz = P.number("emg", "bandpass_low_hz");
  o.bandpass_high_hz = P.number("emg", "bandpass_high_hz");
  o.envelope_cutoff_hz = P.number("emg", "envelope_cutoff_hz");
  return o;
}

// How the manifest's .c3d files are read (parameters.c3d)
C3dImportOptions c3d_options(const ParameterSet& P) {
  C3dImportOptions o;
  const std::string r = P.string("c3d", "rotation");
  if (!r.empty()) o.lab_to_model = rotation_from_text(r, "parameters.c3d.rotation");
  o.force_threshold_n = P.number("c3d", "force_threshold_n");
  o.force_sign = P.boolean("c3d", "negate_forces") ? -1 : 1;
  return o;
}

// A .c3d's analog channels, or an EMG table file (.sto/.mot/.csv)
Table read_emg_file(const std::string& path) {
  if (is_c3d_path(path)) return analog_table(read_c3d(path));
  return read_emg(path);
}

// The channels to compare: the parameter set's mapping; channels it does not list are compared
// with the model's muscle of the same name
std::vector<EmgChannelMapping> emg_mapping(const ParameterSet& P, const Table& emg, const Model& model,
                                           std::vector<std::string>& skipped) {
  std::vector<EmgChannelMapping> out;
  const auto map = P.mapping("emg", "channels");
  for (const auto& [channel, muscles] : map) out.push_back({channel, muscles});
  for (const auto& label : emg.labels) {
    if (map.count(label)) continue;
    const int f = model.force_index(label);
    if (f >= 0 && model.forces[f].category == Force::Category::Muscle) out.push_back({label, {label}});
    else skipped.push_back(label);
  }
  return out;
}

// the reserves of parameters.so.force_set on the coordinates that muscles span (a moment arm at
// the default pose): on the others the reserve is the only actuator and its share says nothing
std::vector<std::pair<std::string, std::string>> spanned_reserves(const Model& model, const std::string& force_set) {
  std::vector<std::pair<std::string, std::string>> out;
  const Model with = with_force_set(model, force_set, false);
  std::vector<bool> spanned(with.nq(), false);
  Workspace ws(with);
  const Eigen::VectorXd q0 = with.default_q();
  forward_kinematics(with, ws, q0, Eigen::VectorXd::Zero(with.nq()));
  Eigen::VectorXd r(with.nq());
  for (const Force& f : with.forces) {
    if (f.category != Force::Category::Muscle) continue;
    geometry_path_moment_arms(with, ws, q0, f.path, r);
    for (int k = 0; k < with.nq(); ++k) spanned[k] = spanned[k] || std::abs(r[k]) > 1e-6;
  }
  for (const Force& f : with.forces)
    if (f.type == "CoordinateActuator" && f.coordinate >= 0 && spanned[f.coordinate])
      out.emplace_back(f.name, generalized_force_label(with, f.coordinate));
  return out;
}

// the subject's ScaleTool setup with the manifest's model, static trial, mass and height, and
// outputs named for the pipeline; written beside the subject's results as scale_setup.xml
std::string effective_scale_setup(const Manifest& m, const SubjectSpec& s, const std::string& setup_path,
                                  const fs::path& dir, const std::string& static_trial) {
  pugi::xml_document doc;
  if (!doc.load_file(setup_path.c_str())) throw InputError(setup_path, 0, "cannot read the ScaleTool setup");
  pugi::xml_node tool = doc.document_element();
  if (std::string(tool.name()) == "OpenSimDocument") tool = tool.child("ScaleTool");
  if (!tool || std::string(tool.name()) != "ScaleTool") throw InputError(setup_path, 0, "expected a <ScaleTool> setup");
  const fs::path folder = fs::path(setup_path).parent_path();
  auto set = [](pugi::xml_node parent, const char* tag, const std::string& value) {
    pugi::xml_node n = parent.child(tag);
    if (!n) n = parent.append_child(tag);
    n.text().set(value.c_str());
  };
  auto absolute = [&](pugi::xml_node n) {
    if (!n) return;
    std::string v = n.text().get();
    v.erase(0, v.find_first_not_of(" \t\r\n"));
    v.erase(v.find_last_not_of(" \t\r\n") + 1);
    if (!v.empty() && v != "Unassigned" && fs::path(v).is_relative())
      n.text().set(fs::absolute(folder / v).lexically_normal().c_str());
  };
  set(tool, "mass", fmt::format("{}", s.mass_kg * m.parameters.number("scale", "model_mass_fraction")));
  if (!std::isnan(s.height_m)) set(tool, "height", fmt::format("{}", 1000 * s.height_m));  // OpenSim: mm
  pugi::xml_node gmm = tool.child("GenericModelMaker");
  if (!gmm) gmm = tool.append_child("GenericModelMaker");
  set(gmm, "model_file", fs::absolute(m.model).lexically_normal().string());
  absolute(gmm.child("marker_set_file"));
  for (const char* part : {"ModelScaler", "MarkerPlacer"}) {
    pugi::xml_node p = tool.child(part);
    if (!p) continue;
    set(p, "marker_file", fs::absolute(static_trial).lexically_normal().string());
    absolute(p.child("coordinate_file"));
    for (pugi::xml_node ts : p.children("IKTaskSet"))
      if (auto f = ts.attribute("file")) f.set_value(fs::absolute(folder / f.value()).lexically_normal().c_str());
  }
  if (pugi::xml_node ms = tool.child("ModelScaler")) {
    set(ms, "output_model_file", "scaled_only.osim");
    set(ms, "output_scale_file", "scale_set.xml");
  }
  if (pugi::xml_node mp = tool.child("MarkerPlacer")) {
    set(mp, "output_model_file", "scaled_model.osim");
    set(mp, "output_motion_file", "static_pose.mot");
    set(mp, "output_marker_file", "Unassigned");
  }
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw InputError(dir.string(), 0, "cannot create the subject's output folder: " + ec.message());
  const fs::path out = dir / "scale_setup.xml";
  if (!doc.save_file(out.c_str())) throw InputError(out.string(), 0, "cannot write the effective scale setup");
  return out.string();
}

class Progress {
 public:
  Progress(std::ostream* out, bool terminal, int total) : out_(out), terminal_(terminal), total_(total), t0_(Clock::now()) {}
  void stage(const std::string& trial, const std::string& stage) {
    if (!out_ || !terminal_) return;
    std::lock_guard<std::mutex> lock(m_);
    current_[trial] = stage;
    draw();
  }
  void finished(const std::string& trial, const TrialOutcome& o) {
    if (!out_) return;
    std::lock_guard<std::mutex> lock(m_);
    current_.erase(trial);
    ++finished_;
    if (!o.ok) ++failed_;
    if (terminal_) {
      if (!o.ok) *out_ << "\r\033[K" << trial << " failed at " << o.stage << ": " << o.error << "\n";
      draw();
      if (finished_ == total_) *out_ << "\n";
    } else {
      std::string stages;
      for (const auto& s : o.stages) stages += fmt::format("{}{} {:.2f} s", stages.empty() ? "" : ", ", s.stage, s.wall_s);
      if (o.ok)
        *out_ << fmt::format("[{}/{}] {} done in {:.2f} s ({}){}\n", finished_, total_, trial, o.wall_s, stages, eta());
      else
        *out_ << fmt::format("[{}/{}] {} failed at {}: {}{}\n", finished_, total_, trial, o.stage, o.error, eta());
    }
    out_->flush();
  }

 private:
  std::string eta() const {
    if (finished_ == 0 || finished_ == total_) return "";
    const double left = since(t0_) / finished_ * (total_ - finished_);
    return fmt::format(", ETA {:.0f} s", left);
  }
  void draw() {
    std::string cur;
    for (const auto& [t, s] : current_) {
      if (cur.size() > 60) {
        cur += " ...";
        break;
      }
      cur += (cur.empty() ? "" : "  ") + t + ":" + s;
    }
    *out_ << fmt::format("\r\033[K[{}/{}] {} failed | {}{}", finished_, total_, failed_, cur, eta());
    out_->flush();
  }
  std::ostream* out_;
  bool terminal_;
  int total_, finished_ = 0, failed_ = 0;
  Clock::time_point t0_;
  std::map<std::string, std::string> current_;
  std::mutex m_;
};

// everything a trial needs from the experiment, read once
struct Shared {
  const Manifest* manifest = nullptr;
  std::vector<IKTaskSpec> ik_tasks;
  std::string ik_task_source;
};

void record_quality(TrialOutcome& o, const std::string& metric, double value, double threshold) {
  if (!std::isfinite(value)) return;
  o.quality.push_back({metric, value, threshold, value <= threshold});
}

// the chain of one trial; every exception ends it as failed at the stage it came from
// The CMCTool setup of a trial (and, without parameters.cmc.task_set, its CMC_TaskSet: one
// CMC_Joint per free coordinate, gains from the closed-loop natural frequency ω of
// parameters.cmc: kp = ω², kv = 2ω, critically damped), written beside its results so that
// `cohort run-tool` can run it again
std::string cmc_setup(const Manifest& m, const TrialSpec& t, const Model& model, const std::string& model_path,
                      const fs::path& dir, double t0, double t1, double cutoff_hz, const std::string& loads,
                      const std::string& force_set, const Eigen::MatrixXd& q, std::vector<ChoiceRecord>& choices) {
  const ParameterSet& P = m.parameters;
  auto abs = [](const std::string& p) { return p.empty() ? p : fs::absolute(p).lexically_normal().string(); };
  std::string tasks = P.path("cmc", "task_set");
  if (tasks.empty()) {
    std::ostringstream x;
    x << derived_cmc_task_set(model, q, P.number("cmc", "closed_loop_frequency_rad_s"), &choices);
    tasks = (dir / "cmc_tasks.xml").string();
    std::ofstream(tasks) << x.str();
  }
  // CMC's look-ahead window: given, or (0) the muscles' shortest activation time constant, the
  // time over which an excitation can change a muscle's force (Thelen & Anderson 2006, J Biomech
  // 39:1107, chose 10 ms so), within 5-50 ms
  double time_window = P.number("cmc", "time_window_s");
  if (time_window <= 0) {
    double tau = std::numeric_limits<double>::infinity();
    for (const Force& f : model.forces)
      if (f.enabled && f.category == Force::Category::Muscle) tau = std::min(tau, muscle_model(f).activation_time_constant);
    time_window = std::clamp(std::isfinite(tau) ? tau : 0.01, 0.005, 0.05);
    choices.push_back({"cmc.time_window_s", time_window,
                       std::isfinite(tau) ? "the muscles' shortest activation time constant" : "no muscle: 10 ms"});
  }
  std::ostringstream x;
  x << "<?xml version=\"1.0\" encoding=\"UTF-8\" ?>\n<OpenSimDocument Version=\"40000\">\n<CMCTool name=\"cmc\">\n"
    << "  <model_file>" << abs(model_path) << "</model_file>\n"
    << "  <replace_force_set>false</replace_force_set>\n"
    << "  <force_set_files>" << abs(force_set) << "</force_set_files>\n"
    << "  <results_directory>" << abs(dir.string()) << "</results_directory>\n"
    << "  <initial_time>" << fmt::format("{}", t0) << "</initial_time>\n"
    << "  <final_time>" << fmt::format("{}", t1) << "</final_time>\n"
    << "  <solve_for_equilibrium_for_auxiliary_states>true</solve_for_equilibrium_for_auxiliary_states>\n"
    << "  <external_loads_file>" << abs(loads) << "</external_loads_file>\n"
    << "  <desired_kinematics_file>" << abs((dir / "ik.mot").string()) << "</desired_kinematics_file>\n"
    << "  <task_set_file>" << abs(tasks) << "</task_set_file>\n"
    << "  <lowpass_cutoff_frequency>" << fmt::format("{}", cutoff_hz) << "</lowpass_cutoff_frequency>\n"
    << "  <cmc_time_window>" << fmt::format("{}", time_window) << "</cmc_time_window>\n"
    << "  <use_fast_optimization_target>" << (P.boolean("cmc", "use_fast_target") ? "true" : "false")
    << "</use_fast_optimization_target>\n"
    << "</CMCTool>\n</OpenSimDocument>\n";
  const fs::path p = dir / "cmc_setup.xml";
  std::ofstream(p) << x.str();
  if (!fs::exists(p)) throw InputError(p.string(), 0, "cannot write the CMC setup");
  (void)t;
  return p.string();
}

// the AnalyzeTool setup of a trial's static optimization, written beside its results (it can
// be run again with `cohort run-tool`)
std::string so_setup(const Manifest& m, const TrialSpec& t, const std::string& model_path, const fs::path& dir,
                     const std::optional<std::pair<double, double>>& range, double cutoff_hz, const std::string& force_set) {
  const ParameterSet& P = m.parameters;
  // absolute paths: the setup resolves relative ones against its own folder
  auto abs = [](const std::string& p) { return p.empty() ? p : fs::absolute(p).lexically_normal().string(); };
  // a .c3d: its plates as an ExternalLoads beside the trial's files (c3d_grf.xml / .mot)
  std::string so_loads = t.external_loads;
  if (is_c3d_path(so_loads))
    so_loads = read_loads_file(so_loads, (dir / "c3d_grf.mot").string(), c3d_options(m.parameters)).file;
  std::ostringstream x;
  x << "<?xml version=\"1.0\" encoding=\"UTF-8\" ?>\n<OpenSimDocument Version=\"40000\">\n<AnalyzeTool name=\"so\">\n"
    << "  <model_file>" << abs(model_path) << "</model_file>\n"
    << "  <replace_force_set>false</replace_force_set>\n"
    << "  <force_set_files>" << abs(force_set) << "</force_set_files>\n"
    << "  <results_directory>" << abs(dir.string()) << "</results_directory>\n";
  if (range) x << "  <initial_time>" << fmt::format("{}", range->first) << "</initial_time>\n  <final_time>"
               << fmt::format("{}", range->second) << "</final_time>\n";
  x << "  <AnalysisSet name=\"Analyses\"><objects><StaticOptimization name=\"StaticOptimization\">\n"
    << "    <on>true</on>\n";
  if (range) x << "    <start_time>" << fmt::format("{}", range->first) << "</start_time>\n    <end_time>"
               << fmt::format("{}", range->second) << "</end_time>\n";
  x << "    <step_interval>" << static_cast<int>(P.number("so", "step_interval")) << "</step_interval>\n"
    << "    <use_model_force_set>true</use_model_force_set>\n"
    << "    <activation_exponent>" << fmt::format("{}", P.number("so", "activation_exponent")) << "</activation_exponent>\n"
    << "    <optimizer_convergence_criterion>" << fmt::format("{}", P.number("so", "convergence_criterion"))
    << "</optimizer_convergence_criterion>\n"
    << "    <use_muscle_physiology>" << (P.boolean("so", "use_muscle_physiology") ? "true" : "false")
    << "</use_muscle_physiology>\n"
    << "  </StaticOptimization></objects></AnalysisSet>\n"
    << "  <external_loads_file>" << abs(so_loads) << "</external_loads_file>\n"
    << "  <coordinates_file>" << abs((dir / "ik.mot").string()) << "</coordinates_file>\n"
    << "  <lowpass_cutoff_frequency_for_coordinates>" << fmt::format("{}", cutoff_hz)
    << "</lowpass_cutoff_frequency_for_coordinates>\n"
    << "</AnalyzeTool>\n</OpenSimDocument>\n";
  const fs::path p = dir / "so_setup.xml";
  std::ofstream(p) << x.str();
  if (!fs::exists(p)) throw InputError(p.string(), 0, "cannot write the static optimization setup");
  return p.string();
}

// The trial's time range from the C3D events that its manifest entry names (`c3d`: its markers'
// file, read once for both)
std::optional<std::pair<double, double>> event_time_range(const TrialSpec& t, const C3dFile& c3d) {
  const std::size_t colon = t.time_event.find(':');
  const std::string label = t.time_event.substr(0, colon);
  const std::string context = colon == std::string::npos ? "" : t.time_event.substr(colon + 1);
  const auto ranges = event_ranges(c3d, label, context);
  if (ranges.empty())
    throw InputError(t.markers, 0, "no two consecutive events '" + label + "'" +
                                       (context.empty() ? "" : " in context '" + context + "'") +
                                       " for the trial's time range");
  return ranges.front();
}

// Data marker names made the model's: the parameter set's table (ik.marker_names) first, then
// other spellings of the model's names (subject prefixes, case, separators; ik.match_marker_names).
// Returns how many were renamed; `note` lists them.
int rename_markers(const ParameterSet& P, const std::string& manifest, const Model& model, std::vector<std::string>& names,
                   std::string& note) {
  int renamed = 0;
  for (const auto& [from, to] : P.mapping("ik", "marker_names")) {
    const auto it = std::find(names.begin(), names.end(), from);
    if (it == names.end()) continue;
    if (to.size() != 1)
      throw InputError(manifest, 0, "parameters.ik.marker_names." + from + ": expected one model marker name, not " +
                                        std::to_string(to.size()));
    if (model.marker_index(to.front()) < 0)
      throw InputError(manifest, 0, "parameters.ik.marker_names: '" + from + "' -> '" + to.front() + "', but the model " +
                                        model.file + " has no marker '" + to.front() + "'");
    *it = to.front();
    ++renamed;
    note += (note.empty() ? "" : "; ") + from + " -> " + to.front() + " (marker_names)";
  }
  if (P.boolean("ik", "match_marker_names"))
    for (const auto& [from, to] : match_marker_names(model, names)) {
      std::replace(names.begin(), names.end(), from, to);
      ++renamed;
      note += (note.empty() ? "" : "; ") + from + " -> " + to;
    }
  return renamed;
}

// The longest run of frames in which at least `fraction` of the model's markers that the data
// has (in some frame) are present (all three coordinates finite), clipped to `within`; none when no frame has.
std::optional<std::pair<double, double>> covered_time_range(const Model& model, const MarkerTable& trc, double fraction,
                                                            const std::optional<std::pair<double, double>>& within) {
  std::vector<int> cols;
  for (int k = 0; k < trc.num_markers(); ++k)  // markers the trial never has (or dropped) do not count
    if (model.marker_index(trc.names[k]) >= 0 && trc.xyz.middleCols(3 * k, 3).array().isFinite().any()) cols.push_back(k);
  if (cols.empty()) return std::nullopt;
  Eigen::Index best0 = -1, best1 = -2, start = -1;
  for (Eigen::Index r = 0; r <= trc.num_frames(); ++r) {
    bool ok = false;
    if (r < trc.num_frames() && (!within || (trc.time[r] >= within->first - 1e-9 && trc.time[r] <= within->second + 1e-9))) {
      int present = 0;
      for (int k : cols) present += trc.xyz.block<1, 3>(r, 3 * k).allFinite();
      ok = present >= fraction * static_cast<double>(cols.size()) - 1e-9;
    }
    if (ok && start < 0) start = r;
    if (!ok && start >= 0) {
      if (r - 1 - start > best1 - best0) {
        best0 = start;
        best1 = r - 1;
      }
      start = -1;
    }
  }
  if (best0 < 0) return std::nullopt;
  return std::make_pair(trc.time[best0], trc.time[best1]);
}

TrialOutcome run_trial(const Shared& sh, const TrialSpec& spec, const Model& model, const std::string& model_path,
                       const SubjectModel& sm, Progress& progress) {
  TrialSpec resolved = spec;
  const TrialSpec& t = resolved;
  std::vector<std::pair<std::string, std::string>> reserves = sm.reserves;
  const Manifest& m = *sh.manifest;
  const ParameterSet& P = m.parameters;
  TrialOutcome o;
  const auto t_trial = Clock::now();
  const std::string key = t.key();
  const bool write_files = P.boolean("run", "write_files");
  const fs::path dir = fs::path(m.output) / t.subject / t.id;
  auto write = [&](const Table& table, const std::string& stage, const std::string& file) {
    o.series.push_back({stage, file, table});
    if (!write_files) return;
    std::error_code ec;
    fs::create_directories(dir, ec);
    if (ec) throw InputError(dir.string(), 0, "cannot create the trial's output folder: " + ec.message());
    write_sto(table, (dir / file).string());
  };
  std::string stage;
  auto warn = [&](const std::string& w) { o.warnings.push_back(w); };
  try {
    std::optional<C3dFile> markers_c3d;  // the markers' .c3d when its events give the time range
    if (!spec.time_event.empty()) {
      stage = "ik";
      markers_c3d = read_c3d(spec.markers);
      resolved.time = event_time_range(spec, *markers_c3d);
      o.choices.push_back({"time.start_s", resolved.time->first, "from the C3D events '" + spec.time_event + "'"});
      o.choices.push_back({"time.end_s", resolved.time->second, "from the C3D events '" + spec.time_event + "'"});
    }
    IkStageOutput ik;
    Table id_forces;  // the ID generalized forces, for the reserve share of SO
    Eigen::MatrixXd id_q;  // the coordinates ID ran on (model units), for the reserves' poses
    // the coordinates' low-pass cutoff before ID and SO: fixed, or chosen per trial
    double id_cutoff = P.number("id", "lowpass_cutoff_hz"), so_cutoff = P.number("so", "lowpass_cutoff_hz");
    if (m.has_stage("ik")) {
      stage = "ik";
      progress.stage(key, stage);
      const auto t0 = Clock::now();
      MarkerTable trc = markers_c3d ? c3d_markers(*markers_c3d, c3d_options(P))
                                    : read_markers_file(t.markers, c3d_options(P));  // .trc or .c3d
      {
        std::string note;
        if (const int renamed = rename_markers(P, m.path, model, trc.names, note))
          o.choices.push_back({"ik.renamed_markers", static_cast<double>(renamed), note});
      }
      if (!resolved.time && P.boolean("ik", "auto_time_range")) {
        // no time range given: the longest stretch with enough of the model's markers (as recorded,
        // before cleaning: a swap left out is no missing marker), within the
        // span of the force data when the trial has external loads
        std::optional<std::pair<double, double>> loads_span;
        if (!t.external_loads.empty() && !is_c3d_path(t.external_loads)) {
          const Table f = read_external_loads_data(read_external_loads(t.external_loads));
          if (f.rows() > 0) loads_span = std::make_pair(f.time[0], f.time[f.rows() - 1]);
        }
        const double need = P.number("ik", "min_marker_fraction");
        const auto span = covered_time_range(model, trc, need, loads_span);
        if (!span) throw InputError(t.markers, 0, fmt::format("no frame has {:.0f}% of the model's markers{}", 100 * need,
                                                              loads_span ? " within the force data's time span" : ""));
        if (span->first > trc.time[0] + 1e-9 || span->second < trc.time[trc.num_frames() - 1] - 1e-9) {
          resolved.time = span;
          const std::string why = fmt::format("the longest stretch with {:.0f}% of the model's markers{}", 100 * need,
                                              loads_span ? " within the force data" : "");
          o.choices.push_back({"time.start_s", span->first, why});
          o.choices.push_back({"time.end_s", span->second, why});
        }
      }
      if (P.boolean("ik", "clean_markers")) {
        MarkerCleaningOptions co;
        co.tolerance_m = P.number("ik", "outlier_tolerance_m");
        co.max_gap_s = P.number("ik", "max_gap_s");
        const MarkerCleaningReport cr = clean_markers(model, trc.names, trc.time, trc.xyz, co);
        auto join = [](const std::vector<std::string>& v) {
          std::string s;
          for (const auto& x : v) s += (s.empty() ? "" : "; ") + x;
          return s;
        };
        o.choices.push_back({"ik.outlier_samples", static_cast<double>(cr.outlier_samples), join(cr.outliers)});
        if (!cr.dropped.empty()) {
          o.choices.push_back({"ik.dropped_markers", static_cast<double>(cr.dropped.size()), join(cr.dropped)});
          warn(t.markers + ": markers dropped for long gaps: " + join(cr.dropped));
        }
      }
      IkStageInput in;
      in.model = &model;
      in.markers = &trc;
      in.tasks = sh.ik_tasks;
      in.task_source = sh.ik_task_source;
      in.time_range = t.time;
      in.options.accuracy = P.number("ik", "accuracy");
      in.options.max_iterations = static_cast<int>(P.number("ik", "max_iterations"));
      in.options.robust_first_frame = P.boolean("ik", "robust_first_frame");
      ik = run_ik_stage(in, warn);
      int iterations = 0;
      for (const auto& f : ik.result.frames) iterations += f.iterations;
      write(ik.motion, "ik", "ik.mot");
      write(ik.errors, "ik", "ik_marker_errors.sto");
      o.stages.push_back({"ik", ik.result.status == InverseKinematicsResult::Status::Success ? "done" : "done",
                          iterations, since(t0), ik.result.message});
      if (P.string("filter", "cutoff") == "residual") {
        // Winter's residual analysis on the markers of the trial's time range (markers with a
        // gap are left out of it)
        std::vector<Eigen::Index> rows;
        for (Eigen::Index r = 0; r < trc.num_frames(); ++r)
          if (!t.time || (trc.time[r] >= t.time->first - 1e-9 && trc.time[r] <= t.time->second + 1e-9)) rows.push_back(r);
        Eigen::MatrixXd xyz(static_cast<Eigen::Index>(rows.size()), trc.xyz.cols());
        for (std::size_t k = 0; k < rows.size(); ++k) xyz.row(static_cast<Eigen::Index>(k)) = trc.xyz.row(rows[k]);
        const double fs = rows.size() > 1 ? (rows.size() - 1) / (trc.time[rows.back()] - trc.time[rows.front()]) : 0;
        ResidualAnalysisOptions ro;
        ro.min_cutoff_hz = P.number("filter", "min_cutoff_hz");
        ro.max_cutoff_hz = P.number("filter", "max_cutoff_hz");
        const ResidualAnalysisResult ra = residual_analysis(xyz, fs, ro);
        id_cutoff = so_cutoff = ra.cutoff_hz;
        o.choices.push_back({"filter.cutoff_hz", ra.cutoff_hz,
                             fmt::format("residual analysis of the markers: noise {:.3g} mm{}", 1000 * ra.noise_rms,
                                         ra.clamped ? fmt::format(", clamped to [{}, {}] Hz", ro.min_cutoff_hz, ro.max_cutoff_hz) : "")});
      }
      // without a time range the later stages cover the kinematics' span (not OpenSim's padded
      // rows, nor the AnalyzeTool's default final_time of 1 s)
      if (!resolved.time && ik.motion.rows() > 1)
        resolved.time = std::make_pair(ik.motion.time[0], ik.motion.time[ik.motion.rows() - 1]);
      record_quality(o, "ik_marker_error_max_m", ik.worst_max, P.number("quality", "marker_error_max_m"));
      record_quality(o, "ik_marker_error_rms_m", ik.worst_rms, P.number("quality", "marker_error_rms_m"));
    }
    if (m.has_stage("id")) {
      stage = "id";
      progress.stage(key, stage);
      const auto t0 = Clock::now();
      std::optional<ExternalLoads> loads;
      // an ExternalLoads .xml, or a .c3d: its plates as loads on the feet (data in c3d_grf.mot)
      if (!t.external_loads.empty())
        loads = read_loads_file(t.external_loads, (dir / "c3d_grf.mot").string(), c3d_options(P));
      Table coords = ik.motion;
      coords.file = (dir / "ik.mot").string();
      IdStageInput in;
      in.model = &model;
      in.coordinates = &coords;
      in.loads = loads ? &*loads : nullptr;
      in.lowpass_cutoff_hz = id_cutoff;
      in.time_range = t.time;
      in.forces_to_exclude = P.strings("id", "forces_to_exclude");
      const IdStageOutput id = run_id_stage(in, warn);
      write(id.generalized_forces, "id", "id.sto");
      id_forces = id.generalized_forces;
      id_q = id.q;
      o.stages.push_back({"id", "done", 0, since(t0), id.result.message});
      if (loads) {
        const Residuals r = root_residuals(model, id);
        const double weight = model.total_mass() * model.gravity.norm();
        if (std::isfinite(r.force) && r.peak_external_force > 0)
          record_quality(o, "id_residual_force_fraction", r.force / r.peak_external_force,
                         P.number("quality", "residual_force_fraction"));
        if (std::isfinite(r.moment) && r.com_height > 0)
          record_quality(o, "id_residual_moment_fraction", r.moment / (weight * r.com_height),
                         P.number("quality", "residual_moment_fraction"));
      }
    }
    // the reserves of SO and CMC: the parameter set's force set file, or sized for this trial
    std::string force_set = P.path("so", "force_set");
    std::vector<ReserveChoice> auto_reserves;
    if (force_set.empty() && P.boolean("so", "automatic_reserves") && (m.has_stage("so") || m.has_stage("cmc"))) {
      stage = m.has_stage("so") ? "so" : "cmc";
      ReserveSizingOptions ro;
      ro.share = P.number("so", "reserve_share_target");
      auto_reserves = automatic_reserves(model, id_q, id_forces, ro);
      const std::vector<ReserveChoice>& rs = auto_reserves;
      std::error_code ec;
      fs::create_directories(dir, ec);
      force_set = (dir / "reserves.xml").string();
      std::ofstream(force_set) << reserve_force_set_xml(model, rs);
      if (!fs::exists(force_set)) throw InputError(force_set, 0, "cannot write the automatic reserves");
      reserves.clear();
      for (const auto& r : rs) {
        o.choices.push_back({"so.reserve." + model.coordinates[r.coordinate].name, r.optimal_force, r.why});
        if (r.muscle_actuated) reserves.emplace_back(r.name, generalized_force_label(model, r.coordinate));
      }
    }
    if (m.has_stage("so")) {
      stage = "so";
      progress.stage(key, stage);
      const auto t0 = Clock::now();
      int muscles = 0;
      for (const auto& f : model.forces) muscles += f.category == Force::Category::Muscle;
      if (muscles == 0) {
        o.stages.push_back({"so", "skipped", 0, 0, "the model has no muscles"});
      } else {
        // the AnalyzeTool reads the kinematics from the trial's ik.mot
        std::error_code ec;
        fs::create_directories(dir, ec);
        if (!fs::exists(dir / "ik.mot")) write_sto(ik.motion, (dir / "ik.mot").string());
        const std::string setup = so_setup(m, t, model_path, dir, t.time, so_cutoff, force_set);
        // each reserve's share: RMS of its generalized force over the RMS of its coordinate's
        // inverse-dynamics moment
        auto share = [&](const Table& force, const std::string& reserve, const std::string& id_label) {
          const int fc = force.column(reserve);
          const int ic = id_forces.column(id_label);
          if (fc < 0 || ic < 0) return std::numeric_limits<double>::quiet_NaN();
          const double rms_res = std::sqrt(force.data.col(fc).squaredNorm() / std::max<Eigen::Index>(force.rows(), 1));
          const double rms_id = std::sqrt(id_forces.data.col(ic).squaredNorm() / std::max<Eigen::Index>(id_forces.rows(), 1));
          return rms_id > 1e-9 ? rms_res / rms_id : std::numeric_limits<double>::quiet_NaN();
        };
        StaticOptimizationRunSummary summary;
        auto run_so = [&]() {
          RunToolOptions ro;
          const RunToolReport rep = run_static_optimization_tool(SetupFile(setup), ro, nullptr, &summary);
          return rep;
        };
        RunToolReport rep = run_so();
        if (!auto_reserves.empty() && id_forces.rows() > 0) {
          // the automatic reserves, corrected once from what they carried: muscles spanning
          // several coordinates, and force-length-velocity, make the muscles' effective capacity
          // S_eff = F^2 (1 - share) / share smaller than the estimate; F is set again for the
          // target share on S_eff (never larger, at least a hundredth) and SO runs again
          const Table force = read_sto((dir / "so_StaticOptimization_force.sto").string());
          const double target = P.number("so", "reserve_share_target");
          bool again = false;
          for (auto& r : auto_reserves) {
            if (!r.muscle_actuated) continue;
            const double sh = share(force, r.name, generalized_force_label(model, r.coordinate));
            if (!(sh > 1.5 * target && sh < 1)) continue;
            const double f = r.optimal_force * std::clamp(std::sqrt(target * (1 - sh) / ((1 - target) * sh)), 0.01, 1.0);
            r.why += fmt::format("; corrected from {:.3g} after a first pass in which it carried {:.1f}%", r.optimal_force, 100 * sh);
            r.optimal_force = f;
            again = true;
            for (auto& c : o.choices)
              if (c.name == "so.reserve." + model.coordinates[r.coordinate].name) {
                c.value = r.optimal_force;
                c.note = r.why;
              }
          }
          if (again) {
            std::ofstream(force_set) << reserve_force_set_xml(model, auto_reserves);
            rep = run_so();
          }
        }
        for (const auto& w : rep.warnings) warn(w);
        for (const auto& [from, to] : {std::pair<const char*, const char*>{"so_StaticOptimization_activation.sto", "so_activation.sto"},
                                       {"so_StaticOptimization_force.sto", "so_force.sto"}}) {
          const fs::path a = dir / from, b = dir / to;
          fs::rename(a, b, ec);
          if (ec) throw InputError(a.string(), 0, "cannot rename the static optimization output: " + ec.message());
          o.series.push_back({"so", to, read_sto(b.string())});
        }
        o.stages.push_back({"so", summary.failed_frames ? "done" : "done", summary.max_iterations, since(t0),
                            summary.failed_frames ? fmt::format("{} of {} frames without a solution", summary.failed_frames,
                                                                summary.frames)
                                                  : ""});
        record_quality(o, "so_failed_frame_fraction",
                       summary.frames ? double(summary.failed_frames) / summary.frames : 0.0, 0.0);
        // reserve share: RMS of each coordinate reserve's generalized force over the RMS of that
        // coordinate's inverse-dynamics moment; the largest over the reserves (Hicks et al. 2015
        // recommend reserves well below the net joint moments)
        if (!reserves.empty() && id_forces.rows() > 0) {
          const Table& force = o.series.back().table;
          double worst = std::numeric_limits<double>::quiet_NaN();
          for (const auto& [reserve, id_label] : reserves) {
            const double sh = share(force, reserve, id_label);
            if (std::isfinite(sh)) worst = std::isnan(worst) ? sh : std::max(worst, sh);
          }
          record_quality(o, "so_reserve_share", worst, P.number("quality", "reserve_share"));
        }
      }
    }
    if (m.has_stage("cmc")) {
      stage = "cmc";
      progress.stage(key, stage);
      const auto t0 = Clock::now();
      std::error_code ec;
      fs::create_directories(dir, ec);
      if (!fs::exists(dir / "ik.mot")) write_sto(ik.motion, (dir / "ik.mot").string());
      // the kinematics' span less OpenSim's usual margin at both ends (CMC needs q̈ there)
      const Eigen::VectorXd& time = ik.motion.time;
      double c0 = time[0], c1 = time[time.size() - 1];
      if (t.time) {
        c0 = std::max(c0, t.time->first);
        c1 = std::min(c1, t.time->second);
      }
      std::string loads = t.external_loads;
      if (is_c3d_path(loads)) loads = (dir / "c3d_grf.xml").string();
      const std::string setup = cmc_setup(m, t, model, model_path, dir, c0, c1, id_cutoff, loads, force_set, ik.result.q, o.choices);
      CmcOptions co;
      co.stop_on_infeasible = P.boolean("cmc", "stop_on_infeasible");
      co.time_budget_s = P.number("cmc", "time_budget_s");
      co.fast_solver = P.string("cmc", "fast_target_solver") == "exact" ? CmcOptions::FastSolver::ExactQP
                                                                       : CmcOptions::FastSolver::OpenSimIpopt;
      CmcRunSummary summary;
      const RunToolReport rep = run_cmc_tool(SetupFile(setup), RunToolOptions{}, &co, &summary);
      for (const auto& w : rep.warnings) warn(w);
      for (const auto& [from, to] : {std::pair<const char*, const char*>{"cmc_states.sto", "cmc_states.sto"},
                                     {"cmc_controls.sto", "cmc_controls.sto"},
                                     {"cmc_Actuation_force.sto", "cmc_actuation_force.sto"},
                                     {"cmc_pErr.sto", "cmc_perr.sto"}}) {
        const fs::path a = dir / from, b = dir / to;
        if (!fs::exists(a)) continue;
        if (a != b) fs::rename(a, b, ec);
        o.series.push_back({"cmc", to, read_sto(b.string())});
      }
      fs::remove(dir / "cmc_Kinematics_q.sto", ec);
      std::string failures;
      for (const auto& f : summary.failures) failures += fmt::format("{}t = {:.3f} s: {}", failures.empty() ? "" : "; ", f.time, f.reason);
      const bool ok = summary.status == CmcResult::Status::Success;
      o.stages.push_back({"cmc", ok ? "done" : "failed", summary.windows, since(t0),
                          ok ? failures : summary.message + (failures.empty() ? "" : " (" + failures + ")")});
      // trust flags: the largest tracking error of a rotational coordinate (degrees) and of a
      // translational one (m), when the model has such coordinates
      for (const auto& sr : o.series)
        if (sr.file == "cmc_perr.sto") {
          double worst_rot = -1, worst_trans = -1;
          for (Eigen::Index c = 0; c < sr.table.cols(); ++c) {
            const int qi = model.coordinate_index(sr.table.labels[c]);
            if (qi < 0) continue;
            const double e = sr.table.data.col(c).cwiseAbs().maxCoeff();
            if (model.coordinates[qi].motion == MotionType::Rotational) worst_rot = std::max(worst_rot, e * 180 / M_PI);
            else worst_trans = std::max(worst_trans, e);
          }
          if (worst_rot >= 0)
            record_quality(o, "cmc_tracking_error_deg", worst_rot, P.number("quality", "cmc_tracking_error_deg"));
          if (worst_trans >= 0)
            record_quality(o, "cmc_tracking_error_m", worst_trans, P.number("quality", "cmc_tracking_error_m"));
        }
      if (!ok) throw InputError(setup, 0, "CMC stopped: " + summary.message);
    }
    if (m.has_stage("emg") && !t.emg.empty()) {
      stage = "emg";
      progress.stage(key, stage);
      const auto t0 = Clock::now();
      const SeriesRecord* act = nullptr;
      for (const auto& sr : o.series)
        if (sr.file == "so_activation.sto") act = &sr;
      if (const auto e = sm.emg_error.find(t.id); e != sm.emg_error.end()) throw InputError(t.emg, 0, e->second);
      const auto it = sm.emg.find(t.id);
      if (!act) {
        o.stages.push_back({"emg", "skipped", 0, 0, "no simulated activations (stage so did not run)"});
      } else if (it != sm.emg.end()) {
        const EmgProcessingResult& pr = *it->second;
        for (const auto& w : pr.warnings) warn(t.emg + ": " + w);
        std::vector<std::string> skipped;
        const std::vector<EmgChannelMapping> mapping = emg_mapping(P, pr.envelope, model, skipped);
        if (!skipped.empty()) {
          std::string list;
          for (const auto& c : skipped) list += (list.empty() ? "" : ", ") + c;
          warn(t.emg + ": channels not compared (no mapping and no muscle of that name): " + list);
        }
        EmgValidationOptions vo;
        vo.delay.mode = P.boolean("emg", "estimate_delay") ? EmgDelayMode::estimate : EmgDelayMode::fixed;
        vo.delay.delay_s = P.number("emg", "delay_s");
        vo.delay.max_delay_s = P.number("emg", "max_delay_s");
        vo.metrics.onset_threshold = P.number("emg", "onset_threshold");
        vo.metrics.min_burst_s = P.number("emg", "min_burst_s");
        const EmgValidationResult vr = validate_emg(pr.envelope, sm.emg_normaliser, act->table, mapping, vo);
        write(vr.envelope, "emg", "emg_envelope.sto");
        std::string problems;
        int compared = 0;
        for (std::size_t k = 0; k < vr.channels.size(); ++k) {
          const EmgChannelValidation& c = vr.channels[k];
          if (!c.ok()) {
            // a muscle that the simulation keeps silent (activation constant, e.g. at its lower
            // bound) has no correlation to report: a warning, not a failure
            std::string why;
            const Eigen::VectorXd a = group_activation(act->table, mapping[k].muscles, &why);
            if (why.empty() && a.size() > 0 && a.maxCoeff() - a.minCoeff() < 1e-3) {
              warn(fmt::format("{}: channel {}: {} is silent in the simulation (activation {:.3g} throughout): not compared",
                               t.emg, c.channel, c.muscle, a.maxCoeff()));
              continue;
            }
            problems += (problems.empty() ? "" : "; ") + c.channel + ": " + c.status;
            continue;
          }
          ++compared;
          // lag_s: the whole lag of the activation behind the EMG (the delay applied plus the
          // lag of the largest cross-correlation after it)
          o.emg.push_back({c.muscle, c.channel, c.metrics.r, c.metrics.rmse, c.metrics.xcorr_max,
                           c.delay_s + c.metrics.lag_s, c.metrics.n, c.delay_s, c.metrics.onset_diff_s,
                           c.metrics.offset_diff_s});
        }
        // trust flag (timing): the share of the compared channels whose whole lag of the
        // activation behind the EMG is not an electromechanical delay (outside [0, max_delay_s])
        if (!o.emg.empty()) {
          int outside = 0;
          for (const auto& e : o.emg)
            outside += !(std::isfinite(e.lag_s) && e.lag_s >= -1e-9 && e.lag_s <= vo.delay.max_delay_s + 1e-9);
          record_quality(o, "emg_lag_outside_fraction", double(outside) / static_cast<double>(o.emg.size()),
                         P.number("quality", "emg_lag_outside_fraction"));
        }
        o.stages.push_back({"emg", problems.empty() ? "done" : "failed", compared, since(t0), problems});
        // a channel that could not be compared is the trial's failure (its reason kept); the
        // kinematics, dynamics and the channels that were compared are stored all the same
        if (!problems.empty()) throw InputError(t.emg, 0, problems);
      }
    }
    o.ok = true;
    o.stage = stage;
  } catch (const std::exception& e) {
    o.ok = false;
    o.stage = stage;
    o.error = e.what();
    if (o.stages.empty() || o.stages.back().stage != stage) o.stages.push_back({stage, "failed", 0, 0, e.what()});
  }
  o.wall_s = since(t_trial);
  return o;
}

class DatabaseLock {
 public:
  explicit DatabaseLock(const std::string& db) {
    const std::string path = db + ".lock";
    fd_ = ::open(path.c_str(), O_RDWR | O_CREAT, 0644);
    if (fd_ < 0) throw InputError(path, 0, "cannot create the database's lock file: " + std::string(strerror(errno)));
    if (flock(fd_, LOCK_EX | LOCK_NB) != 0) {
      ::close(fd_);
      throw InputError(db, 0, "another cohort run is writing this database; wait for it or use another --db");
    }
  }
  ~DatabaseLock() {
    flock(fd_, LOCK_UN);
    ::close(fd_);
  }

 private:
  int fd_ = -1;
};

}  // namespace

BatchSummary run_experiment(const Manifest& m, const BatchOptions& opt) {
  const auto t_run = Clock::now();
  BatchSummary sum;
  std::error_code ec;
  fs::create_directories(m.output, ec);
  if (ec) throw InputError(m.output, 0, "cannot create the output folder: " + ec.message());
  sum.db = database_path(m, opt);
  if (fs::path(sum.db).has_parent_path()) fs::create_directories(fs::path(sum.db).parent_path(), ec);
  if (::access(fs::path(sum.db).parent_path().empty() ? "." : fs::path(sum.db).parent_path().c_str(), W_OK) != 0)
    throw InputError(sum.db, 0, "the database's folder is not writable");
  DatabaseLock lock(sum.db);
  Store store(sum.db, true);

  // the tasks of the shared parameter set
  Shared sh;
  sh.manifest = &m;
  if (const std::string ts = m.parameters.path("ik", "task_set"); !ts.empty()) {
    const SetupFile f(ts);
    pugi::xml_node holder = std::string(f.node().name()) == "IKTaskSet" ? f.node() : f.node().child("IKTaskSet");
    if (!holder) throw InputError(ts, 0, "parameters.ik.task_set names a file without an <IKTaskSet>");
    sh.ik_tasks = read_ik_tasks(f, holder);
    sh.ik_task_source = ts;
  }

  const long long ps = store.parameter_set(m.parameters.sha256(), m.parameters.text());
  store.clear_stale_running();
  const long long run_id = store.begin_run(ps, m.sha256, opt.workers, opt.command);
  sum.run_id = run_id;

  // subjects and trials of this shard
  std::map<std::string, long long> subject_ids;
  std::map<std::string, SubjectModel> models;
  for (const auto& s : m.subjects) {
    if (opt.shard && shard_of(s.id, opt.shard->second) != opt.shard->first) continue;
    const std::string model_path = s.model.empty() ? m.model : s.model;
    subject_ids[s.id] = store.subject(s.id, s.mass_kg, s.height_m, model_path);
    models[s.id].path = model_path;
    if (m.has_stage("scale") && s.model.empty() && !s.static_trial.empty() && !std::isnan(s.mass_kg)) {
      models[s.id].scale_setup = s.scale_setup.empty() ? m.parameters.path("scale", "setup") : s.scale_setup;
      if (models[s.id].scale_setup.empty() && m.parameters.boolean("scale", "automatic")) {
        models[s.id].automatic_scale = true;
        models[s.id].scale_setup = (fs::path(m.output) / s.id / "automatic_scale_setup.xml").string();
      }
    }
  }
  struct Job {
    const TrialSpec* spec;
    long long trial_id;
    std::string inputs;
  };
  std::vector<Job> jobs;
  std::map<std::string, bool> named;
  for (const auto& n : opt.trials) named[n] = false;
  std::map<std::string, std::string> latest;  // S/T -> status of the latest run under this set
  if (opt.select == BatchOptions::Select::Failed)
    for (const auto& st : store.status(ps)) latest[st.subject + "/" + st.trial] = st.status;
  // the inputs' digests, in parallel (hashing every trial's files is most of the set-up)
  FileHashes hashes;
  std::vector<std::string> digests(m.trials.size());
  {
    const int nt = static_cast<int>(m.trials.size());
    const int w = opt.workers > 0 ? opt.workers : omp_get_num_procs();
#pragma omp parallel for schedule(dynamic, 1) num_threads(w)
    for (int i = 0; i < nt; ++i) {
      const TrialSpec& t = m.trials[i];
      const auto it = models.find(t.subject);
      if (it == models.end()) continue;
      digests[i] = inputs_sha256(m, t, it->second.path, hashes);
    }
  }
  for (std::size_t ti = 0; ti < m.trials.size(); ++ti) {
    const TrialSpec& t = m.trials[ti];
    if (!subject_ids.count(t.subject)) continue;
    ++sum.total;
    const std::string& inputs = digests[ti];
    const long long tid = store.trial(subject_ids[t.subject], t.id, inputs, t.condition);
    bool run = false;
    switch (opt.select) {
      case BatchOptions::Select::Pending:
        run = !store.is_done(tid, ps, inputs);
        break;
      case BatchOptions::Select::Failed:
        run = latest.count(t.key()) && latest[t.key()] == "failed";
        break;
      case BatchOptions::Select::Named:
        if (named.count(t.key())) {
          named[t.key()] = true;
          run = true;
        }
        break;
    }
    if (run) jobs.push_back({&t, tid, inputs});
    else ++sum.skipped;
  }
  for (const auto& [n, found] : named)
    if (!found) throw InputError(m.path, 0, "--trial " + n + ": no such trial in the manifest (expected SUBJECT/TRIAL)");
  sum.selected = static_cast<int>(jobs.size());

  // subject models, once each (scaled here when the subject can be), shared read-only by the
  // subject's trials; subjects in parallel
  std::vector<std::string> need;
  for (const auto& j : jobs)
    if (std::find(need.begin(), need.end(), j.spec->subject) == need.end()) need.push_back(j.spec->subject);
  // the generic model, read once for the subjects scaled here (its static-trial renaming and the
  // automatic measurements need it); a model that does not read fails those subjects
  std::shared_ptr<const Model> generic;
  std::string generic_error;
  for (const auto& n : need)
    if (!models[n].scale_setup.empty()) {
      try {
        generic = std::make_shared<const Model>(read_osim(m.model));
      } catch (const std::exception& e) {
        generic_error = e.what();
      }
      break;
    }
  const int workers_models = opt.workers > 0 ? opt.workers : omp_get_num_procs();
#pragma omp parallel for schedule(dynamic, 1) num_threads(workers_models)
  for (int k = 0; k < static_cast<int>(need.size()); ++k) {
    SubjectModel& sm = models[need[k]];
    const SubjectSpec& spec = *m.subject(need[k]);
    try {
      if (!sm.scale_setup.empty()) {
        const auto t0 = Clock::now();
        const fs::path dir = fs::path(m.output) / spec.id;
        std::string how, static_trial = spec.static_trial;
        if (!generic) throw std::runtime_error(generic_error);
        // the static trial's marker names made the model's as the trials' are (a renamed copy
        // beside the subject's results when any differs)
        MarkerTable st = read_markers_file(spec.static_trial, c3d_options(m.parameters));
        std::error_code ec;
        fs::create_directories(dir, ec);
        std::string renames;
        if (rename_markers(m.parameters, m.path, *generic, st.names, renames) > 0) {
          static_trial = (dir / "static_renamed.trc").string();
          write_trc(st, static_trial);
          how += "; static trial markers renamed: " + renames;
        }
        if (sm.automatic_scale) {
          // no setup given: measurements and marker placement from the model and the static trial
          AutomaticScaleOptions ao;
          ao.min_pair_m = m.parameters.number("scale", "min_pair_m");
          const AutomaticScaleSetup as = automatic_scale_setup(*generic, st, fs::absolute(static_trial).string(), ao);
          std::ofstream(sm.scale_setup) << as.xml;
          if (!fs::exists(sm.scale_setup)) throw InputError(sm.scale_setup, 0, "cannot write the automatic scale setup");
          std::string notes;
          for (const auto& n : as.notes) notes += (notes.empty() ? "; automatic: " : "; ") + n;
          how = notes + how;
        }
        const std::string eff = effective_scale_setup(m, spec, sm.scale_setup, dir, static_trial);
        RunToolOptions ro;
        ro.out_dir = dir.string();
        ScaleToolOutcome so = scale_tool(SetupFile(eff), ro);
        sm.model = std::make_shared<const Model>(so.placed_applied ? std::move(so.placed) : std::move(so.scaled));
        sm.path = (dir / (so.placed_applied ? "scaled_model.osim" : "scaled_only.osim")).string();
        sm.scale = {"scale", "done", 0, since(t0),
                    fmt::format("scaled once for subject {} ({} measurements){}", spec.id, so.measured.size(), how)};
        if (so.placed_applied) {
          sm.quality.push_back({"scale_static_marker_error_max_m", so.pose.max_error,
                                m.parameters.number("quality", "marker_error_max_m"),
                                so.pose.max_error <= m.parameters.number("quality", "marker_error_max_m")});
          sm.quality.push_back({"scale_static_marker_error_rms_m", so.pose.rms_error,
                                m.parameters.number("quality", "marker_error_rms_m"),
                                so.pose.rms_error <= m.parameters.number("quality", "marker_error_rms_m")});
        }
      } else {
        sm.model = std::make_shared<const Model>(read_osim(sm.path));
      }
      if (m.has_stage("so") && !m.parameters.string("so", "force_set").empty())
        sm.reserves = spanned_reserves(*sm.model, m.parameters.path("so", "force_set"));
      if (m.has_stage("emg")) {
        // every EMG file of the subject, processed once: the envelopes for its trials and the
        // subject's peak per channel (the normaliser)
        std::vector<const Table*> envelopes;
        const EmgProcessingOptions eo = emg_processing_options(m.parameters);
        for (const TrialSpec& t : m.trials) {
          if (t.subject != spec.id || t.emg.empty()) continue;
          try {
            auto pr = std::make_shared<EmgProcessingResult>(process_emg(read_emg_file(t.emg), eo));
            std::string bad;
            for (const auto& c : pr->channels)
              if (!c.ok()) bad += (bad.empty() ? "" : "; ") + c.channel + ": " + c.status;
            if (!bad.empty()) sm.emg_error[t.id] = bad;
            else envelopes.push_back(&pr->envelope);
            sm.emg[t.id] = std::move(pr);
          } catch (const std::exception& e) {
            sm.emg_error[t.id] = e.what();
          }
        }
        if (!spec.emg_mvc.empty()) {
          // the subject's MVC trial: its envelope peaks normalise every trial
          try {
            sm.emg_normaliser = emg_normaliser(process_emg(read_emg_file(spec.emg_mvc), eo).envelope);
          } catch (const std::exception& e) {
            for (const TrialSpec& t : m.trials)
              if (t.subject == spec.id && !t.emg.empty()) sm.emg_error[t.id] = std::string("MVC trial: ") + e.what();
          }
        } else {
          sm.emg_normaliser = emg_normaliser(envelopes);
        }
      }
    } catch (const std::exception& e) {
      sm.error = e.what();
    }
  }

  Progress progress(opt.progress, opt.terminal, sum.selected);
  const int workers = opt.workers > 0 ? opt.workers : omp_get_num_procs();
  std::mutex summary_mutex;
  const int n = static_cast<int>(jobs.size());
#pragma omp parallel for schedule(dynamic, 1) num_threads(workers)
  for (int i = 0; i < n; ++i) {
    const Job& j = jobs[i];
    const SubjectModel& sm = models[j.spec->subject];
    TrialOutcome o;
    long long tr = 0;
    try {
      tr = store.start_trial(j.trial_id, run_id, ps, j.inputs);
      if (!sm.model) {
        o.ok = false;
        o.stage = sm.scale_setup.empty() ? "model" : "scale";
        o.error = sm.error;
      } else {
        o = run_trial(sh, *j.spec, *sm.model, sm.path, sm, progress);
        if (!sm.scale_setup.empty()) {
          o.stages.insert(o.stages.begin(), sm.scale);
          o.quality.insert(o.quality.begin(), sm.quality.begin(), sm.quality.end());
        }
      }
      store.finish_trial(tr, o);
    } catch (const std::exception& e) {
      // the store itself failed (disk full, database gone): the trial stays absent
      o.ok = false;
      o.stage = "store";
      o.error = e.what();
    }
    progress.finished(j.spec->key(), o);
    std::lock_guard<std::mutex> lock(summary_mutex);
    if (o.ok) {
      ++sum.done;
    } else {
      ++sum.failed;
      sum.failures.push_back(j.spec->key() + ": " + o.stage + ": " + o.error);
    }
  }
  store.finish_run(run_id);
  sum.store_s = store.busy_seconds();
  sum.wall_s = since(t_run);
  return sum;
}

}  // namespace cohort
