"""Raw per-seed results in marl-eval's JSON layout (instadeepai/marl-eval, "Data Structure for
Raw Experiment data"), so that others can aggregate our runs with their tools:

    {environment: {task: {algorithm: {run: {
        "step_0": {"step_count": int, metric: [one value per evaluation episode]},
        "absolute_metrics": {metric: [one value per evaluation episode]}}}}}}

One run per training seed (named ``seed_K``), one logged step per run: the final evaluation on
the common-random-number episodes, with ``step_count`` = the environment steps (slots) the run
trained for (0 for a controller that does not learn). marl-eval aggregates every metric as
higher-is-better, so beside ``avg_aoi`` (s, lower is better) we export ``neg_avg_aoi`` = −AoI.
Its protocol asks ``absolute_metrics`` for 10x the episodes of a logged step; we evaluate
every run once, on the common-random-number episodes, so they hold the same episodes as
``step_0`` (the report says so).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mfg.runs.results import write_text

ENVIRONMENT = "mfaoi"
METRICS = ("avg_aoi", "neg_avg_aoi")
STEP = "step_0"


DECIMALS = 6  # microseconds of AoI: far below any episode's spread


def run_entry(avg_aoi: Sequence[float], trained_slots: int) -> dict[str, Any]:
    """One run: its per-episode metrics at the single logged step and as absolute metrics."""
    aoi = [round(float(a), DECIMALS) for a in avg_aoi]
    metrics = {"avg_aoi": aoi, "neg_avg_aoi": [-a for a in aoi]}
    return {STEP: {"step_count": int(trained_slots), **metrics}, "absolute_metrics": metrics}


Runs = Mapping[str, Mapping[int, tuple[Sequence[float], int]]]


def marl_eval_document(tasks: Mapping[str, Runs]) -> dict[str, Any]:
    """``tasks[task][algorithm][seed] = (per-episode avg AoI, trained slots)`` as marl-eval's
    dict; one task per problem (marl-eval normalises and aggregates within a task, so the full
    task and its discrete variant must not share one)."""
    return {ENVIRONMENT: {task: {
        algo: {f"seed_{seed}": run_entry(aoi, slots)
               for seed, (aoi, slots) in sorted(seeds.items())}
        for algo, seeds in runs.items()} for task, runs in tasks.items() if runs}}


def write_marl_eval(path: Path, tasks: Mapping[str, Runs]) -> None:
    """Write :func:`marl_eval_document` as strict compact JSON, atomically (a data file for
    tools: compact, it is a third the size of an indented one)."""
    write_text(path, json.dumps(marl_eval_document(tasks), allow_nan=False,
                                separators=(",", ":")) + "\n")


def check_marl_eval(doc: Mapping[str, Any]) -> None:
    """Raise ValueError unless ``doc`` has marl-eval's structure and the equal shapes its
    aggregation needs (every algorithm the same runs, every metric list the same length)."""
    def fail(msg: str) -> None:
        raise ValueError(f"not a marl-eval document: {msg}")

    for env, tasks in doc.items():
        for task, algos in tasks.items():
            shapes = set()
            for algo, runs in algos.items():
                for run, entry in runs.items():
                    where = f"{env}/{task}/{algo}/{run}"
                    steps = [k for k in entry if k.startswith("step_")]
                    if not steps or "absolute_metrics" not in entry:
                        fail(f"{where} needs step_K entries and absolute_metrics")
                    for step in steps:
                        if not isinstance(entry[step].get("step_count"), int):
                            fail(f"{where}/{step} lacks an integer step_count")
                    lengths = tuple(len(entry[s][m]) for s in steps for m in METRICS)
                    if not all(np.isfinite(entry[s][m]).all() for s in steps for m in METRICS):
                        fail(f"{where} has non-finite metrics")
                    shapes.add((len(runs), len(steps), lengths))
            if len(shapes) > 1:
                fail(f"{env}/{task}: algorithms differ in runs, steps or episodes {shapes}")
