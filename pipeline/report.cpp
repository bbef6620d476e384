#include "pipeline/report.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>

#include "model/error.hpp"
#include "pipeline/compare.hpp"
#include "pipeline/store.hpp"
#include "pipeline/svg.hpp"

namespace cohort {

namespace {

namespace fs = std::filesystem;
using svg::escape;

constexpr int kNormPoints = 101;  // 0, 1, ..., 100 % of the trial

struct EmgRow {
  std::string muscle, channel;
  double r = NAN, rmse = NAN, xcorr = NAN, lag = NAN;
  long long n = 0;
};

struct TrialInfo {
  std::string subject, trial;
  long long run_id = 0;
  std::string status, stage, error;
  double wall_s = NAN;
  std::map<std::string, std::string> condition;
  std::vector<QualityRecord> quality;
  std::vector<ChoiceRecord> choices;  ///< the automatic choices made for it (issue 11)
  std::vector<StageRecord> stages;
  std::vector<EmgRow> emg;
  std::string page;  ///< relative to the report folder
  int failed_flags = 0;
};

// a variable's time-normalised curves summed over trials (for mean ± sd)
struct Accumulator {
  std::vector<double> sum = std::vector<double>(kNormPoints, 0.0), sum2 = std::vector<double>(kNormPoints, 0.0);
  int n = 0;
};

// per condition key: per value: per section ("ik", "id", "so"): per variable
struct Population {
  std::map<std::string, std::map<std::string, std::map<std::string, std::map<std::string, Accumulator>>>> curves;
  std::map<std::string, std::vector<std::string>> order;  ///< section -> variables, first seen first
  std::map<std::string, std::map<std::string, std::map<std::string, std::pair<double, int>>>> emg_r;  ///< key, value, muscle
  std::map<std::string, std::map<std::string, int>> trials;  ///< key, value -> done trials
};

const char* kCss = R"css(
body{font:14px/1.4 system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0;color:#111;background:#fff}
nav{background:#f2f2f2;border-bottom:1px solid #ccc;padding:6px 16px}
nav a{margin-right:14px;color:#0072B2;text-decoration:none}
main{max-width:1500px;margin:0 auto;padding:8px 16px 40px}
h1{font-size:22px;margin:12px 0 4px}h2{font-size:18px;margin:22px 0 6px;border-bottom:1px solid #ddd}
h3{font-size:15px;margin:14px 0 4px}
.grid{display:grid;grid-template-columns:repeat(auto-fill,minmax(390px,1fr));gap:6px 10px}
table{border-collapse:collapse;margin:6px 0}td,th{border:1px solid #ccc;padding:2px 8px;text-align:left;vertical-align:top}
th{background:#f6f6f6}td.num{text-align:right;font-variant-numeric:tabular-nums}
.pass{color:#006e50}.fail{color:#b34700;font-weight:600}
.failure{border-left:5px solid #D55E00;background:#fff3ea;padding:8px 12px;margin:10px 0}
.muted{color:#555}
svg.plot{background:#fff;max-width:100%;height:auto}
svg .t{font:600 13px sans-serif}svg .st{font:11px sans-serif;fill:#333}
svg .xt{font:10px sans-serif;text-anchor:middle;fill:#333}svg .yt{font:10px sans-serif;text-anchor:end;fill:#333}
svg .xl,svg .yl{font:11px sans-serif;text-anchor:middle;fill:#222}
svg .lg{font:10px sans-serif;fill:#222}svg .rt{font:9px sans-serif;text-anchor:end;fill:#444}
svg .bl{font:11px sans-serif;text-anchor:end;fill:#222}svg .bv{font:10px sans-serif;fill:#222}
svg .ct{font:10px sans-serif;fill:#222}svg .cv{font:9px sans-serif;text-anchor:middle}
svg .frame{fill:none;stroke:#999}svg .gl{stroke:#e6e6e6}svg .ref{stroke:#555;stroke-dasharray:3 3}
svg .band{fill-opacity:.18;stroke:none}
)css";

std::string num(double v, const char* f = "{:.4g}") { return std::isfinite(v) ? fmt::format(fmt::runtime(f), v) : ""; }

std::string safe_name(const std::string& s) {
  std::string o;
  for (char c : s) o += (std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_') ? c : '_';
  return o.substr(0, 60);
}

std::string condition_text(const std::map<std::string, std::string>& c) {
  std::string s;
  for (const auto& [k, v] : c) s += (s.empty() ? "" : ", ") + k + "=" + v;
  return s;
}

class Page {
 public:
  Page(const std::string& title, const std::string& root, const std::string& nav) {
    s_ << "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
       << "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
       << "<title>" << escape(title) << "</title><style>" << kCss << "</style></head><body>\n<nav>";
    std::string n = nav;
    for (std::size_t p = 0; (p = n.find("@ROOT@", p)) != std::string::npos;) n.replace(p, 6, root);
    s_ << n << "</nav>\n<main>\n<h1>" << escape(title) << "</h1>\n";
  }
  Page& operator<<(const std::string& t) {
    s_ << t;
    return *this;
  }
  void plot(const std::string& svg) {
    s_ << svg << "\n";
    ++plots;
  }
  void write(const fs::path& p) {
    s_ << "</main></body></html>\n";
    std::ofstream f(p, std::ios::binary);
    f << s_.str();
    if (!f) throw InputError(p.string(), 0, "cannot write the report page");
  }
  int plots = 0;

 private:
  std::ostringstream s_;
};

const SeriesRecord* find_series(const std::vector<SeriesRecord>& all, const std::string& file) {
  for (const auto& s : all)
    if (s.file == file) return &s;
  return nullptr;
}

// the CMC activations: a table of stage "cmc" whose file names activations, else its states
// (`/forceset/<muscle>/activation` columns), else any table of stage "cmc"
const SeriesRecord* find_cmc(const std::vector<SeriesRecord>& all) {
  const SeriesRecord *states = nullptr, *any = nullptr;
  for (const auto& s : all)
    if (s.stage == "cmc") {
      if (s.file.find("activation") != std::string::npos) return &s;
      if (!states && s.file.find("states") != std::string::npos) states = &s;
      if (!any) any = &s;
    }
  return states ? states : any;
}

int muscle_column(const Table& t, const std::string& m) {
  const int c = t.find(m, "activation");
  return c >= 0 ? c : t.column(m);
}

std::vector<double> column(const Table& t, int c, double scale = 1) {
  std::vector<double> v(static_cast<std::size_t>(t.rows()));
  for (Eigen::Index r = 0; r < t.rows(); ++r) v[r] = t.data(r, c) * scale;
  return v;
}
std::vector<double> times(const Table& t) { return {t.time.data(), t.time.data() + t.rows()}; }

// column c at 0..100 % of the table's time span (linear interpolation)
std::vector<double> normalised(const Table& t, int c) {
  std::vector<double> out(kNormPoints, NAN);
  const Eigen::Index n = t.rows();
  if (n == 0) return out;
  const double t0 = t.time[0], t1 = t.time[n - 1];
  Eigen::Index i = 0;
  for (int k = 0; k < kNormPoints; ++k) {
    const double tt = t0 + (t1 - t0) * k / (kNormPoints - 1);
    while (i + 1 < n - 1 && t.time[i + 1] < tt) ++i;
    if (n == 1) {
      out[k] = t.data(0, c);
      continue;
    }
    const double a = t.time[i], b = t.time[i + 1];
    const double f = b > a ? std::clamp((tt - a) / (b - a), 0.0, 1.0) : 0.0;
    out[k] = t.data(i, c) * (1 - f) + t.data(i + 1, c) * f;
  }
  return out;
}

std::string unit_of(const Table& t, const std::string& label, const std::string& file) {
  if (file == "id.sto") return label.ends_with("_force") ? "N" : "N·m";
  if (label.ends_with("_tx") || label.ends_with("_ty") || label.ends_with("_tz")) return "m";
  return t.in_degrees ? "deg" : "rad";
}

std::string quality_table(const std::vector<QualityRecord>& q) {
  std::string s = "<table><tr><th>flag</th><th>value</th><th>threshold</th><th>result</th></tr>";
  for (const auto& r : q)
    s += fmt::format("<tr><td>{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"{}\">{}</td></tr>",
                     escape(r.metric), num(r.value), num(r.threshold), r.pass ? "pass" : "fail", r.pass ? "pass" : "FAIL");
  return s + "</table>\n";
}

// ---- one trial ----
int write_trial_page(const TrialInfo& ti, const std::vector<SeriesRecord>& series, const fs::path& out,
                     const std::string& nav, Population& pop) {
  Page pg("Trial " + ti.subject + "/" + ti.trial, "../", nav);
  pg << fmt::format("<p>status <b class=\"{}\">{}</b>{}{} &middot; conditions: {}</p>\n",
                    ti.status == "done" ? "pass" : "fail", escape(ti.status),
                    ti.stage.empty() ? "" : " &middot; stage " + escape(ti.stage),
                    std::isfinite(ti.wall_s) ? fmt::format(" &middot; {:.2f} s", ti.wall_s) : "",
                    ti.condition.empty() ? "none" : escape(condition_text(ti.condition)));
  if (ti.status == "failed")
    pg << "<div class=\"failure\"><b>Failed in stage " << escape(ti.stage) << "</b><br>" << escape(ti.error) << "</div>\n";
  if (!ti.stages.empty()) {
    pg << "<h2>Stages</h2><table><tr><th>stage</th><th>status</th><th>iterations</th><th>wall (s)</th><th>message</th></tr>";
    for (const auto& s : ti.stages)
      pg << fmt::format("<tr><td>{}</td><td class=\"{}\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td>{}</td></tr>",
                        escape(s.stage), s.status == "failed" ? "fail" : "pass", escape(s.status), s.iterations,
                        num(s.wall_s, "{:.3f}"), escape(s.message));
    pg << "</table>\n";
  }
  if (!ti.quality.empty()) pg << "<h2>Trust flags</h2>" << quality_table(ti.quality);
  if (!ti.choices.empty()) {
    pg << "<h2>Automatic choices</h2><table><tr><th>choice</th><th>value</th><th>how</th></tr>";
    for (const auto& c : ti.choices)
      pg << fmt::format("<tr><td>{}</td><td class=\"num\">{}</td><td>{}</td></tr>", escape(c.name), num(c.value),
                        escape(c.note));
    pg << "</table>\n";
  }

  const SeriesRecord* ik = find_series(series, "ik.mot");
  const SeriesRecord* err = find_series(series, "ik_marker_errors.sto");
  const SeriesRecord* id = find_series(series, "id.sto");
  const SeriesRecord* so = find_series(series, "so_activation.sto");
  const SeriesRecord* cmc = find_cmc(series);
  const SeriesRecord* emg = find_series(series, "emg_envelope.sto");
  std::vector<std::pair<std::string, std::string>> done_cond(ti.condition.begin(), ti.condition.end());
  auto accumulate = [&](const std::string& section, const std::string& var, const Table& t, int c) {
    if (done_cond.empty()) return;
    const std::vector<double> v = normalised(t, c);
    auto& order = pop.order[section];
    if (std::find(order.begin(), order.end(), var) == order.end()) order.push_back(var);
    for (const auto& [k, val] : done_cond) {
      Accumulator& a = pop.curves[k][val][section][var];
      for (int i = 0; i < kNormPoints; ++i) {
        a.sum[i] += v[i];
        a.sum2[i] += v[i] * v[i];
      }
      ++a.n;
    }
  };
  if (ti.status == "done")
    for (const auto& [k, val] : done_cond) ++pop.trials[k][val];

  if (err) {
    const Table& t = err->table;
    svg::LinePlot p;
    p.title = "Marker errors";
    p.x_label = "time (s)";
    p.y_label = "error (mm)";
    int ci = 0;
    for (const char* lab : {"marker_error_RMS", "marker_error_max"}) {
      const int c = t.column(lab);
      if (c >= 0) p.lines.push_back({lab == std::string("marker_error_RMS") ? "RMS" : "max", times(t), column(t, c, 1e3), {}, {}, ci, false});
      ++ci;
    }
    for (const auto& q : ti.quality)
      if (q.metric == "ik_marker_error_max_m") p.references.push_back({q.threshold * 1e3, "max threshold"});
      else if (q.metric == "ik_marker_error_rms_m") p.references.push_back({q.threshold * 1e3, "RMS threshold"});
    if (!p.lines.empty()) {
      pg << "<h2>Marker errors</h2><div class=\"grid\">";
      pg.plot(svg::line_plot(p));
      pg << "</div>\n";
    }
  }
  if (ik) {
    const Table& t = ik->table;
    pg << "<h2>Joint angles (IK)</h2><div class=\"grid\">";
    for (int c = 0; c < t.cols(); ++c) {
      svg::LinePlot p;
      p.title = t.labels[c];
      p.x_label = "time (s)";
      p.y_label = unit_of(t, t.labels[c], ik->file);
      p.lines.push_back({t.labels[c], times(t), column(t, c), {}, {}, 0, false});
      pg.plot(svg::line_plot(p));
      accumulate("ik", t.labels[c], t, c);
    }
    pg << "</div>\n";
  }
  if (id) {
    const Table& t = id->table;
    // the root joint's generalized forces are the residuals (the first column's joint)
    const std::string root = t.cols() ? t.labels[0].substr(0, t.labels[0].find('_')) + "_" : "";
    for (int pass = 0; pass < 2; ++pass) {
      pg << (pass == 0 ? "<h2>Residuals (root joint, ID)</h2>" : "<h2>Joint moments (ID)</h2>") << "<div class=\"grid\">";
      if (pass == 0) {
        std::string q;
        for (const auto& r : ti.quality)
          if (r.metric.rfind("id_residual", 0) == 0)
            q += fmt::format("{} {} (threshold {}, {}); ", r.metric, num(r.value), num(r.threshold), r.pass ? "pass" : "FAIL");
        if (!q.empty()) pg << "<p class=\"muted\" style=\"grid-column:1/-1\">" << escape(q) << "</p>";
      }
      for (int c = 0; c < t.cols(); ++c) {
        const bool is_root = !root.empty() && t.labels[c].rfind(root, 0) == 0;
        if (is_root != (pass == 0)) continue;
        svg::LinePlot p;
        p.title = t.labels[c];
        p.x_label = "time (s)";
        p.y_label = unit_of(t, t.labels[c], id->file);
        p.lines.push_back({t.labels[c], times(t), column(t, c), {}, {}, pass == 0 ? 1 : 0, false});
        pg.plot(svg::line_plot(p));
        accumulate("id", t.labels[c], t, c);
      }
      pg << "</div>\n";
    }
  }
  if (so || cmc || emg) {
    // muscles: SO's, else CMC's, else the EMG envelopes' columns
    std::vector<std::string> muscles;
    const SeriesRecord* base = so ? so : cmc ? cmc : emg;
    for (const auto& l : base->table.labels) {
      const LabelKey key = canonical_label(l);
      const std::string m = key.quantity == "activation" ? key.name : l;
      if (is_muscle_column(m)) muscles.push_back(m);
    }
    pg << "<h2>Muscle activations" << (so ? " (SO" : " (") << (cmc ? ", CMC" : "") << (emg ? ", EMG envelope" : "")
       << ")</h2><div class=\"grid\">";
    for (const auto& m : muscles) {
      svg::LinePlot p;
      p.title = m;
      p.x_label = "time (s)";
      p.y_label = "activation";
      if (so)
        if (const int c = muscle_column(so->table, m); c >= 0) {
          p.lines.push_back({"SO", times(so->table), column(so->table, c), {}, {}, 0, false});
          accumulate("so", m, so->table, c);
        }
      if (cmc)
        if (const int c = muscle_column(cmc->table, m); c >= 0)
          p.lines.push_back({"CMC", times(cmc->table), column(cmc->table, c), {}, {}, 1, true});
      const EmgRow* er = nullptr;
      for (const auto& e : ti.emg)
        if (e.muscle == m) er = &e;
      if (emg) {
        int c = emg->table.column(m);
        if (c < 0 && er) c = emg->table.column(er->channel);
        if (c >= 0) p.lines.push_back({"EMG", times(emg->table), column(emg->table, c), {}, {}, 6, false});
      }
      if (er) {
        p.subtitle = fmt::format("EMG {}: r = {}, lag = {} s, rmse = {}", er->channel, num(er->r, "{:.2f}"),
                                 num(er->lag, "{:.3f}"), num(er->rmse, "{:.3f}"));
        for (const auto& [k, val] : done_cond) {
          auto& cell = pop.emg_r[k][val][m];
          if (std::isfinite(er->r)) {
            cell.first += er->r;
            ++cell.second;
          }
        }
      }
      if (!p.lines.empty()) pg.plot(svg::line_plot(p));
    }
    pg << "</div>\n";
  }
  if (ti.status == "done" && series.empty()) pg << "<p class=\"muted\">No stored time series for this trial.</p>\n";
  pg.write(out);
  return pg.plots;
}

// ---- population pages ----
int write_population_page(const std::string& key, const Population& pop, const fs::path& out, const std::string& nav) {
  Page pg("Population: condition " + key, "", nav);
  const auto& by_value = pop.curves.at(key);
  std::vector<std::string> values;
  for (const auto& [v, _] : by_value) values.push_back(v);
  std::string counts;
  for (const auto& v : values) {
    const auto it = pop.trials.find(key);
    const int n = it == pop.trials.end() || !it->second.count(v) ? 0 : it->second.at(v);
    counts += fmt::format("{}{} = {} ({} trials)", counts.empty() ? "" : ", ", escape(key), escape(v), n);
  }
  pg << "<p>" << counts
     << ". Curves: mean &plusmn; sd over the done trials of each condition, each trial time-normalised to 0&ndash;100 % "
        "of its duration.</p>\n";
  const auto label = [&](const std::string& v) {
    const auto it = pop.trials.find(key);
    const int n = it == pop.trials.end() || !it->second.count(v) ? 0 : it->second.at(v);
    return fmt::format("{} (n={})", v, n);
  };
  // heat maps
  if (pop.order.count("so")) {
    svg::HeatMap h;
    h.title = "Mean SO activation, muscles × " + key;
    h.unit = "activation";
    h.cols = values;
    h.rows = pop.order.at("so");
    double hi = 0;
    for (const auto& m : h.rows)
      for (const auto& v : values) {
        double val = NAN;
        const auto& sec = by_value.at(v);
        if (sec.count("so") && sec.at("so").count(m)) {
          const Accumulator& a = sec.at("so").at(m);
          double s = 0;
          for (double x : a.sum) s += x;
          val = s / (kNormPoints * a.n);
          hi = std::max(hi, val);
        }
        h.values.push_back(val);
      }
    h.lo = 0;
    h.hi = hi > 0 ? hi : 1;
    pg << "<h2>Heat maps</h2>";
    pg.plot(svg::heat_map(h));
  }
  if (pop.emg_r.count(key)) {
    svg::HeatMap h;
    h.title = "EMG r (activation vs envelope), muscles × " + key;
    h.unit = "r";
    h.cols = values;
    std::set<std::string> ms;
    for (const auto& [v, mm] : pop.emg_r.at(key))
      for (const auto& [m, _] : mm) ms.insert(m);
    h.rows.assign(ms.begin(), ms.end());
    for (const auto& m : h.rows)
      for (const auto& v : values) {
        const auto& e = pop.emg_r.at(key);
        double val = NAN;
        if (e.count(v) && e.at(v).count(m) && e.at(v).at(m).second > 0) val = e.at(v).at(m).first / e.at(v).at(m).second;
        h.values.push_back(val);
      }
    h.lo = -1;
    h.hi = 1;
    h.diverging = true;
    pg.plot(svg::heat_map(h));
  }
  const std::vector<std::pair<std::string, std::string>> sections{
      {"so", "Muscle activations (SO)"}, {"ik", "Joint angles (IK)"}, {"id", "Joint moments (ID)"}};
  for (const auto& [sec, title] : sections) {
    if (!pop.order.count(sec)) continue;
    pg << "<h2>" << title << ": mean &plusmn; sd</h2><div class=\"grid\">";
    for (const auto& var : pop.order.at(sec)) {
      svg::LinePlot p;
      p.title = var;
      p.x_label = "% of trial";
      p.y_label = sec == "so" ? "activation" : sec == "ik" ? "value" : var.ends_with("_force") ? "N" : "N·m";
      int ci = 0;
      for (const auto& v : values) {
        const auto& s = by_value.at(v);
        if (!s.count(sec) || !s.at(sec).count(var)) {
          ++ci;
          continue;
        }
        const Accumulator& a = s.at(sec).at(var);
        svg::Line l;
        l.label = label(v);
        l.colour = ci++;
        for (int k = 0; k < kNormPoints; ++k) {
          const double m = a.sum[k] / a.n;
          const double var_k = a.n > 1 ? std::max(0.0, (a.sum2[k] - a.n * m * m) / (a.n - 1)) : 0.0;
          l.x.push_back(100.0 * k / (kNormPoints - 1));
          l.y.push_back(m);
          l.band_lo.push_back(m - std::sqrt(var_k));
          l.band_hi.push_back(m + std::sqrt(var_k));
        }
        p.lines.push_back(std::move(l));
      }
      if (!p.lines.empty()) pg.plot(svg::line_plot(p));
    }
    pg << "</div>\n";
  }
  pg.write(out);
  return pg.plots;
}

std::vector<std::vector<std::string>> rows_of(Store& store, const std::string& sql) {
  std::vector<std::string> cols;
  std::vector<std::vector<std::string>> rows;
  store.query(sql, cols, rows);
  return rows;
}
double to_d(const std::string& s) { return s.empty() ? NAN : std::stod(s); }

}  // namespace

ReportSummary write_report(Store& store, const ReportOptions& options) {
  const auto t0 = std::chrono::steady_clock::now();
  ReportSummary sum;
  const fs::path out = options.out_dir;
  std::error_code ec;
  fs::create_directories(out / "trials", ec);
  if (ec) throw InputError(out.string(), 0, "cannot create the report folder: " + ec.message());

  // every trial's latest result
  std::vector<TrialInfo> trials;
  std::map<long long, std::size_t> by_run;
  std::map<std::string, std::size_t> by_trial_id;
  for (const auto& r : rows_of(store,
                               "SELECT s.name, t.name, t.id, tr.id, COALESCE(tr.status, 'pending'), tr.stage, tr.error, tr.wall_s "
                               "FROM trial t JOIN subject s ON s.id = t.subject_id LEFT JOIN trial_run tr ON tr.id = "
                               "(SELECT MAX(id) FROM trial_run WHERE trial_id = t.id) ORDER BY s.name, t.name")) {
    TrialInfo ti;
    ti.subject = r[0];
    ti.trial = r[1];
    ti.run_id = r[3].empty() ? 0 : std::stoll(r[3]);
    ti.status = r[4];
    ti.stage = r[5];
    ti.error = r[6];
    ti.wall_s = to_d(r[7]);
    ti.page = fmt::format("trials/{:04d}_{}_{}.html", trials.size() + 1, safe_name(ti.subject), safe_name(ti.trial));
    by_trial_id[r[2]] = trials.size();
    if (ti.run_id) by_run[ti.run_id] = trials.size();
    trials.push_back(std::move(ti));
  }
  for (const auto& r : rows_of(store, "SELECT trial_id, key, value FROM trial_condition"))
    if (by_trial_id.count(r[0])) trials[by_trial_id[r[0]]].condition[r[1]] = r[2];
  for (const auto& r : rows_of(store, "SELECT trial_run_id, metric, value, threshold, pass FROM quality ORDER BY trial_run_id, metric"))
    if (const auto it = by_run.find(std::stoll(r[0])); it != by_run.end()) {
      trials[it->second].quality.push_back({r[1], to_d(r[2]), to_d(r[3]), r[4] == "1"});
      trials[it->second].failed_flags += r[4] != "1";
    }
  try {  // databases written before the choice table have none
    for (const auto& r : rows_of(store, "SELECT trial_run_id, name, value, note FROM choice ORDER BY rowid"))
      if (const auto it = by_run.find(std::stoll(r[0])); it != by_run.end())
        trials[it->second].choices.push_back({r[1], to_d(r[2]), r[3]});
  } catch (const std::exception&) {
  }
  for (const auto& r : rows_of(store, "SELECT trial_run_id, stage, status, iterations, wall_s, message FROM stage_result ORDER BY rowid"))
    if (const auto it = by_run.find(std::stoll(r[0])); it != by_run.end())
      trials[it->second].stages.push_back({r[1], r[2], r[3].empty() ? 0 : std::stoi(r[3]), to_d(r[4]), r[5]});
  for (const auto& r : rows_of(store, "SELECT trial_run_id, muscle, channel, r, rmse, xcorr_max, lag_s, n FROM emg_validation"))
    if (const auto it = by_run.find(std::stoll(r[0])); it != by_run.end())
      trials[it->second].emg.push_back({r[1], r[2], to_d(r[3]), to_d(r[4]), to_d(r[5]), to_d(r[6]), r[7].empty() ? 0 : std::stoll(r[7])});

  std::set<std::string> keys;
  for (const auto& t : trials)
    for (const auto& [k, _] : t.condition) keys.insert(k);
  std::string nav = "<a href=\"@ROOT@index.html\">Overview</a>";
  for (const auto& k : keys)
    nav += fmt::format("<a href=\"@ROOT@population_{}.html\">Population: {}</a>", safe_name(k), escape(k));

  // trial pages (and the population sums, on the way)
  Population pop;
  for (const auto& ti : trials) {
    std::vector<SeriesRecord> series;
    if (ti.status == "done") series = store.series(ti.subject, ti.trial);
    sum.plots += write_trial_page(ti, series, out / ti.page, nav, pop);
    ++sum.pages;
  }
  for (const auto& k : keys) {
    if (!pop.curves.count(k)) {
      // no done trial with series: still a page saying so
      Page pg("Population: condition " + k, "", nav);
      pg << "<p>No done trial with stored time series has this condition.</p>";
      pg.write(out / ("population_" + safe_name(k) + ".html"));
    } else {
      sum.plots += write_population_page(k, pop, out / ("population_" + safe_name(k) + ".html"), nav);
    }
    ++sum.pages;
  }

  // overview
  Page pg("cohort report", "", nav);
  std::map<std::string, int> status;
  for (const auto& t : trials) ++status[t.status];
  sum.trials = static_cast<int>(trials.size());
  sum.failed = status.count("failed") ? status["failed"] : 0;
  {
    const auto ps = rows_of(store, "SELECT COUNT(*) FROM parameter_set");
    const auto runs = rows_of(store, "SELECT COUNT(*), MIN(started), MAX(finished) FROM run");
    const std::time_t now = std::time(nullptr);
    char buf[32];
    std::strftime(buf, sizeof buf, "%Y-%m-%d %H:%M UTC", std::gmtime(&now));
    pg << fmt::format("<p class=\"muted\">{} &middot; {} trials &middot; {} parameter set(s) &middot; {} run(s) {} &ndash; {} &middot; made {}</p>\n",
                      escape(store.path()), trials.size(), ps.empty() ? "0" : ps[0][0], runs.empty() ? "0" : runs[0][0],
                      runs.empty() ? "" : escape(runs[0][1]), runs.empty() ? "" : escape(runs[0][2]), buf);
  }
  pg << "<h2>Trials by status</h2>";
  {
    svg::BarChart c;
    c.title = "Trials by status";
    c.x_label = "trials";
    const std::vector<std::pair<std::string, int>> order{{"done", 2}, {"failed", 1}, {"running", 3}, {"pending", 5}};
    std::string table = "<table><tr><th>status</th><th>trials</th></tr>";
    for (const auto& [s, colour] : order) {
      const int n = status.count(s) ? status[s] : 0;
      c.bars.push_back({s, {}, ""});
      table += fmt::format("<tr><td>{}</td><td class=\"num\">{}</td></tr>", s, n);
    }
    // one bar per status, coloured by status (a segment per status, only its own non-zero)
    for (std::size_t i = 0; i < order.size(); ++i) {
      c.segments.push_back(order[i].first);
      c.colours.push_back(order[i].second);
      c.bars[i].values.assign(order.size(), 0.0);
      c.bars[i].values[i] = status.count(order[i].first) ? status[order[i].first] : 0;
    }
    pg.plot(svg::bar_chart(c));
    pg << table << "</table>\n";
  }
  pg << "<h2>Trust flags</h2><p class=\"muted\">The quality table of each trial's latest done result: pass or fail "
        "against the parameter set's threshold.</p>";
  {
    std::map<std::string, std::vector<const QualityRecord*>> by_metric;
    for (const auto& t : trials)
      for (const auto& q : t.quality) by_metric[q.metric].push_back(&q);
    if (by_metric.empty()) {
      pg << "<p>No quality records (no trial is done).</p>";
    } else {
      svg::BarChart c;
      c.title = "Trust flags: trials passing / failing";
      c.x_label = "trials";
      c.segments = {"pass", "fail"};
      c.colours = {2, 1};
      std::string table =
          "<table><tr><th>flag</th><th>pass</th><th>fail</th><th>pass rate</th><th>threshold</th><th>mean</th><th>worst</th></tr>";
      for (const auto& [m, qs] : by_metric) {
        int pass = 0;
        double mean = 0, worst = -INFINITY, thr = NAN;
        for (const auto* q : qs) {
          pass += q->pass;
          mean += q->value / qs.size();
          worst = std::max(worst, q->value);
          thr = q->threshold;
        }
        const int fail = static_cast<int>(qs.size()) - pass;
        c.bars.push_back({m, {double(pass), double(fail)}, ""});
        table += fmt::format("<tr><td>{}</td><td class=\"num pass\">{}</td><td class=\"num{}\">{}</td><td class=\"num\">{:.1f} %</td>"
                             "<td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td></tr>",
                             escape(m), pass, fail ? " fail" : "", fail, 100.0 * pass / qs.size(), num(thr), num(mean), num(worst));
      }
      pg.plot(svg::bar_chart(c));
      pg << table << "</table>\n";
    }
  }
  pg << "<h2>Run time per stage</h2>";
  {
    // the wall times of the stages that finished; failed ones are counted apart
    std::map<std::string, std::vector<double>> by_stage;
    std::map<std::string, int> failed_in;
    std::vector<std::string> order;
    for (const auto& t : trials)
      for (const auto& s : t.stages) {
        if (!by_stage.count(s.stage)) order.push_back(s.stage);
        auto& v = by_stage[s.stage];
        if (s.status == "failed") ++failed_in[s.stage];
        else if (std::isfinite(s.wall_s)) v.push_back(s.wall_s);
      }
    if (order.empty()) {
      pg << "<p>No stage results.</p>";
    } else {
      svg::BarChart c;
      c.title = "Mean wall time per trial and stage (s)";
      c.x_label = "seconds";
      c.segments = {"mean"};
      c.colours = {0};
      std::string table = "<table><tr><th>stage</th><th>trials</th><th>mean (s)</th><th>median (s)</th><th>max (s)</th><th>total (s)</th><th>failed</th></tr>";
      for (const auto& st : order) {
        auto v = by_stage[st];
        std::sort(v.begin(), v.end());
        double total = 0;
        for (double x : v) total += x;
        const double mean = v.empty() ? NAN : total / v.size();
        const double med = v.empty() ? NAN : v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]);
        c.bars.push_back({st, {std::isfinite(mean) ? mean : 0.0}, ""});
        table += fmt::format("<tr><td>{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td>"
                             "<td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num{}\">{}</td></tr>",
                             escape(st), v.size(), num(mean, "{:.3f}"), num(med, "{:.3f}"),
                             num(v.empty() ? NAN : v.back(), "{:.3f}"), num(total, "{:.2f}"), failed_in[st] ? " fail" : "",
                             failed_in[st]);
      }
      pg.plot(svg::bar_chart(c));
      pg << table << "</table>\n";
    }
  }
  pg << "<h2>Failed trials</h2>";
  if (!sum.failed) {
    pg << "<p>None.</p>";
  } else {
    pg << "<table><tr><th>trial</th><th>stage</th><th>reason</th></tr>";
    for (const auto& t : trials)
      if (t.status == "failed")
        pg << fmt::format("<tr><td><a href=\"{}\">{}/{}</a></td><td>{}</td><td class=\"fail\">{}</td></tr>", t.page,
                          escape(t.subject), escape(t.trial), escape(t.stage), escape(t.error));
    pg << "</table>\n";
  }
  pg << "<h2>All trials</h2><table><tr><th>trial</th><th>conditions</th><th>status</th><th>stage</th><th>wall (s)</th>"
        "<th>failed flags</th></tr>";
  for (const auto& t : trials)
    pg << fmt::format("<tr><td><a href=\"{}\">{}/{}</a></td><td>{}</td><td class=\"{}\">{}</td><td>{}</td><td class=\"num\">{}</td>"
                      "<td class=\"num{}\">{}</td></tr>",
                      t.page, escape(t.subject), escape(t.trial), escape(condition_text(t.condition)),
                      t.status == "done" ? "pass" : "fail", escape(t.status), escape(t.stage), num(t.wall_s, "{:.2f}"),
                      t.failed_flags ? " fail" : "", t.failed_flags);
  pg << "</table>\n";
  sum.plots += pg.plots;
  sum.index = (out / "index.html").string();
  pg.write(out / "index.html");
  ++sum.pages;
  sum.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return sum;
}

}  // namespace cohort
