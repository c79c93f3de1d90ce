# shellcheck shell=bash
# The one environment script of the workspace. Source it:  . scripts/env.sh
#
# - LD_LIBRARY_PATH for the ROS 2 Jazzy wheels ($VENV/lib and every site-packages/ros_*.libs)
#   plus _ROS_WHEELS_BOOTSTRAP_COMPLETE=1, so that a Python of the venv starts without the
#   wheels' bootstrapper re-executing it;
# - RMW_IMPLEMENTATION=rmw_fastrtps_cpp;
# - ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST unless the caller set it (see README, "Network");
# - the venv on PATH and the colcon install overlay (install/setup.bash) when it exists.
_hev_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export HEV_ROOT="$_hev_root"
export HEV_VENV="${HEV_VENV:-$_hev_root/.venv}"

_hev_ld="$HEV_VENV/lib"
for _hev_libs in "$HEV_VENV"/lib/python3*/site-packages/ros_*.libs; do
  [ -d "$_hev_libs" ] && _hev_ld="$_hev_ld:$_hev_libs"
done
case ":${LD_LIBRARY_PATH:-}:" in
  *":$HEV_VENV/lib:"*) ;;
  *) export LD_LIBRARY_PATH="$_hev_ld${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}" ;;
esac
export _ROS_WHEELS_BOOTSTRAP_COMPLETE=1
export RMW_IMPLEMENTATION=rmw_fastrtps_cpp
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export VIRTUAL_ENV="$HEV_VENV"
case ":$PATH:" in
  *":$HEV_VENV/bin:"*) ;;
  *) export PATH="$HEV_VENV/bin:$PATH" ;;
esac
# headless plots
export MPLBACKEND="${MPLBACKEND:-Agg}"

if [ -f "$_hev_root/install/setup.bash" ]; then
  # colcon's scripts are not written for `set -u`
  case $- in *u*) _hev_had_u=1; set +u ;; *) _hev_had_u=0 ;; esac
  # shellcheck disable=SC1091
  COLCON_TRACE= . "$_hev_root/install/setup.bash"
  [ "$_hev_had_u" = 1 ] && set -u
  unset _hev_had_u
fi
unset _hev_root _hev_ld _hev_libs
