// `cohort report` and `cohort stats --compare / --by / --pass-only` (issue 12) on a database made
// by the real batch: jittered copies of OpenSim's gait10dof walking trial (2 subjects × 2
// speeds, stages ik, id, so) and a trial with a truncated .trc that fails. The report's pages
// are opened in headless Chromium: they load without a console message, every plot carries its
// data, and screenshots of the overview and of a trial page are kept as test artifacts
// ($COHORT_ARTIFACTS, else <build>/test-artifacts/report).
#include <gtest/gtest.h>
#include <sqlite3.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <random>
#include <regex>
#include <sstream>

#include "pipeline/store.hpp"
#include "pipeline/trc.hpp"
#include "tests/test_support.hpp"

namespace cohort {
namespace {

namespace fs = std::filesystem;
using test::slurp;

int sh(const std::string& cmd) { return test::shell(cmd); }
std::string cohort_cmd(const std::string& args, const fs::path& log) {
  return std::string(COHORT_BINARY) + " " + args + " > " + log.string() + " 2>&1";
}

void exec_sql(const fs::path& db, const std::string& sql) {
  sqlite3* h = nullptr;
  ASSERT_EQ(sqlite3_open(db.c_str(), &h), SQLITE_OK);
  char* err = nullptr;
  const int rc = sqlite3_exec(h, sql.c_str(), nullptr, nullptr, &err);
  const std::string msg = err ? err : "";
  sqlite3_free(err);
  sqlite3_close(h);
  ASSERT_EQ(rc, SQLITE_OK) << msg << " in " << sql;
}

// the experiment: built once for every test of this file
struct Experiment {
  fs::path dir, db;
  bool ok = false;
  std::string log;
};

const Experiment& experiment() {
  static Experiment e = [] {
    Experiment x;
    x.dir = test::temp_dir("report");
    const fs::path R = test::reference_dir() / "gait10dof18musc_walk";
    fs::create_directories(x.dir / "data");
    const MarkerTable base = read_trc((R / "subject01_walk.trc").string());
    std::mt19937 rng(12);
    std::normal_distribution<double> noise(0, 0.001);  // 1 mm
    std::ostringstream m;
    m << "[experiment]\nname = \"report-test\"\nmodel = \"" << (R / "subject01.osim").string()
      << "\"\noutput = \"out\"\nstages = [\"ik\", \"id\", \"so\"]\n\n";
    m << "[parameters.ik]\ntask_set = \"" << (R / "IK/walk_Setup_IK.xml").string() << "\"\n";
    m << "[parameters.so]\nforce_set = \"" << (R / "CMC/gait10dof_Reserve_Actuators.xml").string() << "\"\n";
    // this trial's IK errors (max 6-11 cm, RMS 3-4 cm) and residuals (13 % of the peak force, 5 %
    // of weight × COM height) exceed the defaults; thresholds well above them make the flags
    // pass, so that --pass-only has trials to keep
    m << "[parameters.quality]\nmarker_error_max_m = 0.3\nmarker_error_rms_m = 0.1\nresidual_force_fraction = 0.5\n"
         "residual_moment_fraction = 0.2\n\n";
    for (const char* s : {"S01", "S02"})
      m << "[[subject]]\nid = \"" << s << "\"\nmass_kg = 72.6\nmodel = \"" << (R / "subject01.osim").string() << "\"\n\n";
    for (const char* s : {"S01", "S02"})
      for (const char* speed : {"slow", "fast"}) {
        MarkerTable t = base;
        for (Eigen::Index r = 0; r < t.xyz.rows(); ++r)
          for (Eigen::Index c = 0; c < t.xyz.cols(); ++c) t.xyz(r, c) += noise(rng);
        const std::string name = std::string("walk_") + speed;
        write_trc(t, (x.dir / "data" / (std::string(s) + "_" + name + ".trc")).string());
        m << "[[trial]]\nsubject = \"" << s << "\"\nid = \"" << name << "\"\nmarkers = \"data/" << s << "_" << name
          << ".trc\"\nexternal_loads = \"" << (R / "subject01_walk_grf.xml").string()
          << "\"\ntime = [0.5, 1.0]\ncondition = { speed = \"" << speed << "\" }\n\n";
      }
    const std::string trc = slurp(R / "subject01_walk.trc");
    std::ofstream(x.dir / "data/truncated.trc") << trc.substr(0, trc.size() / 2);
    m << "[[trial]]\nsubject = \"S02\"\nid = \"truncated\"\nmarkers = \"data/truncated.trc\"\nexternal_loads = \""
      << (R / "subject01_walk_grf.xml").string() << "\"\ntime = [0.5, 1.0]\ncondition = { speed = \"slow\" }\n\n";
    std::ofstream(x.dir / "manifest.toml") << m.str();
    const int rc = sh(cohort_cmd("run " + (x.dir / "manifest.toml").string() + " --workers 2", x.dir / "run.txt"));
    x.log = slurp(x.dir / "run.txt");
    x.db = x.dir / "out/results.db";
    x.ok = rc == 1 && fs::exists(x.db);  // 1: a trial failed, the others finished
    return x;
  }();
  return e;
}

#define REQUIRE_EXPERIMENT()                                   \
  REQUIRE_REFERENCE();                                         \
  const Experiment& E = experiment();                          \
  ASSERT_TRUE(E.ok) << "the batch run did not go as planned:\n" << E.log

// an EMG validation for S01/walk_slow: envelopes (the SO activation delayed by 20 ms, scaled)
// in series emg_envelope.sto, and r / lag rows, as the emg stage will write them
void add_emg(const fs::path& db) {
  std::vector<SeriesRecord> series;
  {
    Store st(db.string(), false);
    series = st.series("S01", "walk_slow");
  }
  const SeriesRecord* so = nullptr;
  for (const auto& s : series)
    if (s.file == "so_activation.sto") so = &s;
  ASSERT_NE(so, nullptr);
  const Table& a = so->table;
  const std::vector<std::string> muscles{"soleus_r", "vasti_r"};
  std::vector<double> time(a.time.data(), a.time.data() + a.rows()), data;
  for (Eigen::Index r = 0; r < a.rows(); ++r)
    for (const auto& m : muscles) data.push_back(0.8 * a.data(std::max<Eigen::Index>(0, r - 2), a.column(m)) + 0.02);
  sqlite3* h = nullptr;
  sqlite3_open(db.c_str(), &h);
  const char* run_id =
      "(SELECT tr.id FROM trial_run tr JOIN trial t ON t.id = tr.trial_id JOIN subject s ON s.id = t.subject_id "
      "WHERE s.name = 'S01' AND t.name = 'walk_slow')";
  sqlite3_stmt* q = nullptr;
  const std::string sql = std::string("INSERT INTO series(trial_run_id, stage, file, name, in_degrees, labels, header, rows, cols, time, data) VALUES(") + run_id +
                          ", 'emg', 'emg_envelope.sto', 'emg envelopes', 0, 'soleus_r\tvasti_r', '', ?, 2, ?, ?)";
  ASSERT_EQ(sqlite3_prepare_v2(h, sql.c_str(), -1, &q, nullptr), SQLITE_OK) << sqlite3_errmsg(h);
  sqlite3_bind_int64(q, 1, static_cast<long long>(time.size()));
  sqlite3_bind_blob(q, 2, time.data(), static_cast<int>(sizeof(double) * time.size()), SQLITE_TRANSIENT);
  sqlite3_bind_blob(q, 3, data.data(), static_cast<int>(sizeof(double) * data.size()), SQLITE_TRANSIENT);
  ASSERT_EQ(sqlite3_step(q), SQLITE_DONE) << sqlite3_errmsg(h);
  sqlite3_finalize(q);
  sqlite3_close(h);
  exec_sql(db, std::string("INSERT INTO emg_validation(trial_run_id, muscle, channel, r, rmse, xcorr_max, lag_s, n) VALUES(") + run_id + ", 'soleus_r', 'SOL', 0.83, 0.05, 0.91, 0.02, 26);" +
                   "INSERT INTO emg_validation(trial_run_id, muscle, channel, r, rmse, xcorr_max, lag_s, n) VALUES(" + run_id + ", 'vasti_r', 'VL', 0.41, 0.11, 0.62, -0.01, 26);");
}

// CMC's states for S01/walk_slow, as stage "cmc" will store them: `/forceset/<muscle>/activation`
// columns (here SO's activations × 0.9)
void add_cmc(const fs::path& db) {
  std::vector<SeriesRecord> series;
  {
    Store st(db.string(), false);
    series = st.series("S01", "walk_slow");
  }
  const Table* a = nullptr;
  for (const auto& s : series)
    if (s.file == "so_activation.sto") a = &s.table;
  ASSERT_NE(a, nullptr);
  std::string labels;
  std::vector<double> data;
  for (Eigen::Index r = 0; r < a->rows(); ++r)
    for (int c = 0; c < a->cols(); ++c) data.push_back(0.9 * a->data(r, c));
  for (int c = 0; c < a->cols(); ++c) labels += (c ? "\t/forceset/" : "/forceset/") + a->labels[c] + "/activation";
  std::vector<double> time(a->time.data(), a->time.data() + a->rows());
  sqlite3* h = nullptr;
  sqlite3_open(db.c_str(), &h);
  sqlite3_stmt* q = nullptr;
  ASSERT_EQ(sqlite3_prepare_v2(h,
                               "INSERT INTO series(trial_run_id, stage, file, name, in_degrees, labels, header, rows, cols, time, data) VALUES((SELECT tr.id FROM trial_run tr JOIN trial t ON t.id = tr.trial_id "
                               "JOIN subject s ON s.id = t.subject_id WHERE s.name = 'S01' AND t.name = 'walk_slow'), "
                               "'cmc', 'cmc_states.sto', 'states', 0, ?, '', ?, ?, ?, ?)",
                               -1, &q, nullptr),
            SQLITE_OK);
  sqlite3_bind_text(q, 1, labels.c_str(), -1, SQLITE_TRANSIENT);
  sqlite3_bind_int64(q, 2, static_cast<long long>(time.size()));
  sqlite3_bind_int64(q, 3, a->cols());
  sqlite3_bind_blob(q, 4, time.data(), static_cast<int>(sizeof(double) * time.size()), SQLITE_TRANSIENT);
  sqlite3_bind_blob(q, 5, data.data(), static_cast<int>(sizeof(double) * data.size()), SQLITE_TRANSIENT);
  ASSERT_EQ(sqlite3_step(q), SQLITE_DONE) << sqlite3_errmsg(h);
  sqlite3_finalize(q);
  sqlite3_close(h);
}

fs::path copy_db(const Experiment& E, const std::string& tag) {
  const fs::path d = test::temp_dir(tag);
  fs::copy_file(E.db, d / "results.db");
  return d / "results.db";
}

// ---- the report's pages ------------------------------------------------------------------------

// the SVG elements of a page, each as its text
std::vector<std::string> svgs(const std::string& html) {
  std::vector<std::string> out;
  for (std::size_t p = 0; (p = html.find("<svg", p)) != std::string::npos;) {
    const std::size_t e = html.find("</svg>", p);
    if (e == std::string::npos) break;
    out.push_back(html.substr(p, e + 6 - p));
    p = e;
  }
  return out;
}

// every plot carries data: <rect class="data"> or a polyline class="data" with ≥ 2 finite points
void expect_plots_have_data(const std::string& html, const std::string& page) {
  const auto all = svgs(html);
  // a failed trial's page has its reason and no plot; every other page has plots
  if (html.find("class=\"failure\"") == std::string::npos) {
    EXPECT_FALSE(all.empty()) << page << " has no plot";
  }
  const std::regex poly("<polyline class=\"data\"[^>]*points=\"([^\"]*)\"");
  for (const auto& s : all) {
    bool data = s.find("<rect class=\"data\"") != std::string::npos;
    for (auto it = std::sregex_iterator(s.begin(), s.end(), poly); it != std::sregex_iterator(); ++it) {
      std::istringstream pts((*it)[1].str());
      std::string xy;
      int n = 0;
      while (pts >> xy) {
        double x = NAN, y = NAN;
        if (std::sscanf(xy.c_str(), "%lf,%lf", &x, &y) == 2 && std::isfinite(x) && std::isfinite(y)) ++n;
      }
      EXPECT_GE(n, 2) << page << ": a line with fewer than 2 points in " << s.substr(0, 200);
      data |= n >= 2;
    }
    EXPECT_TRUE(data) << page << ": a plot without data: " << s.substr(0, 300);
  }
}

TEST(Report, PagesShowTrialsFailuresFlagsAndPlots) {
  REQUIRE_EXPERIMENT();
  const fs::path db = copy_db(E, "report-pages");
  add_emg(db);
  add_cmc(db);
  const fs::path out = db.parent_path() / "report";
  ASSERT_EQ(sh(cohort_cmd("report " + db.string() + " --out " + out.string(), db.parent_path() / "log.txt")), 0)
      << slurp(db.parent_path() / "log.txt");
  const std::string index = slurp(out / "index.html");
  ASSERT_FALSE(index.empty());
  // status, the failed trial with its stage and reason, the flags, the stage times
  EXPECT_NE(index.find("<td>done</td><td class=\"num\">4</td>"), std::string::npos);
  EXPECT_NE(index.find("<td>failed</td><td class=\"num\">1</td>"), std::string::npos);
  const auto failed = index.find("<h2>Failed trials</h2>");
  ASSERT_NE(failed, std::string::npos);
  const std::string failed_section = index.substr(failed, index.find("<h2>All trials</h2>") - failed);
  EXPECT_NE(failed_section.find("S02/truncated"), std::string::npos) << failed_section;
  EXPECT_NE(failed_section.find("truncated.trc"), std::string::npos) << failed_section;
  EXPECT_NE(failed_section.find("<td>ik</td>"), std::string::npos) << failed_section;
  for (const char* metric : {"ik_marker_error_max_m", "id_residual_force_fraction", "so_reserve_share"})
    EXPECT_NE(index.find(metric), std::string::npos) << metric;
  for (const char* stage : {"<td>ik</td><td class=\"num\">4</td>", "<td>so</td><td class=\"num\">4</td>"})
    EXPECT_NE(index.find(stage), std::string::npos) << stage;
  expect_plots_have_data(index, "index.html");
  // trial pages: 5, the failed one with its reason, the done ones with angles, moments, activations
  std::vector<fs::path> pages;
  for (const auto& f : fs::directory_iterator(out / "trials")) pages.push_back(f.path());
  std::sort(pages.begin(), pages.end());
  ASSERT_EQ(pages.size(), 5u);
  for (const auto& p : pages) {
    const std::string html = slurp(p);
    if (p.filename().string().find("truncated") != std::string::npos) {
      EXPECT_NE(html.find("class=\"failure\""), std::string::npos);
      EXPECT_NE(html.find("truncated.trc"), std::string::npos);
      continue;
    }
    for (const char* h : {"Joint angles (IK)", "Joint moments (ID)", "Residuals", "Muscle activations", "Marker errors"})
      EXPECT_NE(html.find(h), std::string::npos) << p << " lacks " << h;
    for (const char* plot : {"aria-label=\"knee_angle_r\"", "aria-label=\"knee_angle_r_moment\"", "aria-label=\"soleus_r\""})
      EXPECT_NE(html.find(plot), std::string::npos) << p << " lacks " << plot;
    EXPECT_EQ(html.find("aria-label=\"hip_flexion_r_reserve\""), std::string::npos) << "a reserve plotted as a muscle";
    // the trial's automatic choices, with how each was made
    EXPECT_NE(html.find("<h2>Automatic choices</h2>"), std::string::npos) << p;
    EXPECT_NE(html.find("filter.cutoff_hz</td>"), std::string::npos) << p;
    EXPECT_NE(html.find("residual analysis of the markers"), std::string::npos) << p;
    expect_plots_have_data(html, p.filename().string());
  }
  // the EMG trial: envelope against SO with r and lag
  const std::string emg = slurp(out / "trials/0002_S01_walk_slow.html");
  EXPECT_NE(emg.find("EMG SOL: r = 0.83, lag = 0.020 s"), std::string::npos);
  EXPECT_NE(emg.find("<title>EMG</title>"), std::string::npos);
  EXPECT_NE(emg.find("Muscle activations (SO, CMC, EMG envelope)"), std::string::npos);
  EXPECT_NE(emg.find("<title>CMC</title>"), std::string::npos);
  // the population page: mean ± sd per speed, heat maps of activation and EMG r
  const std::string pop = slurp(out / "population_speed.html");
  EXPECT_NE(pop.find("slow (n=2)"), std::string::npos);
  EXPECT_NE(pop.find("fast (n=2)"), std::string::npos);
  EXPECT_NE(pop.find("Mean SO activation"), std::string::npos);
  EXPECT_NE(pop.find("soleus_r / slow: 0.83 r"), std::string::npos);  // the EMG r heat map cell
  EXPECT_NE(pop.find("class=\"band\""), std::string::npos);
  expect_plots_have_data(pop, "population_speed.html");
  // nothing the pages load comes from outside the folder
  for (const auto& f : fs::recursive_directory_iterator(out))
    if (f.path().extension() == ".html") {
      const std::string html = slurp(f.path());
      EXPECT_EQ(html.find("<script"), std::string::npos) << f.path();
      EXPECT_EQ(html.find("src=\"http"), std::string::npos) << f.path();
      EXPECT_EQ(html.find("<link"), std::string::npos) << f.path();
      // every link leads to a page of the folder
      const std::regex href("href=\"([^\"]*)\"");
      for (auto it = std::sregex_iterator(html.begin(), html.end(), href); it != std::sregex_iterator(); ++it) {
        const std::string target = (*it)[1].str();
        EXPECT_TRUE(fs::exists(f.path().parent_path() / target)) << f.path() << " links to a missing " << target;
      }
    }
}

// ---- headless Chromium -------------------------------------------------------------------------

std::string chromium_binary() {
  for (const char* c : {"chromium", "chromium-browser"})
    if (sh(std::string("command -v ") + c + " > /dev/null 2>&1") == 0) return c;
  return "";
}

fs::path artifacts_dir() {
  if (const char* a = std::getenv("COHORT_ARTIFACTS"); a && *a) return fs::path(a) / "report";
  return fs::path(COHORT_BINARY).parent_path() / "test-artifacts/report";
}

// Opens each page in headless Chromium: no console message, no failed load, and every plot of
// the DOM Chromium built has its data; then screenshots (page, png) kept as artifacts
void check_in_chromium(const std::string& chromium, const fs::path& work, const std::vector<fs::path>& pages,
                       const std::vector<std::pair<fs::path, fs::path>>& screenshots) {
  const std::string flags = " --headless --disable-gpu --no-sandbox --no-first-run --disable-extensions --user-data-dir=" +
                            (work / "chromium-profile").string() + " --enable-logging=stderr --v=0 ";
  int n = 0;
  for (const auto& p : pages) {
    const fs::path dom = work / ("dom" + std::to_string(n) + ".html");
    const fs::path err = work / ("err" + std::to_string(n++) + ".txt");
    ASSERT_EQ(sh("timeout 120 " + chromium + flags + "--dump-dom file://" + p.string() + " > " + dom.string() + " 2> " +
                 err.string()),
              0)
        << slurp(err);
    const std::string log = slurp(err);
    // Chromium writes a page's console messages (errors, failed loads) as CONSOLE lines
    EXPECT_EQ(log.find("CONSOLE"), std::string::npos) << p << ":\n" << log;
    EXPECT_EQ(log.find("Failed to load"), std::string::npos) << p << ":\n" << log;
    // the DOM as Chromium built it holds the plots and their data
    const std::string html = slurp(dom);
    EXPECT_NE(html.find("</main>"), std::string::npos) << p;
    expect_plots_have_data(html, p.filename().string() + " (Chromium's DOM)");
  }
  for (const auto& [page, png] : screenshots) {
    fs::create_directories(png.parent_path());
    fs::remove(png);
    ASSERT_EQ(sh("cd " + png.parent_path().string() + " && timeout 120 " + chromium + flags +
                 "--hide-scrollbars --window-size=1366,4200 --screenshot=" + png.string() + " file://" + page.string() +
                 " > /dev/null 2>&1"),
              0);
    ASSERT_TRUE(fs::exists(png)) << png;
    EXPECT_GT(fs::file_size(png), 20000u) << png << " looks empty";
    std::cout << "screenshot: " << png.string() << "\n";
  }
}

TEST(Report, OpensInHeadlessChromiumWithoutConsoleErrors) {
  const std::string chromium = chromium_binary();
  if (chromium.empty()) {
    if (std::getenv("CI")) FAIL() << "chromium is not installed, and CI is set (scripts/packages-test.txt lists it)";
    GTEST_SKIP() << "Report.OpensInHeadlessChromiumWithoutConsoleErrors: chromium is not installed "
                    "(apt-get install chromium)";
  }
  REQUIRE_EXPERIMENT();
  const fs::path db = copy_db(E, "report-chromium");
  add_emg(db);
  const fs::path out = db.parent_path() / "report";
  ASSERT_EQ(sh(cohort_cmd("report " + db.string() + " --out " + out.string(), db.parent_path() / "log.txt")), 0);
  std::vector<fs::path> pages{out / "index.html", out / "population_speed.html"};
  for (const auto& f : fs::directory_iterator(out / "trials")) pages.push_back(f.path());
  const fs::path art = artifacts_dir();
  check_in_chromium(chromium, db.parent_path(), pages,
                    {{out / "index.html", art / "overview.png"},
                     {out / "trials/0002_S01_walk_slow.html", art / "trial_S01_walk_slow.png"}});
}

// ---- stats --compare, --by muscle, --pass-only --------------------------------------------------

std::vector<std::vector<std::string>> read_csv(const std::string& text) {
  std::vector<std::vector<std::string>> rows;
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line)) {
    std::vector<std::string> r;
    std::string cell;
    std::istringstream ls(line);
    while (std::getline(ls, cell, ',')) r.push_back(cell);
    if (!line.empty() && line.back() == ',') r.push_back("");
    rows.push_back(r);
  }
  return rows;
}

TEST(Stats, CompareSpeedsFromTheDatabase) {
  REQUIRE_EXPERIMENT();
  const fs::path log = E.dir / "compare.csv";
  ASSERT_EQ(sh(cohort_cmd("stats " + E.db.string() + " --compare condition.speed --outcome so_peak --csv", log)), 0) << slurp(log);
  const auto rows = read_csv(slurp(log));
  ASSERT_GT(rows.size(), 1u);
  ASSERT_EQ(rows[0][0], "variable");
  ASSERT_EQ(rows[0][4], "estimate");
  // the paired difference fast − slow of soleus_r's peak, from the series read independently
  Store st(E.db.string(), false);
  double diff = 0;
  for (const char* s : {"S01", "S02"}) {
    double peak[2];
    int i = 0;
    for (const char* t : {"walk_fast", "walk_slow"})
      for (const auto& se : st.series(s, t))
        if (se.file == "so_activation.sto") peak[i++] = se.table.data.col(se.table.column("soleus_r")).maxCoeff();
    ASSERT_EQ(i, 2);
    diff += (peak[0] - peak[1]) / 2;
  }
  bool paired = false, anova = false, friedman = false, reserve = false;
  for (const auto& r : rows) {
    reserve |= r[0].find("reserve") != std::string::npos;
    if (r[0] != "soleus_r") continue;
    if (r[1] == "paired") {
      paired = true;
      EXPECT_EQ(r[2], "slow - fast");  // conditions sorted: fast, slow; the difference b − a
      EXPECT_NEAR(std::stod(r[4]), -diff, 1e-9 + 1e-6 * std::fabs(diff));
      EXPECT_EQ(r[3], "2");
    }
    if (r[1] == "rm_anova") {
      anova = true;
      EXPECT_EQ(r[3], "2");
      EXPECT_EQ(r[9], "1");   // df1 = k − 1
      EXPECT_EQ(r[10], "1");  // df2 = (n − 1)(k − 1)
      EXPECT_EQ(r[14], "partial_eta2");
    }
    if (r[1] == "friedman") {
      friedman = true;
      EXPECT_EQ(r[14], "kendall_w");
    }
  }
  EXPECT_TRUE(paired && anova && friedman);
  EXPECT_FALSE(reserve) << "reserves are not muscles";
  // an ergonomic index: ∫Σ muscle force dt, one variable, positive
  ASSERT_EQ(sh(cohort_cmd("stats " + E.db.string() + " --compare condition.speed --outcome muscle_load --csv", log)), 0) << slurp(log);
  const auto load = read_csv(slurp(log));
  ASSERT_GE(load.size(), 3u);
  EXPECT_EQ(load[1][0], "muscle_load");
  EXPECT_GT(std::stod(load[1][4]), 0);
  // bad requests say what is wrong
  EXPECT_EQ(sh(cohort_cmd("stats " + E.db.string() + " --compare speed", log)), 1);
  EXPECT_NE(slurp(log).find("condition.KEY"), std::string::npos);
  EXPECT_EQ(sh(cohort_cmd("stats " + E.db.string() + " --compare condition.speed --outcome nonsense", log)), 1);
  EXPECT_NE(slurp(log).find("unknown outcome 'nonsense'"), std::string::npos);
  EXPECT_EQ(sh(cohort_cmd("stats " + E.db.string() + " --compare condition.colour", log)), 1);
  EXPECT_NE(slurp(log).find("condition 'colour'"), std::string::npos);
}

TEST(Stats, EmgSummaryByMuscleAndPassOnly) {
  REQUIRE_EXPERIMENT();
  const fs::path db = copy_db(E, "stats-emg");
  const fs::path log = db.parent_path() / "log.txt";
  add_emg(db);
  ASSERT_EQ(sh(cohort_cmd("stats " + db.string() + " --by muscle --csv", log)), 0) << slurp(log);
  const auto rows = read_csv(slurp(log));
  bool r_row = false, lag_row = false;
  for (const auto& r : rows) {
    if (r[0] == "soleus_r" && r[1] == "emg_r") {
      r_row = true;
      EXPECT_EQ(r[2], "1");
      EXPECT_NEAR(std::stod(r[5]), 0.83, 1e-12);
    }
    if (r[0] == "vasti_r" && r[1] == "emg_lag_s") {
      lag_row = true;
      EXPECT_NEAR(std::stod(r[5]), -0.01, 1e-12);
    }
  }
  EXPECT_TRUE(r_row && lag_row) << slurp(log);
  // by condition: the one EMG trial is slow
  ASSERT_EQ(sh(cohort_cmd("stats " + db.string() + " --by condition --csv", log)), 0);
  const std::string by_cond = slurp(log);
  EXPECT_NE(by_cond.find("speed=slow,emg_r,2,,,0.62,"), std::string::npos) << by_cond;
  // --pass-only: a trial failing a flag leaves the summaries
  exec_sql(db, "UPDATE quality SET pass = 0 WHERE metric = 'ik_marker_error_max_m' AND trial_run_id = "
               "(SELECT tr.id FROM trial_run tr JOIN trial t ON t.id = tr.trial_id JOIN subject s ON s.id = t.subject_id "
               "WHERE s.name = 'S01' AND t.name = 'walk_slow')");
  ASSERT_EQ(sh(cohort_cmd("stats " + db.string() + " --csv", log)), 0);
  EXPECT_NE(slurp(log).find("all,ik_marker_error_max_m,4,3,0.750"), std::string::npos) << slurp(log);
  ASSERT_EQ(sh(cohort_cmd("stats " + db.string() + " --csv --pass-only", log)), 0);
  const std::string pass_only = slurp(log);
  EXPECT_NE(pass_only.find("all,ik_marker_error_max_m,3,3,1.000"), std::string::npos) << pass_only;
  EXPECT_EQ(pass_only.find("emg_r"), std::string::npos) << "the EMG trial fails a flag";
  ASSERT_EQ(sh(cohort_cmd("stats " + db.string() + " --compare condition.speed --pass-only --csv", log)), 0);
  EXPECT_NE(slurp(log).find("soleus_r,mean,fast,1,"), std::string::npos) << "S01 lacks slow: left out";
}

// ---- many trials: the same report, made from copied rows -----------------------------------------

TEST(Report, ManyTrialsFromCopiedRows) {
  REQUIRE_EXPERIMENT();
  const fs::path db = copy_db(E, "report-many");
  // 40 more trials: the rows of the 4 done ones copied under new subjects (as bench/report_bench)
  std::ostringstream sql;
  sql << "BEGIN;";
  for (int i = 0; i < 40; ++i) {
    const std::string subj = "B" + std::to_string(i / 4), trial = "copy" + std::to_string(i);
    const std::string tmpl = "(SELECT id FROM trial_run WHERE status = 'done' AND inputs_sha256 <> 'copy' ORDER BY id LIMIT 1 OFFSET " +
                             std::to_string(i % 4) + ")";
    sql << "INSERT OR IGNORE INTO subject(name, mass_kg, height_m, model) VALUES('" << subj << "', 72.6, 1.8, '');"
        << "INSERT INTO trial(subject_id, name, inputs_sha256) SELECT id, '" << trial << "', 'copy' FROM subject WHERE name = '" << subj << "';"
        << "INSERT INTO trial_condition SELECT last_insert_rowid(), key, value FROM trial_condition WHERE trial_id = "
        << "(SELECT trial_id FROM trial_run WHERE id = " << tmpl << ");"
        << "INSERT INTO trial_run(trial_id, run_id, parameter_set_id, inputs_sha256, status, stage, error, wall_s, finished) "
        << "SELECT (SELECT MAX(id) FROM trial), run_id, parameter_set_id, 'copy', status, stage, error, wall_s, finished FROM trial_run WHERE id = " << tmpl << ";";
    for (const char* t : {"stage_result", "quality", "series"})
      sql << "CREATE TEMP TABLE IF NOT EXISTS c_" << t << " AS SELECT * FROM " << t << " WHERE 0;"
          << "DELETE FROM c_" << t << "; INSERT INTO c_" << t << " SELECT * FROM " << t << " WHERE trial_run_id = " << tmpl << ";"
          << "UPDATE c_" << t << " SET trial_run_id = (SELECT MAX(id) FROM trial_run);"
          << "INSERT INTO " << t << " SELECT * FROM c_" << t << ";";
  }
  sql << "COMMIT;";
  exec_sql(db, sql.str());
  const fs::path out = db.parent_path() / "report";
  ASSERT_EQ(sh(cohort_cmd("report " + db.string() + " --out " + out.string(), db.parent_path() / "log.txt")), 0);
  EXPECT_NE(slurp(db.parent_path() / "log.txt").find("45 trials, 1 failed"), std::string::npos) << slurp(db.parent_path() / "log.txt");
  int pages = 0;
  for (const auto& f : fs::directory_iterator(out / "trials")) {
    (void)f;
    ++pages;
  }
  EXPECT_EQ(pages, 45);
  const std::string pop = slurp(out / "population_speed.html");
  EXPECT_NE(pop.find("slow (n=22)"), std::string::npos);
  EXPECT_NE(pop.find("fast (n=22)"), std::string::npos);
  const std::string index = slurp(out / "index.html");
  EXPECT_NE(index.find("<td>done</td><td class=\"num\">44</td>"), std::string::npos);
}

}  // namespace

// ---- the bundled example --------------------------------------------------------------------

// a small bundled example (cohort synth), run through the chain; `drop_cmc` leaves stage cmc out
fs::path run_example(const std::string& tag, const std::string& synth_args, bool drop_cmc) {
  const fs::path d = test::temp_dir(tag) / "example";
  EXPECT_EQ(sh(cohort_cmd("synth " + d.string() + " --model " + std::string(COHORT_SOURCE_DIR) +
                              "/datasets/models/upper_limb.osim " + synth_args,
                          d.parent_path() / "synth.txt")),
            0)
      << slurp(d.parent_path() / "synth.txt");
  if (drop_cmc) {
    std::string m = slurp(d / "manifest.toml");
    const std::string with = "\"so\", \"cmc\", \"emg\"";
    m.replace(m.find(with), with.size(), "\"so\", \"emg\"");
    std::ofstream(d / "manifest.toml") << m;
  }
  EXPECT_EQ(sh(cohort_cmd("run " + (d / "manifest.toml").string(), d.parent_path() / "run.txt")), 0)
      << slurp(d.parent_path() / "run.txt");
  return d;
}

TEST(Report, TheBundledExampleOpensInHeadlessChromium) {
  const std::string chromium = chromium_binary();
  if (chromium.empty()) {
    if (std::getenv("CI")) FAIL() << "chromium is not installed, and CI is set (scripts/packages-test.txt lists it)";
    GTEST_SKIP() << "Report.TheBundledExampleOpensInHeadlessChromium: chromium is not installed (apt-get install chromium)";
  }
  const fs::path d = run_example("report-example", "--subjects 2 --targets 1", false);
  const fs::path out = d.parent_path() / "report";
  ASSERT_EQ(sh(cohort_cmd("report " + (d / "out/results.db").string() + " --out " + out.string(), d.parent_path() / "log.txt")), 0)
      << slurp(d.parent_path() / "log.txt");
  std::vector<fs::path> pages{out / "index.html", out / "population_device.html"};
  for (const auto& f : fs::directory_iterator(out / "trials")) pages.push_back(f.path());
  ASSERT_EQ(pages.size(), 6u);  // 2 subjects x 1 target x 2 devices
  const fs::path art = artifacts_dir();
  check_in_chromium(chromium, d.parent_path(), pages,
                    {{out / "index.html", art / "example_overview.png"}, {pages.back(), art / "example_trial.png"}});
}

TEST(Stats, TheExampleDeviceDifferenceIsFoundAndSessionsDoNotDiffer) {
  // the generator builds in a difference between devices (the handheld device's weight on the
  // hand) and none between sessions (repetitions of the same reaches): over seeds, the
  // repeated-measures ANOVA on each muscle's peak SO activation finds the first for the muscles
  // that carry the arm, and rejects "no session difference" at about its nominal 5 %
  int session_tests = 0, session_rejections = 0, device_tests = 0, device_found = 0;
  for (int seed = 1; seed <= 4; ++seed) {
    const fs::path d = run_example("stats-example-" + std::to_string(seed),
                                   "--subjects 6 --targets 1 --repetitions 2 --duration 1.2 --seed " + std::to_string(seed),
                                   true);
    const fs::path db = d / "out/results.db";
    for (const char* key : {"session", "device"}) {
      const fs::path csv = d.parent_path() / (std::string(key) + ".csv");
      ASSERT_EQ(sh(cohort_cmd("stats " + db.string() + " --compare condition." + key + " --outcome so_peak --csv", csv)), 0)
          << slurp(csv);
      for (const auto& r : read_csv(slurp(csv))) {
        if (r.size() < 13 || r[1] != "rm_anova" || r[11].empty()) continue;
        const double p = std::stod(r[11]);
        if (std::string(key) == "session") {
          ++session_tests;
          session_rejections += p < 0.05;
        } else if (r[0] == "DELT1" || r[0] == "DELT2" || r[0] == "SUPSP" || r[0] == "BIClong" || r[0] == "BRA") {
          ++device_tests;
          device_found += p < 0.05;
        }
      }
    }
  }
  std::cout << "sessions: " << session_rejections << " of " << session_tests << " muscle tests at p < 0.05; devices: "
            << device_found << " of " << device_tests << "\n";
  ASSERT_GT(session_tests, 30);
  // nominal 5 %; the muscles of one experiment are correlated, so the band is wide
  EXPECT_LE(session_rejections, static_cast<int>(0.15 * session_tests));
  EXPECT_GE(device_found, static_cast<int>(0.9 * device_tests));
}

}  // namespace cohort
