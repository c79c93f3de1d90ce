"""``python -m hev_sim_node.bagio {info,recover}``: see :func:`hev_sim_node.bagio.cli.main`."""

import sys

from .cli import main

sys.exit(main())
