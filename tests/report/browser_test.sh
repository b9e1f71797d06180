#!/usr/bin/env bash
# The reports open in a real browser (Debian's chromium, headless, its own process): a short
# `trocar demo` and a `trocar dtr` run write report.html + report_data.js; each page must draw
# every chart it has a canvas for, none empty, with no script error. Then the check must fail on
# a report whose data file was removed (the test of the test).
#   browser_test.sh TROCAR WORKDIR [CHROMIUM]
set -uo pipefail
trocar=$1 work=$2 chromium=${3:-chromium}
src=$(cd "$(dirname "$0")/../.." && pwd)
rm -rf "$work" && mkdir -p "$work"
fail=0

# check_page PAGE: 0 when the page drew all its charts without a script error; prints why not.
check_page() {
  local page=$1 dom canvases drawn
  # --virtual-time-budget lets the page's scripts run to completion before the DOM is dumped.
  dom=$(timeout 90 "$chromium" --headless --no-sandbox --disable-gpu --no-first-run --user-data-dir="$work/profile" \
        --virtual-time-budget=10000 --dump-dom "file://$page" 2>"$work/chromium.log")
  canvases=$(grep -o '<canvas id="chart-' "$page" | wc -l)
  drawn=$(grep -o 'data-charts-drawn="[0-9]*"' <<<"$dom" | grep -o '[0-9]*')
  if grep -q 'data-js-error=' <<<"$dom"; then
    echo "  $page: script error: $(grep -o 'data-js-error="[^"]*"' <<<"$dom")"
    return 1
  fi
  if [[ "$drawn" != "$canvases" ]]; then
    echo "  $page: ${drawn:-no} charts drawn of $canvases"
    return 1
  fi
  local empty
  empty=$(grep -o 'data-charts-empty="[^"]*"' <<<"$dom" | sed 's/.*="\(.*\)"/\1/')
  if [[ -n "$empty" ]]; then
    echo "  $page: empty charts: $empty"
    return 1
  fi
  echo "  $page: $drawn charts drawn, no script error"
  return 0
}

"$trocar" demo --out "$work/demo" --max-duration 3 >/dev/null 2>"$work/demo.log"  # exit 1: not completed in 3 s
"$trocar" dtr "$src/tests/data/dtr/appro.json" --out "$work/dtr" >/dev/null 2>"$work/dtr.log" || {
  echo "dtr failed: $(cat "$work/dtr.log")"; fail=1; }
for page in "$work/demo/report.html" "$work/dtr/report.html"; do
  [[ -f $page ]] || { echo "  $page: not written"; fail=1; continue; }
  check_page "$page" || fail=1
done

# The check itself: a report without its data file must fail it.
cp -r "$work/demo" "$work/demo_nodata" && rm "$work/demo_nodata/report_data.js"
if check_page "$work/demo_nodata/report.html"; then
  echo "  the check passed a report whose data file was removed"
  fail=1
else
  echo "  (expected) the check fails a report whose data file was removed"
fi
((fail == 0)) && echo "browser test: passed"
exit $fail
