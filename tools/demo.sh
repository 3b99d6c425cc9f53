#!/usr/bin/env bash
# The main job: install, build, then run navd against nomad-sim (the
# simulated Nomad 200 on a pty) for a few seconds and print navd's loop and
# link statistics. Until the simulated camera and navigation land, the camera
# is synthetic and the navigator holds the robot still.
# Usage: tools/demo.sh [seconds]
set -euo pipefail
cd "$(dirname "$0")/.."
tools/setup.sh
seconds="${1:-5}"
mkdir -p /tmp/navd-demo
build/bin/nomad-sim --baud 38400 --link /tmp/navd-demo/robot.pty --truth /tmp/navd-demo/truth.jsonl \
  > /tmp/navd-demo/nomad-sim.out 2> /tmp/navd-demo/nomad-sim.log &
sim=$!
trap 'kill $sim 2>/dev/null; wait $sim 2>/dev/null || true' EXIT
for _ in $(seq 50); do [ -e /tmp/navd-demo/robot.pty ] && break; sleep 0.1; done
build/bin/navd --config tools/demo/navd-sim.yaml --duration "$seconds"
echo "nomad-sim: $(head -n 1 /tmp/navd-demo/nomad-sim.out); ground truth in /tmp/navd-demo/truth.jsonl"
