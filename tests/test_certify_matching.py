"""ε-Nash certificates of the matching model (``solver.polling = "matching"``,
compare/certify/certificates.py):
the field flies the finite swarm's assignment, the undeviated swarm is ``evaluate``'s
matching controller episode for episode, the polling deviation ``mfg-reply`` is the best reply
to the population's assignment (checked against a brute force over every sensor), a deviation
built on the proportional rule is refused naming both models, and the command runs end to end."""

from __future__ import annotations

import json

import numpy as np
import pytest

from compare.certify.certificates import CertifyConfig, certify_cell, gain
from compare.cli import main
from mfg.runs.config import UserInputError
from mfg.solution_file import load_solution
from mfg.solver_config import SolverConfig
from mfg.system.scenario import Scenario
from rl.core import SwarmCore
from rl.deviation_game import DEVIATIONS, play
from rl.evaluate import evaluate
from rl.mfg_policy import MFGPolicy
from rl.run_api import Flight
from rl.train_config import PPOConfig

SMALL = Scenario(num_uavs=4, num_sensors=12, area=500.0, seed=3, episode_slots=12)


@pytest.fixture(scope="module")
def solution_dir(tmp_path_factory):
    """A solve-mfg folder of SMALL with the matching model (solved once for every test)."""
    from mfg.cli import main as solve_main

    out = tmp_path_factory.mktemp("sol") / "mfg"
    sets = [f"--set={k}={getattr(SMALL, k)}" for k in ("num_uavs", "num_sensors", "area",
                                                        "seed", "episode_slots")]
    assert solve_main([*sets, "--set=solver.n=8", "--set=solver.polling=matching",
                       "--set=solver.jit=false", "--no-figures", "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def matching_solution(solution_dir):
    return load_solution(solution_dir)


def brute_force_reply(core: SwarmCore, polls: np.ndarray) -> np.ndarray:
    """UAV 0's best sensor, one episode and one sensor at a time: the age it expects to remove
    alone, r_j p_0j times the chance that no other UAV polling j delivers it."""
    p = core.p_link(core.distances())
    r = core.residual_age()
    c = core.scenario.poll_capacity
    out = np.empty(core.batch_size, dtype=int)
    for b in range(core.batch_size):
        value = []
        for j in range(core.num_sensors):
            alone = 1.0
            for k in range(1, core.num_uavs):
                if polls[b, k] == j:
                    alone *= 1.0 - c * p[b, k, j]
            value.append(r[b, j] * p[b, 0, j] * alone)
        out[b] = int(np.argmax(value))
    return out


def test_reply_is_the_best_poll_against_the_populations_assignment(matching_solution):
    core = SwarmCore(SMALL, 16)
    core.reset(np.random.default_rng(0))
    field = MFGPolicy(matching_solution, polling="matching")
    field.reset(core, np.random.default_rng(1))
    dev = DEVIATIONS["mfg-reply"]()
    rng = np.random.default_rng(2)
    discounted = 0
    for _ in range(5):  # a few slots, so that ages differ from the start's
        action = field.act(core)
        heading, speed, sensor = dev.act(core, action)
        np.testing.assert_array_equal(sensor, brute_force_reply(core, action[2]))
        np.testing.assert_array_equal(speed, action[1][:, 0])  # v*: a polling deviation only
        # others crowding UAV 0's max-weight sensor: the reply must weigh their polls
        greedy = (core.residual_age() * core.p_link(core.distances())[:, 0]).argmax(axis=-1)
        crowd = np.where(rng.random(action[2].shape) < 0.7, greedy[:, None], action[2])
        crowded = dev.act(core, (action[0], action[1], crowd))[2]
        np.testing.assert_array_equal(crowded, brute_force_reply(core, crowd))
        discounted += int((crowded != greedy).sum())
        core.step(*action)
    assert discounted > 0  # the others' polls changed the reply somewhere


def test_undeviated_matching_swarm_is_evaluates_controller_and_mfg_gains_zero(
        matching_solution):
    def field():
        return MFGPolicy(matching_solution, polling="matching")

    base = play(field(), None, SMALL, 12, 5, 1e-4)
    same = play(field(), DEVIATIONS["mfg"](), SMALL, 12, 5, 1e-4)
    g = gain(base, same)
    assert g["own_gain"] == 0.0 and g["swarm_gain"] == 0.0
    ref = evaluate(MFGPolicy(matching_solution, polling="matching"), SMALL, 12, 5)
    np.testing.assert_allclose(base.swarm, ref.avg_aoi, rtol=1e-12)


def test_deviations_follow_the_solutions_polling_model():
    auto = CertifyConfig()
    assert "mfg-aware" in auto.deviation_list("proportional")
    assert "mfg-reply" in auto.deviation_list("matching")
    assert "mfg-aware" not in auto.deviation_list("matching")
    with pytest.raises(UserInputError, match="proportional.*'matching'"):
        CertifyConfig(deviations="hover,mfg-aware").deviation_list("matching")


def test_certify_cell_on_the_matching_model(matching_solution):
    cfg = CertifyConfig(sizes="4", layouts="uniform", train_episodes=0, eval_episodes=10,
                        select_episodes=4)
    flight = Flight(matching_solution, SolverConfig(n=8, polling="matching", jit=False))
    cell = certify_cell(flight, SMALL, cfg, PPOConfig())
    assert cell["polling"] == "matching"
    assert set(cell["hand"]) == set(cfg.deviation_list("matching"))


def test_certify_command_refuses_a_proportional_deviation_on_a_matching_solution(
        solution_dir, tmp_path, capsys):
    out = tmp_path / "cert"
    argv = ["certify", "--solution", str(solution_dir), "--out", str(out), "--no-progress",
            "--set=certify.sizes=4", "--set=certify.layouts=uniform",
            "--set=certify.train_episodes=0", "--set=certify.eval_episodes=4",
            "--set=certify.select_episodes=2"]
    capsys.readouterr()
    assert main([*argv, "--set=certify.deviations=hover,mfg-aware"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "mfg-aware" in err and "'matching'" in err
    assert not out.exists()
    assert main(argv) == 0
    cell = json.loads((out / "cells" / "uniform_I4.json").read_text())
    assert cell["polling"] == "matching" and "mfg-reply" in cell["hand"]
