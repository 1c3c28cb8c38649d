"""Issue 21's mean-field targets for the matching model (``solver.polling = "matching"``,
docs/model.md §4b), on common random numbers:

- the PDE's predicted average AoI against the ``matching`` heuristic's simulated score
  (hovering) at I = 20 and I = 30 (J = 100): target within 10%; and against the swarm flying
  the PDE's own controller (the policy whose AoI it predicts: the reference where it flies);
- the controller (v* + the finite swarm's assignment, ``evaluate-mfg --polling matching``)
  against the matching heuristic hovering (target <= 1.01x at the paper's scale) and against
  the best fixed-fraction matching flight (target below it at the central depot and on the
  2500 m field); each with both motion rules, ``--motion feedback`` (v*) and ``--motion
  lookahead`` (rl/mfg_motion.py), and, where the controller must fly, against the guide's
  two-speed rule too (``rl.guide.best_flight_rule``, picked on its own episodes: a report, not
  a target); ``heldout`` (I = 10, J = 50, 1800 m, depot at (0.8 L, 0.3 L)) is a scenario no
  target names, reported the same way; and the lookahead with its horizon picked on episodes
  of its own stream (``--lookahead-horizon auto``);
- ``density``: on ``experiments/density_matching.toml``'s scenario and solver settings (I = 30,
  depot at (0.2 L, 0.2 L), normal sensors, muscl transport), W1 between the swarm flying the
  controller and the PDE's density against the sampling floor of as many positions (target
  <= 3x), and the PDE's prediction against the same swarm's score (within 10%);
- with ``--ablation`` (where the controller must fly): |v*| and the spread of the value u
  on the solve, and the lookahead at horizons 0, 4, 8, 12, 16 with the solution's u and with
  u = 0 (horizon 0 and u = 0 is the myopic flight toward the assigned sensor); ``--seed 1``
  scores other episodes than the targets' (the lookahead's horizon was chosen there);
- with ``--timing``: Nash to 1e-3 relative exploitability at n = 64 and 128 (paper scale),
  against the proportional model's time in the same run.

    python benchmarks/matching_mfg_targets.py                    # every scenario, n = 32
    python benchmarks/matching_mfg_targets.py paper depot --n 32
    python benchmarks/matching_mfg_targets.py field2500 heldout
    python benchmarks/matching_mfg_targets.py field2500 depot --ablation --seed 1
    python benchmarks/matching_mfg_targets.py density --set solver.transport=implicit
    python benchmarks/matching_mfg_targets.py --timing --only-timing
    python benchmarks/matching_mfg_targets.py --only-timing --timing-n 32 --max-iter 30

Prints the machine's load average beside every verdict.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from compare.stats import mean_ci95
from mfg.cli import main as solve_main
from mfg.nash import make_problem, solve_nash
from mfg.runs.config import from_mapping
from mfg.runs.machine import load_text, with_load
from mfg.solution_file import load_solution
from mfg.solver_config import METHODS, SolverConfig
from mfg.system.scenario import Scenario
from rl.evaluate import evaluate
from rl.heuristics import HeuristicConfig
from rl.methods import make_heuristic
from rl.mfg_motion import MOTION_RULES, Lookahead
from rl.mfg_policy import MFGPolicy, pick_horizon, with_value

SCENARIOS = {  # name: (settings, fixed flight fractions to search, the controller's target)
    "paper": ({"num_uavs": 20}, (0.0,), "hover"),
    "uavs30": ({"num_uavs": 30}, (0.0,), "hover"),
    "depot": ({"num_uavs": 20, "uav_start": "depot"}, (0.0, 0.1, 0.2, 0.25, 0.3, 0.4),
              "flight"),
    "field2500": ({"num_uavs": 20, "area": 2500.0}, (0.0, 0.1, 0.15, 0.2, 0.25, 0.3),
                  "flight"),
    # no target names it: the family's held-out check (a report; verdicts as for "flight")
    "heldout": ({"num_uavs": 10, "num_sensors": 50, "area": 1800.0, "uav_start": "depot",
                 "depot_x": 0.8, "depot_y": 0.3}, (0.0, 0.2, 0.4, 0.6, 0.8, 1.0), "report"),
}
EPISODES, SEED = 100, 0
DENSITY_EXPERIMENT = Path(__file__).resolve().parents[1] / "experiments" / "density_matching.toml"


def solve(settings: dict, n: int, folder: Path, max_iter: int) -> dict:
    """solve-mfg with the matching model into ``folder`` (at most ``max_iter`` iterations;
    ``settings`` may hold ``solver.*`` keys, which win); its summary."""
    import json

    base = {"solver.max_iter": max_iter, "solver.polling": "matching", "solver.n": n}
    args = [f"--set={k}={v}" for k, v in {**base, **settings}.items()]
    t0 = time.perf_counter()
    assert solve_main([*args, "--out", str(folder), "--no-figures"]) == 0
    summary = json.loads((folder / "summary.json").read_text())
    summary["wall_s"] = time.perf_counter() - t0
    return summary


def run(name: str, n: int, max_iter: int, ablate: bool = False) -> None:
    settings, fracs, target = SCENARIOS[name]
    sc = from_mapping(Scenario, settings)
    with tempfile.TemporaryDirectory() as tmp:
        summary = solve(settings, n, Path(tmp) / "mfg", max_iter)
        nash = summary["results"]["nash"]
        sol = with_value(Path(tmp) / "mfg", load_solution(Path(tmp) / "mfg"))
    ctrls = {motion: evaluate(MFGPolicy(sol, polling="matching", motion=motion), sc,
                              EPISODES, SEED) for motion in MOTION_RULES}
    if target != "hover":  # --lookahead-horizon auto: picked on episodes of its own stream
        horizon = pick_horizon(sol, sc, SEED)
        pol = MFGPolicy(sol, polling="matching", motion="lookahead",
                        lookahead=Lookahead(horizon=horizon))
        ctrls[f"lookahead (auto horizon {horizon})"] = evaluate(pol, sc, EPISODES, SEED)
    ctrl = ctrls["feedback"]  # the policy whose AoI the PDE predicts
    pred = nash["social_cost"]
    print(f"\n{name} {settings}, n = {n}: Nash {nash['message']} in {summary['wall_s']:.1f} s")
    flights = {}
    for frac in fracs:
        pol = make_heuristic("matching", HeuristicConfig(matching_speed_frac=frac))
        flights[frac] = evaluate(pol, sc, EPISODES, SEED)
        print(f"  matching at {frac:4.2f} v_max: {flights[frac].mean:.3f} ±"
              f" {flights[frac].ci95:.3f} s")
    hover = flights[0.0]
    best = min(flights, key=lambda f: flights[f].mean)
    print(with_load(f"  PDE prediction {pred:.3f} s = {pred / hover.mean:.3f}x the matching"
                    f" heuristic hovering ({hover.mean:.3f} s): within 10%"
                    f" {'met' if abs(pred / hover.mean - 1) <= 0.10 else 'MISSED'}"))
    print(with_load(f"  PDE prediction {pred:.3f} s = {pred / ctrl.mean:.3f}x the swarm flying"
                    f" its controller ({ctrl.mean:.3f} s, the policy the PDE predicts): within"
                    f" 10% {'met' if abs(pred / ctrl.mean - 1) <= 0.10 else 'MISSED'}"))
    ref = hover if target == "hover" else flights[best]
    label = "hovering" if target == "hover" else f"best fixed flight ({best} v_max)"
    for motion, res in ctrls.items():
        diff, half = mean_ci95(res.avg_aoi - ref.avg_aoi)
        ratio = res.mean / ref.mean
        ok = ratio <= 1.01 if target == "hover" else diff + half < 0
        verdict = ("met" if ok else "MISSED") if target != "report" else (
            "below" if ok else "not below") + " (no target)"
        print(with_load(f"  controller, {motion} motion: {res.mean:.3f} ± {res.ci95:.3f} s ="
                        f" {ratio:.3f}x matching {label}; paired {diff:+.3f} ± {half:.3f} s:"
                        f" {verdict}"))
        if motion != "feedback":
            vs, vs_half = mean_ci95(res.avg_aoi - ctrl.avg_aoi)
            print(f"    against the feedback motion: paired {vs:+.3f} ± {vs_half:.3f} s")
    if target != "hover":
        two_speed(sc, ctrls)
        if ablate:
            ablation(sol, sc, flights[best], label)


def ablation(sol, sc: Scenario, ref, label: str) -> None:
    """What the lookahead's parts do: |v*| and the spread of J u(x, 0) on the solve (how much
    the equilibrium plans), then the lookahead at several horizons with the solution's value
    and with u = 0, each against ``ref`` (the best fixed flight) on the same episodes."""
    from dataclasses import replace

    speed = np.hypot(sol.vx, sol.vy)
    mass = sol.m[:-1]
    spread = len(sol.sensors) * np.ptp(sol.u[0])
    print(f"  |v*|: mean {(speed * mass).sum() / mass.sum():.2f} m/s weighted by m, 99th"
          f" percentile of cells {np.quantile(speed, 0.99):.2f} m/s; J u(x, 0) spans"
          f" {spread:.1f} s of age over the cells")
    flat = replace(sol, u=np.zeros_like(sol.u))
    for horizon in (0, 4, 8, 12, 16):
        for value, where in ((sol, "u"), (flat, "u = 0")):
            pol = MFGPolicy(value, polling="matching", motion="lookahead",
                            lookahead=Lookahead(horizon=horizon))
            res = evaluate(pol, sc, EPISODES, SEED)
            diff, half = mean_ci95(res.avg_aoi - ref.avg_aoi)
            print(f"  lookahead, horizon {horizon:2d}, {where:5s}: {res.mean:.3f} s; against"
                  f" {label}: {diff:+.3f} ± {half:.3f} s")


def two_speed(sc: Scenario, ctrls: dict) -> None:
    """The controller against the guide's best flight rule (fixed fractions and two-speed
    rules, picked on episodes of its own stream, rl.guide.best_flight_rule) on the same
    episodes: a report, not a target."""
    from rl.guide import AUTO_EPISODES, best_flight_rule

    rule = best_flight_rule(sc, AUTO_EPISODES, SEED)
    flight = evaluate(rule.controller(), sc, EPISODES, SEED)
    print(f"  guide's best flight rule {rule} (picked on {AUTO_EPISODES} episodes of its own"
          f" stream): {flight.mean:.3f} ± {flight.ci95:.3f} s")
    for motion, res in ctrls.items():
        diff, half = mean_ci95(res.avg_aoi - flight.avg_aoi)
        print(with_load(f"  controller, {motion} motion, against it: paired {diff:+.3f} ±"
                        f" {half:.3f} s (a report)"))


def density(n: int, max_iter: int, overrides: dict) -> None:
    """The density target on the density experiment's scenario and solver settings (with
    ``overrides``): W1 per slot of the swarm flying the controller to the PDE's m(x, t), its
    mean against the sampling floor's, and the PDE's prediction against the swarm's score."""
    from compare.evaluation.density import empirical_density
    from compare.evaluation.metrics import distances_over_time, sampling_floor
    from compare.experiments import load_experiment

    settings = {**dict(load_experiment(DENSITY_EXPERIMENT).settings), "solver.n": n,
                **overrides}
    sc = from_mapping(Scenario, {k: v for k, v in settings.items() if "." not in k})
    with tempfile.TemporaryDirectory() as tmp:
        summary = solve(settings, n, Path(tmp) / "mfg", max_iter)
        sol = load_solution(Path(tmp) / "mfg")
    nash = summary["results"]["nash"]
    policy = MFGPolicy(sol, polling="matching")
    sim, ctrl = empirical_density(policy, sc, n, EPISODES, SEED)
    pde = sol.m[::(len(sol.t) - 1) // sc.episode_slots]
    _, w1 = distances_over_time(sim, pde, sc.area)
    _, floor = sampling_floor(pde, EPISODES * sc.num_uavs, sc.area, np.random.default_rng(SEED))
    solver = {k: v for k, v in settings.items() if k.startswith("solver.")}
    print(f"\ndensity {solver}: Nash {nash['message']} in {summary['wall_s']:.1f} s")
    ratio = w1.mean() / floor.mean()
    print(with_load(f"  W1 mean {w1.mean():.1f} m (max {w1.max():.1f} m) against a sampling"
                    f" floor of {floor.mean():.1f} m = {ratio:.2f}x: target <= 3x"
                    f" {'met' if ratio <= 3.0 else 'MISSED'}"))
    pred = nash["social_cost"]
    print(with_load(f"  PDE prediction {pred:.3f} s = {pred / ctrl.mean:.3f}x the swarm flying"
                    f" its controller ({ctrl.mean:.3f} ± {ctrl.ci95:.3f} s): within 10%"
                    f" {'met' if abs(pred / ctrl.mean - 1) <= 0.10 else 'MISSED'}"))


def warm_up() -> None:
    """One iteration of each polling model on an 8 x 8 grid, untimed: the first matching solve
    of a process imports POT (6 s at load 7, 2026-12-18) and loads the numba kernels from
    their cache, one-off costs of a process and not of a solve (the proportional model's
    libraries are imported with mfg.nash already)."""
    sc = from_mapping(Scenario, {"num_uavs": 20})
    for polling in ("proportional", "matching"):
        solve_nash(make_problem(sc, from_mapping(SolverConfig, {"n": 8, "polling": polling,
                                                                "max_iter": 1})))


def timing(n: int, max_iter: int, methods: tuple[str, ...]) -> None:
    """Nash to 1e-3 relative exploitability at the paper's scale: the proportional model
    (its default iteration), then the matching model by each of ``methods``; every line
    also gives the seconds per iteration (the machine is shared: the iterations are the
    load-free part)."""
    sc = from_mapping(Scenario, {"num_uavs": 20})
    runs = [("proportional", "adaptive")] + [("matching", m) for m in methods]
    for polling, method in runs:
        cfg = from_mapping(SolverConfig, {"n": n, "polling": polling, "rtol": 1e-3,
                                          "max_iter": max_iter, "method": method})
        t0 = time.perf_counter()
        sol = solve_nash(make_problem(sc, cfg))
        secs = time.perf_counter() - t0
        limit = {64: 10.0, 128: 60.0}.get(n)
        verdict = "" if limit is None or polling != "matching" else (
            f": target < {limit:g} s {'met' if sol.converged and secs < limit else 'MISSED'}")
        per_iter = secs / max(sol.iterations, 1)
        print(with_load(f"  n = {n} {polling} ({method}): {sol.message}; {secs:.1f} s,"
                        f" {per_iter:.2f} s per iteration{verdict}"))


def main() -> None:
    global SEED  # --seed: every scenario's evaluation episodes
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="*", metavar="SCENARIO",
                    help=f"any of {', '.join(SCENARIOS)}, density (default: all)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="density only: a scenario or solver.* setting over the experiment's")
    ap.add_argument("--n", type=int, default=32, help="grid cells per side (32)")
    ap.add_argument("--max-iter", type=int, default=60,
                    help="equilibrium iterations at most (60): an unconverged solve is said so")
    ap.add_argument("--timing", action="store_true", help="also time Nash at n = 64, 128")
    ap.add_argument("--ablation", action="store_true",
                    help="also the lookahead's parts where the controller must fly")
    ap.add_argument("--seed", type=int, default=SEED,
                    help=f"the evaluation episodes' seed ({SEED}: the targets')")
    ap.add_argument("--only-timing", action="store_true", help="only the timing")
    ap.add_argument("--timing-n", default="64,128",
                    help="grids of the timing, comma-separated (64,128: the targets')")
    ap.add_argument("--methods", default="adaptive,backtracking",
                    help="the matching model's equilibrium iterations to time, comma-separated"
                         " (adaptive,backtracking)")
    args = ap.parse_args()
    unknown = sorted(set(args.scenarios) - set(SCENARIOS) - {"density"})
    if unknown:
        ap.error(f"unknown scenario {', '.join(unknown)}: expected any of"
                 f" {', '.join(SCENARIOS)}, density")
    if any("=" not in o for o in args.overrides):
        ap.error(f"--set {args.overrides!r}: expected KEY=VALUE")
    overrides = dict(o.split("=", 1) for o in args.overrides)
    methods = tuple(m for m in args.methods.split(",") if m)
    bad = sorted(set(methods) - set(METHODS))
    if bad or not methods:
        ap.error(f"--methods {args.methods!r}: expected some of {', '.join(METHODS)}")
    try:
        grids = tuple(int(v) for v in args.timing_n.split(","))
    except ValueError:
        ap.error(f"--timing-n {args.timing_n!r}: expected comma-separated integers")
    if any(not 4 <= g <= 512 for g in grids):  # SolverConfig.n's range
        ap.error(f"--timing-n {args.timing_n!r} is out of range: allowed integers in [4, 512]")
    SEED = args.seed
    print(f"{EPISODES} evaluation episodes of seed {SEED}; {load_text()}")
    if not args.only_timing:
        for name in args.scenarios or [*SCENARIOS, "density"]:
            if name == "density":
                density(args.n, args.max_iter, overrides)
            else:
                run(name, args.n, args.max_iter, args.ablation)
    if args.timing or args.only_timing:
        warm_up()
        for n in grids:
            timing(n, args.max_iter, methods)

if __name__ == "__main__":
    main()
