"""How long the commands take to answer --version and --help (issue 36's target: at most 1 s
each at a load of 2 or less), the median of several runs of the installed console scripts,
each line with the machine's load.

    .venv/bin/python benchmarks/startup_time.py [--runs 5]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

from mfg.runs.machine import with_load

TARGETED = (("mfaoi-compare", "--version"), ("solve-mfg", "--help"), ("train-rl", "--help"))
# shown for comparison, no target: mfaoi-compare --help builds every subcommand's parser
UNTARGETED = (("mfaoi-sweep", "--version"), ("mfaoi-compare", "--help"))
TARGET_S = 1.0


def wall_time(argv: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - start


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", type=int, default=5, help="runs per command (the median is shown)")
    runs = p.parse_args().runs
    scripts = Path(sys.executable).parent
    for command, option in (*TARGETED, *UNTARGETED):
        times = [wall_time([str(scripts / command), option]) for _ in range(runs)]
        median = statistics.median(times)
        verdict = ("no target" if (command, option) in UNTARGETED else
                   f"target {TARGET_S:g} s {'met' if median <= TARGET_S else 'MISSED'}")
        print(with_load(f"{command} {option}: wall time median {median:.2f} s over {runs} runs"
                        f" (min {min(times):.2f} s); {verdict}"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
