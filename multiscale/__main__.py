"""``python3 -m multiscale``: the command-line interface (see :mod:`multiscale.cli`)."""

import sys

from multiscale.cli import main

sys.exit(main())
