#!/usr/bin/env bash
# The main job: sets up the workspace when needed (venv from PyPI, colcon build), then runs
# the node graph on NEDC three times, one run after the other, with the same DP case (2):
# recorder, DP planner and plant in lockstep as separate ROS 2 processes (localhost
# discovery), first with the planner's exact model, then with the one-dimensional baseline,
# then with the adaptive ECMS node in the planner's place. Each run's bag, logs and
# summary.json are in out/run_nedc/exact/, out/run_nedc/baseline/ and out/run_nedc/ecms/;
# hev-compare then writes the comparison of the three bags to out/run_nedc/report/report.md
# and the path is printed at the end.
# Usage: scripts/run_main.sh [extra arguments for launch_scripts/run_graph.py --compare]
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=scripts/bootstrap.sh
. "$root/scripts/bootstrap.sh"
cd "$root"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( ( $$ % 90 ) + 10 ))}"
exec python "$root/launch_scripts/run_graph.py" --compare --route nedc --case 2 \
  --pacing lockstep --with-ecms --out "$root/out/run_nedc" --overwrite "$@"
