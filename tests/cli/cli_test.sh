#!/usr/bin/env bash
# Checks the behaviour of the `trocar` command line: --help, --version, unknown subcommands and
# bad arguments (exit 2 with a clear message on stderr).
set -u
trocar=$1
data=$2
fail=0
check() {  # check NAME EXPECTED_CODE PATTERN STREAM -- ARGS...
  local name=$1 want=$2 pattern=$3 stream=$4
  shift 5
  local out err code
  out=$("$trocar" "$@" 2>/tmp/trocar_cli_err.$$); code=$?
  err=$(cat /tmp/trocar_cli_err.$$); rm -f /tmp/trocar_cli_err.$$
  local text=$out; [[ $stream == stderr ]] && text=$err
  if [[ $code -ne $want ]]; then
    echo "FAIL $name: exit $code, want $want (stdout: $out | stderr: $err)"; fail=1
  elif ! grep -Eq -- "$pattern" <<<"$text"; then
    echo "FAIL $name: $stream does not match /$pattern/: $text"; fail=1
  else
    echo "ok   $name"
  fi
}
check help 0 'Usage: .*trocar' stdout -- --help
check help_lists_subcommands 0 'info' stdout -- --help
check version 0 '^trocar [0-9]+\.[0-9]+\.[0-9]+$' stdout -- --version
check info_json 0 '^\{"version":"[0-9.]+",' stdout -- info
check no_subcommand 2 'subcommand is required' stderr --
check unknown_subcommand 2 'frobnicate' stderr -- frobnicate
check unknown_option 2 '--no-such-flag' stderr -- --no-such-flag
check unknown_sub_option 2 '--bogus' stderr -- info --bogus
# trocar modulate (input format: docs/modulate.md)
check modulate_ok 0 '"status":"ok"' stdout -- modulate "$data/modulate/instrument_crossing.json"
check modulate_reports_gamma 0 '"gamma":[0-9.]+' stdout -- modulate "$data/modulate/instrument_crossing.json"
check modulate_missing_file 2 'nope.json: cannot open' stderr -- modulate "$data/nope.json"
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
echo '{"rcm":[0,0,0],"tip":[0,0,0.1]}' >"$tmp/missing.json"
check modulate_missing_key 2 'missing.json: desired_tip_velocity: missing' stderr -- modulate "$tmp/missing.json"
echo '{"rcm":[0,0,0],"tip":[0,0,0.1],"desired_tip_velocity":[0,0,0],"obstacles":[{"a":[0,0,0],"raduis":1}]}' >"$tmp/typo.json"
check modulate_unknown_key 2 'obstacles\[0\]\.raduis: unknown key' stderr -- modulate "$tmp/typo.json"
echo '{"rcm":[0,0,0],"tip":[0,0,0.1],"desired_tip_velocity":[0,"x",0]}' >"$tmp/type.json"
check modulate_wrong_type 2 'desired_tip_velocity\[1\]: expected a number' stderr -- modulate "$tmp/type.json"
echo '{"rcm":[0,0,0],"tip":[0,0,0.1],"desired_tip_velocity":[0,0,0],"params":{"rho":0}}' >"$tmp/param.json"
check modulate_bad_param 2 'param.json: params: DsParams.reactivity_rho = 0: must be > 0' stderr -- modulate "$tmp/param.json"
echo '{"rcm":[0,0,0],"tip":[0,0,0],"desired_tip_velocity":[0,0,0]}' >"$tmp/rcm.json"
check modulate_tip_at_rcm 2 '"status":"invalid_input"' stdout -- modulate "$tmp/rcm.json"
check modulate_tip_at_rcm_says_why 2 'rcm.json: the DS step refused its input' stderr -- modulate "$tmp/rcm.json"
# Bad inputs found by fuzzing (../shared/bad-inputs, issue 22): refused with the file and key named.
echo '{"rcm":[0,0,0],"tip":[0.01,0,0.1],"desired_tip_velocity":[0.03,0.005,0],"dt":0}' >"$tmp/dt0.json"
check modulate_dt_zero 2 'dt0.json: dt: must be in \(0, 1\] s' stderr -- modulate "$tmp/dt0.json"
echo '{"rcm":[0,0,0],"tip":[0.01,0,0.1],"desired_tip_velocity":[0,0,0],"obstacles":[{"rcm":[1e308,0,0],"tip":[0,0,0.05],"radius":0.004}]}' >"$tmp/far.json"
check modulate_rcm_1e308 2 'far.json: obstacles\[0\]\.rcm: norm .* exceeds 10' stderr -- modulate "$tmp/far.json"
python3 -c "import sys; n=100000; sys.stdout.write('{\"rcm\":' + '['*n + '0' + ']'*n + '}')" >"$tmp/deep.json"
check modulate_deep_nesting 2 'deep.json: nested deeper than 64 levels' stderr -- modulate "$tmp/deep.json"
# trocar dtr on the Appro scene (docs/dtr.md)
dtr_out=$tmp/dtr
check dtr_ok 0 '"min_clearance":0\.00[2-9]' stdout -- dtr "$data/dtr/appro.json" --out "$dtr_out"
for f in cps.csv tool.csv spline.csv summary.json report.html report_data.js; do
  if [[ -s $dtr_out/$f ]]; then echo "ok   dtr_wrote_$f"; else echo "FAIL dtr_wrote_$f"; fail=1; fi
done
echo '{"rcm":[0,0,0],"start":[0,0,0.1],"goal":{"position":[0,0,0.1],"arrival_direction":[0,0,1]}}' >"$tmp/same.json"
check dtr_start_is_goal 2 'cannot plan' stderr -- dtr "$tmp/same.json" --out "$tmp/dtr_bad"
echo '{"rcm":[0,0,0],"start":[0,0,0.08],"goal":{"position":[0,0,0.1],"arrival_direction":[0,0,1]},"obstacles":[{"type":"blob"}]}' >"$tmp/type.json"
check dtr_bad_obstacle 2 'obstacles\[0\]\.type: unknown obstacle type' stderr -- dtr "$tmp/type.json" --out "$tmp/dtr_bad"
# The shared bad inputs' dtr cases (issue 22): refused, naming the key, instead of exit 0 with NaN
# tips, invalid steps or a negative step count; a device is not read until memory runs out.
python3 - "$tmp" <<'PY'
import json, sys
base = {"rcm": [0, 0, 0], "start": [0, 0, 0.08], "goal": {"position": [0, 0.02, 0.1], "arrival_direction": [0, 0, 1]}}
def put(name, **kw):
    d = json.loads(json.dumps(base)); d.update(kw)
    json.dump(d, open(f"{sys.argv[1]}/{name}.json", "w"))
put("obs17", obstacles=[{"type": "capsule", "a": [0.05, 0, 0.05], "b": [0.05, 0.01, 0.05], "radius": 0.004}] * 17)
put("dur1e9", duration=1e9)
put("dt1e-7", dt=1e-7)
put("start1e308", start=[1e308, 0, 0])
PY
check dtr_17_obstacles 2 'obs17.json: obstacles: has 17 obstacles; the planner takes at most 16' stderr -- dtr "$tmp/obs17.json" --out "$tmp/dtr_bad"
check dtr_duration_1e9 2 'dur1e9.json: duration: must be in \(0, 600\] s' stderr -- dtr "$tmp/dur1e9.json" --out "$tmp/dtr_bad"
check dtr_dt_1e-7 2 'dt1e-7.json: dt: must be in \[0.0001, 1\] s' stderr -- dtr "$tmp/dt1e-7.json" --out "$tmp/dtr_bad"
check dtr_start_1e308 2 'start1e308.json: start: norm .* exceeds 10' stderr -- dtr "$tmp/start1e308.json" --out "$tmp/dtr_bad"
# Option values: NaN and out-of-range numbers are refused readably (CLI11's PositiveNumber let NaN
# through and printed its range as 309 digits).
check sim_render_start_nan 2 '--start: nan: must be a finite number in \[0, 1e\+06\]' stderr -- sim render --frames 2 --start nan --out "$tmp/render_nan"
[[ ! -e $tmp/render_nan ]] && echo "ok   sim_render_nan_wrote_nothing" || { echo "FAIL sim render wrote output for --start nan"; fail=1; }
check demo_latency_nan 2 '--latency: nan: must be a finite number in \[0, 10\]' stderr -- demo --latency nan --out "$tmp/demo_nan"
check sim_render_frames_zero 2 '--frames: 0: must be a finite number in \[1, 1e\+07\]' stderr -- sim render --frames 0 --out "$tmp/render_0"
check dtr_dev_zero 2 '/dev/zero: larger than 64 MiB' stderr -- dtr /dev/zero --out "$tmp/dtr_bad"
check modulate_dev_zero 2 "/dev/zero: larger than 64 MiB" stderr -- modulate /dev/zero
[[ ! -e $tmp/dtr_bad ]] && echo "ok   dtr_no_output_on_bad_input" || { echo "FAIL dtr wrote output on bad input"; fail=1; }

# trocar depthmap on the real OctoMap geb079.bt (shared data; skipped when absent)
geb=$data/../../../shared/data/octomap/geb079.bt
[[ -n ${TROCAR_SHARED_DATA:-} ]] && geb=$TROCAR_SHARED_DATA/octomap/geb079.bt
if [[ -f $geb ]]; then
  out=$tmp/dm
  mkdir -p "$out"
  check depthmap_ok 0 '"raycast_ms":[0-9.]+' stdout -- depthmap --map "$geb" --rcm 0,0,1 --axis 0,0,-1 \
    --n-theta 45 --n-phi 90 --r-max 30 --out "$out/map.tiff" --stats --repeat 2
  for f in map.tiff map.json map.png; do
    if [[ -s $out/$f ]]; then echo "ok   depthmap_wrote_$f"; else echo "FAIL depthmap_wrote_$f"; fail=1; fi
  done
  for key in rcm R theta_max n_theta n_phi r_tool r_max map_resolution source; do
    if grep -q "\"$key\"" "$out/map.json"; then echo "ok   sidecar_$key"; else echo "FAIL sidecar_$key"; fail=1; fi
  done
  if ls -A "$out" | grep -q tmp; then echo "FAIL depthmap left temporary files"; fail=1; fi
  check depthmap_missing_map 2 'nope.bt: cannot open' stderr -- depthmap --map "$tmp/nope.bt" \
    --rcm 0,0,1 --axis 0,0,-1 --out "$out/bad1.tiff"
  echo garbage >"$tmp/corrupt.bt"
  check depthmap_corrupt_map 2 'corrupt.bt: not a (readable )?binary OctoMap' stderr -- depthmap --map "$tmp/corrupt.bt" \
    --rcm 0,0,1 --axis 0,0,-1 --out "$out/bad2.tiff"
  check depthmap_rcm_occupied 2 'inside an occupied voxel' stderr -- depthmap --map "$geb" \
    --rcm 2.2,-3.08,-0.12 --axis 0,0,-1 --out "$out/bad3.tiff"
  check depthmap_zero_axis 2 'DepthMapSpec.axis_W = \[0 0 0\]: must be finite and non-zero' stderr -- depthmap --map "$geb" \
    --rcm 0,0,1 --axis 0,0,0 --out "$out/bad4.tiff"
  check depthmap_rcm_1e308 2 'DepthMapSpec.rcm_W = .*must be finite, within 1e5 m' stderr -- depthmap --map "$geb" \
    --rcm 1e308,0,1 --axis 0,0,-1 --out "$out/far.tiff"
  check depthmap_repeat_zero 2 '--repeat: 0: must be a finite number in \[1, 1e\+06\]' stderr -- depthmap --map "$geb" \
    --rcm 0,0,1 --axis 0,0,-1 --repeat 0 --out "$out/r0.tiff"
  check depthmap_zero_cells 2 'DepthMapSpec.n_phi = 0: must be in' stderr -- depthmap --map "$geb" \
    --rcm 0,0,1 --axis 0,0,-1 --n-phi 0 --out "$out/bad5.tiff"
  if ls "$out" | grep -q bad; then echo "FAIL depthmap left output behind on bad input"; fail=1
  else echo "ok   depthmap_no_output_on_bad_input"; fi
else
  echo "skip depthmap: $geb not found"
fi
# trocar depth / segment / calibrate on the shared SCARED pair and OpenCV chessboards.
scared=${TROCAR_SHARED_DATA:-}/scared_ds1_kf1
boards=${TROCAR_SHARED_DATA:-}/opencv_stereo_calib
if [[ -f $scared/Left_Image.png ]]; then
  L=$scared/Left_Image.png; R=$scared/Right_Image.png; C=$scared/calib_ds1_kf1_test_calib.json
  pout=$tmp/perception; mkdir -p "$pout"
  check depth_ok 0 '"residual_before_px":0\.[0-4]' stdout -- depth --left "$L" --right "$R" --calib "$C" --out "$pout/d.tiff"
  for f in d.tiff d.ply d.png d.json; do
    [[ -s $pout/$f ]] && echo "ok   depth_wrote_$f" || { echo "FAIL depth did not write $f"; fail=1; }
  done
  check segment_ok 0 '"instruments":\[' stdout -- segment --left "$L" --right "$R" --calib "$C" --out "$pout/s.png"
  check segment_sequence 0 '^\{"rcm_estimates":\[' stdout -- segment --left "$L" "$L" --right "$R" "$R" --calib "$C" --out "$pout/seq.png"
  [[ -s $pout/seq_000001.png ]] && echo "ok   segment_sequence_frames" || { echo "FAIL segment did not write seq_000001.png"; fail=1; }
  check segment_count_mismatch 2 '--left has 2 images but --right has 1' stderr -- segment --left "$L" "$L" --right "$R" --calib "$C" --out "$pout/bad6.png"
  # An output beside an input of the same name would overwrite it (shared bad input depth_clobbers_input).
  cp "$L" "$pout/X.png"; cp "$C" "$pout/X.json"; sum_before=$(md5sum "$pout/X.png" "$pout/X.json")
  check depth_refuses_to_clobber_inputs 2 'X.png: would overwrite the input .*X.png \(--left\)' stderr -- depth --left "$pout/X.png" --right "$R" --calib "$pout/X.json" --out "$pout/X.tiff"
  [[ $(md5sum "$pout/X.png" "$pout/X.json") == "$sum_before" ]] && echo "ok   depth_inputs_untouched" || { echo "FAIL depth changed its inputs"; fail=1; }
  check segment_refuses_to_clobber_inputs 2 'X.json: would overwrite the input .*X.json \(--calib\)' stderr -- segment --left "$L" --right "$R" --calib "$pout/X.json" --out "$pout/X.png"
  check depth_missing_image 2 'nope.png: image not found' stderr -- depth --left "$pout/nope.png" --right "$R" --calib "$C" --out "$pout/bad1.tiff"
  head -c 5000 "$L" >"$pout/truncated.png"
  check depth_truncated_image 2 'truncated.png: unreadable or truncated' stderr -- depth --left "$pout/truncated.png" --right "$R" --calib "$C" --out "$pout/bad2.tiff"
  grep -v '"T"' "$C" | sed 's/"R": {/"T_removed": 1, "R": {/' >"$pout/no_t.json"
  python3 - "$C" "$pout/no_t.json" <<'PY' 2>/dev/null || sed '/"T": {/,/}/d' "$C" >"$pout/no_t.json"
import json, sys
d = json.load(open(sys.argv[1])); d.pop("T"); json.dump(d, open(sys.argv[2], "w"))
PY
  check depth_calib_missing_key 2 'no_t.json: T: missing' stderr -- depth --left "$L" --right "$R" --calib "$pout/no_t.json" --out "$pout/bad3.tiff"
  check depth_wrong_size 2 'is for 1280x1024 images' stderr -- depth --left "$boards/left01.jpg" --right "$boards/right01.jpg" --calib "$C" --out "$pout/bad4.tiff"
  check depth_mismatched_pair 2 'left01.jpg is 640x480 but .*Right_Image.png is 1280x1024' stderr -- depth --left "$boards/left01.jpg" --right "$R" --calib "$C" --out "$pout/bad5.tiff"
  if ls "$pout" | grep -q '^bad'; then echo "FAIL depth left output behind on bad input"; fail=1
  else echo "ok   depth_no_output_on_bad_input"; fi
else
  echo "skip depth: $scared not found"
fi
if [[ -f $boards/stereo_calib.xml ]]; then
  check calibrate_rms_under_half_pixel 0 '"rms_px":0\.[0-4]' stdout -- calibrate --list "$boards/stereo_calib.xml" --out "$tmp/cal.yaml"
  check calibrate_output_reads_back 0 '"residual_before_px"' stdout -- depth --left "$boards/left01.jpg" --right "$boards/right01.jpg" --calib "$tmp/cal.yaml" --min-depth 0.2 --max-depth 2 --out "$tmp/board_depth.tiff"
  echo '<?xml version="1.0"?><opencv_storage><imagelist>"left01.jpg"</imagelist></opencv_storage>' >"$tmp/odd.xml"
  check calibrate_odd_list 2 'odd.xml: imagelist: expected left/right pairs' stderr -- calibrate --list "$tmp/odd.xml" --out "$tmp/cal2.yaml"
else
  echo "skip calibrate: $boards not found"
fi
# trocar sim: the built-in scenario, a scenario file, bad scenarios.
check sim_render_default 0 '"frames":2' stdout -- sim render --frames 2 --out "$tmp/sim"
[[ -s $tmp/sim/sequence.json && -s $tmp/sim/scenario.yaml && -s $tmp/sim/frames/000001_labels.png ]] \
  && echo "ok   sim_wrote_recording" || { echo "FAIL sim did not write the recording"; fail=1; }
check sim_render_file 0 '"scenario":"bladder_pushing"' stdout -- sim render "$(dirname "$data")/../datasets/scenarios/bladder_pushing.yaml" --frames 1 --out "$tmp/sim2"
check sim_scenario_prints_yaml 0 '^name: bladder_pushing' stdout -- sim scenario
printf 'name: x\nfsp: 20\n' >"$tmp/bad_scenario.yaml"
check sim_bad_key 2 'bad_scenario.yaml: fsp: unknown key' stderr -- sim render "$tmp/bad_scenario.yaml" --frames 1 --out "$tmp/sim3"
check sim_missing_file 2 'nope.yaml: cannot open' stderr -- sim render "$tmp/nope.yaml" --frames 1 --out "$tmp/sim4"
check sim_needs_a_verb 2 'subcommand is required' stderr -- sim
# trocar demo: one second of the closed loop writes every output (the task is not over: exit 1).
check demo_short 1 'did not complete: final state Appro' stderr -- demo --max-duration 1 --out "$tmp/demo"
for f in metrics.json report.html trajectory_planned.csv trajectory_executed.csv frames.csv fsm_transitions.csv \
         tissue_map.bt depth_map.tiff depth_map.png report_data.js; do
  [[ -s $tmp/demo/$f ]] || { echo "FAIL demo did not write $f"; fail=1; }
done
grep -q '"states_visited"' "$tmp/demo/metrics.json" && echo "ok   demo_metrics" || { echo "FAIL demo metrics"; fail=1; }
check demo_bad_clock 2 'clock' stderr -- demo --clock sundial --out "$tmp/demo2"
check demo_missing_arm 2 'nope.json' stderr -- demo --arm "$tmp/nope.json" --out "$tmp/demo3"
[[ ! -e $tmp/demo3 ]] && echo "ok   demo_bad_input_writes_nothing" || { echo "FAIL demo left $tmp/demo3"; fail=1; }
# Task files: the shipped one runs; a bad one is exit 2 naming the file and the key, nothing written.
check demo_task_file 1 'did not complete: final state' stderr -- demo --task "$data/../../datasets/tasks/bladder_pushing.yaml" --max-duration 0.6 --out "$tmp/demo4"
printf 'goal_m: [0.01, 0.02, 0.1]\ngoal_normal: [0, 0, -1]\nsafe_m: [0, 0, 0.05]\npush_depth_m: 0.06\n' >"$tmp/bad_task.yaml"
check demo_bad_task_file 2 'bad_task.yaml: push_depth_m: must be in' stderr -- demo --task "$tmp/bad_task.yaml" --out "$tmp/demo5"
[[ ! -e $tmp/demo5 ]] && echo "ok   demo_bad_task_writes_nothing" || { echo "FAIL demo left $tmp/demo5"; fail=1; }
# Run lengths out of range are refused, not ignored (shared bad-inputs: -1, NaN).
check demo_negative_max_duration 2 'max-duration' stderr -- demo --max-duration -1 --out "$tmp/demo7"
check demo_nan_max_duration 2 'max-duration' stderr -- demo --max-duration nan --out "$tmp/demo7"
[[ ! -e $tmp/demo7 ]] && echo "ok   demo_bad_duration_writes_nothing" || { echo "FAIL demo left $tmp/demo7"; fail=1; }
check demo_task_unknown_instrument 2 "commanded_instrument 'nobody' is not an instrument" stderr -- demo --task <(printf 'commanded_instrument: nobody\ngoal_m: [0.01, 0.02, 0.1]\ngoal_normal: [0, 0, -1]\nsafe_m: [0, 0, 0.05]\n') --out "$tmp/demo6"
# trocar offline: the SCARED keyframe (one frame, a task derived from it) and a rendered recording;
# an interrupted run resumes from its checkpoint and ends with the same trajectories.
frame_files="depth.tiff labels.png frame.json tissue_map.bt rcm_depth_map.tiff rcm_depth_map.png"
run_files="metrics.json report.html trajectory_planned.csv trajectory_executed.csv frames.csv fsm_transitions.csv
           tissue_map.bt depth_map.tiff report_data.js run.json state/checkpoint.json"
if [[ -f $scared/Left_Image.png ]]; then
  check offline_scared 0 '"frames_processed":1,' stdout -- offline "$scared" --calib "$scared/calib_ds1_kf1_test_calib.json" --out "$tmp/off_scared"
  for f in $run_files frames/000000/overlay.png; do [[ -s $tmp/off_scared/$f ]] || { echo "FAIL offline_scared did not write $f"; fail=1; }; done
  for f in $frame_files; do [[ -s $tmp/off_scared/frames/000000/$f ]] || { echo "FAIL offline_scared did not write frames/000000/$f"; fail=1; }; done
fi
check offline_recording 0 '"frames":12' stdout -- sim render --frames 12 --out "$tmp/rec"
check offline_full 0 '"frames_processed":12,"frames_read":12,"frames_resumed":0' stdout -- offline "$tmp/rec" --working-width 320 --out "$tmp/off_a"
for f in $run_files; do [[ -s $tmp/off_a/$f ]] || { echo "FAIL offline_full did not write $f"; fail=1; }; done
for i in 000000 000005 000011; do
  for f in $frame_files; do [[ -s $tmp/off_a/frames/$i/$f ]] || { echo "FAIL offline_full did not write frames/$i/$f"; fail=1; }; done
done
check offline_rerun_redoes_nothing 0 '"frames_processed":0,"frames_read":12,"frames_resumed":12' stdout -- offline "$tmp/rec" --working-width 320 --out "$tmp/off_a"
"$trocar" offline "$tmp/rec" --working-width 320 --out "$tmp/off_b" >/dev/null 2>&1 &
pid=$!
for _ in $(seq 1 600); do [[ -d $tmp/off_b/frames/000004 ]] && break; sleep 0.05; done
kill -9 $pid 2>/dev/null; wait $pid 2>/dev/null
check offline_resumed 0 '"frames_resumed":([4-9]|1[0-2]),' stdout -- offline "$tmp/rec" --working-width 320 --out "$tmp/off_b"
for f in trajectory_planned.csv trajectory_executed.csv fsm_transitions.csv tissue_map.bt frames/000011/rcm_depth_map.tiff; do
  cmp -s "$tmp/off_a/$f" "$tmp/off_b/$f" && echo "ok   offline_resumed_same_$f" || { echo "FAIL offline resumed run differs in $f"; fail=1; }
done
check offline_other_options 2 'working_width = 320, not 256.*--restart' stderr -- offline "$tmp/rec" --working-width 256 --out "$tmp/off_b"
printf '{"last_frame": "three"}' > "$tmp/off_a/state/checkpoint.json"
check offline_corrupt_checkpoint 2 'checkpoint.json: last_frame: expected a number.*--restart' stderr -- offline "$tmp/rec" --working-width 320 --out "$tmp/off_a"
check offline_missing 2 'nope' stderr -- offline "$tmp/nope" --out "$tmp/off_c"
check offline_bad_arm 2 'nope.json' stderr -- offline "$tmp/rec" --arm "$tmp/nope.json" --out "$tmp/off_d"
[[ ! -e $tmp/off_c && ! -e $tmp/off_d ]] && echo "ok   offline_bad_input_writes_nothing" || { echo "FAIL offline left output for bad input"; fail=1; }
# ROS bags (issue 9): the recording as a bag of raw and of compressed stereo images with their
# CameraInfo, read back by `trocar offline`; without the ROS component both say so.
if "$trocar" info | grep -q '"ros":true'; then
  check to_bag_raw 0 '"frames": 12' stdout -- to-bag "$tmp/rec" "$tmp/rec.bag"
  check to_bag_compressed 0 '"frames": 12' stdout -- to-bag "$tmp/rec" "$tmp/rec_c.bag" --compressed
  check offline_bag 0 '"completed":true.*"frames_processed":12,"frames_read":12' stdout -- offline "$tmp/rec.bag" --working-width 320 --out "$tmp/off_bag"
  check offline_bag_compressed 0 '"frames_processed":12,"frames_read":12' stdout -- offline "$tmp/rec_c.bag" --working-width 320 --max-frames 12 --out "$tmp/off_bag_c"
  for f in $run_files; do [[ -s $tmp/off_bag/$f ]] || { echo "FAIL offline_bag did not write $f"; fail=1; }; done
  check offline_output_bag 0 '"bag":\{"executed":[1-9][0-9]*,"file":"[^"]*outputs.bag","frames":12,"planned":[1-9]' stdout -- offline "$tmp/rec.bag" --working-width 320 --out "$tmp/off_bag" --bag
  [[ -s $tmp/off_bag/outputs.bag && ! -e $tmp/off_bag/.outputs.tmp.bag ]] && echo "ok   offline_output_bag_written" || { echo "FAIL offline --bag wrote no outputs.bag"; fail=1; }
  check offline_bag_topic 2 '/nope.*is not in the bag' stderr -- offline "$tmp/rec.bag" --left-topic /nope --out "$tmp/off_bag_x"
  check to_bag_bad_sequence 2 'nope' stderr -- to-bag "$tmp/nope" "$tmp/nope.bag"
  [[ ! -e $tmp/off_bag_x && ! -e $tmp/nope.bag ]] && echo "ok   bag_bad_input_writes_nothing" || { echo "FAIL bag bad input left output"; fail=1; }
else
  check to_bag_without_ros 2 'without its ROS component' stderr -- to-bag "$tmp/rec" "$tmp/rec.bag"
  check offline_bag_without_ros 2 'without its ROS component' stderr -- offline "$tmp/rec" --out "$tmp/off_nobag" --bag
fi
# trocar online: the simulated source for 2 s of wall clock (the task is not over: exit 1, outputs
# written); a replayed recording that ends goes dark: stale perception -> Z-emergency; bad configs.
mkdir -p "$tmp/online"
printf 'source: {kind: simulated}\nduration_s: 2\nout: sim_out\n' > "$tmp/online/sim.yaml"
check online_simulated 1 'did not complete: final state' stderr -- online --config "$tmp/online/sim.yaml"
for f in metrics.json report.html trajectory_executed.csv; do
  [[ -s $tmp/online/sim_out/$f ]] || { echo "FAIL online_simulated did not write $f"; fail=1; }
done
grep -q '"clock":"wall"' <(tr -d ' \n' < "$tmp/online/sim_out/metrics.json") && echo "ok   online_wall_clock" || { echo "FAIL online metrics clock"; fail=1; }
printf 'source: {kind: replay, sequence: %s}\nduration_s: 4\n' "$tmp/rec" > "$tmp/online/replay.yaml"
check online_replay_goes_dark 1 'Z-emergency \(.*perception' stderr -- online --config "$tmp/online/replay.yaml" --out "$tmp/online/replay_out"
[[ -s $tmp/online/replay_out/fsm_transitions.csv ]] && echo "ok   online_replay_outputs" || { echo "FAIL online replay outputs"; fail=1; }
# online replays every sequence offline reads: a ROS bag too (where trocar has its ROS component).
if [[ -s $tmp/rec.bag ]]; then
  printf 'source: {kind: replay, sequence: %s}\nduration_s: 4\n' "$tmp/rec.bag" > "$tmp/online/replay_bag.yaml"
  check online_replay_bag 1 'Z-emergency \(.*perception' stderr -- online --config "$tmp/online/replay_bag.yaml" --out "$tmp/online/replay_bag_out"
  python3 -c "import json,sys; m=json.load(open(sys.argv[1])); sys.exit(0 if m['source']=='replay' and m['frames']>=5 else 1)" \
    "$tmp/online/replay_bag_out/metrics.json" && echo "ok   online_replay_bag_perceived" || { echo "FAIL online replay of a bag perceived too few frames"; fail=1; }
fi
for d in .nan .inf -1 0; do
  printf 'source: {kind: simulated}\nduration_s: %s\nout: %s\n' "$d" "$tmp/online/dur_out" > "$tmp/online/dur.yaml"
  check "online_duration_$d" 2 'dur.yaml: duration_s: (expected a finite number|.*must be in \[0.01, 86400\] s)' stderr -- online --config "$tmp/online/dur.yaml"
done
[[ ! -e $tmp/online/dur_out ]] && echo "ok   online_bad_duration_writes_nothing" || { echo "FAIL online left $tmp/online/dur_out"; fail=1; }
printf 'source: {kind: replay}\n' > "$tmp/online/bad1.yaml"
check online_replay_needs_sequence 2 'source.sequence: missing' stderr -- online --config "$tmp/online/bad1.yaml"
printf 'source: {kind: webcam}\n' > "$tmp/online/bad2.yaml"
check online_bad_kind 2 "source.kind: 'webcam' is not" stderr -- online --config "$tmp/online/bad2.yaml"
printf 'source: {kind: simulated}\nspeeed: 2\n' > "$tmp/online/bad3.yaml"
check online_unknown_key 2 'speeed: unknown key' stderr -- online --config "$tmp/online/bad3.yaml"
printf 'source: {kind: live, device: "97", calibration: %s}\nout: %s\n' "$tmp/rec/calibration.yaml" "$tmp/online/live_out" > "$tmp/online/live.yaml"
check online_live_no_camera 2 'camera 97: cannot open' stderr -- online --config "$tmp/online/live.yaml"
[[ ! -e $tmp/online/live_out ]] && echo "ok   online_bad_input_writes_nothing" || { echo "FAIL online left output for bad input"; fail=1; }
check online_missing_config 2 'nope.yaml: cannot open' stderr -- online --config "$tmp/online/nope.yaml"
exit $fail
