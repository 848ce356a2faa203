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
       "$candidate" -c 'import sys; sys.exit(0 if sys.version_info[:2] in ((3, 11), (3, 12)) else 1)' 2>/dev/null; then
      echo "$candidate"; return 0
    fi
  done
  echo "no Python 3.11 or 3.12 found: the ROS 2 Jazzy wheels exist only for those (set PYTHON=...)" >&2
  return 1
}

# The install is about 7 GB, most of it torch's CUDA libraries (PyPI's Linux torch wheel is the CUDA
# build; a CPU-only wheel is not on the registry). A single `pip install` downloads every wheel before it
# installs any, and by default keeps a second copy in its cache, so its peak is near twice that: on a
# machine with little disk it ends in "No space left on device" half way through. So the cache is off,
# and the largest wheels go in first, one pip call each, which keeps the peak near the installed size.
export PIP_NO_CACHE_DIR=1
NEEDED_GB=8
check_free_disk() {
  local avail_kb
  avail_kb=$(df -Pk "$VENV" | awk 'NR == 2 {print $4}')
  if [ "$avail_kb" -lt $((NEEDED_GB * 1024 * 1024)) ]; then
    log "warning: $((avail_kb / 1024 / 1024)) GB free where $VENV is; the install needs about $NEEDED_GB GB"
  fi
}

install_heavy_wheels_one_by_one() {
  local pin
  for pin in $(grep -E '^(nvidia-[a-z0-9-]+|triton|torch)==' "$1"); do
    log "installing $pin"
    "$VENV/bin/python" -m pip install -q --no-deps "$pin"
  done
}

# 1. virtual environment ------------------------------------------------------------------
req_hash=$(cat requirements.txt constraints.txt requirements-system-ros.txt | sha256sum | cut -c1-16)-ros$system_ros
if [ -f "$VENV/.cadenet-deps" ] && [ "$(cat "$VENV/.cadenet-deps")" = "$req_hash" ]; then
  log "python environment up to date ($VENV)"
else
  if [ ! -x "$VENV/bin/python" ]; then
    py=$(pick_python)
    log "creating virtual environment $VENV with $py"
    if [ $system_ros = 1 ]; then "$py" -m venv --system-site-packages "$VENV"; else "$py" -m venv "$VENV"; fi
  fi
  "$VENV/bin/python" -m pip install -q --upgrade pip setuptools wheel
  check_free_disk
  if [ $system_ros = 1 ]; then
    log "system ROS 2 Jazzy found: installing only the non-ROS dependencies"
    # trackers (the evaluation's peer trackers) needs numpy >= 2, which the system ROS messages cannot load:
    # left out here, benchmark_tracker says its peers are skipped and why
    grep -vE '^(ros-|colcon-|numpy|opencv-python-headless|trackers|supervision)' requirements.txt \
      > "$VENV/requirements-nonros.txt"
    grep -vE '^(ros-|colcon-|numpy|opencv-python-headless|trackers|supervision)' constraints.txt \
      > "$VENV/constraints-nonros.txt"
    requirements=(-r "$VENV/requirements-nonros.txt" -r requirements-system-ros.txt)
    constraints=$VENV/constraints-nonros.txt
  else
    requirements=(-r requirements.txt)
    constraints=constraints.txt
  fi
  install_heavy_wheels_one_by_one "$constraints"
  log "installing the other pinned dependencies"
  "$VENV/bin/python" -m pip install "${requirements[@]}" -c "$constraints"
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
