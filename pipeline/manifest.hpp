#pragma once
// The experiment manifest (DESIGN.md §4b) and the shared parameter set (config/default.toml,
// the manifest's parameter file, its [parameters.*] overrides). Loading validates the whole
// manifest and reports every problem at once, each with its file, line and key.
#include <limits>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "model/error.hpp"

namespace cohort {

/// Every problem of a manifest, one per line ("file:line: key: what").
class ManifestError : public InputError {
 public:
  explicit ManifestError(const std::string& file, std::vector<std::string> problems);
  const std::vector<std::string>& problems() const { return problems_; }

 private:
  std::vector<std::string> problems_;
};

/// The effective parameter set: defaults, the parameter file, the manifest's overrides.
class ParameterSet {
 public:
  /// Canonical TOML text of the effective set (sorted keys), with the SHA-256 of every file
  /// it names appended as comments, so a changed task-set file makes a new set.
  const std::string& text() const { return text_; }
  const std::string& sha256() const { return sha256_; }
  double number(const std::string& section, const std::string& key) const;
  bool boolean(const std::string& section, const std::string& key) const;
  std::string string(const std::string& section, const std::string& key) const;
  std::vector<std::string> strings(const std::string& section, const std::string& key) const;
  /// A table of names to lists of names (a key whose default is an inline table, such as
  /// emg.channels): every entry the defaults and overrides give, sorted by name.
  std::map<std::string, std::vector<std::string>> mapping(const std::string& section, const std::string& key) const;
  /// A path key resolved against the manifest's folder ("" stays "").
  std::string path(const std::string& section, const std::string& key) const;

 private:
  friend class ManifestLoader;
  struct Value {
    enum class Kind { Number, Boolean, String, Strings, Map } kind = Kind::Number;
    double number = 0;
    bool boolean = false;
    std::string string;
    std::vector<std::string> strings;
    std::map<std::string, std::vector<std::string>> map;
  };
  const Value& get(const std::string& section, const std::string& key) const;
  std::map<std::string, std::map<std::string, Value>> values_;
  std::string folder_, text_, sha256_;
};

/// The default parameter set (config/default.toml, built into the program).
const std::string& default_parameters_text();

struct SubjectSpec {
  std::string id;
  double mass_kg = std::numeric_limits<double>::quiet_NaN();
  double height_m = std::numeric_limits<double>::quiet_NaN();
  std::string static_trial;  ///< resolved path, "" when absent
  std::string scale_setup;   ///< resolved path
  std::string model;         ///< an already scaled model (resolved), "" when absent
  std::string emg_mvc;       ///< an MVC trial's EMG (resolved): the EMG normaliser; "" = the subject's peak
  int line = 0;
};

struct TrialSpec {
  std::string subject;
  std::string id;
  std::string markers;         ///< resolved paths ("" when absent)
  std::string external_loads;
  std::string emg;
  std::optional<std::pair<double, double>> time;
  /// "LABEL" or "LABEL:CONTEXT" when the time range is the first pair of consecutive such
  /// events of the markers' .c3d (manifest time = "event:..."); "" otherwise
  std::string time_event;
  std::map<std::string, std::string> condition;
  int line = 0;
  std::string key() const { return subject + "/" + id; }
};

struct Manifest {
  std::string path;    ///< the manifest file
  std::string folder;  ///< its folder (every path is relative to it)
  std::string sha256;  ///< of the manifest file's bytes
  std::string name;
  std::string model;   ///< the generic model (resolved)
  std::string output;  ///< output folder (resolved)
  std::vector<std::string> stages;  ///< in chain order
  std::vector<SubjectSpec> subjects;
  std::vector<TrialSpec> trials;    ///< listed trials then pattern matches, in order
  ParameterSet parameters;

  const SubjectSpec* subject(const std::string& id) const;
  bool has_stage(const std::string& s) const;
};

/// Every stage name of the chain, and those this version runs.
const std::vector<std::string>& all_stages();
const std::vector<std::string>& available_stages();

/// Reads and validates a manifest; throws ManifestError listing every problem.
Manifest load_manifest(const std::string& path);

}  // namespace cohort
