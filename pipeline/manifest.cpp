#include "pipeline/manifest.hpp"

#include "pipeline/c3d.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <functional>
#include <regex>
#include <set>
#include <sstream>
#include <toml++/toml.h>

#include "pipeline/c3d.hpp"
#include "pipeline/sha256.hpp"

namespace cohort {

namespace fs = std::filesystem;

static std::string join_lines(const std::vector<std::string>& v) {
  std::string s = std::to_string(v.size()) + (v.size() == 1 ? " problem" : " problems") + " in the manifest:";
  for (const auto& x : v) s += "\n  " + x;
  return s;
}

ManifestError::ManifestError(const std::string& file, std::vector<std::string> problems)
    : InputError(file, 0, join_lines(problems)), problems_(std::move(problems)) {}

const std::string& default_parameters_text() {
  static const std::string text =
#include "default_parameters.inc"
      ;
  return text;
}

const std::vector<std::string>& all_stages() {
  static const std::vector<std::string> s{"scale", "ik", "id", "so", "cmc", "emg"};
  return s;
}
const std::vector<std::string>& available_stages() {
  static const std::vector<std::string> s{"scale", "ik", "id", "so", "cmc", "emg"};
  return s;
}

const SubjectSpec* Manifest::subject(const std::string& id) const {
  for (const auto& s : subjects)
    if (s.id == id) return &s;
  return nullptr;
}

bool Manifest::has_stage(const std::string& s) const { return std::find(stages.begin(), stages.end(), s) != stages.end(); }

// ---- parameter values ----------------------------------------------------------------------

const ParameterSet::Value& ParameterSet::get(const std::string& section, const std::string& key) const {
  const auto s = values_.find(section);
  if (s != values_.end()) {
    const auto k = s->second.find(key);
    if (k != s->second.end()) return k->second;
  }
  throw std::logic_error("parameter " + section + "." + key + " is not in the default set");  // our bug
}
double ParameterSet::number(const std::string& s, const std::string& k) const { return get(s, k).number; }
bool ParameterSet::boolean(const std::string& s, const std::string& k) const { return get(s, k).boolean; }
std::string ParameterSet::string(const std::string& s, const std::string& k) const { return get(s, k).string; }
std::vector<std::string> ParameterSet::strings(const std::string& s, const std::string& k) const {
  return get(s, k).strings;
}
std::map<std::string, std::vector<std::string>> ParameterSet::mapping(const std::string& s, const std::string& k) const {
  return get(s, k).map;
}
std::string ParameterSet::path(const std::string& s, const std::string& k) const {
  const std::string v = string(s, k);
  if (v.empty()) return v;
  return fs::path(v).is_absolute() ? v : (fs::path(folder_) / v).lexically_normal().string();
}

// ---- loading ---------------------------------------------------------------------------------

class ManifestLoader {
 public:
  explicit ManifestLoader(const std::string& path) : path_(path) {}

  Manifest load() {
    Manifest m;
    m.path = path_;
    m.folder = fs::path(path_).parent_path().string();
    if (m.folder.empty()) m.folder = ".";
    if (!fs::exists(path_)) throw ManifestError(path_, {path_ + ": the manifest file does not exist"});
    m.sha256 = sha256_file(path_);
    toml::table root;
    try {
      root = toml::parse_file(path_);
    } catch (const toml::parse_error& e) {
      throw ManifestError(path_, {fmt::format("{}:{}: {}", path_, e.source().begin.line, e.description())});
    }
    folder_ = m.folder;
    check_keys(root, {"experiment", "parameters", "subject", "trial", "trials"}, "");
    const toml::table* exp = root["experiment"].as_table();
    if (!exp) {
      problem(0, "experiment", "missing [experiment] table");
    } else {
      check_keys(*exp, {"name", "model", "parameters", "output", "stages"}, "experiment.");
      m.name = str(*exp, "name", "experiment.name", false);
      m.model = file(*exp, "model", "experiment.model", true);
      m.output = str(*exp, "output", "experiment.output", false);
      m.output = (fs::path(m.folder) / (m.output.empty() ? "out" : m.output)).lexically_normal().string();
      if (m.name.empty()) m.name = fs::path(m.folder).filename().string();
      read_stages(*exp, m);
    }
    read_parameters(root, exp, m);
    // default stages: static optimization only when the parameter set gives it its reserve and
    // residual actuators, a file or the automatic ones (a floating-base model has no solution
    // without them)
    if (default_stages_ && problems_.empty() && m.parameters.string("so", "force_set").empty() &&
        !m.parameters.boolean("so", "automatic_reserves"))
      m.stages.erase(std::remove(m.stages.begin(), m.stages.end(), "so"), m.stages.end());
    read_subjects(root, m);
    if (m.has_stage("scale") && !default_stages_) check_scaling(m);
    read_trials(root, m);
    read_patterns(root, m);
    check_trials(m);
    if (!problems_.empty()) throw ManifestError(path_, problems_);
    return m;
  }

 private:
  std::string path_, folder_;
  std::vector<std::string> problems_;
  bool default_stages_ = false;

  void problem(int line, const std::string& key, const std::string& what) {
    problems_.push_back(line > 0 ? fmt::format("{}:{}: {}: {}", path_, line, key, what)
                                 : fmt::format("{}: {}: {}", path_, key, what));
  }
  static int line_of(const toml::node& n) { return static_cast<int>(n.source().begin.line); }

  void check_keys(const toml::table& t, std::initializer_list<const char*> allowed, const std::string& prefix) {
    for (const auto& [k, v] : t) {
      bool ok = false;
      for (const char* a : allowed) ok = ok || k.str() == a;
      if (!ok) {
        std::string list;
        for (const char* a : allowed) list += (list.empty() ? "" : ", ") + std::string(a);
        problem(line_of(v), prefix + std::string(k.str()), "unknown key (expected one of: " + list + ")");
      }
    }
  }

  std::string str(const toml::table& t, const char* key, const std::string& full, bool required) {
    const toml::node* n = t.get(key);
    if (!n) {
      if (required) problem(line_of(t), full, "missing");
      return "";
    }
    if (!n->is_string()) {
      problem(line_of(*n), full, "expected a string");
      return "";
    }
    return std::string(*n->value<std::string>());
  }

  std::string resolve(const std::string& rel) const {
    if (rel.empty()) return rel;
    return fs::path(rel).is_absolute() ? rel : (fs::path(folder_) / rel).lexically_normal().string();
  }

  // a file key: resolved, and it must exist
  std::string file(const toml::table& t, const char* key, const std::string& full, bool required) {
    const std::string rel = str(t, key, full, required);
    if (rel.empty()) return "";
    const std::string p = resolve(rel);
    if (!fs::exists(p)) problem(line_of(*t.get(key)), full, "file '" + p + "' does not exist");
    return p;
  }

  double num(const toml::table& t, const char* key, const std::string& full) {
    const toml::node* n = t.get(key);
    if (!n) return std::numeric_limits<double>::quiet_NaN();
    if (auto v = n->value<double>()) return *v;
    problem(line_of(*n), full, "expected a number");
    return std::numeric_limits<double>::quiet_NaN();
  }

  void read_stages(const toml::table& exp, Manifest& m) {
    const toml::node* n = exp.get("stages");
    if (!n) {
      // every stage the inputs allow: scale is then done for the subjects that can be scaled
      // (CMC, the slow one, runs when the manifest names it)
      m.stages = available_stages();
      m.stages.erase(std::remove(m.stages.begin(), m.stages.end(), "cmc"), m.stages.end());
      default_stages_ = true;
      return;
    }
    const toml::array* a = n->as_array();
    if (!a) {
      problem(line_of(*n), "experiment.stages", "expected an array of stage names");
      return;
    }
    std::set<std::string> asked;
    for (const auto& e : *a) {
      const auto s = e.value<std::string>();
      if (!s) {
        problem(line_of(e), "experiment.stages", "expected stage names (strings)");
        continue;
      }
      const auto& all = all_stages();
      const auto& avail = available_stages();
      if (std::find(all.begin(), all.end(), *s) == all.end())
        problem(line_of(e), "experiment.stages", "unknown stage '" + *s + "' (stages: scale, ik, id, so, cmc, emg)");
      else if (std::find(avail.begin(), avail.end(), *s) == avail.end())
        problem(line_of(e), "experiment.stages",
                "stage '" + *s + "' does not exist yet in cohort " COHORT_VERSION " (available: scale, ik, id, so, cmc, emg)");
      else
        asked.insert(*s);
    }
    for (const auto& s : all_stages())
      if (asked.count(s)) m.stages.push_back(s);
    if (m.has_stage("id") && !m.has_stage("ik"))
      problem(line_of(*n), "experiment.stages", "stage 'id' needs the coordinates of stage 'ik'");
    if (m.has_stage("so") && !m.has_stage("ik"))
      problem(line_of(*n), "experiment.stages", "stage 'so' needs the coordinates of stage 'ik'");
    if (m.has_stage("cmc") && !m.has_stage("ik"))
      problem(line_of(*n), "experiment.stages", "stage 'cmc' needs the coordinates of stage 'ik'");
    if (m.has_stage("emg") && !m.has_stage("so"))
      problem(line_of(*n), "experiment.stages", "stage 'emg' needs the activations of stage 'so'");
  }

  // defaults <- parameter file <- [parameters.*]; every key must exist in the defaults
  void merge(const toml::table& defaults, const toml::table& over, const std::string& file, toml::table& into) {
    for (const auto& [sec, v] : over) {
      const std::string s(sec.str());
      const toml::table* dsec = defaults[s].as_table();
      const toml::table* osec = v.as_table();
      if (!dsec) {
        problems_.push_back(fmt::format("{}:{}: parameters.{}: unknown section", file, line_of(v), s));
        continue;
      }
      if (!osec) {
        problems_.push_back(fmt::format("{}:{}: parameters.{}: expected a table", file, line_of(v), s));
        continue;
      }
      for (const auto& [key, val] : *osec) {
        const std::string k(key.str());
        const toml::node* d = dsec->get(k);
        if (!d) {
          problems_.push_back(fmt::format("{}:{}: parameters.{}.{}: unknown key", file, line_of(val), s, k));
          continue;
        }
        if (d->is_table()) {
          // a mapping: name = [names...]
          const toml::table* t = val.as_table();
          bool ok = t != nullptr;
          if (t)
            for (const auto& [mk, mv] : *t) {
              const toml::array* a = mv.as_array();
              bool strings = a && !a->empty();
              if (a)
                for (const auto& e : *a) strings = strings && e.is_string();
              if (!strings) {
                problems_.push_back(fmt::format("{}:{}: parameters.{}.{}.{}: expected an array of names", file,
                                                line_of(mv), s, k, mk.str()));
                ok = false;
              }
            }
          else
            problems_.push_back(fmt::format("{}:{}: parameters.{}.{}: expected a table of name = [names]", file,
                                            line_of(val), s, k));
          if (ok) into[s].as_table()->insert_or_assign(k, val);
          continue;
        }
        const bool same = d->type() == val.type() || (d->is_number() && val.is_number());
        if (!same) {
          problems_.push_back(fmt::format("{}:{}: parameters.{}.{}: expected a {}", file, line_of(val), s, k,
                                          d->is_number() ? "number" : d->is_boolean() ? "boolean" : d->is_string() ? "string" : "array of strings"));
          continue;
        }
        into[s].as_table()->insert_or_assign(k, val);
      }
    }
  }

  void read_parameters(const toml::table& root, const toml::table* exp, Manifest& m) {
    const toml::table defaults = toml::parse(std::string_view(default_parameters_text()), std::string_view("config/default.toml"));
    toml::table eff = defaults;
    if (exp) {
      const std::string pf = file(*exp, "parameters", "experiment.parameters", false);
      if (!pf.empty() && fs::exists(pf)) {
        try {
          const toml::table t = toml::parse_file(pf);
          merge(defaults, t, pf, eff);
        } catch (const toml::parse_error& e) {
          problems_.push_back(fmt::format("{}:{}: {}", pf, e.source().begin.line, e.description()));
        }
      }
    }
    if (const toml::node* p = root.get("parameters")) {
      if (const toml::table* t = p->as_table()) merge(defaults, *t, path_, eff);
      else problem(line_of(*p), "parameters", "expected tables [parameters.<section>]");
    }
    // typed values, and the canonical text with the digests of the files the set names
    ParameterSet& ps = m.parameters;
    ps.folder_ = m.folder;
    std::ostringstream text;
    for (const auto& [sec, v] : eff) {
      text << "[" << sec.str() << "]\n";
      for (const auto& [key, val] : *v.as_table()) {
        ParameterSet::Value pv;
        if (auto d = val.value<double>(); d && val.is_number()) {
          pv.kind = ParameterSet::Value::Kind::Number;
          pv.number = *d;
          text << key.str() << " = " << fmt::format("{}", *d) << "\n";
        } else if (auto b = val.value<bool>()) {
          pv.kind = ParameterSet::Value::Kind::Boolean;
          pv.boolean = *b;
          text << key.str() << " = " << (*b ? "true" : "false") << "\n";
        } else if (auto s = val.value<std::string>()) {
          pv.kind = ParameterSet::Value::Kind::String;
          pv.string = *s;
          text << key.str() << " = \"" << *s << "\"\n";
          // a named file: its content is part of the set
          if (!s->empty() && (std::string(key.str()).find("task_set") != std::string::npos ||
                              std::string(key.str()).find("file") != std::string::npos ||
                              std::string(key.str()) == "setup" || std::string(key.str()) == "force_set")) {
            const std::string p = resolve(*s);
            if (!fs::exists(p))
              problems_.push_back(fmt::format("{}: parameters.{}.{}: file '{}' does not exist", path_, sec.str(),
                                              key.str(), p));
            else
              text << "# sha256(" << *s << ") = " << sha256_file(p) << "\n";
          }
        } else if (const toml::table* t = val.as_table()) {
          pv.kind = ParameterSet::Value::Kind::Map;
          text << key.str() << " = {";
          bool first = true;
          for (const auto& [mk, mv] : *t) {
            std::vector<std::string>& names = pv.map[std::string(mk.str())];
            if (const toml::array* a = mv.as_array())
              for (const auto& e : *a)
                if (auto es = e.value<std::string>()) names.push_back(*es);
            text << (first ? " " : ", ") << mk.str() << " = [";
            for (std::size_t i = 0; i < names.size(); ++i) text << (i ? ", " : "") << "\"" << names[i] << "\"";
            text << "]";
            first = false;
          }
          text << (first ? "}" : " }") << "\n";
        } else if (const toml::array* a = val.as_array()) {
          pv.kind = ParameterSet::Value::Kind::Strings;
          text << key.str() << " = [";
          for (std::size_t i = 0; i < a->size(); ++i) {
            const auto e = (*a)[i].value<std::string>();
            pv.strings.push_back(e ? *e : "");
            text << (i ? ", " : "") << "\"" << pv.strings.back() << "\"";
          }
          text << "]\n";
        }
        ps.values_[std::string(sec.str())][std::string(key.str())] = pv;
      }
      text << "\n";
    }
    ps.text_ = text.str();
    ps.sha256_ = sha256(ps.text_);
    // value checks
    if (problems_.empty()) {
      if (!(ps.number("ik", "accuracy") > 0)) problems_.push_back(path_ + ": parameters.ik.accuracy: must be positive");
      if (ps.number("ik", "max_iterations") < 1)
        problems_.push_back(path_ + ": parameters.ik.max_iterations: must be at least 1");
      if (const double f = ps.number("scale", "model_mass_fraction"); !(f > 0 && f <= 1))
        problems_.push_back(path_ + ": parameters.scale.model_mass_fraction: must be in (0, 1]");
      if (!(ps.number("ik", "outlier_tolerance_m") > 0) || !(ps.number("ik", "max_gap_s") > 0))
        problems_.push_back(path_ + ": parameters.ik.outlier_tolerance_m and max_gap_s: must be positive");
      if (const std::string r = ps.string("c3d", "rotation"); !r.empty()) {
        try {
          rotation_from_text(r, "parameters.c3d.rotation");
        } catch (const InputError& e) {
          problems_.push_back(path_ + ": parameters.c3d.rotation: " + e.detail());
        }
      }
      if (!(ps.number("cmc", "closed_loop_frequency_rad_s") > 0) || !(ps.number("cmc", "time_budget_s") > 0))
        problems_.push_back(path_ + ": parameters.cmc.closed_loop_frequency_rad_s, time_budget_s: must be positive");
      if (const std::string f = ps.string("cmc", "fast_target_solver"); f != "opensim_ipopt" && f != "exact")
        problems_.push_back(path_ + ": parameters.cmc.fast_target_solver: expected \"opensim_ipopt\" or \"exact\", got \"" +
                            f + "\"");
      if (!(ps.number("cmc", "time_window_s") >= 0))
        problems_.push_back(path_ + ": parameters.cmc.time_window_s: must be positive, or 0 for the muscles' activation time");
      if (!(ps.number("so", "reserve_share_target") > 0 && ps.number("so", "reserve_share_target") < 1))
        problems_.push_back(path_ + ": parameters.so.reserve_share_target: must lie in (0, 1)");
      if (!(ps.number("ik", "min_marker_fraction") > 0 && ps.number("ik", "min_marker_fraction") <= 1))
        problems_.push_back(path_ + ": parameters.ik.min_marker_fraction: must lie in (0, 1]");
      if (!(ps.number("scale", "min_pair_m") > 0))
        problems_.push_back(path_ + ": parameters.scale.min_pair_m: must be positive");
      if (!(ps.number("c3d", "force_threshold_n") >= 0))
        problems_.push_back(path_ + ": parameters.c3d.force_threshold_n: must be >= 0");
      if (const std::string c = ps.string("filter", "cutoff"); c != "residual" && c != "fixed")
        problems_.push_back(path_ + ": parameters.filter.cutoff: must be \"residual\" or \"fixed\", not \"" + c + "\"");
      if (!(ps.number("filter", "min_cutoff_hz") > 0 && ps.number("filter", "max_cutoff_hz") > ps.number("filter", "min_cutoff_hz")))
        problems_.push_back(path_ + ": parameters.filter.min_cutoff_hz, max_cutoff_hz: must satisfy 0 < min < max");
      for (const char* k : {"bandpass_low_hz", "bandpass_high_hz", "envelope_cutoff_hz"})
        if (!(ps.number("emg", k) > 0)) problems_.push_back(path_ + ": parameters.emg." + k + ": must be positive");
      if (!(ps.number("emg", "bandpass_high_hz") > ps.number("emg", "bandpass_low_hz")))
        problems_.push_back(path_ + ": parameters.emg.bandpass_high_hz: must be above bandpass_low_hz");
      if (!(ps.number("emg", "delay_s") >= 0) || !(ps.number("emg", "max_delay_s") >= 0))
        problems_.push_back(path_ + ": parameters.emg.delay_s and max_delay_s: must be >= 0");
      if (const double th = ps.number("emg", "onset_threshold"); !(th > 0 && th < 1))
        problems_.push_back(path_ + ": parameters.emg.onset_threshold: must be in (0, 1)");
      if (ps.number("so", "step_interval") < 1)
        problems_.push_back(path_ + ": parameters.so.step_interval: must be at least 1");
      if (!(ps.number("so", "activation_exponent") >= 1))
        problems_.push_back(path_ + ": parameters.so.activation_exponent: must be at least 1");
      if (!(ps.number("so", "convergence_criterion") >= 0))
        problems_.push_back(path_ + ": parameters.so.convergence_criterion: must be >= 0 (0: the exact optimum)");
    }
  }

  void read_subjects(const toml::table& root, Manifest& m) {
    const toml::node* n = root.get("subject");
    if (!n) return;
    const toml::array* a = n->as_array();
    if (!a || !a->is_array_of_tables()) {
      problem(line_of(*n), "subject", "expected [[subject]] tables");
      return;
    }
    std::set<std::string> seen;
    for (const auto& e : *a) {
      const toml::table& t = *e.as_table();
      check_keys(t, {"id", "mass_kg", "height_m", "static", "scale_setup", "model", "emg_mvc"}, "subject.");
      SubjectSpec s;
      s.line = line_of(t);
      s.id = str(t, "id", "subject.id", true);
      s.mass_kg = num(t, "mass_kg", "subject.mass_kg");
      s.height_m = num(t, "height_m", "subject.height_m");
      s.static_trial = file(t, "static", "subject.static", false);
      s.emg_mvc = file(t, "emg_mvc", "subject.emg_mvc", false);
      s.scale_setup = file(t, "scale_setup", "subject.scale_setup", false);
      s.model = file(t, "model", "subject.model", false);
      if (!s.id.empty() && !seen.insert(s.id).second) problem(s.line, "subject.id", "a second subject '" + s.id + "'");
      if (!std::isnan(s.mass_kg) && !(s.mass_kg > 0)) problem(s.line, "subject.mass_kg", "must be positive");
      m.subjects.push_back(s);
    }
  }

  // stage 'scale' asked explicitly: every subject without a scaled model needs a static
  // trial, a mass and a ScaleTool setup (its own, parameters.scale.setup, or the automatic one)
  void check_scaling(const Manifest& m) {
    const bool shared = !m.parameters.string("scale", "setup").empty();
    for (const auto& s : m.subjects) {
      if (!s.model.empty()) continue;
      if (s.static_trial.empty()) problem(s.line, "subject " + s.id, "has no static trial (needed by stage 'scale') and no scaled model");
      if (std::isnan(s.mass_kg)) problem(s.line, "subject " + s.id, "has no mass_kg (needed by stage 'scale')");
      if (s.scale_setup.empty() && !shared && !m.parameters.boolean("scale", "automatic"))
        problem(s.line, "subject " + s.id,
                "has no scale_setup, parameters.scale.setup is empty and parameters.scale.automatic is false (stage "
                "'scale' needs one of them)");
    }
  }

  TrialSpec read_trial_fields(const toml::table& t, const std::string& prefix, bool pattern) {
    TrialSpec tr;
    tr.line = line_of(t);
    auto f = [&](const char* key) { return pattern ? str(t, key, prefix + key, false) : file(t, key, prefix + key, false); };
    tr.markers = f("markers");
    tr.external_loads = f("external_loads");
    tr.emg = f("emg");
    if (const toml::node* tn = t.get("time")) {
      const toml::array* a = tn->as_array();
      const auto text = tn->value<std::string>();
      if (text && text->rfind("event:", 0) == 0 && text->size() > 6) {
        // the trial's time range from the events of its .c3d (resolved when the trial runs)
        tr.time_event = text->substr(6);
        if (!is_c3d_path(tr.markers))
          problem(line_of(*tn), prefix + "time", "an event time range needs the markers in a .c3d file");
      } else if (!a || a->size() != 2 || !(*a)[0].is_number() || !(*a)[1].is_number()) {
        problem(line_of(*tn), prefix + "time",
                "expected [start, end] in seconds, or \"event:LABEL\" / \"event:LABEL:CONTEXT\" (the markers' C3D events)");
      } else {
        const double t0 = *(*a)[0].value<double>(), t1 = *(*a)[1].value<double>();
        if (t0 > t1) problem(line_of(*tn), prefix + "time", "starts after it ends");
        tr.time = std::make_pair(t0, t1);
      }
    }
    if (const toml::node* cn = t.get("condition")) {
      if (const toml::table* ct = cn->as_table()) {
        for (const auto& [k, v] : *ct) {
          if (auto s = v.value<std::string>()) tr.condition[std::string(k.str())] = *s;
          else if (auto d = v.value<double>()) tr.condition[std::string(k.str())] = fmt::format("{}", *d);
          else problem(line_of(v), prefix + "condition." + std::string(k.str()), "expected a string or number");
        }
      } else {
        problem(line_of(*cn), prefix + "condition", "expected a table of labels, e.g. { device = \"midair\" }");
      }
    }
    return tr;
  }

  void read_trials(const toml::table& root, Manifest& m) {
    const toml::node* n = root.get("trial");
    if (!n) return;
    const toml::array* a = n->as_array();
    if (!a || !a->is_array_of_tables()) {
      problem(line_of(*n), "trial", "expected [[trial]] tables");
      return;
    }
    for (const auto& e : *a) {
      const toml::table& t = *e.as_table();
      check_keys(t, {"subject", "id", "markers", "external_loads", "emg", "time", "condition"}, "trial.");
      TrialSpec tr = read_trial_fields(t, "trial.", false);
      tr.subject = str(t, "subject", "trial.subject", true);
      tr.id = str(t, "id", "trial.id", true);
      m.trials.push_back(tr);
    }
  }

  // [[trials]]: one trial per file matching the markers pattern
  void read_patterns(const toml::table& root, Manifest& m) {
    const toml::node* n = root.get("trials");
    if (!n) return;
    const toml::array* a = n->as_array();
    if (!a || !a->is_array_of_tables()) {
      problem(line_of(*n), "trials", "expected [[trials]] tables");
      return;
    }
    for (const auto& e : *a) {
      const toml::table& t = *e.as_table();
      check_keys(t, {"markers", "external_loads", "emg", "time", "condition"}, "trials.");
      const TrialSpec tmpl = read_trial_fields(t, "trials.", true);
      if (tmpl.markers.find("{trial}") == std::string::npos) {
        problem(tmpl.line, "trials.markers", "a pattern needs {trial} (and usually {subject}) in its path");
        continue;
      }
      int found = 0;
      for (const auto& [subject, trial] : match_pattern(tmpl.markers)) {
        auto subst = [&](std::string s) {
          for (const auto& [ph, val] : {std::pair<std::string, std::string>{"{subject}", subject}, {"{trial}", trial}}) {
            for (auto p = s.find(ph); p != std::string::npos; p = s.find(ph)) s.replace(p, ph.size(), val);
          }
          return s;
        };
        TrialSpec tr = tmpl;
        tr.subject = subject;
        tr.id = trial;
        tr.markers = resolve(subst(tmpl.markers));
        for (auto* f : {&tr.external_loads, &tr.emg}) {
          if (f->empty()) continue;
          *f = resolve(subst(*f));
          if (!fs::exists(*f)) {
            problem(tmpl.line, "trials", "trial " + tr.key() + ": file '" + *f + "' does not exist");
          }
        }
        for (auto& [k, v] : tr.condition) v = subst(v);
        m.trials.push_back(tr);
        ++found;
      }
      if (found == 0) problem(tmpl.line, "trials.markers", "the pattern '" + tmpl.markers + "' matches no file");
    }
  }

  // walks the folder tree along the pattern's components; {subject}, {trial} and * match
  // within one component
  std::vector<std::pair<std::string, std::string>> match_pattern(const std::string& pattern) const {
    std::vector<std::string> comps;
    for (const auto& c : fs::path(pattern)) comps.push_back(c.string());
    std::vector<std::pair<std::string, std::string>> out;
    std::function<void(const fs::path&, std::size_t, std::string, std::string)> walk =
        [&](const fs::path& dir, std::size_t i, std::string subject, std::string trial) {
          if (i == comps.size()) {
            if (fs::is_regular_file(dir)) out.emplace_back(subject, trial);
            return;
          }
          const std::string& c = comps[i];
          if (c.find('{') == std::string::npos && c.find('*') == std::string::npos) {
            const fs::path next = i == 0 && fs::path(pattern).is_absolute() ? fs::path(c) : dir / c;
            if (fs::exists(next)) walk(next, i + 1, subject, trial);
            return;
          }
          // a regular expression for this component, capturing the placeholders
          std::string re;
          std::vector<std::string> names;
          for (std::size_t k = 0; k < c.size();) {
            if (c.compare(k, 9, "{subject}") == 0) {
              re += "([^/]+?)";
              names.push_back("subject");
              k += 9;
            } else if (c.compare(k, 7, "{trial}") == 0) {
              re += "([^/]+?)";
              names.push_back("trial");
              k += 7;
            } else if (c[k] == '*') {
              re += "[^/]*";
              ++k;
            } else {
              if (std::string("\\^$.|?+()[]{}").find(c[k]) != std::string::npos) re += '\\';
              re += c[k++];
            }
          }
          const std::regex rx(re);
          if (!fs::is_directory(dir)) return;
          std::vector<fs::path> entries;
          for (const auto& e : fs::directory_iterator(dir)) entries.push_back(e.path());
          std::sort(entries.begin(), entries.end());
          for (const auto& e : entries) {
            std::smatch mm;
            const std::string name = e.filename().string();
            if (!std::regex_match(name, mm, rx)) continue;
            std::string s2 = subject, t2 = trial;
            bool consistent = true;
            for (std::size_t g = 0; g < names.size(); ++g) {
              std::string& slot = names[g] == "subject" ? s2 : t2;
              if (!slot.empty() && slot != mm[g + 1].str()) consistent = false;
              slot = mm[g + 1].str();
            }
            if (consistent) walk(e, i + 1, s2, t2);
          }
        };
    walk(fs::path(folder_), 0, "", "");
    return out;
  }

  void check_trials(Manifest& m) {
    std::set<std::string> seen;
    for (const auto& t : m.trials) {
      if (t.subject.empty() || t.id.empty()) continue;
      if (!m.subject(t.subject))
        problem(t.line, "trial " + t.key(), "subject '" + t.subject + "' is not defined by a [[subject]] table");
      if (!seen.insert(t.key()).second) problem(t.line, "trial " + t.key(), "a second trial with this subject and id");
      if (t.markers.empty() && m.has_stage("ik")) problem(t.line, "trial " + t.key(), "has no markers file (needed by stage 'ik')");
    }
    if (m.trials.empty()) problem(0, "trial", "the manifest lists no trial ([[trial]] or [[trials]])");
  }
};

Manifest load_manifest(const std::string& path) { return ManifestLoader(path).load(); }

}  // namespace cohort
