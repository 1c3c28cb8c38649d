"""Learning guided by the equilibrium against the unguided learner (issue 15), at the paper's
scale (I = 20, J = 100, 1000 m, uniform sensors), one training seed, equal episodes: solves the
scenario's mean-field equilibrium, trains MF-HPPO once unguided and once per guide
(``ppo.guide = warm``, ``kl``, ``value``, ...), evaluates each on the 100 common-random-number
episodes of seed 0 (as ``benchmarks/learner_targets.py``), and prints the final AoI with its
95% CI, the paired difference to the unguided run, and the learning curve's "episodes to reach
the unguided learner's final training AoI".

    python benchmarks/guide_targets.py --out docs/reports/guide_data             # all four
    python benchmarks/guide_targets.py --variants none,kl --episodes 400 --out DIR

Each variant writes ``DIR/<variant>.json`` (curve, evaluation, timing) as it finishes; a rerun
skips the variants already there (interrupt and rerun to resume). Timings depend on the load:
the script prints the load average beside them.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from learner_targets import EVAL_EPISODES, EVAL_SEED, SCENARIOS  # noqa: E402

from compare.stats import mean_ci95  # noqa: E402
from mfg.plots import MARKERS, note_coinciding  # noqa: E402
from mfg.runs.config import from_mapping  # noqa: E402
from mfg.runs.machine import with_load  # noqa: E402
from mfg.system.scenario import Scenario  # noqa: E402
from rl.evaluate import evaluate  # noqa: E402
from rl.mfhppo import PPOTrainer  # noqa: E402
from rl.train_run import resolve_configs  # noqa: E402

# What each variant sets on top of the preset (the solution is added by the script).
VARIANTS = {"none": {}, "warm": {"guide": "warm"}, "kl": {"guide": "kl"},
            "value": {"guide": "value"}, "warm+kl": {"guide": "warm+kl"}}
SMOOTH = 10  # iterations in the running mean of the training AoI (the learning curve)


def solve(scenario: Scenario, folder: Path) -> None:
    bindir = Path(sys.executable).parent
    sets = [f"--set={k}={getattr(scenario, k)}" for k in ("num_uavs", "num_sensors", "area",
                                                           "seed")]
    subprocess.run([str(bindir / "solve-mfg"), *sets, "--no-figures", "--out", str(folder)],
                   check=True, capture_output=True, cwd=folder.parent)


def running_mean(x: np.ndarray, k: int) -> np.ndarray:
    c = np.cumsum(np.insert(x, 0, 0.0))
    out = np.empty(len(x))
    for i in range(len(x)):
        lo = max(0, i + 1 - k)
        out[i] = (c[i + 1] - c[lo]) / (i + 1 - lo)
    return out


def train_variant(name: str, args, solution: Path) -> dict:
    extra = dict(VARIANTS[name])
    if extra:
        extra["guide_solution"] = str(solution)
    settings = [*(f"{k}={v}" for k, v in SCENARIOS["paper"].items()), f"seed={args.seed}",
                *(f"ppo.{o}" for o in args.overrides),
                *(f"ppo.{k}={v}" for k, v in extra.items())]
    scenario, cfg = resolve_configs("mfhppo", args.preset, None, settings)
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    trainer = PPOTrainer(scenario, cfg, scenario.seed)
    init_s = time.perf_counter() - t0
    rows = []
    while trainer.episodes_done < args.episodes:
        rows.append(trainer.iterate())
        if len(rows) % 20 == 0:
            print(f"  {name}: episode {rows[-1]['episode']:4d}  train AoI"
                  f" {rows[-1]['avg_aoi']:.3f}  {time.perf_counter() - t0:.0f} s", flush=True)
    train_s = time.perf_counter() - t0
    eval_sc = from_mapping(Scenario, {**SCENARIOS["paper"], "seed": EVAL_SEED})
    res = evaluate(trainer.policy("mfhppo"), eval_sc, EVAL_EPISODES, EVAL_SEED)
    return {"variant": name, "config": {k: getattr(cfg, k) for k in
                                        ("guide", "guide_coef", "guide_anneal",
                                         "guide_value_weight", "guide_bc_episodes",
                                         "guide_bc_steps")},
            "preset": args.preset, "overrides": args.overrides, "seed": args.seed,
            "episodes": [r["episode"] for r in rows], "train_aoi": [r["avg_aoi"] for r in rows],
            "eval_aoi": res.avg_aoi.tolist(), "eval_mean": res.mean, "eval_ci95": res.ci95,
            "init_s": init_s, "train_s": train_s, "load_start": load,
            "load_end": os.getloadavg()[0], **trainer.guide_stats}


def episodes_to_reach(run: dict, level: float) -> int | None:
    smooth = running_mean(np.asarray(run["train_aoi"]), SMOOTH)
    hit = np.nonzero(smooth <= level)[0]
    return int(run["episodes"][hit[0]]) if len(hit) else None


def report(runs: dict[str, dict]) -> None:
    base = runs.get("none")
    level = None
    if base is not None:
        tail = np.asarray(base["train_aoi"])[-max(1, len(base["train_aoi"]) // 10):]
        level = float(tail.mean())
        print(f"unguided final training AoI (last 10% of iterations): {level:.3f} s")
    print("| run | evaluated AoI, s | − unguided, paired | episodes to the unguided final"
          " training AoI | training s (load) |")
    print("|---|---|---|---|---|")
    for name, run in runs.items():
        paired = ""
        if base is not None and name != "none":
            d, h = mean_ci95(np.asarray(run["eval_aoi"]) - np.asarray(base["eval_aoi"]))
            paired = f"{d:+.3f} ± {h:.3f}"
        reach = episodes_to_reach(run, level) if level is not None else None
        print(f"| {name} | {run['eval_mean']:.3f} ± {run['eval_ci95']:.3f} | {paired} |"
              f" {reach if reach is not None else 'not reached'} |"
              f" {run['train_s']:.0f} ({run['load_start']:.1f}–{run['load_end']:.1f}) |")
    levels = (6.0, 5.5, 5.0, 4.8)
    print("\nepisodes until the running mean of the training AoI reaches", levels, "s:")
    for name, run in runs.items():
        print(f"  {name}: {[episodes_to_reach(run, lv) for lv in levels]}")


def plot_curves(runs: dict[str, dict], path: Path) -> None:
    """Learning curves: the running mean (SMOOTH iterations) of the training AoI."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    curves = {}
    for index, (name, run) in enumerate(runs.items()):
        label = f"{name}: evaluated {run['eval_mean']:.3f} ± {run['eval_ci95']:.3f} s"
        curves[label] = running_mean(np.asarray(run["train_aoi"]), SMOOTH)
        # a marker every tenth of the run, staggered per curve: a curve drawn under another
        # one still shows
        every = max(1, len(curves[label]) // 10)
        ax.plot(run["episodes"], curves[label], label=label, marker=MARKERS[index],
                markevery=(index * every // len(runs), every), markersize=4)
    ax.set_xlabel("training episodes")
    ax.set_ylabel(f"training average AoI, s (mean of {SMOOTH} iterations)")
    ax.set_ylim(top=min(8.0, ax.get_ylim()[1]))
    note_coinciding(ax, curves, unit="s")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("MF-HPPO guided by the equilibrium, I = 20, J = 100, seed 0")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--variants", default="none,warm,kl,value")
    ap.add_argument("--preset", default="default")
    ap.add_argument("--episodes", type=int, default=800)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--set", dest="overrides", action="append", default=[],
                    help="a ppo key for every variant, e.g. guide_coef=0.3")
    ap.add_argument("--out", required=True, help="folder for the per-variant JSON files")
    ap.add_argument("--figure", metavar="PNG", help="also draw the learning curves there")
    args = ap.parse_args()
    torch.set_num_threads(1)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    names = args.variants.split(",")
    unknown = [n for n in names if n not in VARIANTS]
    if unknown:
        sys.exit(f"unknown variants {unknown}: expected {', '.join(VARIANTS)}")
    print(with_load(f"paper scale, preset {args.preset}, {args.episodes} episodes, seed"
                    f" {args.seed}"), flush=True)
    runs = {}
    with tempfile.TemporaryDirectory() as tmp:
        solution = Path(tmp, "mfg")
        solve(from_mapping(Scenario, {**SCENARIOS["paper"], "seed": args.seed}), solution)
        for name in names:
            path = out / f"{name}.json"
            if path.is_file():
                runs[name] = json.loads(path.read_text(encoding="utf-8"))
                continue
            runs[name] = train_variant(name, args, solution)
            path.write_text(json.dumps(runs[name]) + "\n", encoding="utf-8")
            print(f"{name}: {runs[name]['eval_mean']:.3f} ± {runs[name]['eval_ci95']:.3f} s,"
                  f" {runs[name]['train_s']:.0f} s", flush=True)
    report(runs)
    if args.figure:
        plot_curves(runs, Path(args.figure))


if __name__ == "__main__":
    main()
