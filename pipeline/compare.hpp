#pragma once
// Comparison of conditions with repeated measures over subjects (`cohort stats --compare`).
//
// Data: one value per trial of an outcome variable (a muscle's peak activation, a joint's peak
// moment, ...). Trials are first averaged per subject × condition, so each subject counts once
// per condition; only subjects measured in every condition (complete cases) enter the tests.
//
// What is computed, per variable, with n subjects and k conditions (y_ij: subject i, condition j):
//  - per condition: mean and sample sd (n − 1) of the subject means.
//  - paired differences d_i = y_ib − y_ia for every pair a < b: mean, sd, the t interval
//    mean ± t_{1−α/2, n−1} sd/√n, t = mean/(sd/√n) and its two-sided p.
//  - repeated-measures one-way ANOVA (e.g. Maxwell & Delaney, "Designing Experiments and
//    Analyzing Data", ch. 11): SS_cond = n Σ_j (ȳ_.j − ȳ)², SS_subj = k Σ_i (ȳ_i. − ȳ)²,
//    SS_err = SS_total − SS_cond − SS_subj; F = (SS_cond/(k−1)) / (SS_err/((n−1)(k−1))), p from
//    the F distribution; effect size partial η² = SS_cond / (SS_cond + SS_err). No sphericity
//    correction.
//  - Friedman's test (Friedman 1937; ties as in Conover, "Practical Nonparametric Statistics"):
//    ranks r_ij within each subject (mid-ranks for ties), R_j = Σ_i r_ij,
//    Q = (k−1) Σ_j (R_j − n(k+1)/2)² / (Σ_ij r_ij² − n k (k+1)²/4), p from χ²_{k−1};
//    effect size Kendall's W = Q / (n (k−1)).
//  - Holm's step-down correction (Holm 1979) across the variables of one outcome, separately
//    for the ANOVA p-values, the Friedman p-values and the paired-difference p-values.
//
// The distribution functions are the regularised incomplete beta function I_x(a, b) and the
// regularised incomplete gamma functions P(a, x), Q(a, x), evaluated by their power series and
// continued fractions (modified Lentz), as in Numerical Recipes (3rd ed., §6.2 and §6.4):
//   Student t:  P(|T| > t) = I_{ν/(ν+t²)}(ν/2, 1/2)
//   F:          P(F > f)   = I_{d2/(d2+d1 f)}(d2/2, d1/2)
//   χ²:         P(X > x)   = Q(k/2, x/2)
#include <iosfwd>
#include <string>
#include <vector>

namespace cohort {

class Store;

// ---- distribution functions ----

/// Regularised incomplete beta function I_x(a, b), a, b > 0, 0 ≤ x ≤ 1.
double incomplete_beta(double a, double b, double x);
/// Regularised lower incomplete gamma function P(a, x), a > 0, x ≥ 0.
double incomplete_gamma_p(double a, double x);
/// Regularised upper incomplete gamma function Q(a, x) = 1 − P(a, x).
double incomplete_gamma_q(double a, double x);
/// Student's t distribution with `df` degrees of freedom: P(T ≤ t).
double t_cdf(double t, double df);
/// The t value with P(T ≤ t) = p (0 < p < 1).
double t_quantile(double p, double df);
/// F distribution: P(F > f) with (df1, df2) degrees of freedom.
double f_sf(double f, double df1, double df2);
/// χ² distribution: P(X > x) with `df` degrees of freedom.
double chi2_sf(double x, double df);

/// Holm's step-down adjusted p-values, in the order given (NaN entries are left out and stay NaN).
std::vector<double> holm(const std::vector<double>& p);

// ---- repeated-measures tests on a complete subjects × conditions table ----

struct RmAnovaResult {
  int n = 0, k = 0;  ///< subjects, conditions
  double ss_condition = 0, ss_subject = 0, ss_error = 0;
  double df1 = 0, df2 = 0, F = 0, p = 1;
  double partial_eta2 = 0;
};
struct FriedmanResult {
  int n = 0, k = 0;
  std::vector<double> rank_sums;  ///< R_j per condition
  double q = 0, df = 0, p = 1;
  double kendall_w = 0;
};
struct PairedResult {
  int a = 0, b = 0;  ///< condition indices; the difference is b − a
  int n = 0;
  double mean = 0, sd = 0, ci_low = 0, ci_high = 0, t = 0, p = 1;
};

/// y[i][j]: subject i, condition j (every row the same length k ≥ 2, n ≥ 2 rows).
RmAnovaResult rm_anova(const std::vector<std::vector<double>>& y);
FriedmanResult friedman(const std::vector<std::vector<double>>& y);
/// The paired difference of conditions b − a with its `confidence` t interval.
PairedResult paired_difference(const std::vector<std::vector<double>>& y, int a, int b, double confidence = 0.95);

// ---- comparison of conditions from trial values ----

/// One trial's value of one variable.
struct Observation {
  std::string subject, condition, variable;
  double value = 0;
};

struct ConditionSummary {
  std::string condition;
  int n = 0;  ///< subjects
  double mean = 0, sd = 0;
};

struct VariableComparison {
  std::string variable;
  std::vector<std::string> conditions;  ///< sorted
  std::vector<ConditionSummary> summary;
  int subjects = 0;  ///< complete subjects (measured in every condition)
  std::vector<std::string> dropped;  ///< subjects left out (not measured in every condition)
  RmAnovaResult anova;
  FriedmanResult friedman;
  std::vector<PairedResult> pairs;
  double anova_p_holm = 1, friedman_p_holm = 1;
  std::vector<double> pairs_p_holm;
  bool tested = false;  ///< false when fewer than 2 complete subjects or conditions
};

/// Averages trials per subject × condition, then compares conditions per variable (above);
/// Holm-corrects across the variables.
std::vector<VariableComparison> compare_conditions(const std::vector<Observation>& obs, double confidence = 0.95);

/// Whether an SO/CMC column is a muscle: not a reserve (a label holding "reserve") and not a
/// residual actuator (FX, FY, FZ, MX, MY, MZ, or a label ending in "_residual").
bool is_muscle_column(const std::string& label);

/// The outcomes `cohort stats --compare` knows, with one line each on what they are.
const std::vector<std::pair<std::string, std::string>>& comparison_outcomes();

/// The outcome's value of every done trial with a value of condition `key`; `pass_only` leaves
/// out trials that fail a quality flag. InputError when the outcome is unknown or has no data.
std::vector<Observation> load_outcome(Store& store, const std::string& key, const std::string& outcome, bool pass_only);

/// `cohort stats DB --compare condition.KEY --outcome ...`: the table (aligned or CSV, one row
/// per condition mean, paired difference and test). Returns false with a message in `err`.
bool write_comparison(Store& store, const std::string& compare, const std::string& outcome, bool pass_only, bool csv,
                      std::ostream& out, std::ostream& err);

}  // namespace cohort
