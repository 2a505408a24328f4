"""``python -m granular_hammer.cli``: the command line."""

import sys

from granular_hammer.cli import main

sys.exit(main())
