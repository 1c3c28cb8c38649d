"""Two evaluation folders of the same episodes (``train-rl`` / ``evaluate-mfg`` runs with one
evaluation seed and episode count: common random numbers), compared episode by episode.

    python benchmarks/paired_runs.py runs/a runs/b

Prints each run's average AoI with its 95% CI, the ratio b / a, and the paired difference
b - a with its 95% CI (the per-episode differences' mean and t interval, mfg.runs.intervals).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np

from mfg.runs.intervals import mean_ci95


def episodes(folder: Path) -> np.ndarray:
    """The folder's per-episode average AoI (episodes.csv), in episode order."""
    with open(folder / "episodes.csv", newline="") as f:
        rows = sorted(csv.DictReader(f), key=lambda r: int(r["episode"]))
    return np.array([float(r["avg_aoi"]) for r in rows])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("a", type=Path)
    p.add_argument("b", type=Path)
    args = p.parse_args(argv)
    seeds = [json.loads((f / "summary.json").read_text())["seed"] for f in (args.a, args.b)]
    a, b = episodes(args.a), episodes(args.b)
    if seeds[0] != seeds[1] or len(a) != len(b):
        print(f"not the same episodes: seeds {seeds}, {len(a)} and {len(b)} episodes")
        return 2
    (ma, ha), (mb, hb), (md, hd) = mean_ci95(a), mean_ci95(b), mean_ci95(b - a)
    print(f"{args.a}: {ma:.4f} +- {ha:.4f} s; {args.b}: {mb:.4f} +- {hb:.4f} s ({len(a)}"
          f" episodes, seed {seeds[0]}); b / a = {mb / ma:.4f}; paired b - a = {md:+.4f} +-"
          f" {hd:.4f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
