"""``python -m backend.cli``: the ``reachassist`` command line."""

import sys

from backend.cli import main

sys.exit(main())
