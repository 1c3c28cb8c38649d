"""Per-UAV deviations from the equilibrium teacher (issue 34): what a learner that sets its
flight per UAV from what it sees could gain over the teacher ``ppo.guide = auto`` picks.
Scores, on the search's own 32 episodes (``rl.auto_guide.score``, tag 2: common random
numbers), the teacher beside

- ``toward w``: its heading turned toward the UAV's assigned sensor by the fraction w (what
  ``ppo.heading = toward`` lets the network set per UAV; w = 1 flies at the sensor, never past
  it), for every UAV, or only within ``near`` m of the sensor, or only before slot ``until``;
- ``spread k, r``: its heading pushed away from the other UAVs within r m (weight
  k (1 - d / r) per neighbour): the mean-field motion ignores where the others are;
- ``ranked a``: its speed times 1 + a x the UAV's rank in [-1, 1] by its assigned sensor's
  distance (the nearest slowest): some UAVs stay and serve, the others fly out;
- ``staggered n``: the same ranking decides when a UAV leaves, the farthest first, the
  nearest after n slots.

    python benchmarks/teacher_per_uav.py corner|depot|field2500

The teacher is the equilibrium's controller of runs/gap_SCENARIO/teacher_mfg (the search's
40-iteration solve, written by ``benchmarks/teacher_gap.py SCENARIO``; solved here when
absent) with the motion the search picks there (``MOTIONS``). One JSON line: each
candidate's mean AoI (s) and its difference from the teacher in %.
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from learner_targets import SCENARIOS  # noqa: E402

from mfg.runs.config import from_mapping  # noqa: E402
from mfg.solution_file import load_solution, read_value  # noqa: E402
from mfg.system.scenario import Scenario  # noqa: E402
from rl.auto_guide import score, solve_teacher  # noqa: E402
from rl.mfg_policy import MFGPolicy  # noqa: E402

MOTIONS = {"corner": "feedback", "depot": "feedback", "field2500": "lookahead"}


def wrap(angle: np.ndarray) -> np.ndarray:
    return np.remainder(angle + np.pi, 2 * np.pi) - np.pi


def distance_rank(core, sensor: np.ndarray) -> np.ndarray:
    """(B, I) each UAV's rank in [-1, 1] by its assigned sensor's distance (nearest -1)."""
    dist = np.linalg.norm(core.sensors[sensor] - core.state.pos, axis=-1)
    order = np.argsort(np.argsort(dist, axis=-1), axis=-1)
    return 2.0 * order / max(dist.shape[-1] - 1, 1) - 1.0


class PerUAV:
    """The teacher with one of the module's deviations (``kind``, its parameters)."""

    def __init__(self, teacher: MFGPolicy, kind: str, w: float = 0.0, near: float = np.inf,
                 until: int = 10**9, k: float = 0.0, r: float = 1.0, a: float = 0.0,
                 n: int = 0) -> None:
        self.teacher, self.kind = teacher, kind
        self.w, self.near, self.until, self.k, self.r, self.a, self.n = w, near, until, k, r, a, n

    def reset(self, core, rng) -> None:
        self.teacher.reset(core, rng)

    def act(self, core):
        heading, speed, sensor = self.teacher.act(core)
        delta = core.sensors[sensor] - core.state.pos
        dist = np.linalg.norm(delta, axis=-1)
        if self.kind == "toward":
            on = (dist < self.near) & (core.state.t < self.until)
            turn = np.where(on, self.w, 0.0)
            heading = heading + turn * wrap(np.arctan2(delta[..., 1], delta[..., 0]) - heading)
            if self.w >= 1.0:
                speed = np.where(on, np.minimum(speed, dist / core.scenario.slot), speed)
        elif self.kind == "spread":
            pos = core.state.pos
            away = pos[:, :, None, :] - pos[:, None, :, :]
            gap = np.linalg.norm(away, axis=-1)
            weight = np.clip(1.0 - gap / self.r, 0.0, None)
            np.einsum("bii->bi", weight)[:] = 0.0
            push = (weight[..., None] * away / np.maximum(gap, 1e-9)[..., None]).sum(2)
            vec = np.stack([np.cos(heading), np.sin(heading)], -1) + self.k * push
            heading = np.arctan2(vec[..., 1], vec[..., 0])
        elif self.kind == "ranked":
            speed = np.minimum(speed * (1.0 + self.a * distance_rank(core, sensor)),
                               core.scenario.v_max)
        else:  # staggered departures
            leave = np.round((1.0 - distance_rank(core, sensor)) / 2.0 * self.n)
            speed = np.where(core.state.t >= leave, speed, 0.0)
        return heading, speed, sensor


def candidates(teacher) -> dict:
    c = {"teacher": teacher()}
    c.update({f"toward {w}": PerUAV(teacher(), "toward", w=w) for w in (0.15, 0.3, 0.5, 1.0)})
    c.update({f"toward 1 within {d} m": PerUAV(teacher(), "toward", w=1.0, near=d)
              for d in (100, 200, 400)})
    c.update({f"toward 0.5 before slot {u}": PerUAV(teacher(), "toward", w=0.5, until=u)
              for u in (8, 16)})
    c.update({f"spread {k}, {r} m": PerUAV(teacher(), "spread", k=k, r=r)
              for k, r in ((0.3, 60), (1.0, 60), (0.3, 120), (1.0, 120))})
    c.update({f"ranked {a}": PerUAV(teacher(), "ranked", a=a) for a in (0.2, 0.4)})
    c.update({f"staggered {n}": PerUAV(teacher(), "staggered", n=n) for n in (4, 8)})
    return c


def main() -> None:
    torch.set_num_threads(1)
    scen = sys.argv[1] if len(sys.argv) == 2 and sys.argv[1] in MOTIONS else None
    if scen is None:
        raise SystemExit(f"usage: teacher_per_uav.py {'|'.join(MOTIONS)}")
    train = from_mapping(Scenario, {**SCENARIOS[scen], "seed": 0})
    folder = Path("runs") / f"gap_{scen}" / "teacher_mfg"
    if not (folder / "solution.npz").exists():
        solve_teacher(train, folder)
    sol = load_solution(folder)
    sol = replace(sol, u=read_value(folder, sol, str(folder)))

    def teacher():
        return MFGPolicy(sol, polling="matching", motion=MOTIONS[scen])

    t0 = time.perf_counter()
    found = score(candidates(teacher), train, 32, 0, tag=2)
    base = found["teacher"]
    print(json.dumps({"scenario": scen, "motion": MOTIONS[scen],
                      "probes": {k: [round(v, 4), round(100 * (v / base - 1), 2)]
                                 for k, v in found.items()},
                      "seconds": time.perf_counter() - t0, "load": os.getloadavg()[0]}),
          flush=True)


if __name__ == "__main__":
    main()
