"""An evaluation on disk: ``episodes.csv``, ``summary.json`` and ``aoi_over_time.png``, the
same files for every controller (heuristic, learned or MFG), so that reports read them alike."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

from mfg.runs.results import package_versions, write_json
from mfg.system.scenario import Scenario
from rl.bound import bounds_of, too_large
from rl.evaluate import EvalResult
from rl.floor import floor_of
from rl.plots import plot_aoi_over_time


def write_episodes_csv(path: Path, res: EvalResult) -> None:
    """``episodes.csv``: one row per evaluation episode (average and peak AoI, clipped actions)."""
    with path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["episode", "avg_aoi", "peak_aoi", "clipped_actions"])
        for k, (a, p, c) in enumerate(zip(res.avg_aoi, res.peak_aoi, res.clipped, strict=True)):
            w.writerow([k, f"{a:.6f}", f"{p:.6f}", int(c)])


def write_evaluation(folder: Path, res: EvalResult, scenario: Scenario, algo: str,
                     **extra: Any) -> dict:
    """Write the three files of an evaluation into ``folder``; returns the summary, which also
    gives the lower bounds of the evaluation's own episodes and the ratios of the average AoI
    to them: the relaxation floor (rl.floor, every poll succeeds), the bound on every policy
    and the bound on hovering policies (rl.bound, from the episodes' initial ages and UAV
    starts)."""
    write_episodes_csv(folder / "episodes.csv", res)
    plot_aoi_over_time(folder / "aoi_over_time.png", res.costs, scenario.slot, algo)
    summary = {"algo": algo, "seed": scenario.seed, **res.summary(),
               **lower_bounds(res, scenario), **extra, "versions": package_versions()}
    write_json(folder / "summary.json", summary)
    return summary


def lower_bounds(res: EvalResult, scenario: Scenario) -> dict:
    """The summary's lower bounds and the ratios to them; the bound and the hover bound are
    null, with ``bound_note`` saying why, where the evaluation is too large for them."""
    floor = floor_of(res.initial_aoi, scenario).mean
    fields: dict[str, Any] = {"floor_avg_aoi_mean": floor, "ratio_to_floor": res.mean / floor}
    why = too_large(scenario, len(res.avg_aoi))
    if why is not None:
        return {**fields, "bound_avg_aoi_mean": None, "hover_bound_avg_aoi_mean": None,
                "ratio_to_bound": None, "bound_note": why}
    bounds = bounds_of(res, scenario).summary()
    return {**fields, "bound_avg_aoi_mean": bounds["bound_avg_aoi_mean"],
            "hover_bound_avg_aoi_mean": bounds["hover_bound_avg_aoi_mean"],
            "ratio_to_bound": res.mean / bounds["bound_avg_aoi_mean"]}


def print_evaluation(algo: str, res: EvalResult, out: str | Path) -> None:
    """One line on stdout: the average AoI with its 95% CI, the episode count and the folder."""
    print(f"{algo}: average AoI {res.mean:.3f} ± {res.ci95:.3f} s (95% CI,"
          f" {len(res.avg_aoi)} episodes) -> {out}")
