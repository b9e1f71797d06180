# The default scenario of trocar's synthetic scene: the bladder-pushing phase of a robotic
# assisted radical prostatectomy (Sayols et al., §IV-D). `trocar sim scenario` prints the same
# values (the built-in copy); `trocar sim render THIS_FILE --frames N --out DIR` renders it.
#
# Schema (docs/datasets.md). World frame W, metres, seconds, radians; z anterior, y cranial.
#   name, seed (textures, relief, sensor noise), fps, breathing_period_s
#   wall:         the abdominal cavity, an ellipsoid seen from inside
#                 {name, centre_m, radii_m, albedo (linear RGB 0-1), bumps_m (relief), breathing_m}
#   organs:       list of ellipsoids with the same keys (label 65 + 1 + index; the wall is 65)
#   endoscope:    {position_m (left camera centre), look_at_m, up, width, height,
#                  focal_px_at_1280 (scaled with width), baseline_m, light_power, noise_levels}
#   instruments:  list of {name, trocar_m (RCM), shaft_radius_m, wrist_length_m, jaw_length_m,
#                  jaw_radius_m, keys: [{t_s, tip_m, jaw_opening_rad}]}  (linear between keys;
#                  label 1 + index)
#   task:         {commanded_instrument, target_organ, goal_m, goal_normal (outward), push_depth_m,
#                  hold_s, safe_m, appro_s, push_s, release_s, depart_s}
name: bladder_pushing
seed: 7
fps: 20
breathing_period_s: 4
wall:
  name: abdominal_wall
  centre_m: [0, 0, 0.03]
  radii_m: [0.13, 0.13, 0.12]
  albedo: [0.78, 0.42, 0.4]
  bumps_m: 0.004
  breathing_m: 0.0015
organs:
  - name: bladder
    centre_m: [0, 0, -0.005]
    radii_m: [0.032, 0.028, 0.024]
    albedo: [0.8, 0.5, 0.52]
    bumps_m: 0.0015
    breathing_m: 0.0015
  - name: rectum
    centre_m: [-0.035, 0.05, -0.03]
    radii_m: [0.028, 0.035, 0.022]
    albedo: [0.72, 0.36, 0.3]
    bumps_m: 0.002
    breathing_m: 0.001
  - name: prostate_fat
    centre_m: [0.032, 0.05, -0.028]
    radii_m: [0.026, 0.024, 0.02]
    albedo: [0.86, 0.72, 0.46]
    bumps_m: 0.002
    breathing_m: 0.001
  - name: bowel
    centre_m: [0, 0.085, -0.01]
    radii_m: [0.05, 0.03, 0.025]
    albedo: [0.82, 0.52, 0.45]
    bumps_m: 0.003
    breathing_m: 0.002
endoscope:
  position_m: [0, -0.045, 0.1]
  look_at_m: [0, 0.012, 0]
  up: [0, 1, 0]
  width: 640
  height: 512
  focal_px_at_1280: 1035
  baseline_m: 0.0041
  light_power: 1
  noise_levels: 1.5
instruments:
  - name: assistant
    trocar_m: [0.108845866620705, -0.0576242823286087, 0.0684161882190725]
    shaft_radius_m: 0.004
    wrist_length_m: 0.009
    jaw_length_m: 0.01
    jaw_radius_m: 0.0018
    keys:
      - {t_s: 0, tip_m: [0.045, -0.03, 0.065], jaw_opening_rad: 0}
      - {t_s: 6, tip_m: [0.004, 0.004, 0.0314], jaw_opening_rad: 0}
      - {t_s: 7, tip_m: [0.004, 0.004, 0.0194], jaw_opening_rad: 0}
      - {t_s: 8, tip_m: [0.004, 0.004, 0.0114], jaw_opening_rad: 0}
      - {t_s: 10, tip_m: [0.004, 0.004, 0.0114], jaw_opening_rad: 0}
      - {t_s: 12, tip_m: [0.004, 0.004, 0.0314], jaw_opening_rad: 0}
      - {t_s: 18, tip_m: [0.045, -0.03, 0.065], jaw_opening_rad: 0}
  - name: surgeon
    trocar_m: [-0.109076707321581, -0.0513302152101556, 0.0749139383088861]
    shaft_radius_m: 0.004
    wrist_length_m: 0.009
    jaw_length_m: 0.01
    jaw_radius_m: 0.0018
    keys:
      - {t_s: 0, tip_m: [-0.045, 0.01, 0.05], jaw_opening_rad: 0.4}
      - {t_s: 2.5, tip_m: [0.03, -0.012, 0.052], jaw_opening_rad: 0.2}
      - {t_s: 4, tip_m: [0.028, -0.002, 0.045], jaw_opening_rad: 0}
      - {t_s: 6, tip_m: [0.018, 0, 0.04], jaw_opening_rad: 0.3}
      - {t_s: 9, tip_m: [-0.02, 0.02, 0.05], jaw_opening_rad: 0.6}
      - {t_s: 18, tip_m: [-0.05, 0.02, 0.055], jaw_opening_rad: 0.2}
task:
  commanded_instrument: assistant
  target_organ: bladder
  goal_m: [0.004, 0.004, 0.0194]
  goal_normal: [0, 0, 1]
  push_depth_m: 0.008
  hold_s: 2
  safe_m: [0.045, -0.03, 0.065]
  appro_s: 6
  push_s: 2
  release_s: 2
  depart_s: 6
