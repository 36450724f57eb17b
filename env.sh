# Source this file (". ./env.sh") for a shell ready for manual work: the venv, the ROS 2 wheels' ament
# prefix, and the ros2_ws overlay; discovery confined to this machine. Run `make setup` first.
_heli_root="$(cd "$(dirname "${BASH_SOURCE[0]:-$0}")" && pwd)"
if [ ! -f "$_heli_root/ros2_ws/install/local_setup.bash" ]; then
  echo "env.sh: workspace not built; run 'make setup' in $_heli_root first" >&2
  return 1 2>/dev/null || exit 1
fi
. "$_heli_root/.venv/bin/activate"
export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export CMAKE_PREFIX_PATH="$VIRTUAL_ENV${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
. "$_heli_root/ros2_ws/install/local_setup.bash"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export HELI_ROOT="$_heli_root"
# The `heli-sil` command (console script of heli_sil; `ros2 run heli_sil heli-sil` on a full install).
export PATH="$_heli_root/ros2_ws/install/heli_sil/lib/heli_sil:$PATH"
unset _heli_root
