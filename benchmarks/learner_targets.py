"""The learner's targets (issue 10), one seed per row, on common random numbers: trains a
learner at the paper's scale (I = 20, J = 100, 1000 m, uniform sensors) or on a scenario where
motion matters, evaluates it on the 100 evaluation episodes of seed 0 beside the heuristics
(and, with --mfg, the mean-field equilibrium's controller), and prints each comparison as a
paired difference with its 95% CI, the training time and the peak memory.

    python benchmarks/learner_targets.py paper                 # default MF-HPPO, 800 episodes
    python benchmarks/learner_targets.py paper --set announce_rounds=4
    python benchmarks/learner_targets.py depot --mfg           # uav_start = depot
    python benchmarks/learner_targets.py field2500 --mfg       # a 2500 m field
    python benchmarks/learner_targets.py depot --mfg-solution DIR --set guide=warm \
        --set guide_solution=DIR   # guided by a solve-mfg solution (e.g. solver.polling=matching)
    python benchmarks/learner_targets.py field2500 --set guide=warm+kl \
        --set guide_teacher=flight-auto ...   # imitating a matching flight (its row added)
    python benchmarks/learner_targets.py paper --algo madqn
    python benchmarks/learner_targets.py paper --preset literal  # the paper's literal design
    python benchmarks/learner_targets.py uavs30 --episodes 400    # a Fig. 3a / 3b point
    python benchmarks/learner_targets.py depot --scenario-set num_uavs=8 \
        --scenario-set depot_x=0.5 --scenario-set depot_y=0.05 --mfg-best DIR  # your own

On the motion scenarios (depot, field2500) it also flies the matching heuristic at every speed
fraction of ``FLIGHT_FRACTIONS`` on the same episodes and prints issue 22's motion targets: the
learner below the best fixed-fraction matching flight (paired 95% CI), and its motion replaced
by hovering costing at least ``HOVER_COST`` of its AoI (paired 95% CI), for the sampled policy
and its mode.

``--set`` takes the learner's own keys (``ppo.`` / ``madqn.`` implied). Timings depend on the
machine's load: the script prints the load average beside them.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from compare.stats import mean_ci95
from mfg.runs.config import UserInputError
from mfg.runs.machine import with_load
from mfg.system.scenario import Scenario
from rl.evaluate import EvalResult, evaluate
from rl.floor import relaxation_floor
from rl.guide import FlightGuide
from rl.heuristics import HeuristicConfig
from rl.methods import learner, make_heuristic
from rl.ppo_policy import PPOPolicy
from rl.train_run import make_trainer, resolve_configs

SCENARIOS = {
    "paper": {"num_uavs": 20, "num_sensors": 100},
    "depot": {"num_uavs": 20, "num_sensors": 100, "uav_start": "depot"},
    "field2500": {"num_uavs": 20, "num_sensors": 100, "area": 2500.0},
    # a depot in a corner of the 1000 m field (issue 34's third motion scenario)
    "corner": {"num_uavs": 20, "num_sensors": 100, "uav_start": "depot", "depot_x": 0.1,
               "depot_y": 0.1},
    # the other points of Fig. 3a / 3b (issue 22: each <= 1.10 x matching at 800 episodes)
    "uavs5": {"num_uavs": 5, "num_sensors": 100},
    "uavs10": {"num_uavs": 10, "num_sensors": 100},
    "uavs30": {"num_uavs": 30, "num_sensors": 100},
    "sensors200": {"num_uavs": 20, "num_sensors": 200},
    "sensors400": {"num_uavs": 20, "num_sensors": 400},
}
HEURISTICS = ("rstd", "namas", "circular", "greedy", "announce", "matching")
MATCHING_FACTOR = 1.06  # issue 22's target: the learner within 6% of the matching heuristic
# Where motion pays (issue 22): the learner must beat the best fixed-fraction matching flight,
# and hovering in place of its motion must cost it at least HOVER_COST.
MOTION_SCENARIOS = ("depot", "field2500", "corner")
FLIGHT_FRACTIONS = (0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5)
HOVER_COST = 0.03
EVAL_EPISODES, EVAL_SEED = 100, 0


class Hovering:
    """A policy's sensor choices with its motion replaced by hovering (what motion buys)."""

    def __init__(self, policy) -> None:
        self.policy, self.name = policy, f"{policy.name} hovering"

    def reset(self, core, rng) -> None:
        self.policy.reset(core, rng)

    def act(self, core):
        heading, speed, sensor = self.policy.act(core)
        return heading, np.zeros_like(speed), sensor


class SpeedMeter:
    """Wraps a policy and records the mean commanded speed (after clipping to [0, v_max])."""

    def __init__(self, policy) -> None:
        self.policy, self.name, self.speeds = policy, policy.name, []

    def reset(self, core, rng) -> None:
        self.policy.reset(core, rng)

    def act(self, core):
        heading, speed, sensor = self.policy.act(core)
        self.speeds.append(float(np.clip(speed, 0.0, core.scenario.v_max).mean()))
        return heading, speed, sensor


def mfg_controller_result(scenario: Scenario, solution: Path | None = None
                          ) -> EvalResult | None:
    """Evaluate the controller of a mean-field equilibrium (``mfaoi-compare evaluate-mfg``,
    polling by the rule of the model it was solved with) on the same episodes: of
    ``solution``, or of one solved here (``solve-mfg``, the default settings); per-episode AoI
    from its CSV."""
    bindir = Path(sys.executable).parent
    sets = [f"--set={k}={v}" for k, v in scenario_overrides(scenario).items()]
    with tempfile.TemporaryDirectory() as tmp:
        sol, ev = solution or Path(tmp, "mfg"), Path(tmp, "eval")
        solve = [] if solution else [[str(bindir / "solve-mfg"), *sets, "--out", str(sol)]]
        for cmd in (*solve,
                    [str(bindir / "mfaoi-compare"), "evaluate-mfg", "--solution", str(sol),
                     "--eval-episodes", str(EVAL_EPISODES), "--out", str(ev)]):
            done = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp)
            if done.returncode:
                print(f"  (MFG controller skipped: {' '.join(cmd[:2])} failed:"
                      f" {done.stderr.strip().splitlines()[-1:]})")
                return None
        rows = (ev / "episodes.csv").read_text(encoding="utf-8").splitlines()[1:]
        aoi = np.array([float(r.split(",")[1]) for r in rows])
    return EvalResult("mfg", aoi, aoi, np.zeros(len(aoi), dtype=int),
                      np.zeros((scenario.episode_slots, len(aoi))))


def mfg_best(scenario: Scenario, folder: Path) -> dict[str, EvalResult]:
    """The matching equilibrium's controller with the feedback and the lookahead motion on the
    evaluation episodes, from ``folder`` (a solve-mfg folder; solved in process with the
    solver's defaults and written there first when it does not exist)."""
    from mfg.solution_file import load_solution
    from rl.auto_guide import solve_teacher
    from rl.mfg_motion import DEFAULT_LOOKAHEAD, Lookahead
    from rl.mfg_policy import MFGPolicy, pick_horizon, with_value

    if not folder.exists():
        t0 = time.perf_counter()
        solve_teacher(replace(scenario, seed=scenario.seed), folder, max_iter=None)
        print(with_load(f"matching equilibrium solved in {time.perf_counter() - t0:.0f} s"))
    sol = with_value(folder, load_solution(folder))
    picked = pick_horizon(sol, scenario, scenario.seed)  # evaluate-mfg --lookahead-horizon auto
    motions = {"feedback": ("feedback", DEFAULT_LOOKAHEAD),
               "lookahead": ("lookahead", DEFAULT_LOOKAHEAD),
               f"lookahead, horizon auto (h = {picked})": ("lookahead", Lookahead(picked))}
    return {f"mfg controller, {name}": evaluate(MFGPolicy(sol, polling="matching",
                                                          motion=motion, lookahead=lookahead),
                                                scenario, EVAL_EPISODES, EVAL_SEED)
            for name, (motion, lookahead) in motions.items()}


def scenario_overrides(scenario: Scenario) -> dict:
    base = Scenario()
    return {k: getattr(scenario, k) for k in ("num_uavs", "num_sensors", "area", "uav_start",
                                               "seed")
            if getattr(scenario, k) != getattr(base, k) or k == "seed"}


def paired(a: EvalResult, b: EvalResult) -> str:
    d, h = mean_ci95(a.avg_aoi - b.avg_aoi)
    return f"{d:+.3f} ± {h:.3f} s ({100 * d / b.avg_aoi.mean():+.1f}%)"


def ratio_line(ours: EvalResult, matching: EvalResult, floor: EvalResult) -> str:
    """The learner's ratio to the matching heuristic and to the floor on the same episodes, and
    the paired test of ``ours <= MATCHING_FACTOR x matching`` (its 95% CI must end below 0)."""
    d, h = mean_ci95(ours.avg_aoi - MATCHING_FACTOR * matching.avg_aoi)
    verdict = "met" if d + h < 0 else ("level" if d - h < 0 else "missed")
    return (f"ratio to matching {ours.mean / matching.mean:.3f}, to the floor"
            f" {ours.mean / floor.mean:.3f}; ours - {MATCHING_FACTOR} x matching = {d:+.3f} ±"
            f" {h:.3f} s ({verdict})")


def best_flight(scenario: Scenario) -> tuple[float, dict[float, EvalResult]]:
    """The matching heuristic flying toward its assigned sensor at each fraction of
    ``FLIGHT_FRACTIONS`` on the evaluation episodes; returns the best fraction and them all."""
    flights = {frac: evaluate(make_heuristic("matching",
                                             HeuristicConfig(matching_speed_frac=frac)),
                              scenario, EVAL_EPISODES, EVAL_SEED)
               for frac in FLIGHT_FRACTIONS}
    return min(flights, key=lambda f: flights[f].mean), flights


def motion_lines(name: str, ours: EvalResult, hovering: EvalResult, flight: EvalResult,
                 frac: float) -> list[str]:
    """Issue 22's two motion targets for one policy: below the best flight (ours - flight, its
    95% CI ends below 0) and hovering costing >= HOVER_COST (hovering - (1 + HOVER_COST) ours,
    its CI starting above 0)."""
    d, h = mean_ci95(ours.avg_aoi - flight.avg_aoi)
    below = "met" if d + h < 0 else ("level" if d - h < 0 else "missed")
    c, k = mean_ci95(hovering.avg_aoi - (1.0 + HOVER_COST) * ours.avg_aoi)
    cost = "met" if c - k > 0 else ("level" if c + k > 0 else "missed")
    return [f"{name} - matching flight at {frac:.2f} v_max (the best fraction):"
            f" {d:+.3f} ± {h:.3f} s ({100 * d / flight.mean:+.1f}%): below it {below}",
            f"{name} hovering instead of its motion: {hovering.mean:.3f} s, costs"
            f" {100 * (hovering.mean / ours.mean - 1):+.1f}%; hovering - {1 + HOVER_COST:.2f} x"
            f" ours = {c:+.3f} ± {k:.3f} s: motion learnt (>= {100 * HOVER_COST:.0f}%) {cost}"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenario", choices=SCENARIOS)
    ap.add_argument("--algo", default="mfhppo")
    ap.add_argument("--preset", default="default")
    ap.add_argument("--episodes", type=int, default=800,
                    help="PPO training episodes (0: the initial policy, e.g. a warm start's clone)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--scenario-set", dest="scenario_sets", metavar="KEY=V", action="extend",
                    nargs="+", default=[],
                    help="scenario keys on top of SCENARIO's (a scenario of your own; its"
                         " motion rows are printed too); one flag takes several")
    ap.add_argument("--mfg", action="store_true", help="also the MFG controller (solves it)")
    ap.add_argument("--mfg-solution", metavar="DIR", type=Path, default=None,
                    help="also the controller of this solve-mfg solution (e.g. the guide's)")
    ap.add_argument("--mfg-best", metavar="DIR", type=Path, default=None,
                    help="also the matching equilibrium's controllers (feedback, lookahead) of"
                         " this solve-mfg folder, solved here into it when it does not exist")
    ap.add_argument("--save-episodes", metavar="CSV", default=None,
                    help="write the learner's per-episode average AoI (to pair two runs)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    section = learner(args.algo).section
    overrides = [*(f"{k}={v}" for k, v in SCENARIOS[args.scenario].items()),
                 *args.scenario_sets, f"seed={args.seed}",
                 *(f"{section}.{pair}" for pair in args.overrides)]
    t0 = time.perf_counter()  # the warm start's cloning (in make_trainer) counts as training
    try:
        scenario, cfg = resolve_configs(args.algo, args.preset, None, overrides)
        trainer = make_trainer(args.algo, scenario, cfg, args.episodes)
    except UserInputError as exc:  # one line, exit 2, as train-rl does
        print(f"learner_targets.py: {exc}", file=sys.stderr)
        sys.exit(2)
    eval_sc = replace(scenario, seed=EVAL_SEED)
    own = " ".join(args.scenario_sets)
    print(with_load(f"{args.scenario} {own}: {args.algo} --preset {args.preset}"
                    f" {' '.join(args.overrides)}, {args.episodes} episodes, seed {args.seed}"))
    while trainer.episodes_done < args.episodes:
        row = trainer.iterate()
        if row["iteration"] % 10 == 0:
            print(f"  episode {row['episode']:5d}  train avg AoI {row['avg_aoi']:.3f}"
                  f"  {time.perf_counter() - t0:.0f} s", flush=True)
    check = trainer.finish()  # the final check (rl/final_check.py)
    if check is not None:
        print(f"  {check.sentence()}")
    train_s = time.perf_counter() - t0
    peak_gb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
    meter = SpeedMeter(trainer.policy(args.algo))
    ours = evaluate(meter, eval_sc, EVAL_EPISODES, EVAL_SEED)
    if args.save_episodes:
        Path(args.save_episodes).write_text(
            "episode,avg_aoi\n" + "".join(f"{k},{a:.6f}\n" for k, a in enumerate(ours.avg_aoi)),
            encoding="utf-8")
    print(with_load(f"training {train_s:.0f} s ({train_s / max(args.episodes, 1):.2f} s/episode),"
                    f" peak memory {peak_gb:.2f} GB"))
    print(f"{args.algo}: {ours.mean:.3f} ± {ours.ci95:.3f} s, mean speed"
          f" {np.mean(meter.speeds):.2f} m/s")
    others = {name: evaluate(make_heuristic(name), eval_sc, EVAL_EPISODES, EVAL_SEED)
              for name in HEURISTICS}
    floor = relaxation_floor(eval_sc, EVAL_EPISODES, EVAL_SEED)
    if args.algo != "madqn":
        others[f"{args.algo} hovering"] = evaluate(Hovering(trainer.policy(args.algo)),
                                                   eval_sc, EVAL_EPISODES, EVAL_SEED)
        mode = PPOPolicy(trainer.net, trainer.cfg, not trainer.cfg.deterministic_eval,
                         f"{args.algo} {'sampled' if trainer.cfg.deterministic_eval else 'mode'}")
        others[mode.name] = evaluate(mode, eval_sc, EVAL_EPISODES, EVAL_SEED)
    guide = getattr(trainer, "guide", None)
    if guide is not None:  # the controller it imitates, on the same episodes
        label = guide.rule if isinstance(guide, FlightGuide) else f"mfg {guide.solution_dir}"
        try:
            others[f"teacher: {label}"] = evaluate(guide.controller(), eval_sc,
                                                   EVAL_EPISODES, EVAL_SEED)
        except UserInputError as exc:  # --seed K: solved on seed K's sensors, not seed 0's
            print(f"teacher: not scored on the evaluation's episodes ({exc})")
    search = getattr(trainer, "teacher_search", None)
    if search is not None:
        print(f"teacher search ({search.seconds:.1f} s): chose {search.choice};"
              f" screen {search.screen}; best of the search"
              f" {sorted(search.search.items(), key=lambda kv: kv[1])[:5]}")
    if args.mfg_best is not None:  # the matching equilibrium's controllers, in process
        for name, res in mfg_best(eval_sc, args.mfg_best).items():
            others[name] = res
    motion: list[str] = []
    if (args.scenario in MOTION_SCENARIOS or args.scenario_sets) and args.algo != "madqn":
        frac, flights = best_flight(eval_sc)
        for f, res in flights.items():
            others[f"matching at {f:.2f} v_max"] = res
        mode_hovering = evaluate(Hovering(mode), eval_sc, EVAL_EPISODES, EVAL_SEED)
        motion = [*motion_lines(args.algo, ours, others[f"{args.algo} hovering"],
                                flights[frac], frac),
                  *motion_lines(mode.name, others[mode.name], mode_hovering, flights[frac],
                                frac)]
    for wanted, solution, name in ((args.mfg, None, "mfg controller"),
                                   (args.mfg_solution, args.mfg_solution,
                                    "mfg controller (--mfg-solution)")):
        res = mfg_controller_result(eval_sc, solution) if wanted else None
        if res is not None:
            others[name] = res
    print("| policy | average AoI, s | ours − policy (paired 95% CI) |")
    print("|---|---|---|")
    print(f"| {args.algo} | {ours.mean:.3f} ± {ours.ci95:.3f} | |")
    for name, res in others.items():
        print(f"| {name} | {res.mean:.3f} ± {res.ci95:.3f} | {paired(ours, res)} |")
    print(f"| floor | {floor.mean:.3f} | {paired(ours, floor)} |")
    print(ratio_line(ours, others["matching"], floor))
    if f"{args.algo} mode" in others:
        print(f"mode: {ratio_line(others[f'{args.algo} mode'], others['matching'], floor)}")
    for line in motion:
        print(line)
    print(json.dumps({"scenario": args.scenario, "scenario_sets": args.scenario_sets,
                      "algo": args.algo, "preset": args.preset,
                      "overrides": args.overrides, "episodes": args.episodes,
                      "avg_aoi": ours.mean, "train_s": train_s, "peak_gb": peak_gb,
                      "floor_avg_aoi": floor.mean,
                      **{f"{k}_avg_aoi": v.mean for k, v in others.items()}}))


if __name__ == "__main__":
    main()
