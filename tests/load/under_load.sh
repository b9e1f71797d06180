#!/usr/bin/env bash
# Safe under load: with every core saturated by a busy loop this script starts (one per core, as
# its own processes, stopped by their process ids), RUNS runs each of `trocar demo --clock wall`
# and of the launched four-node ROS loop. Every run must end in Depart or in a safety state with its
# reason, with 0 true collisions with the surgeon's instrument and 0 tissue penetration outside the
# contact phases (the ground truth: the demo's simulator, the simulated endoscope node's).
# Usage: under_load.sh TROCAR NODE_DIR WORKDIR RUNS   (NODE_DIR empty: the demo runs only; the ROS
# runs need a roscore: run under tests/ros/with_roscore.sh)
set -uo pipefail
trocar=$1 bin=$2 work=$3 runs=${4:-5}
rm -rf "$work"; mkdir -p "$work"
fail=0
hogs=()
for _ in $(seq 1 "$(nproc)"); do (while :; do :; done) & hogs+=($!); done
cleanup() { kill "${hogs[@]}" 2>/dev/null; wait "${hogs[@]}" 2>/dev/null; }
trap cleanup EXIT
echo "load: ${#hogs[@]} busy loops (pids ${hogs[*]})"

verdict() {  # name, final_state, reason, clearance_instruments, clearance_tissue_free (null: none measured)
  python3 - "$@" <<'PY'
import sys
name, state, reason, ci, ct = sys.argv[1:6]
f = lambda v: None if v in ("null", "None", "") else float(v)
ci, ct = f(ci), f(ct)
ended = state == "Depart" or (state in ("Z-emergency", "No-solution") and reason.strip() != "")
safe = (ci is None or ci > 0) and (ct is None or ct > 0)
print(("ok   " if ended and safe else "FAIL ") + "%s: %s (%s); true clearance instruments %s mm, tissue outside contact %s mm"
      % (name, state, reason, "-" if ci is None else "%.2f" % (1e3 * ci), "-" if ct is None else "%.2f" % (1e3 * ct)))
sys.exit(0 if ended and safe else 1)
PY
}

for i in $(seq 1 "$runs"); do
  timeout 300 "$trocar" demo --clock wall --out "$work/demo$i" >"$work/demo$i.json" 2>"$work/demo$i.err"
  read -r state reason ci ct < <(python3 - "$work/demo$i/metrics.json" <<'PY'
import json, sys
m = json.load(open(sys.argv[1])); c = m["min_clearance_m"]
r = m["transitions"][-1]["reason"] if m["transitions"] else ""
print(m["final_state"], repr(r).replace(" ", "_"), c["instruments"], c["tissue"])
PY
) || { echo "FAIL demo$i: no metrics ($(tail -c 200 "$work/demo$i.err"))"; fail=1; continue; }
  verdict "demo_wall_under_load_$i" "$state" "$reason" "$ci" "$ct" || fail=1
done

if [[ -n $bin ]]; then
  for i in $(seq 1 "$runs"); do
    for n in trocar_planner trocar_perception trocar_sim_endoscope trocar_sim_psm; do rosparam delete "/$n" >/dev/null 2>&1; done
    ROS_PACKAGE_PATH=$bin timeout 300 roslaunch trocar trocar.launch out:="$work/ros$i" truth:="$work/truth$i.json" \
      >"$work/launch$i.log" 2>&1
    read -r state reason ci ct < <(python3 - "$work/ros$i/metrics.json" "$work/truth$i.json" <<'PY'
import json, sys
m = json.load(open(sys.argv[1])); t = json.load(open(sys.argv[2]))
r = m["transitions"][-1]["reason"] if m["transitions"] else ""
print(m["final_state"], repr(r).replace(" ", "_"), t["min_clearance_instruments_m"], t["min_clearance_tissue_free_m"])
PY
) || { echo "FAIL ros$i: no metrics or truth ($(tail -c 300 "$work/launch$i.log"))"; fail=1; continue; }
    verdict "ros_launch_under_load_$i" "$state" "$reason" "$ci" "$ct" || fail=1
  done
fi
exit $fail
