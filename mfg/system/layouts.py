"""Sensor layouts and UAV start positions (docs/model.md §1, paper Fig. 5), from an explicit rng.

The sensor layout of a scenario is a pure function of the scenario and its seed
(:func:`scenario_sensors`), so the PDE solver and the simulator see the very same sensors.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from mfg.runs.config import UserInputError, check_regular_file
from mfg.system.scenario import Scenario


def _normal_inside(rng: np.random.Generator, centres: np.ndarray, std: float,
                   area: float) -> np.ndarray:
    """One point of N(centre, std^2 I) per row of ``centres``, redrawn until inside [0, area]^2."""
    out = centres + rng.normal(0.0, std, size=centres.shape)
    for _ in range(10_000):
        outside = np.any((out < 0.0) | (out > area), axis=1)
        if not outside.any():
            return out
        out[outside] = centres[outside] + rng.normal(0.0, std, size=(int(outside.sum()), 2))
    raise UserInputError("could not place points inside the area: spread too large for the area")


def read_sensor_file(path: str | Path, area: float) -> np.ndarray:
    """Sensor coordinates from a CSV with header ``x,y`` (metres); every point inside the area."""
    p = check_regular_file(path, "layout_file")
    try:
        with p.open(newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise UserInputError(f"layout_file {str(p)!r} cannot be read: {exc}") from None
    if not rows or [c.strip().lower() for c in rows[0]] != ["x", "y"]:
        raise UserInputError(f"layout_file {str(p)!r}: first line must be the header 'x,y'")
    pts = []
    for lineno, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        try:
            if len(row) != 2:
                raise ValueError
            x, y = float(row[0]), float(row[1])
            if not (np.isfinite(x) and np.isfinite(y)):
                raise ValueError
        except ValueError:
            raise UserInputError(
                f"layout_file {str(p)!r} line {lineno}: expected two numbers x,y, got {row!r}"
            ) from None
        if not (0.0 <= x <= area and 0.0 <= y <= area):
            raise UserInputError(
                f"layout_file {str(p)!r} line {lineno}: point ({x:g}, {y:g}) is outside the area"
                f" [0, {area:g}]^2"
            )
        pts.append((x, y))
    if not pts:
        raise UserInputError(f"layout_file {str(p)!r} holds no sensor coordinates")
    return np.asarray(pts, dtype=float)


def sensor_positions(scenario: Scenario, rng: np.random.Generator) -> np.ndarray:
    """(J, 2) sensor coordinates for the scenario's layout."""
    n, L = scenario.num_sensors, scenario.area
    centre = np.array([L / 2, L / 2])
    match scenario.layout:
        case "uniform":
            return rng.uniform(0.0, L, size=(n, 2))
        case "normal":
            return _normal_inside(rng, np.tile(centre, (n, 1)), L / 6.0, L)
        case "square":
            return rng.uniform(L / 4, 3 * L / 4, size=(n, 2))
        case "clustered":
            centres = rng.uniform(0.15 * L, 0.85 * L, size=(scenario.clusters, 2))
            which = rng.integers(0, scenario.clusters, size=n)
            return _normal_inside(rng, centres[which], scenario.cluster_std, L)
        case "file":
            pts = read_sensor_file(scenario.layout_file, L)
            if len(pts) != n:
                raise UserInputError(
                    f"num_sensors = {n} but layout_file {scenario.layout_file!r} holds"
                    f" {len(pts)} sensors: set num_sensors = {len(pts)}"
                )
            return pts
    raise UserInputError(f"layout = {scenario.layout!r} is unknown")  # unreachable: validated


def uav_start_positions(scenario: Scenario, n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, 2) UAV start positions: uniform over the area, or Gaussian around the depot."""
    L = scenario.area
    if scenario.uav_start == "uniform":
        return rng.uniform(0.0, L, size=(n, 2))
    centre = L * np.array([scenario.depot_x, scenario.depot_y])
    return _normal_inside(rng, np.tile(centre, (n, 1)), scenario.depot_std, L)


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
