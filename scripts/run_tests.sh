#!/usr/bin/env bash
# Every test: sets up the workspace when needed (venv from PyPI, colcon build), runs ruff
# and mypy --strict (configuration and the checked modules in pyproject.toml), the package tests with `colcon test` (per-package pytest arguments from colcon.meta), gates on
# `colcon test-result`, then runs the workspace tests in tests/ with pytest.
# Exits non-zero when any test fails.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=scripts/bootstrap.sh
. "$root/scripts/bootstrap.sh"
cd "$root"
# a DDS domain of this run's own, localhost discovery only
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( ( $$ % 90 ) + 10 ))}"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
# the tests that start nodes number their domains 1-101; this run shifts them all by one
# number of its own (hev_msgs_py.domains), so that two runs on one machine do not meet
export HEV_DOMAIN_SHIFT="${HEV_DOMAIN_SHIFT:-$(( $$ % 101 ))}"
echo "run_tests: ROS_DOMAIN_ID=$ROS_DOMAIN_ID HEV_DOMAIN_SHIFT=$HEV_DOMAIN_SHIFT ROS_AUTOMATIC_DISCOVERY_RANGE=$ROS_AUTOMATIC_DISCOVERY_RANGE"
echo "run_tests: ruff check"
ruff check "$root"
echo "run_tests: mypy --strict"
mypy --config-file "$root/pyproject.toml"
rm -rf "$root/build/"*/pytest.xml
colcon test --base-paths src --event-handlers console_direct+ --return-code-on-test-failure
colcon test-result --all --verbose
python -m pytest -p no:cacheprovider "$root/tests" "$@"
