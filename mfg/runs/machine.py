"""The machine's load beside a measured time: a benchmark's verdict ("met", "MISSED", a
speed-up) on a loaded machine says little without it, so every benchmark under
``benchmarks/`` prints its verdicts through :func:`with_load`."""

from __future__ import annotations

import os


def load_text() -> str:
    """``load 1.93/2.10/2.40 on 2 CPUs``: the 1, 5 and 15 minute load averages
    (``os.getloadavg``) and the CPU count; ``load unknown`` where the system has none."""
    try:
        one, five, fifteen = os.getloadavg()
    except OSError:  # not available on this system
        return "load unknown"
    return f"load {one:.2f}/{five:.2f}/{fifteen:.2f} on {os.cpu_count() or '?'} CPUs"


def with_load(text: str) -> str:
    """``text`` with the machine's load now appended in brackets."""
    return f"{text}  [{load_text()}]"
