# Source this file (`source ./setup.sh`) for a shell where CADENet runs: the virtual
# environment, the colcon workspace, and every node and tool on PATH by name.
# Run `make setup` once first (`make demo` and `make test` do it for you).
_cadenet_root=$(cd "$(dirname "${BASH_SOURCE[0]:-$0}")" && pwd)
if [ ! -f "$_cadenet_root/ros_ws/install/setup.bash" ]; then
  echo "setup.sh: run 'make setup' in $_cadenet_root first" >&2
  return 1 2>/dev/null || exit 1
fi
# shellcheck disable=SC1091
. "$_cadenet_root/.venv/bin/activate"
# colcon's setup scripts read unset variables; do not trip `set -u` callers.
case $- in *u*) _cadenet_u=1; set +u;; *) _cadenet_u=0;; esac
# shellcheck disable=SC1091
. "$_cadenet_root/ros_ws/install/setup.bash"
[ "$_cadenet_u" = 1 ] && set -u
export CADENET_ROOT="$_cadenet_root"
export CADENET_SHARED="${CADENET_SHARED:-$(cd "$_cadenet_root/.." && pwd)/shared}"
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
export YOLO_VERBOSE="${YOLO_VERBOSE:-False}"
# Megabyte camera frames between local processes need a large Fast DDS shared-memory segment
# (see ros_ws/src/cadenet_bringup/config/fastdds_profile.xml); a profile of the user's own wins.
export FASTRTPS_DEFAULT_PROFILES_FILE="${FASTRTPS_DEFAULT_PROFILES_FILE:-$_cadenet_root/ros_ws/install/cadenet_bringup/share/cadenet_bringup/config/fastdds_profile.xml}"
# Nodes and tools are installed ROS-style under lib/<package>; put them on PATH by name.
for _cadenet_dir in "$_cadenet_root"/ros_ws/install/cadenet_*/lib/cadenet_*; do
  case ":$PATH:" in *":$_cadenet_dir:"*) ;; *) [ -d "$_cadenet_dir" ] && PATH="$_cadenet_dir:$PATH";; esac
done
export PATH
unset _cadenet_root _cadenet_dir _cadenet_u
