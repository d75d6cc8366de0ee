"""``python -m photoelastic``: the same command line as ``photoelastic``."""

import sys

from .cli import main

sys.exit(main())
