"""The relaxation's own index (issue 33, item 3): the value of UAV i polling sensor j now,
read from sensor j's DP of the hover bound (rl/bound.py) at the multipliers found.

At each episode start the hover bound's duals of the core's B episodes are solved from their
start positions and initial ages; in slot t the index of (i, j) is link_ij x G_t(state_j),
G_t the DP's gain of a refresh in that slot (the cost-to-go of the grown state less that of
the fresh one, the slot's own age included) at sensor j's current age state. Under Poisson
sampling the ages leave the DP's states (a delivery brings an older sample): the nearest
state stands in.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from rl import bound_dp
from rl.bound import schedules, solve
from rl.core import SwarmCore


class RelaxationIndex:
    """The gain index of the hover bound's per-sensor DPs, for an assignment rule's weight."""

    name = "relaxation"

    def __init__(self, budget_s: float | None = None) -> None:
        self.budget_s = budget_s
        self.gain: np.ndarray | None = None  # (B, J, T, T) G_t(state) per episode, sensor
        self.a0: np.ndarray | None = None  # (B, J) the initial ages

    def reset(self, core: SwarmCore) -> None:
        """Solve the hover-bound duals of the core's episodes (call after ``core.reset``)."""
        sc, st = core.scenario, core.state
        sched = schedules(sc, st.pos, core.sensors, flying=False)
        solved = solve(sched, st.aoi, sc, budget_s=self.budget_s)
        self.gain = bound_dp.gains(sched, solved.lam, st.aoi, sc.slot)
        self.a0 = st.aoi.copy()

    def states(self, core: SwarmCore) -> np.ndarray:
        """(B, J) each sensor's DP state now: 0 never refreshed, k refreshed k slots ago (the
        nearest state where the age is none of them)."""
        st, dt = core.state, core.scenario.slot
        t = st.t
        if t == 0:
            return np.zeros(st.aoi.shape, dtype=np.int64)
        fresh = np.clip(np.rint(st.aoi / dt), 1, t).astype(np.int64)
        never_gap = np.abs(st.aoi - (self.a0 + t * dt))
        return np.where(never_gap <= np.abs(st.aoi - fresh * dt), 0, fresh)

    def score(self, core: SwarmCore, link: np.ndarray) -> np.ndarray:
        """(B, I, J) link_ij x the gain of refreshing sensor j in the coming slot."""
        if self.gain is None:
            raise RuntimeError("call reset(core) at the episode start before score()")
        b = np.arange(core.batch_size)[:, None]
        j = np.arange(core.num_sensors)[None, :]
        g = self.gain[b, j, core.state.t, self.states(core)]  # (B, J)
        return np.asarray(link) * g[:, None, :].astype(float)


def assign(score: np.ndarray) -> np.ndarray:
    """(B, I) distinct sensors per episode maximising the summed (B, I, J) ``score`` (the
    one-slot assignment of rl.heuristics.matching_schedule, on any weight; I <= J)."""
    b, n, j = score.shape
    if n > j:
        raise ValueError(f"num_uavs = {n} is out of range for the assignment: allowed"
                         f" [1, num_sensors = {j}]")
    sensor = np.empty((b, n), dtype=np.int64)
    for e in range(b):
        rows, cols = linear_sum_assignment(score[e], maximize=True)
        sensor[e, rows] = cols
    return sensor


class IndexMatching:
    """Hover and assign UAVs to sensors by the relaxation index each slot: the index's own
    one-slot assignment (for the tests and benchmarks; the registry of assignment weights is
    rl.heuristics')."""

    name = "relaxation-matching"

    def __init__(self, budget_s: float | None = None) -> None:
        self.index = RelaxationIndex(budget_s)

    def reset(self, core: SwarmCore, rng: np.random.Generator) -> None:
        """Solve the index of this batch of episodes."""
        self.index.reset(core)

    def act(self, core: SwarmCore) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Hover; poll by the assignment on link x gain."""
        link = core.scenario.poll_capacity * core.p_link(core.distances())
        sensor = assign(self.index.score(core, link))
        zero = np.zeros(sensor.shape)
        return zero, zero, sensor
