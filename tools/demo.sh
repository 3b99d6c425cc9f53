#!/usr/bin/env bash
# The main job: install, build, then run navd against nomad-sim (a simulated
# Nomad 200 in the straight-corridor world: the robot on a pty, the turret
# camera as a rendered frame stream) for a few seconds, and print navd's loop,
# camera and link statistics. Until the trackers and navigation land, the
# navigator holds the robot still.
# Usage: tools/demo.sh [seconds] [world file]
set -euo pipefail
cd "$(dirname "$0")/.."
tools/setup.sh
seconds="${1:-5}"
world="${2:-tools/nomad-sim/worlds/corridor.yaml}"
run=/tmp/navd-demo
mkdir -p "$run"
rm -f "$run/robot.pty" "$run/camera.sock"
build/bin/nomad-sim --baud 38400 --link "$run/robot.pty" --world "$world" --camera-socket "$run/camera.sock" \
  --truth "$run/truth.jsonl" > "$run/nomad-sim.out" 2> "$run/nomad-sim.log" &
sim=$!
trap 'kill $sim 2>/dev/null; wait $sim 2>/dev/null || true' EXIT
for _ in $(seq 50); do [ -S "$run/camera.sock" ] && [ -e "$run/robot.pty" ] && break; sleep 0.1; done
build/bin/navd --config tools/demo/navd-sim.yaml --duration "$seconds"
echo "nomad-sim: $(head -n 1 "$run/nomad-sim.out"), world $world; log $run/nomad-sim.log, ground truth $run/truth.jsonl"
