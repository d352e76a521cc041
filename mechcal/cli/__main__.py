"""``python -m mechcal.cli``."""

import sys

from . import console

sys.exit(console())
