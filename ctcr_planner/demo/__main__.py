"""``python -m ctcr_planner.demo [OPTIONS]``: the ``demo`` verb on its own."""

import sys

from . import main

sys.exit(main())
