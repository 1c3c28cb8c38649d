"""ε-Nash certificates (compare/certify/certificates.py, ``mfaoi-compare certify``): the gains are
measured
on common random numbers (no deviation gains exactly 0, the undeviated swarm is
``evaluate``'s MFG controller episode for episode), the best response at I = 1 is the
single-agent learner bit for bit, the best deviation found never loses against the equilibrium
beyond its CI, the log-log fit recovers known slopes, and the command keeps the usual contract
(bad input: one line, exit 2, nothing written; Ctrl-C keeps finished cells, --resume ends
with the same results)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from compare.certify.certificates import (
    CertifyConfig,
    best_deviation,
    certify_cell,
    fit_loglog,
    gain,
    solve_equilibrium,
)
from compare.cli import main
from mfg.solver_config import SolverConfig
from mfg.system.scenario import Scenario
from rl.core import SwarmCore
from rl.deviation_game import DEVIATIONS, own_slot_cost, play
from rl.deviation_learner import DeviationTrainer
from rl.evaluate import evaluate
from rl.mfg_policy import MFGPolicy
from rl.mfhppo import PPOTrainer
from rl.run_api import LEARNED, Budget, DeviationGame, Evaluation, Flight, Inputs, run
from rl.train_config import PPOConfig

torch.set_num_threads(1)
SMALL = Scenario(num_uavs=3, num_sensors=10, area=500.0, seed=3)
# the proportional model, whose field flies the sampled rule (MFGPolicy's default) and whose
# deviations include mfg-aware (the matching model: test_certify_matching)
SOLVER = SolverConfig(n=8, polling="proportional")
TINY_NET = dict(encoder=8, hidden=16, lstm_hidden=16)


@pytest.fixture(scope="module")
def small_solution():
    return solve_equilibrium(SMALL, SOLVER)[0]


@pytest.fixture(scope="module")
def solution_dir(tmp_path_factory):
    """A solve-mfg folder of SMALL, for the command."""
    from mfg.cli import main as solve_main

    out = tmp_path_factory.mktemp("sol") / "mfg"
    sets = [f"--set={k}={getattr(SMALL, k)}" for k in ("num_uavs", "num_sensors", "area",
                                                        "seed")]
    assert solve_main([*sets, "--set=solver.n=8", "--no-figures", "--out", str(out)]) == 0
    return out


def test_no_deviation_gains_exactly_zero_and_is_evaluates_mfg_controller(small_solution):
    """UAV 0 'deviating' to the MFG policy itself changes nothing, episode for episode; the
    undeviated swarm's AoI is rl.evaluate's for the MFG controller (the same random numbers)."""
    base = play(MFGPolicy(small_solution), None, SMALL, 30, 5, 1e-4)
    same = play(MFGPolicy(small_solution), DEVIATIONS["mfg"](), SMALL, 30, 5, 1e-4)
    np.testing.assert_array_equal(same.swarm, base.swarm)
    np.testing.assert_array_equal(same.own, base.own)
    g = gain(base, same)
    assert g["own_gain"] == 0.0 and g["swarm_gain"] == 0.0
    ref = evaluate(MFGPolicy(small_solution), SMALL, 30, 5)
    np.testing.assert_allclose(base.swarm, ref.avg_aoi, rtol=1e-12)


def test_the_run_api_plays_the_game_a_certify_cell_plays(small_solution):
    """One deviation is one run of the run API: the MFG controller with a DeviationGame scores
    the game's own episodes (the swarm's as rl.evaluate scores the MFG controller, episode for
    episode, and UAV 0's own cost), a hand deviation's and a learned one's (trained for the
    budget's episodes from its own seed) as the game itself plays them."""
    flight = Inputs(flight=Flight(small_solution, SOLVER))

    def record(game, train_episodes=0):
        return run("mfg", SMALL, Budget(train_episodes, 12), SMALL.seed,
                   Evaluation(seed=5, game=game), flight)

    base = record(DeviationGame(motion_cost=1e-4))
    ref = evaluate(MFGPolicy(small_solution), SMALL, 12, 5)
    np.testing.assert_allclose(base.result.avg_aoi, ref.avg_aoi, rtol=1e-12)
    np.testing.assert_allclose(base.result.costs, ref.costs, rtol=1e-12)
    np.testing.assert_array_equal(base.result.clipped, ref.clipped)
    hover = record(DeviationGame("hover", 1e-4)).game
    alone = play(MFGPolicy(small_solution), DEVIATIONS["hover"](), SMALL, 12, 5, 1e-4)
    np.testing.assert_array_equal(hover.own, alone.own)
    np.testing.assert_array_equal(hover.swarm, alone.swarm)
    cfg = PPOConfig(**TINY_NET, num_envs=4, num_minibatches=2)
    learned = record(DeviationGame(LEARNED, 1e-4, cfg, train_seed=9), train_episodes=8)
    trainer = DeviationTrainer(SMALL, cfg, 9, MFGPolicy(small_solution), 1e-4)
    rows = [trainer.iterate() for _ in range(2)]
    assert [r["avg_aoi"] for r in learned.rows] == [r["avg_aoi"] for r in rows]
    again = play(MFGPolicy(small_solution), trainer.deviation(), SMALL, 12, 5, 1e-4)
    np.testing.assert_array_equal(learned.game.own, again.own)
    with pytest.raises(ValueError, match="unknown deviation 'teleport'"):
        record(DeviationGame("teleport"))
    with pytest.raises(ValueError, match="trains nothing"):
        run("mfhppo", SMALL, Budget(0, 2), 0, Evaluation(game=DeviationGame()))


def test_hovering_own_cost_is_minus_the_age_removed_alone_over_j(small_solution):
    """A hovering UAV pays no motion cost: its own cost is −(age its lone deliveries removed)/J
    per slot, so it lies in [−max age / J, 0]; flying adds (ε/2)|v|² Δt."""
    hover = play(MFGPolicy(small_solution), DEVIATIONS["hover"](), SMALL, 20, 1, 1e-4)
    assert (hover.own <= 0).all()
    assert (hover.own >= -(SMALL.initial_aoi_max + SMALL.horizon) / SMALL.num_sensors).all()
    core = SwarmCore(SMALL, 4)
    core.reset(np.random.default_rng(0))
    removable = core.residual_age()
    speed = np.full((4, SMALL.num_uavs), 20.0)  # above v_max = 15: the clipped speed pays
    sensor = np.zeros((4, SMALL.num_uavs), dtype=np.int64)
    res = core.step(np.zeros_like(speed), speed, sensor)
    flying = own_slot_cost(core, removable, speed[:, 0], sensor, res.success, 2.0)
    free = own_slot_cost(core, removable, speed[:, 0], sensor, res.success, 0.0)
    np.testing.assert_allclose(flying - free, 0.5 * 2.0 * SMALL.v_max ** 2 * SMALL.slot)


def test_best_response_of_a_lone_uav_is_the_single_agent_learner():
    """The known case: at I = 1 there is no field, and with ε = 0 the deviation trainer is
    MF-HPPO for one UAV, bit for bit (same rows); its evaluated gain over the MFG controller is
    the difference of their rl.evaluate scores on the same episodes."""
    lone = dataclasses.replace(SMALL, num_uavs=1)
    sol = solve_equilibrium(lone, SOLVER)[0]
    # the deviator learns unguided (guide = auto is none for it): compare with the same
    cfg = PPOConfig(**TINY_NET, num_envs=4, num_minibatches=2, deterministic_eval=True,
                    guide="none")
    dev = DeviationTrainer(lone, cfg, 7, MFGPolicy(sol), motion_cost=0.0)
    ref = PPOTrainer(lone, cfg, 7)
    for _ in range(3):
        a, b = dev.iterate(), ref.iterate()
        for key in ("avg_aoi", "return", "pg_loss", "v_loss", "entropy", "approx_kl"):
            assert a[key] == b[key], key
    base = play(MFGPolicy(sol), None, lone, 20, 2, 0.0)
    learned = play(MFGPolicy(sol), dev.deviation(), lone, 20, 2, 0.0)
    np.testing.assert_allclose(learned.swarm, evaluate(ref.policy(), lone, 20, 2).avg_aoi,
                               rtol=1e-12)
    mfg = evaluate(MFGPolicy(sol), lone, 20, 2).avg_aoi
    assert gain(base, learned)["swarm_gain"] == pytest.approx(
        (mfg - learned.swarm).mean(), rel=1e-12)


def test_the_best_deviation_found_gains_at_least_zero_within_its_ci(small_solution):
    """Against the frozen equilibrium the best deviation found (learned or hand-designed) is
    no worse than not deviating beyond its CI, in the deviator's own cost."""
    cfg = CertifyConfig(sizes="3", layouts="uniform", deviations="hover,mfg-aware",
                        train_episodes=48, eval_episodes=40, select_episodes=20)
    cell = certify_cell(Flight(small_solution, SOLVER), SMALL, cfg, PPOConfig(**TINY_NET))
    name, own, half = best_deviation(cell)
    assert own + half >= 0, (name, own, half)
    assert set(cell["hand"]) == {"hover", "mfg-aware"} and len(cell["learned"]) == 1


def test_loglog_fit_recovers_known_slopes():
    sizes = np.array([5.0, 10, 30, 100, 300])
    exact = fit_loglog(sizes, 0.2 * sizes ** -0.5)
    assert exact["slope"] == pytest.approx(-0.5, abs=1e-12) and exact["slope_ci95"] < 1e-9
    rng = np.random.default_rng(0)
    noisy = fit_loglog(sizes, 0.2 * sizes ** -1.0 * np.exp(0.1 * rng.standard_normal(5)))
    assert abs(noisy["slope"] + 1.0) <= noisy["slope_ci95"]
    assert fit_loglog(sizes, np.array([1.0, -1, -1, -1, 1])) is None  # < 3 positive gains
    gains = 0.2 * sizes ** -0.5
    unresolved = np.where(sizes > 10, 2 * gains, 0.1 * gains)  # CIs wider than the last three
    assert fit_loglog(sizes, gains, unresolved) is None
    assert fit_loglog(sizes, gains, 0.5 * gains)["points"] == 5


@pytest.mark.parametrize("sets, words", [
    (["certify.sizes=0,5"], "certify.sizes"),
    (["certify.layouts=uniform,moon"], "certify.layouts"),
    (["certify.deviations=hover,teleport"], "certify.deviations"),
    (["certify.eval_episodes=1"], "certify.eval_episodes"),
    (["ppo.announce_rounds=2"], "ppo.announce_rounds"),
    (["num_uavs=7"], "num_uavs"),
    (["certify=3"], "--set certify needs a key"),
    (["certify.sizes=abc"], "certify.sizes"),  # named once, not certify.certify.sizes
])
def test_bad_input_is_one_line_exit_2_nothing_written(solution_dir, tmp_path, capsys, sets,
                                                      words):
    out = tmp_path / "cert"
    argv = ["certify", "--solution", str(solution_dir), "--out", str(out)]
    assert main(argv + [f"--set={s}" for s in sets]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err
    assert "certify.certify" not in err and "ppo.ppo" not in err  # each key named once
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("argv, words", [
    (["--workers", "0"], "--workers = 0 is out of range: allowed [1, inf]"),
    (["--workers", "-2"], "--workers = -2 is out of range"),
    (["--no-solution"], "--solution DIR is required"),
])
def test_bad_workers_or_no_solution_is_one_line_exit_2(solution_dir, tmp_path, capsys, argv,
                                                        words):
    out = tmp_path / "cert"
    given = [] if argv == ["--no-solution"] else ["--solution", str(solution_dir), *argv]
    assert main(["certify", *given, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


def test_interrupted_run_resumes_to_the_same_results(solution_dir, tmp_path, monkeypatch,
                                                     capsys):
    """Ctrl-C during the second cell keeps the first; --resume finishes with the cells an
    uninterrupted run writes, and the folder holds config, seed, versions, page and figure.
    The uninterrupted run has two workers (each cell a child process of the engine), the
    others one (the cells in this process, compare.certify.cells): the same cells."""
    sets = ["--set=certify.sizes=2,3", "--set=certify.layouts=uniform",
            "--set=certify.deviations=hover,mfg-max", "--set=certify.train_episodes=0",
            "--set=certify.eval_episodes=10", "--set=certify.select_episodes=5"]
    whole = tmp_path / "whole"
    assert main(["certify", "--solution", str(solution_dir), *sets, "--out", str(whole),
                 "--no-progress", "--workers", "2"]) == 0
    assert sorted(p.name for p in (whole / "logs").iterdir()) == [
        f"uniform_I{i}.{s}" for i in (2, 3) for s in ("stderr", "stdout")]
    import compare.certify.cells as cells  # where a cell is made, in this process

    real = cells.certify_cell
    calls = []

    def stop_second(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(cells, "certify_cell", stop_second)
    cut = tmp_path / "cut"
    assert main(["certify", "--solution", str(solution_dir), *sets, "--out", str(cut),
                 "--no-progress"]) == 130
    assert not cut.exists()
    assert [p.name for p in (tmp_path / ".cut.certify" / "cells").iterdir()] == ["uniform_I2.json"]
    assert main(["certify", "--solution", str(solution_dir), "--out", str(cut)]) == 2  # exists
    monkeypatch.setattr(cells, "certify_cell", real)
    # the command the interrupt printed: --solution is read from the run
    assert main(["certify", "--out", str(cut), "--resume", "--no-progress"]) == 0
    for name in ("config.toml", "seed.txt", "versions.json", "certify.md", "certify.png",
                 "certify.csv", "summary.json"):
        assert (cut / name).is_file(), name
    a = json.loads((whole / "summary.json").read_text())["cells"]
    b = json.loads((cut / "summary.json").read_text())["cells"]
    strip = [{k: v for k, v in c.items() if k not in ("wall_s", "solution")} for c in a]
    assert strip == [{k: v for k, v in c.items() if k not in ("wall_s", "solution")} for c in b]
    assert "slope" in capsys.readouterr().out
    assert Path(cut / "config.toml").read_text().count("[certify]") == 1


def _gain(own: float, ci: float) -> dict[str, float]:
    return {"own_gain": own, "own_gain_ci95": ci, "swarm_gain": own, "swarm_gain_ci95": ci,
            "selection_own_gain": own}


def test_certify_figure_keeps_the_sign_of_a_gain():
    """A deviation that loses sits below 0 with its CI (issue 24: |gain| on log axes put a
    loss of 1.25 s where a gain of that size would be); I is ticked at the sizes."""
    from compare.certify.cli import gains_figure

    sizes, gains = [5, 10, 30], [0.5, -1.25, 0.001]
    cells = [{"layout": "uniform", "num_uavs": i, "best_hand": "hover", "learned_mean": None,
              "hand": {"hover": _gain(g, 0.01)}} for i, g in zip(sizes, gains, strict=True)]
    summary = {"uniform": {"sizes": sizes, "fits": {"best_own": None, "best_swarm": None}}}
    fig = gains_figure(cells, summary)
    for ax in fig.axes[:2]:
        assert ax.get_yscale() == "symlog" and ax.get_ylim()[0] < -1.25
        (points, *_), = [c.lines for c in ax.containers]
        assert list(points.get_ydata()) == gains  # signed, not |gain|
        assert [t.get_text() for t in ax.get_xticklabels()] == ["5", "10", "30"]
