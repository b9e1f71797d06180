# A trocar task file (docs/control.md "Task files"): the built-in bladder-pushing task. The same
# keys as a scenario's `task:` block; goal_m, goal_normal and safe_m are required, in W [m].
#   trocar demo --task datasets/tasks/bladder_pushing.yaml
#   rosrun trocar trocar_planner_node _task:=$(rospack find trocar)/tasks/bladder_pushing.yaml
commanded_instrument: assistant
arm: /PSM2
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
