"""Where the learner's teacher loses (issue 34): the teacher that ``ppo.guide = auto`` picks
on a scenario of ``benchmarks/learner_targets.py``, scored on the 100 evaluation episodes of
seed 0 beside the lower bounds of rl/bound.py on the same episodes (``bound``: every policy;
``hover_bound``: policies that hover), with the AoI per tenth of the episode against the
hovering matching heuristic's, and one JSON line per scenario.

    python benchmarks/teacher_gap.py depot|field2500|corner [--solution-dir DIR] [--probes]
    python benchmarks/teacher_gap.py depot|field2500|corner --flights
    python benchmarks/teacher_gap.py depot|field2500|corner --horizon

If the teacher is within 1% of ``bound``, no learner can beat it by the 1% of issue 34 there.
The search's equilibrium is solved into DIR (default runs/gap_SCENARIO/teacher_mfg; reused
when it holds a solution). ``--probes`` (an equilibrium teacher only) instead scores, on the
search's own 32 episodes (``rl.auto_guide.score``, tag 2), the teacher beside the simple
deviations a learner could find from it: its speed scaled by k (all episode, or the first
slots only), each UAV hovering in a slot where its assigned sensor's link is at least p, and
the assignment scored by every weight of rl.indices. ``--flights`` instead prints the best
fixed-fraction matching flight (the default weight) on the evaluation episodes, the hand rule
every learner row is held against (its per-episode AoI into runs/flight_SCENARIO.csv).
``--horizon`` instead prints, on the evaluation episodes, the teacher's and the hovering
matching heuristic's team cost discounted from slot 0 (sum of gamma^t c(t), c the mean AoI of
slot t) for each gamma of ``GAMMAS``: where hovering is the cheaper under a learner's discount
but the dearer undiscounted, that discount points PPO's gradient away from the teacher's
flight.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from learner_targets import EVAL_EPISODES, EVAL_SEED, SCENARIOS, best_flight  # noqa: E402

from compare.stats import mean_ci95  # noqa: E402
from mfg.runs.config import from_mapping  # noqa: E402
from mfg.system.scenario import Scenario  # noqa: E402
from rl.auto_guide import score, settle_guide  # noqa: E402
from rl.bound import bounds_of  # noqa: E402
from rl.evaluate import evaluate  # noqa: E402
from rl.guide import load_guide  # noqa: E402
from rl.heuristics import HeuristicConfig  # noqa: E402
from rl.indices import WEIGHT_NAMES  # noqa: E402
from rl.methods import make_heuristic  # noqa: E402
from rl.train_config import PPOConfig  # noqa: E402

GAMMAS = (0.9, 0.95, 0.99, 1.0)


def discounted(costs: np.ndarray, gamma: float) -> float:
    """Mean over the episodes of sum_t gamma^t c(t), ``costs`` (slots, episodes)."""
    return float((gamma ** np.arange(costs.shape[0]) @ costs).mean())


class Deviation:
    """The teacher's action with its speed scaled by ``scale`` before slot ``until``, and
    zero for a UAV whose assigned sensor's link from where it is is at least ``hover_link``."""

    def __init__(self, teacher, scale: float = 1.0, until: int = 10**9,
                 hover_link: float = 2.0) -> None:
        self.teacher, self.scale, self.until, self.hover_link = teacher, scale, until, hover_link

    def reset(self, core, rng) -> None:
        self.teacher.reset(core, rng)

    def act(self, core):
        heading, speed, sensor = self.teacher.act(core)
        if core.state.t < self.until:
            speed = np.minimum(speed * self.scale, core.scenario.v_max)
        link = core.p_link(np.linalg.norm(core.state.pos - core.sensors[sensor], axis=-1))
        return heading, np.where(link >= self.hover_link, 0.0, speed), sensor


def probes(cfg, train: Scenario) -> dict[str, float]:
    """Mean AoI (s) of the equilibrium teacher and its deviations on the search's episodes."""
    from mfg.solution_file import load_solution, read_value
    from rl.mfg_policy import MFGPolicy

    where = Path(cfg.guide_solution)
    sol = load_solution(where)
    sol = replace(sol, u=read_value(where, sol, str(where)))
    motion = "lookahead" if cfg.guide_teacher == "mfg-lookahead" else "feedback"

    def teacher(weight: str = "maxweight"):
        return MFGPolicy(sol, polling="matching", motion=motion, weight=weight)

    c = {"teacher": teacher()}
    c.update({f"speed x{k}": Deviation(teacher(), scale=k) for k in (0.7, 0.85, 1.15, 1.3)})
    c.update({f"speed x{k}, first {n} slots": Deviation(teacher(), scale=k, until=n)
              for k in (0.5, 1.5) for n in (4, 10)})
    c.update({f"hover at link >= {p}": Deviation(teacher(), hover_link=p)
              for p in (0.95, 0.85, 0.7)})
    c.update({f"weight {w}": teacher(w) for w in WEIGHT_NAMES if w != "maxweight"})
    return score(c, train, 32, 0, tag=2)


def tenths(costs: np.ndarray) -> list[float]:
    """Mean AoI (s) over each tenth of the episode's slots, over the episodes."""
    return [float(c.mean()) for c in np.array_split(costs, 10, axis=0)]


def main() -> None:
    torch.set_num_threads(1)
    ap = argparse.ArgumentParser()
    ap.add_argument("scenario", choices=sorted(SCENARIOS))
    ap.add_argument("--solution-dir", type=Path, default=None)
    ap.add_argument("--probes", action="store_true")
    ap.add_argument("--flights", action="store_true")
    ap.add_argument("--horizon", action="store_true")
    args = ap.parse_args()
    if args.flights:
        ev = from_mapping(Scenario, {**SCENARIOS[args.scenario], "seed": EVAL_SEED})
        frac, flights = best_flight(ev)
        Path("runs").mkdir(exist_ok=True)  # per episode, for paired differences
        np.savetxt(f"runs/flight_{args.scenario}.csv", flights[frac].avg_aoi)
        print(json.dumps({"scenario": args.scenario, "best_fraction": frac,
                          "best": flights[frac].mean, "best_ci": flights[frac].ci95,
                          "all": {str(f): r.mean for f, r in flights.items()},
                          "load": os.getloadavg()[0]}), flush=True)
        return
    folder = args.solution_dir or Path("runs") / f"gap_{args.scenario}" / "teacher_mfg"
    train = from_mapping(Scenario, {**SCENARIOS[args.scenario], "seed": 0})
    t0 = time.perf_counter()
    cfg = PPOConfig()
    if (folder / "solution.npz").exists():
        cfg = PPOConfig(guide_solution=str(folder))
    cfg, found = settle_guide(train, cfg, 0, solution_dir=folder)
    search_s = time.perf_counter() - t0
    if args.probes:
        if not cfg.guide_teacher.startswith("mfg"):
            raise SystemExit(f"the teacher is {found.choice}: --probes needs an equilibrium")
        found_probes = {k: round(v, 4) for k, v in probes(cfg, train).items()}
        print(json.dumps({"scenario": args.scenario, "choice": found.choice,
                          "probes": found_probes, "load": os.getloadavg()[0]}), flush=True)
        return
    ev = from_mapping(Scenario, {**SCENARIOS[args.scenario], "seed": EVAL_SEED})
    guide = load_guide(cfg, train)
    teacher = evaluate(guide.controller(), ev, EVAL_EPISODES, EVAL_SEED)
    hover = evaluate(make_heuristic("matching", HeuristicConfig()), ev, EVAL_EPISODES, EVAL_SEED)
    if args.horizon:
        print(json.dumps({"scenario": args.scenario, "choice": found.choice if found else None,
                          **{f"gamma {g}": {"teacher": round(discounted(teacher.costs, g), 3),
                                            "hover": round(discounted(hover.costs, g), 3)}
                             for g in GAMMAS}, "load": os.getloadavg()[0]}), flush=True)
        return
    b = bounds_of(teacher, ev)
    gap, gap_h = mean_ci95(teacher.avg_aoi - b.bound)
    print(json.dumps({
        "scenario": args.scenario, "choice": found.choice if found else None,
        "teacher": teacher.mean, "teacher_ci": teacher.ci95, "hover_matching": hover.mean,
        "bound": float(b.bound.mean()), "hover_bound": float(b.hover_bound.mean()),
        "floor": float(b.floor.mean()),
        "teacher_over_bound_pct": 100 * gap / float(b.bound.mean()), "gap_ci": gap_h,
        "teacher_tenths": tenths(teacher.costs), "hover_tenths": tenths(hover.costs),
        "search_s": search_s, "bound_s": b.seconds, "load": os.getloadavg()[0]}), flush=True)


if __name__ == "__main__":
    main()
