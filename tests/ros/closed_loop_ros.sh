#!/usr/bin/env bash
# The closed loop through ROS, in the paper's node layout (run under with_roscore.sh):
#   trocar_sim_psm_node        the simulated dVRK PSM behind the CRTK topics (/PSM2/...)
#   trocar_sim_endoscope_node  the scenario's stereo endoscope (renders the arm's measured tool),
#                              and the ground truth: the true clearances of every frame
#   trocar_perception_node     stereo → segmentation → tissue map → tracked instruments, published
#   trocar_planner_node        DTR / DS / map / arm threads and the task FSM, its world from the
#                              perception node's topics, driving the PSM through the bridge
#  1. Started by launch/trocar.launch, the task ends in Depart, the true clearances (instruments; tissue outside the contact phases)
#     > 0, goal error < 2 mm; a separate process on /PSM2/interpolate_cp and servo_cp sees the
#     set-points at >= 18 Hz, each a proper rotation whose z axis is within 2° of RCM → tip.
#     The same process reads the planner's display (/trocar/plan): the tool in every message, a
#     planned path in Appro, Push and Depart.
#  2. The bag the perception node recorded of what it saw reads back through the rosbag sequence
#     reader into `trocar offline` (its first 40 frames).
#  3. The arm node is killed mid-task: the planner ends in Z-emergency ("arm fault") within the
#     bridge's timeout (0.25 s) plus one FSM step of the last measured sample it had.
#  4. The perception node is killed mid-task: the planner ends in Z-emergency (stale perception).
#  5. The simulated arm reports DISABLED, then not homed: the planner refuses the task (No-solution,
#     "arm not ready") and not one set-point reaches the arm's topics.
#  6. The planner serving /trocar/task (~action): an actionlib client in its own process starts the
#     shipped task file, gets feedback, cancels it 1 s into Appro: result "aborted", and after
#     0.1 s no set-point but the hold pose; a task with an unknown key and one whose goal is out of
#     reach are refused with their reasons, and no set-point is sent for them.
# Usage: closed_loop_ros.sh NODE_DIR TROCAR WORKDIR PROBE CLIENT
set -uo pipefail
bin=$1 trocar=$2 work=$3 probe=$4 client=$5
rm -rf "$work"; mkdir -p "$work"
fail=0
# SIGTERM (a non-interactive shell's background jobs ignore SIGINT); SIGKILL after 10 s.
stop() {
  kill -TERM "$@" 2>/dev/null
  for _ in $(seq 1 100); do kill -0 "$@" 2>/dev/null || break; sleep 0.1; done
  kill -KILL "$@" 2>/dev/null
  for p in "$@"; do wait "$p" 2>/dev/null; done
}

# 0: bad parameters are named, with exit 2 (and nothing recorded).
bad() {  # name, expected stderr text, command...
  local name=$1 want=$2; shift 2
  timeout 30 "$@" >"$work/$name.out" 2>"$work/$name.err"; local c=$?
  if [[ $c -eq 2 ]] && grep -q -- "$want" "$work/$name.err"; then echo "ok   $name"; else echo "FAIL $name: exit $c: $(cat "$work/$name.err")"; fail=1; fi
}
bad ros_planner_bad_world '~world' "$bin/trocar_planner_node" _world:=bogus
bad ros_perception_bad_record 'its folder does not exist' "$bin/trocar_perception_node" _record:=/nonexistent/seen.bag
bad ros_endoscope_bad_width '~width' "$bin/trocar_sim_endoscope_node" _width:=8
# Private parameters stay on the parameter server between runs (a launch's `out` would be the
# next run's too): every run starts without any.
clear_params() {
  for n in trocar_planner trocar_perception trocar_sim_endoscope trocar_sim_psm trocar_setpoint_probe; do rosparam delete "/$n" >/dev/null 2>&1; done
}
clear_params

# 1 and 2: the whole task through four nodes, started by the launch file (NODE_DIR is the build
# tree's ROS package: package.xml, launch/, rviz/ beside the node binaries).
"$probe" _out:="$work/setpoints1.json" >"$work/probe1.log" 2>&1 & probe_pid=$!
ROS_PACKAGE_PATH=$bin timeout 200 roslaunch trocar trocar.launch out:="$work/run1" truth:="$work/truth1.json" task:="$bin/tasks/bladder_pushing.yaml" \
  record:="$work/seen.bag" >"$work/launch1.log" 2>&1; code=$?
stop "$probe_pid"
python3 - "$work/setpoints1.json" <<'PY' || fail=1
import json, sys
try:
    p = json.load(open(sys.argv[1]))
except Exception as e:
    print("FAIL ros_setpoints_are_shaft_poses: %s" % e); sys.exit(1)
ok = p["interpolate_cp"] > 100 and p["servo_cp"] == 0 and p["rate_hz"] >= 18 and p["max_z_angle_deg"] <= 2 and p["max_det_error"] < 1e-6
print(("ok   " if ok else "FAIL ") + "ros_setpoints_are_shaft_poses: %d interpolate_cp, %d servo_cp at %.1f Hz; z axis within %.2e deg of RCM -> tip; |det - 1| <= %.1e"
      % (p["interpolate_cp"], p["servo_cp"], p["rate_hz"], p["max_z_angle_deg"], p["max_det_error"]))
# The display: at 5 Hz over a task of about 20 s, every message with the tool; the plan drawn in
# the motion phases (the DTR's control points in Appro and Depart, the straight segment in Push).
shown = p["plan_messages"] >= 50 and p["plan_messages_with_tool"] == p["plan_messages"]
shown = shown and {"Appro", "Push", "Depart"} <= set(p["plan_states_with_path"]) and {"Idle", "Hold"} & set(p["plan_states"])
print(("ok   " if shown else "FAIL ") + "ros_plan_display: %d /trocar/plan messages (%d with the tool), states %s, a planned path in %s"
      % (p["plan_messages"], p["plan_messages_with_tool"], p["plan_states"], p["plan_states_with_path"]))
sys.exit(0 if ok and shown else 1)
PY
echo "run 1 (roslaunch): exit $code: $(grep -h '"final_state"' "$work/launch1.log") truth: $(cat "$work/truth1.json" 2>/dev/null)"
python3 - "$work/run1/metrics.json" "$code" "$work/truth1.json" <<'PY' || fail=1
import json, sys
try:
    s = json.load(open(sys.argv[1])); code = int(sys.argv[2]); t = json.load(open(sys.argv[3]))
except Exception as e:
    print("FAIL ros_nodes_reach_depart: %s" % e); sys.exit(1)
ok = (code == 0 and s["final_state"] == "Depart" and s["completed"] and s["world"] == "topics"
      and [v for i, v in enumerate(s["states_visited"]) if i == 0 or v != s["states_visited"][i - 1]] == ["Idle", "Appro", "Push", "Hold", "Release", "Depart"]
      and s["goal_error_m"] is not None and s["goal_error_m"] < 0.002
      and (t["min_clearance_instruments_m"] or -1) > 0 and (t["min_clearance_tissue_free_m"] or -1) > 0 and "Depart" in t["states_heard"])
mm = lambda v: float("nan") if v is None else 1e3 * v  # a run that never got there has none
print(("ok   " if ok else "FAIL ") + "ros_nodes_reach_depart: %s; true clearance instruments %.2f mm, tissue %.2f mm; goal error %.2f mm; deadline misses %s"
      % (s["final_state"], mm(t["min_clearance_instruments_m"]), mm(t["min_clearance_tissue_free_m"]), mm(s["goal_error_m"]), s["deadline_misses"]))
if not ok:  # the FSM's own account: every transition with its time and reason
    for tr in s.get("transitions", []):
        print("     %6.2f s %s -> %s: %s" % (tr["t_s"], tr["from"], tr["to"], tr["reason"]))
sys.exit(0 if ok else 1)
PY
if [[ -s $work/seen.bag && ! -e $work/.seen.tmp.bag ]]; then
  "$trocar" offline "$work/seen.bag" --working-width 320 --max-frames 40 --out "$work/offline" >"$work/offline.json" 2>"$work/offline.err"; ocode=$?
  if [[ $ocode -le 1 ]] && grep -q '"frames_processed":40,"frames_read":40' "$work/offline.json"; then
    echo "ok   ros_recorded_bag_reads_back_into_offline (exit $ocode)"
  else
    echo "FAIL ros_recorded_bag_reads_back_into_offline: exit $ocode: $(tail -c 300 "$work/offline.err")"; fail=1
  fi
else
  echo "FAIL ros_recorded_bag_reads_back_into_offline: the perception node wrote no $work/seen.bag"; fail=1
fi

# 3: the arm dies 6 s in (the planner's in-process world: the bridge alone is under test).
clear_params
"$bin/trocar_sim_psm_node" >"$work/psm2.log" 2>&1 & psm=$!
timeout 200 "$bin/trocar_planner_node" _world:=in_process _out:="$work/run2" >"$work/planner2.json" 2>"$work/planner2.err" & planner_pid=$!
sleep 6
kill -KILL "$psm"; wait "$psm" 2>/dev/null
wait "$planner_pid"; code=$?
echo "run 2: exit $code: $(cat "$work/planner2.json") $(tail -1 "$work/planner2.err")"
python3 - "$work/run2" "$code" <<'PY' || fail=1
import csv, math, sys
run, code = sys.argv[1], int(sys.argv[2])
tr = list(csv.DictReader(open(run + "/fsm_transitions.csv")))
ex = [r for r in csv.DictReader(open(run + "/trajectory_executed.csv")) if not math.isnan(float(r["x"]))]
last = tr[-1]
lag = float(last["t"]) - float(ex[-1]["t"])
ok = code == 1 and last["to"] == "Z-emergency" and last["reason"].startswith("arm fault") and 0 <= lag <= 0.25 + 0.05 + 0.01 + 0.1
print(("ok   " if ok else "FAIL ") + "ros_arm_killed_is_z_emergency: %s at %.2f s (%s), %.3f s after the last measured sample"
      % (last["to"], float(last["t"]), last["reason"], lag))
sys.exit(0 if ok else 1)
PY

# 4: perception dies 8 s in: the planner's world goes stale.
clear_params
"$bin/trocar_sim_psm_node" >"$work/psm3.log" 2>&1 & psm=$!
"$bin/trocar_sim_endoscope_node" >"$work/endoscope3.log" 2>&1 & endo=$!
"$bin/trocar_perception_node" >"$work/perception3.log" 2>&1 & perc=$!
timeout 200 "$bin/trocar_planner_node" _world:=topics _out:="$work/run3" >"$work/planner3.json" 2>"$work/planner3.err" & planner_pid=$!
sleep 8
kill -KILL "$perc"; wait "$perc" 2>/dev/null
wait "$planner_pid"; code=$?
stop "$endo" "$psm"
echo "run 3: exit $code: $(cat "$work/planner3.json") $(tail -1 "$work/planner3.err")"
python3 - "$work/run3" "$code" "$work/planner3.json" <<'PY' || fail=1
import csv, json, sys
run, code = sys.argv[1], int(sys.argv[2])
last = list(csv.DictReader(open(run + "/fsm_transitions.csv")))[-1]
world = json.load(open(sys.argv[3]))["world"]
ok = code == 1 and world == "topics" and last["to"] == "Z-emergency" and "perception" in last["reason"] and last["from"] in ("Appro", "Push", "Release", "Depart") and float(last["t"]) > 1
print(("ok   " if ok else "FAIL ") + "ros_perception_killed_is_z_emergency: %s at %.2f s (%s)" % (last["to"], float(last["t"]), last["reason"]))
sys.exit(0 if ok else 1)
PY
# 6: tasks handed over as actions, watched, aborted, refused.
clear_params
"$bin/trocar_sim_psm_node" >"$work/psm6.log" 2>&1 & psm=$!
"$bin/trocar_sim_endoscope_node" >"$work/endoscope6.log" 2>&1 & endo=$!
"$bin/trocar_perception_node" >"$work/perception6.log" 2>&1 & perc=$!
"$probe" _out:="$work/setpoints6.json" _csv:="$work/setpoints6.csv" >"$work/probe6.log" 2>&1 & probe_pid=$!
"$bin/trocar_planner_node" _action:=true _out:="$work/run6" >"$work/planner6.json" 2>"$work/planner6.err" & planner_pid=$!
timeout 200 "$client" _task:="$bin/tasks/bladder_pushing.yaml" _abort_in:=Appro _abort_after:=1.0 _out:="$work/client6a.json" >"$work/client6a.log" 2>&1
sleep 1
printf 'goal_m: [0.004, 0.004, 0.0194]\ngoal_normal: [0, 0, 1]\nsafe_m: [0.045, -0.03, 0.065]\nspeeed_mps: 1\n' >"$work/bad_task.yaml"
timeout 60 "$client" _task:="$work/bad_task.yaml" _out:="$work/client6b.json" >"$work/client6b.log" 2>&1
printf 'goal_m: [0.3, 0.3, -0.3]\ngoal_normal: [0, 0, 1]\nsafe_m: [0.045, -0.03, 0.065]\n' >"$work/far_task.yaml"
timeout 60 "$client" _task:="$work/far_task.yaml" _out:="$work/client6c.json" >"$work/client6c.log" 2>&1
sleep 0.5
stop "$planner_pid" "$probe_pid" "$perc" "$endo" "$psm"
python3 - "$work" <<'PY' || fail=1
import csv, json, sys
w = sys.argv[1]
try:
    a, b, c = (json.load(open("%s/client6%s.json" % (w, k))) for k in "abc")
    rows = [tuple(float(v) for v in (r["t"], r["x"], r["y"], r["z"])) for r in csv.DictReader(open(w + "/setpoints6.csv"))]
except Exception as e:
    print("FAIL ros_task_action: %s" % e); sys.exit(1)
ok = True
# The aborted task: preempted with "aborted", feedback received; after the cancel + 0.1 s only the
# hold pose (the task is over: the planner sends at most a few, all the same, and the arm stays).
after = [r for r in rows if r[0] > a["cancel_s"] + 0.1]
hold_spread = max((max(abs(r[i] - after[0][i]) for i in (1, 2, 3)) for r in after), default=0.0)
last = rows[-1][0] - a["cancel_s"] if rows else float("inf")
ok_a = (a["status"] == "PREEMPTED" and a["reason"].startswith("aborted") and a["final_state"] == "No-solution"
        and a["feedback"] > 0 and "Appro" in a["states"] and a["cancel_s"] > 0 and hold_spread < 1e-9 and 0 < last < 0.25)
print(("ok   " if ok_a else "FAIL ") + "ros_task_action_abort: %s, %s (%s); %d feedback; %d set-points during the task, the last "
      "(the hold pose) %.3f s after the cancel; %d later than 0.1 s, spread %.1e m"
      % (a["status"], a["final_state"], a["reason"], a["feedback"], len(rows), last, len(after), hold_spread))
# The refused tasks: each ended before anything moved, no set-point but the hold pose while they ran.
moved = [r for r in rows if r[0] > a["cancel_s"] + 0.1 and max(abs(r[i] - after[0][i]) for i in (1, 2, 3)) > 1e-9] if after else []
ok_b = b["status"] == "ABORTED" and "speeed_mps: unknown key" in b["reason"]
ok_c = c["status"] == "ABORTED" and c["final_state"] == "No-solution" and "unreachable goal" in c["reason"]
print(("ok   " if ok_b else "FAIL ") + "ros_task_action_bad_task_refused: %s (%s)" % (b["status"], b["reason"]))
print(("ok   " if ok_c else "FAIL ") + "ros_task_action_unreachable_refused: %s, %s (%s)" % (c["status"], c["final_state"], c["reason"]))
print(("ok   " if not moved else "FAIL ") + "ros_task_action_refused_tasks_move_nothing: %d set-points off the hold pose" % len(moved))
sys.exit(0 if ok_a and ok_b and ok_c and not moved else 1)
PY

# 5: an arm the console has not enabled, or not homed: the task is refused, nothing is sent.
for arm_state in "_state:=DISABLED" "_homed:=false"; do
  clear_params
  "$bin/trocar_sim_psm_node" "$arm_state" >"$work/psm5.log" 2>&1 & psm=$!
  "$probe" _out:="$work/setpoints5.json" >"$work/probe5.log" 2>&1 & probe_pid=$!
  timeout 100 "$bin/trocar_planner_node" _world:=in_process _out:="$work/run5" >"$work/planner5.json" 2>"$work/planner5.err"; code=$?
  sleep 0.5
  stop "$probe_pid" "$psm"
  python3 - "$work/run5" "$code" "$work/setpoints5.json" "$arm_state" <<'PY' || fail=1
import csv, json, sys
run, code, arm_state = sys.argv[1], int(sys.argv[2]), sys.argv[4]
last = list(csv.DictReader(open(run + "/fsm_transitions.csv")))[-1]
p = json.load(open(sys.argv[3]))
want = "DISABLED" if "DISABLED" in arm_state else "not homed"
ok = code == 1 and last["from"] == "Idle" and last["to"] == "No-solution" and "arm not ready" in last["reason"] and want in last["reason"] \
     and p["interpolate_cp"] + p["servo_cp"] == 0
print(("ok   " if ok else "FAIL ") + "ros_arm_not_ready_refuses_the_task (%s): %s (%s); %d set-points sent"
      % (arm_state, last["to"], last["reason"], p["interpolate_cp"] + p["servo_cp"]))
sys.exit(0 if ok else 1)
PY
done
exit $fail
