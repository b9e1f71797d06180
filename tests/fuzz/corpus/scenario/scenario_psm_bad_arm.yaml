name: bladder_pushing
seed: 7
fps: 20
breathing_period_s: 4
wall:
  name: abdominal_wall
  centre_m:
  - 0
  - 0
  - 0.03
  radii_m:
  - 0.13
  - 0.13
  - 0.12
  albedo:
  - 0.78
  - 0.42
  - 0.4
  bumps_m: 0.004
  breathing_m: 0.0015
organs:
- name: bladder
  centre_m:
  - 0
  - 0
  - -0.005
  radii_m:
  - 0.032
  - 0.028
  - 0.024
  albedo:
  - 0.8
  - 0.5
  - 0.52
  bumps_m: 0.0015
  breathing_m: 0.0015
- name: rectum
  centre_m:
  - -0.035
  - 0.05
  - -0.03
  radii_m:
  - 0.028
  - 0.035
  - 0.022
  albedo:
  - 0.72
  - 0.36
  - 0.3
  bumps_m: 0.002
  breathing_m: 0.001
- name: prostate_fat
  centre_m:
  - 0.032
  - 0.05
  - -0.028
  radii_m:
  - 0.026
  - 0.024
  - 0.02
  albedo:
  - 0.86
  - 0.72
  - 0.46
  bumps_m: 0.002
  breathing_m: 0.001
- name: bowel
  centre_m:
  - 0
  - 0.085
  - -0.01
  radii_m:
  - 0.05
  - 0.03
  - 0.025
  albedo:
  - 0.82
  - 0.52
  - 0.45
  bumps_m: 0.003
  breathing_m: 0.002
endoscope:
  position_m:
  - 0
  - -0.045
  - 0.1
  look_at_m:
  - 0
  - 0.012
  - 0
  up:
  - 0
  - 1
  - 0
  width: 640
  height: 512
  focal_px_at_1280: 1035
  baseline_m: 0.0041
  light_power: 1
  noise_levels: 1.5
instruments:
- name: assistant
  trocar_m:
  - 0.108845866620705
  - -0.0576242823286087
  - 0.0684161882190725
  shaft_radius_m: 0.004
  wrist_length_m: 0.009
  jaw_length_m: 0.01
  jaw_radius_m: 0.0018
  keys:
  - t_s: 0
    tip_m:
    - 0.045
    - -0.03
    - 0.065
    jaw_opening_rad: 0
  - t_s: 6
    tip_m:
    - 0.004
    - 0.004
    - 0.0314
    jaw_opening_rad: 0
  - t_s: 7
    tip_m:
    - 0.004
    - 0.004
    - 0.0194
    jaw_opening_rad: 0
  - t_s: 8
    tip_m:
    - 0.004
    - 0.004
    - 0.0114
    jaw_opening_rad: 0
  - t_s: 10
    tip_m:
    - 0.004
    - 0.004
    - 0.0114
    jaw_opening_rad: 0
  - t_s: 12
    tip_m:
    - 0.004
    - 0.004
    - 0.0314
    jaw_opening_rad: 0
  - t_s: 18
    tip_m:
    - 0.045
    - -0.03
    - 0.065
    jaw_opening_rad: 0
- name: surgeon
  trocar_m:
  - -0.1
  - -0.04
  - 0.05
  psm:
    arm: dvrk_arm_joint_type_array.json
    tool: ../../../datasets/dvrk/tool_LARGE_NEEDLE_DRIVER_400006.json
    aim_m:
    - 0.02
    - 0.0
    - 0.04
    joint_keys:
    - t_s: 0
      q:
      - 0
      - 0
      - 0.1
      - 0
      - 0
      - 0
      jaw_opening_rad: 0.3
    - t_s: 2
      q:
      - 0.1
      - -0.1
      - 0.12
      - 0.2
      - 0.3
      - -0.2
task:
  commanded_instrument: assistant
  target_organ: bladder
  goal_m:
  - 0.004
  - 0.004
  - 0.0194
  goal_normal:
  - 0
  - 0
  - 1
  push_depth_m: 0.008
  hold_s: 2
  safe_m:
  - 0.045
  - -0.03
  - 0.065
  appro_s: 6
  push_s: 2
  release_s: 2
  depart_s: 6
