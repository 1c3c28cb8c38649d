"""The announce learner's learning curve at the paper's scale (I = 20, J = 100, 1000 m): trains
MF-HPPO (``--preset announce`` by default) and, every ``--every`` training episodes, evaluates it
on the 100 common-random-number episodes of seed 0 (sampled, and its most likely sensor, the
mode) beside the matching heuristic, with what its polls are made of: the share of the
sampled policy's polls that are the slot's max-weight assignment and the share of UAVs that
lost a claim and drew again (announce rounds). One JSON line per checkpoint, with the last 25
iterations' mean training statistics (entropy of the sensor head, approximate KL, clip
fraction, epochs run).

    python benchmarks/announce_curve.py                              # the announce preset
    python benchmarks/announce_curve.py --set announce_logp=final    # lost claims untrained
    python benchmarks/announce_curve.py --preset default --every 400

``--set`` takes ``ppo.`` keys (the prefix implied). The training seconds exclude the
evaluations; they depend on the machine's load, printed beside them.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np
import torch

import rl.ppo_policy as ppo_policy
from compare.stats import mean_ci95
from mfg.runs.config import UserInputError, from_mapping
from mfg.system.scenario import Scenario
from rl.announce import contests, displacement_charge
from rl.evaluate import evaluate
from rl.heuristics import matching_schedule
from rl.indices import DEFAULT_WEIGHT, make_weight
from rl.methods import make_heuristic
from rl.train_run import make_trainer, resolve_configs

PAPER = {"num_uavs": 20, "num_sensors": 100}
EVAL_EPISODES, EVAL_SEED = 100, 0
TRAIN_STATS = ("entropy_d", "entropy_c", "approx_kl", "clip_fraction", "epochs_run")


class PollCounter:
    """Counts, over the slots it sees, the polls that are the slot's max-weight assignment, the
    UAVs whose last draw had sensors masked (they lost a claim in the rounds), the contests of
    the first round won by a UAV whose claim is another's assigned sensor (a "taking"), and
    the mean displacement charge (:func:`rl.announce.displacement_charge`) per poll."""

    def __init__(self) -> None:
        self.polls = self.assigned = self.revised = self.contests = self.takings = 0
        self.charge = 0.0

    def record(self, core, step: dict) -> None:
        sensor = step["sensor"][0].T.numpy()  # (B, I)
        link = core.p_link(core.distances())
        best = matching_schedule(make_weight(DEFAULT_WEIGHT).score(core, link), link)
        self.polls += sensor.size
        self.assigned += int((sensor == best).sum())
        if step["mask"] is not None:
            self.revised += int(step["mask"][0].any(-1).sum())
        if step["resolved"]:
            weight = link * (core.residual_age() / core.aoi_scale)[:, None, :]
            self.charge += float(displacement_charge(step["resolved"], link, weight,
                                                     sensor).sum())
            _, winner, contested = contests(step["resolved"][0], link)  # the first round
            bb, kk = np.nonzero(contested)
            self.contests += len(bb)
            self.takings += int((best[bb, winner[bb, kk]] != kk).sum())

    def shares(self) -> dict[str, float]:
        n = max(self.polls, 1)
        return {"assigned_share": self.assigned / n, "revised_share": self.revised / n,
                "first_round_contests_per_poll": self.contests / n,
                "contests_won_off_assignment": self.takings / max(self.contests, 1),
                "charge_per_poll": self.charge / n}


def counted_evaluation(policy, scenario: Scenario, counter: PollCounter):
    """``evaluate(policy)`` with every decision step of :func:`rl.ppo_policy.act` counted."""
    plain = ppo_policy.act

    def counting_act(net, core, cfg, state, gen, deterministic=False):
        step = plain(net, core, cfg, state, gen, deterministic)
        counter.record(core, step)
        return step

    ppo_policy.act = counting_act  # PPOPolicy.act looks the module's act up at each call
    try:
        return evaluate(policy, scenario, EVAL_EPISODES, EVAL_SEED)
    finally:
        ppo_policy.act = plain


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--preset", default="announce")
    ap.add_argument("--episodes", type=int, default=800)
    ap.add_argument("--every", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    args = ap.parse_args()
    if args.every < 1 or args.episodes < 1:
        ap.error("--every and --episodes must be >= 1")
    torch.set_num_threads(1)
    overrides = [*(f"{k}={v}" for k, v in PAPER.items()), f"seed={args.seed}",
                 *(f"ppo.{pair}" for pair in args.overrides)]
    try:
        scenario, cfg = resolve_configs("mfhppo", args.preset, None, overrides)
        trainer = make_trainer("mfhppo", scenario, cfg, args.episodes)
    except UserInputError as exc:
        print(f"announce_curve.py: {exc}", file=sys.stderr)
        sys.exit(2)
    eval_sc = from_mapping(Scenario, {**PAPER, "seed": EVAL_SEED})
    matching = evaluate(make_heuristic("matching"), eval_sc, EVAL_EPISODES, EVAL_SEED)
    rows: list[dict] = []
    train_s, next_eval = 0.0, args.every
    while trainer.episodes_done < args.episodes:
        t0 = time.perf_counter()
        rows.append(trainer.iterate())
        train_s += time.perf_counter() - t0
        if trainer.episodes_done < next_eval and trainer.episodes_done < args.episodes:
            continue
        next_eval += args.every
        counter = PollCounter()
        sampled = counted_evaluation(trainer.policy(), eval_sc, counter)
        mode = evaluate(ppo_policy.PPOPolicy(trainer.net, trainer.cfg, True, "mode"), eval_sc,
                        EVAL_EPISODES, EVAL_SEED)
        d, h = mean_ci95(sampled.avg_aoi - matching.avg_aoi)
        dm, hm = mean_ci95(mode.avg_aoi - matching.avg_aoi)
        recent = rows[-25:]
        print(json.dumps({
            "preset": args.preset, "overrides": args.overrides, "seed": args.seed,
            "episode": trainer.episodes_done, "sampled": round(sampled.mean, 4),
            "sampled_ci": round(sampled.ci95, 4), "minus_matching": round(d, 4),
            "minus_matching_ci": round(h, 4), "mode": round(mode.mean, 4),
            "mode_minus_matching": round(dm, 4), "mode_minus_matching_ci": round(hm, 4),
            "matching": round(matching.mean, 4),
            **{k: round(v, 3) for k, v in counter.shares().items()},
            **{k: round(float(np.mean([r[k] for r in recent])), 4) for k in TRAIN_STATS},
            "train_s": round(train_s), "load": round(os.getloadavg()[0], 2)}), flush=True)


if __name__ == "__main__":
    main()
