#include "pipeline/compare.hpp"

#include <fmt/format.h>
#include <sqlite3.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <map>
#include <numeric>
#include <ostream>
#include <set>

#include "model/error.hpp"
#include "pipeline/stats.hpp"
#include "pipeline/store.hpp"

namespace cohort {

namespace {

constexpr double kEps = 1e-15;     // relative accuracy of the continued fractions
constexpr double kTiny = 1e-300;   // Lentz's guard against division by zero
constexpr int kMaxIter = 10000;
const double kNaN = std::numeric_limits<double>::quiet_NaN();

// continued fraction of I_x(a, b) (Numerical Recipes §6.4, eq. 6.4.5), modified Lentz
double beta_continued_fraction(double a, double b, double x) {
  const double qab = a + b, qap = a + 1, qam = a - 1;
  double c = 1, d = 1 - qab * x / qap;
  if (std::fabs(d) < kTiny) d = kTiny;
  d = 1 / d;
  double h = d;
  for (int m = 1; m <= kMaxIter; ++m) {
    const int m2 = 2 * m;
    // even step
    double aa = m * (b - m) * x / ((qam + m2) * (a + m2));
    d = 1 + aa * d;
    if (std::fabs(d) < kTiny) d = kTiny;
    c = 1 + aa / c;
    if (std::fabs(c) < kTiny) c = kTiny;
    d = 1 / d;
    h *= d * c;
    // odd step
    aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2));
    d = 1 + aa * d;
    if (std::fabs(d) < kTiny) d = kTiny;
    c = 1 + aa / c;
    if (std::fabs(c) < kTiny) c = kTiny;
    d = 1 / d;
    const double del = d * c;
    h *= del;
    if (std::fabs(del - 1) < kEps) break;
  }
  return h;
}

// log of the prefactor x^a e^−x / Γ(a) of the incomplete gamma functions
double gamma_log_prefactor(double a, double x) { return -x + a * std::log(x) - std::lgamma(a); }

// P(a, x) by its series (x < a + 1), NR eq. 6.2.5
double gamma_series(double a, double x) {
  double ap = a, sum = 1 / a, del = sum;
  for (int n = 0; n < kMaxIter; ++n) {
    ap += 1;
    del *= x / ap;
    sum += del;
    if (std::fabs(del) < std::fabs(sum) * kEps) break;
  }
  return sum * std::exp(gamma_log_prefactor(a, x));
}

// Q(a, x) by its continued fraction (x ≥ a + 1), NR eq. 6.2.7, modified Lentz
double gamma_continued_fraction(double a, double x) {
  double b = x + 1 - a, c = 1 / kTiny, d = 1 / b, h = d;
  for (int i = 1; i <= kMaxIter; ++i) {
    const double an = -i * (i - a);
    b += 2;
    d = an * d + b;
    if (std::fabs(d) < kTiny) d = kTiny;
    c = b + an / c;
    if (std::fabs(c) < kTiny) c = kTiny;
    d = 1 / d;
    const double del = d * c;
    h *= del;
    if (std::fabs(del - 1) < kEps) break;
  }
  return std::exp(gamma_log_prefactor(a, x)) * h;
}

double mean_of(const std::vector<double>& v) {
  return v.empty() ? kNaN : std::accumulate(v.begin(), v.end(), 0.0) / static_cast<double>(v.size());
}
double sd_of(const std::vector<double>& v) {
  if (v.size() < 2) return kNaN;
  const double m = mean_of(v);
  double s = 0;
  for (double x : v) s += (x - m) * (x - m);
  return std::sqrt(s / static_cast<double>(v.size() - 1));
}

void check_table(const std::vector<std::vector<double>>& y, const char* what) {
  if (y.size() < 2) throw std::invalid_argument(std::string(what) + ": needs at least 2 subjects");
  const std::size_t k = y[0].size();
  if (k < 2) throw std::invalid_argument(std::string(what) + ": needs at least 2 conditions");
  for (const auto& r : y)
    if (r.size() != k) throw std::invalid_argument(std::string(what) + ": every subject needs every condition");
}

}  // namespace

double incomplete_beta(double a, double b, double x) {
  if (x <= 0) return 0;
  if (x >= 1) return 1;
  const double lbt = std::lgamma(a + b) - std::lgamma(a) - std::lgamma(b) + a * std::log(x) + b * std::log1p(-x);
  const double bt = std::exp(lbt);
  // the continued fraction converges fast for x < (a+1)/(a+b+2); else use the symmetry
  // I_x(a, b) = 1 − I_{1−x}(b, a)
  if (x < (a + 1) / (a + b + 2)) return bt * beta_continued_fraction(a, b, x) / a;
  return 1 - bt * beta_continued_fraction(b, a, 1 - x) / b;
}

double incomplete_gamma_p(double a, double x) {
  if (x <= 0) return 0;
  if (x < a + 1) return gamma_series(a, x);
  return 1 - gamma_continued_fraction(a, x);
}

double incomplete_gamma_q(double a, double x) {
  if (x <= 0) return 1;
  if (x < a + 1) return 1 - gamma_series(a, x);
  return gamma_continued_fraction(a, x);
}

double t_cdf(double t, double df) {
  if (std::isnan(t)) return kNaN;
  if (std::isinf(t)) return t > 0 ? 1 : 0;
  const double tail = 0.5 * incomplete_beta(0.5 * df, 0.5, df / (df + t * t));  // P(T > |t|)
  return t > 0 ? 1 - tail : tail;
}

double t_quantile(double p, double df) {
  if (!(p > 0 && p < 1)) return kNaN;
  if (p == 0.5) return 0;
  // bracket, then bisection (the cdf is monotone; 200 halvings reach double precision)
  double lo = -1, hi = 1;
  while (t_cdf(lo, df) > p) lo *= 2;
  while (t_cdf(hi, df) < p) hi *= 2;
  for (int i = 0; i < 200 && hi - lo > 1e-14 * std::max(1.0, std::fabs(hi)); ++i) {
    const double mid = 0.5 * (lo + hi);
    (t_cdf(mid, df) < p ? lo : hi) = mid;
  }
  return 0.5 * (lo + hi);
}

double f_sf(double f, double df1, double df2) {
  if (std::isnan(f)) return kNaN;
  if (f <= 0) return 1;
  if (std::isinf(f)) return 0;
  return incomplete_beta(0.5 * df2, 0.5 * df1, df2 / (df2 + df1 * f));
}

double chi2_sf(double x, double df) {
  if (std::isnan(x)) return kNaN;
  return incomplete_gamma_q(0.5 * df, 0.5 * x);
}

std::vector<double> holm(const std::vector<double>& p) {
  std::vector<std::size_t> idx;
  for (std::size_t i = 0; i < p.size(); ++i)
    if (!std::isnan(p[i])) idx.push_back(i);
  std::stable_sort(idx.begin(), idx.end(), [&](std::size_t a, std::size_t b) { return p[a] < p[b]; });
  std::vector<double> out(p.size(), kNaN);
  const double m = static_cast<double>(idx.size());
  double running = 0;  // adjusted p-values never decrease along the sorted order
  for (std::size_t r = 0; r < idx.size(); ++r) {
    running = std::max(running, std::min(1.0, (m - static_cast<double>(r)) * p[idx[r]]));
    out[idx[r]] = running;
  }
  return out;
}

RmAnovaResult rm_anova(const std::vector<std::vector<double>>& y) {
  check_table(y, "rm_anova");
  RmAnovaResult r;
  r.n = static_cast<int>(y.size());
  r.k = static_cast<int>(y[0].size());
  const double n = r.n, k = r.k;
  double grand = 0;
  for (const auto& row : y)
    for (double v : row) grand += v;
  grand /= n * k;
  double ss_total = 0;
  std::vector<double> cond(r.k, 0.0);
  for (const auto& row : y) {
    double subj = 0;
    for (int j = 0; j < r.k; ++j) {
      ss_total += (row[j] - grand) * (row[j] - grand);
      cond[j] += row[j] / n;
      subj += row[j] / k;
    }
    r.ss_subject += k * (subj - grand) * (subj - grand);
  }
  for (double c : cond) r.ss_condition += n * (c - grand) * (c - grand);
  r.ss_error = std::max(0.0, ss_total - r.ss_condition - r.ss_subject);
  r.df1 = k - 1;
  r.df2 = (n - 1) * (k - 1);
  const double ms_error = r.ss_error / r.df2;
  if (ms_error > 0) {
    r.F = (r.ss_condition / r.df1) / ms_error;
    r.p = f_sf(r.F, r.df1, r.df2);
  } else {
    // no error variance: either nothing differs, or the conditions differ exactly
    r.F = r.ss_condition > 0 ? std::numeric_limits<double>::infinity() : kNaN;
    r.p = r.ss_condition > 0 ? 0 : kNaN;
  }
  r.partial_eta2 = r.ss_condition + r.ss_error > 0 ? r.ss_condition / (r.ss_condition + r.ss_error) : kNaN;
  return r;
}

FriedmanResult friedman(const std::vector<std::vector<double>>& y) {
  check_table(y, "friedman");
  FriedmanResult r;
  r.n = static_cast<int>(y.size());
  r.k = static_cast<int>(y[0].size());
  r.rank_sums.assign(r.k, 0.0);
  double sum_r2 = 0;
  for (const auto& row : y) {
    // mid-ranks within the subject
    std::vector<int> order(r.k);
    std::iota(order.begin(), order.end(), 0);
    std::sort(order.begin(), order.end(), [&](int a, int b) { return row[a] < row[b]; });
    for (int i = 0; i < r.k;) {
      int j = i;
      while (j + 1 < r.k && row[order[j + 1]] == row[order[i]]) ++j;
      const double rank = 0.5 * (i + j) + 1;
      for (int m = i; m <= j; ++m) {
        r.rank_sums[order[m]] += rank;
        sum_r2 += rank * rank;
      }
      i = j + 1;
    }
  }
  const double n = r.n, k = r.k;
  double num = 0;
  for (double R : r.rank_sums) num += (R - n * (k + 1) / 2) * (R - n * (k + 1) / 2);
  const double den = sum_r2 - n * k * (k + 1) * (k + 1) / 4;
  r.df = k - 1;
  if (den > 0) {
    r.q = (k - 1) * num / den;
    r.p = chi2_sf(r.q, r.df);
    r.kendall_w = r.q / (n * (k - 1));
  } else {  // every subject ties every condition
    r.q = kNaN;
    r.p = kNaN;
    r.kendall_w = kNaN;
  }
  return r;
}

PairedResult paired_difference(const std::vector<std::vector<double>>& y, int a, int b, double confidence) {
  check_table(y, "paired_difference");
  PairedResult r;
  r.a = a;
  r.b = b;
  std::vector<double> d;
  for (const auto& row : y) d.push_back(row[b] - row[a]);
  r.n = static_cast<int>(d.size());
  r.mean = mean_of(d);
  r.sd = sd_of(d);
  const double se = r.sd / std::sqrt(static_cast<double>(r.n));
  const double tq = t_quantile(0.5 + 0.5 * confidence, r.n - 1);
  r.ci_low = r.mean - tq * se;
  r.ci_high = r.mean + tq * se;
  if (se > 0) {
    r.t = r.mean / se;
    r.p = 2 * t_cdf(-std::fabs(r.t), r.n - 1);
  } else {
    r.t = r.mean != 0 ? std::copysign(std::numeric_limits<double>::infinity(), r.mean) : kNaN;
    r.p = r.mean != 0 ? 0 : kNaN;
  }
  return r;
}

std::vector<VariableComparison> compare_conditions(const std::vector<Observation>& obs, double confidence) {
  // (variable) -> (subject, condition) -> trial values
  std::map<std::string, std::map<std::pair<std::string, std::string>, std::vector<double>>> cells;
  for (const auto& o : obs)
    if (std::isfinite(o.value)) cells[o.variable][{o.subject, o.condition}].push_back(o.value);
  std::vector<VariableComparison> out;
  for (const auto& [var, cell] : cells) {
    VariableComparison vc;
    vc.variable = var;
    std::set<std::string> conds, subjects;
    for (const auto& [key, v] : cell) {
      subjects.insert(key.first);
      conds.insert(key.second);
    }
    vc.conditions.assign(conds.begin(), conds.end());
    // complete subjects: a mean in every condition
    std::vector<std::vector<double>> y;
    for (const auto& s : subjects) {
      std::vector<double> row;
      for (const auto& c : vc.conditions) {
        const auto it = cell.find({s, c});
        if (it == cell.end()) break;
        row.push_back(mean_of(it->second));
      }
      if (row.size() == vc.conditions.size()) y.push_back(row);
      else vc.dropped.push_back(s);
    }
    vc.subjects = static_cast<int>(y.size());
    for (std::size_t j = 0; j < vc.conditions.size(); ++j) {
      std::vector<double> col;
      for (const auto& row : y) col.push_back(row[j]);
      vc.summary.push_back({vc.conditions[j], static_cast<int>(col.size()), mean_of(col), sd_of(col)});
    }
    if (y.size() >= 2 && vc.conditions.size() >= 2) {
      vc.tested = true;
      vc.anova = rm_anova(y);
      vc.friedman = friedman(y);
      for (int a = 0; a < static_cast<int>(vc.conditions.size()); ++a)
        for (int b = a + 1; b < static_cast<int>(vc.conditions.size()); ++b)
          vc.pairs.push_back(paired_difference(y, a, b, confidence));
    }
    out.push_back(std::move(vc));
  }
  // Holm across the variables, per family
  std::vector<double> pa, pf, pp;
  for (const auto& vc : out) {
    pa.push_back(vc.tested ? vc.anova.p : kNaN);
    pf.push_back(vc.tested ? vc.friedman.p : kNaN);
    for (const auto& p : vc.pairs) pp.push_back(p.p);
  }
  const auto ha = holm(pa), hf = holm(pf), hp = holm(pp);
  std::size_t ip = 0;
  for (std::size_t i = 0; i < out.size(); ++i) {
    out[i].anova_p_holm = ha[i];
    out[i].friedman_p_holm = hf[i];
    for (std::size_t j = 0; j < out[i].pairs.size(); ++j) out[i].pairs_p_holm.push_back(hp[ip++]);
  }
  return out;
}

bool is_muscle_column(const std::string& label) {
  if (label.find("reserve") != std::string::npos) return false;
  static const std::set<std::string> residuals{"FX", "FY", "FZ", "MX", "MY", "MZ"};
  if (residuals.count(label)) return false;
  if (label.size() > 9 && label.compare(label.size() - 9, 9, "_residual") == 0) return false;
  return true;
}

const std::vector<std::pair<std::string, std::string>>& comparison_outcomes() {
  static const std::vector<std::pair<std::string, std::string>> o{
      {"so_peak", "peak activation of each muscle (so_activation)"},
      {"so_mean", "time-mean activation of each muscle (so_activation)"},
      {"id_peak", "peak |generalized force| of each coordinate (id)"},
      {"emg_r", "correlation of each muscle's activation with its EMG envelope (emg_validation)"},
      {"muscle_load", "cumulative muscle load ∫Σ muscle force dt (N·s, so_force)"},
      {"activation_load", "cumulative activation ∫Σ activation dt (s, so_activation)"},
  };
  return o;
}

namespace {

struct TrialRef {
  std::string subject, condition;
  long long trial_run_id = 0;
};

// a series of one trial run as labels, time and row-major data
struct RawSeries {
  std::vector<std::string> labels;
  std::vector<double> time, data;
  std::size_t rows = 0, cols = 0;
  double at(std::size_t r, std::size_t c) const { return data[r * cols + c]; }
};

bool read_series(sqlite3* db, long long trial_run_id, const char* file, RawSeries& s) {
  sqlite3_stmt* q = nullptr;
  sqlite3_prepare_v2(db, "SELECT labels, rows, cols, time, data FROM series WHERE trial_run_id = ? AND file = ?", -1, &q,
                     nullptr);
  sqlite3_bind_int64(q, 1, trial_run_id);
  sqlite3_bind_text(q, 2, file, -1, SQLITE_STATIC);
  bool ok = false;
  if (sqlite3_step(q) == SQLITE_ROW) {
    const unsigned char* lt = sqlite3_column_text(q, 0);
    std::string labels = lt ? reinterpret_cast<const char*>(lt) : "";
    s.labels.clear();
    std::size_t b = 0;
    for (std::size_t i = 0; i <= labels.size() && !labels.empty(); ++i)
      if (i == labels.size() || labels[i] == '\t') {
        s.labels.push_back(labels.substr(b, i - b));
        b = i + 1;
      }
    s.rows = static_cast<std::size_t>(sqlite3_column_int64(q, 1));
    s.cols = static_cast<std::size_t>(sqlite3_column_int64(q, 2));
    s.time.resize(s.rows);
    s.data.resize(s.rows * s.cols);
    if (s.rows) std::memcpy(s.time.data(), sqlite3_column_blob(q, 3), sizeof(double) * s.rows);
    if (s.rows > 0 && s.cols > 0) std::memcpy(s.data.data(), sqlite3_column_blob(q, 4), sizeof(double) * s.rows * s.cols);
    ok = s.labels.size() == s.cols;
  }
  sqlite3_finalize(q);
  return ok;
}

// trapezoidal ∫ column dt
double integral(const RawSeries& s, std::size_t c) {
  double acc = 0;
  for (std::size_t r = 1; r < s.rows; ++r) acc += 0.5 * (s.at(r, c) + s.at(r - 1, c)) * (s.time[r] - s.time[r - 1]);
  return acc;
}

}  // namespace

std::vector<Observation> load_outcome(Store& store, const std::string& key, const std::string& outcome, bool pass_only) {
  bool known = false;
  for (const auto& o : comparison_outcomes()) known |= o.first == outcome;
  if (!known) {
    std::string names;
    for (const auto& o : comparison_outcomes()) names += (names.empty() ? "" : ", ") + o.first;
    throw InputError(store.path(), 0, "unknown outcome '" + outcome + "' (known: " + names + ")");
  }
  sqlite3* db = store.handle();
  std::vector<TrialRef> trials;
  {
    const std::string sql =
        std::string("SELECT s.name, c.value, tr.id FROM trial t JOIN subject s ON s.id = t.subject_id "
                    "JOIN trial_condition c ON c.trial_id = t.id AND c.key = ? "
                    "JOIN trial_run tr ON tr.id = (SELECT MAX(id) FROM trial_run WHERE trial_id = t.id AND status = 'done')") +
        (pass_only ? " WHERE NOT EXISTS (SELECT 1 FROM quality q WHERE q.trial_run_id = tr.id AND q.pass = 0)" : "") +
        " ORDER BY s.name, t.name";
    sqlite3_stmt* q = nullptr;
    if (sqlite3_prepare_v2(db, sql.c_str(), -1, &q, nullptr) != SQLITE_OK)
      throw InputError(store.path(), 0, std::string("cannot read the trials: ") + sqlite3_errmsg(db));
    sqlite3_bind_text(q, 1, key.c_str(), -1, SQLITE_TRANSIENT);
    while (sqlite3_step(q) == SQLITE_ROW)
      trials.push_back({reinterpret_cast<const char*>(sqlite3_column_text(q, 0)),
                        reinterpret_cast<const char*>(sqlite3_column_text(q, 1)), sqlite3_column_int64(q, 2)});
    sqlite3_finalize(q);
  }
  if (trials.empty())
    throw InputError(store.path(), 0, "no done trial has a value of condition '" + key + "'" +
                                          (pass_only ? " and passes every quality flag" : ""));
  std::vector<Observation> obs;
  RawSeries s;
  for (const auto& t : trials) {
    if (outcome == "emg_r") {
      sqlite3_stmt* q = nullptr;
      sqlite3_prepare_v2(db, "SELECT muscle, r FROM emg_validation WHERE trial_run_id = ? AND r IS NOT NULL", -1, &q, nullptr);
      sqlite3_bind_int64(q, 1, t.trial_run_id);
      while (sqlite3_step(q) == SQLITE_ROW)
        obs.push_back({t.subject, t.condition, reinterpret_cast<const char*>(sqlite3_column_text(q, 0)),
                       sqlite3_column_double(q, 1)});
      sqlite3_finalize(q);
      continue;
    }
    const char* file = outcome == "id_peak" ? "id.sto" : outcome == "muscle_load" ? "so_force.sto" : "so_activation.sto";
    if (!read_series(db, t.trial_run_id, file, s) || s.rows == 0) continue;
    if (outcome == "muscle_load" || outcome == "activation_load") {
      double load = 0;
      for (std::size_t c = 0; c < s.cols; ++c)
        if (is_muscle_column(s.labels[c])) load += integral(s, c);
      obs.push_back({t.subject, t.condition, outcome, load});
      continue;
    }
    for (std::size_t c = 0; c < s.cols; ++c) {
      if (outcome != "id_peak" && !is_muscle_column(s.labels[c])) continue;
      double v = 0;
      if (outcome == "so_peak") {
        v = -std::numeric_limits<double>::infinity();
        for (std::size_t r = 0; r < s.rows; ++r) v = std::max(v, s.at(r, c));
      } else if (outcome == "id_peak") {
        for (std::size_t r = 0; r < s.rows; ++r) v = std::max(v, std::fabs(s.at(r, c)));
      } else {  // so_mean: the time mean, ∫a dt / duration (the plain mean of one row)
        const double T = s.time[s.rows - 1] - s.time[0];
        v = T > 0 ? integral(s, c) / T : s.at(0, c);
      }
      obs.push_back({t.subject, t.condition, s.labels[c], v});
    }
  }
  if (obs.empty())
    throw InputError(store.path(), 0, "no trial with condition '" + key + "' has data for outcome '" + outcome + "'");
  return obs;
}

bool write_comparison(Store& store, const std::string& compare, const std::string& outcome, bool pass_only, bool csv,
                      std::ostream& out, std::ostream& err) {
  const std::string prefix = "condition.";
  if (compare.rfind(prefix, 0) != 0 || compare.size() == prefix.size()) {
    err << "--compare must be condition.KEY (a key of the manifest's trial conditions), not '" << compare << "'\n";
    return false;
  }
  const std::string key = compare.substr(prefix.size());
  std::vector<Observation> obs;
  try {
    obs = load_outcome(store, key, outcome, pass_only);
  } catch (const InputError& e) {
    err << e.what() << "\n";
    return false;
  }
  const auto cmp = compare_conditions(obs);
  const auto num = [](double v) { return std::isnan(v) ? std::string("") : fmt::format("{:.6g}", v); };
  std::vector<std::string> head{"variable", "row", "level", "n", "estimate", "sd", "ci_low", "ci_high", "statistic",
                                "df1", "df2", "p", "p_holm", "effect_size", "effect"};
  std::vector<std::vector<std::string>> rows;
  for (const auto& vc : cmp) {
    for (const auto& s : vc.summary)
      rows.push_back({vc.variable, "mean", s.condition, std::to_string(s.n), num(s.mean), num(s.sd), "", "", "", "", "",
                      "", "", "", ""});
    if (!vc.tested) {
      rows.push_back({vc.variable, "untested", "", std::to_string(vc.subjects), "", "", "", "", "", "", "", "", "", "",
                      "fewer than 2 complete subjects or conditions"});
      continue;
    }
    for (std::size_t i = 0; i < vc.pairs.size(); ++i) {
      const auto& p = vc.pairs[i];
      rows.push_back({vc.variable, "paired", vc.conditions[p.b] + " - " + vc.conditions[p.a], std::to_string(p.n),
                      num(p.mean), num(p.sd), num(p.ci_low), num(p.ci_high), num(p.t), num(p.n - 1.0), "", num(p.p),
                      num(vc.pairs_p_holm[i]), "", ""});
    }
    rows.push_back({vc.variable, "rm_anova", "", std::to_string(vc.anova.n), "", "", "", "", num(vc.anova.F),
                    num(vc.anova.df1), num(vc.anova.df2), num(vc.anova.p), num(vc.anova_p_holm),
                    num(vc.anova.partial_eta2), "partial_eta2"});
    rows.push_back({vc.variable, "friedman", "", std::to_string(vc.friedman.n), "", "", "", "", num(vc.friedman.q),
                    num(vc.friedman.df), "", num(vc.friedman.p), num(vc.friedman_p_holm), num(vc.friedman.kendall_w),
                    "kendall_w"});
  }
  if (!csv) {
    std::string desc;
    for (const auto& o : comparison_outcomes())
      if (o.first == outcome) desc = o.second;
    std::set<std::string> dropped;
    for (const auto& vc : cmp) dropped.insert(vc.dropped.begin(), vc.dropped.end());
    out << fmt::format("outcome {}: {}; conditions by '{}'; trials averaged per subject x condition{}\n", outcome, desc,
                       key, pass_only ? "; only trials passing every quality flag" : "");
    if (!dropped.empty()) {
      std::string d;
      for (const auto& s : dropped) d += " " + s;
      out << "left out (not measured in every condition):" << d << "\n";
    }
    out << "paired: 95% t interval of the difference; p_holm: Holm-corrected across the variables\n\n";
  }
  write_rows(head, rows, csv, out);
  return true;
}

}  // namespace cohort
