#!/usr/bin/env bash
# Replays every reproduction of ../shared/bad-inputs/INDEX.md (issue 22) against `trocar`: each bad
# input ends in exit 2 (bad input: the file, key or option named) or exit 1 (an I/O failure), within
# a time and memory bound, and leaves nothing in its output path. The small inputs are copied into
# tests/data/bad_inputs (their dVRK paths made relative to that folder); the large ones (deep
# arrays, corrupted octrees, a truncated image, recordings) are made here from the shared data.
# Usage: bad_inputs_test.sh TROCAR SHARED_DATA_DIR BAD_INPUTS_DIR   (run from the project root)
set -u
trocar=$(realpath "$1")
S=$(realpath "$2")
B=$(realpath "$3")
SC=$S/scared_ds1_kf1
GEB=$S/octomap/geb079.bt
fail=0
W=$(mktemp -d)
cleanup() {
  [[ -n ${mnt:-} ]] && umount "$mnt" 2>/dev/null
  rm -rf "$W"
}
trap cleanup EXIT

# expect NAME CODE PATTERN -- ARGS...: exit CODE, stderr matching PATTERN, within 120 s and 4 GiB.
expect() {
  local name=$1 want=$2 pattern=$3
  shift 4
  local code err
  err=$( (ulimit -v 4194304; timeout 120 "$trocar" "$@" 2>&1 >/dev/null) ); code=$?
  if [[ $code -ne $want ]]; then
    echo "FAIL $name: exit $code, want $want: $(tail -c 400 <<<"$err")"; fail=1
  elif ! grep -Eq -- "$pattern" <<<"$err"; then
    echo "FAIL $name: stderr does not match /$pattern/: $(tail -c 400 <<<"$err")"; fail=1
  else
    echo "ok   $name"
  fi
}
# nothing_at NAME PATH...: none of the paths exists (a failed command left no output behind).
nothing_at() {
  local name=$1; shift
  for p in "$@"; do
    if [[ -e $p ]]; then echo "FAIL $name: $p left behind"; fail=1; return; fi
  done
  echo "ok   $name"
}
check() {  # check NAME CONDITION-COMMAND...
  local name=$1; shift
  if "$@"; then echo "ok   $name"; else echo "FAIL $name"; fail=1; fi
}

# ---- the large inputs, made from the shared data ----
python3 - "$W" "$GEB" <<'PY'
import sys
w, geb = sys.argv[1], sys.argv[2]
n = 100000
open(f"{w}/modulate_deep_rcm.json", "w").write('{"rcm":' + '[' * n + '0' + ']' * n +
                                                ',"tip":[0,0,0.1],"desired_tip_velocity":[0,0,0]}')
open(f"{w}/capsules_deep.json", "w").write('[{"a":' + '[' * n + '0' + ']' * n + ',"b":[0,0,0.1],"radius":0.01}]')
data = open(geb, "rb").read()
head, sep, body = data.partition(b"\ndata\n")
def mutate(name, key, value):
    lines = [l if not l.startswith(key + b" ") else key + b" " + value for l in head.split(b"\n")]
    open(f"{w}/{name}", "wb").write(b"\n".join(lines) + sep + body)
mutate("geb079_size0.bt", b"size", b"0")
mutate("geb079_id_bogus.bt", b"id", b"Bogus")
mutate("geb079_res1e300.bt", b"res", b"1e300")
PY
head -c 1225486 "$SC/Left_Image.png" >"$W/trunc_mid.png"
"$trocar" sim render --frames 12 --out "$W/rec12" >/dev/null 2>&1 || { echo "FAIL setup: sim render"; exit 1; }

# ---- crashes and hangs ----
expect modulate_deep_array 2 'modulate_deep_rcm.json: .*nested deeper than 64' -- modulate "$W/modulate_deep_rcm.json"
expect depthmap_deep_capsules 2 'capsules_deep.json: .*nested deeper than 64' -- \
  depthmap --map "$GEB" --rcm 0,0,1 --axis 0,0,-1 --capsules "$W/capsules_deep.json" --out "$W/dm1/m.tiff"
nothing_at depthmap_deep_capsules_wrote_nothing "$W/dm1"
expect depthmap_rcm_1e308 2 'rcm_W = \[1e\+308 .*must be finite, within 1e5 m' -- depthmap --map "$GEB" --rcm 1e308,0,1 --axis 0,0,-1 --out "$W/dm2/m.tiff"
nothing_at depthmap_rcm_1e308_wrote_nothing "$W/dm2"
for v in nan 1e308; do
  expect sim_render_light_power_$v 2 "scenario_light_power_$v.yaml: .*light_power" -- \
    sim render "$B/scenario_light_power_$v.yaml" --frames 1 --out "$W/sim_lp_$v"
  nothing_at sim_render_light_power_${v}_wrote_nothing "$W/sim_lp_$v"
  expect demo_light_power_$v 2 "scenario_light_power_$v.yaml: .*light_power" -- \
    demo "$B/scenario_light_power_$v.yaml" --out "$W/demo_lp_$v"
  nothing_at demo_light_power_${v}_wrote_nothing "$W/demo_lp_$v"
done
expect depth_calib_cx_1e6 2 'calib_cx_1e6.json: .*principal point' -- \
  depth --left "$SC/Left_Image.png" --right "$SC/Right_Image.png" --calib "$B/calib_cx_1e6.json" --out "$W/d1/d.tiff"
expect depth_calib_distortion_huge 2 'calib_D1_huge.json: .*D1' -- \
  depth --left "$SC/Left_Image.png" --right "$SC/Right_Image.png" --calib "$B/calib_D1_huge.json" --out "$W/d2/d.tiff"
expect depth_min_depth_1e-6 2 'min.depth' -- \
  depth --left "$SC/Left_Image.png" --right "$SC/Right_Image.png" --calib "$SC/calib_ds1_kf1_test_calib.json" \
  --min-depth 1e-6 --out "$W/d3/d.tiff"
nothing_at depth_bad_inputs_wrote_nothing "$W/d1" "$W/d2" "$W/d3"
expect dtr_dt_1e-7 2 'dtr_dt_1e-7.json: dt' -- dtr "$B/dtr_dt_1e-7.json" --out "$W/dtr1"
expect modulate_dev_zero 2 '/dev/zero' -- modulate /dev/zero
expect dtr_dev_zero 2 '/dev/zero' -- dtr /dev/zero --out "$W/dtr2"
nothing_at dtr_bad_inputs_wrote_nothing "$W/dtr1" "$W/dtr2"

# ---- silent wrong success and half-written outputs ----
if mnt=$(mktemp -d) && mount -t tmpfs -o size=600k tmpfs "$mnt" 2>/dev/null; then
  dd if=/dev/zero of="$mnt/filler" bs=1k 2>/dev/null
  expect calibrate_disk_full 1 'c.yaml: cannot write' -- \
    calibrate --list "$S/opencv_stereo_calib/stereo_calib.xml" --out "$mnt/c.yaml"
  nothing_at calibrate_disk_full_wrote_nothing "$mnt/c.yaml" "$mnt/.c.tmp.yaml"
  rm -f "$mnt/filler"
  expect sim_render_disk_full 1 'cannot write' -- sim render --frames 5 --out "$mnt/sim"
  nothing_at sim_render_disk_full_wrote_nothing "$mnt/sim" "$mnt/.sim.tmp"
  dd if=/dev/zero of="$mnt/filler" bs=1k 2>/dev/null
  expect dtr_disk_full 1 'cannot write' -- dtr tests/data/dtr/appro.json --out "$mnt/dtr"
  nothing_at dtr_disk_full_wrote_nothing "$mnt/dtr"
  umount "$mnt"; rmdir "$mnt"; mnt=
else
  echo "FAIL disk_full: cannot mount a small tmpfs (the test runs as root, as CI does)"; fail=1
fi
cp "$SC/Left_Image.png" "$W/X.png"; cp "$SC/calib_ds1_kf1_test_calib.json" "$W/X.json"
sums=$(md5sum "$W/X.png" "$W/X.json")
expect depth_clobbers_input 2 'X.png|X.json' -- \
  depth --left "$W/X.png" --right "$SC/Right_Image.png" --calib "$W/X.json" --out "$W/X.tiff"
check depth_clobbers_input_inputs_untouched test "$(md5sum "$W/X.png" "$W/X.json")" == "$sums"
# Found by cli.property: calibrate's --out may not be its image list or one of its images.
cp -r "$S/opencv_stereo_calib" "$W/cal"; sums=$(md5sum "$W/cal/stereo_calib.xml")
expect calibrate_out_is_its_list 2 'would overwrite the input .*stereo_calib.xml \(--list\)' -- \
  calibrate --list "$W/cal/stereo_calib.xml" --out "$W/cal/stereo_calib.xml"
check calibrate_out_is_its_list_untouched test "$(md5sum "$W/cal/stereo_calib.xml")" == "$sums"
# An output folder that is a file, an output file that is a folder: refused before the run.
echo keep > "$W/a_file"
expect regress_out_is_a_file 2 'a_file: exists and is not a folder' -- depthmap-regress --out "$W/a_file"
expect demo_out_is_a_file 2 'a_file: exists and is not a folder' -- demo --out "$W/a_file" --max-duration 0.3
check out_file_untouched test "$(cat "$W/a_file")" == keep
expect depth_out_is_a_folder 2 'cal: is a folder' -- depth --left "$SC/Left_Image.png" --right "$SC/Right_Image.png" \
  --calib "$SC/calib_ds1_kf1_test_calib.json" --out "$W/cal"
mkdir "$W/seg"
expect segment_sequence_partial 2 'trunc_mid.png: unreadable or truncated' -- \
  segment --left "$SC/Left_Image.png" "$W/trunc_mid.png" --right "$SC/Right_Image.png" "$SC/Right_Image.png" \
  --calib "$SC/calib_ds1_kf1_test_calib.json" --out "$W/seg/s.png"
check segment_sequence_partial_wrote_nothing test -z "$(ls -A "$W/seg")"

# offline: a frame of another size is skipped and named, not the end of the run midway.
cp -r "$W/rec12" "$W/rec_mis"; cp "$SC/Left_Image.png" "$W/rec_mis/frames/000008_left.png"
expect offline_size_mismatch_midway 0 '' -- offline "$W/rec_mis" --working-width 320 --out "$W/off_mis"
check offline_size_mismatch_names_the_frame grep -q '000008_left.png: left image is 1280x1024' "$W/off_mis/metrics.json"
check offline_size_mismatch_processes_the_rest grep -q '"frames_processed": *11' "$W/off_mis/metrics.json"
# offline: a checkpoint map cut in half is refused by its size and checksum, naming it.
"$trocar" offline "$W/rec12" --working-width 320 --out "$W/off_ck" >/dev/null 2>&1
map=$(ls "$W"/off_ck/state/map_*.ot)
size=$(stat -c %s "$map"); head -c $((size / 2)) "$map" >"$map.t"; mv "$map.t" "$map"
expect offline_truncated_checkpoint_map 2 'map_[0-9]+\.ot: .* bytes, .*checkpoint.json recorded .*rerun with --restart' -- \
  offline "$W/rec12" --working-width 320 --out "$W/off_ck"
expect offline_truncated_checkpoint_restart 0 '' -- offline "$W/rec12" --working-width 320 --out "$W/off_ck" --restart
# offline: a folder of pairs stamped at 1 Hz is processed frame by frame.
mkdir -p "$W/pairs/left" "$W/pairs/right"; cp "$W/rec12/calibration.yaml" "$W/pairs/"
for i in $(seq -w 0 11); do
  cp "$W/rec12/frames/0000${i}_left.png" "$W/pairs/left/f$i.png"; cp "$W/rec12/frames/0000${i}_right.png" "$W/pairs/right/f$i.png"
done
expect offline_pair_folder_1hz 0 '' -- offline "$W/pairs" --working-width 320 --out "$W/off_pairs"
check offline_pair_folder_1hz_every_frame grep -q '"frames_processed": *12' "$W/off_pairs/metrics.json"

expect dtr_17_obstacles 2 'dtr_17_obstacles.json: obstacles' -- dtr "$B/dtr_17_obstacles.json" --out "$W/dtr3"
expect dtr_duration_1e9 2 'dtr_duration_1e9.json: duration' -- dtr "$B/dtr_duration_1e9.json" --out "$W/dtr4"
expect dtr_start_1e308 2 'dtr_start_1e308.json: start' -- dtr "$B/dtr_start_1e308.json" --out "$W/dtr5"
expect dtr_description_list 2 'dtr_description_list.json: description: expected a string' -- \
  dtr "$B/dtr_description_list.json" --out "$W/dtr6"
nothing_at dtr_refusals_wrote_nothing "$W/dtr3" "$W/dtr4" "$W/dtr5" "$W/dtr6"
expect modulate_obstacle_rcm_1e308 2 'modulate_obstacle_rcm_1e308_min.json: obstacles\[0\]\.rcm' -- \
  modulate "$B/modulate_obstacle_rcm_1e308_min.json"
expect sim_render_trocar_inf 2 'scenario_trocar_inf.yaml: .*trocar_m' -- \
  sim render "$B/scenario_trocar_inf.yaml" --frames 1 --out "$W/sim1"
expect sim_render_wall_bumps_nan 2 'scenario_wall_bumps_nan.yaml: wall.bumps_m' -- \
  sim render "$B/scenario_wall_bumps_nan.yaml" --frames 1 --out "$W/sim2"
expect sim_render_start_nan 2 '--start' -- sim render --frames 2 --start nan --out "$W/sim3"
expect sim_render_duplicate_key 2 'scenario_duplicate_fps.yaml: fps: .*given twice' -- \
  sim render "$B/scenario_duplicate_fps.yaml" --frames 1 --out "$W/sim4"
expect sim_render_arm_is_tool_file 2 'joints.*(tool file)' -- \
  sim render "$B/scenario_psm_arm_is_tool_file.yaml" --frames 1 --out "$W/sim5"
expect sim_render_insertion_revolute 2 'dvrk_arm_insertion_revolute.json: DH.joints\[2\].type: expected prismatic' -- \
  sim render "$B/scenario_psm_insertion_revolute.yaml" --frames 1 --out "$W/sim6"
nothing_at sim_render_refusals_wrote_nothing "$W/sim1" "$W/sim2" "$W/sim3" "$W/sim4" "$W/sim5" "$W/sim6"
# A recording whose stamps are not numbers (what `sim render --start nan` used to write).
cp -r "$W/rec12" "$W/rec_nan"
python3 - "$W/rec_nan/sequence.json" <<'PY'
import json, sys
p = sys.argv[1]; d = json.load(open(p))
for f in d["frames"]: f["stamp_s"] = None
json.dump(d, open(p, "w"))
PY
expect offline_stamp_null 2 'no readable frame .*the first: .*stamp_s' -- offline "$W/rec_nan" --working-width 320 --out "$W/off_nan"
expect online_duration_nan 2 'online_duration_nan.yaml: .*duration_s' -- online --config "$B/online_duration_nan.yaml"
for v in -1 nan; do
  expect demo_max_duration_$v 2 '--max-duration' -- demo --max-duration $v --out "$W/demo_md"
done
nothing_at demo_max_duration_wrote_nothing "$W/demo_md"
for v in size0 id_bogus res1e300; do
  expect depthmap_bt_$v 2 "geb079_$v.bt" -- depthmap --map "$W/geb079_$v.bt" --rcm 0,0,1 --axis 0,0,-1 --out "$W/dm3/m.tiff"
done
nothing_at depthmap_bt_wrote_nothing "$W/dm3"

# ---- exit 1 instead of 2, or no name ----
expect modulate_1e999 2 'modulate_1e999.json: .*1e999' -- modulate "$B/modulate_1e999.json"
expect modulate_dt_zero 2 'modulate_dt_zero_min.json: dt: must be in' -- modulate "$B/modulate_dt_zero_min.json"
expect sim_render_bad_arm 2 'dvrk_arm_joint_type_array.json: DH.joints\[1\]\.type: expected a string' -- \
  sim render "$B/scenario_psm_bad_arm.yaml" --frames 1 --out "$W/sim7"
expect demo_hold_s_negative 2 'scenario_hold_s_negative.yaml: task.hold_s' -- demo "$B/scenario_hold_s_negative.yaml" --out "$W/demo_h"
expect sim_render_width_2e9 2 'scenario_width_2e9.yaml: .*endoscope.width' -- \
  sim render "$B/scenario_width_2e9.yaml" --frames 1 --out "$W/sim8"
expect depthmap_n_theta_huge 2 'n_theta = 1000000000: must be in \[1, 65536\]' -- depthmap --map "$GEB" --rcm 0,0,1 --axis 0,0,-1 --n-theta 1000000000 --out "$W/dm4/m.tiff"
expect depthmap_repeat_zero 2 '--repeat: 0: must be a finite number in \[1, ' -- depthmap --map "$GEB" --rcm 0,0,1 --axis 0,0,-1 --repeat 0 --out "$W/dm5/m.tiff"
expect sim_render_frames_zero 2 '--frames: 0: must be a finite number in \[1, ' -- sim render --frames 0 --out "$W/sim9"
nothing_at exit_code_cases_wrote_nothing "$W/sim7" "$W/sim8" "$W/sim9" "$W/demo_h" "$W/dm4" "$W/dm5"

# ---- the other shared inputs: accepted where they are valid, refused where not ----
expect modulate_only_capsule_is_valid 0 '' -- modulate "$B/modulate_only_capsule.json"
expect modulate_dt_zero_full 2 'modulate_dt_zero.json: dt: must be in' -- modulate "$B/modulate_dt_zero.json"
expect modulate_obstacle_rcm_1e308_full 2 'modulate_obstacle_rcm_1e308.json: obstacles\[0\]\.rcm' -- \
  modulate "$B/modulate_obstacle_rcm_1e308.json"
expect dtr_start_direction_zero_means_none 0 '' -- dtr "$B/dtr_start_direction_zero.json" --out "$W/dtr7"

exit $fail
