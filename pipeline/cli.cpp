#include "pipeline/cli.hpp"

#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include <chrono>
#include <cmath>
#include <iostream>
#include <map>
#include <sstream>
#include <cstdio>
#include <map>

#include "model/error.hpp"
#include "model/osim_reader.hpp"
#include "pipeline/batch.hpp"
#include "pipeline/convert.hpp"
#include "pipeline/manifest.hpp"
#include "pipeline/merge.hpp"
#include "pipeline/slurm.hpp"
#include "pipeline/run_tool.hpp"
#include "pipeline/stats.hpp"
#include "pipeline/compare.hpp"
#include "pipeline/report.hpp"
#include "pipeline/sto.hpp"
#include "pipeline/store.hpp"
#include "pipeline/synth.hpp"

#include <filesystem>
#include <unistd.h>

namespace cohort {

namespace {

std::string range_text(const Coordinate& c) {
  const bool deg = c.motion == MotionType::Rotational;
  const double k = deg ? 180.0 / M_PI : 1.0;
  return fmt::format("[{:.4g}, {:.4g}] {}", c.range_min * k, c.range_max * k, deg ? "deg" : "m");
}

}  // namespace

int inspect_model(const char* path, std::ostream& out, std::ostream& err) {
  std::vector<std::string> warnings;
  ReadOptions opt;
  opt.warnings = &warnings;
  Model m;
  try {
    m = read_osim(path, opt);
  } catch (const InputError& e) {
    err << "cohort inspect: " << e.what() << "\n";
    return 2;
  }
  for (const auto& w : warnings) err << "warning: " << w << "\n";
  int muscles = 0;
  for (const auto& f : m.forces) muscles += f.category == Force::Category::Muscle;
  out << fmt::format("model {} ({}; file version {})\n", m.name, m.file, m.file_version);
  out << fmt::format("gravity {} {} {} m/s^2; total mass {:.4f} kg\n", m.gravity.x(), m.gravity.y(),
                     m.gravity.z(), m.total_mass());
  out << fmt::format("counts: bodies {} joints {} coordinates {} markers {} muscles {} forces {} constraints {}\n",
                     m.nbodies() - 1, m.nbodies() - 1, m.nq(), m.markers.size(), muscles,
                     m.forces.size(), m.couplers.size() + m.point_constraints.size());
  out << fmt::format("\nbodies ({}):\n", m.nbodies() - 1);
  for (int b = 1; b < m.nbodies(); ++b) {
    const Body& body = m.bodies[b];
    out << fmt::format("  {:<24} mass {:>9.4f} kg  com [{:.4f} {:.4f} {:.4f}]  parent {}\n", body.name,
                       body.mass, body.com.x(), body.com.y(), body.com.z(), m.bodies[body.parent].name);
  }
  out << fmt::format("\njoints ({}):\n", m.nbodies() - 1);
  for (int b = 1; b < m.nbodies(); ++b) {
    const Joint& j = m.joints[b];
    std::string coords;
    for (int k : j.coordinates) coords += (coords.empty() ? "" : " ") + m.coordinates[k].name;
    out << fmt::format("  {:<24} {:<20} {} -> {}  [{}]\n", j.name, j.type, m.bodies[j.parent].name,
                       m.bodies[b].name, coords);
  }
  out << fmt::format("\ncoordinates ({}):\n", m.nq());
  for (const auto& c : m.coordinates) {
    std::string flags;
    if (c.clamped) flags += " clamped";
    if (c.locked) flags += " locked";
    if (c.prescribed) flags += " prescribed";
    const bool deg = c.motion == MotionType::Rotational;
    out << fmt::format("  {:<24} {:<13} default {:.4g} {}  range {}{}\n", c.name, to_string(c.motion),
                       c.default_value * (deg ? 180.0 / M_PI : 1.0), deg ? "deg" : "m", range_text(c), flags);
  }
  out << fmt::format("\nmarkers ({}):\n", m.markers.size());
  for (const auto& mk : m.markers)
    out << fmt::format("  {:<24} on {:<20} [{:.4f} {:.4f} {:.4f}]{}\n", mk.name, m.bodies[mk.body].name,
                       mk.location.x(), mk.location.y(), mk.location.z(), mk.fixed ? " fixed" : "");
  out << fmt::format("\nforces ({}):\n", m.forces.size());
  for (const auto& f : m.forces) {
    std::string what;
    if (f.category == Force::Category::Muscle)
      what = fmt::format("Fmax {:.1f} N, l0 {:.4f} m, lts {:.4f} m, {} path points, {} wraps",
                         f.max_isometric_force, f.optimal_fiber_length, f.tendon_slack_length,
                         f.path.points.size(), f.path.wraps.size());
    else if (f.coordinate >= 0)
      what = fmt::format("on {}, optimal force {}", m.coordinates[f.coordinate].name, f.optimal_force);
    else if (f.body >= 0)
      what = fmt::format("on {}, optimal force {}", m.bodies[f.body].name, f.optimal_force);
    out << fmt::format("  {:<24} {:<30} {}{}\n", f.name, f.type, what, f.enabled ? "" : " (disabled)");
  }
  out << fmt::format("\nconstraints ({}):\n", m.couplers.size() + m.point_constraints.size());
  for (const auto& c : m.couplers)
    out << fmt::format("  {:<24} CoordinateCouplerConstraint {} = f({})\n", c.name,
                       m.coordinates[c.dependent].name, m.coordinates[c.independent[0]].name);
  for (const auto& c : m.point_constraints)
    out << fmt::format("  {:<24} PointConstraint {} - {}\n", c.name, m.bodies[c.body1].name,
                       m.bodies[c.body2].name);
  if (!m.wrap_objects.empty()) {
    out << fmt::format("\nwrap objects ({}):\n", m.wrap_objects.size());
    for (const auto& w : m.wrap_objects)
      out << fmt::format("  {:<24} {:<14} on {}\n", w.name, w.type, m.bodies[w.body].name);
  }
  return 0;
}

int run_cli(int argc, char** argv) {
  CLI::App app{"cohort: musculoskeletal simulation (scale, IK, ID, SO, CMC, EMG validation) over a whole "
               "motion-capture experiment, results in one SQLite database"};
  app.set_version_flag("--version", std::string("cohort ") + COHORT_VERSION);
  app.require_subcommand(1);

  std::string model_path;
  auto* inspect = app.add_subcommand("inspect", "what a model holds: bodies, joints, coordinates, markers, muscles, forces, constraints");
  inspect->add_option("MODEL", model_path, "an OpenSim model file (.osim)")->required();

  SynthOptions synth;
  synth.model = "datasets/models/upper_limb.osim";
  auto* synth_cmd = app.add_subcommand(
      "synth", "write the bundled example experiment (synthetic mid-air pointing by forward simulation) into a folder");
  synth_cmd->add_option("FOLDER", synth.folder, "where the experiment is written (its manifest.toml, data/, truth/)")
      ->required();
  synth_cmd->add_option("--model", synth.model, "the generic upper-limb model (default: datasets/models/upper_limb.osim)");
  synth_cmd->add_option("--seed", synth.seed, "random seed (default 1): the same seed writes the same files");
  synth_cmd->add_option("--subjects", synth.subjects, "number of subjects (default 4)");
  synth_cmd->add_option("--targets", synth.targets, "targets per subject, 1-4 (default 4); each in two devices");
  synth_cmd->add_option("--repetitions", synth.repetitions, "trials per target and device (default 1)");
  synth_cmd->add_option("--duration", synth.duration_s, "seconds per trial (default 1.6)");

  std::string setup_path;
  RunToolOptions rt;
  auto* run_tool_cmd = app.add_subcommand(
      "run-tool", "run one OpenSim setup file (ScaleTool, InverseKinematicsTool, InverseDynamicsTool, AnalyzeTool with StaticOptimization, CMCTool), like opensim-cmd run-tool");
  run_tool_cmd->add_option("SETUP", setup_path, "the setup file (.xml)")->required();
  run_tool_cmd->add_option("--out", rt.out_dir, "write every output into this folder instead of where the setup says");
  run_tool_cmd->add_option("--model", rt.model, "the model to use when the setup's <model_file/> is empty (or instead of it)");
  auto* opensim_flag = run_tool_cmd->add_flag("--opensim-ipopt", rt.opensim_ipopt,
                         "solve as OpenSim does, with its own Ipopt problem and settings (the default: static optimization "
                         "each frame, CMC's fast target each window; kept for earlier scripts)");
  run_tool_cmd
      ->add_flag("--exact-optimum", rt.exact_optimum,
                 "static optimization's frames and CMC's fast target at their exact optimum instead of where "
                 "OpenSim's Ipopt stops (OpenSim's results carry those stopping points)")
      ->excludes(opensim_flag);

  // the batch service (DESIGN.md §4)
  std::string manifest_path, db_arg, shard_arg;
  int workers = 0;
  auto* run_cmd = app.add_subcommand("run", "run every trial of a manifest that is not done yet");
  run_cmd->add_option("MANIFEST", manifest_path, "the experiment manifest (.toml)")->required();
  run_cmd->add_option("--workers", workers, "parallel workers (default: the number of cores)");
  run_cmd->add_option("--shard", shard_arg,
                      "I/N: run only this deterministic share of the subjects (0 <= I < N); 'auto' inside a Slurm array task");
  run_cmd->add_option("--db", db_arg, "the results database (default: <output>/results.db)");
  bool rerun_failed = false;
  std::vector<std::string> rerun_trials;
  auto* rerun_cmd = app.add_subcommand("rerun", "run again the trials that failed, or named trials");
  rerun_cmd->add_option("MANIFEST", manifest_path, "the experiment manifest (.toml)")->required();
  auto* f_opt = rerun_cmd->add_flag("--failed", rerun_failed, "every trial whose latest result failed");
  auto* t_opt = rerun_cmd->add_option("--trial", rerun_trials, "SUBJECT/TRIAL (repeatable)");
  f_opt->excludes(t_opt);
  rerun_cmd->add_option("--workers", workers, "parallel workers (default: the number of cores)");
  rerun_cmd->add_option("--db", db_arg, "the results database (default: <output>/results.db)");
  std::string target;
  auto* status_cmd = app.add_subcommand("status", "one line per trial: state, stage, reason");
  status_cmd->add_option("MANIFEST_OR_DB", target, "a manifest (.toml) or a results database")->required();
  status_cmd->add_option("--db", db_arg, "the results database of the manifest (default: <output>/results.db)");
  std::string by;
  bool csv = false;
  auto* stats_cmd = app.add_subcommand("stats", "quality (and EMG-validation) statistics of a results database");
  stats_cmd->add_option("DB", target, "the results database")->required();
  stats_cmd->add_option("--by", by, "group by muscle, subject, condition or trial");
  stats_cmd->add_flag("--csv", csv, "comma-separated output");
  std::string compare_key, outcome = "so_peak";
  bool pass_only = false;
  stats_cmd->add_option("--compare", compare_key,
                        "condition.KEY: compare the values of this trial condition (repeated measures over subjects: "
                        "mean/sd, paired differences with 95% CI, RM-ANOVA, Friedman, Holm)");
  stats_cmd->add_option("--outcome", outcome,
                        "with --compare: so_peak (default), so_mean, id_peak, emg_r, muscle_load, activation_load");
  stats_cmd->add_flag("--pass-only", pass_only, "leave out trials that fail any quality flag");
  std::string report_out;
  auto* report_cmd = app.add_subcommand("report", "a self-contained HTML report (plots as inline SVG) of a results database");
  report_cmd->add_option("DB", target, "the results database")->required();
  report_cmd->add_option("--out", report_out, "the folder to write the report into")->required();
  std::string sql;
  auto* query_cmd = app.add_subcommand("query", "a read-only SQL query on a results database");
  query_cmd->add_option("DB", target, "the results database")->required();
  query_cmd->add_option("SQL", sql, "the query")->required();
  query_cmd->add_flag("--csv", csv, "comma-separated output");
  std::string trial_key, out_dir;
  auto* export_cmd = app.add_subcommand("export", "a trial's results as OpenSim .sto/.mot files");
  export_cmd->add_option("DB", target, "the results database")->required();
  export_cmd->add_option("TRIAL", trial_key, "SUBJECT/TRIAL")->required();
  export_cmd->add_option("--out", out_dir, "the folder to write into")->required();

  // a C3D file as .trc / _grf.mot / _grf.xml / _emg.sto (pipeline/convert.hpp)
  std::string c3d_path, c3d_rotate;
  ConvertOptions conv;
  std::vector<std::string> c3d_plates;
  bool c3d_negate = false;
  auto* convert_cmd = app.add_subcommand("convert", "a C3D file as OpenSim files: markers .trc, _grf.mot, ExternalLoads _grf.xml, _emg.sto");
  convert_cmd->add_option("FILE", c3d_path, "the C3D file")->required();
  convert_cmd->add_option("--out", conv.out_dir, "the folder to write into")->required();
  convert_cmd->add_option("--rotate", c3d_rotate, "lab -> model rotation, degrees about fixed axes in order, e.g. x-90 (Z-up lab to OpenSim's Y-up)");
  convert_cmd->add_option("--threshold", conv.import.force_threshold_n, "normal force (N) below which a plate's force, COP and torque are written as 0 (default 20)");
  convert_cmd->add_option("--plate", c3d_plates, "PLATE=BODY: the body a plate pushes on (repeatable; else found from the foot markers)");
  convert_cmd->add_option("--right-markers", conv.import.right_markers, "right-foot markers for the plate assignment");
  convert_cmd->add_option("--left-markers", conv.import.left_markers, "left-foot markers for the plate assignment");
  convert_cmd->add_option("--right-body", conv.import.right_body, "the right foot's body (default calcn_r)");
  convert_cmd->add_option("--left-body", conv.import.left_body, "the left foot's body (default calcn_l)");
  convert_cmd->add_option("--emg", conv.emg_channels, "analog channels for the _emg.sto (default: every channel no plate uses)");
  convert_cmd->add_flag("--negate-forces", c3d_negate, "the plate channels give the force on the plate, not on the subject");

  std::vector<std::string> shard_dbs;
  auto* merge_cmd = app.add_subcommand("merge", "join shard databases (Slurm array tasks) into one");
  merge_cmd->add_option("DB", target, "the database to merge into (created when absent)")->required();
  merge_cmd->add_option("SHARD_DB", shard_dbs, "shard databases")->required();
  SlurmOptions so;
  auto* slurm_cmd = app.add_subcommand("slurm", "write (and submit) the Slurm job-array script and its merge job");
  slurm_cmd->add_option("MANIFEST", manifest_path, "the experiment manifest (.toml)")->required();
  slurm_cmd->add_option("--array", so.array, "number of array tasks (shards)")->required();
  slurm_cmd->add_option("--partition", so.partition, "Slurm partition");
  slurm_cmd->add_option("--time", so.time, "time limit per task (default 02:00:00)");
  slurm_cmd->add_option("--cpus", so.cpus, "CPUs per task (= workers; default 2)");
  slurm_cmd->add_option("--cohort", so.cohort, "the cohort command on the nodes (default: cohort)");
  slurm_cmd->add_flag("--submit", so.submit, "submit both jobs with sbatch");
  slurm_cmd->add_flag("--failed", so.failed,
                      "only the trials whose latest result in the database failed: a rerun array over them and its merge job");
  slurm_cmd->add_option("--db", so.db, "with --failed: the merged database (default: <output>/results.db)");

  std::string command_line;
  for (int i = 0; i < argc; ++i) command_line += (i ? " " : "") + std::string(argv[i]);

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int code = app.exit(e);
    return code == 0 ? 0 : 2;
  }
  if (*inspect) return inspect_model(model_path.c_str(), std::cout, std::cerr);
  if (*synth_cmd) {
    try {
      const auto t0 = std::chrono::steady_clock::now();
      const SynthSummary sum = synthesize_example(synth, &std::cerr);
      std::cout << fmt::format("wrote {} subjects, {} trials in {:.1f} s (forward simulations within {:.2f} deg of their "
                               "reference reaches): {}\n",
                               sum.subjects, sum.trials,
                               std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(),
                               sum.max_tracking_error_deg, sum.manifest);
      if (sum.infeasible_steps > 0)
        std::cout << fmt::format("note: {} control steps could not meet their accelerations exactly\n", sum.infeasible_steps);
      return 0;
    } catch (const InputError& e) {
      std::cerr << "cohort synth: " << e.what() << "\n";
      return 2;
    }
  }
  if (*run_cmd || *rerun_cmd) {
    if (*rerun_cmd && !rerun_failed && rerun_trials.empty()) {
      std::cerr << "cohort rerun: give --failed or --trial SUBJECT/TRIAL\n";
      return 2;
    }
    BatchOptions bo;
    bo.workers = workers;
    bo.db = db_arg;
    bo.command = command_line;
    bo.progress = &std::cerr;
    bo.terminal = isatty(2);
    if (*rerun_cmd) {
      bo.select = rerun_failed ? BatchOptions::Select::Failed : BatchOptions::Select::Named;
      bo.trials = rerun_trials;
    }
    if (shard_arg == "auto") {
      int i = -1, n = -1;
      if (!slurm_shard(i, n)) {
        std::cerr << "cohort run: --shard auto needs SLURM_ARRAY_TASK_ID and SLURM_ARRAY_TASK_COUNT (or _MIN/_MAX): "
                     "it is meant for a Slurm array task\n";
        return 2;
      }
      bo.shard = std::make_pair(i, n);
    } else if (!shard_arg.empty()) {
      int i = -1, n = -1;
      if (std::sscanf(shard_arg.c_str(), "%d/%d", &i, &n) != 2 || n < 1 || i < 0 || i >= n) {
        std::cerr << "cohort run: --shard must be I/N with 0 <= I < N, not '" << shard_arg << "'\n";
        return 2;
      }
      bo.shard = std::make_pair(i, n);
    }
    try {
      const Manifest m = load_manifest(manifest_path);
      const BatchSummary s = run_experiment(m, bo);
      std::cout << fmt::format(
          "{}: {} trials, {} run ({} done, {} failed), {} already done; {:.2f} s ({:.3f} s in the store); results in {}\n",
          m.name, s.total, s.selected, s.done, s.failed, s.skipped, s.wall_s, s.store_s, s.db);
      for (const auto& f : s.failures) std::cout << "  failed " << f << "\n";
      return s.failed ? 1 : 0;
    } catch (const InputError& e) {
      std::cerr << "cohort " << (*run_cmd ? "run" : "rerun") << ": " << e.what() << "\n";
      return 2;
    }
  }
  if (*merge_cmd) {
    try {
      const MergeSummary s = merge_databases(target, shard_dbs);
      std::cout << fmt::format("merged {} shards into {}: {} trial results added, {} already there\n", s.shards, target,
                               s.trial_runs_added, s.trial_runs_skipped);
      return 0;
    } catch (const InputError& e) {
      std::cerr << "cohort merge: " << e.what() << "\n";
      return 2;
    }
  }
  if (*slurm_cmd) {
    try {
      const SlurmScripts s = write_slurm_scripts(manifest_path, so);
      if (so.failed && s.trials.empty()) {
        std::cout << "no failed trials in the database: nothing to rerun\n";
        return 0;
      }
      if (so.failed)
        std::cout << s.trials.size() << " failed trials over " << s.tasks << " array tasks (listed in "
                  << (std::filesystem::path(s.array_script).parent_path() / "failed-trials.txt").string() << ")\n";
      std::cout << "wrote " << s.array_script << "\nwrote " << s.merge_script << "\n";
      if (so.submit) std::cout << "submitted array job " << s.array_job << " and merge job " << s.merge_job << "\n";
      else std::cout << "submit with: sbatch " << s.array_script << " (then the merge script, after it)\n";
      return 0;
    } catch (const InputError& e) {
      std::cerr << "cohort slurm: " << e.what() << "\n";
      return 2;
    }
  }
  if (*status_cmd) {
    try {
      std::string db = target;
      std::vector<TrialSpec> listed;
      if (std::filesystem::path(target).extension() == ".toml") {
        const Manifest m = load_manifest(target);
        BatchOptions bo;
        bo.db = db_arg;
        db = database_path(m, bo);
        listed = m.trials;
      }
      std::vector<TrialStatus> st;
      if (std::filesystem::exists(db)) {
        Store store(db, false);
        st = store.status();
      } else if (listed.empty()) {
        throw InputError(db, 0, "the results database does not exist");
      }
      std::map<std::string, TrialStatus> by_key;
      for (const auto& s : st) by_key[s.subject + "/" + s.trial] = s;
      std::vector<std::vector<std::string>> rows;
      std::map<std::string, int> counts;
      auto add = [&](const std::string& key, const TrialStatus* s) {
        const std::string state = s ? s->status : "pending";
        ++counts[state];
        rows.push_back({key, state, s ? s->stage : "", s && s->wall_s > 0 ? fmt::format("{:.2f}", s->wall_s) : "",
                        s ? s->error : ""});
      };
      if (!listed.empty()) {
        for (const auto& t : listed) {
          const auto it = by_key.find(t.key());
          add(t.key(), it == by_key.end() ? nullptr : &it->second);
        }
      } else {
        for (const auto& s : st) add(s.subject + "/" + s.trial, &s);
      }
      write_rows({"trial", "state", "stage", "wall_s", "reason"}, rows, false, std::cout);
      std::string line;
      for (const auto& [k, n] : counts) line += fmt::format("{}{} {}", line.empty() ? "" : ", ", n, k);
      std::cout << rows.size() << " trials: " << line << "\n";
      // the trust flags: how many trials (latest done results) pass each
      if (std::filesystem::exists(db)) {
        Store store(db, false);
        std::vector<std::string> cols;
        std::vector<std::vector<std::string>> flags;
        store.query("SELECT q.metric, SUM(q.pass), COUNT(*) FROM quality q JOIN trial_run tr ON tr.id = q.trial_run_id "
                    "WHERE tr.status = 'done' AND tr.id = (SELECT MAX(id) FROM trial_run WHERE trial_id = tr.trial_id AND "
                    "status = 'done') GROUP BY q.metric ORDER BY q.metric",
                    cols, flags);
        if (!flags.empty()) {
          std::string f;
          for (const auto& r : flags) f += fmt::format("{}{} {}/{}", f.empty() ? "" : ", ", r[0], r[1], r[2]);
          std::cout << "flags passed: " << f << "\n";
        }
      }
      return 0;
    } catch (const InputError& e) {
      std::cerr << "cohort status: " << e.what() << "\n";
      return 2;
    }
  }
  if (*report_cmd) {
    try {
      if (!std::filesystem::exists(target)) throw InputError(target, 0, "the results database does not exist");
      Store store(target, false);
      const ReportSummary s = write_report(store, ReportOptions{report_out});
      std::cout << fmt::format("wrote {} ({} pages, {} plots; {} trials, {} failed) in {:.2f} s\n", s.index, s.pages, s.plots,
                               s.trials, s.failed, s.wall_s);
      return 0;
    } catch (const InputError& e) {
      std::cerr << "cohort report: " << e.what() << "\n";
      return 2;
    }
  }
  if (*stats_cmd || *query_cmd || *export_cmd) {
    const char* name = *stats_cmd ? "stats" : *query_cmd ? "query" : "export";
    try {
      if (!std::filesystem::exists(target)) throw InputError(target, 0, "the results database does not exist");
      Store store(target, false);
      if (*stats_cmd && !compare_key.empty())
        return write_comparison(store, compare_key, outcome, pass_only, csv, std::cout, std::cerr) ? 0 : 1;
      if (*stats_cmd) return write_stats(store, by, csv, std::cout, std::cerr, pass_only) ? 0 : 1;
      if (*query_cmd) {
        std::vector<std::string> cols;
        std::vector<std::vector<std::string>> rows;
        try {
          store.query(sql, cols, rows);
        } catch (const std::runtime_error& e) {
          if (dynamic_cast<const InputError*>(&e)) throw;
          throw InputError(target, 0, e.what());
        }
        write_rows(cols, rows, csv, std::cout);
        return 0;
      }
      const auto slash = trial_key.find('/');
      if (slash == std::string::npos) throw InputError(target, 0, "TRIAL must be SUBJECT/TRIAL, not '" + trial_key + "'");
      const auto series = store.series(trial_key.substr(0, slash), trial_key.substr(slash + 1));
      if (series.empty()) throw InputError(target, 0, "no done result for trial " + trial_key);
      std::filesystem::create_directories(out_dir);
      for (const auto& s : series) {
        const std::string p = (std::filesystem::path(out_dir) / s.file).string();
        write_sto(s.table, p);
        std::cout << "wrote " << p << "\n";
      }
      return 0;
    } catch (const InputError& e) {
      std::cerr << "cohort " << name << ": " << e.what() << "\n";
      return 2;
    }
  }
  if (*convert_cmd) {
    try {
      conv.import.lab_to_model = rotation_from_text(c3d_rotate, "--rotate");
      for (const auto& p : c3d_plates) parse_plate_body(p, conv.import.plate_bodies);
      if (c3d_negate) conv.import.force_sign = -1;
      const ConvertReport rep = convert_c3d(c3d_path, conv);
      for (const auto& w : rep.warnings) std::cerr << "warning: " << w << "\n";
      for (std::size_t i = 0; i < rep.plate_bodies.size(); ++i)
        if (!rep.plate_bodies[i].empty()) std::cout << "force plate " << i + 1 << " -> " << rep.plate_bodies[i] << "\n";
      for (const auto& f : rep.outputs) std::cout << "wrote " << f << "\n";
      return 0;
    } catch (const InputError& e) {
      std::cerr << "cohort convert: " << e.what() << "\n";
      return 2;
    }
  }
  if (*run_tool_cmd) {
    rt.log = &std::cerr;
    try {
      const RunToolReport rep = run_tool(setup_path, rt);
      for (const auto& f : rep.outputs) std::cout << "wrote " << f << "\n";
      return 0;
    } catch (const InputError& e) {
      std::cerr << "cohort run-tool: " << e.what() << "\n";
      return 2;
    } catch (const std::exception& e) {
      std::cerr << "cohort run-tool: " << e.what() << "\n";
      return 1;
    }
  }
  return 2;
}

}  // namespace cohort
