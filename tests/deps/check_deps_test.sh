#!/usr/bin/env bash
# scripts/check-deps must reject its broken fixture (trocar_beta includes trocar/alpha/ without
# linking trocar_alpha) naming the file and the missing library, and accept gamma's source, which
# links alpha itself. The real tree is checked by scripts/test before ctest.
set -euo pipefail
check=$1 fixture=$2 work=$3
rm -rf "$work" && mkdir -p "$work"
cmake -S "$fixture" -B "$work/build" >/dev/null
set +e
out=$("$check" "$work/build" 2>&1)
rc=$?
set -e
echo "$out"
[[ $rc -eq 1 ]] || { echo "FAIL: exit $rc on the broken fixture, expected 1"; exit 1; }
grep -q 'beta/src/beta.cpp: includes trocar/alpha/alpha.hpp but target trocar_beta does not link trocar_alpha' <<<"$out" \
  || { echo "FAIL: the violation is not named"; exit 1; }
if grep -q 'gamma.cpp' <<<"$out"; then echo "FAIL: gamma links alpha and was blamed"; exit 1; fi
grep -q '1 violations' <<<"$out" || { echo "FAIL: expected exactly one violation"; exit 1; }
echo "PASS"
