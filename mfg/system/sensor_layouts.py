"""The sensor layouts (the ``layout`` setting): one registry entry each, a placement
``(scenario, rng) -> (J, 2)`` coordinates inside [0, area]^2 (docs/model.md §1, paper Fig. 5).

Adding a layout is one entry of :data:`SENSOR_LAYOUTS`; the ``layout`` setting's choices
(:data:`mfg.system.scenario.LAYOUTS`) follow from it. The placements read the scenario's
settings only (:class:`LayoutSettings`), so this module sits below the scenario.
"""

from __future__ import annotations

import csv
from collections.abc import Callable
from pathlib import Path
from types import MappingProxyType
from typing import Protocol

import numpy as np

from mfg.runs.config import UserInputError, check_regular_file


class LayoutSettings(Protocol):
    """What a placement reads of the scenario (:class:`mfg.system.scenario.Scenario`)."""

    num_sensors: int
    area: float
    clusters: int
    cluster_std: float
    layout_file: str


REDRAWS = 10_000  # rounds of redrawing the points outside before the exact truncated draw


def normal_inside(rng: np.random.Generator, centres: np.ndarray, std: float,
                  area: float) -> np.ndarray:
    """One point of N(centre, std^2 I) per row of ``centres``, conditioned on [0, area]^2:
    redrawn until inside; the points still outside after :data:`REDRAWS` rounds (a spread far
    larger than the area, where nearly every draw falls outside) are drawn from the same
    conditioned law directly (:func:`truncated_normal`)."""
    out = centres + rng.normal(0.0, std, size=centres.shape)
    for _ in range(REDRAWS):
        outside = np.any((out < 0.0) | (out > area), axis=1)
        if not outside.any():
            return out
        out[outside] = centres[outside] + rng.normal(0.0, std, size=(int(outside.sum()), 2))
    outside = np.any((out < 0.0) | (out > area), axis=1)
    out[outside] = truncated_normal(rng, centres[outside], std, area)
    return out


def truncated_normal(rng: np.random.Generator, centres: np.ndarray, std: float,
                     area: float) -> np.ndarray:
    """N(centre, std^2 I) conditioned on [0, area]^2, by the inverse CDF of each coordinate
    (the square's condition factorises): x = c + std Phi^-1(Phi(lo) + U (Phi(hi) - Phi(lo)))."""
    from scipy.special import ndtr, ndtri

    lo, hi = ndtr((0.0 - centres) / std), ndtr((area - centres) / std)
    u = lo + rng.random(centres.shape) * (hi - lo)
    return np.clip(centres + std * ndtri(u), 0.0, area)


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


def uniform_layout(scenario: LayoutSettings, rng: np.random.Generator) -> np.ndarray:
    """Uniform over the area."""
    return rng.uniform(0.0, scenario.area, size=(scenario.num_sensors, 2))


def normal_layout(scenario: LayoutSettings, rng: np.random.Generator) -> np.ndarray:
    """Gaussian around the centre, standard deviation L/6, redrawn until inside."""
    L = scenario.area
    centre = np.array([L / 2, L / 2])
    return normal_inside(rng, np.tile(centre, (scenario.num_sensors, 1)), L / 6.0, L)


def square_layout(scenario: LayoutSettings, rng: np.random.Generator) -> np.ndarray:
    """Uniform over the central square [L/4, 3L/4]^2."""
    L = scenario.area
    return rng.uniform(L / 4, 3 * L / 4, size=(scenario.num_sensors, 2))


def clustered_layout(scenario: LayoutSettings, rng: np.random.Generator) -> np.ndarray:
    """``clusters`` centres uniform in [0.15 L, 0.85 L]^2, each sensor Gaussian
    (``cluster_std``) around a centre drawn uniformly."""
    L = scenario.area
    centres = rng.uniform(0.15 * L, 0.85 * L, size=(scenario.clusters, 2))
    which = rng.integers(0, scenario.clusters, size=scenario.num_sensors)
    return normal_inside(rng, centres[which], scenario.cluster_std, L)


def file_layout(scenario: LayoutSettings, rng: np.random.Generator) -> np.ndarray:
    """The coordinates of ``layout_file``, exactly ``num_sensors`` of them."""
    n = scenario.num_sensors
    pts = read_sensor_file(scenario.layout_file, scenario.area)
    if len(pts) != n:
        raise UserInputError(
            f"num_sensors = {n} but layout_file {scenario.layout_file!r} holds"
            f" {len(pts)} sensors: set num_sensors = {len(pts)}"
        )
    return pts


Placement = Callable[[LayoutSettings, np.random.Generator], np.ndarray]
SENSOR_LAYOUTS: MappingProxyType[str, Placement] = MappingProxyType({
    "uniform": uniform_layout,
    "normal": normal_layout,
    "square": square_layout,
    "clustered": clustered_layout,
    "file": file_layout,
})
