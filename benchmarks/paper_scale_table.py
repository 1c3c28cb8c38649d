"""Paired (common-random-number) comparison of the I = 20 runs of paper_scale_runs.sh: each
run's average AoI (mean ± 95% CI over the same evaluation episodes) and its paired difference
to a reference run (first argument), in seconds and percent.

    cd RUNS && python paper_scale_table.py i20_rstd i20_namas ... i20_mfhppo
"""

import csv
import sys
from pathlib import Path

import numpy as np

from compare.stats import mean_ci95


def main() -> None:
    ref, *runs = sys.argv[1:]
    data = {}
    for p in [ref, *runs]:
        with open(Path(p, "episodes.csv"), encoding="utf-8") as fh:
            data[p] = np.array([float(r["avg_aoi"]) for r in csv.DictReader(fh)])
    print(f"| run | average AoI (s), mean ± 95% CI | run − {ref}, paired ± 95% CI | vs {ref} |")
    print("|---|---|---|---|")
    for p in [ref, *runs]:
        m, h = mean_ci95(data[p])
        d, dh = mean_ci95(data[p] - data[ref])
        print(f"| {p} | {m:.3f} ± {h:.3f} | {d:+.3f} ± {dh:.3f} |"
              f" {100 * d / data[ref].mean():+.1f}% |")


if __name__ == "__main__":
    main()
