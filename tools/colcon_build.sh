#!/usr/bin/env bash
# Build the four packages as a ROS 2 workspace with colcon (from PyPI, in .venv), against the
# ROS 2 wheels: the nodes land where ros2 run looks (install/<pkg>/lib/<pkg>/<node>), and
# start_graph.sh with sprbm_bringup. Then: source WS/install/setup.bash and run
# WS/install/sprbm_bringup/lib/sprbm_bringup/start_graph.sh (docs/node-graph.md).
#
#   tools/colcon_build.sh WS      (build/ and install/ under WS; the sources stay in src/)
set -euo pipefail
[ $# = 1 ] || { echo "usage: tools/colcon_build.sh WORKSPACE_DIR" >&2; exit 2; }
top=$(cd "$(dirname "$0")/.." && pwd)
venv="$top/.venv"
[ -x "$venv/bin/colcon" ] || { echo "colcon_build.sh: error: no colcon in $venv (run make test-setup)" >&2; exit 2; }
source "$top/tools/wheels_env.sh"
mkdir -p "$1"
cd "$1"
colcon build --base-paths "$top/src" --build-base build --install-base install \
  --cmake-args -DCMAKE_PROJECT_INCLUDE="$strip_includes" -DPython3_EXECUTABLE="$py" -DBUILD_TESTING=OFF
