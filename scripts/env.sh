# shellcheck shell=bash
# The one environment script of the workspace. Source it:  . scripts/env.sh
#
# - LD_LIBRARY_PATH for the ROS 2 Jazzy wheels ($VENV/lib and every site-packages/ros_*.libs)
#   plus _ROS_WHEELS_BOOTSTRAP_COMPLETE=1, so that a Python of the venv starts without the
#   wheels' bootstrapper re-executing it;
# - RMW_IMPLEMENTATION=rmw_fastrtps_cpp;
# - ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST unless the caller set it (see README, "Network"),
#   and then FASTRTPS_DEFAULT_PROFILES_FILE=config/fastdds_localhost.xml (sockets on 127.0.0.1);
# - the venv on PATH and the colcon install overlay (install/setup.bash) when it exists;
# - the venv's ament index (the ROS wheels' packages: std_msgs, rcl_interfaces, ...) on
#   AMENT_PREFIX_PATH, after the workspace's, so `ros2 interface show` and ament_index find
#   them; the project's executables (install/<package>/lib/<package>: hev-dp, hev-compare,
#   hev-sweep, plant, planner, recorder, replay, ...) on PATH.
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
# The LOCALHOST range stops Fast DDS looking for peers elsewhere, but it still binds its
# receive sockets to 0.0.0.0; config/fastdds_localhost.xml binds them to 127.0.0.1. Set only
# for LOCALHOST and only when the caller has no Fast DDS profile of their own (see README,
# "Network"); dropped again when the range is widened.
_hev_profile="$_hev_root/config/fastdds_localhost.xml"
if [ "$ROS_AUTOMATIC_DISCOVERY_RANGE" = LOCALHOST ]; then
  if [ -z "${FASTRTPS_DEFAULT_PROFILES_FILE:-}" ]; then
    export FASTRTPS_DEFAULT_PROFILES_FILE="$_hev_profile"
  fi
elif [ "${FASTRTPS_DEFAULT_PROFILES_FILE:-}" = "$_hev_profile" ]; then
  unset FASTRTPS_DEFAULT_PROFILES_FILE
fi
unset _hev_profile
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
if [ -d "$HEV_VENV/share/ament_index" ]; then
  case ":${AMENT_PREFIX_PATH:-}:" in
    *":$HEV_VENV:"*) ;;
    *) export AMENT_PREFIX_PATH="${AMENT_PREFIX_PATH:+$AMENT_PREFIX_PATH:}$HEV_VENV" ;;
  esac
fi
for _hev_bin in "$_hev_root"/install/*/lib/*; do
  [ -d "$_hev_bin" ] || continue
  case ":$PATH:" in
    *":$_hev_bin:"*) ;;
    *) export PATH="$_hev_bin:$PATH" ;;
  esac
done
unset _hev_root _hev_ld _hev_libs _hev_bin
