#!/usr/bin/env bash
# `make setup`: everything CADENet needs, from the project's own files, idempotently.
#  1. a virtual environment .venv with the pinned wheels (ROS 2 Jazzy core, colcon, torch, ...);
#     on a machine with a real ROS 2 Jazzy sourced (ROS_DISTRO=jazzy), the venv sees the system
#     ROS through --system-site-packages and only the non-ROS wheels are installed;
#  2. the one repair the ROS wheels need (tools/repair_ros_wheels.py);
#  3. `colcon build --symlink-install` of ros_ws.
# Each step leaves a stamp of what it was built from, so a second run skips it in seconds.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
VENV=${CADENET_VENV:-$ROOT/.venv}
cd "$ROOT"

log() { printf '\033[1m[setup]\033[0m %s\n' "$*"; }

system_ros=0
if [ "${ROS_DISTRO:-}" = "jazzy" ] && python3 -c 'import rclpy' 2>/dev/null; then
  system_ros=1
fi

pick_python() {
  for candidate in ${PYTHON:-} python3.12 python3.11 python3; do
    if command -v "$candidate" >/dev/null 2>&1 &&
       "$candidate" -c 'import sys; sys.exit(0 if sys.version_info[:2] in ((3, 11), (3, 12)) else 1)'; then
      echo "$candidate"; return 0
    fi
  done
  echo "no Python 3.11 or 3.12 found: the ROS 2 Jazzy wheels exist only for those (set PYTHON=...)" >&2
  return 1
}

# 1. virtual environment ------------------------------------------------------------------
req_hash=$(cat requirements.txt constraints.txt requirements-system-ros.txt | sha256sum | cut -c1-16)-ros$system_ros
if [ -f "$VENV/.cadenet-deps" ] && [ "$(cat "$VENV/.cadenet-deps")" = "$req_hash" ]; then
  log "python environment up to date ($VENV)"
else
  py=$(pick_python)
  if [ ! -x "$VENV/bin/python" ]; then
    log "creating virtual environment $VENV with $py"
    if [ $system_ros = 1 ]; then "$py" -m venv --system-site-packages "$VENV"; else "$py" -m venv "$VENV"; fi
  fi
  "$VENV/bin/python" -m pip install -q --upgrade pip setuptools wheel
  if [ $system_ros = 1 ]; then
    log "system ROS 2 Jazzy found: installing only the non-ROS dependencies"
    grep -vE '^(ros-|colcon-|numpy|opencv-python-headless)' requirements.txt > "$VENV/requirements-nonros.txt"
    grep -vE '^(ros-|colcon-|numpy|opencv-python-headless)' constraints.txt > "$VENV/constraints-nonros.txt"
    "$VENV/bin/python" -m pip install -r "$VENV/requirements-nonros.txt" -r requirements-system-ros.txt \
      -c "$VENV/constraints-nonros.txt"
  else
    log "installing pinned dependencies (first time: a few minutes, ~7 GB with torch)"
    "$VENV/bin/python" -m pip install -r requirements.txt -c constraints.txt
  fi
  # ultralytics pulls the GUI OpenCV too; keep the headless build the one that imports.
  "$VENV/bin/python" -m pip uninstall -q -y opencv-python 2>/dev/null || true
  if [ $system_ros = 1 ]; then
    "$VENV/bin/python" -m pip install -q --force-reinstall --no-deps -r requirements-system-ros.txt
  else
    "$VENV/bin/python" -m pip install -q --force-reinstall --no-deps -c constraints.txt opencv-python-headless
  fi
  echo "$req_hash" > "$VENV/.cadenet-deps"
fi

# 2. the wheels' CMake repair ---------------------------------------------------------------
if [ $system_ros = 0 ]; then
  "$VENV/bin/python" tools/repair_ros_wheels.py "$VENV" | grep -v ' 0 CMake files' || true
fi

# 3. colcon build -----------------------------------------------------------------------------
src_hash=$( (find ros_ws/src -type f \( -name package.xml -o -name setup.py -o -name setup.cfg \
              -o -name CMakeLists.txt -o -name '*.msg' -o -path '*/config/*' -o -path '*/launch/*' \
              -o -path '*/resource/*' \) -print0 | sort -z | xargs -0 sha256sum) | sha256sum | cut -c1-16)
stamp=ros_ws/install/.cadenet-build
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$src_hash-$req_hash" ]; then
  log "workspace up to date (ros_ws/install)"
else
  log "colcon build of ros_ws"
  (
    set +u
    # shellcheck disable=SC1091
    . "$VENV/bin/activate"
    if [ $system_ros = 0 ]; then
      export AMENT_PREFIX_PATH=$VENV CMAKE_PREFIX_PATH=$VENV
    fi
    cd ros_ws
    colcon --log-level error build --symlink-install --event-handlers console_direct- \
      --cmake-args -DBUILD_TESTING=OFF -DPython3_EXECUTABLE="$VENV/bin/python"
  )
  echo "$src_hash-$req_hash" > "$stamp"
fi
log "ready: source ./setup.sh for a shell with CADENet on PATH"
