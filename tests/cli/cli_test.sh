#!/usr/bin/env bash
# Checks the behaviour of the `trocar` command line: --help, --version, unknown subcommands and
# bad arguments (exit 2 with a clear message on stderr).
set -u
trocar=$1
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
exit $fail
