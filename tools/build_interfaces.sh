#!/usr/bin/env bash
# Build src/sprbm_interfaces (and tools/vendor/tf2_msgs where the wheels have no tf2_msgs) with
# plain cmake against the ROS 2 wheels in the venv (no colcon, no apt): generated libraries land
# in .venv/lib, the Python packages in site-packages. Only what Python uses: the C type supports
# and the Python bindings (SPRBM_INTERFACES_PYTHON_ONLY; the colcon workspace builds the C++ ones too).
set -euo pipefail
top=$(cd "$(dirname "$0")/.." && pwd)
venv="$top/.venv"
source "$top/tools/wheels_env.sh"
build_pkg() {   # name source-folder
  local build="$top/build/$1"
  mkdir -p "$build"
  cmake -S "$2" -B "$build" \
    -DCMAKE_PREFIX_PATH="$venv" -DCMAKE_INSTALL_PREFIX="$venv" \
    -DPython3_EXECUTABLE="$py" -DBUILD_TESTING=OFF -DSPRBM_INTERFACES_PYTHON_ONLY=ON \
    -DCMAKE_PROJECT_INCLUDE="$strip_includes" \
    -DCMAKE_BUILD_TYPE=Release > "$build/configure.log" 2>&1 || { tail -30 "$build/configure.log"; exit 1; }
  cmake --build "$build" -j 2 > "$build/build.log" 2>&1 || { tail -30 "$build/build.log"; exit 1; }
  cmake --install "$build" > "$build/install.log" 2>&1 || { tail -30 "$build/install.log"; exit 1; }
  echo "$1 built into $venv"
}
# the two packages are independent: built side by side (their cmake configure steps are serial)
tf=""
if ! "$py" -c "import tf2_msgs.msg" 2>/dev/null || [ -f "$venv/share/tf2_msgs/vendored-by-sprbm" ]; then
  ( build_pkg tf2_msgs "$top/tools/vendor/tf2_msgs" && touch "$venv/share/tf2_msgs/vendored-by-sprbm" ) & tf=$!
fi
build_pkg sprbm_interfaces "$top/src/sprbm_interfaces"
[ -z "$tf" ] || wait "$tf"
