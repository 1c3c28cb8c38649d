"""The max-weight deviation of the certificates (``mfg-max``) scores its sensors with the
assignment weight registry's entry (rl/indices.py: the sequential heuristics' weight, A_j p_0j),
not with a formula of its own: the sensor it polls is the registry's argmax."""

from __future__ import annotations

import numpy as np

from mfg.system.scenario import Scenario
from rl.core import SwarmCore
from rl.deviation_game import FieldMotion
from rl.indices import SEQUENTIAL_WEIGHT, WEIGHTS, make_weight


def test_the_max_weight_deviation_polls_the_registrys_argmax():
    core = SwarmCore(Scenario(num_uavs=4, num_sensors=12, episode_slots=5), 6)
    core.reset(np.random.default_rng(3))
    shape = (6, 4)
    field = (np.zeros(shape), np.zeros(shape), np.zeros(shape, dtype=int))
    _, _, sensor = FieldMotion("max").act(core, field)
    weight = make_weight(SEQUENTIAL_WEIGHT).pairs(core, core.p_link(core.distances())[:, 0],
                                                  core.state.aoi)
    assert np.array_equal(sensor, weight.argmax(axis=-1))
    assert SEQUENTIAL_WEIGHT in WEIGHTS and len(set(sensor.tolist())) > 1  # not a constant
