"""Issue 35's scaling figure: solve time, simulation time per slot and peak memory against the
swarm's size, for each method, at the paper's densities (20 UAVs and 100 sensors per km^2, the
field scaled to match) and on the default 1 km field.

    python benchmarks/scaling_figure.py           # measure (minutes), write the JSON, draw
    python benchmarks/scaling_figure.py --draw    # redraw docs/figures/scaling.png from it

Methods: ``solve-mfg`` (the PDE's solve, its own process, ``/usr/bin/time``'s peak RSS);
``matching`` (the heuristic), ``mfg`` (the equilibrium's controller: v* and the matching rule,
on a steady-swirl solution, its cost does not depend on the solution's quality) and
``mfhppo-k16`` (MF-HPPO's network with ``ppo.candidates = 16``, untrained: a trained one costs
the same per slot) flying one episode (benchmarks/swarm_timing.py), each point in its own
process so that its peak RSS is its own (the interpreter and its imports included: torch's
~0.3 GB for MF-HPPO). J = 5 I throughout. Points too large for a run of minutes come from
docs/figures/scaling_earlier.json (earlier measurements, each with its command and load),
drawn hollow; its points without a number are to be measured (their command is given).

Writes docs/figures/scaling.json (every point with the load average beside it) and
docs/figures/scaling.png.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
FIGURES = HERE.parent / "docs" / "figures"
DATA, EARLIER, FIGURE = (FIGURES / "scaling.json", FIGURES / "scaling_earlier.json",
                         FIGURES / "scaling.png")
SIM_METHODS = ("matching", "mfg", "mfhppo-k16")
# (I, field side m, slots timed); J = 5 I
SERIES = {
    "density": ((20, 1000.0, 8), (200, 3162.0, 6), (1000, 7071.0, 4), (5000, 15811.0, 3)),
    # on 1 km every UAV reaches every sensor: the auction's price wars are solved exactly
    # there (rl/auction.py), so I = 1,000 runs in seconds per slot
    "field": ((20, 1000.0, 8), (100, 1000.0, 6), (300, 1000.0, 4), (1000, 1000.0, 4)),
}
SOLVES = {"density": ((20, 1000.0), (200, 3162.0)),
          "field": ((20, 1000.0), (100, 1000.0), (300, 1000.0))}
TITLES = {"density": "paper's density (field scaled)", "field": "default 1 km field"}


def scenario_sets(i: int, area: float) -> list[str]:
    """The ``--set`` arguments of a point's scenario."""
    return ["--set", f"num_uavs={i}", "--set", f"num_sensors={5 * i}", "--set", f"area={area:g}"]


def measure_sim(method: str, i: int, area: float, slots: int) -> dict:
    """One point of a policy flying the simulator, in this process (``--point``)."""
    sys.path.insert(0, str(HERE))
    from swarm_timing import policy_for, slot_seconds

    from mfg.system.scenario import Scenario

    sc = Scenario(num_uavs=i, num_sensors=5 * i, area=area)
    out = slot_seconds(policy_for(method, sc), sc, slots)
    return {**out, "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}


def sim_point(method: str, i: int, area: float, slots: int) -> dict:
    """A simulator point measured in its own process."""
    text = subprocess.run([sys.executable, __file__, "--point", method, str(i), str(area),
                           str(slots)], check=True, capture_output=True, text=True).stdout
    return json.loads(text.strip().splitlines()[-1])


def solve_point(i: int, area: float) -> dict:
    """``solve-mfg`` on the point's scenario, defaults otherwise: wall seconds, peak RSS."""
    with tempfile.TemporaryDirectory() as tmp:
        timing = Path(tmp) / "time.txt"
        subprocess.run(["/usr/bin/time", "-f", "%e %U %S %M", "-o", str(timing),
                        sys.executable, "-m", "mfg.cli", *scenario_sets(i, area),
                        "--out", str(Path(tmp) / "sol")], check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        wall, user, system, peak_kb = timing.read_text().split()[-4:]
        summary = json.loads((Path(tmp) / "sol" / "summary.json").read_text())
    return {"wall_s": float(wall), "cpu_s": float(user) + float(system),
            "peak_mb": float(peak_kb) / 1024.0,
            "iterations": summary.get("iterations")}


def measure(names: list[str]) -> dict:
    """Every point of the series ``names`` of :data:`SERIES` and :data:`SOLVES`, with the load
    beside each."""
    points = []
    for series in names:
        rows = SERIES[series]
        for i, area, slots in rows:
            for method in SIM_METHODS:
                load = os.getloadavg()[0]
                got = sim_point(method, i, area, slots)
                points.append({"series": series, "method": method, "kind": "sim",
                               "num_uavs": i, "num_sensors": 5 * i, "area": area,
                               "slots": slots, "load": load, **got})
                print(json.dumps(points[-1]), flush=True)
        for i, area in SOLVES[series]:
            load = os.getloadavg()[0]
            points.append({"series": series, "method": "solve-mfg", "kind": "solve",
                           "num_uavs": i, "num_sensors": 5 * i, "area": area, "load": load,
                           **solve_point(i, area)})
            print(json.dumps(points[-1]), flush=True)
    return {"machine": f"{os.cpu_count()} CPUs", "points": points}


STYLE = {"matching": ("tab:blue", "o"), "mfg": ("tab:green", "s"),
         "mfhppo-k16": ("tab:purple", "^"), "solve-mfg": ("tab:red", "D")}


def draw(data: dict, earlier: dict, path: Path) -> None:
    """Three panels per series: solve seconds, simulation seconds per slot, peak MB."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    fig, axes = plt.subplots(2, 3, figsize=(13, 7.5), squeeze=False)
    panels = (("solve", "wall_s", "solve time, s"), ("sim", "wall_s", "simulation, s per slot"),
              (None, "peak_mb", "peak memory, MB"))
    later = [p for p in earlier.get("points", []) if p.get(panels[0][1]) is not None
             or p.get("peak_mb") is not None]
    for row, series in enumerate(SERIES):
        for col, (kind, key, label) in enumerate(panels):
            ax = axes[row][col]
            for method, (colour, marker) in STYLE.items():
                for source, hollow in ((data["points"], False), (later, True)):
                    pts = sorted((p for p in source if p["series"] == series
                                  and p["method"] == method and (kind is None or p["kind"] == kind)
                                  and p.get(key) is not None), key=lambda p: p["num_uavs"])
                    if not pts:
                        continue
                    xs, ys = [p["num_uavs"] for p in pts], [p[key] for p in pts]
                    name = method + (" (earlier runs)" if hollow else "")
                    ax.plot(xs, ys, marker=marker, color=colour, label=name,
                            linestyle=":" if hollow else "-",
                            markerfacecolor="none" if hollow else colour)
                    for q in (q for q in pts if q["num_sensors"] != 5 * q["num_uavs"]):
                        ax.annotate(f"J = {q['num_sensors']:,}", (q["num_uavs"], q[key]),
                                    fontsize=7, xytext=(-28, 5), textcoords="offset points")
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlim(10, 5e4)
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
            ax.set_xlabel("UAVs I (sensors J = 5 I unless noted in the JSON)")
            ax.set_ylabel(label)
            ax.set_title(f"{TITLES[series]}: {label.split(',')[0]}", fontsize=10)
            ax.grid(True, which="both", alpha=0.3)
    handles: dict = {}
    for ax in axes.flat:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(lab, h)
    labels = list(handles)
    fig.legend([handles[k] for k in labels], labels, loc="lower center", ncol=4, fontsize=9)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--draw", action="store_true", help="redraw from the JSON, measure nothing")
    p.add_argument("--series", choices=SERIES, action="append",
                   help="measure only this series (repeatable), keeping the JSON's others")
    p.add_argument("--point", nargs=4, metavar=("METHOD", "I", "AREA", "SLOTS"),
                   help=argparse.SUPPRESS)  # one simulator point, in this process
    args = p.parse_args(argv)
    if args.point:
        method, i, area, slots = args.point
        print(json.dumps(measure_sim(method, int(i), float(area), int(slots))))
        return 0
    FIGURES.mkdir(parents=True, exist_ok=True)
    if not args.draw:
        names = args.series or list(SERIES)
        data = measure(names)
        if args.series and DATA.exists():  # keep the other series' points
            kept = [q for q in json.loads(DATA.read_text())["points"]
                    if q["series"] not in names]
            data["points"] = kept + data["points"]
        DATA.write_text(json.dumps(data, indent=1) + "\n")
    earlier = json.loads(EARLIER.read_text()) if EARLIER.exists() else {}
    draw(json.loads(DATA.read_text()), earlier, FIGURE)
    print(f"wrote {DATA} and {FIGURE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
