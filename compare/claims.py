"""The paper's headline numbers beside ours, computed from whichever experiments ran.

Every claim is a relative reduction of the average AoI, 1 − AoI(a) / AoI(b). Ours is computed
per seed (both methods evaluated on the same seeded episodes: common random numbers) and
reported as mean ± 95% CI over seeds (one seed: no CI)."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from compare.figures import CellResult
from rl.evaluate import mean_ci95

# (claim, paper value, experiment, method a, method b, which cells)
Claim = tuple[str, float, str, str, str, Callable[[CellResult], bool]]


def _at(key: str, value) -> Callable[[CellResult], bool]:
    return lambda r: r.settings.get(key) == value


def _any(r: CellResult) -> bool:
    return True


CLAIMS: list[Claim] = [
    ("MF-HPPO below MADQN, up to (abstract)", 0.45, "fig3a_uavs", "mfhppo", "madqn", _any),
    ("MF-HPPO below random (RSTD), up to (abstract)", 0.57, "fig3a_uavs", "mfhppo", "rstd",
     _any),
    ("J = 400, I = 20: MF-HPPO below RSTD (Fig. 3b)", 0.38, "fig3b_sensors", "mfhppo", "rstd",
     _at("num_sensors", 400)),
    ("J = 400, I = 20: MF-HPPO below NAMAS (Fig. 3b)", 0.33, "fig3b_sensors", "mfhppo",
     "namas", _at("num_sensors", 400)),
    ("J = 400, I = 20: MF-HPPO below MADQN (Fig. 3b)", 0.17, "fig3b_sensors", "mfhppo",
     "madqn", _at("num_sensors", 400)),
]


def reductions(rows: list[CellResult], a: str, b: str, where: Callable[[CellResult], bool]
               ) -> dict[tuple, list[float]]:
    """1 − AoI(a)/AoI(b) per grid point, one value per seed both methods finished."""
    def key(r: CellResult) -> tuple:
        return tuple(sorted(r.settings.items()))

    base = {(key(r), r.seed): r.summary["avg_aoi_mean"] for r in rows
            if r.method == b and where(r)}
    out: dict[tuple, list[float]] = {}
    for r in rows:
        if r.method == a and where(r) and (key(r), r.seed) in base:
            out.setdefault(key(r), []).append(1.0 - r.summary["avg_aoi_mean"] /
                                              base[(key(r), r.seed)])
    return out


def _pct(values: list[float]) -> str:
    m, h = mean_ci95(np.array(values))
    return f"{100 * m:.0f}%" + ("" if not math.isfinite(h) else f" ± {100 * h:.0f}%")


def _drop_with_swarm_size(rows: list[CellResult], method: str) -> str:
    """MF-HPPO's (or MADQN's) AoI reduction from I = 1 to I = 30 (Fig. 3a: 61% and 37%)."""
    one = {r.seed: r.summary["avg_aoi_mean"] for r in rows
           if r.method == method and r.settings.get("num_uavs") == 1}
    many = {r.seed: r.summary["avg_aoi_mean"] for r in rows
            if r.method == method and r.settings.get("num_uavs") == 30}
    vals = [1.0 - many[s] / one[s] for s in one if s in many]
    return _pct(vals) if vals else "not run"


def claims_table(results: dict[str, tuple[object, list[CellResult]]]) -> str:
    """The index page's Markdown table: each headline claim of the paper beside our reduction
    (mean ± 95% CI over seeds), or ``not run``."""
    lines = ["| claim | paper | ours (mean ± 95% CI over seeds) |", "|---|---|---|"]
    for text, paper, exp, a, b, where in CLAIMS:
        rows = results.get(exp, (None, []))[1]
        red = reductions(rows, a, b, where)
        if not red:
            ours = "not run"
        else:
            best = max(red.items(), key=lambda kv: np.mean(kv[1]))
            where_txt = ", ".join(f"{k}={v}" for k, v in best[0] if k in ("num_uavs",
                                                                          "num_sensors"))
            ours = _pct(best[1]) + (f" (at {where_txt})" if where_txt else "")
        lines.append(f"| {text} | {100 * paper:.0f}% | {ours} |")
    rows = results.get("fig3a_uavs", (None, []))[1]
    lines.append("| AoI reduction from I = 1 to I = 30, MF-HPPO (Fig. 3a) | 61% | "
                 f"{_drop_with_swarm_size(rows, 'mfhppo')} |")
    lines.append("| AoI reduction from I = 1 to I = 30, MADQN (Fig. 3a) | 37% | "
                 f"{_drop_with_swarm_size(rows, 'madqn')} |")
    return "\n".join(lines) + "\n"
