#pragma once
// The bundled example experiment (DESIGN.md §7): synthetic mid-air pointing made by forward
// simulation from known muscle excitations, written as the files a lab would have (markers,
// optional forces, raw EMG, a manifest) plus the truth the tests compare with.
//
// Per subject: a height and mass drawn around de Leva's reference subject; the generic model
// scaled uniformly by height/1.741 m with its mass scaled to the subject's (its share of body
// mass kept); a static trial at a neutral pose. Per trial (target × device): a minimum-jerk
// reach (Flash & Hogan 1985) from rest to the target posture, then a hold. The "nervous
// system" is a feedback controller: every control step it asks static optimization (Σa²) for
// the activations that give the PD-corrected reference accelerations and turns them into
// excitations by inverting the activation dynamics over the step; the excitations are then
// held over the step and the muscle-driven model is integrated with CVODE
// (solvers/forward_dynamics). The excitations actually applied are "the known excitations";
// the simulated states are the truth.
//
// Data written: markers at 100 Hz with Gaussian noise, an occasional gap and, in each
// subject's first trial, two hand labels swapped for 0.2 s (.trc, mm); for
// the handheld condition, the device's weight as an external force on the hand (ExternalLoads
// .xml + .mot, as a force plate would be given); raw EMG at 1 kHz per channel
// (excitation of the channel's muscles, shifted by an electromechanical delay, modulating band-limited noise, plus
// baseline noise; one channel made noisy on purpose). Truth: coordinates, activations and
// excitations per trial (truth/<subject>/), the subject's true model, and truth.toml with
// the generator's settings.
#include <iosfwd>
#include <string>
#include <vector>

namespace cohort {

struct SynthOptions {
  std::string model;   ///< the generic model (.osim)
  std::string folder;  ///< where the experiment is written (created)
  unsigned seed = 1;
  int subjects = 4;
  int targets = 4;           ///< how many of the built-in target postures (1..4)
  int repetitions = 1;       ///< trials per target and device; > 1 adds condition `session` (no difference built in)
  double duration_s = 1.6;   ///< per trial
  double marker_rate_hz = 100;
  double emg_rate_hz = 1000;
  double marker_noise_m = 0.001;  ///< SD of the Gaussian noise on each marker coordinate
  double emg_delay_s = 0.03;      ///< EMG leads the excitation by this much (electromechanical delay)
  double emg_baseline_noise = 0.02;  ///< SD of additive noise, relative to full excitation
  std::string noisy_channel = "infraspinatus";  ///< this channel gets emg_noisy_level instead ("" none)
  double emg_noisy_level = 0.6;
  double device_mass_kg = 0.3;    ///< the handheld condition's device
  bool inject_swap = true;        ///< swap two hand markers (R_MCP2, R_FT) for 0.2 s in each subject's first trial
  /// Empty when valid, else why not.
  std::string validate() const;
};

struct SynthSummary {
  int subjects = 0, trials = 0;
  int infeasible_steps = 0;          ///< control steps where SO could not meet the accelerations
  double max_tracking_error_deg = 0; ///< worst |q − q_ref| of the forward simulations
  std::string manifest;              ///< the manifest written
};

/// Writes the experiment. Throws InputError on bad options or an unusable model.
SynthSummary synthesize_example(const SynthOptions& options, std::ostream* progress = nullptr);

/// The EMG channels of the example and the muscles each one records (the manifest's
/// [parameters.emg] mapping is written from this).
struct SynthChannel {
  std::string name;
  std::vector<std::string> muscles;
};
const std::vector<SynthChannel>& synth_channels();

}  // namespace cohort
