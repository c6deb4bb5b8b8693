#!/usr/bin/env bash
# Build tf2_msgs/msg/TFMessage from interfaces/tf2_msgs into a venv (pip installs have no tf2_msgs wheel),
# for the node's `pose_source: tf`. Idempotent: skips when the venv already imports tf2_msgs.msg.TFMessage.
# Usage: scripts/build_tf2_msgs.sh [VENV]   (default .venv; `make tf2-msgs` runs it)
# Needs cmake, a C/C++ compiler and the rosidl/ament wheels pinned in requirements.txt.
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
venv=$(cd "${1:-$repo/.venv}" && pwd)
py="$venv/bin/python"
if "$py" -c "from tf2_msgs.msg import TFMessage" 2>/dev/null; then
  echo "tf2_msgs: already importable in $venv"
  exit 0
fi
build=$(mktemp -d)
trap 'rm -rf "$build"' EXIT
export AMENT_PREFIX_PATH="$venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export PATH="$venv/bin:$PATH"
cmake -S "$repo/interfaces/tf2_msgs" -B "$build" -DCMAKE_BUILD_TYPE=Release -DCMAKE_INSTALL_PREFIX="$venv" \
  -DCMAKE_PREFIX_PATH="$venv" -DPython3_EXECUTABLE="$py" -DBUILD_TESTING=OFF \
  -DCMAKE_INSTALL_RPATH="$venv/lib" -DCMAKE_INSTALL_RPATH_USE_LINK_PATH=ON >"$build/cmake.log" 2>&1 \
  || { tail -30 "$build/cmake.log"; exit 1; }
cmake --build "$build" -j 2 >"$build/build.log" 2>&1 || { tail -30 "$build/build.log"; exit 1; }
cmake --install "$build" >"$build/install.log" 2>&1 || { tail -30 "$build/install.log"; exit 1; }
# ament installs the Python package under <prefix>/local/lib/... on Debian-style Pythons; make it importable.
site=$("$py" -c "import sysconfig; print(sysconfig.get_paths()['purelib'])")
if [ ! -d "$site/tf2_msgs" ]; then
  found=$(find "$venv" -path "*/site-packages/tf2_msgs" -type d | grep -v "^$site/" | head -1)
  [ -n "$found" ] && echo "$(dirname "$found")" > "$site/maskmvs_tf2_msgs.pth"
fi
"$py" -c "from tf2_msgs.msg import TFMessage; TFMessage()" && echo "tf2_msgs: built into $venv"
