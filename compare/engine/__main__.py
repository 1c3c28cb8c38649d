"""``python -m compare.engine``: the ``mfaoi-sweep`` command."""

import sys

from compare.engine.cli import main

sys.exit(main())
