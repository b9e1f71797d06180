#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "trocar/common/camera.hpp"
#include "trocar/common/dh_chain.hpp"
#include "trocar/common/segment.hpp"
#include "trocar/common/types.hpp"
#include "trocar/datasets/sequence.hpp"

/// trocar's built-in synthetic laparoscopic scene (docs/datasets.md): a procedural abdominal
/// cavity with organs, instruments pivoting about their trocars and a stereo endoscope, rendered
/// with Embree into stereo pairs with ground-truth depth, labels and instrument poses.
namespace trocar::datasets {

/// An ellipsoidal organ (the cavity wall is the inside of one). World frame W, metres.
struct OrganSpec {
  std::string name;
  Vec3 centre_W = Vec3::Zero();
  Vec3 radii_m = Vec3::Constant(0.02);   ///< Semi-axes along W's x, y, z.
  Vec3 albedo = Vec3(0.75, 0.35, 0.35);  ///< Linear RGB reflectance, 0–1.
  double bumps_m = 0.002;                ///< Amplitude of the procedural surface relief.
  double breathing_m = 0.002;            ///< Amplitude of the breathing motion (along W's z).
};

/// One scripted key of an instrument: at `t_s` the tip is at `tip_W` with the jaws open by
/// `jaw_opening_rad`; between keys the tip moves linearly.
struct InstrumentKey {
  double t_s = 0.0;
  Vec3 tip_W = Vec3::Zero();
  double jaw_opening_rad = 0.0;
};

/// A joint-space key of a PSM-held instrument: at `t_s` the chain's joints are `q` (in the
/// chain's order, rad and m) with the jaws open by `jaw_opening_rad`; linear in between.
struct JointKey {
  double t_s = 0.0;
  std::vector<double> q;
  double jaw_opening_rad = 0.0;
};

/// An instrument held by a dVRK PSM (datasets/dvrk_io.hpp: the arm and tool files of
/// ../shared/data/dvrk) whose remote centre of motion is the instrument's trocar: the arm's base
/// frame has its origin at the trocar and is turned (by the least rotation) so that with all
/// joints but the insertion at zero the shaft points at `aim_W`. The shaft ends at the wrist-pitch
/// axis (frame 4 of the PSM + tool chain), the wrist reaches the wrist-yaw axis (frame 6), and
/// the jaws, `jaw_length_m` long, leave it along the tool tip's z axis, opening about the
/// wrist-yaw axis.
struct PsmDrive {
  std::string arm_file, tool_file;  ///< where `chain` was read from (written back to scenarios)
  DhChain chain;                    ///< at least 6 joints: yaw, pitch, insertion, roll, wrist pitch, wrist yaw
  Vec3 aim_W = Vec3::Zero();
  std::vector<JointKey> keys;       ///< at least one
};

/// An instrument: a shaft from its trocar to the wrist, a wrist, and two jaws; it pivots about
/// the trocar (its RCM), so its pose is its tip — scripted (`keys`) or through the joints of a
/// PSM (`psm`).
struct InstrumentSpec {
  std::string name;
  Vec3 trocar_W = Vec3::Zero();
  double shaft_radius_m = 0.004;   ///< dVRK instruments: 8 mm.
  double wrist_length_m = 0.009;   ///< Wrist capsule (behind the jaws).
  double jaw_length_m = 0.010;
  double jaw_radius_m = 0.0018;
  std::vector<InstrumentKey> keys;  ///< Scripted motion; at least one key unless `psm` drives it.
  std::optional<PsmDrive> psm;      ///< Joint-space motion through the dVRK PSM (then `keys` is empty).
};

/// What a real endoscope's images suffer and an ideal render does not (scenario keys under
/// `endoscope.degradations`; docs/datasets.md). The defaults are none.
struct ImageDegradations {
  /// Multiplies the tissue's specular coefficient (0.22): 3–5 gives the saturated highlights of
  /// wet tissue under the endoscope's light.
  double specular_gain = 1.0;
  /// Fraction of the light lost at the image's corners, radial, quadratic in the distance from
  /// the centre (a natural-vignetting cos⁴ falls by about 0.4 at the 35° corner of a laparoscope).
  double vignetting = 0.0;
  /// σ of a Gaussian defocus, pixels at 640 px width (scaled with the width); applied to the
  /// finished 8-bit image, so it smooths the sensor noise too.
  double defocus_blur_px = 0.0;
  /// Gain of the right camera (R, G, B, linear light) against the left: an exposure and a
  /// white-balance difference between the two sensors.
  Vec3 right_gain_rgb = Vec3::Ones();
  /// Smoke: extinction over the round trip of the light, per metre of ray length, towards a grey
  /// airlight (`I = J·exp(−β·t) + A·(1 − exp(−β·t))`, linear light before the tone curve).
  double haze_per_m = 0.0;
  double haze_level = 0.6;
};

struct EndoscopeSpec {
  Vec3 position_W = Vec3(0, 0, 0.20);  ///< Left camera centre.
  Vec3 look_at_W = Vec3::Zero();
  Vec3 up_W = Vec3::UnitY();           ///< Image "up" direction (−y of C).
  int width = 640;
  int height = 512;
  double focal_px_at_1280 = 1035.0;    ///< SCARED-like: scaled with the width.
  double baseline_m = 0.0041;
  double light_power = 1.0;            ///< Light at the endoscope tip; 1: well exposed at 8 cm.
  double noise_levels = 1.5;           ///< σ of the sensor noise, 8-bit levels.
  ImageDegradations degradations;
};

/// The task of the commanded instrument (paper §IV-B): approach `goal_W` on the organ surface
/// along its normal, push `push_depth_m`, hold, release, depart to `safe_W`.
/// The commanded tool's task (a task file, or a scenario's `task:` block; docs/control.md).
struct TaskSpec {
  std::string commanded_instrument;
  std::string arm = "/PSM2";  ///< The commanded instrument's arm: its CRTK namespace (ROS)
  std::string target_organ;
  Vec3 goal_W = Vec3::Zero();
  Vec3 goal_normal_W = Vec3::UnitZ();  ///< Outward surface normal at the goal.
  double push_depth_m = 0.008;
  double hold_s = 2.0;
  Vec3 safe_W = Vec3::Zero();
  double appro_s = 6.0, push_s = 2.0, release_s = 2.0, depart_s = 6.0;
  /// Speed limits of the 200 Hz reference [m/s]: in free space (Appro, Depart), and in contact (Push,
  /// Hold, Release) and within 1 cm of the tissue (docs/control.md).
  double free_speed_mps = 0.25, contact_speed_mps = 0.02;
  /// Jerk-limited shaping of the 200 Hz reference (planning::JerkLimits, docs/control.md): both
  /// bounds or neither [m/s², m/s³]; unset: no shaping.
  std::optional<double> max_acceleration_mps2, max_jerk_mps3;
  /// The tool's roll about its shaft in every set-point [rad] (from the RCM frame's x axis);
  /// unset: the arm's measured roll is held.
  std::optional<double> roll_rad;
};

struct Scenario {
  std::string name;
  unsigned seed = 1;                 ///< Textures, relief and sensor noise.
  double fps = 20.0;                 ///< Frame rate of a rendered sequence.
  double breathing_period_s = 4.0;
  OrganSpec wall;                    ///< The cavity (seen from inside).
  std::vector<OrganSpec> organs;
  std::vector<InstrumentSpec> instruments;
  EndoscopeSpec endoscope;
  TaskSpec task;

  /// Throws trocar::ConfigError naming the field for an inconsistent scenario.
  void Validate() const;
};

/// The paper's case study (§IV-D): the bladder-pushing phase of a radical prostatectomy; the
/// assistant's (commanded) instrument approaches the bladder while the surgeon's instrument
/// crosses its path and then follows it. The same scenario is shipped as
/// datasets/scenarios/bladder_pushing.yaml.
[[nodiscard]] Scenario DefaultScenario();

/// T_W_C of the endoscope's left camera (looking from position_W at look_at_W, image up along
/// up_W). Throws trocar::ConfigError when up_W is parallel to the viewing direction.
[[nodiscard]] Pose3 EndoscopePose(const EndoscopeSpec& endoscope);

/// The pose of every instrument at time t from its scripted keys (frame W). A straight
/// instrument needs only its tip (the wrist and jaws lie on the line from the trocar); a
/// PSM-driven one also gives its wrist (the end of the shaft), the base of its jaws and the axis
/// the jaws open about, from the arm's kinematics.
struct InstrumentState {
  Vec3 tip_W = Vec3::Zero();
  double jaw_opening_rad = 0.0;
  struct Wrist {
    Vec3 wrist_W, jaw_base_W, jaw_axis_W;
  };
  std::optional<Wrist> wrist;
};

/// Renders a scenario. Construction builds meshes and textures once; each Render() deforms the
/// tissue (breathing), places the instruments, and ray-casts both views in parallel.
class SyntheticRenderer {
 public:
  explicit SyntheticRenderer(const Scenario& scenario);
  ~SyntheticRenderer();
  SyntheticRenderer(const SyntheticRenderer&) = delete;
  SyntheticRenderer& operator=(const SyntheticRenderer&) = delete;

  /// The stereo calibration of the rendered pair (ideal pinholes, no distortion, R = I).
  [[nodiscard]] const StereoCalibration& calibration() const;
  /// T_W_C: the left camera's pose in W.
  [[nodiscard]] const Pose3& T_W_C() const;
  [[nodiscard]] const Scenario& scenario() const;

  /// Scripted instrument states at `t_s`.
  [[nodiscard]] std::vector<InstrumentState> ScriptedStates(double t_s) const;
  /// Frame `index` at time `t_s` with the scripted instruments, or with `states` (one per
  /// instrument, e.g. the commanded tool moved by the arm) when given. Ground truth: depth (z in
  /// C), labels (instrument i: kLabelFirstInstrument + i; wall kLabelFirstOrgan, organ j
  /// kLabelFirstOrgan + 1 + j) and the instrument poses in C.
  [[nodiscard]] StereoFrame Render(long index, double t_s,
                                   const std::vector<InstrumentState>* states = nullptr);

  /// The geometry of the last Render(), in W, for independent checks: every tissue triangle with
  /// its label, and every instrument capsule (shaft, wrist, jaws) with its label.
  struct LabelledTriangle {
    Vec3 a, b, c;
    std::uint16_t label;
  };
  struct LabelledCapsule {
    Capsule capsule;
    std::uint16_t label;
  };
  [[nodiscard]] std::vector<LabelledTriangle> Triangles() const;
  [[nodiscard]] std::vector<LabelledCapsule> Capsules() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace trocar::datasets
