"""The mean-field equilibrium as a controller in the simulator (MODEL.md §5).

Each UAV flies the equilibrium feedback v*(x, t) of a ``solve-mfg`` solution, interpolated
bilinearly between cell centres at its own position, and polls by the continuum rule: sensor j
with probability π_j ∝ A_j p_link(|x − y_j|) (``polling="sample"``) or its τ → 0 limit, the
max-weight choice (``polling="max"``). It then runs like any other :class:`rl.policy.Policy`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mfg.config import UserInputError
from rl.core import SwarmCore

SOLUTION_KEYS = ("x", "y", "t", "m", "vx", "vy", "u", "aoi", "sensors")


@dataclass(frozen=True)
class Solution:
    """What compare/ reads from ``solution.npz``: grid, times, density, feedback, sensors."""

    x: np.ndarray  # (n,) cell centres, m
    y: np.ndarray  # (n,)
    t: np.ndarray  # (T+1,) s
    m: np.ndarray  # (T+1, n, n) density, Σ m h² = 1
    vx: np.ndarray  # (T, n, n) feedback velocity during step k, m/s
    vy: np.ndarray
    aoi: np.ndarray  # (T+1, J) expected ages a_j(t), s
    sensors: np.ndarray  # (J, 2)

    @property
    def length(self) -> float:
        return float(self.x[0] + self.x[-1])  # cell centres are symmetric in [0, L]


def load_solution(path: str | Path) -> Solution:
    """Read and check a ``solve-mfg`` ``solution.npz``; a missing or corrupt file is an error."""
    p = Path(path)
    if p.is_dir():
        p = p / "solution.npz"
    if not p.is_file():
        raise UserInputError(f"solution file {str(p)!r} does not exist (run solve-mfg first)")
    try:
        with np.load(p, allow_pickle=False) as data:
            missing = [k for k in SOLUTION_KEYS if k not in data.files]
            if missing:
                raise UserInputError(f"solution file {str(p)!r} lacks {', '.join(missing)}")
            arrays = {k: np.asarray(data[k], dtype=float) for k in SOLUTION_KEYS if k != "u"}
    except (OSError, ValueError, EOFError) as exc:
        raise UserInputError(f"solution file {str(p)!r} cannot be read: {exc}") from None
    sol = Solution(**arrays)
    n, steps = len(sol.x), len(sol.t) - 1
    if sol.m.shape != (steps + 1, n, n) or sol.vx.shape != (steps, n, n) or \
            sol.vy.shape != sol.vx.shape or sol.sensors.ndim != 2:
        raise UserInputError(f"solution file {str(p)!r} has inconsistent array shapes")
    return sol


def check_matches(sol: Solution, core: SwarmCore, label: str = "solution") -> None:
    """The solution must describe the simulator's scenario: same area, sensors and horizon."""
    sc = core.scenario
    if not np.isclose(sol.length, sc.area):
        raise UserInputError(f"area differs: {label} has L = {sol.length:g} m, the scenario"
                             f" has area = {sc.area:g} m")
    if sol.sensors.shape != core.sensors.shape or not np.allclose(sol.sensors, core.sensors):
        raise UserInputError(f"sensors differ: {label} has {len(sol.sensors)} sensors, the"
                             f" scenario {len(core.sensors)} (same layout, seed and count?)")
    steps = len(sol.t) - 1
    if not np.isclose(sol.t[-1], sc.horizon) or steps % sc.episode_slots:
        raise UserInputError(f"horizon differs: {label} covers {sol.t[-1]:g} s in {steps} steps,"
                             f" the scenario {sc.episode_slots} slots of {sc.slot:g} s")


def bilinear(field: np.ndarray, centres: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of a cell-centred (n, n) field at points (..., 2); constant
    beyond the outermost centres (the half cell next to each wall)."""
    h = centres[1] - centres[0]
    n = len(centres)
    f = np.clip((pts - centres[0]) / h, 0.0, n - 1.0)
    i = np.minimum(f.astype(np.int64), n - 2)
    w = f - i
    ix, iy, wx, wy = i[..., 0], i[..., 1], w[..., 0], w[..., 1]
    return ((1 - wx) * (1 - wy) * field[ix, iy] + wx * (1 - wy) * field[ix + 1, iy]
            + (1 - wx) * wy * field[ix, iy + 1] + wx * wy * field[ix + 1, iy + 1])


class MFGPolicy:
    """Equilibrium feedback v*(x, t) plus the continuum polling rule."""

    name = "mfg"

    def __init__(self, solution: Solution, polling: str = "sample") -> None:
        if polling not in ("sample", "max"):
            raise UserInputError(f"polling = {polling!r} is not allowed: expected sample, max")
        self.sol, self.polling = solution, polling

    def reset(self, core: SwarmCore, rng: np.random.Generator) -> None:
        check_matches(self.sol, core)
        self.rng = rng

    def velocity(self, core: SwarmCore) -> tuple[np.ndarray, np.ndarray]:
        # The PDE may take several steps per slot: use the field at the slot's start.
        per_slot = self.sol.vx.shape[0] // core.scenario.episode_slots
        k = min(core.state.t * per_slot, self.sol.vx.shape[0] - 1)
        pos = core.state.pos
        vx = bilinear(self.sol.vx[k], self.sol.x, pos)
        vy = bilinear(self.sol.vy[k], self.sol.x, pos)
        return np.arctan2(vy, vx), np.minimum(np.hypot(vx, vy), core.scenario.v_max)

    def act(self, core: SwarmCore) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        heading, speed = self.velocity(core)
        diff = core.state.pos[:, :, None, :] - core.sensors[None, None]
        w = core.p_link(np.linalg.norm(diff, axis=-1)) * core.state.aoi[:, None, :]
        if self.polling == "max":
            return heading, speed, w.argmax(axis=-1)
        cdf = np.cumsum(w, axis=-1)
        u = self.rng.random(cdf.shape[:-1] + (1,)) * cdf[..., -1:]
        sensor = np.minimum((cdf < u).sum(axis=-1), core.num_sensors - 1)
        return heading, speed, sensor
