#!/usr/bin/env bash
# The closed loop through ROS (run under with_roscore.sh): trocar_sim_psm_node behind the dVRK's
# CRTK topics, trocar_planner_node driving it on the wall clock through the bladder-pushing task.
#  1. The task ends in Depart with clearance > 0 to the instrument and the tissue, goal error < 2 mm.
#  2. The arm node is killed mid-task: the planner ends in Z-emergency ("arm fault"), within the
#     bridge's timeout (0.25 s) plus one FSM step of the last measured sample it had.
# Usage: closed_loop_ros.sh SIM_PSM_NODE PLANNER_NODE WORKDIR
set -uo pipefail
sim_node=$1 planner=$2 work=$3
rm -rf "$work"; mkdir -p "$work"
fail=0

"$sim_node" >"$work/sim1.log" 2>&1 & sim=$!
timeout 180 "$planner" _out:="$work/run1" >"$work/planner1.json" 2>"$work/planner1.err"; code=$?
kill "$sim" 2>/dev/null; wait "$sim" 2>/dev/null
echo "run 1: exit $code: $(cat "$work/planner1.json")"
python3 - "$work/planner1.json" "$code" <<'PY' || fail=1
import json, sys
s = json.load(open(sys.argv[1])); code = int(sys.argv[2])
ok = (code == 0 and s["final_state"] == "Depart" and s["states_visited"] == ["Appro", "Push", "Hold", "Release", "Depart"]
      and s["min_clearance_instruments_m"] > 0 and s["min_clearance_tissue_m"] > 0 and s["goal_error_m"] < 0.002)
print(("ok   " if ok else "FAIL ") + "ros_closed_loop_reaches_depart")
sys.exit(0 if ok else 1)
PY

"$sim_node" >"$work/sim2.log" 2>&1 & sim=$!
timeout 180 "$planner" _out:="$work/run2" >"$work/planner2.json" 2>"$work/planner2.err" & planner_pid=$!
sleep 6
kill -KILL "$sim"; wait "$sim" 2>/dev/null
wait "$planner_pid"; code=$?
echo "run 2: exit $code: $(cat "$work/planner2.json") $(cat "$work/planner2.err" | tail -1)"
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
exit $fail
