"""``python -m superball.cli ARGS``: the ``superball`` command (for subprocesses that must use this interpreter)."""

import sys

from superball.cli.main import main

sys.exit(main())
