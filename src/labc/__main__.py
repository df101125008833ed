"""``python -m labc``: the same as the ``labc`` command."""

import sys

from labc.cli import main

sys.exit(main())
