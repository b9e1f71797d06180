#!/usr/bin/env bash
# Installs the build tree BUILD into a fresh temporary prefix, then configures, builds and runs a
# downstream project that uses find_package(trocar CONFIG REQUIRED).
set -euo pipefail
build=$1 downstream=$2 cmake=$3 work=$4
rm -rf "$work"; mkdir -p "$work"
"$cmake" --install "$build" --prefix "$work/prefix" >"$work/install.log"
"$cmake" -S "$downstream" -B "$work/build" -DCMAKE_PREFIX_PATH="$work/prefix" -DCMAKE_BUILD_TYPE=Release >"$work/configure.log"
"$cmake" --build "$work/build" >"$work/build.log"
"$work/build/downstream"
test -x "$work/prefix/bin/trocar" && "$work/prefix/bin/trocar" --version
