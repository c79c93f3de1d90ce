#!/usr/bin/env bash
# Creates the virtual environment from PyPI when it is missing or requirements.txt changed,
# builds the workspace with colcon and leaves the environment sourced (when sourced itself).
# Used by scripts/run_main.sh and scripts/run_tests.sh; safe to run again.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="${HEV_VENV:-$root/.venv}"
python="${HEV_PYTHON:-}"
if [ -z "$python" ]; then
  for candidate in python3.11 python3.12 python3; do
    if command -v "$candidate" >/dev/null 2>&1; then python="$candidate"; break; fi
  done
fi
if [ -z "$python" ]; then
  echo "bootstrap: no python3 found; install Python 3.11 (apt-get install python3 python3-venv)" >&2
  exit 2
fi

stamp="$venv/.requirements.sha256"
want="$(sha256sum "$root/requirements.txt" | cut -d' ' -f1)"
if [ ! -x "$venv/bin/python" ] || [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  echo "bootstrap: creating the virtual environment in $venv (from PyPI)"
  if ! "$python" -m venv --help >/dev/null 2>&1 || ! "$python" -c "import ensurepip" >/dev/null 2>&1; then
    if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
      apt-get update -qq && apt-get install -y -qq python3-venv python3-pip >/dev/null
    else
      echo "bootstrap: $python has no venv/ensurepip; install python3-venv" >&2
      exit 2
    fi
  fi
  rm -rf "$venv"
  "$python" -m venv "$venv"
  mkdir -p "$root/log"
  pip_log="$root/log/pip-install.txt"
  if ! { _ROS_WHEELS_BOOTSTRAP_COMPLETE=1 "$venv/bin/python" -m pip install --upgrade "pip<27" &&
         _ROS_WHEELS_BOOTSTRAP_COMPLETE=1 "$venv/bin/python" -m pip install -r "$root/requirements.txt"; } \
       >"$pip_log" 2>&1; then
    tail -n 40 "$pip_log" >&2
    echo "bootstrap: pip install failed (full log: $pip_log)" >&2
    exit 1
  fi
  echo "$want" > "$stamp"
fi

# shellcheck source=scripts/env.sh
. "$root/scripts/env.sh"
cd "$root"
echo "bootstrap: colcon build"
mkdir -p "$root/log"
colcon build --base-paths src >"$root/log/colcon-build.txt" 2>&1 || {
  cat "$root/log/colcon-build.txt" >&2; echo "bootstrap: colcon build failed" >&2; exit 1; }
# the overlay exists now: source it into this shell
. "$root/scripts/env.sh"
