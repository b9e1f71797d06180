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
check modulate_bad_param 2 'reactivity_rho=0' stderr -- modulate "$tmp/param.json"
echo '{"rcm":[0,0,0],"tip":[0,0,0],"desired_tip_velocity":[0,0,0]}' >"$tmp/rcm.json"
check modulate_tip_at_rcm 2 '"status":"invalid_input"' stdout -- modulate "$tmp/rcm.json"
exit $fail
