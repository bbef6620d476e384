// The bundled example experiment end to end (issue 8): `cohort synth` writes a small
// experiment by forward simulation, `cohort run` runs the whole chain on it, and the results
// are compared with the generator's truth: IK coordinates, SO activations, EMG validation,
// quality flags. Then broken EMG files fail their trials with a reason while the kinematics
// and dynamics of those trials stay stored.
#include <gtest/gtest.h>
#include <sqlite3.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <sstream>
#include <string>

#include "model/error.hpp"
#include "model/kinematics.hpp"
#include "model/osim_reader.hpp"
#include "pipeline/sto.hpp"
#include "pipeline/trc.hpp"
#include "pipeline/synth.hpp"
#include "solvers/filter.hpp"
#include "solvers/marker_cleaning.hpp"
#include "solvers/residual_analysis.hpp"
#include "tests/test_support.hpp"

using namespace cohort;
namespace fs = std::filesystem;

namespace {

std::string run(const std::string& args, const fs::path& log) {
  return std::string(COHORT_BINARY) + " " + args + " > " + log.string() + " 2>&1";
}

// column c of `t` linearly interpolated at `times`
Eigen::VectorXd at(const Table& t, int c, const Eigen::VectorXd& times) {
  Eigen::VectorXd out(times.size());
  Eigen::Index k = 0;
  for (Eigen::Index i = 0; i < times.size(); ++i) {
    while (k + 2 < t.rows() && t.time[k + 1] < times[i]) ++k;
    const double a = std::clamp((times[i] - t.time[k]) / (t.time[k + 1] - t.time[k]), 0.0, 1.0);
    out[i] = t.data(k, c) + a * (t.data(k + 1, c) - t.data(k, c));
  }
  return out;
}

double pearson(const Eigen::VectorXd& a, const Eigen::VectorXd& b) {
  const Eigen::VectorXd x = a.array() - a.mean(), y = b.array() - b.mean();
  return x.dot(y) / std::sqrt(x.squaredNorm() * y.squaredNorm());
}

std::vector<std::vector<std::string>> query(const fs::path& db, const std::string& sql) {
  sqlite3* h = nullptr;
  sqlite3_open_v2(db.c_str(), &h, SQLITE_OPEN_READONLY, nullptr);
  sqlite3_stmt* s = nullptr;
  std::vector<std::vector<std::string>> rows;
  if (sqlite3_prepare_v2(h, sql.c_str(), -1, &s, nullptr) == SQLITE_OK) {
    while (sqlite3_step(s) == SQLITE_ROW) {
      std::vector<std::string> r;
      for (int c = 0; c < sqlite3_column_count(s); ++c) {
        const unsigned char* v = sqlite3_column_text(s, c);
        r.push_back(v ? reinterpret_cast<const char*>(v) : "");
      }
      rows.push_back(r);
    }
  }
  sqlite3_finalize(s);
  sqlite3_close(h);
  return rows;
}

// one small example for every test of this file (2 subjects x 2 targets x 2 devices)
const fs::path& example() {
  static const fs::path dir = [] {
    const fs::path d = test::temp_dir("example") / "pointing";
    const std::string args = "synth " + d.string() + " --model " + std::string(COHORT_SOURCE_DIR) +
                             "/datasets/models/upper_limb.osim --subjects 2 --targets 2 --seed 7";
    EXPECT_EQ(test::shell(run(args, d.parent_path() / "synth.txt")), 0) << test::slurp(d.parent_path() / "synth.txt");
    EXPECT_EQ(test::shell(run("run " + (d / "manifest.toml").string() + " --workers 2", d.parent_path() / "run.txt")), 0)
        << test::slurp(d.parent_path() / "run.txt");
    return d;
  }();
  return dir;
}

std::vector<std::pair<std::string, std::string>> trials() {
  return {{"S01", "T1_midair"}, {"S01", "T1_handheld"}, {"S01", "T2_midair"}, {"S01", "T2_handheld"},
          {"S02", "T1_midair"}, {"S02", "T1_handheld"}, {"S02", "T2_midair"}, {"S02", "T2_handheld"}};
}

}  // namespace

TEST(Example, TheGeneratorIsDeterministicFromItsSeed) {
  const fs::path a = test::temp_dir("synth_a"), b = test::temp_dir("synth_b");
  SynthOptions o;
  o.model = std::string(COHORT_SOURCE_DIR) + "/datasets/models/upper_limb.osim";
  o.subjects = 1;
  o.targets = 1;
  o.duration_s = 1.2;
  o.folder = a.string();
  synthesize_example(o);
  o.folder = b.string();
  synthesize_example(o);
  for (const char* f : {"data/S01/T1_midair.trc", "data/S01/T1_handheld_emg.sto", "truth/S01/T1_midair_activation.sto"})
    EXPECT_EQ(test::slurp(a / f), test::slurp(b / f)) << f;
  o.seed = 2;
  o.folder = (b / "other").string();
  synthesize_example(o);
  EXPECT_NE(test::slurp(a / "data/S01/T1_midair.trc"), test::slurp(b / "other/data/S01/T1_midair.trc"));
  o.subjects = 0;
  EXPECT_THROW(synthesize_example(o), InputError);
}

TEST(Example, InverseKinematicsRecoversTheTrueCoordinatesWithinOneDegree) {
  const fs::path& d = example();
  double worst = 0;
  for (const auto& [s, t] : trials()) {
    const Table ik = read_sto((d / "out" / s / t / "ik.mot").string());
    const Table truth = read_sto((d / "truth" / s / (t + "_q.mot")).string());
    for (int c = 0; c < truth.cols(); ++c) {
      const Eigen::VectorXd ref = at(truth, c, ik.time);
      const Eigen::VectorXd est = ik.data.col(ik.column(truth.labels[c]));
      const double rms = std::sqrt((est - ref).squaredNorm() / ref.size());
      worst = std::max(worst, rms);
      EXPECT_LT(rms, 1.0) << s << "/" << t << " " << truth.labels[c];
    }
  }
  std::cout << "worst IK coordinate RMS against the truth: " << worst << " deg\n";
}

// r >= 0.8 against the true activations for every muscle the truth clearly uses (its activation
// varies by more than 0.05), over every trial; muscles the simulation leaves near their lower
// bound have no shape to correlate. `column` finds a muscle's activation column in `file`.
void expect_activations_follow_the_truth(const std::string& file, const std::string& what,
                                         const std::function<int(const Table&, const std::string&)>& column) {
  const fs::path& d = example();
  int checked = 0;
  double worst = 1;
  std::string worst_name;
  for (const auto& [s, t] : trials()) {
    const Table sim = read_sto((d / "out" / s / t / file).string());
    const Table truth = read_sto((d / "truth" / s / (t + "_activation.sto")).string());
    for (int c = 0; c < truth.cols(); ++c) {
      const Eigen::VectorXd ref = at(truth, c, sim.time);
      if (ref.maxCoeff() - ref.minCoeff() < 0.05) continue;
      const int k = column(sim, truth.labels[c]);
      ASSERT_GE(k, 0) << truth.labels[c];
      const double r = pearson(sim.data.col(k), ref);
      ++checked;
      if (r < worst) {
        worst = r;
        worst_name = s + "/" + t + " " + truth.labels[c];
      }
      EXPECT_GE(r, 0.8) << s << "/" << t << " " << truth.labels[c];
    }
  }
  EXPECT_GT(checked, 40);
  std::cout << checked << " " << what << " activations compared; lowest r " << worst << " (" << worst_name << ")\n";
}

TEST(Example, StaticOptimizationActivationsFollowTheTrueOnes) {
  expect_activations_follow_the_truth("so_activation.sto", "SO muscle",
                                      [](const Table& t, const std::string& m) { return t.column(m); });
}

TEST(Example, CmcActivationsFollowTheTrueOnes) {
  // CMC (the cmc stage, its CMC_TaskSet derived from the trial) tracks the IK coordinates
  expect_activations_follow_the_truth("cmc_states.sto", "CMC", [](const Table& t, const std::string& m) {
    return t.column("/forceset/" + m + "/activation");
  });
}

TEST(Example, EmgValidationCorrelatesExceptOnTheNoisyChannel) {
  const fs::path& d = example();
  const fs::path db = d / "out/results.db";
  const auto rows = query(db, "SELECT channel, AVG(r), COUNT(*) FROM emg_validation GROUP BY channel");
  ASSERT_GE(rows.size(), 5u);
  int good = 0;
  double noisy = 1;
  for (const auto& r : rows) {
    const double mean_r = std::stod(r[1]);
    std::cout << "EMG " << r[0] << ": mean r " << mean_r << " over " << r[2] << " trials\n";
    if (r[0] == "infraspinatus") noisy = mean_r;  // the generator's noisy channel
    else good += mean_r >= 0.7;
  }
  EXPECT_GE(good, static_cast<int>(rows.size()) / 2 + 1);  // most channels
  EXPECT_LT(noisy, 0.6);
  // the estimated lag finds the generator's 30 ms electromechanical delay on the clean bursts
  const auto lag = query(db, "SELECT AVG(lag_s) FROM emg_validation WHERE channel IN ('delt_ant', 'biceps')");
  EXPECT_NEAR(std::stod(lag[0][0]), 0.03, 0.015);
  // every trial has its envelope series, and every quality flag passes
  EXPECT_EQ(query(db, "SELECT COUNT(*) FROM series WHERE file = 'emg_envelope.sto'")[0][0], "8");
  EXPECT_EQ(query(db, "SELECT COUNT(*) FROM quality WHERE pass = 0")[0][0], "0");
  EXPECT_EQ(query(db, "SELECT COUNT(*) FROM trial_run WHERE status = 'done'")[0][0], "8");
  // the automatic cutoff of each trial is recorded with its value (issue 11)
  const auto cut = query(db, "SELECT COUNT(*), MIN(value), MAX(value) FROM choice WHERE name = 'filter.cutoff_hz'");
  EXPECT_EQ(cut[0][0], "8");
  EXPECT_GT(std::stod(cut[0][1]), 3.0);
  EXPECT_LT(std::stod(cut[0][2]), 10.0);
}

TEST(Example, BrokenEmgFailsItsTrialAndKeepsTheOtherResults) {
  const fs::path& src = example();
  const fs::path d = test::temp_dir("example_broken") / "pointing";
  fs::copy(src, d, fs::copy_options::recursive);
  fs::remove_all(d / "out");
  // S01/T1_midair: a NaN sample; S01/T2_midair: a channel the mapping names is missing;
  // S02/T1_midair: the header's rate disagrees with its time column
  {
    Table e = read_sto((d / "data/S01/T1_midair_emg.sto").string());
    e.data(500, e.column("biceps")) = std::numeric_limits<double>::quiet_NaN();
    write_sto(e, (d / "data/S01/T1_midair_emg.sto").string());
    Table f = read_sto((d / "data/S01/T2_midair_emg.sto").string());
    const int c = f.column("delt_ant");
    f.labels.erase(f.labels.begin() + c);
    Eigen::MatrixXd m(f.rows(), f.cols());
    m << f.data.leftCols(c), f.data.rightCols(f.cols() - c);
    f.data = m;
    write_sto(f, (d / "data/S01/T2_midair_emg.sto").string());
    Table g = read_sto((d / "data/S02/T1_midair_emg.sto").string());
    g.metadata["DataRate"] = "2000";
    write_sto(g, (d / "data/S02/T1_midair_emg.sto").string());
    // S02/T2_midair: the EMG recorded 0.4 s late (a synchronisation fault): it runs, and its
    // timing flag fails
    Table h = read_sto((d / "data/S02/T2_midair_emg.sto").string());
    h.time.array() += 0.4;
    write_sto(h, (d / "data/S02/T2_midair_emg.sto").string());
  }
  const fs::path log = d.parent_path() / "run.txt";
  EXPECT_EQ(test::shell(run("run " + (d / "manifest.toml").string(), log)), 1) << test::slurp(log);
  const fs::path db = d / "out/results.db";
  const auto failed = query(db,
                            "SELECT s.name || '/' || t.name, tr.stage, tr.error FROM trial_run tr JOIN trial t ON t.id = "
                            "tr.trial_id JOIN subject s ON s.id = t.subject_id WHERE tr.status = 'failed' ORDER BY 1");
  ASSERT_EQ(failed.size(), 3u) << test::slurp(log);
  std::map<std::string, std::string> why;
  for (const auto& f : failed) {
    EXPECT_EQ(f[1], "emg") << f[0];
    why[f[0]] = f[2];
  }
  EXPECT_NE(why["S01/T1_midair"].find("NaN"), std::string::npos) << why["S01/T1_midair"];
  EXPECT_NE(why["S01/T1_midair"].find("biceps"), std::string::npos) << why["S01/T1_midair"];
  EXPECT_NE(why["S01/T2_midair"].find("delt_ant"), std::string::npos) << why["S01/T2_midair"];
  EXPECT_NE(why["S02/T1_midair"].find("rate"), std::string::npos) << why["S02/T1_midair"];
  // their kinematics, dynamics and static optimization are stored all the same
  for (const auto& f : failed) {
    const auto files = query(db, "SELECT group_concat(se.file, ',') FROM series se JOIN trial_run tr ON tr.id = "
                                 "se.trial_run_id JOIN trial t ON t.id = tr.trial_id JOIN subject s ON s.id = "
                                 "t.subject_id WHERE s.name || '/' || t.name = '" + f[0] + "' AND tr.status = 'failed'");
    for (const char* file : {"ik.mot", "id.sto", "so_activation.sto"})
      EXPECT_NE(files[0][0].find(file), std::string::npos) << f[0] << " lacks " << file;
  }
  EXPECT_EQ(query(db, "SELECT COUNT(*) FROM trial_run WHERE status = 'done'")[0][0], "5");
  const auto timing = query(db, "SELECT s.name || '/' || t.name, q.value, q.pass FROM quality q JOIN trial_run tr ON tr.id = "
                                "q.trial_run_id JOIN trial t ON t.id = tr.trial_id JOIN subject s ON s.id = t.subject_id "
                                "WHERE q.metric = 'emg_lag_outside_fraction' AND q.pass = 0");
  ASSERT_EQ(timing.size(), 1u);
  EXPECT_EQ(timing[0][0], "S02/T2_midair");
}

TEST(Example, ResidualAnalysisPicksNearlyTheBestCutoffAgainstTheTruth) {
  // the markers of each trial (the generator's noise: white, 1 mm): Winter's choice, its noise
  // estimate, and the cutoff whose filtered markers come closest to the true ones (the true
  // model's markers at the true coordinates)
  const fs::path& d = example();
  for (const auto& [s, t] : trials()) {
    const MarkerTable trc = read_trc((d / "data" / s / (t + ".trc")).string());
    const Model truth_model = read_osim((d / "truth" / s / "model.osim").string());
    const Table truth = read_sto((d / "truth" / s / (t + "_q.mot")).string());
    Workspace ws(truth_model);
    Eigen::MatrixXd ref(trc.num_frames(), trc.xyz.cols());
    for (Eigen::Index f = 0; f < trc.num_frames(); ++f) {
      Eigen::VectorXd q(truth_model.nq());
      for (int c = 0; c < truth.cols(); ++c) q[truth_model.coordinate_index(truth.labels[c])] = truth.data(f, c) * M_PI / 180;
      forward_kinematics(truth_model, ws, q);
      compute_markers(truth_model, ws);
      for (Eigen::Index k = 0; k < trc.num_markers(); ++k)
        ref.block(f, 3 * k, 1, 3) = ws.p_G_markers[truth_model.marker_index(trc.names[k])].transpose();
    }
    const double fs = trc.data_rate;
    // as the batch does: the cleaning first (the injected swap), then the analysis, which
    // leaves out the columns with missing samples
    MarkerTable clean = trc;
    clean_markers(truth_model, clean.names, clean.time, clean.xyz);
    const ResidualAnalysisResult w = residual_analysis(clean.xyz, fs);
    auto error = [&](double f) {
      ButterworthOptions bo;
      bo.sample_rate_hz = fs;
      bo.cutoff_hz = f;
      const Butterworth filter(bo);
      double e = 0;
      int n = 0;
      for (Eigen::Index c = 0; c < trc.xyz.cols(); ++c)
        if (clean.xyz.col(c).allFinite()) {
          e += (filter.filtfilt(clean.xyz.col(c)) - ref.col(c)).squaredNorm();
          n += static_cast<int>(ref.rows());
        }
      return std::sqrt(e / n);
    };
    double best = 0, best_err = 1e300;
    for (double f = 1; f <= 20; f += 0.1)
      if (const double e = error(f); e < best_err) {
        best_err = e;
        best = f;
      }
    std::cout << s << "/" << t << ": residual analysis " << w.cutoff_hz << " Hz (noise " << 1000 * w.noise_rms
              << " mm), best against the truth " << best << " Hz; error " << 1000 * error(w.cutoff_hz) << " mm at the choice, "
              << 1000 * best_err << " mm at the best\n";
    EXPECT_NEAR(w.noise_rms, 0.001, 0.0001);  // the generator's marker noise
    EXPECT_NEAR(w.cutoff_hz, best, 0.2 * best) << s << "/" << t;
  }
}

TEST(Example, AnInjectedMarkerSwapIsFoundAndLeftOut) {
  // the generator swaps R_MCP2 and R_FT over 0.60-0.79 s in each subject's first trial: the
  // cleaning finds exactly those samples, and the IK error against the truth there is lower
  // than without the cleaning
  const fs::path& src = example();
  const fs::path db = src / "out/results.db";
  const auto found = query(db, "SELECT s.name || '/' || t.name, c.value, c.note FROM choice c JOIN trial_run tr ON tr.id = "
                               "c.trial_run_id JOIN trial t ON t.id = tr.trial_id JOIN subject s ON s.id = t.subject_id "
                               "WHERE c.name = 'ik.outlier_samples' AND c.value > 0 ORDER BY 1");
  ASSERT_EQ(found.size(), 2u);
  for (const auto& f : found) {
    EXPECT_EQ(f[0].substr(3), "/T1_midair");
    EXPECT_EQ(f[1], "40.0");
    EXPECT_NE(f[2].find("R_MCP2: 20 frames (0.600-0.790 s)"), std::string::npos) << f[2];
    EXPECT_NE(f[2].find("R_FT: 20 frames (0.600-0.790 s)"), std::string::npos) << f[2];
  }
  const fs::path d = test::temp_dir("example_noclean") / "pointing";
  fs::copy(src, d, fs::copy_options::recursive);
  fs::remove_all(d / "out");
  std::ofstream(d / "manifest.toml", std::ios::app) << "\n[parameters.ik]\nclean_markers = false\n";
  ASSERT_EQ(test::shell(run("run " + (d / "manifest.toml").string(), d.parent_path() / "run.txt")), 0)
      << test::slurp(d.parent_path() / "run.txt");
  auto swap_error = [&](const fs::path& out) {
    const Table ik = read_sto((out / "S01/T1_midair/ik.mot").string());
    const Table truth = read_sto((src / "truth/S01/T1_midair_q.mot").string());
    double e = 0;
    int n = 0;
    for (int c = 0; c < truth.cols(); ++c) {
      const Eigen::VectorXd ref = at(truth, c, ik.time);
      const int k = ik.column(truth.labels[c]);
      for (Eigen::Index r = 0; r < ik.rows(); ++r)
        if (ik.time[r] >= 0.6 - 1e-9 && ik.time[r] <= 0.79 + 1e-9) {
          e += std::pow(ik.data(r, k) - ref[r], 2);
          ++n;
        }
    }
    return std::sqrt(e / n);
  };
  const double with = swap_error(src / "out"), without = swap_error(d / "out");
  auto max_marker_error = [&](const fs::path& out) {
    return std::stod(query(out / "results.db",
                           "SELECT q.value FROM quality q JOIN trial_run tr ON tr.id = q.trial_run_id JOIN trial t ON t.id = "
                           "tr.trial_id JOIN subject s ON s.id = t.subject_id WHERE s.name = 'S01' AND t.name = 'T1_midair' "
                           "AND q.metric = 'ik_marker_error_max_m'")[0][0]);
  };
  const double e_with = max_marker_error(src / "out"), e_without = max_marker_error(d / "out");
  std::cout << "during the swap: IK error against the truth " << with << " deg cleaned, " << without
            << " deg not; largest marker error " << e_with << " m cleaned, " << e_without << " m not\n";
  // the swap's 10 cm marker errors fail the trial's marker-error flag (4 cm) unless the swapped
  // samples are left out; the coordinates stay within 1 degree either way (the hand is welded
  // to the forearm, and IK keeps the arm where the other 16 markers put it)
  EXPECT_LT(e_with, 0.02);
  EXPECT_GT(e_without, 0.04);
  EXPECT_LT(with, 1.0);
  EXPECT_LT(without, 1.0);
}

TEST(Example, AnMvcTrialNamedInTheManifestNormalisesTheEmg) {
  // with an MVC trial for S01 (here: its T2_handheld EMG scaled by 0.5, so the MVC peaks are
  // half those of that trial), the normalised envelope of that trial peaks at 2 on every
  // channel, and r does not change (normalisation is a scale)
  const fs::path& src = example();
  const fs::path d = test::temp_dir("example_mvc") / "pointing";
  fs::copy(src, d, fs::copy_options::recursive);
  fs::remove_all(d / "out");
  Table mvc = read_sto((d / "data/S01/T2_handheld_emg.sto").string());
  mvc.data *= 0.5;
  write_sto(mvc, (d / "data/S01/mvc_emg.sto").string());
  std::string text = test::slurp(d / "manifest.toml");
  const std::string key = "static = \"data/S01/static.trc\"\n";
  text.replace(text.find(key), key.size(), key + "emg_mvc = \"data/S01/mvc_emg.sto\"\n");
  std::ofstream(d / "manifest.toml") << text;
  ASSERT_EQ(test::shell(run("run " + (d / "manifest.toml").string(), d.parent_path() / "run.txt")), 0)
      << test::slurp(d.parent_path() / "run.txt");
  const Table env = read_sto((d / "out/S01/T2_handheld/emg_envelope.sto").string());
  for (const char* c : {"delt_ant", "biceps"}) {
    const int k = env.column(c);
    ASSERT_GE(k, 0);
    double peak = 0;
    for (Eigen::Index r = 0; r < env.rows(); ++r)
      if (std::isfinite(env.data(r, k))) peak = std::max(peak, env.data(r, k));
    EXPECT_GT(peak, 1.5) << c;   // resampled at the activations' times and delayed: near, not at, 2
    EXPECT_LT(peak, 2.05) << c;
  }
  const std::string q = "SELECT e.r FROM emg_validation e JOIN trial_run tr ON tr.id = e.trial_run_id JOIN trial t ON "
                        "t.id = tr.trial_id JOIN subject s ON s.id = t.subject_id WHERE s.name = 'S01' AND t.name = "
                        "'T2_handheld' AND e.channel = 'delt_ant'";
  EXPECT_NEAR(std::stod(query(d / "out/results.db", q)[0][0]), std::stod(query(src / "out/results.db", q)[0][0]), 1e-9);
}

TEST(Example, MarkerNamesInAnotherSpellingAreMatchedToTheModel) {
  // S01/T1_handheld's markers relabelled as tracking software writes them ("P1:r_acr" for
  // R_ACR): matched back, the trial's IK is the same as from the model's names
  const fs::path& src = example();
  const fs::path d = test::temp_dir("example_names") / "pointing";
  fs::copy(src, d, fs::copy_options::recursive);
  fs::remove_all(d / "out");
  MarkerTable trc = read_trc((d / "data/S01/T1_handheld.trc").string());
  for (auto& n : trc.names) {
    std::string l;
    for (char c : n) l += static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    // two in the lab's own names, which no spelling rule relates to the model's: the
    // parameter set's table maps them
    n = n == "R_ACR" ? "RSHO" : n == "IJ" ? "STRN" : "P1:" + l;
  }
  write_trc(trc, (d / "data/S01/T1_handheld.trc").string());
  // and S01's static trial in the tracking software's spelling: scaled as from the model's names
  MarkerTable st = read_trc((d / "data/S01/static.trc").string());
  for (auto& n : st.names) n = "P1:" + n;
  write_trc(st, (d / "data/S01/static.trc").string());
  std::ofstream(d / "manifest.toml", std::ios::app) << "\n[parameters.ik]\nmarker_names = { RSHO = [\"R_ACR\"], STRN = [\"IJ\"] }\n";
  ASSERT_EQ(test::shell(run("run " + (d / "manifest.toml").string(), d.parent_path() / "run.txt")), 0)
      << test::slurp(d.parent_path() / "run.txt");
  EXPECT_EQ(test::slurp(d / "out/S01/T1_handheld/ik.mot"), test::slurp(src / "out/S01/T1_handheld/ik.mot"));
  const auto renamed = query(d / "out/results.db", "SELECT value FROM choice WHERE name = 'ik.renamed_markers'");
  ASSERT_EQ(renamed.size(), 1u);
  EXPECT_EQ(renamed[0][0], "18.0");
  const auto note = query(d / "out/results.db", "SELECT note FROM choice WHERE name = 'ik.renamed_markers'");
  EXPECT_NE(note[0][0].find("RSHO -> R_ACR (marker_names)"), std::string::npos) << note[0][0];
  EXPECT_EQ(test::slurp(d / "out/S01/scale_set.xml"), test::slurp(src / "out/S01/scale_set.xml"));
  EXPECT_TRUE(fs::exists(d / "out/S01/static_renamed.trc"));
  EXPECT_EQ(query(d / "out/results.db", "SELECT COUNT(*) FROM stage_result WHERE stage = 'scale' AND message LIKE "
                                        "'%static trial markers renamed:%P1:IJ -> IJ%'")[0][0], "4");
}

TEST(Example, ATrialWithoutATimeRangeRunsWhereItsMarkersAre) {
  // S01/T1_handheld with 12 of its 18 markers missing over its first 0.2 s and its last 0.1 s
  // (the subject not yet in the capture volume): IK and what follows run over the stretch where
  // at least 70% of them are, and the choice is recorded
  const fs::path& src = example();
  const fs::path d = test::temp_dir("example_range") / "pointing";
  fs::copy(src, d, fs::copy_options::recursive);
  fs::remove_all(d / "out");
  MarkerTable trc = read_trc((d / "data/S01/T1_handheld.trc").string());
  const double t_end = trc.time[trc.num_frames() - 1];
  int blanked = 0;
  for (Eigen::Index r = 0; r < trc.num_frames(); ++r) {
    if (trc.time[r] >= 0.2 - 1e-9 && trc.time[r] <= t_end - 0.1 + 1e-9) continue;
    for (int k = 0; k < 12; ++k) trc.xyz.block<1, 3>(r, 3 * k).setConstant(std::nan(""));
    ++blanked;
  }
  ASSERT_GT(blanked, 10);
  write_trc(trc, (d / "data/S01/T1_handheld.trc").string());
  ASSERT_EQ(test::shell(run("run " + (d / "manifest.toml").string(), d.parent_path() / "run.txt")), 0)
      << test::slurp(d.parent_path() / "run.txt");
  const fs::path db = d / "out/results.db";
  const auto start = query(db, "SELECT value, note FROM choice WHERE name = 'time.start_s'");
  const auto end = query(db, "SELECT value FROM choice WHERE name = 'time.end_s'");
  ASSERT_EQ(start.size(), 1u);  // that trial only
  ASSERT_EQ(end.size(), 1u);
  const double dt = trc.time[1] - trc.time[0];
  EXPECT_NEAR(std::stod(start[0][0]), 0.2, dt / 2);
  EXPECT_NEAR(std::stod(end[0][0]), t_end - 0.1, dt / 2);
  EXPECT_NE(start[0][1].find("70%"), std::string::npos) << start[0][1];
  const Table ik = read_sto((d / "out/S01/T1_handheld/ik.mot").string());
  EXPECT_NEAR(ik.time[0], 0.2, dt / 2);
  EXPECT_NEAR(ik.time[ik.rows() - 1], t_end - 0.1, dt / 2);
  const Table so = read_sto((d / "out/S01/T1_handheld/so_activation.sto").string());
  EXPECT_GE(so.time[0], 0.2 - dt / 2);
  // and every trial is done with its flags passing
  EXPECT_EQ(query(db, "SELECT COUNT(*) FROM trial_run WHERE status = 'done'")[0][0], "8");
}

TEST(Example, RunsWithNoSetupFilesAndScalesNearTheTruth) {
  // the example is a model, data and a manifest: no ScaleTool, task set or reserve file
  const fs::path& d = example();
  for (const auto& e : fs::recursive_directory_iterator(d)) {
    if (!e.is_regular_file() || e.path().string().find("/out/") != std::string::npos || e.path().extension() == ".osim")
      continue;  // results, and models (whose <ForceSet> holds their muscles)
    const std::string text = test::slurp(e.path());
    for (const char* tag : {"<ScaleTool", "<ForceSet", "<CMC_TaskSet", "<IKTaskSet", "<AnalyzeTool", "<CMCTool"})
      EXPECT_EQ(text.find(tag), std::string::npos) << e.path() << " is a setup file (" << tag << ")";
  }
  // each subject scaled from its static trial alone: every segment within 1% of the truth
  std::map<std::string, double> truth;
  {
    std::ifstream in(d / "truth/truth.toml");
    std::string line, subject;
    while (std::getline(in, line)) {
      if (line.rfind("[subject.", 0) == 0) subject = line.substr(9, line.find(']') - 9);
      if (line.rfind("scale = ", 0) == 0 && !subject.empty()) truth[subject] = std::stod(line.substr(8));
    }
  }
  ASSERT_EQ(truth.size(), 2u);
  for (const auto& [subject, scale] : truth) {
    const std::string xml = test::slurp(d / "out" / subject / "scale_set.xml");
    int segments = 0;
    for (const char* body : {"thorax", "humerus", "forearm", "hand"}) {
      const std::size_t seg = xml.find(std::string("<segment>") + body + "</segment>");
      ASSERT_NE(seg, std::string::npos) << subject << " " << body;
      const std::size_t open = xml.rfind("<scales>", seg);
      std::istringstream f(xml.substr(open + 8, xml.find("</scales>", open) - open - 8));
      double x = 0, y = 0, z = 0;
      f >> x >> y >> z;
      EXPECT_NEAR(x, scale, 0.01 * scale) << subject << " " << body;
      EXPECT_EQ(x, y);
      EXPECT_EQ(x, z);
      ++segments;
    }
    EXPECT_EQ(segments, 4);
  }
  const fs::path db = d / "out/results.db";
  EXPECT_EQ(query(db, "SELECT COUNT(*) FROM stage_result WHERE stage = 'scale' AND message LIKE '%automatic: thorax:%'")[0][0], "8");
  // per trial: the automatic reserves (one per coordinate of the arm) and CMC's derived gains
  // are recorded, and the reserves carry little
  EXPECT_EQ(query(db, "SELECT COUNT(*) FROM choice WHERE name LIKE 'so.reserve.%'")[0][0], "32");
  EXPECT_EQ(query(db, "SELECT COUNT(*) FROM choice WHERE name = 'cmc.kp' AND value = 100")[0][0], "8");
  // CMC's window from the model's muscles (their activation time constants are 15 ms)
  EXPECT_EQ(query(db, "SELECT COUNT(*) FROM choice WHERE name = 'cmc.time_window_s' AND value = 0.015")[0][0], "8");
  EXPECT_EQ(query(db, "SELECT COUNT(*) FROM quality WHERE metric = 'so_reserve_share' AND value < 0.02")[0][0], "8");
}
