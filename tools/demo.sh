#!/usr/bin/env bash
# The main job: install, build, then run navd against nomad-sim (a simulated
# Nomad 200 in the straight-corridor world: the robot on a pty, the turret
# camera as a rendered frame stream). An operator's teleop drive through
# navctl moves the robot at 0.3 m/s; navd's status is shown while it drives
# and after, then navd's loop, camera and link statistics and the distance
# the simulator's ground truth says the robot covered. Teaching and repeating
# routes are not built yet.
# Usage: tools/demo.sh [seconds] [world file]
set -euo pipefail
cd "$(dirname "$0")/.."
tools/setup.sh
seconds="${1:-5}"
world="${2:-tools/nomad-sim/worlds/corridor.yaml}"
run=/tmp/navd-demo
mkdir -p "$run"
rm -f "$run/robot.pty" "$run/camera.sock" "$run/map.navmap"
build/bin/nomad-sim --baud 38400 --link "$run/robot.pty" --world "$world" --camera-socket "$run/camera.sock" \
  --truth "$run/truth.jsonl" > "$run/nomad-sim.out" 2> "$run/nomad-sim.log" &
sim=$!
trap 'kill $sim 2>/dev/null; wait $sim 2>/dev/null || true' EXIT
for _ in $(seq 50); do [ -S "$run/camera.sock" ] && [ -e "$run/robot.pty" ] && break; sleep 0.1; done
build/bin/navd --config tools/demo/navd-sim.yaml --duration "$seconds" &
navd=$!
navctl=(build/bin/navctl --socket "$run/control.sock")
for _ in $(seq 100); do "${navctl[@]}" --json status 2>/dev/null | grep -q '"link_up":true' && break; sleep 0.1; done
drive_s=$(awk -v s="$seconds" 'BEGIN { d = s - 2; print (d < 1 ? 1 : d) }')
echo "== navctl drive --trans 0.3 --steer 0 --turret 0 --for $drive_s =="
"${navctl[@]}" drive --trans 0.3 --steer 0 --turret 0 --for "$drive_s" || true
echo "== navctl status =="
"${navctl[@]}" status || true
wait $navd
python3 - "$run/truth.jsonl" <<'PY'
import json, math, sys
pts = []
for line in open(sys.argv[1]):
    try:
        j = json.loads(line)
    except ValueError:
        continue
    pts.append((j["x"], j["y"]))
d = sum(math.dist(a, b) for a, b in zip(pts, pts[1:]))
print(f"ground truth: the robot covered {d:.2f} m, now at x {pts[-1][0]:.2f} m, y {pts[-1][1]:.2f} m")
PY
echo "nomad-sim: $(head -n 1 "$run/nomad-sim.out"), world $world; log $run/nomad-sim.log, ground truth $run/truth.jsonl"
