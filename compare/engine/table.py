"""The merged table: one row per planned cell, read back from disk, written as
``results.csv`` and ``results.json``."""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from typing import Any

from compare.engine.cells import inspect_cell
from compare.engine.folder import SweepDir
from compare.engine.planning import Job
from mfg.runs.results import write_json, write_text

METRICS = ("avg_aoi_mean", "avg_aoi_ci95", "peak_aoi_mean", "peak_aoi_ci95", "episodes")


def table(jobs: Sequence[Job], sweep: SweepDir) -> list[dict[str, Any]]:
    """One row per planned cell, in plan order, read back from disk: only cells whose folder
    checks out carry metrics; the others are ``failed`` (with why) or ``missing``."""
    rows = []
    for job in jobs:
        c = job.cell
        row: dict[str, Any] = {"experiment": c.experiment, "method": c.method}
        row |= dict(c.settings)
        row |= {"seed": c.seed, "status": "missing"} | dict.fromkeys(METRICS, None)
        row |= {"wall_time_s": None, "folder": None, "error": ""}
        state = inspect_cell(sweep.cell(job.key), job)
        if state.valid:
            assert state.summary is not None and state.marker is not None
            row |= {m: state.summary.get(m) for m in METRICS}
            row |= {"status": "done", "wall_time_s": state.marker.get("wall_time_s"),
                    "folder": f"cells/{job.key}"}
        elif (error := sweep.failure_error(job.key)) is not None:
            row |= {"status": "failed", "error": error}
        rows.append(row)
    return rows


def write_table(rows: list[dict[str, Any]], sweep: SweepDir, meta: dict[str, Any]) -> None:
    """``results.csv`` (floats with every digit) and ``results.json`` (the rows, counts, columns
    and ``meta``)."""
    columns = list(dict.fromkeys(k for row in rows for k in row))
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        # repr keeps every digit: the CSV reproduces the JSON's floats exactly.
        writer.writerow({k: ("" if v is None else repr(v) if isinstance(v, float) else v)
                         for k, v in row.items()})
    write_text(sweep.root / "results.csv", buf.getvalue())
    write_json(sweep.root / "results.json", meta | {"counts": counts(rows), "columns": columns,
                                                    "rows": rows})


def counts(rows: Sequence[dict[str, Any]]) -> dict[str, int]:
    """How many rows are done, failed and missing."""
    return {s: sum(r["status"] == s for r in rows) for s in ("done", "failed", "missing")}
