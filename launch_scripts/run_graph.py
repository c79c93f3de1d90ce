#!/usr/bin/env python3
"""Start the node graph (recorder, planner, plant) for one route and wait for its end.

    python launch_scripts/run_graph.py --route nedc --case 2 --model exact \\
        --pacing lockstep --out out/run_nedc_exact
    python launch_scripts/run_graph.py --compare --route nedc --case 2 --out out/run_nedc

The launcher itself is :mod:`hev_bringup.graph` (an installed package of the workspace:
build it and source ``scripts/env.sh`` first); ``--help`` lists every option. Exit code 0
when the route completed and the bag was written, 1 otherwise, 2 for bad arguments.
"""

import sys

from hev_bringup.graph import main

if __name__ == '__main__':
    sys.exit(main())
