"""Issue 35's simulator targets: the matching heuristic and the learner on large swarms
(rl/neighbours.py, rl/sparse_assignment.py, rl/sensor_topk.py).

    python benchmarks/massive_sim.py                      # the light cases: slots, city
    python benchmarks/massive_sim.py agreement learner    # named cases
    python benchmarks/massive_sim.py region               # I = 20,000, J = 100,000 (heavy)

Cases (each in its own process, so that its peak RSS is its own):

- ``slots``: one slot's assignment, dense (Hungarian on I x J) against sparse (neighbour lists
  and the auction), at growing I and J on fields of the paper's density;
- ``city``: ``matching``, 2 episodes at I = 1,000, J = 5,000 on 7,071 m (target <= 5 min);
- ``region``: ``matching``, 1 episode at I = 20,000, J = 100,000 on 31.6 km (<= 10 min, < 8 GB);
- ``region-mfg``: the equilibrium's controller (rl/mfg_policy.py, the matching rule), 1 episode
  at the region, on a coarse solve made first (``solve-mfg`` with 32 x 32 cells, 16 x 16
  classes, 8 x 8 blocks, 2 iterations: the controller's cost does not depend on the
  solution's quality);
- ``agreement``: sparse against dense on the same 2 episodes at I = 300, J = 3,000, on the
  default 1 km field and on 3,873 m (target within 0.5%);
- ``controller``: the MFG controller (v* and the matching rule, rl/mfg_policy.py) per slot
  and per UAV against J, at the paper's density on a field scaled to match and on the
  default 1 km field, on its sparse path and, where it fits, its dense one
  (benchmarks/swarm_timing.py; the solution is a steady swirl: the controller's cost does not
  depend on what the solver found);
- ``learner``: MF-HPPO seconds per training episode at I = 20, J = 100 (defaults, every
  sensor, and ``ppo.candidates = 16``) and at I = 200, J = 1,000 on 3,162 m with 16 candidates
  (target <= 20x the defaults').

Wall and CPU seconds, peak RSS and the load average are printed beside every number.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time

import numpy as np

from mfg.runs.machine import with_load
from mfg.system.scenario import Scenario

LIGHT = ("slots", "city")
CASES = ("slots", "city", "region", "region-mfg", "agreement", "controller", "learner")


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _timed(fn):
    wall, cpu = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - wall, time.process_time() - cpu


def _matching(**kw):
    from rl.heuristics import Matching
    return Matching(**kw)


def case_slots() -> None:
    from rl.core import SwarmCore
    from rl.heuristics import matching_schedule
    from rl.sparse_assignment import SparseMatcher

    for i, j, area, dense in ((30, 150, 1225.0, True), (300, 1500, 3873.0, True),
                              (1000, 5000, 7071.0, False), (3000, 15000, 12247.0, False)):
        core = SwarmCore(Scenario(num_uavs=i, num_sensors=j, area=area), 1)
        core.reset(np.random.default_rng(0))
        matcher = SparseMatcher(core, 0.01)
        matcher.schedule(core)  # the lists' first build and the auction's compile
        _, sparse_s, _ = _timed(lambda m=matcher, c=core: m.schedule(c))
        line = f"slot I = {i}, J = {j}, {area:.0f} m: sparse {1e3 * sparse_s:.1f} ms"
        if dense:
            def dense_slot(c=core):
                link = c.p_link(c.distances())
                return matching_schedule(link * c.residual_age()[:, None, :], link)

            _, dense_s, _ = _timed(dense_slot)
            line += f", dense {1e3 * dense_s:.1f} ms (speed-up {dense_s / sparse_s:.1f}x)"
        print(with_load(line), flush=True)


def _episodes(name: str, settings: dict, episodes: int, limit_s: float) -> None:
    from rl.evaluate import evaluate

    sc = Scenario(**settings)
    res, wall, cpu = _timed(lambda: evaluate(_matching(), sc, episodes, sc.seed))
    verdict = "met" if wall <= limit_s else "MISSED"
    print(with_load(f"{name}: matching, {episodes} episodes at I = {sc.num_uavs}, J ="
                    f" {sc.num_sensors}, {sc.area:.0f} m: average AoI {res.mean:.3f} s; wall time"
                    f" {wall:.1f} s (CPU {cpu:.1f} s), peak RSS {_peak_mb():.0f} MB; target"
                    f" <= {limit_s:.0f} s: {verdict}"), flush=True)


def case_city() -> None:
    _episodes("city", {"num_uavs": 1000, "num_sensors": 5000, "area": 7071.0}, 2, 300.0)


def case_region() -> None:
    _episodes("region", REGION, 1, 600.0)


REGION = {"num_uavs": 20000, "num_sensors": 100000, "area": 31623.0}
COARSE = ("solver.n=32", "solver.class_n=16", "solver.assignment_n=8", "solver.max_iter=2")


def case_region_mfg() -> None:
    import tempfile
    from pathlib import Path

    from mfg.solution_file import load_solution
    from rl.evaluate import evaluate
    from rl.mfg_policy import MFGPolicy

    sc = Scenario(**REGION)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "solution"
        sets = [a for k, v in REGION.items() for a in ("--set", f"{k}={v:g}")]
        sets += [a for c in COARSE for a in ("--set", c)]
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "mfg.cli", *sets, "--out", str(out)], check=True,
                       stdout=subprocess.DEVNULL)
        solve_s = time.perf_counter() - start
        policy = MFGPolicy(load_solution(out), polling="matching")
    res, wall, cpu = _timed(lambda: evaluate(policy, sc, 1, sc.seed))
    print(with_load(f"region-mfg: the equilibrium's controller (coarse solve {solve_s:.0f} s), 1"
                    f" episode at I = {sc.num_uavs}, J = {sc.num_sensors}, {sc.area:.0f} m:"
                    f" average AoI {res.mean:.3f} s; wall time {wall:.1f} s (CPU {cpu:.1f} s),"
                    f" peak RSS {_peak_mb():.0f} MB; target <= 600 s, < 8 GB:"
                    f" {'met' if wall <= 600 and _peak_mb() < 8192 else 'MISSED'}"), flush=True)


def case_agreement() -> None:
    from rl.evaluate import evaluate

    for area in (1000.0, 3873.0):
        sc = Scenario(num_uavs=300, num_sensors=3000, area=area)
        dense, dense_s, _ = _timed(lambda s=sc: evaluate(_matching(sparse_pairs=10**12), s, 2,
                                                         s.seed))
        sparse, sparse_s, _ = _timed(lambda s=sc: evaluate(_matching(), s, 2, s.seed))
        gap = sparse.mean / dense.mean - 1.0
        worst = float(np.max(np.abs(sparse.avg_aoi / dense.avg_aoi - 1.0)))
        print(with_load(f"agreement I = 300, J = 3000, {area:.0f} m, 2 episodes: dense"
                        f" {dense.mean:.4f} s ({dense_s:.1f} s wall), sparse {sparse.mean:.4f} s"
                        f" ({sparse_s:.1f} s wall): {100 * gap:+.3f}% (worst episode"
                        f" {100 * worst:.3f}%); target within 0.5%:"
                        f" {'met' if abs(gap) <= 0.005 else 'MISSED'}"), flush=True)


# (I, J, field side m, slots timed, dense path too): the paper's density (20 UAVs, 100 sensors
# per km^2), then the default 1 km field at I = 100 with more and more sensors
CONTROLLER_DENSITY = ((200, 1000, 3162.0, 8, True), (1000, 5000, 7071.0, 4, True),
                      (5000, 25000, 15811.0, 4, False), (20000, 100000, 31623.0, 3, False))
CONTROLLER_FIELD = ((100, 1000, 1000.0, 8, True), (100, 3000, 1000.0, 8, True),
                    (100, 10000, 1000.0, 4, True), (100, 30000, 1000.0, 4, False))


def _controller_line(i: int, j: int, area: float, slots: int, path: str) -> str:
    from swarm_timing import policy_for, slot_seconds

    sc = Scenario(num_uavs=i, num_sensors=j, area=area)
    pairs = {"sparse": 0, "dense": 10**12}[path]
    t = slot_seconds(policy_for("mfg", sc, sparse_pairs=pairs), sc, slots)
    per_uav, reach = t["wall_s"] / i, t["neighbours_per_uav"]
    return (f"I = {i}, J = {j}, {area:.0f} m, {path}: {1e3 * t['wall_s']:.1f} ms/slot (CPU"
            f" {1e3 * t['cpu_s']:.1f}), {1e6 * per_uav:.1f} us per UAV, {reach:.0f} sensors per"
            f" UAV in reach, {1e9 * per_uav / reach:.0f} ns per UAV-sensor pair")


def case_controller() -> None:
    for title, rows in (("paper's density, field scaled", CONTROLLER_DENSITY),
                        ("default 1 km field", CONTROLLER_FIELD)):
        print(f"controller, {title}:", flush=True)
        for i, j, area, slots, dense in rows:
            for path in ("sparse", "dense") if dense else ("sparse",):
                print(with_load("  " + _controller_line(i, j, area, slots, path)), flush=True)


def _train_seconds(settings: dict, candidates: int, iterations: int) -> tuple[float, float]:
    from rl.mfhppo import PPOTrainer
    from rl.train_config import PPOConfig

    trainer = PPOTrainer(Scenario(**settings), PPOConfig(candidates=candidates), 0)
    trainer.iterate()  # warm-up (allocations, compiles)
    _, wall, _ = _timed(lambda: [trainer.iterate() for _ in range(iterations)])
    return wall / (iterations * trainer.episodes_per_iteration), _peak_mb()


def case_learner() -> None:
    small, _ = _train_seconds({"num_uavs": 20, "num_sensors": 100}, 0, 1)
    print(with_load(f"learner I = 20, J = 100 (defaults): {small:.3f} s/episode"), flush=True)
    topk, _ = _train_seconds({"num_uavs": 20, "num_sensors": 100}, 16, 1)
    print(with_load(f"learner I = 20, J = 100, candidates = 16: {topk:.3f} s/episode,"
                    f" {topk / small:.2f}x every sensor's"), flush=True)
    secs, peak = _train_seconds({"num_uavs": 200, "num_sensors": 1000, "area": 3162.0}, 16, 1)
    ratio = secs / small
    print(with_load(f"learner I = 200, J = 1000, 3162 m, candidates = 16: {secs:.3f} s/episode,"
                    f" {ratio:.1f}x the paper-scale swarm's (every sensor), peak RSS {peak:.0f}"
                    f" MB; target <= 20x: {'met' if ratio <= 20 else 'MISSED'}"), flush=True)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("cases", nargs="*", choices=CASES, help=f"default: {' '.join(LIGHT)}")
    p.add_argument("--inside", action="store_true", help=argparse.SUPPRESS)  # one case, here
    args = p.parse_args(argv)
    if args.inside:
        globals()[f"case_{args.cases[0].replace('-', '_')}"]()
        return 0
    for case in args.cases or LIGHT:  # each in its own process: its own peak RSS
        code = subprocess.call([sys.executable, __file__, case, "--inside"])
        if code:
            print(json.dumps({"case": case, "exit": code}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
