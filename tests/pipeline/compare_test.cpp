// Statistics of `cohort stats --compare` (pipeline/compare.hpp): the distribution functions
// against closed forms and printed tables, the repeated-measures tests against a small table
// worked by hand, Holm on a fixed vector, and the false-positive rate and power by simulation.
#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <map>
#include <random>

#include "pipeline/compare.hpp"

namespace cohort {
namespace {

// ---- distribution functions ----------------------------------------------------------------

TEST(Distributions, IncompleteBetaAndGammaClosedForms) {
  // I_x(1, b) = 1 − (1−x)^b, I_x(a, 1) = x^a, I_½(a, a) = ½; P(1, x) = 1 − e^−x,
  // P(½, x) = erf(√x)
  for (double x : {0.01, 0.2, 0.5, 0.77, 0.99}) {
    EXPECT_NEAR(incomplete_beta(1, 3.5, x), 1 - std::pow(1 - x, 3.5), 1e-13) << x;
    EXPECT_NEAR(incomplete_beta(2.5, 1, x), std::pow(x, 2.5), 1e-13) << x;
  }
  for (double a : {0.5, 3.0, 17.0, 150.0}) EXPECT_NEAR(incomplete_beta(a, a, 0.5), 0.5, 1e-12) << a;
  for (double x : {0.01, 0.7, 2.0, 9.0, 40.0}) {
    EXPECT_NEAR(incomplete_gamma_p(1, x), 1 - std::exp(-x), 1e-13) << x;
    EXPECT_NEAR(incomplete_gamma_p(0.5, x), std::erf(std::sqrt(x)), 1e-13) << x;
    EXPECT_NEAR(incomplete_gamma_p(3.2, x) + incomplete_gamma_q(3.2, x), 1, 1e-14) << x;
  }
}

TEST(Distributions, StudentTAgainstClosedFormsAndTables) {
  // ν = 1 (Cauchy): F(t) = ½ + atan(t)/π; ν = 2: F(t) = ½ + t / (2√(2 + t²))
  for (double t : {-30.0, -2.0, -0.3, 0.0, 0.8, 4.0, 100.0}) {
    EXPECT_NEAR(t_cdf(t, 1), 0.5 + std::atan(t) / M_PI, 1e-13) << t;
    EXPECT_NEAR(t_cdf(t, 2), 0.5 + t / (2 * std::sqrt(2 + t * t)), 1e-13) << t;
  }
  // quantiles: ν = 1 is tan(π(p − ½)); the others from a printed t table (6 decimals, e.g.
  // Abramowitz & Stegun Table 26.10 / any statistics textbook)
  EXPECT_NEAR(t_quantile(0.95, 1), std::tan(0.45 * M_PI), 1e-9);
  EXPECT_NEAR(t_quantile(0.975, 5), 2.570582, 1e-6);
  EXPECT_NEAR(t_quantile(0.975, 10), 2.228139, 1e-6);
  EXPECT_NEAR(t_quantile(0.995, 20), 2.845340, 1e-6);
  EXPECT_NEAR(t_quantile(0.95, 30), 1.697261, 1e-6);
  EXPECT_NEAR(t_quantile(0.025, 5), -2.570582, 1e-6);
  EXPECT_NEAR(t_quantile(0.975, 1e6), 1.959966, 1e-5);  // the normal limit
}

TEST(Distributions, FAndChiSquareAgainstClosedFormsAndTables) {
  // χ² with 2 df: P(X > x) = e^{−x/2}; F with (2, d2): P(F > f) = (1 + 2f/d2)^{−d2/2}
  for (double x : {0.1, 1.0, 5.991, 20.0}) EXPECT_NEAR(chi2_sf(x, 2), std::exp(-x / 2), 1e-14) << x;
  for (double f : {0.2, 1.0, 4.1, 30.0}) EXPECT_NEAR(f_sf(f, 2, 10), std::pow(1 + 2 * f / 10, -5), 1e-13) << f;
  // upper critical values from printed χ² and F tables (the tail probability at the value)
  EXPECT_NEAR(chi2_sf(3.841459, 1), 0.05, 1e-7);
  EXPECT_NEAR(chi2_sf(18.307038, 10), 0.05, 1e-7);
  EXPECT_NEAR(chi2_sf(15.086272, 5), 0.01, 1e-7);
  EXPECT_NEAR(f_sf(4.102821, 2, 10), 0.05, 1e-7);
  EXPECT_NEAR(f_sf(3.098391, 3, 20), 0.05, 1e-7);
  EXPECT_NEAR(f_sf(10.044289, 1, 10), 0.01, 1e-7);
  EXPECT_NEAR(f_sf(3.259167, 4, 12), 0.05, 1e-7);
  // F(1, ν) is t²: P(F > t²) = 2 P(T > t)
  EXPECT_NEAR(f_sf(2.3 * 2.3, 1, 7), 2 * (1 - t_cdf(2.3, 7)), 1e-13);
}

TEST(Holm, FixedVector) {
  // sorted 0.005, 0.01, 0.03, 0.04 -> ×4, ×3, ×2, ×1 = 0.02, 0.03, 0.06, 0.04 -> monotone 0.06
  const auto h = holm({0.01, 0.04, 0.03, 0.005});
  ASSERT_EQ(h.size(), 4u);
  EXPECT_NEAR(h[0], 0.03, 1e-15);
  EXPECT_NEAR(h[1], 0.06, 1e-15);
  EXPECT_NEAR(h[2], 0.06, 1e-15);
  EXPECT_NEAR(h[3], 0.02, 1e-15);
  // capped at 1; NaN left out of the family
  const auto g = holm({0.6, NAN, 0.2});
  EXPECT_NEAR(g[0], 0.6, 1e-15);
  EXPECT_TRUE(std::isnan(g[1]));
  EXPECT_NEAR(g[2], 0.4, 1e-15);
  EXPECT_DOUBLE_EQ(holm({0.7, 0.9})[1], 1.0);
}

// ---- repeated measures on a hand-worked table ------------------------------------------------

// 6 subjects × 3 conditions (A, B, C)
const std::vector<std::vector<double>> kTable{{1, 3, 5}, {2, 4, 3}, {3, 6, 7}, {2, 2, 4}, {4, 5, 9}, {1, 4, 4}};

TEST(RepeatedMeasures, AnovaByHand) {
  // totals: A 13, B 24, C 32, T = 69, N = 18, T²/N = 264.5, Σy² = 337
  // SS_cond = (13² + 24² + 32²)/6 − 264.5 = 30.3333; subject totals 9 9 16 8 18 9:
  // SS_subj = 887/3 − 264.5 = 31.1667; SS_total = 72.5; SS_err = 11
  // F = (30.3333/2) / (11/10) = 13.78788; p = (1 + 2F/10)^−5 = 0.0013349385;
  // partial η² = 30.3333 / 41.3333 = 0.733871
  const RmAnovaResult r = rm_anova(kTable);
  EXPECT_EQ(r.n, 6);
  EXPECT_EQ(r.k, 3);
  EXPECT_NEAR(r.ss_condition, 91.0 / 3, 1e-12);
  EXPECT_NEAR(r.ss_subject, 187.0 / 6, 1e-12);
  EXPECT_NEAR(r.ss_error, 11.0, 1e-12);
  EXPECT_EQ(r.df1, 2);
  EXPECT_EQ(r.df2, 10);
  EXPECT_NEAR(r.F, 13.787878787878785, 1e-12);
  EXPECT_NEAR(r.p, 0.0013349385466080547, 1e-12);
  EXPECT_NEAR(r.partial_eta2, 0.7338709677419355, 1e-12);
}

TEST(RepeatedMeasures, FriedmanByHandWithTies) {
  // ranks per subject (mid-ranks): 1 2 3 | 1 3 2 | 1 2 3 | 1.5 1.5 3 | 1 2 3 | 1 2.5 2.5
  // R = 6.5, 13, 16.5; Σ(R − 12)² = 51.5; Σr² = 83; n k (k+1)²/4 = 72
  // Q = 2 · 51.5 / (83 − 72) = 103/11 = 9.363636 (the uncorrected 8.58333 over the tie factor
  // 1 − 12/144); p = e^{−Q/2} = 0.0092621583; Kendall's W = Q / (6·2) = 0.780303
  const FriedmanResult f = friedman(kTable);
  ASSERT_EQ(f.rank_sums.size(), 3u);
  EXPECT_DOUBLE_EQ(f.rank_sums[0], 6.5);
  EXPECT_DOUBLE_EQ(f.rank_sums[1], 13);
  EXPECT_DOUBLE_EQ(f.rank_sums[2], 16.5);
  EXPECT_NEAR(f.q, 103.0 / 11, 1e-12);
  EXPECT_EQ(f.df, 2);
  EXPECT_NEAR(f.p, 0.009262158280646604, 1e-12);
  EXPECT_NEAR(f.kendall_w, 0.7803030303030303, 1e-12);
}

TEST(RepeatedMeasures, PairedDifferenceByHand) {
  // B − A: 2 2 3 0 1 3; mean 11/6, sd √(6.8333/5) = 1.1690452, se = sd/√6;
  // t = 3.8413666; two-sided p from the closed form of t with 5 df:
  // F(t) = ½ + [θ + sinθ cosθ (1 + ⅔cos²θ)]/π, θ = atan(t/√5) -> p = 0.0121068547;
  // 95% CI = mean ± 2.570582 se = [0.606496, 3.060171]
  const PairedResult p = paired_difference(kTable, 0, 1);
  EXPECT_EQ(p.n, 6);
  EXPECT_NEAR(p.mean, 11.0 / 6, 1e-14);
  EXPECT_NEAR(p.sd, 1.1690451944500122, 1e-12);
  EXPECT_NEAR(p.t, 3.8413666267326794, 1e-10);
  EXPECT_NEAR(p.p, 0.012106854691433355, 1e-10);
  EXPECT_NEAR(p.ci_low, 0.6064955631840312, 1e-6);
  EXPECT_NEAR(p.ci_high, 3.0601711034826353, 1e-6);
}

TEST(RepeatedMeasures, TrialsAveragedPerSubjectAndConditionIncompleteSubjectsLeftOut) {
  // two trials per cell, their means the table; subject S7 misses condition C and is left out
  std::vector<Observation> obs;
  const char* cond[] = {"A", "B", "C"};
  for (int i = 0; i < 6; ++i)
    for (int j = 0; j < 3; ++j)
      for (double d : {-0.5, 0.5}) {
        obs.push_back({"S" + std::to_string(i + 1), cond[j], "m1", kTable[i][j] + d});
        obs.push_back({"S" + std::to_string(i + 1), cond[j], "m2", 2 * kTable[i][j] + d * (i + 1)});
      }
  obs.push_back({"S7", "A", "m1", 100});
  obs.push_back({"S7", "B", "m1", -100});
  const auto c = compare_conditions(obs);
  ASSERT_EQ(c.size(), 2u);
  const auto& m1 = c[0];
  EXPECT_EQ(m1.variable, "m1");
  EXPECT_EQ(m1.subjects, 6);
  ASSERT_EQ(m1.dropped.size(), 1u);
  EXPECT_EQ(m1.dropped[0], "S7");
  EXPECT_NEAR(m1.anova.F, 13.787878787878785, 1e-10);
  EXPECT_NEAR(m1.friedman.q, 103.0 / 11, 1e-12);
  ASSERT_EQ(m1.summary.size(), 3u);
  EXPECT_NEAR(m1.summary[0].mean, 13.0 / 6, 1e-12);
  EXPECT_NEAR(m1.summary[2].mean, 32.0 / 6, 1e-12);
  ASSERT_EQ(m1.pairs.size(), 3u);  // B−A, C−A, C−B
  EXPECT_NEAR(m1.pairs[0].mean, 11.0 / 6, 1e-12);
  EXPECT_NEAR(m1.pairs[1].mean, 19.0 / 6, 1e-12);
  // m2 = 2 × table (scaling leaves F, p unchanged): Holm over the 2 variables doubles the
  // smaller p (equal ones: both 2p)
  EXPECT_NEAR(c[1].anova.F, m1.anova.F, 1e-9);
  EXPECT_NEAR(m1.anova_p_holm, 2 * m1.anova.p, 1e-12);
  EXPECT_NEAR(c[1].anova_p_holm, 2 * m1.anova.p, 1e-12);
  EXPECT_NEAR(m1.friedman_p_holm, 2 * m1.friedman.p, 1e-12);
  EXPECT_EQ(m1.pairs_p_holm.size(), 3u);
}

// ---- the tests keep their level; they find a real difference -----------------------------------

struct Rates {
  double anova = 0, friedman = 0, paired = 0, ci_miss = 0;
};

// `experiments` experiments of n subjects × k conditions: subject effect N(0, 1), noise
// N(0, 0.5), condition k−1 shifted by `effect`
Rates simulate(int experiments, int n, int k, double effect, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> subject(0, 1), noise(0, 0.5);
  Rates r;
  for (int e = 0; e < experiments; ++e) {
    std::vector<std::vector<double>> y(n, std::vector<double>(k));
    for (auto& row : y) {
      const double s = subject(rng);
      for (int j = 0; j < k; ++j) row[j] = s + noise(rng) + (j == k - 1 ? effect : 0);
    }
    r.anova += rm_anova(y).p < 0.05;
    r.friedman += friedman(y).p < 0.05;
    const PairedResult p = paired_difference(y, 0, k - 1);
    r.paired += p.p < 0.05;
    r.ci_miss += (effect < p.ci_low || effect > p.ci_high);
  }
  r.anova /= experiments;
  r.friedman /= experiments;
  r.paired /= experiments;
  r.ci_miss /= experiments;
  return r;
}

// The exact level of Friedman's test at p < 0.05 (χ² with k − 1 = 2 df) for n subjects and 3
// conditions without ties: under the null each subject's ranks are one of the 3! orders with
// equal probability, so the distribution of the rank sums (R1, R2) follows by convolution.
double friedman_exact_level(int n) {
  std::map<std::pair<int, int>, double> p{{{0, 0}, 1.0}};
  const int perm[6][3] = {{1, 2, 3}, {1, 3, 2}, {2, 1, 3}, {2, 3, 1}, {3, 1, 2}, {3, 2, 1}};
  for (int i = 0; i < n; ++i) {
    std::map<std::pair<int, int>, double> next;
    for (const auto& [r, w] : p)
      for (const auto& o : perm) next[{r.first + o[0], r.second + o[1]}] += w / 6;
    p.swap(next);
  }
  double level = 0;
  for (const auto& [r, w] : p) {
    const double R1 = r.first, R2 = r.second, R3 = 6.0 * n - R1 - R2;
    const double q = 12.0 / (n * 3 * 4) * (R1 * R1 + R2 * R2 + R3 * R3) - 3.0 * n * 4;
    if (std::exp(-q / 2) < 0.05) level += w;
  }
  return level;
}

TEST(RepeatedMeasures, FalsePositiveRateNearTheNominalLevel) {
  // 4000 null experiments per seed: the number of rejections is Binomial(4000, 0.05), sd 13.8;
  // the band is ±4 sd (0.0362 .. 0.0638). Friedman's statistic is discrete, so its χ² cut-off
  // has an exact level of its own (0.058 at n = 12), computed above: its rate is checked
  // against that level with the same band.
  const int N = 4000;
  const double sd = std::sqrt(0.05 * 0.95 / N);
  const double friedman_level = friedman_exact_level(12);
  std::cout << "Friedman's exact level at n = 12, k = 3: " << friedman_level << "\n";
  EXPECT_GT(friedman_level, 0.04);
  EXPECT_LT(friedman_level, 0.07);
  for (unsigned seed : {1u, 2u, 3u}) {
    const Rates r = simulate(N, 12, 3, 0.0, seed);
    std::cout << "seed " << seed << ": rejection rate at 0.05: RM-ANOVA " << r.anova << ", Friedman " << r.friedman
              << ", paired t " << r.paired << "; 95% CI misses 0: " << r.ci_miss << "\n";
    EXPECT_NEAR(r.anova, 0.05, 4 * sd) << "seed " << seed;
    EXPECT_NEAR(r.paired, 0.05, 4 * sd) << "seed " << seed;
    EXPECT_NEAR(r.ci_miss, 0.05, 4 * sd) << "seed " << seed;  // the 95% interval covers 0
    EXPECT_NEAR(r.friedman, friedman_level, 4 * sd) << "seed " << seed;
  }
}

TEST(RepeatedMeasures, BuiltInDifferenceIsFound) {
  // a shift of 2 noise sd in one condition of three, 12 subjects
  const Rates r = simulate(1000, 12, 3, 1.0, 11);
  std::cout << "power: RM-ANOVA " << r.anova << ", Friedman " << r.friedman << ", paired t " << r.paired
            << "; CI misses the shift: " << r.ci_miss << "\n";
  EXPECT_GT(r.anova, 0.95);
  EXPECT_GT(r.friedman, 0.85);
  EXPECT_GT(r.paired, 0.95);
  // the interval covers the true shift 95% of the time
  EXPECT_NEAR(r.ci_miss, 0.05, 4 * std::sqrt(0.05 * 0.95 / 1000));
}

}  // namespace
}  // namespace cohort
