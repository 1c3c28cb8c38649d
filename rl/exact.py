"""The exact optimum of tiny instances, the oracle of the bound (rl/bound.py) and of the
heuristics: UAVs that hover where they start (sigma = 0, so every link is fixed), a DP over
the joint age states and each slot's joint poll choice, success by the simulator's rule (the
UAVs on one sensor succeed independently: 1 - prod(1 - p)).

Sensor j's state after a slot is "never refreshed" (0, age A_j(0) + t dt) or "refreshed k
slots ago" (k, age k dt); a state of the swarm is one such number per sensor, encoded in base
T + 1. The cost of a slot is the mean age after its update over the J sensors, averaged over
the T slots (the simulator's score). Sizes: (T + 1)^J states x J^I actions x 2^J outcomes per
slot, so I <= 2, J <= 4 and a few slots.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable

import numpy as np

from mfg.system.channel import make_link_probability
from mfg.system.scenario import Scenario
from rl.core import SwarmCore
from rl.policy import Policy

MAX_STATES = 200_000  # (T + 1)^J beyond this is not a tiny instance

Chooser = Callable[[int, np.ndarray], np.ndarray]  # (slot t, ages (N, J)) -> sensors (N, I)


def _grid(n_sensor: int, slots: int) -> np.ndarray:
    """(N, J) every joint state, digit j = sensor j's state in 0..T."""
    if (slots + 1) ** n_sensor > MAX_STATES:
        raise ValueError(f"(episode_slots + 1)^num_sensors = {(slots + 1) ** n_sensor} is out"
                         f" of range: allowed [1, {MAX_STATES}] for the exact DP")
    return np.array(list(itertools.product(range(slots + 1), repeat=n_sensor)))[:, ::-1]


def ages_before(states: np.ndarray, a0: np.ndarray, t: int, dt: float) -> np.ndarray:
    """(N, J) the ages entering slot ``t`` (1..T) of the joint ``states``."""
    return np.where(states == 0, a0[None, :] + (t - 1) * dt, states * dt)


def _expected(p: np.ndarray, action: tuple[int, ...], states: np.ndarray, a0: np.ndarray,
              t: int, slots: int, dt: float, v_next: np.ndarray) -> np.ndarray:
    """(N,) the slot's expected cost plus the next value for one joint ``action``."""
    n_sensor = states.shape[1]
    weights = (slots + 1) ** np.arange(n_sensor)
    refresh = np.ones(n_sensor)
    for i, j in enumerate(action):
        refresh[j] *= 1.0 - p[i, j]
    refresh = 1.0 - refresh  # per sensor, independent (disjoint sets of UAVs)
    grown = np.where(states == 0, 0, np.minimum(states + 1, slots))
    age_grown = np.where(states == 0, a0[None, :] + t * dt, (states + 1) * dt)
    total = np.zeros(len(states))
    for mask in itertools.product((0, 1), repeat=n_sensor):
        m = np.array(mask, dtype=bool)
        prob = float(np.prod(np.where(m, refresh, 1.0 - refresh)))
        if prob == 0.0:
            continue
        nxt = np.where(m[None, :], 1, grown)
        cost = np.where(m[None, :], dt, age_grown).mean(axis=1) / slots
        total += prob * (cost + v_next[nxt @ weights])
    return total


def solve(p: np.ndarray, a0: np.ndarray, slots: int, dt: float,
          choose: Chooser | None = None) -> float:
    """The expected average AoI from the initial ages ``a0`` (J,) with fixed success
    probabilities ``p`` (I, J): the optimum over every policy (``choose`` None), or that of
    the deterministic policy ``choose(t, ages) -> (N, I) sensors``."""
    p, a0 = np.asarray(p, dtype=float), np.asarray(a0, dtype=float)
    n_uav, n_sensor = p.shape
    states = _grid(n_sensor, slots)
    actions = list(itertools.product(range(n_sensor), repeat=n_uav))
    v = np.zeros(len(states))
    for t in range(slots, 0, -1):
        if choose is None:
            v = np.min([_expected(p, a, states, a0, t, slots, dt, v) for a in actions], axis=0)
            continue
        chosen = np.asarray(choose(t, ages_before(states, a0, t, dt)))
        code = chosen @ (n_sensor ** np.arange(n_uav)[::-1])
        new = np.empty(len(states))
        for c in np.unique(code):
            a = tuple(int(x) for x in np.unravel_index(c, (n_sensor,) * n_uav))
            rows = code == c
            new[rows] = _expected(p, a, states, a0, t, slots, dt, v)[rows]
        v = new
    return float(v[0])  # every sensor never refreshed before slot 1


def hover_links(scenario: Scenario, start_pos: np.ndarray, sensors: np.ndarray) -> np.ndarray:
    """(I, J) the success probabilities of UAVs hovering at ``start_pos`` (I, 2)."""
    d = np.linalg.norm(start_pos[:, None, :] - sensors[None, :, :], axis=-1)
    return scenario.poll_capacity * make_link_probability(scenario)(d)


def policy_chooser(policy: Policy, scenario: Scenario, start_pos: np.ndarray,
                   sensors: np.ndarray) -> Chooser:
    """A hovering, memoryless policy (e.g. :class:`rl.heuristics.Matching`) as a chooser:
    it acts on a core whose N episodes hold the N joint states; refuses one that flies."""
    def choose(t: int, ages: np.ndarray) -> np.ndarray:
        core = SwarmCore(scenario, len(ages), sensors=sensors)
        core.reset(np.random.default_rng(0))
        core.state.pos[:] = start_pos[None]
        core.state.aoi[:] = ages
        core.state.t = t - 1
        policy.reset(core, np.random.default_rng(0))
        _, speed, sensor = policy.act(core)
        if np.any(np.asarray(speed) != 0):
            raise ValueError(f"policy {policy.name!r} flies: the exact DP scores hovering"
                             " policies only")
        return np.asarray(sensor)

    return choose
