#!/usr/bin/env bash
# Build src/sprbm_interfaces with plain cmake against the ROS 2 wheels in the venv (no colcon,
# no apt): generated libraries land in .venv/lib, the Python package in site-packages.
set -euo pipefail
top=$(cd "$(dirname "$0")/.." && pwd)
venv="$top/.venv"
build="$top/build/sprbm_interfaces"
source "$top/tools/wheels_env.sh"
mkdir -p "$build"
cmake -S "$top/src/sprbm_interfaces" -B "$build" \
  -DCMAKE_PREFIX_PATH="$venv" -DCMAKE_INSTALL_PREFIX="$venv" \
  -DPython3_EXECUTABLE="$py" -DBUILD_TESTING=OFF \
  -DCMAKE_PROJECT_INCLUDE="$strip_includes" \
  -DCMAKE_BUILD_TYPE=Release > "$build/configure.log" 2>&1 || { tail -30 "$build/configure.log"; exit 1; }
cmake --build "$build" -j 2 > "$build/build.log" 2>&1 || { tail -30 "$build/build.log"; exit 1; }
cmake --install "$build" > "$build/install.log" 2>&1 || { tail -30 "$build/install.log"; exit 1; }
echo "sprbm_interfaces built into $venv"
