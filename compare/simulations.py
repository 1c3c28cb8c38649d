"""``python -m compare.simulations RECORD --cell DIR --method NAME [...]``: the command every
cell's last step runs (old folders' too, so the name stays) to write one record the pages
draw. The simulations are :mod:`compare.evaluation.page_records`, the command line
:mod:`compare.evaluation.simulations_cli`."""

from __future__ import annotations

import sys

from compare.evaluation.simulations_cli import main

__all__ = ["main"]

if __name__ == "__main__":
    sys.exit(main())
