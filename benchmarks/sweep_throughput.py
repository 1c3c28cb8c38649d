"""Sweep throughput, cells per second, on the tiny experiment (4 heuristic cells) with the local
backend at 1 and 2 workers, measured in the same run; prints the speed-up and the scaling
efficiency (speed-up / workers: 1.0 is perfect). Each sweep starts from an empty folder.

    .venv/bin/python benchmarks/sweep_throughput.py [--repeats 1] [--workers 1,2]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import tempfile
import time
from pathlib import Path

from compare.engine.cli import main as sweep_main
from compare.experiments import load_experiment
from mfg.runs.machine import with_load

TINY = Path(__file__).resolve().parents[1] / "experiments" / "tiny.toml"
CELLS = len(load_experiment(TINY).cells())


def rate(workers: int, repeats: int) -> float:
    """Best of ``repeats`` fresh sweeps (the machine is shared: the best is the least noisy)."""
    best = float("inf")
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            start = time.perf_counter()
            with contextlib.redirect_stderr(io.StringIO()):
                code = sweep_main([str(TINY), "--out", f"{tmp}/sweep", "--workers",
                                   str(workers)])
            best = min(best, time.perf_counter() - start)
            if code != 0:
                raise SystemExit(f"the sweep with {workers} workers failed (exit {code})")
    return CELLS / best


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=1)
    p.add_argument("--workers", default="1,2", help="comma-separated worker counts")
    a = p.parse_args()
    counts = [int(w) for w in a.workers.split(",")]
    rates = {w: rate(w, a.repeats) for w in counts}
    base = rates[counts[0]]
    for w, r in rates.items():
        speedup = r / base
        print(with_load(f"{w} worker(s): {r:.3f} cells/s  speed-up {speedup:.2f}x"
                        f"  efficiency {speedup / (w / counts[0]):.2f}"))


if __name__ == "__main__":
    main()
