goal_m: [0.01, 0.02, 0.1]
goal_normal: [0, 0, -1]
safe_m: [0, 0, 0.05]
push_depth_m: 0.01
hold_s: 1
