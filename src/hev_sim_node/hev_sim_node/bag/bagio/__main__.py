"""``python -m hev_sim_node.bag.bagio {info,recover}``: see :func:`.cli.main`."""

import sys

from .cli import main

sys.exit(main())
