#!/usr/bin/env bash
# Runs `trocar depthmap-regress` on the committed suite (must pass), then on a copy whose plane and
# plane_tool goldens are swapped (must fail those two scenes and exit non-zero).
set -u
trocar=$1 suite=$2 work=$3
rm -rf "$work"; mkdir -p "$work"
if ! "$trocar" depthmap-regress --suite "$suite" --out "$work/out" | tee "$work/pass.txt"; then
  echo "FAIL: the committed suite does not pass"; exit 1
fi
grep -Eq '^[6-7] passed, 0 failed' "$work/pass.txt" || { echo "FAIL: expected every scene to pass (geb079 may skip without the shared data)"; exit 1; }
ls "$work/out"/*.diff.tiff >/dev/null || { echo "FAIL: no difference images"; exit 1; }
cp -r "$suite" "$work/swapped"
# geb079's scene refers to the shared data relative to the suite: keep it there by dropping it.
rm "$work/swapped"/geb079.*
mv "$work/swapped/plane.golden.tiff" "$work/swapped/tmp.tiff"
mv "$work/swapped/plane_tool.golden.tiff" "$work/swapped/plane.golden.tiff"
mv "$work/swapped/tmp.tiff" "$work/swapped/plane_tool.golden.tiff"
"$trocar" depthmap-regress --suite "$work/swapped" --out "$work/out2" | tee "$work/fail.txt"
code=${PIPESTATUS[0]}
[[ $code -ne 0 ]] || { echo "FAIL: a swapped golden passed"; exit 1; }
[[ $(grep -c '^FAIL' "$work/fail.txt") -eq 2 ]] || { echo "FAIL: expected exactly 2 failing scenes"; exit 1; }
echo "regress: ok"
