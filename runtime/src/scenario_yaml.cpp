#include "trocar/runtime/scenario_yaml.hpp"

#include <yaml-cpp/yaml.h>


#include "trocar/common/status.hpp"
#include "trocar/datasets/dvrk_io.hpp"
#include "trocar/datasets/key_reader.hpp"

namespace trocar::runtime {
namespace {

using Node = datasets::KeyNode;

datasets::OrganSpec ReadOrgan(const Node& n) {
  n.OnlyKeys({"name", "centre_m", "radii_m", "albedo", "bumps_m", "breathing_m"});
  datasets::OrganSpec o;
  if (!n.Has("name")) n.Child("name").Fail("missing");
  n.Get("name", &o.name);
  n.Get("centre_m", &o.centre_W);
  n.Get("radii_m", &o.radii_m);
  n.Get("albedo", &o.albedo);
  n.Get("bumps_m", &o.bumps_m);
  n.Get("breathing_m", &o.breathing_m);
  return o;
}

// The task schema, shared by task files and a scenario's `task:` block.
void ReadTask(const Node& t, datasets::TaskSpec* task) {
  t.OnlyKeys({"commanded_instrument", "arm", "target_organ", "goal_m", "goal_normal", "push_depth_m", "hold_s",
              "safe_m", "appro_s", "push_s", "release_s", "depart_s", "roll_rad", "free_speed_mps", "contact_speed_mps",
              "max_acceleration_mps2", "max_jerk_mps3"});
  t.Get("commanded_instrument", &task->commanded_instrument);
  t.Get("arm", &task->arm);
  t.Get("target_organ", &task->target_organ);
  t.Get("goal_m", &task->goal_W);
  t.Get("goal_normal", &task->goal_normal_W);
  t.Get("push_depth_m", &task->push_depth_m);
  t.Get("hold_s", &task->hold_s);
  t.Get("safe_m", &task->safe_W);
  t.Get("appro_s", &task->appro_s);
  t.Get("push_s", &task->push_s);
  t.Get("release_s", &task->release_s);
  t.Get("depart_s", &task->depart_s);
  if (t.Has("roll_rad")) task->roll_rad = t.Child("roll_rad").Number();
  t.Get("free_speed_mps", &task->free_speed_mps);
  t.Get("contact_speed_mps", &task->contact_speed_mps);
  // Reference shaping: both bounds or neither; an arm's are of the order of 1 m/s² and 10 m/s³.
  if (t.Has("max_acceleration_mps2") != t.Has("max_jerk_mps3"))
    t.Child(t.Has("max_jerk_mps3") ? "max_jerk_mps3" : "max_acceleration_mps2").Fail("needs max_acceleration_mps2 and max_jerk_mps3 together");
  if (t.Has("max_acceleration_mps2")) {
    task->max_acceleration_mps2 = t.Child("max_acceleration_mps2").Number();
    task->max_jerk_mps3 = t.Child("max_jerk_mps3").Number();
    if (!(*task->max_acceleration_mps2 > 0.0 && *task->max_acceleration_mps2 <= 100.0))
      t.Child("max_acceleration_mps2").Fail("must be in (0, 100] m/s^2");
    if (!(*task->max_jerk_mps3 > 0.0 && *task->max_jerk_mps3 <= 1e4)) t.Child("max_jerk_mps3").Fail("must be in (0, 10000] m/s^3");
  }
  // Up to the DS layer's own bound (0.25 m/s); contact no faster than free space.
  if (!(task->free_speed_mps > 0.0 && task->free_speed_mps <= 0.25)) t.Child("free_speed_mps").Fail("must be in (0, 0.25] m/s");
  if (!(task->contact_speed_mps > 0.0 && task->contact_speed_mps <= task->free_speed_mps))
    t.Child("contact_speed_mps").Fail("must be in (0, free_speed_mps] m/s");
  // Physical ranges: a goal inside the abdomen's reach (|x| < 1 m in W), a push of at most 5 cm,
  // phases of 0.1 s to 10 min, a hold of at most 10 min.
  // (A direction is normalised where it is used: any finite, non-zero length will do.)
  const auto vec = [&](const char* key, const Vec3& v, bool direction) {
    if (direction && !(v.allFinite() && v.norm() > 1e-9 && v.norm() < 1e6)) t.Child(key).Fail("must be a finite, non-zero vector");
    if (!direction && (!v.allFinite() || v.norm() > 1.0)) t.Child(key).Fail("must be finite and within 1 m of W's origin");
  };
  vec("goal_m", task->goal_W, false);
  vec("goal_normal", task->goal_normal_W, true);
  vec("safe_m", task->safe_W, false);
  if (!(task->push_depth_m >= 0.0 && task->push_depth_m <= 0.05)) t.Child("push_depth_m").Fail("must be in [0, 0.05] m");
  if (!(task->hold_s >= 0.0 && task->hold_s <= 600.0)) t.Child("hold_s").Fail("must be in [0, 600] s");
  for (const auto& [key, v] : {std::pair{"appro_s", task->appro_s}, std::pair{"push_s", task->push_s},
                               std::pair{"release_s", task->release_s}, std::pair{"depart_s", task->depart_s}}) {
    if (!(v >= 0.1 && v <= 600.0)) t.Child(key).Fail("must be in [0.1, 600] s");
  }
  if (task->roll_rad && !(std::abs(*task->roll_rad) <= 2.0 * M_PI)) t.Child("roll_rad").Fail("must be within ±2π rad");
  if (task->arm.empty() || task->arm[0] != '/') t.Child("arm").Fail("must be an absolute ROS namespace such as /PSM2");
}

datasets::TaskSpec ReadTaskFile(const Node& top) {
  for (const char* key : {"goal_m", "goal_normal", "safe_m"}) {
    if (!top.Has(key)) top.Child(key).Fail("missing (a task file gives the goal, its surface normal and the safe pose)");
  }
  datasets::TaskSpec task;
  ReadTask(top, &task);
  return task;
}

datasets::Scenario ReadScenario(const Node& top, const std::filesystem::path& base_dir);

}  // namespace

datasets::TaskSpec ParseTask(const std::string& text, const std::string& source) {
  const datasets::InputDocument doc = datasets::ParseYamlInput(text, source);
  return ReadTaskFile(Node(doc));
}

datasets::TaskSpec LoadTask(const std::filesystem::path& path) {
  const datasets::InputDocument doc = datasets::LoadYamlInput(path);
  return ReadTaskFile(Node(doc));
}

bool IsTaskFile(const std::filesystem::path& path) {
  try {
    const datasets::InputDocument doc = datasets::LoadYamlInput(path);
    const Node top(doc);
    return top.json().is_object() && top.Has("goal_m") && !top.Has("instruments");
  } catch (const ConfigError&) {
    return false;  // the reader that follows names the problem
  }
}

datasets::Scenario ParseScenario(const std::string& text, const std::string& source,
                                 const std::filesystem::path& base_dir) {
  const datasets::InputDocument doc = datasets::ParseYamlInput(text, source);
  return ReadScenario(Node(doc), base_dir);
}

namespace {

datasets::Scenario ReadScenario(const Node& top, const std::filesystem::path& base_dir) {
  top.OnlyKeys({"name", "seed", "fps", "breathing_period_s", "wall", "organs", "instruments", "endoscope", "task"});
  datasets::Scenario s;
  top.Get("name", &s.name);
  top.Get("seed", &s.seed);
  top.Get("fps", &s.fps);
  top.Get("breathing_period_s", &s.breathing_period_s);
  if (top.Has("wall")) s.wall = ReadOrgan(top.Child("wall"));
  if (top.Has("organs")) {
    const Node l = top.Child("organs");
    for (std::size_t i = 0; i < l.Size(); ++i) s.organs.push_back(ReadOrgan(l.At(i)));
  }
  if (top.Has("instruments")) {
    const Node l = top.Child("instruments");
    for (std::size_t i = 0; i < l.Size(); ++i) {
      const Node n = l.At(i);
      n.OnlyKeys({"name", "trocar_m", "shaft_radius_m", "wrist_length_m", "jaw_length_m", "jaw_radius_m", "keys", "psm"});
      datasets::InstrumentSpec t;
      if (!n.Has("name")) n.Child("name").Fail("missing");
      if (!n.Has("trocar_m")) n.Child("trocar_m").Fail("missing");
      if (n.Has("psm") == n.Has("keys")) n.Child("keys").Fail("give either keys (scripted tip) or psm (joint keys)");
      if (n.Has("psm")) {
        const Node p = n.Child("psm");
        p.OnlyKeys({"arm", "tool", "aim_m", "joint_keys"});
        for (const char* k : {"arm", "tool", "aim_m", "joint_keys"}) {
          if (!p.Has(k)) p.Child(k).Fail("missing");
        }
        datasets::PsmDrive d;
        const auto resolve = [&](const std::string& f) {
          const std::filesystem::path fp(f);
          return std::filesystem::absolute(fp.is_absolute() ? fp : base_dir / fp).lexically_normal().string();
        };
        d.arm_file = resolve(p.Child("arm").String());
        d.tool_file = resolve(p.Child("tool").String());
        d.chain = datasets::ReadDvrkArmWithTool(d.arm_file, d.tool_file);
        p.Get("aim_m", &d.aim_W);
        const Node keys = p.Child("joint_keys");
        for (std::size_t k = 0; k < keys.Size(); ++k) {
          const Node kn = keys.At(k);
          kn.OnlyKeys({"t_s", "q", "jaw_opening_rad"});
          if (!kn.Has("t_s") || !kn.Has("q")) kn.Fail("needs t_s and q");
          datasets::JointKey key;
          kn.Get("t_s", &key.t_s);
          const Node q = kn.Child("q");
          for (std::size_t qi = 0; qi < q.Size(); ++qi) key.q.push_back(q.At(qi).Number());
          kn.Get("jaw_opening_rad", &key.jaw_opening_rad);
          d.keys.push_back(key);
        }
        t.psm = std::move(d);
      }
      n.Get("name", &t.name);
      n.Get("trocar_m", &t.trocar_W);
      n.Get("shaft_radius_m", &t.shaft_radius_m);
      n.Get("wrist_length_m", &t.wrist_length_m);
      n.Get("jaw_length_m", &t.jaw_length_m);
      n.Get("jaw_radius_m", &t.jaw_radius_m);
      if (!t.psm) {
        const Node keys = n.Child("keys");
        for (std::size_t k = 0; k < keys.Size(); ++k) {
          const Node kn = keys.At(k);
          kn.OnlyKeys({"t_s", "tip_m", "jaw_opening_rad"});
          if (!kn.Has("t_s") || !kn.Has("tip_m")) kn.Fail("needs t_s and tip_m");
          datasets::InstrumentKey key;
          kn.Get("t_s", &key.t_s);
          kn.Get("tip_m", &key.tip_W);
          kn.Get("jaw_opening_rad", &key.jaw_opening_rad);
          t.keys.push_back(key);
        }
      }
      s.instruments.push_back(t);
    }
  }
  if (top.Has("endoscope")) {
    const Node e = top.Child("endoscope");
    e.OnlyKeys({"position_m", "look_at_m", "up", "width", "height", "focal_px_at_1280", "baseline_m", "light_power",
                "noise_levels", "degradations"});
    e.Get("position_m", &s.endoscope.position_W);
    e.Get("look_at_m", &s.endoscope.look_at_W);
    e.Get("up", &s.endoscope.up_W);
    e.Get("width", &s.endoscope.width);
    e.Get("height", &s.endoscope.height);
    e.Get("focal_px_at_1280", &s.endoscope.focal_px_at_1280);
    e.Get("baseline_m", &s.endoscope.baseline_m);
    e.Get("light_power", &s.endoscope.light_power);
    e.Get("noise_levels", &s.endoscope.noise_levels);
    if (e.Has("degradations")) {
      const Node d = e.Child("degradations");
      datasets::ImageDegradations& g = s.endoscope.degradations;
      d.OnlyKeys({"specular_gain", "vignetting", "defocus_blur_px", "right_gain_rgb", "haze_per_m", "haze_level"});
      d.Get("specular_gain", &g.specular_gain);
      d.Get("vignetting", &g.vignetting);
      d.Get("defocus_blur_px", &g.defocus_blur_px);
      d.Get("right_gain_rgb", &g.right_gain_rgb);
      d.Get("haze_per_m", &g.haze_per_m);
      d.Get("haze_level", &g.haze_level);
    }
  }
  if (top.Has("task")) ReadTask(top.Child("task"), &s.task);
  top.Checked([&] { s.Validate(); });
  return s;
}

}  // namespace

datasets::Scenario LoadScenario(const std::filesystem::path& path) {
  const datasets::InputDocument doc = datasets::LoadYamlInput(path);
  return ReadScenario(Node(doc), path.parent_path());
}

namespace {

void EmitVec(YAML::Emitter& e, const char* key, const Vec3& v) {
  e << YAML::Key << key << YAML::Value << YAML::Flow << YAML::BeginSeq << v.x() << v.y() << v.z() << YAML::EndSeq;
}

void EmitTask(YAML::Emitter& e, const datasets::TaskSpec& t) {
  e << YAML::Key << "commanded_instrument" << YAML::Value << t.commanded_instrument << YAML::Key << "arm" << YAML::Value
    << t.arm << YAML::Key << "target_organ" << YAML::Value << t.target_organ;
  EmitVec(e, "goal_m", t.goal_W);
  EmitVec(e, "goal_normal", t.goal_normal_W);
  e << YAML::Key << "push_depth_m" << YAML::Value << t.push_depth_m << YAML::Key << "hold_s" << YAML::Value << t.hold_s;
  EmitVec(e, "safe_m", t.safe_W);
  e << YAML::Key << "appro_s" << YAML::Value << t.appro_s << YAML::Key << "push_s" << YAML::Value << t.push_s
    << YAML::Key << "release_s" << YAML::Value << t.release_s << YAML::Key << "depart_s" << YAML::Value << t.depart_s;
  if (t.roll_rad) e << YAML::Key << "roll_rad" << YAML::Value << *t.roll_rad;
  e << YAML::Key << "free_speed_mps" << YAML::Value << t.free_speed_mps << YAML::Key << "contact_speed_mps" << YAML::Value
    << t.contact_speed_mps;
  if (t.max_acceleration_mps2 && t.max_jerk_mps3) {
    e << YAML::Key << "max_acceleration_mps2" << YAML::Value << *t.max_acceleration_mps2 << YAML::Key << "max_jerk_mps3"
      << YAML::Value << *t.max_jerk_mps3;
  }
}

void EmitOrgan(YAML::Emitter& e, const datasets::OrganSpec& o) {
  e << YAML::BeginMap << YAML::Key << "name" << YAML::Value << o.name;
  EmitVec(e, "centre_m", o.centre_W);
  EmitVec(e, "radii_m", o.radii_m);
  EmitVec(e, "albedo", o.albedo);
  e << YAML::Key << "bumps_m" << YAML::Value << o.bumps_m << YAML::Key << "breathing_m" << YAML::Value << o.breathing_m
    << YAML::EndMap;
}

}  // namespace

std::string ScenarioYaml(const datasets::Scenario& s) {
  YAML::Emitter e;
  e.SetDoublePrecision(15);  // round-trips the scenario to ~1e-15 relative, and prints 0.03 as 0.03
  e << YAML::BeginMap;
  e << YAML::Key << "name" << YAML::Value << s.name << YAML::Key << "seed" << YAML::Value << s.seed;
  e << YAML::Key << "fps" << YAML::Value << s.fps << YAML::Key << "breathing_period_s" << YAML::Value
    << s.breathing_period_s;
  e << YAML::Key << "wall" << YAML::Value;
  EmitOrgan(e, s.wall);
  e << YAML::Key << "organs" << YAML::Value << YAML::BeginSeq;
  for (const auto& o : s.organs) EmitOrgan(e, o);
  e << YAML::EndSeq;
  e << YAML::Key << "endoscope" << YAML::Value << YAML::BeginMap;
  EmitVec(e, "position_m", s.endoscope.position_W);
  EmitVec(e, "look_at_m", s.endoscope.look_at_W);
  EmitVec(e, "up", s.endoscope.up_W);
  e << YAML::Key << "width" << YAML::Value << s.endoscope.width << YAML::Key << "height" << YAML::Value
    << s.endoscope.height << YAML::Key << "focal_px_at_1280" << YAML::Value << s.endoscope.focal_px_at_1280
    << YAML::Key << "baseline_m" << YAML::Value << s.endoscope.baseline_m << YAML::Key << "light_power" << YAML::Value
    << s.endoscope.light_power << YAML::Key << "noise_levels" << YAML::Value << s.endoscope.noise_levels;
  {
    const datasets::ImageDegradations& g = s.endoscope.degradations;
    e << YAML::Key << "degradations" << YAML::Value << YAML::BeginMap << YAML::Key << "specular_gain" << YAML::Value
      << g.specular_gain << YAML::Key << "vignetting" << YAML::Value << g.vignetting << YAML::Key
      << "defocus_blur_px" << YAML::Value << g.defocus_blur_px;
    EmitVec(e, "right_gain_rgb", g.right_gain_rgb);
    e << YAML::Key << "haze_per_m" << YAML::Value << g.haze_per_m << YAML::Key << "haze_level" << YAML::Value
      << g.haze_level << YAML::EndMap;
  }
  e << YAML::EndMap;
  e << YAML::Key << "instruments" << YAML::Value << YAML::BeginSeq;
  for (const auto& t : s.instruments) {
    e << YAML::BeginMap << YAML::Key << "name" << YAML::Value << t.name;
    EmitVec(e, "trocar_m", t.trocar_W);
    e << YAML::Key << "shaft_radius_m" << YAML::Value << t.shaft_radius_m << YAML::Key << "wrist_length_m"
      << YAML::Value << t.wrist_length_m << YAML::Key << "jaw_length_m" << YAML::Value << t.jaw_length_m << YAML::Key
      << "jaw_radius_m" << YAML::Value << t.jaw_radius_m;
    if (t.psm) {
      const datasets::PsmDrive& d = *t.psm;
      e << YAML::Key << "psm" << YAML::Value << YAML::BeginMap << YAML::Key << "arm" << YAML::Value << d.arm_file
        << YAML::Key << "tool" << YAML::Value << d.tool_file;
      EmitVec(e, "aim_m", d.aim_W);
      e << YAML::Key << "joint_keys" << YAML::Value << YAML::BeginSeq;
      for (const auto& k : d.keys) {
        e << YAML::Flow << YAML::BeginMap << YAML::Key << "t_s" << YAML::Value << k.t_s << YAML::Key << "q"
          << YAML::Value << YAML::Flow << k.q << YAML::Key << "jaw_opening_rad" << YAML::Value << k.jaw_opening_rad
          << YAML::EndMap;
      }
      e << YAML::EndSeq << YAML::EndMap << YAML::EndMap;
      continue;
    }
    e << YAML::Key << "keys" << YAML::Value << YAML::BeginSeq;
    for (const auto& k : t.keys) {
      e << YAML::Flow << YAML::BeginMap << YAML::Key << "t_s" << YAML::Value << k.t_s;
      EmitVec(e, "tip_m", k.tip_W);
      e << YAML::Key << "jaw_opening_rad" << YAML::Value << k.jaw_opening_rad << YAML::EndMap;
    }
    e << YAML::EndSeq << YAML::EndMap;
  }
  e << YAML::EndSeq;
  e << YAML::Key << "task" << YAML::Value << YAML::BeginMap;
  EmitTask(e, s.task);
  e << YAML::EndMap;
  e << YAML::EndMap;
  return std::string(e.c_str()) + "\n";
}

std::string TaskYaml(const datasets::TaskSpec& t) {
  YAML::Emitter e;
  e << YAML::BeginMap;
  EmitTask(e, t);
  e << YAML::EndMap;
  return std::string(e.c_str()) + "\n";
}

}  // namespace trocar::runtime
