#!/usr/bin/env bash
# Installs what navd needs on Debian 12 (only what is missing; apt is not
# touched when everything is present) and builds it into build/.
# Usage: tools/setup.sh [extra cmake arguments]
set -euo pipefail
cd "$(dirname "$0")/.."

packages=(
  g++ make cmake pkg-config
  libopencv-dev libeigen3-dev libspdlog-dev doctest-dev libsystemd-dev
  libboost-dev libreaderwriterqueue-dev libvisp-dev libgsl-dev
  clang libclang-rt-14-dev
  opencv-doc visp-images-data
  libcli11-dev nlohmann-json3-dev
  # the main job scores its run (tools/demo/repeat_and_score.py)
  python3
  # the install and package test: systemd-analyze, dpkg-shlibdeps, file
  systemd dpkg-dev file
)

missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  echo "setup: installing ${missing[*]}"
  sudo_cmd=()
  [ "$(id -u)" -eq 0 ] || sudo_cmd=(sudo)
  "${sudo_cmd[@]}" env DEBIAN_FRONTEND=noninteractive apt-get update -qq
  "${sudo_cmd[@]}" env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}"
else
  echo "setup: all packages present"
fi

jobs=$(nproc 2>/dev/null || echo 2)
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release "$@" >/dev/null
cmake --build build -j "$jobs"
