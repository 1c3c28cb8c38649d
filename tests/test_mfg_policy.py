"""The MFG controller: interpolation, motion, polling rule, and the solution-file checks."""

import numpy as np
import pytest

from mfg.grid import bilinear
from mfg.runs.config import UserInputError
from mfg.solution_file import SavedSolution
from mfg.system.layouts import scenario_sensors
from mfg.system.scenario import ChannelConfig, Scenario
from rl.core import SwarmCore
from rl.mfg_policy import MFGPolicy

SC = Scenario(num_uavs=5, num_sensors=7, episode_slots=6, sigma=0.0)


def synthetic(n=10, vx=3.0, vy=-4.0, sc=SC):
    h = sc.area / n
    c = (np.arange(n) + 0.5) * h
    steps = sc.episode_slots
    m = np.full((steps + 1, n, n), 1 / sc.area**2)
    return SavedSolution(x=c, y=c, t=np.arange(steps + 1) * sc.slot, m=m,
                    vx=np.full((steps, n, n), vx), vy=np.full((steps, n, n), vy),
                    aoi=np.zeros((steps + 1, sc.num_sensors)), sensors=scenario_sensors(sc))


def test_bilinear_is_exact_for_linear_fields_inside_and_flat_beyond():
    c = (np.arange(8) + 0.5) * 10.0
    X, Y = np.meshgrid(c, c, indexing="ij")
    field = 2.0 * X - 3.0 * Y + 1.0
    pts = np.random.default_rng(0).uniform(5.0, 75.0, size=(50, 2))
    np.testing.assert_allclose(bilinear(field, c, pts), 2 * pts[:, 0] - 3 * pts[:, 1] + 1)
    edge = bilinear(field, c, np.array([[0.0, 0.0], [80.0, 80.0]]))
    np.testing.assert_allclose(edge, [field[0, 0], field[-1, -1]])


def test_uavs_fly_the_feedback_field():
    core = SwarmCore(SC, 3)
    core.reset(np.random.default_rng(0))
    core.state.pos[:] = 500.0
    pol = MFGPolicy(synthetic())
    pol.reset(core, np.random.default_rng(1))
    core.step(*pol.act(core))
    np.testing.assert_allclose(core.state.pos - 500.0, np.broadcast_to([3.0, -4.0], (3, 5, 2)))


def test_speed_is_capped_at_v_max():
    core = SwarmCore(SC, 1)
    core.reset(np.random.default_rng(0))
    pol = MFGPolicy(synthetic(vx=100.0, vy=0.0))
    pol.reset(core, np.random.default_rng(1))
    _, speed, _ = pol.act(core)
    np.testing.assert_allclose(speed, SC.v_max)


def test_polling_follows_the_continuum_rule():
    sc = Scenario(num_uavs=1, num_sensors=4, episode_slots=6)
    core = SwarmCore(sc, 20000)
    core.reset(np.random.default_rng(0))
    core.state.pos[:] = 500.0
    core.state.aoi[:] = [1.0, 2.0, 3.0, 4.0]
    pol = MFGPolicy(synthetic(sc=sc))
    pol.reset(core, np.random.default_rng(2))
    _, _, sensor = pol.act(core)
    w = core.p_link(np.linalg.norm(500.0 - core.sensors, axis=1)) * [1.0, 2.0, 3.0, 4.0]
    freq = np.bincount(sensor.ravel(), minlength=4) / sensor.size
    pi = w / w.sum()
    assert np.all(np.abs(freq - pi) < 4 * np.sqrt(pi * (1 - pi) / sensor.size))
    pol_max = MFGPolicy(synthetic(sc=sc), polling="max")
    pol_max.reset(core, np.random.default_rng(2))
    assert np.all(pol_max.act(core)[2] == np.argmax(w))


def test_expected_polling_uses_the_solution_ages_from_where_the_uav_will_poll():
    """polling="expected": pi_j ~ a_j(t_k) p_link(|x + v dt - y_j|), the realised ages
    ignored; with a temperature the weights are raised to 1/tau."""
    sc = Scenario(num_uavs=1, num_sensors=4, episode_slots=6, sigma=0.0,
                  channel=ChannelConfig(threshold_db=25.0))  # p_link falls fast with distance
    y = np.array([[200.0, 500.0], [800.0, 500.0], [500.0, 900.0], [500.0, 100.0]])
    start = np.array([500.0, 500.0])  # 300 m from y_0 and y_1, flying at v_max towards y_0
    v = np.array([-sc.v_max, 0.0])
    ages = np.arange(1.0, 8.0)[:, None] * np.array([1.0, 3.0, 2.0, 0.5])  # (T+1, J)
    sol = SavedSolution(**{**synthetic(vx=v[0], vy=v[1], sc=sc).__dict__, "aoi": ages,
                      "sensors": y})
    core = SwarmCore(sc, 20000, sensors=y)
    core.reset(np.random.default_rng(0))
    core.state.pos[:] = start - v * sc.slot  # one slot before the start point
    core.state.aoi[:] = [40.0, 1.0, 1.0, 1.0]  # realised ages: must not matter
    core.step(*MFGPolicy(sol).velocity(core), np.zeros((20000, 1), dtype=int))  # now t = 1
    at = {where: core.p_link(np.linalg.norm(x - y, axis=1))
          for where, x in (("here", start), ("ahead", start + v * sc.slot))}
    for tau in (1.0, 0.5):
        pol = MFGPolicy(sol, polling="expected", temperature=tau)
        pol.reset(core, np.random.default_rng(3))
        _, _, sensor = pol.act(core)
        w = (ages[1] * at["ahead"]) ** (1 / tau)
        pi = w / w.sum()
        freq = np.bincount(sensor.ravel(), minlength=4) / sensor.size
        sd = np.sqrt(pi * (1 - pi) / sensor.size)
        assert np.all(np.abs(freq - pi) < 4 * sd), (tau, freq, pi)
        w_here = (ages[1] * at["here"]) ** (1 / tau)
        assert np.max(np.abs(w_here / w_here.sum() - pi) / sd) > 20  # x + v dt, not x
    with pytest.raises(UserInputError, match=r"temperature = 0.01 is out of range"):
        MFGPolicy(sol, polling="expected", temperature=0.01)


def test_substeps_use_the_field_at_each_slot_start():
    sol = synthetic()
    fine_vx = np.repeat(sol.vx, 3, axis=0)
    fine_vx[0::3] *= 2.0  # the slot starts: double speed, to tell them apart
    fine = SavedSolution(x=sol.x, y=sol.y, t=np.linspace(0.0, SC.horizon, 3 * SC.episode_slots + 1),
                    m=np.repeat(sol.m, 3, axis=0)[: 3 * SC.episode_slots + 1], vx=fine_vx,
                    vy=np.repeat(sol.vy, 3, axis=0), aoi=sol.aoi, sensors=sol.sensors)
    core = SwarmCore(SC, 1)
    core.reset(np.random.default_rng(0))
    pol = MFGPolicy(fine)
    pol.reset(core, np.random.default_rng(0))
    for _ in range(SC.episode_slots):
        heading, speed, _ = pol.act(core)
        np.testing.assert_allclose(speed, np.hypot(6.0, 4.0))
        core.step(heading, speed, np.zeros((1, SC.num_uavs), dtype=int))


def test_mismatched_scenario_is_refused_naming_both_sides():
    pol = MFGPolicy(synthetic())
    for other, fragment in [(Scenario(num_uavs=5, num_sensors=8, episode_slots=6), "sensors"),
                            (Scenario(num_uavs=5, num_sensors=7, episode_slots=6, seed=3),
                             "sensors"),
                            (Scenario(num_uavs=5, num_sensors=7, episode_slots=9), "horizon"),
                            (Scenario(num_uavs=5, num_sensors=7, episode_slots=6, area=900.0),
                             "area")]:
        core = SwarmCore(other, 1)
        core.reset(np.random.default_rng(0))
        with pytest.raises(UserInputError, match=fragment) as err:
            pol.reset(core, np.random.default_rng(0))
        assert "solution" in str(err.value) and "scenario" in str(err.value)


def test_an_unknown_polling_rule_is_refused():
    sol = synthetic()
    with pytest.raises(UserInputError, match="polling"):
        MFGPolicy(sol, polling="psychic")
