"""``python -m photoelastic``: the same command line as ``photoelastic``."""

import sys

from photoelastic.pipeline.cli import main

sys.exit(main())
