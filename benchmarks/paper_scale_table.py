"""Paired (common-random-number) comparison of the I = 20 runs of paper_scale_runs.sh: mean ±
95% CI of each run's average AoI and the paired difference MF-HPPO − run (same episodes).

    cd RUNS && python paper_scale_table.py i20_rstd i20_namas ... i20_mfhppo
"""
import csv
import sys
from pathlib import Path

import numpy as np

from rl.evaluate import mean_ci95

runs = [p for p in sys.argv[1:] if Path(p, "episodes.csv").exists()]
data = {}
for p in runs:
    with open(Path(p, "episodes.csv"), encoding="utf-8") as fh:
        data[p] = np.array([float(r["avg_aoi"]) for r in csv.DictReader(fh)])
ref = data.get("i20_mfhppo")
print("| run | average AoI (s), mean ± 95% CI | MF-HPPO − run, paired, ± 95% CI"
      " | MF-HPPO vs run |")
print("|---|---|---|---|")
for p in runs:
    m, h = mean_ci95(data[p])
    d, dh = mean_ci95(ref - data[p]) if ref is not None else (np.nan, np.nan)
    print(f"| {p} | {m:.3f} ± {h:.3f} | {d:+.3f} ± {dh:.3f} | {100 * d / m:+.1f}% |")
