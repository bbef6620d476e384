// The bundled example experiment generator. See synth.hpp.
#include "pipeline/synth.hpp"

#include <fmt/format.h>

#include <cmath>
#include <filesystem>
#include <numbers>
#include <ostream>
#include <random>

#include "model/dynamics.hpp"
#include "model/error.hpp"
#include "model/osim_reader.hpp"
#include "model/osim_writer.hpp"
#include "model/scaling.hpp"
#include "pipeline/sto.hpp"
#include "pipeline/table.hpp"
#include "pipeline/trc.hpp"
#include "solvers/forward_dynamics.hpp"
#include "solvers/static_optimization.hpp"

namespace cohort {

namespace fs = std::filesystem;

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;
// de Leva (1996) reference male: the generic model's subject
constexpr double kReferenceHeight = 1.741, kReferenceMass = 73.0;

struct Target {
  const char* name;
  double q[4];  // shoulder_flexion, shoulder_abduction, shoulder_rotation, elbow_flexion (deg)
};
// reach postures of the right arm in front of the body (pointing at targets in the air)
constexpr Target kTargets[] = {
    {"T1", {60, 10, 0, 40}},    // ahead, chest height
    {"T2", {100, 15, -10, 20}}, // ahead, above the head
    {"T3", {70, -5, 25, 55}},   // to the left, across the body
    {"T4", {55, 45, -20, 30}},  // to the right
};
constexpr double kRest[4] = {5, 10, 0, 25};
constexpr double kStatic[4] = {0, 15, 0, 20};
constexpr double kReachOnset = 0.3;
constexpr double kControlStep = 0.005;
constexpr double kKp = 400, kKv = 40;  // ω_n = 20 rad/s, critically damped
const char* const kCoordinates[4] = {"shoulder_flexion", "shoulder_abduction", "shoulder_rotation", "elbow_flexion"};

// minimum-jerk position, velocity and acceleration of a unit step over duration T
void min_jerk(double t, double T, double& s, double& sd, double& sdd) {
  if (t <= 0) {
    s = sd = sdd = 0;
    return;
  }
  if (t >= T) {
    s = 1;
    sd = sdd = 0;
    return;
  }
  const double x = t / T;
  s = x * x * x * (10 - 15 * x + 6 * x * x);
  sd = 30 * x * x * (1 - x) * (1 - x) / T;
  sdd = 60 * x * (1 - x) * (1 - 2 * x) / (T * T);
}

struct Subject {
  std::string id;
  double height = 0, mass = 0, scale = 1;
  Model model;
};

struct TrialTruth {
  Eigen::VectorXd time;        // marker frames
  Eigen::MatrixXd q;           // frames x nq (rad)
  Eigen::MatrixXd activation;  // frames x muscles
  Eigen::VectorXd control_time;
  Eigen::MatrixXd excitation;  // control steps x muscles (held from control_time[k])
  Eigen::MatrixXd hand_point;  // frames x 3: where the device acts, in ground
  int infeasible = 0;
  double max_error = 0;        // rad
};

// The controlled forward simulation of one reach.
TrialTruth simulate_reach(const Model& model, const Eigen::VectorXd& q0, const Eigen::VectorXd& q1, double onset,
                          double movement_time, double duration, double frame_dt, double device_mass) {
  const int nq = model.nq();
  const ForwardDynamicsModel fd = make_forward_dynamics_model(model);
  const StaticOptimizationModel so = make_static_optimization_model(model, true);
  const int nm = fd.muscle_count();
  const int hand = model.body_index("hand");
  const Vec3 grip(0, -0.06, 0);
  Workspace ws(model);
  StaticOptimizationOptions so_options;
  StaticOptimizationSolver solver(so_options);
  IntegratorOptions io;
  io.relative_tolerance = 1e-7;
  io.absolute_tolerance = 1e-9;
  io.max_step = kControlStep;
  ForwardIntegrator integrator(fd, io);

  auto reference = [&](double t, Eigen::VectorXd& q, Eigen::VectorXd& qd, Eigen::VectorXd& qdd) {
    double s, sd, sdd;
    min_jerk(t - onset, movement_time, s, sd, sdd);
    q = q0 + s * (q1 - q0);
    qd = sd * (q1 - q0);
    qdd = sdd * (q1 - q0);
  };
  auto device_load = [&](const Workspace& w, std::vector<Vec6>& fext) {
    if (device_mass <= 0 || hand < 0) return;
    const Vec3 p = w.X_GB[hand].apply(grip);
    fext[hand] += spatial_force_on_body(w, hand, device_mass * model.gravity, p);
  };
  const LoadFunction loads = [&](double, const Workspace& w, std::vector<Vec6>& fext) { device_load(w, fext); };

  // start at rest in the reference's first pose with the activations that hold it
  Eigen::VectorXd q, qd, qdd;
  reference(0, q, qd, qdd);
  const int frames = static_cast<int>(std::lround(duration / frame_dt)) + 1;
  const int steps = static_cast<int>(std::lround(duration / kControlStep));
  TrialTruth out;
  out.time.resize(frames);
  out.q.resize(frames, nq);
  out.activation.resize(frames, nm);
  out.hand_point.resize(frames, 3);
  out.control_time.resize(steps);
  out.excitation.resize(steps, nm);

  StaticOptimizationFrame frame;
  std::vector<Vec6> fext;
  auto solve_activations = [&](const Eigen::VectorXd& qq, const Eigen::VectorXd& qqd, const Eigen::VectorXd& acc,
                               Eigen::VectorXd& a_star) {
    forward_kinematics(model, ws, qq);
    fext.assign(model.bodies.size(), Vec6::Zero());
    device_load(ws, fext);
    build_static_optimization_frame(so, ws, qq, qqd, acc, &fext, frame);
    const StaticOptimizationFrameResult r = solver.solve(frame.problem, a_star);
    if (!r.ok()) ++out.infeasible;
    a_star = r.x;
  };
  Eigen::VectorXd a_star = Eigen::VectorXd::Constant(nm, 0.05);
  solve_activations(q, qd, Eigen::VectorXd::Zero(nq), a_star);
  Eigen::VectorXd y = forward_dynamics_state(fd, q, qd, 0.0);
  for (int m = 0; m < nm; ++m) y[2 * nq + m] = std::clamp(a_star[m], fd.muscle_models[m].minimum_activation, 1.0);
  integrator.reset(0, y);

  Eigen::VectorXd u(fd.control_size());
  const ControlFunction hold = [&](double, Eigen::VectorXd& uu) { uu = u; };
  int next_frame = 0;
  auto record = [&](double t, const Eigen::VectorXd& state) {
    while (next_frame < frames && next_frame * frame_dt <= t + 1e-9) {
      out.time[next_frame] = next_frame * frame_dt;
      out.q.row(next_frame) = state.head(nq).transpose();
      for (int m = 0; m < nm; ++m)
        out.activation(next_frame, m) = std::clamp(state[2 * nq + m], fd.muscle_models[m].minimum_activation, 1.0);
      forward_kinematics(model, ws, state.head(nq));
      out.hand_point.row(next_frame) = ws.X_GB[hand].apply(grip).transpose();
      Eigen::VectorXd qr, qdr, qddr;
      reference(next_frame * frame_dt, qr, qdr, qddr);
      out.max_error = std::max(out.max_error, (state.head(nq) - qr).cwiseAbs().maxCoeff());
      ++next_frame;
    }
  };
  record(0, y);
  for (int k = 0; k < steps; ++k) {
    const double t = k * kControlStep;
    y = integrator.state();
    const Eigen::VectorXd qs = y.head(nq), qds = y.segment(nq, nq);
    Eigen::VectorXd qr, qdr, qddr;
    reference(t + kControlStep, qr, qdr, qddr);
    const Eigen::VectorXd acc = qddr + kKv * (qdr - qds) + kKp * (qr - qs);
    solve_activations(qs, qds, acc, a_star);
    for (int m = 0; m < nm; ++m) {
      const MuscleModel& mm = fd.muscle_models[m];
      const double a = std::clamp(y[2 * nq + m], mm.minimum_activation, 1.0);
      const double target = std::clamp(a_star[m], mm.minimum_activation, 1.0);
      const double tau = target > a ? mm.activation_time_constant * (0.5 + 1.5 * a)
                                    : mm.deactivation_time_constant / (0.5 + 1.5 * a);
      u[m] = std::clamp(a + (target - a) * tau / kControlStep, 0.0, 1.0);
    }
    out.control_time[k] = t;
    out.excitation.row(k) = u.head(nm).transpose();
    const ForwardIntegrator::Result r = integrator.advance(t + kControlStep, hold, &loads);
    if (!r.ok) throw InputError(model.file, 0, "forward simulation of the example failed: " + r.message);
    record(t + kControlStep, integrator.state());
  }
  return out;
}

Table coordinates_table(const Model& model, const TrialTruth& tr) {
  Table t;
  t.name = "Coordinates";
  t.in_degrees = t.in_degrees_stated = true;
  for (const auto& c : model.coordinates) t.labels.push_back(c.name);
  t.time = tr.time;
  t.data = tr.q / kDeg;
  return t;
}

Table muscle_table(const char* name, const std::vector<std::string>& labels, const Eigen::VectorXd& time,
                   const Eigen::MatrixXd& data) {
  Table t;
  t.name = name;
  t.labels = labels;
  t.time = time;
  t.data = data;
  return t;
}

void write_text(const fs::path& p, const std::string& text) { table_io::write_file(p.string(), text); }

std::string external_loads_xml(const std::string& datafile) {
  return fmt::format(
      "<?xml version=\"1.0\" encoding=\"UTF-8\" ?>\n<OpenSimDocument Version=\"40000\">\n"
      "\t<ExternalLoads name=\"device\">\n\t\t<objects>\n\t\t\t<ExternalForce name=\"device\">\n"
      "\t\t\t\t<appliesForce>true</appliesForce>\n\t\t\t\t<applied_to_body>hand</applied_to_body>\n"
      "\t\t\t\t<force_expressed_in_body>ground</force_expressed_in_body>\n"
      "\t\t\t\t<point_expressed_in_body>ground</point_expressed_in_body>\n"
      "\t\t\t\t<force_identifier>device_force_v</force_identifier>\n"
      "\t\t\t\t<point_identifier>device_force_p</point_identifier>\n"
      "\t\t\t\t<torque_identifier>device_torque_</torque_identifier>\n"
      "\t\t\t</ExternalForce>\n\t\t</objects>\n\t\t<groups />\n\t\t<datafile>{}</datafile>\n"
      "\t</ExternalLoads>\n</OpenSimDocument>\n",
      datafile);
}

MarkerTable marker_table(const Model& model, const Eigen::VectorXd& time, const Eigen::MatrixXd& q, double noise,
                         std::mt19937_64& rng, bool with_gap) {
  Workspace ws(model);
  MarkerTable t;
  t.units = "mm";
  t.data_rate = t.camera_rate = t.orig_data_rate = 1.0 / (time[1] - time[0]);
  for (const Marker& m : model.markers) t.names.push_back(m.name);
  t.time = time;
  t.xyz.resize(time.size(), 3 * static_cast<Eigen::Index>(model.markers.size()));
  std::normal_distribution<double> n(0, noise);
  for (Eigen::Index f = 0; f < time.size(); ++f) {
    t.frames.push_back(static_cast<long>(f + 1));
    forward_kinematics(model, ws, q.row(f).transpose());
    compute_markers(model, ws);
    for (std::size_t k = 0; k < model.markers.size(); ++k)
      for (int c = 0; c < 3; ++c) t.xyz(f, static_cast<Eigen::Index>(3 * k + c)) = ws.p_G_markers[k][c] + n(rng);
  }
  if (with_gap) {
    // a marker hidden for 60-120 ms somewhere in the middle of the trial
    std::uniform_int_distribution<int> which(0, static_cast<int>(model.markers.size()) - 1);
    const int k = which(rng);
    const Eigen::Index len = std::uniform_int_distribution<int>(6, 12)(rng);
    const Eigen::Index start = std::uniform_int_distribution<int>(20, static_cast<int>(time.size()) - 20 - len)(rng);
    t.xyz.block(start, 3 * k, len, 3).setConstant(std::numeric_limits<double>::quiet_NaN());
  }
  return t;
}

// Raw EMG: the excitation, `delay` ahead (the electromechanical delay the muscle model lacks),
// modulating zero-mean band-limited noise, plus baseline noise.
Table emg_table(const TrialTruth& tr, const ForwardDynamicsModel& fd, const Model& model, double rate, double delay,
                double baseline, const std::string& noisy, double noisy_level, std::mt19937_64& rng) {
  const double duration = tr.time[tr.time.size() - 1];
  const Eigen::Index n = static_cast<Eigen::Index>(std::lround(duration * rate)) + 1;
  Table t;
  t.name = "EMG";
  t.time = Eigen::VectorXd::LinSpaced(n, 0, (n - 1) / rate);
  const auto& channels = synth_channels();
  t.data.resize(n, static_cast<Eigen::Index>(channels.size()));
  std::normal_distribution<double> g(0, 1);
  // first-order high-pass at 20 Hz of white noise sampled at `rate` (content up to Nyquist)
  const double alpha = 1.0 / (1.0 + 2 * std::numbers::pi * 20.0 / rate);
  for (std::size_t c = 0; c < channels.size(); ++c) {
    t.labels.push_back(channels[c].name);
    std::vector<int> cols;
    for (const auto& m : channels[c].muscles) {
      const int fi = model.force_index(m);
      for (int k = 0; k < fd.muscle_count(); ++k)
        if (fd.muscles[k] == fi) cols.push_back(k);
    }
    const double gain = 0.5 + std::uniform_real_distribution<double>(0, 1)(rng);  // electrode/skin gain
    const double level = channels[c].name == noisy ? noisy_level : baseline;
    double prev_x = 0, prev_y = 0, prev_b = 0, prev_by = 0;
    for (Eigen::Index i = 0; i < n; ++i) {
      const double te = t.time[i] + delay;  // the EMG leads
      double u = 0;
      if (te >= 0) {
        Eigen::Index k = static_cast<Eigen::Index>(te / kControlStep);
        k = std::min<Eigen::Index>(k, tr.control_time.size() - 1);
        for (int col : cols) u += tr.excitation(k, col);
        u /= static_cast<double>(cols.size());
      } else {
        for (int col : cols) u += tr.excitation(0, col);
        u /= static_cast<double>(cols.size());
      }
      const double x = g(rng), b = g(rng);
      const double y = alpha * (prev_y + x - prev_x);  // high-passed carrier
      const double by = alpha * (prev_by + b - prev_b);
      prev_x = x;
      prev_y = y;
      prev_b = b;
      prev_by = by;
      t.data(i, static_cast<Eigen::Index>(c)) = 1e-3 * gain * (u * y + level * by);  // volts, mV range
    }
  }
  return t;
}

}  // namespace

const std::vector<SynthChannel>& synth_channels() {
  static const std::vector<SynthChannel> c = {
      {"delt_ant", {"DELT1"}},       {"delt_mid", {"DELT2"}},
      {"delt_post", {"DELT3"}},      {"pect_major", {"PECM1", "PECM2"}},
      {"biceps", {"BIClong", "BICshort"}}, {"triceps", {"TRIlong", "TRIlat"}},
      {"infraspinatus", {"INFSP"}},  {"lat", {"LAT"}},
  };
  return c;
}

std::string SynthOptions::validate() const {
  if (model.empty()) return "no generic model given";
  if (folder.empty()) return "no output folder given";
  if (subjects < 1 || subjects > 50) return fmt::format("subjects must be 1..50, not {}", subjects);
  if (targets < 1 || targets > 4) return fmt::format("targets must be 1..4, not {}", targets);
  if (repetitions < 1 || repetitions > 20) return fmt::format("repetitions must be 1..20, not {}", repetitions);
  if (!(duration_s >= 1.2 && duration_s <= 10)) return "duration must be 1.2..10 s";
  if (!(marker_rate_hz >= 30)) return "marker rate must be >= 30 Hz";
  if (!(emg_rate_hz >= 500)) return "EMG rate must be >= 500 Hz";
  if (!(marker_noise_m >= 0)) return "marker noise must be >= 0";
  if (!(emg_delay_s >= 0 && emg_delay_s <= 0.15)) return "EMG delay must be 0..0.15 s";
  if (!(device_mass_kg >= 0)) return "device mass must be >= 0";
  return {};
}

SynthSummary synthesize_example(const SynthOptions& o, std::ostream* progress) {
  if (const std::string e = o.validate(); !e.empty()) throw InputError("synth", 0, e);
  const Model generic = read_osim(o.model);
  for (const char* c : kCoordinates)
    if (generic.coordinate_index(c) < 0)
      throw InputError(o.model, 0, std::string("the example needs the upper-limb model's coordinate '") + c + "'");
  const fs::path root = fs::absolute(o.folder);
  std::error_code ec;
  fs::create_directories(root / "model", ec);
  if (ec) throw InputError(root.string(), 0, "cannot create the example folder: " + ec.message());
  fs::copy_file(o.model, root / "model" / fs::path(o.model).filename(), fs::copy_options::overwrite_existing, ec);
  if (ec) throw InputError(o.model, 0, "cannot copy the model into the example: " + ec.message());

  std::mt19937_64 rng(o.seed);
  std::normal_distribution<double> g(0, 1);
  const double model_mass_fraction = generic.total_mass() / kReferenceMass;
  SynthSummary summary;
  std::string manifest = fmt::format(
      "# The bundled example experiment: synthetic mid-air pointing, written by `cohort synth`\n"
      "# (seed {}). Every path is relative to this folder. The truth is in truth/.\n"
      "[experiment]\nname = \"midair-pointing-example\"\nmodel = \"model/{}\"\noutput = \"out\"\n"
      "stages = [\"scale\", \"ik\", \"id\", \"so\", \"cmc\", \"emg\"]\n\n"
      "# no setup files: each subject is scaled from its static trial, and reserves are sized per\n"
      "# trial (parameters.scale.automatic, parameters.so.automatic_reserves)\n"
      "[parameters.scale]\n"
      "# the model carries the upper trunk and the right arm: their share of body mass (de Leva 1996)\n"
      "model_mass_fraction = {:.6f}\n",
      o.seed, fs::path(o.model).filename().string(), model_mass_fraction);
  manifest += "\n[parameters.emg]\n# EMG channel = the muscles it records (their mean activation is compared)\n";
  for (const auto& c : synth_channels()) {
    manifest += "channels." + c.name + " = [";
    for (std::size_t k = 0; k < c.muscles.size(); ++k) manifest += (k ? ", \"" : "\"") + c.muscles[k] + "\"";
    manifest += "]\n";
  }
  std::string truth = fmt::format("# what the generator did (seed {})\nmarker_noise_m = {}\nemg_delay_s = {}\n"
                                  "noisy_channel = \"{}\"\ndevice_mass_kg = {}\n",
                                  o.seed, o.marker_noise_m, o.emg_delay_s, o.noisy_channel, o.device_mass_kg);
  std::string subjects_toml, trials_toml, swaps;
  const double frame_dt = 1.0 / o.marker_rate_hz;
  for (int si = 0; si < o.subjects; ++si) {
    Subject s;
    s.id = fmt::format("S{:02d}", si + 1);
    // heights spread over 1.60-1.90 m, BMI around 23
    const double spread = o.subjects > 1 ? static_cast<double>(si) / (o.subjects - 1) : 0.5;
    s.height = 1.60 + 0.30 * spread + 0.02 * g(rng);
    s.mass = (23.0 + 1.5 * g(rng)) * s.height * s.height;
    s.scale = s.height / kReferenceHeight;
    ScaleSet set = ScaleSet::unity(generic);
    // every body, not ground: the thorax is welded at the same place in the laboratory (as
    // the pipeline's ScaleTool keeps ground at 1)
    for (Scale& e : set.scales)
      if (e.segment != "ground") e.factors = Vec3::Constant(s.scale);
    ScalingOptions so;
    so.preserve_mass_distribution = true;
    so.final_mass = s.mass * model_mass_fraction;
    s.model = scale_model(generic, set, so);
    const fs::path data = root / "data" / s.id, tdir = root / "truth" / s.id;
    fs::create_directories(data, ec);
    fs::create_directories(tdir, ec);
    if (ec) throw InputError(data.string(), 0, "cannot create the example's data folder: " + ec.message());
    write_osim(s.model, (tdir / "model.osim").string());
    // static trial: 1 s at a neutral pose
    {
      const Eigen::Index frames = static_cast<Eigen::Index>(std::lround(1.0 / frame_dt)) + 1;
      Eigen::VectorXd time = Eigen::VectorXd::LinSpaced(frames, 0, (frames - 1) * frame_dt);
      Eigen::MatrixXd q(frames, s.model.nq());
      for (Eigen::Index f = 0; f < frames; ++f)
        for (int c = 0; c < 4; ++c) q(f, s.model.coordinate_index(kCoordinates[c])) = kStatic[c] * kDeg;
      write_trc(marker_table(s.model, time, q, o.marker_noise_m, rng, false), (data / "static.trc").string());
    }
    subjects_toml += fmt::format("\n[[subject]]\nid = \"{}\"\nmass_kg = {:.2f}\nheight_m = {:.3f}\nstatic = \"data/{}/static.trc\"\n",
                                 s.id, s.mass, s.height, s.id);
    truth += fmt::format("\n[subject.{}]\nheight_m = {:.6f}\nmass_kg = {:.6f}\nscale = {:.9f}\n", s.id, s.height, s.mass,
                         s.scale);
    const ForwardDynamicsModel fd = make_forward_dynamics_model(s.model);
    std::vector<std::string> muscle_names;
    for (int m : fd.muscles) muscle_names.push_back(s.model.forces[m].name);
    const double speed = 0.75 + 0.1 * std::uniform_real_distribution<double>(0, 1)(rng);
    // the trials of the subject in parallel; each has its own random stream (from the seed,
    // the subject and the trial), so the files do not depend on the number of threads
    struct Job {
      std::string name;
      int target = 0, device = 0, rep = 0;
      std::string toml, note, error;
      int infeasible = 0;
      double max_error = 0;
    };
    std::vector<Job> jobs;
    const char* const devices[2] = {"midair", "handheld"};
    for (int ti = 0; ti < o.targets; ++ti)
      for (int dv = 0; dv < 2; ++dv)
        for (int rep = 0; rep < o.repetitions; ++rep) {
          Job job;
          job.name = o.repetitions > 1 ? fmt::format("{}_{}_{}", kTargets[ti].name, devices[dv], rep + 1)
                                       : fmt::format("{}_{}", kTargets[ti].name, devices[dv]);
          job.target = ti;
          job.device = dv;
          job.rep = rep;
          jobs.push_back(std::move(job));
        }
#pragma omp parallel for schedule(dynamic, 1)
    for (int j = 0; j < static_cast<int>(jobs.size()); ++j) {
      Job& job = jobs[j];
      try {
        std::seed_seq seq{o.seed, static_cast<unsigned>(si), static_cast<unsigned>(job.target),
                          static_cast<unsigned>(job.device), static_cast<unsigned>(job.rep)};
        std::mt19937_64 trng(seq);
        std::normal_distribution<double> tg(0, 1);
        const std::string& trial = job.name;
        const char* device = devices[job.device];
        Eigen::VectorXd q0 = s.model.default_q(), q1 = q0;
        for (int c = 0; c < 4; ++c) {
          const int qi = s.model.coordinate_index(kCoordinates[c]);
          q0[qi] = kRest[c] * kDeg;
          q1[qi] = (kTargets[job.target].q[c] + 2.0 * tg(trng)) * kDeg;
        }
        const double mt = speed + 0.05 * tg(trng);
        const double device_mass = job.device == 1 ? o.device_mass_kg : 0.0;
        const TrialTruth tr = simulate_reach(s.model, q0, q1, kReachOnset, mt, o.duration_s, frame_dt, device_mass);
        job.infeasible = tr.infeasible;
        job.max_error = tr.max_error / kDeg;
        const bool gap = std::uniform_real_distribution<double>(0, 1)(trng) < 0.3;
        MarkerTable markers = marker_table(s.model, tr.time, tr.q, o.marker_noise_m, trng, gap);
        // a labelling error of the kind tracking software makes: two hand markers swapped
        // for 0.2 s, in the first trial of each subject
        if (o.inject_swap && j == 0) {
          const int a = markers.marker("R_MCP2"), b = markers.marker("R_FT");
          const Eigen::Index f0 = std::min<Eigen::Index>(60, markers.num_frames() / 2), n = std::min<Eigen::Index>(20, markers.num_frames() - f0);
          if (a >= 0 && b >= 0 && n > 0) {
            const Eigen::MatrixXd keep = markers.xyz.block(f0, 3 * a, n, 3);
            markers.xyz.block(f0, 3 * a, n, 3) = markers.xyz.block(f0, 3 * b, n, 3);
            markers.xyz.block(f0, 3 * b, n, 3) = keep;
            job.note = fmt::format("{}/{}: R_MCP2 and R_FT swapped over {:.2f}-{:.2f} s", s.id, trial, markers.time[f0],
                                   markers.time[f0 + n - 1]);
          }
        }
        write_trc(markers, (data / (trial + ".trc")).string());
        write_sto(emg_table(tr, fd, s.model, o.emg_rate_hz, o.emg_delay_s, o.emg_baseline_noise, o.noisy_channel,
                            o.emg_noisy_level, trng),
                  (data / (trial + "_emg.sto")).string());
        write_sto(coordinates_table(s.model, tr), (tdir / (trial + "_q.mot")).string());
        write_sto(muscle_table("activation", muscle_names, tr.time, tr.activation),
                  (tdir / (trial + "_activation.sto")).string());
        write_sto(muscle_table("excitation", muscle_names, tr.control_time, tr.excitation),
                  (tdir / (trial + "_excitation.sto")).string());
        std::string loads_line;
        if (device_mass > 0) {
          Table f;
          f.name = "device";
          f.labels = {"device_force_vx", "device_force_vy", "device_force_vz", "device_force_px",
                      "device_force_py", "device_force_pz", "device_torque_x", "device_torque_y",
                      "device_torque_z"};
          f.time = tr.time;
          f.data = Eigen::MatrixXd::Zero(tr.time.size(), 9);
          for (int c = 0; c < 3; ++c) {
            f.data.col(c).setConstant(device_mass * s.model.gravity[c]);
            f.data.col(3 + c) = tr.hand_point.col(c);
          }
          write_sto(f, (data / (trial + "_device.mot")).string());
          write_text(data / (trial + "_device.xml"), external_loads_xml(trial + "_device.mot"));
          loads_line = fmt::format("external_loads = \"data/{}/{}_device.xml\"\n", s.id, trial);
        }
        job.toml = fmt::format(
            "\n[[trial]]\nsubject = \"{}\"\nid = \"{}\"\nmarkers = \"data/{}/{}.trc\"\n{}emg = \"data/{}/{}_emg.sto\"\n"
            "condition = {{ device = \"{}\", target = \"{}\"{} }}\n",
            s.id, trial, s.id, trial, loads_line, s.id, trial, device, kTargets[job.target].name,
            // repetitions as sessions: a condition with no difference built in
            o.repetitions > 1 ? fmt::format(", session = \"{}\"", job.rep + 1) : std::string());
        if (progress) {
#pragma omp critical(synth_progress)
          *progress << fmt::format("synth: {}/{}: within {:.2f} deg of the reference, {} infeasible control steps\n",
                                   s.id, trial, job.max_error, job.infeasible)
                    << std::flush;
        }
      } catch (const std::exception& e) {
        job.error = e.what();
      }
    }
    for (const Job& job : jobs) {
      if (!job.error.empty()) throw InputError(o.model, 0, s.id + "/" + job.name + ": " + job.error);
      trials_toml += job.toml;
      if (!job.note.empty()) swaps += (swaps.empty() ? "\"" : ", \"") + job.note + "\"";
      summary.infeasible_steps += job.infeasible;
      summary.max_tracking_error_deg = std::max(summary.max_tracking_error_deg, job.max_error);
      ++summary.trials;
    }
    ++summary.subjects;
  }
  write_text(root / "manifest.toml", manifest + subjects_toml + trials_toml);
  write_text(root / "truth" / "truth.toml", truth + "\n# labelling errors injected in the markers\nswaps = [" + swaps + "]\n");
  summary.manifest = (root / "manifest.toml").string();
  return summary;
}

}  // namespace cohort
