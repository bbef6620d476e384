// Issue 6 measurement (not a timing): how far CMC's closed loop carries differences far below
// its own tolerances, on the gait10dof18musc walk tutorial (walk_Setup_CMC.xml with
// subject01.osim, 0.6–1.9 s). The run with the setup as it is (by default: OpenSim's Ipopt on
// the fast target), and the same run with one setting changed within what OpenSim itself
// accepts: the root solver's tolerance on each control (OpenSim's 4e-3) at 3.9e-3 and 1e-4, the
// actuator predictor's accuracy (5e-6) at 1e-7, each window's exact optimum instead of Ipopt's
// stopping point. For each pair, the worst muscle activation RMS between the two (the first splined at
// the second's rows, as the tests compare), and each run against OpenSim 4.6's run of the same
// setup. Prints a Markdown section for BENCHMARKS.md.
//   cmc_sensitivity_bench
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include "pipeline/run_cmc.hpp"
#include "pipeline/setup.hpp"
#include "pipeline/sto.hpp"

namespace fs = std::filesystem;
using namespace cohort;

namespace {

struct Worst {
  double rms = 0;
  std::string label;
};

// the largest RMS over the columns of `b` whose label ends with `suffix` of (a splined at b's
// rows − b), times `scale` (compare_columns, b as the result, a as the standard)
Worst worst_column(const Table& a, const Table& b, const std::string& suffix, double scale = 1) {
  Worst w;
  for (const ColumnRms& c : compare_columns(b, a)) {
    if (!c.label.ends_with(suffix) || scale * c.rms <= w.rms) continue;
    // the component's name: the path's element before the quantity
    const auto e = c.label.rfind('/'), b0 = c.label.rfind('/', e - 1);
    w = {scale * c.rms, c.label.substr(b0 + 1, e - b0 - 1)};
  }
  return w;
}

struct Variant {
  const char* label;
  double root_tolerance, predictor_accuracy;
  CmcOptions::FastSolver solver = CmcOptions::FastSolver::OpenSimIpopt;
};

}  // namespace

int main() {
  const fs::path W = fs::path(COHORT_SHARED_DIR) / "reference/opensim/gait10dof18musc_walk";
  const fs::path std46 = fs::path(COHORT_SHARED_DIR) / "reference/opensim46/gait10dof18musc_walk/cmc/walk_subject_states.sto";
  if (!fs::exists(W / "walk_Setup_CMC.xml") || !fs::exists(std46)) {
    std::fprintf(stderr, "cmc_sensitivity_bench: needs %s and %s\n", W.c_str(), std46.c_str());
    return 2;
  }
  const Table opensim = read_sto(std46.string());
  const std::vector<Variant> variants = {
      {"as set up (OpenSim's Ipopt on the fast target, root tolerance 4e-3, predictor accuracy 5e-6)", 4e-3, 5e-6},
      {"root tolerance 3.9e-3", 3.9e-3, 5e-6},
      {"root tolerance 1e-4", 1e-4, 5e-6},
      {"predictor accuracy 1e-7", 4e-3, 1e-7},
      {"each window's exact optimum (`--exact-optimum`)", 4e-3, 5e-6, CmcOptions::FastSolver::ExactQP}};
  std::vector<Table> runs;
  for (std::size_t i = 0; i < variants.size(); ++i) {
    CmcOptions o;
    o.root_tolerance = variants[i].root_tolerance;
    o.predictor_accuracy = variants[i].predictor_accuracy;
    o.fast_solver = variants[i].solver;
    RunToolOptions opt;
    opt.out_dir = (fs::temp_directory_path() / ("cohort-cmc-sensitivity-" + std::to_string(i))).string();
    opt.model = (W / "subject01.osim").string();
    CmcRunSummary sum;
    run_cmc_tool(SetupFile((W / "walk_Setup_CMC.xml").string()), opt, &o, &sum);
    if (sum.status != CmcResult::Status::Success) std::fprintf(stderr, "%s: %s\n", variants[i].label, sum.message.c_str());
    runs.push_back(read_sto(sum.states_file));
  }
  std::printf("| gait10dof18musc walk, 0.6–1.9 s | worst activation RMS against the run as set up | "
              "against OpenSim 4.6 | worst coordinate RMS against OpenSim 4.6 |\n|---|---|---|---|\n");
  const double deg = 180 / M_PI;
  for (std::size_t i = 0; i < variants.size(); ++i) {
    const Worst self = worst_column(runs[i], runs[0], "/activation"), os = worst_column(runs[i], opensim, "/activation");
    const Worst q = worst_column(runs[i], opensim, "/value", deg);
    char a[96] = "–";
    if (i > 0) std::snprintf(a, sizeof a, "%.3f (%s)", self.rms, self.label.c_str());
    std::printf("| %s | %s | %.3f (%s) | %.2f° (%s) |\n", variants[i].label, a, os.rms, os.label.c_str(), q.rms,
                q.label.c_str());
  }
  return 0;
}
