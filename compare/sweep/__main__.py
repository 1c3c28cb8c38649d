"""``python -m compare.sweep``: the ``mfaoi-sweep`` command."""

import sys

from compare.sweep.cli import main

sys.exit(main())
