"""The rollout-improved teacher against the teacher itself (issue 34): the equilibrium
controller ``ppo.guide = auto`` picks on a scenario of ``benchmarks/learner_targets.py``
(of the two motions, the one with the lower AoI on the search's own 32 episodes), improved by
rollouts (:class:`rl.rollout_teacher.RolloutTeacher`: per UAV, the base action against other
speeds, each scored on sampled futures of the teacher's own stream), both flown on the
evaluation episodes of seed 0 (common random numbers); prints the paired difference with its
95% CI, the share of UAV-slots that deviated and the seconds per episode, one JSON line.

    python benchmarks/rollout_teacher.py depot|field2500|corner [--episodes 100]
        [--slots 10] [--samples 4] [--speeds 0,0.5,1] [--horizon 0] [--margin 1]
        [--model sampled|expected] [--commit 1] [--noise E]

``--noise E`` instead prints the split-half test of the rollouts' signal (``split_half``).
The equilibrium is the search's own 40-iteration solve in runs/gap_SCENARIO/teacher_mfg
(written by benchmarks/teacher_gap.py, or here when missing).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from learner_targets import EVAL_EPISODES, EVAL_SEED, SCENARIOS  # noqa: E402

from compare.stats import mean_ci95  # noqa: E402
from mfg.runs.config import from_mapping  # noqa: E402
from mfg.system.scenario import Scenario  # noqa: E402
from rl.auto_guide import score, solve_teacher  # noqa: E402
from rl.evaluate import evaluate  # noqa: E402
from rl.rollout_teacher import RolloutSettings, RolloutTeacher  # noqa: E402


def equilibrium(folder: Path, train: Scenario):
    """The search's equilibrium (solved into ``folder`` when missing), with its value."""
    from mfg.solution_file import load_solution
    from rl.mfg_policy import with_value

    if not (folder / "solution.npz").exists():
        solve_teacher(train, folder)
    return with_value(folder, load_solution(folder))


def split_half(improved: RolloutTeacher, train: Scenario, episodes: int) -> dict:
    """How much signal the rollouts see: at the first slot of ``episodes`` episodes of the
    search's stream (never the evaluation's), every single-UAV candidate's estimated gain
    over the base from each half of the samples; their correlation across the candidates of
    an episode (the episode's common offset removed) is ~0 where the estimates are noise."""
    from rl.core import SwarmCore

    core = SwarmCore(train, episodes)
    core.reset(np.random.default_rng(np.random.SeedSequence([0, 34, 2])))
    improved.reset(core, np.random.default_rng(0))
    cost = improved._batched(core, improved.candidates(core))  # (E, K, M)
    half = cost.shape[-1] // 2
    gains = [(cost[:, 1:, a:b] - cost[:, :1, a:b]).mean(-1) for a, b in
             ((0, half), (half, 2 * half))]
    corr = [float(np.corrcoef(g1 - g1.mean(), g2 - g2.mean())[0, 1])
            for g1, g2 in zip(*gains, strict=True)]
    base = cost[:, 0]
    return {"split_half_corr": corr, "base_sum_sd": float(base.std(-1, ddof=1).mean()),
            "base_sum": float(base.mean()),
            "gain_abs_mean": float(np.abs((gains[0] + gains[1]) / 2).mean())}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("scenario", choices=sorted(SCENARIOS))
    ap.add_argument("--episodes", type=int, default=EVAL_EPISODES)
    ap.add_argument("--slots", type=int, default=10)
    ap.add_argument("--samples", type=int, default=4)
    ap.add_argument("--speeds", default="0,0.5,1")
    ap.add_argument("--horizon", type=int, default=0)
    ap.add_argument("--margin", type=float, default=1.0)
    ap.add_argument("--model", choices=("sampled", "expected"), default="sampled")
    ap.add_argument("--commit", type=int, default=1)
    ap.add_argument("--noise", type=int, default=0, metavar="E",
                    help="instead: the split-half test of the rollouts' signal on E episodes")
    ap.add_argument("--motion", choices=("auto", "feedback", "lookahead"), default="auto")
    args = ap.parse_args()
    from rl.mfg_policy import MFGPolicy

    train = from_mapping(Scenario, {**SCENARIOS[args.scenario], "seed": 0})
    sol = equilibrium(Path("runs") / f"gap_{args.scenario}" / "teacher_mfg", train)
    motion = args.motion
    if motion == "auto":  # as the search: the lower AoI on its 32 episodes (tag 2)
        found = score({m: MFGPolicy(sol, polling="matching", motion=m)
                       for m in ("feedback", "lookahead")}, train, 32, 0, tag=2)
        motion = min(found, key=found.get)

    def base():
        return MFGPolicy(sol, polling="matching", motion=motion)

    settings = RolloutSettings(slots=args.slots, samples=args.samples, horizon=args.horizon,
                               margin=args.margin, model=args.model,
                               commit=args.commit,
                               speeds=tuple(float(v) for v in args.speeds.split(",")))
    improved = RolloutTeacher(base, settings, seed=0)
    if args.noise:
        print(json.dumps({"scenario": args.scenario, "motion": motion, "settings": vars(args),
                          **split_half(improved, train, args.noise),
                          "load": os.getloadavg()[0]}), flush=True)
        return
    ev = from_mapping(Scenario, {**SCENARIOS[args.scenario], "seed": EVAL_SEED})
    teacher = evaluate(base(), ev, args.episodes, EVAL_SEED)
    t0 = time.perf_counter()
    better = evaluate(improved, ev, args.episodes, EVAL_SEED, batch_size=16)
    seconds = time.perf_counter() - t0
    d, h = mean_ci95(better.avg_aoi - teacher.avg_aoi)
    print(json.dumps({
        "scenario": args.scenario, "motion": motion, "settings": vars(args),
        "teacher": teacher.mean, "teacher_ci": teacher.ci95, "rollout": better.mean,
        "diff": d, "diff_ci": h, "diff_pct": 100 * d / teacher.mean,
        "deviated_share": improved.improved / max(improved.decided, 1),
        "tenths_diff": [float(x.mean()) for x in
                        np.array_split(better.costs - teacher.costs, 10, axis=0)],
        "seconds_per_episode": seconds / args.episodes, "load": os.getloadavg()[0]}),
        flush=True)


if __name__ == "__main__":
    main()
