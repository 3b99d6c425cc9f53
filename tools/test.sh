#!/usr/bin/env bash
# Install, build, and run the whole test suite (ctest over every doctest
# binary). Exit status is ctest's.
set -euo pipefail
cd "$(dirname "$0")/.."
tools/setup.sh
cd build
ctest --output-on-failure -j "$(nproc 2>/dev/null || echo 2)"
