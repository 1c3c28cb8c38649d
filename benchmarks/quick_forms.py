"""Wall time of each quick form beside its target (issue 37): ``mfaoi-compare certify --budget
quick`` and ``density --budget quick`` (target 2 min each) on the default ``solve-mfg``
solution, and ``mfaoi-compare report --budget tiny`` over every ``experiments/*.toml``
(target 3 min), each a fresh process into a temporary folder, with the machine's load
(``os.getloadavg()``) before each and after it (the bracket). The targets are for a machine
at load ≤ 2.

    python benchmarks/quick_forms.py                    # every form
    python benchmarks/quick_forms.py --only certify density

The solve that the certify and density forms read is timed too, and the short MF-HPPO
training whose learner the ``density-learner`` form flies (each slot a network forward: where
the full budget's 200 episodes cost most), but they have no target of their own.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from mfg.runs.machine import with_load

ROOT = Path(__file__).resolve().parents[1]
TARGETS = {"certify": 120.0, "density": 120.0, "density-learner": 120.0,
           "report": 180.0}  # seconds


def forms(work: Path) -> dict[str, list[str]]:
    """The command line of each quick form (the certify and density forms read ``work/mfg``)."""
    sol = str(work / "mfg")
    compare = [sys.executable, "-m", "compare.cli"]
    return {
        "certify": [*compare, "certify", "--solution", sol, "--budget", "quick", "--out",
                    str(work / "certify"), "--no-progress"],
        "density": [*compare, "density", "--solution", sol, "--budget", "quick", "--out",
                    str(work / "density"), "--no-progress"],
        # a trained learner flies the density's episodes: each slot is a network forward
        "density-learner": [*compare, "density", "--solution", sol, "--budget", "quick",
                            "--policy", str(work / "learner"), "--out",
                            str(work / "density_learner"), "--no-progress"],
        "report": [*compare, "report", "--budget", "tiny", "--runs", str(work / "runs"),
                   "--out", str(work / "reports")],
    }


def load() -> str:
    one, five, _ = os.getloadavg()
    return f"{one:.2f} (5-min {five:.2f})"


def _children_cpu() -> float:
    """User + system CPU seconds of this process's finished children (and theirs): what a form
    costs whatever else the machine runs, beside its wall time, which the load stretches."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def timed(name: str, argv: list[str], target: float | None) -> bool:
    """Run ``argv`` from the repository root and print its wall time, target and load; returns
    whether it met the target (and exited 0)."""
    before = load()
    start, cpu0 = time.perf_counter(), _children_cpu()
    proc = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True)
    wall, cpu = time.perf_counter() - start, _children_cpu() - cpu0
    ok = proc.returncode == 0 and (target is None or wall <= target)
    goal = "no target" if target is None else f"target {target:.0f} s"
    verdict = "" if target is None else ("  met" if ok else "  MISSED")
    print(with_load(f"{name:15s} {wall:7.1f} s  ({goal}; load {before} before; exit"
                    f" {proc.returncode}; {cpu:.1f} s of CPU){verdict}"), flush=True)
    if proc.returncode != 0:
        print(proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else "(no stderr)")
    return ok


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", nargs="+", choices=tuple(TARGETS), default=tuple(TARGETS),
                    help="the forms to time (default: all)")
    args = ap.parse_args()
    print(f"{os.cpu_count()} CPUs; every form a fresh process from {ROOT}")
    with tempfile.TemporaryDirectory(prefix="quick_forms_") as tmp:
        work = Path(tmp)
        ok = True
        if {"certify", "density", "density-learner"} & set(args.only):
            ok &= timed("solve", [sys.executable, "-m", "mfg.cli", "--no-figures", "--out",
                                  str(work / "mfg")], None)
        if "density-learner" in args.only:  # MF-HPPO briefly trained on the same scenario
            ok &= timed("train", [sys.executable, "-m", "rl.cli", "--algo", "mfhppo",
                                  "--train-episodes", "8", "--eval-episodes", "2", "--out",
                                  str(work / "learner"), "--no-progress"], None)
        commands = forms(work)
        for name in args.only:
            ok &= timed(name, commands[name], TARGETS[name])
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
