"""Issue 35's solver targets (large swarms, the class form of the matching model:
mfg/sensor_classes.py). Each case runs in a child process of its own, so its peak memory
(``ru_maxrss``) is its own; every line is printed with the machine's load.

Fast cases (the default):
- ``default``: ``solve-mfg`` on the defaults (I = 30, J = 100: the per-sensor form, chosen
  automatically): time, iterations, predicted AoI (unchanged: 2.4898 s in 19 iterations);
- ``agree300``: I = 30, J = 300 on 1 km, the class form against the per-sensor form
  (target: predicted AoI within 1%);
- ``scaling``: one Nash iteration (coupling, HJB and FPK) at the paper's densities on
  fields growing with the automatic grid, its time per cell (target: growing no faster than
  the cells): the second, on the first's best response (the slot programs start from the
  first's arcs), beside the first (cold).

Heavy cases (``--heavy``, or by name):
- ``dense3000``: I = 300, J = 3,000 on 1 km, the automatic form (target <= 30 s; 404 s before
  the class form), and the per-sensor form for the agreement (target within 1%);
- ``mid``: I = 200, J = 1,000 on 3,162 m (the paper's densities): ``solve-mfg`` and
  ``mfaoi-compare evaluate-mfg`` with 2 episodes (prediction within 3% of that swarm);
- ``city``: I = 1,000, J = 5,000 on 7,071 m: the same (and ``solve-mfg`` <= 5 min);
- ``dense``: I = 10,000, J = 100,000 on 1 km (target <= 10 min, < 8 GB);
- ``region``: I = 20,000, J = 100,000 on 31.6 km (target <= 10 min, < 8 GB).

    python benchmarks/massive_solve.py                 # default agree300 scaling
    python benchmarks/massive_solve.py dense3000 city
    python benchmarks/massive_solve.py --heavy --max-iter 40
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

FAST = ("default", "agree300", "scaling")
HEAVY = ("dense3000", "mid", "city", "dense", "region")
DEFAULT_AOI = 2.4898233767228133  # the default solve before the class form (19 iterations)


def peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def solve_cli(sets: list[str], out: Path) -> dict:
    """``solve-mfg --set ... --no-figures`` in this process: its summary and wall time."""
    from mfg.cli import main as solve_main

    t0 = time.perf_counter()
    args = [a for s in sets for a in ("--set", s)]
    if solve_main([*args, "--out", str(out), "--no-figures", "--overwrite"]) != 0:
        raise SystemExit(f"solve-mfg {' '.join(args)} failed")
    summary = json.loads((out / "summary.json").read_text())
    nash = summary["results"]["nash"]
    return {"wall_s": time.perf_counter() - t0, "aoi": nash["social_cost"],
            "iterations": nash["iterations"], "converged": nash["converged"],
            "relative_exploitability": nash["relative_exploitability"],
            "sensor_model": summary["sensor_model"], "grid_n": summary["grid"]["n"]}


def case_default(args) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        r = solve_cli([f"solver.max_iter={args.max_iter}"], Path(tmp) / "s")
    r["unchanged"] = abs(r["aoi"] - DEFAULT_AOI) <= 1e-9 * DEFAULT_AOI
    return r


def agreement(num_uavs: int, num_sensors: int, area: float, args) -> dict:
    """Both forms' solves of one scenario: their predictions and times."""
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for form in ("classes", "sensors"):
            sets = [f"num_uavs={num_uavs}", f"num_sensors={num_sensors}", f"area={area}",
                    f"solver.sensor_form={form}", f"solver.max_iter={args.max_iter}"]
            out[form] = solve_cli(sets, Path(tmp) / form)
    out["ratio"] = out["classes"]["aoi"] / out["sensors"]["aoi"]
    return out


def case_agree300(args) -> dict:
    return agreement(30, 300, 1000.0, args)


def case_dense3000(args) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        auto = solve_cli(["num_uavs=300", "num_sensors=3000",
                          f"solver.max_iter={args.max_iter}"], Path(tmp) / "auto")
    if args.no_reference:
        return {"auto": auto}
    ref = agreement(300, 3000, 1000.0, args)
    return {"auto": auto, **ref}


def case_scaling(args) -> dict:
    """One Nash iteration's cost (evaluate: coupling, HJB, FPK) at the paper's densities
    (20 UAVs and 100 sensors per km^2) on growing fields with the automatic grid."""
    from mfg.nash import evaluate, make_problem, nash_coupling, policy_flow
    from mfg.solver_config import SolverConfig
    from mfg.system.scenario import Scenario

    rows = []
    for area in args.scaling_areas:
        km2 = (area / 1000.0) ** 2
        sc = Scenario(num_uavs=round(20 * km2), num_sensors=round(100 * km2), area=area)
        t0 = time.perf_counter()
        pr = make_problem(sc, SolverConfig())
        build = time.perf_counter() - t0
        zero = __import__("numpy").zeros((pr.steps, pr.grid.n, pr.grid.n))
        flow = policy_flow(pr, zero, zero)
        t0 = time.perf_counter()
        first = evaluate(pr, flow, nash_coupling)  # cold: no candidate arcs yet
        cold = time.perf_counter() - t0
        t0 = time.perf_counter()  # the next iteration's work: the best response's coupling
        evaluate(pr, first.best_response, nash_coupling)
        it = time.perf_counter() - t0
        rows.append({"area": area, "I": sc.num_uavs, "J": sc.num_sensors, "n": pr.grid.n,
                     "cells": pr.grid.size, "form": pr.ages.form,
                     "columns": pr.ages.num_classes, "build_s": build, "cold_s": cold,
                     "iteration_s": it,
                     "us_per_cell": 1e6 * it / pr.grid.size})
    return {"rows": rows}


def predicted_against_swarm(num_uavs: int, num_sensors: int, area: float, args) -> dict:
    """``solve-mfg`` on the defaults, then ``evaluate-mfg`` (2 episodes) of its controller:
    the prediction against that swarm's AoI."""
    from compare.cli import main as compare_main

    with tempfile.TemporaryDirectory() as tmp:
        sol = Path(tmp) / "solution"
        r = solve_cli([f"num_uavs={num_uavs}", f"num_sensors={num_sensors}", f"area={area}",
                       f"solver.max_iter={args.max_iter}"], sol)
        t0 = time.perf_counter()
        ev = Path(tmp) / "eval"
        if compare_main(["evaluate-mfg", "--solution", str(sol), "--eval-episodes", "2",
                         "--out", str(ev)]) != 0:
            raise SystemExit("evaluate-mfg failed")
        swarm = json.loads((ev / "summary.json").read_text())["avg_aoi_mean"]
    r.update({"evaluate_s": time.perf_counter() - t0, "swarm_aoi": swarm,
              "prediction_ratio": r["aoi"] / swarm})
    return r


def case_mid(args) -> dict:
    return predicted_against_swarm(200, 1000, 3162.0, args)


def case_city(args) -> dict:
    return predicted_against_swarm(1000, 5000, 7071.0, args)


def case_dense(args) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        return solve_cli(["num_uavs=10000", "num_sensors=100000",
                          f"solver.max_iter={args.max_iter}"], Path(tmp) / "dense")


def case_region(args) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        return solve_cli(["num_uavs=20000", "num_sensors=100000", "area=31623",
                          f"solver.max_iter={args.max_iter}"], Path(tmp) / "region")


CASES = {name: globals()[f"case_{name}"] for name in (*FAST, *HEAVY)}


def run_child(name: str, argv: list[str]) -> dict:
    """The case in a child process: its result with its own peak memory and wall time."""
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, __file__, "--child", name, *argv],
                          capture_output=True, text=True)
    if proc.returncode != 0:
        return {"error": proc.stderr.strip().splitlines()[-1:] or ["failed"],
                "wall_s": time.perf_counter() - t0}
    return json.loads(proc.stdout.strip().splitlines()[-1])


def report(name: str, r: dict) -> str:
    """One line per case: its numbers and verdicts."""
    mem = f"peak {r.get('peak_mb', 0):.0f} MB"
    if "error" in r:
        return f"{name}: FAILED {r['error']}"
    if name == "default":
        return (f"default (I=30, J=100, {r['sensor_model']['form']}): {r['aoi']:.10g} s in"
                f" {r['iterations']} it, wall time {r['wall_s']:.1f} s, {mem};"
                f" {'unchanged' if r['unchanged'] else 'CHANGED'} against {DEFAULT_AOI:.10g}")
    if name == "scaling":
        rows = r["rows"]
        lines = [f"  L={x['area']:g} m I={x['I']} J={x['J']} n={x['n']} ({x['form']},"
                 f" {x['columns']} columns): iteration {x['iteration_s']:.2f} s,"
                 f" {x['us_per_cell']:.1f} us/cell (build {x['build_s']:.1f} s, the first iteration"
                 f" {x['cold_s']:.1f} s)" for x in rows]
        growth = rows[-1]["us_per_cell"] / rows[0]["us_per_cell"]
        return ("scaling, one Nash iteration's wall time per cell:\n" + "\n".join(lines)
                + f"\n  per-cell time ratio largest/smallest {growth:.2f}"
                f" ({'met' if growth <= 1.5 else 'MISSED'}: <= 1.5 is growth no faster than"
                f" the cells), {mem}")
    if name in ("agree300", "dense3000") and "ratio" in r:
        c, s = r["classes"], r["sensors"]
        line = (f"{name}: classes {c['aoi']:.6g} s ({c['sensor_model']['columns']} classes,"
                f" {c['iterations']} it, converged {c['converged']}, {c['wall_s']:.1f} s)"
                f" vs sensors {s['aoi']:.6g} s ({s['iterations']} it, {s['wall_s']:.1f} s):"
                f" ratio {r['ratio']:.5f} ({'met' if abs(r['ratio'] - 1) < 0.01 else 'MISSED'}"
                f" within 1%), {mem}")
        if "auto" in r:
            line = auto_line(r["auto"], 30.0) + "\n" + line
        return line
    if name == "dense3000":
        return auto_line(r["auto"], 30.0) + f", {mem}"
    if name in ("mid", "city"):
        ok = (name == "mid" or r["wall_s"] <= 300) and abs(r["prediction_ratio"] - 1) <= 0.03
        return (auto_line(r, 300.0) + f"; evaluate-mfg 2 episodes {r['evaluate_s']:.1f} s,"
                f" swarm {r['swarm_aoi']:.4g} s, prediction/swarm {r['prediction_ratio']:.4f}"
                f" ({'met' if ok else 'MISSED'}: <= 5 min and within 3%), {mem}")
    ok = r["wall_s"] <= 600 and r.get("peak_mb", 0) < 8192
    return auto_line(r, 600.0) + f", {mem} ({'met' if ok else 'MISSED'}: <= 10 min, < 8 GB)"


def auto_line(r: dict, limit: float) -> str:
    m = r["sensor_model"]
    verdict = "met" if r["wall_s"] <= limit else "MISSED"
    return (f"solve-mfg n={r['grid_n']} {m['form']} ({m['columns']} columns): {r['aoi']:.6g} s"
            f" in {r['iterations']} it (converged {r['converged']}, relative exploitability"
            f" {r['relative_exploitability']:.2g}), wall time {r['wall_s']:.1f} s"
            f" ({verdict}: <= {limit:g} s)")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("cases", nargs="*", help=f"of {', '.join(CASES)} (default: the fast)")
    p.add_argument("--heavy", action="store_true", help="add the heavy cases")
    p.add_argument("--max-iter", type=int, default=300, help="solver.max_iter of each solve")
    p.add_argument("--no-reference", action="store_true",
                   help="dense3000 without the per-sensor reference solve (404 s before)")
    p.add_argument("--scaling-areas", type=float, nargs="+",
                   default=[7071.0, 10000.0, 14142.0], help="fields of the scaling case, m")
    p.add_argument("--child", help=argparse.SUPPRESS)
    args, _ = p.parse_known_args()
    if args.child:
        r = CASES[args.child](args)
        print(json.dumps({**r, "peak_mb": peak_mb()}))
        return
    from mfg.runs.machine import with_load

    unknown = [c for c in args.cases if c not in CASES]
    if unknown:
        p.error(f"unknown case {unknown[0]!r}: allowed {', '.join(CASES)}")
    names = args.cases or [*FAST, *(HEAVY if args.heavy else ())]
    passed = [a for a in sys.argv[1:] if a not in names and a != "--heavy"]
    for name in names:
        print(with_load(report(name, run_child(name, passed))), flush=True)


if __name__ == "__main__":
    main()
