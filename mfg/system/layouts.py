"""Sensor layouts and UAV start positions (docs/model.md §1, paper Fig. 5), from an explicit rng.

The sensor layout of a scenario is a pure function of the scenario and its seed
(:func:`scenario_sensors`), so the PDE solver and the simulator see the very same sensors.
"""

from __future__ import annotations

import numpy as np

from mfg.runs.config import UserInputError
from mfg.system.scenario import Scenario
from mfg.system.sensor_layouts import SENSOR_LAYOUTS, normal_inside


def sensor_positions(scenario: Scenario, rng: np.random.Generator) -> np.ndarray:
    """(J, 2) sensor coordinates for the scenario's layout (its entry of
    :data:`mfg.system.sensor_layouts.SENSOR_LAYOUTS`)."""
    place = SENSOR_LAYOUTS.get(scenario.layout)
    if place is None:  # unreachable for a validated Scenario
        raise UserInputError(f"layout = {scenario.layout!r} is unknown")
    return place(scenario, rng)


def uav_start_positions(scenario: Scenario, n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, 2) UAV start positions: uniform over the area, or Gaussian around the depot."""
    L = scenario.area
    if scenario.uav_start == "uniform":
        return rng.uniform(0.0, L, size=(n, 2))
    centre = L * np.array([scenario.depot_x, scenario.depot_y])
    return normal_inside(rng, np.tile(centre, (n, 1)), scenario.depot_std, L)


def seed_streams(seed: int) -> tuple[np.random.SeedSequence, np.random.SeedSequence]:
    """The two independent streams of one seed: (sensor layout, episodes)."""
    layout, episodes = np.random.SeedSequence(seed).spawn(2)
    return layout, episodes


def sensor_sampling_rates(scenario: Scenario) -> np.ndarray:
    """(J,) Poisson sampling rates of the sensors, 1/s: zeros under generate-at-will, else
    ``sampling_rate`` times log-normal factors of mean one (``sampling_rate_spread``), drawn
    from a third stream of the seed so that the sensor positions do not change."""
    J, rate, spread = scenario.num_sensors, scenario.sampling_rate, scenario.sampling_rate_spread
    if rate == 0:
        return np.zeros(J)
    if spread == 0:
        return np.full(J, rate)
    rng = np.random.default_rng(np.random.SeedSequence(scenario.seed, spawn_key=(2,)))
    return rate * np.exp(spread * rng.standard_normal(J) - 0.5 * spread * spread)


def scenario_sensors(scenario: Scenario) -> np.ndarray:
    """The scenario's sensors: a pure function of the scenario, seed included."""
    return sensor_positions(scenario, np.random.default_rng(seed_streams(scenario.seed)[0]))
