#include "trocar/datasets/scenario_generator.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <random>

#include "trocar/common/status.hpp"

namespace trocar::datasets {
namespace {

constexpr double kPi = std::numbers::pi;

// Uniform variates of our own from the 64-bit Mersenne Twister (whose sequence the standard fixes).
class Draw {
 public:
  explicit Draw(std::uint64_t seed) : rng_(seed) {}
  double U() { return static_cast<double>(rng_() >> 11) * 0x1.0p-53; }  // [0, 1)
  double U(double a, double b) { return a + (b - a) * U(); }
  int Int(int n) { return std::min(n - 1, static_cast<int>(U() * n)); }
  Vec3 InBall(double r) {
    for (;;) {
      const Vec3 v(U(-1, 1), U(-1, 1), U(-1, 1));
      if (v.squaredNorm() <= 1.0) return r * v;
    }
  }

 private:
  std::mt19937_64 rng_;
};

std::string Fmt(const char* fmt, double a, double b = 0, double c = 0, double d = 0) {
  char buf[200];
  std::snprintf(buf, sizeof buf, fmt, a, b, c, d);
  return buf;
}

// Approximate signed distance of q from an ellipsoid's surface (exact for a sphere; within the
// ratio of the radii otherwise: enough for keeping clearances of millimetres).
double EllipsoidDistance(const OrganSpec& o, const Vec3& q) {
  const Vec3 u = (q - o.centre_W).cwiseQuotient(o.radii_m);
  return (u.norm() - 1.0) * o.radii_m.minCoeff();
}

// Pushes a point out of every organ to `clearance` from its surface (along the ellipsoid's radial).
Vec3 Outside(const Scenario& s, Vec3 q, double clearance) {
  for (int it = 0; it < 4; ++it) {
    for (const OrganSpec& o : s.organs) {
      const double d = EllipsoidDistance(o, q);
      if (d < clearance) {
        const Vec3 radial = (q - o.centre_W).normalized();
        q += (clearance - d) * radial;
      }
    }
  }
  return q;
}

const OrganSpec* Find(const std::vector<OrganSpec>& organs, const std::string& name) {
  for (const OrganSpec& o : organs) {
    if (o.name == name) return &o;
  }
  return nullptr;
}

// Keys through `points` at `times`, each segment no faster than v_max (later keys are pushed back).
std::vector<InstrumentKey> Keys(const Scenario& s, std::vector<std::pair<double, Vec3>> points, double v_max,
                                double jaw) {
  std::vector<InstrumentKey> keys;
  for (auto& [t, p] : points) {
    p = Outside(s, p, 0.006);
    if (!keys.empty()) {
      const double need = (p - keys.back().tip_W).norm() / v_max;
      t = std::max(t, keys.back().t_s + std::max(need, 0.05));
    }
    keys.push_back({t, p, jaw});
  }
  return keys;
}

// A unit vector across `dir`, as horizontal as possible (instruments cross in front of the camera).
Vec3 Across(const Vec3& dir, Draw& draw) {
  Vec3 h = dir.cross(Vec3::UnitZ());
  if (h.norm() < 1e-6) h = Vec3::UnitX();
  h.normalize();
  const Vec3 v = dir.cross(h).normalized();
  const double tilt = draw.U(-0.4, 0.4);
  return (std::cos(tilt) * h + std::sin(tilt) * v).normalized();
}

}  // namespace

GeneratedScenario GenerateScenario(const Scenario& base, std::uint64_t seed, int index,
                                   const ScenarioGeneratorParams& p) {
  Draw draw(seed * 0x9E3779B97F4A7C15ull + static_cast<std::uint64_t>(index) + 1);
  GeneratedScenario g;
  Scenario& s = g.scenario;
  s = base;
  char name[64];
  std::snprintf(name, sizeof name, "%s_s%llu_%03d", base.name.c_str(), static_cast<unsigned long long>(seed), index);
  s.name = name;
  const auto commanded = std::find_if(s.instruments.begin(), s.instruments.end(),
                                      [&](const InstrumentSpec& t) { return t.name == s.task.commanded_instrument; });
  if (commanded == s.instruments.end()) throw ConfigError("scenario generator: the base has no commanded instrument '" + s.task.commanded_instrument + "'");
  if (!Find(s.organs, s.task.target_organ)) throw ConfigError("scenario generator: the base has no target organ '" + s.task.target_organ + "'");

  // The sensor and texture seed, breathing.
  s.seed = static_cast<unsigned>(1 + (draw.U() * 1e9));
  const double breathing = draw.U(p.breathing_min, p.breathing_max);
  s.breathing_period_s = draw.U(p.period_min_s, p.period_max_s);
  for (OrganSpec* o : [&] { std::vector<OrganSpec*> v{&s.wall}; for (auto& x : s.organs) v.push_back(&x); return v; }()) {
    o->breathing_m *= breathing;
  }
  g.drawn.push_back(Fmt("sensor seed %.0f; breathing x%.2f, period %.2f s", s.seed, breathing, s.breathing_period_s));
  // Organ sizes and positions (the target organ's drawn first: the goal lies on it).
  for (OrganSpec& o : s.organs) {
    const double k = 1.0 + draw.U(-p.organ_scale, p.organ_scale);
    const Vec3 shift(draw.U(-p.organ_shift_m, p.organ_shift_m), draw.U(-p.organ_shift_m, p.organ_shift_m), 0.0);
    o.radii_m *= k;
    o.centre_W += shift;
    // The organ rests where it was: a scaled organ keeps its lowest point.
    o.centre_W.z() += (k - 1.0) * o.radii_m.z() / k;
    g.drawn.push_back(Fmt("organ scale x%.3f, shifted (%.1f, %.1f) mm", k, 1e3 * shift.x(), 1e3 * shift.y()) + " (" + o.name + ")");
  }
  const OrganSpec& organ = *Find(s.organs, s.task.target_organ);
  const Vec3 trocar = commanded->trocar_W;

  // The goal: a point of the organ's upper surface the tool reaches straight through its trocar,
  // its rod to the approach pose clear of every organ, arriving within max_shaft_to_normal_rad of
  // the surface normal.
  bool found = false;
  for (int attempt = 0; attempt < 500 && !found; ++attempt) {
    const double theta = p.goal_max_off_top_rad * std::sqrt(draw.U());  // uniform over the cap's area
    const double phi = draw.U(0.0, 2.0 * kPi);
    const Vec3 u(std::sin(theta) * std::cos(phi), std::sin(theta) * std::sin(phi), std::cos(theta));
    const Vec3 goal = organ.centre_W + organ.radii_m.cwiseProduct(u);
    const Vec3 normal = u.cwiseQuotient(organ.radii_m).normalized();  // ∇ of the implicit form
    const Vec3 shaft = (goal - trocar).normalized();
    if (-shaft.dot(normal) < std::cos(p.max_shaft_to_normal_rad)) continue;
    bool clear = false;
    for (double standoff = p.approach_standoff_m; standoff <= p.max_approach_standoff_m + 1e-9 && !clear; standoff += 0.002) {
      const Vec3 approach = goal + standoff * normal;
      clear = true;
      for (int k = 0; k <= 60 && clear; ++k) {
        const Vec3 q = trocar + (approach - trocar) * (k / 60.0);
        if ((q - trocar).norm() < 0.015) continue;  // the cannula
        for (const OrganSpec& o : s.organs) {
          const double need = p.rod_gap_m + commanded->shaft_radius_m + o.bumps_m + o.breathing_m;
          if (EllipsoidDistance(o, q) < need) clear = false;
        }
      }
    }
    if (!clear) continue;
    s.task.goal_W = goal;
    s.task.goal_normal_W = normal;
    g.drawn.push_back(Fmt("goal %.1f deg off the top of the target organ at azimuth %.0f deg; shaft %.0f deg off the normal",
                         theta * 180.0 / kPi, phi * 180.0 / kPi, std::acos(-shaft.dot(normal)) * 180.0 / kPi));
    found = true;
  }
  if (!found) throw ConfigError("scenario generator: no goal on '" + organ.name + "' is reachable through the trocar");

  // The safe pose, kept 1 cm outside every organ; the commanded tool starts there.
  const Vec3 safe_offset = draw.InBall(p.safe_max_offset_m);
  s.task.safe_W = Outside(s, base.task.safe_W + safe_offset, 0.01);
  commanded->keys = {{0.0, s.task.safe_W, 0.0}};
  g.drawn.push_back(Fmt("safe pose moved (%.1f, %.1f, %.1f) mm", 1e3 * safe_offset.x(), 1e3 * safe_offset.y(),
                        1e3 * safe_offset.z()));

  // The other instruments: the base's, then (sometimes) a second from a trocar on the cranial side.
  std::vector<InstrumentSpec*> others;
  for (InstrumentSpec& t : s.instruments) {
    if (t.name != s.task.commanded_instrument && !t.psm) others.push_back(&t);
  }
  if (others.empty() || draw.U() < p.two_instruments_probability) {
    InstrumentSpec extra = others.empty() ? *commanded : *others.front();
    extra.name = "second_surgeon";
    const Vec3 dir = Vec3(0.25, 0.85, 0.45).normalized();
    extra.trocar_W = s.wall.centre_W + s.wall.radii_m.cwiseProduct(dir);
    s.instruments.push_back(extra);  // reallocates: `commanded` dangles from here on (use `trocar`)
    others.clear();
    for (InstrumentSpec& t : s.instruments) {
      if (t.name != s.task.commanded_instrument && !t.psm) others.push_back(&t);
    }
  }
  // The task's nominal timeline (Appro from 0.5 s; Push, Hold, Release; Depart), the paths' straight lines.
  const Vec3 approach = s.task.goal_W + p.approach_standoff_m * s.task.goal_normal_W;
  const double t_appro = 0.5, t_push = t_appro + s.task.appro_s + 1.0;
  const double t_release_end = t_push + s.task.push_s + s.task.hold_s + s.task.release_s + 1.0;
  const double t_end = t_release_end + s.task.depart_s + 4.0;
  const double v_max = p.instrument_max_speed_mps;
  for (InstrumentSpec* t : others) {
    const Vec3 rest = t->keys.empty() ? Vec3(t->trocar_W + 0.6 * (organ.centre_W - t->trocar_W)) : t->keys.front().tip_W;
    const Vec3 path = approach - s.task.safe_W;
    const Vec3 across = Across(path.normalized(), draw);
    const int behaviour = draw.Int(3);
    const double v = draw.U(0.02, v_max);
    std::vector<std::pair<double, Vec3>> pts = {{0.0, rest}};
    if (behaviour == 0) {
      // Crosses the approach path at t_c and goes back to rest; later drifts back across the depart path.
      const double t_c = draw.U(1.8, 4.0), along = draw.U(0.3, 0.7), half = draw.U(0.02, 0.035);
      const Vec3 m = s.task.safe_W + along * path + draw.U(-0.004, 0.004) * Vec3::UnitZ();
      const double side = draw.U() < 0.5 ? -1.0 : 1.0;
      pts.push_back({std::max(0.5, t_c - half / v - 1.0), m - side * half * across});
      pts.push_back({t_c, m});
      pts.push_back({t_c + half / v, m + side * half * across});
      pts.push_back({t_c + half / v + 2.0, rest});
      const double t_d = draw.U(t_release_end + 1.0, t_release_end + 4.0), along2 = draw.U(0.3, 0.7);
      const Vec3 m2 = approach - along2 * path;
      const double v2 = draw.U(0.005, 0.03);
      pts.push_back({t_d - half / v2 - 2.0, rest});
      pts.push_back({t_d - half / v2, m2 + side * half * across});
      pts.push_back({t_d + half / v2, m2 - side * half * across});
      g.drawn.push_back(t->name + Fmt(" crosses the approach path at %.1f s (%.1f cm/s) and the depart path at %.1f s (%.1f cm/s)",
                                      t_c, 100 * v, t_d, 100 * v2));
    } else if (behaviour == 1) {
      // Follows the approach path at an offset and leaves before the push; later follows the
      // depart path on the same side.
      const double offset = draw.U(0.02, 0.03);
      const Vec3 side = offset * across;
      for (int k = 0; k <= 3; ++k) pts.push_back({t_appro + s.task.appro_s * k / 4.0, s.task.safe_W + path * (k / 4.0) + side});
      pts.push_back({t_appro + s.task.appro_s + 1.0, rest});
      const double t0 = t_release_end;
      pts.push_back({t0 - 1.0, rest});
      for (int k = 1; k <= 4; ++k) pts.push_back({t0 + s.task.depart_s * k / 4.0, approach - path * (k / 4.0) + side});
      g.drawn.push_back(t->name + Fmt(" follows the approach and depart paths %.1f cm to the side", 100 * offset));
    } else {
      // Lingers beside the approach pose through Push, Hold and Release; in half the scenes it
      // drifts slowly towards the tool's shaft (into it, if nothing gives way) and back.
      const double gap = draw.U(0.015, 0.025), drift = draw.U(0.003, 0.01);
      const bool drifts = draw.U() < 0.5;
      const Vec3 shaft_dir = (approach - trocar).normalized();
      const Vec3 side = Across(shaft_dir, draw);
      const Vec3 near = approach + draw.U(-0.01, 0.005) * shaft_dir;
      const double t0 = t_push - 0.5, t_drift = draw.U(t_push + 0.5, t_release_end - 3.0);
      pts.push_back({t0, near + (gap + 0.02) * side});
      pts.push_back({t_drift, near + gap * side});
      if (drifts) {
        pts.push_back({t_drift + gap / drift, near});
        pts.push_back({t_drift + gap / drift + 1.0, near + gap * side});
      } else {
        pts.push_back({t_release_end, near + gap * side});
      }
      pts.push_back({pts.back().first + 3.0, rest});
      g.drawn.push_back(t->name + Fmt(" lingers %.1f cm beside the approach pose from %.1f s", 100 * gap, t0) +
                        (drifts ? Fmt(", drifting into the shaft at %.1f cm/s from %.1f s", 100 * drift, t_drift) : std::string()));
    }
    pts.push_back({std::max(t_end, pts.back().first + 1.0), rest});
    t->keys = Keys(s, pts, v_max, t->keys.empty() ? 0.2 : t->keys.front().jaw_opening_rad);
  }
  s.Validate();
  return g;
}

}  // namespace trocar::datasets
