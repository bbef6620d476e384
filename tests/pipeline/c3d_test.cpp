// The C3D reader (pipeline/c3d.hpp) and `cohort convert` (pipeline/convert.hpp):
//   - files from the test writer (c3d_writer.hpp) in every processor type and data format read
//     back to the written numbers (integer data to half its scale);
//   - force plates of types 1-4 against the plate equations computed by hand here;
//   - OpenSim's subject01 walk (gait2354_walk) written as a C3D, converted back to .trc /
//     _grf.mot / ExternalLoads, gives the IK and ID results of the original files;
//   - bad files are InputErrors naming the byte offset or the parameter; mutated files (a fixed
//     seed, ~2 s) either read or throw InputError.
#include <gtest/gtest.h>

#include <Eigen/Dense>

#include <chrono>
#include <cstdlib>
#include <cstring>
#include <cmath>
#include <filesystem>
#include <random>
#include <sstream>

#include "model/error.hpp"
#include "model/osim_reader.hpp"
#include "pipeline/batch.hpp"
#include "pipeline/c3d.hpp"
#include "pipeline/manifest.hpp"
#include "pipeline/convert.hpp"
#include "pipeline/setup.hpp"
#include "pipeline/stages.hpp"
#include "pipeline/sto.hpp"
#include "pipeline/trc.hpp"
#include "tests/pipeline/c3d_writer.hpp"
#include "tests/test_support.hpp"

namespace cohort {
namespace {

namespace fs = std::filesystem;
using test::C3dWriteSpec;
using Proc = C3dFile::Processor;

const char* proc_name(Proc p) { return p == Proc::Intel ? "Intel" : p == Proc::Dec ? "DEC" : "SGI"; }

// a small file with every section: points (some invalid), analog channels with scales and
// offsets, two plates' parameters, events
C3dWriteSpec sample_spec(Proc proc, bool float_data, unsigned seed = 7) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> pos(-1500, 1500), res(0, 20), volt(-4, 4);
  C3dWriteSpec s;
  s.processor = proc;
  s.float_data = float_data;
  s.point_scale = 0.1;
  s.point_rate = 100;
  s.first_frame = 11;
  const int frames = 25, np = 5, nch = 4;
  s.point_labels = {"RHEE", "LHEE", "RTOE", "LTOE", "SACR"};
  s.points.resize(frames, 3 * np);
  s.residuals.resize(frames, np);
  for (int f = 0; f < frames; ++f)
    for (int k = 0; k < np; ++k) {
      for (int a = 0; a < 3; ++a) s.points(f, 3 * k + a) = pos(rng);
      s.residuals(f, k) = res(rng);
    }
  s.points.block(3, 3, 1, 3).setConstant(std::nan(""));  // LHEE invalid in frame 4
  s.points.block(10, 0, 2, 3).setConstant(std::nan(""));  // RHEE invalid in frames 11-12
  s.samples_per_frame = 4;
  s.analog_labels = {"EMG1", "EMG2", "Fz1", "Mx1"};
  s.analog_units = {"V", "V", "N", "Nmm"};
  s.analog_scale = {0.0005, -0.001, 0.25, 2.0};
  s.analog_offset = {0, 12, -3, 2048};
  s.gen_scale = 0.5;
  s.analog.resize(frames * s.samples_per_frame, nch);
  for (Eigen::Index r = 0; r < s.analog.rows(); ++r)
    for (int c = 0; c < nch; ++c) s.analog(r, c) = volt(rng) * (c < 2 ? 1.0 : 300.0);
  s.events = {{"Foot Strike", "Right", 0.125}, {"Foot Off", "Left", 0.2}, {"Foot Strike", "Right", 61.5}};
  return s;
}

// ---- round trips ---------------------------------------------------------------------------

TEST(C3dRead, EveryProcessorAndFormatReadsBackTheWrittenNumbers) {
  for (Proc proc : {Proc::Intel, Proc::Dec, Proc::Sgi})
    for (bool float_data : {false, true}) {
      SCOPED_TRACE(std::string(proc_name(proc)) + (float_data ? " float" : " integer"));
      const C3dWriteSpec s = sample_spec(proc, float_data);
      const C3dFile f = parse_c3d(test::c3d_bytes(s), "sample.c3d");
      EXPECT_EQ(f.processor, proc);
      EXPECT_EQ(f.float_data, float_data);
      EXPECT_EQ(f.point_labels, s.point_labels);
      EXPECT_EQ(f.analog_labels, s.analog_labels);
      EXPECT_EQ(f.analog_units, s.analog_units);
      EXPECT_EQ(f.point_rate, 100);
      EXPECT_EQ(f.analog_rate, 400);
      EXPECT_EQ(f.first_frame, 11);
      ASSERT_EQ(f.frames(), s.points.rows());
      // time base: frame f at (f - 1) / rate
      EXPECT_DOUBLE_EQ(f.point_time(0), 0.10);
      EXPECT_DOUBLE_EQ(f.analog_time(5), 0.10 + 5.0 / 400);
      // integer data: to half the scale's resolution; float: float precision
      for (Eigen::Index r = 0; r < s.points.rows(); ++r)
        for (Eigen::Index c = 0; c < s.points.cols(); ++c) {
          const double w = s.points(r, c), got = f.points(r, c);
          if (std::isnan(w)) {
            EXPECT_TRUE(std::isnan(got)) << r << "," << c;
            EXPECT_EQ(f.residuals(r, c / 3), -1);
            continue;
          }
          const double tol = float_data ? 1e-7 * std::abs(w) + 1e-9 : 0.05 + 1e-9;
          ASSERT_NEAR(got, w, tol) << r << "," << c;
          // the residual word keeps round(residual / |scale|) in its low byte (scale and result floats)
          EXPECT_NEAR(f.residuals(r, c / 3), std::round(s.residuals(r, c / 3) / 0.1) * 0.1, 2e-6);
        }
      for (Eigen::Index r = 0; r < s.analog.rows(); ++r)
        for (Eigen::Index c = 0; c < s.analog.cols(); ++c) {
          // integer: half a step of the channel's gain; float: the stored raw value (value / gain
          // + offset), SCALE, GEN_SCALE and the float the reader keeps each to float precision
          // (2^-24 relative), times the gain
          const double gain = std::abs(s.analog_scale[static_cast<std::size_t>(c)] * s.gen_scale);
          const double raw = std::abs(s.analog(r, c)) / gain + std::abs(s.analog_offset[static_cast<std::size_t>(c)]);
          const double tol = float_data ? 4 * 6e-8 * raw * gain + 1e-12 : gain / 2 + 1e-6 * std::abs(s.analog(r, c));
          ASSERT_NEAR(f.analog(r, c), s.analog(r, c), tol) << r << "," << c;
        }
      ASSERT_EQ(f.events.size(), 3u);
      EXPECT_EQ(f.events[0].label, "Foot Strike");
      EXPECT_EQ(f.events[0].context, "Right");
      EXPECT_NEAR(f.events[2].time, 61.5, 1e-5);  // one minute, 1.5 s
      const auto cycles = event_ranges(f, "Foot Strike", "Right");
      ASSERT_EQ(cycles.size(), 1u);
      EXPECT_NEAR(cycles[0].first, 0.125, 1e-6);
      EXPECT_NEAR(cycles[0].second, 61.5, 1e-5);
      // the markers as a MarkerTable: metres, frame numbers as the file counts them
      const MarkerTable m = c3d_markers(f, {});
      EXPECT_EQ(m.units, "mm");
      EXPECT_EQ(m.frames[0], 11);
      EXPECT_NEAR(m.xyz(0, 0), static_cast<double>(f.points(0, 0)) / 1000, 1e-12);
      EXPECT_FALSE(m.present(3, 1));
    }
}

TEST(C3dRead, ManyPointsUseLabels2AndLongTrialsTheTrialFields) {
  C3dWriteSpec s;
  s.float_data = true;
  s.processor = Proc::Sgi;
  const int np = 300;
  for (int k = 0; k < np; ++k) s.point_labels.push_back("M" + std::to_string(k));
  s.points = Eigen::MatrixXd::Random(3, 3 * np) * 100;
  s.first_frame = 70000;  // beyond the header's 16-bit frame words
  s.trial_fields = true;
  const C3dFile f = parse_c3d(test::c3d_bytes(s), "many.c3d");
  ASSERT_EQ(f.point_labels.size(), 300u);
  EXPECT_EQ(f.point_labels[299], "M299");
  EXPECT_NE(f.parameter("POINT:LABELS2"), nullptr);
  EXPECT_EQ(f.first_frame, 70000);
  EXPECT_NEAR(f.point_time(0), 69999.0 / 100, 1e-9);
  EXPECT_NEAR(f.points(2, 3 * 299 + 2), s.points(2, 3 * 299 + 2), 1e-4);
}

// ---- force plates --------------------------------------------------------------------------

// A plate in a Z-up lab, plate axes x = lab x, y = -lab y, z = -lab z (z down into the floor,
// as AMTI and Kistler plates are): corners in the plate's quadrants +x+y, -x+y, -x-y, +x-y.
C3dForcePlate plate_at(int type, const Eigen::Vector3d& centre_mm, double hx, double hy, std::vector<int> channels,
                       const Eigen::Vector3d& x = {1, 0, 0}, const Eigen::Vector3d& y = {0, -1, 0}) {
  C3dForcePlate p;
  p.type = type;
  const double sx[4] = {1, -1, -1, 1}, sy[4] = {1, 1, -1, -1};
  for (int k = 0; k < 4; ++k) p.corners[k] = centre_mm + sx[k] * hx * x + sy[k] * hy * y;
  p.channels = std::move(channels);
  return p;
}

TEST(C3dPlates, TypesOneToFourGiveTheHandComputedLoads) {
  // one frame of 4 analog samples; sample 3 is below the 20 N threshold on every plate
  C3dWriteSpec s;
  s.float_data = true;
  s.point_rate = 100;
  s.samples_per_frame = 4;
  s.point_labels = {"X"};
  s.points = Eigen::MatrixXd::Zero(1, 3);
  // plate 1 type 2, plate 2 type 4 (with a calibration matrix), plate 3 type 1, plate 4 type 3
  C3dForcePlate p1 = plate_at(2, {300, 200, 0}, 200, 300, {0, 1, 2, 3, 4, 5});
  p1.origin << 2, -3, -40;  // O -> surface centre, plate frame (mm): the centre is 40 mm above O
  C3dForcePlate p2 = plate_at(4, {800, 200, 0}, 200, 300, {6, 7, 8, 9, 10, 11});
  p2.origin << -1, 1.5, -35;
  p2.cal << 1.02, 0.01, 0, 0, 0, 0,  //
      -0.02, 0.98, 0.01, 0, 0, 0,    //
      0, 0, 1.5, 0, 0.002, 0,        //
      0, 0, 0, 1.1, 0, 0,            //
      0, 0.3, 0, 0, 0.9, 0,          //
      0, 0, 0, 0.01, 0, 1.2;
  C3dForcePlate p3 = plate_at(1, {300, 900, 0}, 200, 300, {12, 13, 14, 15, 16, 17});
  C3dForcePlate p4 = plate_at(3, {800, 900, 0}, 200, 300, {18, 19, 20, 21, 22, 23, 24, 25});
  p4.origin << 120, 200, -45;  // Kistler a, b, az0 (mm)
  s.plates = {p1, p2, p3, p4};
  for (int c = 0; c < 26; ++c) s.analog_labels.push_back("ch" + std::to_string(c + 1));
  s.analog_units.assign(26, "N");
  for (int c : {3, 4, 5, 9, 10, 11, 17}) s.analog_units[static_cast<std::size_t>(c)] = "Nmm";
  s.analog_units[15] = s.analog_units[16] = "mm";
  s.analog = Eigen::MatrixXd::Zero(4, 26);
  // plate 1: F (N) and M about O (N·mm) in the plate frame, the force on the subject (up in
  // the lab: -z of the plate)
  const double F1[3] = {30, -20, -700}, M1[3] = {15000, -9000, 2500};
  const double F2[3] = {-45, 60, -820}, M2[3] = {-21000, 12000, -1800};
  const double F3[3] = {10, 5, -600}, C3[2] = {35, -80}, T3 = 1500;  // type 1: COP (mm) and Tz (N·mm)
  const double k3[8] = {12, 8, -6, -9, -160, -150, -140, -170};     // type 3 channels (N)
  Eigen::Matrix<double, 6, 1> w2;
  w2 << F2[0], F2[1], F2[2], M2[0], M2[1], M2[2];
  const Eigen::Matrix<double, 6, 1> raw2 = p2.cal.inverse() * w2;  // what the amplifiers give
  for (int r = 0; r < 4; ++r) {
    const double k = r == 3 ? 0.01 : 1.0 + 0.1 * r;  // scaled loads; r = 3 below the threshold
    for (int a = 0; a < 3; ++a) {
      s.analog(r, a) = k * F1[a];
      s.analog(r, 3 + a) = k * M1[a];
      s.analog(r, 12 + a) = k * F3[a];
    }
    for (int a = 0; a < 6; ++a) s.analog(r, 6 + a) = k * raw2(a);
    s.analog(r, 15) = C3[0];
    s.analog(r, 16) = C3[1];
    s.analog(r, 17) = k * T3;
    for (int a = 0; a < 8; ++a) s.analog(r, 18 + a) = k * k3[a];
  }
  const C3dFile f = parse_c3d(test::c3d_bytes(s), "plates.c3d");
  ASSERT_EQ(f.plates.size(), 4u);
  C3dImportOptions o;
  o.lab_to_model = rotation_from_text("x-90", "test");  // model (x, y, z) = lab (x, z, -y)
  const auto loads = plate_loads(f, o);
  ASSERT_EQ(loads.size(), 4u);
  auto model = [](double x, double y, double z) { return Eigen::Vector3d(x, z, -y); };  // lab -> model
  auto plate_to_lab = [](double x, double y, double z) { return Eigen::Vector3d(x, -y, -z); };

  // type 2 by hand (C3D guide: ORIGIN = (ox, oy, oz) from O to the surface centre, dz = -oz the
  // depth of O): M_C = M_O + F x ORIGIN, COPx = (-My - Fx·dz)/Fz - ox, COPy = (Mx - Fy·dz)/Fz - oy
  // (relative to the centre), Tz = M_Cz - COPx·Fy + COPy·Fx; lengths in m, moments in N·m
  auto type2 = [&](const double* F, const double* M_Nmm, const Eigen::Vector3d& o_mm, const Eigen::Vector3d& c_mm,
                   double k, const PlateLoads& got, int row) {
    const double Fx = k * F[0], Fy = k * F[1], Fz = k * F[2];
    const double Mx = k * M_Nmm[0] / 1000, My = k * M_Nmm[1] / 1000, Mz = k * M_Nmm[2] / 1000;
    const double ox = o_mm(0) / 1000, oy = o_mm(1) / 1000, dz = -o_mm(2) / 1000;
    const double copx = (-My - Fx * dz) / Fz - ox;
    const double copy = (Mx - Fy * dz) / Fz - oy;
    const double Mcz = Mz + Fx * oy - Fy * ox;
    const double tz = Mcz - copx * Fy + copy * Fx;
    const Eigen::Vector3d cop_lab = c_mm / 1000 + plate_to_lab(copx, copy, 0);
    const Eigen::Vector3d F_lab = plate_to_lab(Fx, Fy, Fz), T_lab = plate_to_lab(0, 0, tz);
    EXPECT_LT((got.force.row(row).transpose() - model(F_lab(0), F_lab(1), F_lab(2))).norm(), 1e-3);
    EXPECT_LT((got.point.row(row).transpose() - model(cop_lab(0), cop_lab(1), cop_lab(2))).norm(), 1e-6);
    EXPECT_LT((got.torque.row(row).transpose() - model(T_lab(0), T_lab(1), T_lab(2))).norm(), 1e-4);
  };
  for (int r = 0; r < 3; ++r) {
    SCOPED_TRACE("sample " + std::to_string(r));
    const double k = 1.0 + 0.1 * r;
    type2(F1, M1, p1.origin, {300, 200, 0}, k, loads[0], r);
    type2(F2, M2, p2.origin, {800, 200, 0}, k, loads[1], r);  // CAL_MATRIX x raw = (F2, M2)
    // type 1: COP and Tz given, relative to the centre in the plate frame
    const Eigen::Vector3d cop3 = Eigen::Vector3d(300, 900, 0) / 1000 + plate_to_lab(C3[0] / 1000, C3[1] / 1000, 0);
    const Eigen::Vector3d F3l = plate_to_lab(k * F3[0], k * F3[1], k * F3[2]);
    EXPECT_LT((loads[2].point.row(r).transpose() - model(cop3(0), cop3(1), cop3(2))).norm(), 1e-7);
    EXPECT_LT((loads[2].force.row(r).transpose() - model(F3l(0), F3l(1), F3l(2))).norm(), 1e-4);
    EXPECT_NEAR(loads[2].torque(r, 1), -k * T3 / 1000, 1e-6);  // the plate's z is -lab z = -model y
    // type 3 (Kistler manual): Fx = fx12 + fx34, Fy = fy14 + fy23, Fz = Σfz,
    // Mx = b(fz1 + fz2 - fz3 - fz4), My = a(-fz1 + fz2 + fz3 - fz4), Mz = b(-fx12 + fx34) + a(fy14 - fy23),
    // ax = (Fx·az0 - My)/Fz, ay = (Fy·az0 + Mx)/Fz, Tz = Mz - Fy·ax + Fx·ay
    const double a = 0.120, b = 0.200, az0 = -0.045;
    const double* c = k3;
    const double Fx = k * (c[0] + c[1]), Fy = k * (c[2] + c[3]), Fz = k * (c[4] + c[5] + c[6] + c[7]);
    const double Mx = k * b * (c[4] + c[5] - c[6] - c[7]), My = k * a * (-c[4] + c[5] + c[6] - c[7]);
    const double Mz = k * (b * (-c[0] + c[1]) + a * (c[2] - c[3]));
    const double ax = (Fx * az0 - My) / Fz, ay = (Fy * az0 + Mx) / Fz, Tz = Mz - Fy * ax + Fx * ay;
    const Eigen::Vector3d cop4 = Eigen::Vector3d(0.8, 0.9, 0) + plate_to_lab(ax, ay, 0);
    EXPECT_LT((loads[3].point.row(r).transpose() - model(cop4(0), cop4(1), cop4(2))).norm(), 1e-7);
    const Eigen::Vector3d F4l = plate_to_lab(Fx, Fy, Fz);
    EXPECT_LT((loads[3].force.row(r).transpose() - model(F4l(0), F4l(1), F4l(2))).norm(), 1e-4);
    EXPECT_NEAR(loads[3].torque(r, 1), -Tz, 1e-6);
    EXPECT_NEAR(loads[3].torque.row(r).norm(), std::abs(Tz), 1e-6);  // a free moment: along the normal only
  }
  // below the threshold: force, point and torque 0 (OpenSim's _grf.mot convention)
  for (const auto& l : loads) {
    EXPECT_FALSE(l.contact[3]);
    EXPECT_EQ(l.force.row(3).norm() + l.point.row(3).norm() + l.torque.row(3).norm(), 0.0);
    EXPECT_TRUE(l.contact[0]);
  }
  // the _grf.mot columns: OpenSim's names, plate prefixes after the first
  const Table g = grf_table(f, loads);
  ASSERT_EQ(g.cols(), 36);
  EXPECT_EQ(g.labels[0], "ground_force_vx");
  EXPECT_EQ(g.labels[5], "ground_force_pz");
  EXPECT_EQ(g.labels[6], "1_ground_force_vx");
  EXPECT_EQ(g.labels[18], "3_ground_force_vx");
  EXPECT_EQ(g.labels[24], "ground_torque_x");
  EXPECT_EQ(g.labels[27], "1_ground_torque_x");
  // the other analog channels: none here (every channel belongs to a plate)
  EXPECT_EQ(analog_table(f).cols(), 0);
}

TEST(C3dPlates, ConvertWritesTheFilesAndAssignsPlatesToTheNearestFoot) {
  // two type-2 plates; the right heel stands on plate 2, the left heel on plate 1
  C3dWriteSpec s;
  s.point_rate = 50;
  s.samples_per_frame = 2;
  s.point_labels = {"RHEE", "RTOE", "LHEE", "LTOE"};
  const int frames = 10;
  s.points.resize(frames, 12);
  for (int f = 0; f < frames; ++f) {
    s.points.block<1, 3>(f, 0) << 800, 210, 40;
    s.points.block<1, 3>(f, 3) << 850, 380, 30;
    s.points.block<1, 3>(f, 6) << 300, 190, 40;
    s.points.block<1, 3>(f, 9) << 350, 360, 30;
  }
  s.plates = {plate_at(2, {300, 250, 0}, 200, 300, {0, 1, 2, 3, 4, 5}),
              plate_at(2, {800, 250, 0}, 200, 300, {6, 7, 8, 9, 10, 11})};
  s.analog_labels = {"Fx1", "Fy1", "Fz1", "Mx1", "My1", "Mz1", "Fx2", "Fy2", "Fz2", "Mx2", "My2", "Mz2", "EMG_TA", "EMG_GM"};
  s.analog_units = {"N", "N", "N", "Nmm", "Nmm", "Nmm", "N", "N", "N", "Nmm", "Nmm", "Nmm", "V", "V"};
  s.analog = Eigen::MatrixXd::Zero(frames * 2, 14);
  for (int r = 0; r < frames * 2; ++r) {
    s.analog(r, 2) = -500;  // COP at the centre
    s.analog(r, 8) = -600;
    s.analog(r, 12) = 0.001 * r;
    s.analog(r, 13) = -0.002 * r;
  }
  s.float_data = true;
  const auto dir = test::temp_dir("c3d_convert");
  const std::string path = (dir / "walk01.c3d").string();
  test::write_c3d(s, path);
  ConvertOptions o;
  o.out_dir = (dir / "out").string();
  o.import.lab_to_model = rotation_from_text("x-90", "test");
  const ConvertReport rep = convert_c3d(path, o);
  ASSERT_EQ(rep.plate_bodies, (std::vector<std::string>{"calcn_l", "calcn_r"}));
  ASSERT_EQ(rep.outputs.size(), 4u);
  const MarkerTable m = read_trc((dir / "out/walk01.trc").string());
  EXPECT_EQ(m.units, "mm");
  EXPECT_NEAR(m.position(0, "RHEE").y(), 0.040, 1e-9);   // lab z up -> model y up
  EXPECT_NEAR(m.position(0, "RHEE").z(), -0.210, 1e-9);  // lab y -> model -z
  const ExternalLoads el = read_external_loads((dir / "out/walk01_grf.xml").string());
  ASSERT_EQ(el.forces.size(), 2u);
  EXPECT_EQ(el.forces[0].applied_to_body, "calcn_l");
  EXPECT_EQ(el.forces[1].applied_to_body, "calcn_r");
  const Table grf = read_external_loads_data(el);
  const auto cols = resolve_external_load_columns(el, grf);
  EXPECT_NEAR(grf.data(0, cols[1].force[1]), 600, 1e-3);  // plate 2's force on the subject, up
  EXPECT_NEAR(grf.data(0, cols[1].point[0]), 0.8, 1e-6);
  const Table emg = read_sto((dir / "out/walk01_emg.sto").string());
  EXPECT_EQ(emg.labels, (std::vector<std::string>{"EMG_TA", "EMG_GM"}));
  EXPECT_EQ(emg.rows(), 20);
  EXPECT_NEAR(emg.time(1) - emg.time(0), 0.01, 1e-12);  // the analog rate, 100 Hz
  EXPECT_NEAR(emg.data(19, 1), -0.038, 1e-7);
  // an explicit assignment wins; a channel asked for by label
  o.import.plate_bodies = {{1, "calcn_r"}};
  o.emg_channels = {"EMG_GM"};
  const ConvertReport rep2 = convert_c3d(path, o);
  EXPECT_EQ(rep2.plate_bodies, (std::vector<std::string>{"calcn_r", "calcn_r"}));
  EXPECT_EQ(read_sto((dir / "out/walk01_emg.sto").string()).labels, (std::vector<std::string>{"EMG_GM"}));
  o.emg_channels = {"EMG_XX"};
  EXPECT_THROW(convert_c3d(path, o), InputError);
  // the manifest's dispatch: a .c3d where a .trc or an ExternalLoads goes
  EXPECT_EQ(read_markers_file(path, o.import).names, m.names);
  const ExternalLoads el2 = read_loads_file(path, (dir / "batch/grf.mot").string(), o.import);
  EXPECT_EQ(el2.forces.size(), 2u);
  EXPECT_TRUE(fs::exists(dir / "batch/grf.mot"));
}

// ---- subject01 walk through C3D: the same IK and ID ----------------------------------------

struct Walk {
  MarkerTable trc;
  Table grf;
};

// The walk as a C3D in a Z-up lab (model = R_x(-90°) lab): markers in mm as floats; both feet's
// loads on two plates (type 2 under the right foot, type 4 under the left) whose surfaces lie
// at the data's COP height (y = -7.5 mm); channels F and M about the plate origin (N, N·mm)
// from F, COP and torque of the .mot (the wrench about the plate centre: M_C = r × F + T).
C3dWriteSpec walk_as_c3d(const MarkerTable& trc, const Table& grf, bool float_data,
                         const Eigen::Matrix3d& R_ml = rotation_from_text("x-90", "test")) {
  const Eigen::Matrix3d R_lm = R_ml.transpose();
  // plate axes in the lab: x along the lab's x, z down (the model's -y), y = z x x
  const Eigen::Vector3d px(1, 0, 0), pz = R_lm * Eigen::Vector3d(0, -1, 0), py = pz.cross(px);
  Eigen::Matrix3d R_lp;
  R_lp << px, py, pz;
  C3dWriteSpec s;
  s.float_data = float_data;
  s.point_scale = 0.1;  // integer data: 0.1 mm
  s.point_rate = 60;
  s.point_labels = trc.names;
  const Eigen::Index nf = trc.num_frames(), nm = trc.num_markers();
  s.points.resize(nf, 3 * nm);
  for (Eigen::Index f = 0; f < nf; ++f)
    for (Eigen::Index k = 0; k < nm; ++k)
      s.points.block<1, 3>(f, 3 * k) = (R_lm * trc.position(f, static_cast<int>(k)) * 1000).transpose();
  s.samples_per_frame = 10;  // 600 Hz
  const Eigen::Index ns = nf * 10;
  const Eigen::Vector3d centres_model[2] = {{0.5, -0.0075, 0.1}, {0.5, -0.0075, -0.1}};
  C3dForcePlate plates[2];
  for (int p = 0; p < 2; ++p) {
    const Eigen::Vector3d c_lab = R_lm * centres_model[p] * 1000;
    plates[p] = plate_at(p == 0 ? 2 : 4, c_lab, 400, 300, {}, px, py);
    for (int k = 0; k < 6; ++k) plates[p].channels.push_back(6 * p + k);
    plates[p].origin << 1.5, -2.0, -38.0;
  }
  plates[1].cal << 1.01, 0.02, 0, 0, 0, 0, 0, 0.99, 0, 0, 0, 0.001, 0, 0, 1.2, 0, 0, 0,  //
      0, 0, 0, 1.05, 0.01, 0, 0, 0, 0, 0, 0.95, 0, 0.1, 0, 0, 0, 0, 1.1;
  s.plates = {plates[0], plates[1]};
  s.analog_labels = {"Fx1", "Fy1", "Fz1", "Mx1", "My1", "Mz1", "Fx2", "Fy2", "Fz2", "Mx2", "My2", "Mz2"};
  s.analog_units = {"N", "N", "N", "Nmm", "Nmm", "Nmm", "N", "N", "N", "Nmm", "Nmm", "Nmm"};
  // integer data: forces to 0.05 N, moments to 10 N·mm
  s.analog_scale.assign(12, float_data ? 1.0 : 0.05);
  if (!float_data)
    for (int c : {3, 4, 5, 9, 10, 11}) s.analog_scale[static_cast<std::size_t>(c)] = 10;
  s.analog = Eigen::MatrixXd::Zero(ns, 12);
  for (int p = 0; p < 2; ++p) {
    const std::string pre = p == 0 ? "" : "1_";
    const int fv = grf.require_column(pre + "ground_force_vx"), pv = grf.require_column(pre + "ground_force_px"),
              tv = grf.require_column(pre + "ground_torque_x");
    const Eigen::Vector3d c_lab = R_lm * centres_model[p];
    for (Eigen::Index r = 0; r < std::min<Eigen::Index>(ns, grf.rows()); ++r) {
      const Eigen::Vector3d F = R_lp.transpose() * R_lm * grf.data.block<1, 3>(r, fv).transpose();
      const Eigen::Vector3d P = R_lp.transpose() * (R_lm * grf.data.block<1, 3>(r, pv).transpose() - c_lab);
      const Eigen::Vector3d T = R_lp.transpose() * R_lm * grf.data.block<1, 3>(r, tv).transpose();
      const Eigen::Vector3d Mc = P.cross(F) + T;
      const Eigen::Vector3d Mo = Mc - F.cross(plates[p].origin / 1000);
      Eigen::Matrix<double, 6, 1> w;
      w << F, Mo * 1000;
      if (p == 1) w = plates[1].cal.inverse() * w;
      s.analog.block<1, 6>(r, 6 * p) = w.transpose();
    }
  }
  return s;
}

// IK with the tutorial's task set and the scaled model, then ID with its setup's filter
struct IkId {
  Table ik, id;
};
IkId run_ik_id(const Model& model, const MarkerTable& markers, const ExternalLoads& loads,
               const std::vector<IKTaskSpec>& tasks) {
  auto quiet = [](const std::string&) {};
  IkStageInput in;
  in.model = &model;
  in.markers = &markers;
  in.tasks = tasks;
  in.time_range = std::make_pair(0.4, 1.6);
  IkId out;
  out.ik = run_ik_stage(in, quiet).motion;
  IdStageInput id;
  id.model = &model;
  id.coordinates = &out.ik;
  id.loads = &loads;
  id.lowpass_cutoff_hz = 6;
  id.time_range = std::make_pair(0.5, 1.5);
  out.id = run_id_stage(id, quiet).generalized_forces;
  return out;
}

struct WalkDiff {
  double ik = 0, id = 0;  ///< worst |difference|: IK (deg or m); ID (fraction of the column's range)
  std::string id_label;
};

WalkDiff walk_through_c3d(bool float_data) {
  const fs::path dir = test::reference_dir() / "gait2354_walk";
  const auto tmp = test::temp_dir(float_data ? "c3d_walk_f" : "c3d_walk_i");
  // a C3D has no time column: its samples are at (frame - 1) / rate. The .trc and .mot hold
  // those times rounded to 3 and 4 decimals (0.017 for 1/60), so the reference run uses the
  // original files re-timed to frame / rate; everything else is as shipped.
  MarkerTable trc = read_trc((dir / "subject01_walk1.trc").string());
  for (Eigen::Index f = 0; f < trc.num_frames(); ++f) trc.time(f) = static_cast<double>(f) / 60;
  Table grf = read_sto((dir / "subject01_walk1_grf.mot").string());
  for (Eigen::Index r = 0; r < grf.rows(); ++r) grf.time(r) = static_cast<double>(r) / 600;
  write_sto(grf, (tmp / "walk_grf.mot").string());
  ExternalLoads original = read_external_loads((dir / "subject01_walk1_grf.xml").string());
  original.datafile_path = (tmp / "walk_grf.mot").string();

  const Model model = read_osim((dir / "OutputReference/subject01_simbody.osim").string());
  const SetupFile setup((dir / "subject01_Setup_IK.xml").string());
  const std::vector<IKTaskSpec> tasks = read_inverse_kinematics_setup(setup).tasks;
  const IkId ref = run_ik_id(model, trc, original, tasks);

  test::write_c3d(walk_as_c3d(trc, grf, float_data), (tmp / "walk.c3d").string());
  ConvertOptions o;
  o.out_dir = (tmp / "conv").string();
  o.import.lab_to_model = rotation_from_text("x-90", "test");
  o.import.force_threshold_n = 1e-3;  // keep the data's few-newton contact edges
  const ConvertReport rep = convert_c3d((tmp / "walk.c3d").string(), o);
  EXPECT_EQ(rep.plate_bodies, (std::vector<std::string>{"calcn_r", "calcn_l"}));  // from the heel/toe markers
  const MarkerTable conv_trc = read_trc((tmp / "conv/walk.trc").string());
  const ExternalLoads conv_loads = read_external_loads((tmp / "conv/walk_grf.xml").string());
  const IkId got = run_ik_id(model, conv_trc, conv_loads, tasks);

  WalkDiff d;
  EXPECT_EQ(got.ik.rows(), ref.ik.rows());
  EXPECT_EQ(got.ik.labels, ref.ik.labels);
  EXPECT_EQ(got.id.rows(), ref.id.rows());
  if (got.ik.rows() != ref.ik.rows() || got.id.rows() != ref.id.rows()) return {1e9, 1e9, "rows"};
  for (Eigen::Index c = 0; c < ref.ik.cols(); ++c)
    d.ik = std::max(d.ik, (got.ik.data.col(c) - ref.ik.data.col(c)).cwiseAbs().maxCoeff());
  // the comparison means something: without the loads the root residuals change by far more
  IdStageInput none;
  none.model = &model;
  none.coordinates = &ref.ik;
  none.lowpass_cutoff_hz = 6;
  none.time_range = std::make_pair(0.5, 1.5);
  const Table unloaded = run_id_stage(none, [](const std::string&) {}).generalized_forces;
  double loads_matter = 0;
  for (Eigen::Index c = 0; c < ref.id.cols(); ++c) {
    const double range = std::max(ref.id.data.col(c).maxCoeff() - ref.id.data.col(c).minCoeff(), 1.0);
    const double diff = (got.id.data.col(c) - ref.id.data.col(c)).cwiseAbs().maxCoeff() / range;
    loads_matter = std::max(loads_matter, (unloaded.data.col(c) - ref.id.data.col(c)).cwiseAbs().maxCoeff() / range);
    if (diff > d.id) {
      d.id = diff;
      d.id_label = ref.id.labels[static_cast<std::size_t>(c)];
    }
  }
  EXPECT_GT(loads_matter, 0.5);
  std::cout << "[c3d walk " << (float_data ? "float" : "integer") << "] IK worst " << d.ik << " (deg or m), ID worst "
            << d.id << " of range (" << d.id_label << ")\n";
  return d;
}

TEST(C3dWalk, Subject01ThroughAFloatC3dGivesTheSameIkAndId) {
  REQUIRE_REFERENCE();
  const WalkDiff d = walk_through_c3d(true);
  // float32 numbers: markers to 1e-4 mm (1e-7 relative), so IK moves by no more than its own
  // convergence (accuracy 1e-5): within 1e-4 deg (m for the pelvis translations)
  EXPECT_LT(d.ik, 1e-4);
  // the same wrench per sample (COP and free moment re-split on the plate), float32 channels:
  // within 1e-5 of each column's range
  EXPECT_LT(d.id, 1e-5) << d.id_label;
}

TEST(C3dWalk, Subject01ThroughAnIntegerC3dGivesTheSameIkAndIdToItsResolution) {
  REQUIRE_REFERENCE();
  const WalkDiff d = walk_through_c3d(false);
  // integer data: markers rounded to 0.1 mm (±0.05 mm); over marker clusters ~50 mm apart that
  // turns a segment by up to ~0.05/50 rad = 0.06 deg: within 0.06 deg
  EXPECT_LT(d.ik, 0.06);
  // forces to 0.05 N, moments to 10 N·mm, and the kinematics above differentiated twice after
  // the 6 Hz filter (the larger share; 0.8% measured, on lumbar_extension_moment): within 1.5%
  // of each column's range
  EXPECT_LT(d.id, 0.015) << d.id_label;
}

TEST(C3dWalk, AManifestTakesTheC3dForMarkersAndExternalLoads) {
  // `cohort run` with the walk as one .c3d (a Y-up lab: the batch's default, no rotation) in
  // place of the .trc and the ExternalLoads: the same trial files as from those (re-timed)
  REQUIRE_REFERENCE();
  const fs::path dir = test::reference_dir() / "gait2354_walk";
  const auto tmp = test::temp_dir("c3d_batch");
  MarkerTable trc = read_trc((dir / "subject01_walk1.trc").string());
  for (Eigen::Index f = 0; f < trc.num_frames(); ++f) trc.time(f) = static_cast<double>(f) / 60;
  Table grf = read_sto((dir / "subject01_walk1_grf.mot").string());
  for (Eigen::Index r = 0; r < grf.rows(); ++r) grf.time(r) = static_cast<double>(r) / 600;
  write_trc(trc, (tmp / "walk.trc").string());
  // the batch reads the C3D with the default 20 N threshold: the reference zeroes the same
  // samples (vertical force below 20 N: force, point and torque 0)
  Table grf_ref = grf;
  for (const std::string pre : {"", "1_"}) {
    const int vy = grf.require_column(pre + "ground_force_vy");
    for (Eigen::Index r = 0; r < grf.rows(); ++r)
      if (std::abs(grf.data(r, vy)) < 20)
        for (const char* q : {"ground_force_vx", "ground_force_vy", "ground_force_vz", "ground_force_px", "ground_force_py",
                              "ground_force_pz", "ground_torque_x", "ground_torque_y", "ground_torque_z"})
          grf_ref.data(r, grf.require_column(pre + q)) = 0;
  }
  write_sto(grf_ref, (tmp / "walk_grf.mot").string());
  ExternalLoads el = read_external_loads((dir / "subject01_walk1_grf.xml").string());
  el.datafile = "walk_grf.mot";
  table_io::write_file((tmp / "walk_grf.xml").string(), format_external_loads(el));
  auto spec = walk_as_c3d(trc, grf, true, Eigen::Matrix3d::Identity());
  // two right foot strikes: the trial's time range when the manifest says time = "event:..."
  spec.events = {{"Foot Strike", "Right", 0.5}, {"Foot Off", "Left", 0.7}, {"Foot Strike", "Right", 1.5}};
  test::write_c3d(spec, (tmp / "walk.c3d").string());
  auto manifest = [&](const std::string& name, const std::string& markers, const std::string& loads,
                      const std::string& time = "[0.5, 1.5]") {
    std::ostringstream m;
    m << "[experiment]\nname = \"" << name << "\"\nmodel = \"" << (dir / "OutputReference/subject01_simbody.osim").string()
      << "\"\noutput = \"" << name << "\"\nstages = [\"ik\", \"id\"]\n\n"
      // OpenSim's fixed 6 Hz cutoff: the residual-analysis choice would differ with 1e-4 mm
      << "[parameters.filter]\ncutoff = \"fixed\"\n[parameters.ik]\ntask_set = \""
      << (dir / "subject01_Setup_IK.xml").string() << "\"\n\n[[subject]]\nid = \"S01\"\nmass_kg = 72.6\n\n"
      << "[[trial]]\nsubject = \"S01\"\nid = \"walk\"\nmarkers = \"" << markers << "\"\nexternal_loads = \"" << loads
      << "\"\ntime = " << time << "\n";
    const fs::path p = tmp / (name + ".toml");
    table_io::write_file(p.string(), m.str());
    BatchOptions o;
    o.workers = 1;
    const BatchSummary sum = run_experiment(load_manifest(p.string()), o);
    EXPECT_EQ(sum.done, 1) << name << ": " << (sum.failures.empty() ? "" : sum.failures[0]);
    return tmp / name / "S01/walk";
  };
  const fs::path ref = manifest("files", "walk.trc", "walk_grf.xml");
  const fs::path got = manifest("c3d", "walk.c3d", "walk.c3d");
  ASSERT_TRUE(fs::exists(got / "c3d_grf.mot"));
  // the time range from the C3D's events gives the same files
  const fs::path by_events = manifest("events", "walk.c3d", "walk.c3d", "\"event:Foot Strike:Right\"");
  for (const char* file : {"ik.mot", "id.sto"})
    EXPECT_EQ(test::slurp(got / file), test::slurp(by_events / file)) << file;
  for (const char* file : {"ik.mot", "id.sto"}) {
    const Table a = read_sto((ref / file).string()), b = read_sto((got / file).string());
    ASSERT_EQ(a.rows(), b.rows()) << file;
    ASSERT_EQ(a.labels, b.labels) << file;
    for (Eigen::Index c = 0; c < a.cols(); ++c) {
      const double range = std::max(a.data.col(c).maxCoeff() - a.data.col(c).minCoeff(), 1.0);
      // the batch's IK stops at ik.accuracy (1e-5, and a tenth of it in the warm-started
      // coordinates), so the float32 inputs (1e-4 mm) move the weakly observed lumbar joint by
      // up to 0.016 deg (measured) and ID follows (0.14% of a range measured): within 0.05 deg
      // and 0.5% of each range; the C3D reading itself is held to 1e-4 deg above
      EXPECT_LT((a.data.col(c) - b.data.col(c)).cwiseAbs().maxCoeff() / (file[1] == 'k' ? 1.0 : range),
                file[1] == 'k' ? 0.05 : 0.005)
          << file << " " << a.labels[static_cast<std::size_t>(c)];
    }
  }
}

// ---- bad files -----------------------------------------------------------------------------

void expect_input_error(const std::string& bytes, const std::string& needle, const char* what) {
  try {
    parse_c3d(bytes, "bad.c3d");
    ADD_FAILURE() << what << ": accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << what << ": " << e.what();
    EXPECT_NE(std::string(e.what()).find("bad.c3d"), std::string::npos) << e.what();
  }
}

// the file with one scalar float parameter set to `v` (header and parameter, for POINT:SCALE)
std::string patch_float(std::string raw, const std::string& key, float v) {
  const C3dFile f = parse_c3d(raw, "x.c3d");
  const C3dParameter* p = f.parameter(key);
  EXPECT_NE(p, nullptr) << key;
  // name length, group id, the name, the offset to the next record, type, no dimensions
  const std::size_t at = static_cast<std::size_t>(p->offset) + 2 + p->name.size() + 2 + 2;
  std::memcpy(raw.data() + at, &v, 4);  // Intel
  if (key == "POINT:SCALE") std::memcpy(raw.data() + 12, &v, 4);
  return raw;
}

TEST(C3dRead, BadFilesAreInputErrorsNamingTheOffsetOrParameter) {
  const C3dWriteSpec good = sample_spec(Proc::Intel, false);
  const std::string bytes = test::c3d_bytes(good);
  ASSERT_NO_THROW(parse_c3d(bytes, "good.c3d"));
  expect_input_error(bytes.substr(0, 300), "512-byte", "shorter than a header");
  expect_input_error(bytes.substr(0, bytes.size() - 7), "truncated", "data cut short");
  expect_input_error(bytes.substr(0, 600), "past the end", "parameter section cut short");
  std::string b = bytes;
  b[512 + 2] = 60;  // the parameter section claims 60 blocks
  expect_input_error(b, "byte offset 514", "parameter blocks past the end");
  b = bytes;
  b[512 + 3] = 90;
  expect_input_error(b, "processor type 90", "unknown processor");
  b = bytes;
  b[1] = 0x22;
  expect_input_error(b, "not a C3D file", "wrong key");
  expect_input_error(patch_float(bytes, "POINT:SCALE", 0), "POINT:SCALE", "zero scale");
  expect_input_error(patch_float(bytes, "ANALOG:GEN_SCALE", 0), "ANALOG:GEN_SCALE", "zero GEN_SCALE");
  C3dWriteSpec s = good;
  s.point_rate = 0;
  expect_input_error(test::c3d_bytes(s), "POINT:RATE", "zero rate");
  s = good;
  s.point_rate = -100;
  expect_input_error(test::c3d_bytes(s), "POINT:RATE", "negative rate");
  s = good;
  s.analog_rate = -400;
  expect_input_error(test::c3d_bytes(s), "ANALOG:RATE", "negative analog rate");
  s = good;
  s.omit = {"POINT:LABELS"};
  expect_input_error(test::c3d_bytes(s), "POINT:LABELS", "no point labels");
  s = good;
  s.omit = {"ANALOG:LABELS"};
  expect_input_error(test::c3d_bytes(s), "ANALOG:LABELS", "no analog labels");
  s = good;
  s.analog_scale = {1, 1, 1, 1};
  s.omit = {"ANALOG:SCALE"};
  EXPECT_NO_THROW(parse_c3d(test::c3d_bytes(s), "noscale.c3d"));  // absent: 1, with a warning
  // a record's offset pointing backwards
  b = bytes;
  const std::size_t first = 512 + 4;
  const std::size_t off = first + 2 + static_cast<std::size_t>(static_cast<unsigned char>(b[first]));
  b[off] = static_cast<char>(0xf0);
  b[off + 1] = static_cast<char>(0xff);
  expect_input_error(b, "points backwards", "backward record offset");
  // plates naming a channel the file lacks
  s = good;
  s.plates = {plate_at(2, {0, 0, 0}, 200, 300, {0, 1, 2, 3, 4, 9})};
  expect_input_error(test::c3d_bytes(s), "FORCE_PLATFORM:CHANNEL", "plate channel out of range");
}

TEST(C3dRead, MutatedFilesReadOrThrowInputError) {
  // random byte flips and truncations from a fixed seed, ~2 s: never a crash, never another error
  std::vector<std::string> seeds;
  for (Proc proc : {Proc::Intel, Proc::Dec, Proc::Sgi})
    for (bool fl : {false, true}) {
      C3dWriteSpec s = sample_spec(proc, fl, 3);
      s.points.conservativeResize(6, Eigen::NoChange);
      s.residuals.conservativeResize(6, Eigen::NoChange);
      s.analog.conservativeResize(24, Eigen::NoChange);
      s.plates = {plate_at(2, {300, 200, 0}, 200, 300, {0, 1, 2, 3, 0, 1}),
                  plate_at(3, {800, 200, 0}, 200, 300, {0, 1, 2, 3, 0, 1, 2, 3})};
      s.plates[0].origin << 0, 0, -40;
      seeds.push_back(test::c3d_bytes(s));
    }
  // COHORT_C3D_FUZZ_SECONDS / _SEED run it longer or from another seed (sanitizer builds)
  const char* env_s = std::getenv("COHORT_C3D_FUZZ_SECONDS");
  const char* env_seed = std::getenv("COHORT_C3D_FUZZ_SEED");
  const double seconds = env_s ? std::atof(env_s) : 2.0;
  std::mt19937 rng(env_seed ? static_cast<unsigned>(std::atol(env_seed)) : 20261212u);
  const auto t0 = std::chrono::steady_clock::now();
  long runs = 0, accepted = 0;
  while (std::chrono::steady_clock::now() - t0 < std::chrono::duration<double>(seconds)) {
    std::string b = seeds[rng() % seeds.size()];
    const int kind = static_cast<int>(rng() % 4);
    if (kind == 0) {
      b.resize(rng() % b.size());
    } else {
      const int flips = 1 + static_cast<int>(rng() % 8);
      // mostly in the header and parameters, where the structure is
      const std::size_t span = kind == 3 ? b.size() : std::min<std::size_t>(b.size(), 1536);
      for (int k = 0; k < flips; ++k) b[rng() % span] = static_cast<char>(rng() & 0xff);
    }
    ++runs;
    try {
      const C3dFile f = parse_c3d(b, "fuzz.c3d");
      C3dImportOptions o;
      const auto loads = plate_loads(f, o);
      const MarkerTable m = c3d_markers(f, o);
      (void)grf_table(f, loads);
      (void)analog_table(f);
      ++accepted;
    } catch (const InputError&) {
    } catch (const std::exception& e) {
      ADD_FAILURE() << "run " << runs << ": not an InputError: " << e.what();
      break;
    }
  }
  std::cout << "[c3d fuzz] " << runs << " mutated files, " << accepted << " read, the rest InputError\n";
  EXPECT_GT(runs, 500);
}

}  // namespace
}  // namespace cohort
