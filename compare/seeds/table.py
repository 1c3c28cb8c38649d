"""The records of a multi-seed folder read back: every finished cell's ``result.json`` of its
plan (:func:`read_table`), as the per-seed scores that the aggregate, the claims
(:func:`samples`) and the figures use; nothing runs here.
"""

from __future__ import annotations

import csv
import io
import json
import os
import platform
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from compare.pages.claims import SCENARIO_KEYS, Sample, context
from compare.seeds.cells import CELLS, RESULT, cell_folder, checked_result, has_result
from compare.seeds.plan import Plan, load_plan
from mfg.runs.config import UserInputError
from rl.bound import evaluation_bounds, too_large
from rl.floor import relaxation_floor
from rl.methods import Kind, variant


# Aggregation
@dataclass
class Table:
    """Every finished run of a plan: ``aoi[method][seed]`` per-episode average AoI."""

    plan: Plan
    out: Path
    results: dict[str, dict[int, dict[str, Any]]] = field(default_factory=dict)

    def scores(self, method: str) -> np.ndarray:
        """(runs, 1) per-seed mean AoI (one task)."""
        return np.array([[r["avg_aoi_mean"]] for _, r in sorted(self.results[method].items())])

    def episodes(self, method: str) -> np.ndarray:
        """(runs, K) per-episode AoI."""
        return np.array([r["avg_aoi"] for _, r in sorted(self.results[method].items())])

    @cached_property
    def floor_mean(self) -> float:
        """The relaxation floor's mean over the plan's evaluation episodes (rl.floor: the
        episodes the runs are scored on; under ``per_seed`` the mean over the seeds' own)."""
        plan = self.plan
        floors = [relaxation_floor(plan.scenario(s), plan.eval_episodes, s).mean
                  for s in plan.eval_seeds]
        return floors[0] if len(floors) == 1 else float(np.mean(floors))

    @cached_property
    def bound_mean(self) -> float:
        """The lower bound on every policy's average AoI over the plan's evaluation episodes
        (rl.bound: the relaxation of each UAV's one poll per slot, links at their best
        reachable; never below the floor), averaged like :attr:`floor_mean`; NaN where the
        evaluation is too large for it (rl.bound.too_large)."""
        plan = self.plan
        if any(too_large(plan.scenario(s), plan.eval_episodes) for s in plan.eval_seeds):
            return float("nan")
        bounds = [float(evaluation_bounds(plan.scenario(s), plan.eval_episodes, s).bound.mean())
                  for s in plan.eval_seeds]
        return bounds[0] if len(bounds) == 1 else float(np.mean(bounds))


def csv_text(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A CSV table (floats to 6 significant digits), as every seeds and figures file is."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        w.writerow([f"{v:.6g}" if isinstance(v, float) else v for v in r])
    return buf.getvalue()


def samples(table: Table) -> list[Sample]:
    """The plan's finished methods as claim samples (:mod:`compare.pages.claims`), one scenario."""
    scenario = table.plan.scenario(table.plan.eval_seed)
    where = tuple((k, getattr(scenario, k)) for k in SCENARIO_KEYS)
    rest = context(dict(table.plan.settings))
    return [Sample(str(table.out), where, m, table.scores(m)[:, 0], table.plan.episodes_for(m),
                   tuple(tuple((float(e), float(a)) for e, a in r["curve"])
                         for _, r in sorted(table.results[m].items()) if r["curve"]),
                   context=rest, floor=table.floor_mean, evaluation=table.plan.evaluation)
            for m in table.plan.methods if m in table.results]


def read_tables(out: Path) -> list[Table]:
    """A seeds folder's tables: its own, or one per point of its plan's grid that has a
    finished run (the subfolders of :meth:`compare.seeds.plan.Plan.points`)."""
    plan = load_plan(out / "plan.toml") if (out / "plan.toml").is_file() else None
    if plan is None or not plan.grid:
        return [read_table(out)]
    tables = [read_table(out / p.name) for p in plan.points()
              if any((out / p.name / CELLS).glob(f"*/{RESULT}"))]
    if not tables:
        raise UserInputError(f"{str(out)!r} holds no finished run of its plan")
    return tables


def read_table(out: Path) -> Table:
    """The finished runs of a seeds folder, read back (nothing runs); a folder that is not a
    seeds folder, or holds no finished run, is one line, exit 2."""
    if not (out / "plan.toml").is_file():
        raise UserInputError(f"{str(out)!r} is not a folder of mfaoi-compare seeds (no"
                             " plan.toml)")
    plan = load_plan(out / "plan.toml")
    table = Table(plan, out)
    for name in plan.methods:
        for seed in plan.seeds_for(name):
            cell = cell_folder(out, name, plan.episodes_for(name), seed)
            if has_result(cell):
                table.results.setdefault(name, {})[seed] = checked_result(cell / RESULT, plan,
                                                                           name, seed)
    if not table.results:
        raise UserInputError(f"{str(out)!r} holds no finished run of its plan")
    return table


def run_seconds(out: Path, method: str, result: dict[str, Any]) -> float:
    """A run's training time over all its sessions: a resumed learner's iterations are summed
    from its metrics.csv (``train_seconds`` is the last session's wall time only)."""
    metrics = cell_folder(out, method, result["train_episodes"], result["seed"]) / "metrics.csv"
    if variant(method).kind is not Kind.LEARNER or not metrics.is_file():
        return float(result["train_seconds"])
    try:
        rows = csv.DictReader(metrics.read_text(encoding="utf-8").splitlines())
        return float(sum(float(r["seconds"]) for r in rows))
    except (KeyError, TypeError, ValueError, UnicodeDecodeError):
        raise UserInputError(f"{str(metrics)!r} is malformed: expected a CSV with a numeric"
                             " 'seconds' column") from None


def code_line(tables: Sequence[Table]) -> str:
    """Which commits of this code made the finished runs (each run's ``versions.json``), for
    a page: runs resumed or copied from records of other code are named, not hidden."""
    made: Counter[str] = Counter()
    for table in tables:
        for name, runs in table.results.items():
            for seed in runs:
                path = cell_folder(table.out, name, table.plan.episodes_for(name), seed)
                try:
                    versions = json.loads((path / "versions.json").read_text(encoding="utf-8"))
                except (OSError, ValueError):
                    versions = {}
                commit = versions.get("mfaoi_commit") if isinstance(versions, dict) else None
                made[commit if isinstance(commit, str) else "not recorded"] += 1
    if not made:
        return ""
    if len(made) == 1:
        (commit, runs), = made.items()
        return f"Code: commit {commit} (all {runs} runs)."
    return "Code: commits " + ", ".join(f"{c} ({n} runs)" for c, n in made.most_common()) + "."


def environment_line() -> str:
    """The machine, Python and the load, for the page."""
    return (f"{platform.machine()} ({os.cpu_count()} CPUs), Python {platform.python_version()},"
            f" load {os.getloadavg()[0]:.2f} at the end")
