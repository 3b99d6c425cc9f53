#!/usr/bin/env bash
# The main job: install, build, and run navd. Until the simulator and
# navigation exist, navd runs dry (synthetic camera, no robot) for a few
# seconds and prints its loop statistics.
# Usage: tools/demo.sh [seconds]
set -euo pipefail
cd "$(dirname "$0")/.."
tools/setup.sh
exec build/bin/navd --config systemd/navd.yaml --duration "${1:-5}"
