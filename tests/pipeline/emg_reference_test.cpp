// EMG files (pipeline/emg_io.hpp) and the validation of static optimization against recorded EMG
// (solvers/emg.hpp) on OpenSim's walk_armless18musc_emg case (Moco's exampleEMGTracking data:
// ../shared/reference/opensim/README.md, "Case walk_armless18musc_emg").
//
// The reference case has no OpenSim output to match: emg.sto holds processed envelopes (2 kHz,
// each channel normalised to a peak of 1) of the left leg's muscles in the same walk as
// coordinates.mot and grf.mot. We run our static optimization on it (AnalyzeTool setup written
// here, coordinates low-pass filtered at 6 Hz as the Moco example does, CoordinateActuators as
// residuals and reserves) and compare the activations with the EMG through the metrics. What is
// asserted is physiological, not a number from elsewhere: the channels whose EMG shows one clear
// burst correlate positively with the left-leg muscle they record, and better than with the same
// muscle of the right leg, whose bursts fall at other times of the gait cycle.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>

#include "model/error.hpp"
#include "pipeline/emg_io.hpp"
#include "pipeline/run_so.hpp"
#include "pipeline/sto.hpp"
#include "solvers/emg.hpp"
#include "tests/test_support.hpp"

namespace cohort {
namespace {

namespace fs = std::filesystem;

std::string write(const fs::path& p, const std::string& text) {
  std::ofstream(p) << text;
  return p.string();
}

std::string error_of(const std::string& path, const EmgReadOptions& o = {}) {
  try {
    read_emg(path, o);
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

// ---------------------------------------------------------------------------------------------
// reading

TEST(EmgIo, CsvWithTimeColumnOrRate) {
  const fs::path dir = test::temp_dir("emg_io");
  // time first, comma separated, a quoted label, an empty cell, a comment line before the header
  const Table a = read_emg(write(dir / "a.csv", "# exported\ntime,\"TA\",soleus\n0,0.5,-1\n0.001,,2e-3\n0.002,1,3\n"));
  ASSERT_EQ(a.labels, (std::vector<std::string>{"TA", "soleus"}));
  ASSERT_EQ(a.rows(), 3);
  EXPECT_EQ(a.time[1], 0.001);
  EXPECT_EQ(a.data(0, 1), -1);
  EXPECT_EQ(a.data(1, 1), 2e-3);
  EXPECT_TRUE(std::isnan(a.data(1, 0)));
  EXPECT_EQ(a.file, (dir / "a.csv").string());
  // no time column: the rate gives the times; semicolons
  EmgReadOptions o;
  o.rate_hz = 1000;
  o.start_time_s = 0.5;
  const Table b = read_emg(write(dir / "b.csv", "EMG1;EMG2\n1;2\n3;4\n5;6\n"), o);
  ASSERT_EQ(b.labels, (std::vector<std::string>{"EMG1", "EMG2"}));
  EXPECT_NEAR(b.time[2], 0.502, 1e-15);
  EXPECT_EQ(b.data(2, 1), 6);
  EXPECT_EQ(declared_emg_rate(b), 1000);
  // the rate goes through to the processing's check
  EmgProcessingOptions po;
  po.declared_rate_hz = declared_emg_rate(b);
  EXPECT_NEAR(process_emg(b, po).sample_rate_hz, 1000, 1e-9);
}

TEST(EmgIo, BadFilesNameFileAndLine) {
  const fs::path dir = test::temp_dir("emg_io_bad");
  std::string m = error_of(write(dir / "c.csv", "time,a\n0,1\n0.001,x\n"));
  EXPECT_NE(m.find("c.csv:3:"), std::string::npos) << m;
  EXPECT_NE(m.find("'x' is not a number"), std::string::npos) << m;
  m = error_of(write(dir / "d.csv", "time,a,b\n0,1,2\n0.001,1\n"));
  EXPECT_NE(m.find("d.csv:3:"), std::string::npos) << m;
  m = error_of(write(dir / "e.csv", "time,a\n0,1\n0.002,1\n0.001,1\n"));
  EXPECT_NE(m.find("e.csv:4:"), std::string::npos) << m;
  EXPECT_NE(m.find("does not increase"), std::string::npos) << m;
  m = error_of(write(dir / "f.csv", "a,b\n0,1\n"));
  EXPECT_NE(m.find("f.csv:1:"), std::string::npos) << m;
  EXPECT_NE(m.find("no sample rate"), std::string::npos) << m;
  m = error_of(write(dir / "g.csv", "0,1\n1,2\n"));
  EXPECT_NE(m.find("no header row"), std::string::npos) << m;
  m = error_of(write(dir / "h.csv", "time,a,a\n0,1,2\n"));
  EXPECT_NE(m.find("twice"), std::string::npos) << m;
  // a given rate the time column contradicts (2 kHz said, 1 kHz found)
  EmgReadOptions o;
  o.rate_hz = 2000;
  m = error_of(write(dir / "i.csv", "time,a\n0,1\n0.001,2\n0.002,3\n"), o);
  EXPECT_NE(m.find("i.csv"), std::string::npos) << m;
  EXPECT_NE(m.find("2000 Hz"), std::string::npos) << m;
  // the same in a .sto header, and a .sto whose times go back (line of the row)
  m = error_of(write(dir / "j.sto", "emg\nDataRate=500\nendheader\ntime\ta\n0\t1\n0.001\t2\n0.002\t3\n"));
  EXPECT_NE(m.find("header's rate"), std::string::npos) << m;
  m = error_of(write(dir / "k.sto", "emg\nendheader\ntime\ta\n0\t1\n0.001\t2\n0.0005\t3\n"));
  EXPECT_NE(m.find("k.sto:6:"), std::string::npos) << m;  // name, endheader, labels, 3 rows
  m = error_of(write(dir / "l.c3d", "x"));
  EXPECT_NE(m.find("not known"), std::string::npos) << m;
  m = error_of((dir / "missing.csv").string());
  EXPECT_NE(m.find("missing.csv"), std::string::npos) << m;
}

TEST(EmgIo, MocoEnvelopesAreTakenAsTheyAre) {
  REQUIRE_REFERENCE();
  const Table emg = read_emg((test::reference_dir() / "walk_armless18musc_emg/emg.sto").string());
  ASSERT_EQ(emg.cols(), 8);
  const EmgProcessingResult p = process_emg(emg);
  EXPECT_NEAR(p.sample_rate_hz, 2000, 1e-6);
  for (const EmgChannelProcessing& c : p.channels) {
    EXPECT_TRUE(c.ok()) << c.channel << ": " << c.status;
    // non-negative within 5 % (tibialis_anterior dips to -0.022) and almost no energy above
    // 20 Hz: an envelope by the automatic rule
    EXPECT_FALSE(c.raw) << c.channel << " hf " << c.hf_fraction;
    EXPECT_LT(c.hf_fraction, 0.01) << c.channel;
  }
  EXPECT_EQ(p.envelope.data, emg.data);
  EXPECT_TRUE(p.warnings.empty());
  // each channel was normalised to a peak of 1 by the data set's authors
  const EmgNormaliser nz = emg_normaliser(p.envelope);
  for (Eigen::Index j = 0; j < nz.peak.size(); ++j) EXPECT_NEAR(nz.peak[j], 1.0, 1e-12) << nz.labels[j];
}

// ---------------------------------------------------------------------------------------------
// static optimization against the EMG

// Residuals on the pelvis and lumbar joint (no muscles there; strong, optimal force 100),
// reserves on hip adduction/rotation (only glmax2 and psoas cross them; 50) and weak reserves on
// hip flexion, knee and ankle (1 N·m: the muscles do that work). Subtalar and mtp are locked in
// the model; knee_angle_*_beta follow the knees through their coupler constraints.
std::string reserves_xml() {
  struct R {
    std::string coordinate;
    double optimal_force;
  };
  std::vector<R> rs = {{"pelvis_tilt", 100}, {"pelvis_list", 100}, {"pelvis_rotation", 100}, {"pelvis_tx", 100},
                       {"pelvis_ty", 100}, {"pelvis_tz", 100}, {"lumbar_extension", 100}, {"lumbar_bending", 100},
                       {"lumbar_rotation", 100}};
  for (const char* side : {"r", "l"}) {
    for (const char* c : {"hip_adduction", "hip_rotation"}) rs.push_back({std::string(c) + "_" + side, 50});
    for (const char* c : {"hip_flexion", "knee_angle", "ankle_angle"}) rs.push_back({std::string(c) + "_" + side, 1});
  }
  std::string x = "<?xml version=\"1.0\" encoding=\"UTF-8\" ?>\n<OpenSimDocument Version=\"30000\">\n"
                  "<ForceSet name=\"reserves\">\n<objects>\n";
  for (const R& r : rs) {
    char buf[512];
    std::snprintf(buf, sizeof buf,
                  "<CoordinateActuator name=\"reserve_%s\"><coordinate>%s</coordinate><optimal_force>%g"
                  "</optimal_force><min_control>-Inf</min_control><max_control>Inf</max_control>"
                  "</CoordinateActuator>\n",
                  r.coordinate.c_str(), r.coordinate.c_str(), r.optimal_force);
    x += buf;
  }
  return x + "</objects>\n</ForceSet>\n</OpenSimDocument>\n";
}

std::string setup_xml(const fs::path& ref, double t0, double t1) {
  const std::string times = "<initial_time>" + std::to_string(t0) + "</initial_time><final_time>" + std::to_string(t1) +
                            "</final_time>";
  return "<?xml version=\"1.0\" encoding=\"UTF-8\" ?>\n<OpenSimDocument Version=\"30000\">\n"
         "<AnalyzeTool name=\"emg_walk\">\n"
         "<model_file>" + (ref / "subject_walk_armless_18musc.osim").string() + "</model_file>\n"
         "<replace_force_set>false</replace_force_set>\n"
         "<force_set_files>reserves.xml</force_set_files>\n"
         "<results_directory>results</results_directory>\n" + times + "\n"
         "<AnalysisSet name=\"Analyses\"><objects><StaticOptimization name=\"StaticOptimization\">"
         "<on>true</on><start_time>" + std::to_string(t0) + "</start_time><end_time>" + std::to_string(t1) +
         "</end_time><step_interval>1</step_interval><in_degrees>true</in_degrees>"
         "<use_model_force_set>true</use_model_force_set><activation_exponent>2</activation_exponent>"
         "<use_muscle_physiology>true</use_muscle_physiology>"
         "<optimizer_convergence_criterion>0.0001</optimizer_convergence_criterion>"
         "<optimizer_max_iterations>100</optimizer_max_iterations>"
         "</StaticOptimization></objects><groups /></AnalysisSet>\n"
         "<external_loads_file>" + (ref / "external_loads.xml").string() + "</external_loads_file>\n"
         "<coordinates_file>" + (ref / "coordinates.mot").string() + "</coordinates_file>\n"
         "<lowpass_cutoff_frequency_for_coordinates>6</lowpass_cutoff_frequency_for_coordinates>\n"
         "</AnalyzeTool>\n</OpenSimDocument>\n";
}

TEST(EmgReference, StaticOptimizationAgainstMocoWalkEmg) {
  REQUIRE_REFERENCE();
  const fs::path ref = test::reference_dir() / "walk_armless18musc_emg";
  const fs::path tmp = test::temp_dir("emg_walk");
  write(tmp / "reserves.xml", reserves_xml());
  // the EMG's whole range, 0.83-2.0 s (118 frames of the 100 Hz coordinates)
  const std::string setup_path = write(tmp / "setup.xml", setup_xml(ref, 0.83, 2.0));
  RunToolOptions ro;
  ro.out_dir = tmp.string();
  StaticOptimizationRunSummary summary;
  const RunToolReport rep = run_static_optimization_tool(SetupFile(setup_path), ro, nullptr, &summary);
  ASSERT_EQ(rep.outputs.size(), 2u);
  EXPECT_EQ(summary.failed_frames, 0);
  EXPECT_GE(summary.frames, 110);
  const Table act = read_sto(rep.outputs[0]);

  const Table emg = read_emg((ref / "emg.sto").string());
  const EmgProcessingResult p = process_emg(emg);
  const EmgNormaliser nz = emg_normaliser(p.envelope);
  // Moco's exampleEMGTracking mapping (left leg) and the README's inference for the rest
  const std::vector<EmgChannelMapping> left = {
      {"soleus", {"soleus_l"}},     {"gastrocnemius", {"gasmed_l"}}, {"tibialis_anterior", {"tibant_l"}},
      {"hamstrings", {"semimem_l"}}, {"biceps_femoris", {"bfsh_l"}},  {"vastus", {"vasint_l"}},
      {"rectus_femoris", {"recfem_l"}}, {"gluteus", {"glmax2_l"}}};
  std::vector<EmgChannelMapping> right = left;
  for (EmgChannelMapping& m : right) m.muscles[0].back() = 'r';

  const EmgValidationResult vl = validate_emg(p.envelope, nz, act, left);
  const EmgValidationResult vr = validate_emg(p.envelope, nz, act, right);
  EmgValidationOptions est;
  est.delay.mode = EmgDelayMode::estimate;
  const EmgValidationResult ve = validate_emg(p.envelope, nz, act, left, est);
  std::printf("SO %d frames, %.3f ms per frame\n", summary.frames, 1e3 * summary.solve_seconds / summary.frames);
  std::printf("%-18s %-10s %7s %7s %7s %7s %8s %8s %6s | %7s | %8s %7s\n", "channel", "muscle", "r", "rmse", "xcorr",
              "lag_s", "onset_d", "offset_d", "n", "r_right", "delay_s", "r_delay");
  for (std::size_t k = 0; k < left.size(); ++k) {
    const EmgChannelValidation& c = vl.channels[k];
    ASSERT_TRUE(c.ok()) << c.channel << ": " << c.status;
    ASSERT_TRUE(vr.channels[k].ok()) << vr.channels[k].status;
    ASSERT_TRUE(ve.channels[k].ok()) << ve.channels[k].status;
    const EmgMetrics& m = c.metrics;
    std::printf("%-18s %-10s %7.3f %7.3f %7.3f %7.3f %8.3f %8.3f %6d | %7.3f | %8.4f %7.3f\n", c.channel.c_str(),
                c.muscle.c_str(), m.r, m.rmse, m.xcorr_max, m.lag_s, m.onset_diff_s, m.offset_diff_s, m.n,
                vr.channels[k].metrics.r, ve.channels[k].delay_s, ve.channels[k].metrics.r);
    EXPECT_EQ(m.n, summary.frames);
    EXPECT_GE(m.xcorr_max, m.r - 1e-12);
    EXPECT_GE(ve.channels[k].delay_s, 0);
    EXPECT_LE(ve.channels[k].delay_s, 0.15 + 1e-12);
  }
  // The channels with one clear burst in this EMG (see emg.sto): soleus and gastrocnemius in
  // late stance (push-off, about 1.2-1.6 s), tibialis anterior and gluteus at the start (heel
  // strike and loading response, 0.85-1.05 s). Plantarflexors, dorsiflexor and hip extensor are
  // the muscles static optimization must recruit there because they are the main (for soleus,
  // tibialis: the only) muscles of the model producing the joint moments at those instants.
  for (std::size_t k : {0u, 1u, 2u, 7u}) {
    EXPECT_GT(vl.channels[k].metrics.r, 0.3) << vl.channels[k].channel;
    EXPECT_GT(vl.channels[k].metrics.xcorr_max, 0.3) << vl.channels[k].channel;
  }
  // and the EMG is the left leg's: the right plantarflexors push off half a cycle away
  for (std::size_t k : {0u, 1u})
    EXPECT_GT(vl.channels[k].metrics.r, vr.channels[k].metrics.r + 0.3) << vl.channels[k].channel;

  // emg_envelope.sto: the normalised envelope on the SO times, written and read back
  const std::string env_path = (tmp / "emg_envelope.sto").string();
  write_sto(vl.envelope, env_path);
  const Table back = read_sto(env_path);
  ASSERT_EQ(back.labels.size(), left.size());
  EXPECT_EQ(back.time, act.time);
  EXPECT_EQ(back.data, vl.envelope.data);
  EXPECT_LE(back.data.maxCoeff(), 1.0 + 1e-12);
}

}  // namespace
}  // namespace cohort
