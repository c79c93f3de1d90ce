#!/usr/bin/env bash
# The main job: sets up the workspace when needed (venv from PyPI, colcon build), then runs
# the model demo: the built-in NEDC with fixed rules through all three modes.
# Usage: scripts/run_main.sh [extra arguments for the demo]
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=scripts/bootstrap.sh
. "$root/scripts/bootstrap.sh"
cd "$root"
exec "$root/install/hev_sim_node/lib/hev_sim_node/demo" "$@"
