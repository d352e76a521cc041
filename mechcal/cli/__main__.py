"""``python -m mechcal.cli``."""

import sys

from . import main

sys.exit(main())
