#!/usr/bin/env bash
# The main job: install, build, then teach and repeat a route in the
# simulator. nomad-sim is the Nomad 200 in the building_loop world (the robot
# on a pty, the turret camera as a rendered frame stream, a ground-truth log)
# and also the person guiding it: through navd's control socket it teaches
# navd the 31 m `west_loop` route in real time (teach start, teleop drive,
# MARK at the four places, an answer to navd's proposal that the loop has come
# back to its start, teach stop); the 59 m `loop` cannot be taught and
# repeated in 3 minutes (one lap is 116 s at the Nomad 200's top speed).
# Then `navctl repeat --to` each place in turn along the loop; each arrival is scored from ground truth against the mark's true
# pose (position in cm, turret heading in degrees). Writes
# build/demo/report.json, build/demo/trajectories.png (walls, taught and
# repeated paths) and build/demo/contact_sheet.png (the map's key scenes).
# Exit 0 when every place was reached within 2 cm and 0.5 degrees (issue
# 10's target); each goal's error is from ground truth, a missed one is
# reported missed with where it came to rest.
# Usage: tools/demo.sh
# NAVD_DEMO_BUILD=DIR uses an existing build in DIR instead of running
# tools/setup.sh (the report then goes to DIR/demo).
set -euo pipefail
cd "$(dirname "$0")/.."
build="${NAVD_DEMO_BUILD:-build}"
[ -n "${NAVD_DEMO_BUILD:-}" ] || tools/setup.sh
bin="$build/bin"
world=tools/nomad-sim/worlds/building_loop.yaml
route=west_loop
run=/tmp/navd-demo   # the paths tools/demo/navd-sim.yaml names
out="$build/demo"
started=$(date +%s)

for b in nomad-sim navd navctl navmap; do
  [ -x "$bin/$b" ] || { echo "demo: $bin/$b is missing (build first: tools/setup.sh)" >&2; exit 2; }
done
command -v python3 >/dev/null || { echo "demo: python3 is needed to score the run" >&2; exit 2; }
if [ -S "$run/control.sock" ] && "$bin/navctl" --socket "$run/control.sock" status >/dev/null 2>&1; then
  echo "demo: a navd is already running on $run/control.sock (another demo?); stop it first" >&2
  exit 2
fi
rm -rf "$run" "$out"
mkdir -p "$run" "$out"

pids=()
cleanup() {
  for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
  for p in "${pids[@]}"; do wait "$p" 2>/dev/null || true; done
}
trap cleanup EXIT
trap 'exit 130' INT TERM
fail() {
  echo "demo: $*" >&2
  echo "demo: logs: $run/nomad-sim.log, $run/navd.log" >&2
  exit 1
}

echo "== nomad-sim: world $world, the guide teaches route '$route' through navd's control socket"
"$bin/nomad-sim" --baud 38400 --link "$run/robot.pty" --world "$world" --camera-socket "$run/camera.sock" \
  --fps 15 --truth "$run/truth.jsonl" --route "$route" --operate "$run/control.sock" --marks-out "$run/marks.jsonl" \
  > "$run/nomad-sim.out" 2> "$run/nomad-sim.log" &
sim=$!
pids+=("$sim")
for _ in $(seq 100); do [ -S "$run/camera.sock" ] && [ -e "$run/robot.pty" ] && break; sleep 0.1; done
[ -S "$run/camera.sock" ] && [ -e "$run/robot.pty" ] || fail "nomad-sim did not come up: $(tail -n 3 "$run/nomad-sim.log")"
"$bin/navd" --config tools/demo/navd-sim.yaml > "$run/navd.out" 2> "$run/navd.log" &
navd=$!
pids+=("$navd")

# Teaching: follow the guide's marks and junction answers as they happen
# (checked 5 times a second: the repeats start as soon as teaching ends).
shown=0
for _ in $(seq 3000); do
  grep -q '^taught:' "$run/nomad-sim.out" && break
  kill -0 "$sim" 2>/dev/null || fail "the guide stopped: $(grep -m1 'FAILED' "$run/nomad-sim.log" || tail -n 3 "$run/nomad-sim.log")"
  kill -0 "$navd" 2>/dev/null || fail "navd exited: $(tail -n 3 "$run/navd.log")"
  mapfile -t events < <(grep -E 'operator: .*(marked|junction proposed|navd: )' "$run/nomad-sim.log" || true)
  for ((i = shown; i < ${#events[@]}; ++i)); do echo "${events[i]#nomad-sim: operator: }"; done
  shown=${#events[@]}
  sleep 0.2
done
grep -q '^taught:' "$run/nomad-sim.out" || fail "teaching did not finish within 10 minutes"
mapfile -t events < <(grep -E 'operator: .*(marked|junction proposed|navd: )' "$run/nomad-sim.log" || true)
for ((i = shown; i < ${#events[@]}; ++i)); do echo "${events[i]#nomad-sim: operator: }"; done
echo "== $(grep '^taught:' "$run/nomad-sim.out")"

echo "== repeat to each place"
set +e
python3 tools/demo/repeat_and_score.py "$bin" "$run" "$out" "$world"
scored=$?
set -e
echo "== $(( $(date +%s) - started )) s; logs: $run/nomad-sim.log, $run/navd.log; truth $run/truth.jsonl"
exit "$scored"
