"""``python -m gpmtree``."""

import sys

from gpmtree.cli import main

sys.exit(main())
