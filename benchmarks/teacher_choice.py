"""Which of the matching equilibrium's controllers ``ppo.guide = auto`` makes the residual's
teacher (rl.auto_guide.smooth_teacher): on the search's own 32 episodes (the stream of the
training seed, tag 2; the equilibrium solved as the search solves it), every lookahead
horizon against the feedback v*, as a paired difference with its 95% CI (Student-t, as
the search's), and the choice.
A lookahead displaces the feedback only where its CI lies below 0.

    python benchmarks/teacher_choice.py corner --seed 3
    python benchmarks/teacher_choice.py depot --scenario-set sampling_rate=0.5

Prints one JSON line.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from learner_targets import SCENARIOS  # noqa: E402

from mfg.runs.intervals import mean_ci95  # noqa: E402
from rl.auto_guide import (  # noqa: E402
    SEARCH_EPISODES,
    mfg_candidates,
    slot_costs,
    smooth_teacher,
)
from rl.train_run import resolve_configs  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenario", choices=SCENARIOS)
    ap.add_argument("--seed", type=int, default=0, help="the training seed (the search's stream)")
    ap.add_argument("--scenario-set", dest="scenario_sets", metavar="KEY=V", action="append",
                    default=[])
    args = ap.parse_args()
    overrides = [*(f"{k}={v}" for k, v in SCENARIOS[args.scenario].items()),
                 *args.scenario_sets, "seed=0"]
    scenario, cfg = resolve_configs("mfhppo", "default", None, overrides)
    with tempfile.TemporaryDirectory() as where:
        _, candidates = mfg_candidates(scenario, cfg, Path(where) / "mfg")
        costs = slot_costs(candidates, scenario, SEARCH_EPISODES, args.seed, tag=2)
    per_episode = {name: c.mean(axis=0) for name, c in costs.items()}
    feedback = per_episode["mfg"]
    rows = {}
    for name, aoi in per_episode.items():
        diff, half = mean_ci95(aoi - feedback) if name != "mfg" else (0.0, 0.0)
        rows[name] = {"mean": float(aoi.mean()),
                      "minus_feedback_pct": 100 * diff / float(feedback.mean()),
                      "ci_pct": 100 * half / float(feedback.mean())}
    best = min(per_episode, key=lambda n: per_episode[n].mean())
    print(json.dumps({"scenario": args.scenario, "scenario_sets": args.scenario_sets,
                      "seed": args.seed, "candidates": rows, "best": best,
                      "teacher": smooth_teacher(per_episode, best)}))


if __name__ == "__main__":
    main()
