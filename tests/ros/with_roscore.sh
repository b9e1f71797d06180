#!/usr/bin/env bash
# Runs a command against a real roscore of its own on loopback (a free port, its own ROS_HOME and
# log dir), and stops the roscore afterwards whatever the command did. Usage: with_roscore.sh CMD...
set -uo pipefail
port=$(( 20000 + RANDOM % 20000 ))
home=$(mktemp -d)
export ROS_HOME=$home ROS_LOG_DIR=$home/log ROS_MASTER_URI=http://127.0.0.1:$port ROS_IP=127.0.0.1
roscore -p "$port" >"$home/roscore.log" 2>&1 &
core=$!
cleanup() { kill -INT "$core" 2>/dev/null; sleep 0.5; kill -KILL "$core" 2>/dev/null; pkill -KILL -f "rosmaster.*$port" 2>/dev/null; rm -rf "$home"; }
trap cleanup EXIT
for _ in $(seq 1 100); do
  python3 -c "import xmlrpc.client,sys; xmlrpc.client.ServerProxy('$ROS_MASTER_URI').getPid('/t')" >/dev/null 2>&1 && break
  sleep 0.1
done
"$@"
