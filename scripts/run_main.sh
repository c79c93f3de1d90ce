#!/usr/bin/env bash
# The main job: sets up the workspace when needed (venv from PyPI, colcon build), then runs
# the node graph on NEDC: recorder, DP planner (case 2, exact model) and plant in lockstep as
# separate ROS 2 processes (localhost discovery), and prints the summary; the bag, the logs and
# summary.json are in out/run_nedc/.
# Usage: scripts/run_main.sh [extra arguments for launch_scripts/run_graph.py]
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=scripts/bootstrap.sh
. "$root/scripts/bootstrap.sh"
cd "$root"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( ( $$ % 90 ) + 10 ))}"
exec python "$root/launch_scripts/run_graph.py" --route nedc --case 2 --model exact \
  --pacing lockstep --out "$root/out/run_nedc" --overwrite "$@"
