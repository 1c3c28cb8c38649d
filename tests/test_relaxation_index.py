"""The relaxation's own index (rl/relaxation_index.py): its states are the DP's, and the
assignment on it scores as a sensible schedule (no worse than the linear p A assignment where
links are weak, never below the hover bound)."""

from __future__ import annotations

import numpy as np

from mfg.system.scenario import Scenario
from rl import bound
from rl.core import SwarmCore
from rl.evaluate import evaluate
from rl.heuristics import Matching
from rl.relaxation_index import IndexMatching, RelaxationIndex


def test_the_index_reads_each_sensors_own_age_state():
    sc = Scenario(num_uavs=2, num_sensors=6, episode_slots=8, seed=1)
    core = SwarmCore(sc, 3)
    core.reset(np.random.default_rng(0))
    index = RelaxationIndex(budget_s=2)
    index.reset(core)
    rng = np.random.default_rng(1)
    while core.state.t < sc.episode_slots:
        s = index.states(core)
        t = core.state.t
        age = np.where(s == 0, index.a0 + t * sc.slot, s * sc.slot)
        np.testing.assert_allclose(age, core.state.aoi, atol=1e-9)
        link = core.p_link(core.distances())
        score = index.score(core, link)
        assert score.shape == (3, 2, 6) and np.all(score >= 0)
        zero = np.zeros((3, 2))
        core.step(zero, zero, rng.integers(0, 6, (3, 2)))


def test_the_index_assignment_is_no_worse_than_linear_where_links_are_weak():
    # a depot in a corner: weak links to the far sensors, which p A starves
    sc = Scenario(num_uavs=2, num_sensors=20, episode_slots=20, uav_start="depot",
                  depot_x=0.0, depot_y=0.0, seed=2)
    linear = evaluate(Matching(), sc, 24, 2)
    index = evaluate(IndexMatching(budget_s=3), sc, 24, 2)
    diff = index.avg_aoi - linear.avg_aoi  # common random numbers: paired
    assert diff.mean() <= 1.96 * diff.std(ddof=1) / np.sqrt(len(diff))
    bd = bound.bounds_of(linear, sc, budget_s=3)
    assert bd.hover_bound.mean() <= index.mean + index.ci95
