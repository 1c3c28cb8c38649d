"""Non-learning controllers: the paper's baselines (RSTD, NAMAS, the circular motion of MADQN)
and ours (greedy max-weight, announce-and-revise, the one-slot max-weight assignment). Each acts
for every UAV of B batched episodes at once."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mfg.runs.config import Validated, setting
from mfg.system.channel import speed_factor
from rl.core import SwarmCore
from rl.indices import (
    DEFAULT_WEIGHT,
    SEQUENTIAL_WEIGHT,
    WEIGHT_NAMES,
    AssignmentWeight,
    make_weight,
)


@dataclass(frozen=True)
class HeuristicConfig(Validated):
    """Parameters of the heuristic controllers (the ``[heuristics]`` table)."""

    namas_radius: float = setting(300.0, "NAMAS neighbourhood radius: a UAV polls the oldest"
                                  " sensor within it, m.", lo=0.0, lo_open=True, hi=1e7,
                                  source="ours (paper ref. [9013924] gives no value)")
    circle_radius_frac: float = setting(0.35, "Circular motion: radius as a fraction of each"
                                        " UAV's cell width.", lo=0.0, hi=0.5, source="ours")
    circle_speed_frac: float = setting(0.5, "Circular motion: cruise speed as a fraction of"
                                       " v_max.", lo=0.0, hi=1.0, source="ours")
    greedy_speed_levels: int = setting(5, "Greedy: number of candidate speeds in [0, v_max].",
                                       lo=1, hi=1000, source="ours")
    announce_rounds: int = setting(4, "Announce: revise rounds within a slot after the first"
                                   " claims (0: every UAV polls its own best sensor).",
                                   lo=0, hi=64, source="ours (docs/rl.md)")
    announce_speed_frac: float = setting(0.0, "Announce: speed toward the claimed sensor as a"
                                         " fraction of v_max (0: hover).", lo=0.0, hi=1.0,
                                         source="ours (docs/rl.md)")
    matching_speed_frac: float = setting(0.0, "Matching: speed toward the assigned sensor as a"
                                         " fraction of v_max (0: hover).", lo=0.0, hi=1.0,
                                         source="ours (docs/model.md §4b: 0.3 pays from a"
                                         " central depot, 0.15 on a 2500 m field)")
    matching_weight: str = setting(DEFAULT_WEIGHT, "The weight every assignment rule maximises"
                                   " (matching, greedy, circular, announce, the MFG"
                                   " controller's matching rule, the learners' assignment"
                                   " features): 'linear' = p A, 'maxweight' = Kadota's"
                                   " p h (h + 2), 'whittle' = the Whittle index,"
                                   " 'whittle-horizon' = it with the slots left.",
                                   choices=WEIGHT_NAMES,
                                   source="ours (docs/model.md, 'Assignment weights':"
                                   " benchmarks/weight_suite.py)")
    sequential_weight: str = setting(SEQUENTIAL_WEIGHT, "The weight of the sequential"
                                     " max-weight rules (greedy, circular): 'linear' by"
                                     " default, where the quadratic weights lose at the"
                                     " paper's scale; the choices of matching_weight.",
                                     choices=WEIGHT_NAMES,
                                     source="ours (docs/model.md, 'Assignment weights':"
                                     " benchmarks/weight_suite.py --rule greedy)")
    # Large swarms (rl/neighbours.py, rl/sparse_assignment.py): the matching's sparse path.
    link_tolerance: float = setting(0.01, "Matching on large swarms: links with p_link below"
                                    " this are never polled (each UAV forgoes < this success"
                                    " probability per slot).", lo=0.0, hi=0.5,
                                    source="ours (docs/performance.md)")
    sparse_pairs: int = setting(250_000, "Matching: UAV-sensor pairs I J above which the"
                                " assignment runs on neighbour lists and an auction (0:"
                                " always; the dense Hungarian path below).", lo=0,
                                hi=10**12, source="ours (docs/performance.md)")


def _fly_toward(core: SwarmCore, target: np.ndarray, max_speed: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """Heading to (B, I, 2) targets and a speed that arrives without overshooting."""
    delta = target - core.state.pos
    dist = np.linalg.norm(delta, axis=-1)
    heading = np.arctan2(delta[..., 1], delta[..., 0])
    speed = np.minimum(max_speed, dist / core.scenario.slot)
    return heading, speed


class RSTD:
    """Random scheduling and trajectory design: uniform heading, speed and sensor each slot."""

    name = "rstd"

    def reset(self, core: SwarmCore, rng: np.random.Generator) -> None:
        """Keep the policy's generator for this episode's random actions."""
        self.rng = rng

    def act(self, core: SwarmCore) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Uniform random heading, speed in [0, v_max] and sensor for every UAV."""
        shape = (core.batch_size, core.num_uavs)
        heading = self.rng.uniform(-math.pi, math.pi, size=shape)
        speed = self.rng.uniform(0.0, core.scenario.v_max, size=shape)
        sensor = self.rng.integers(0, core.num_sensors, size=shape)
        return heading, speed, sensor


class NAMAS:
    """Each UAV polls the oldest sensor within its neighbourhood radius and flies toward it;
    with no sensor in range it heads for the oldest sensor overall."""

    name = "namas"

    def __init__(self, radius: float = 300.0) -> None:
        self.radius = radius

    def reset(self, core: SwarmCore, rng: np.random.Generator) -> None:
        """NAMAS keeps no state between slots."""
        pass

    def act(self, core: SwarmCore) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Poll the oldest sensor within the radius (else the oldest overall) and fly toward it at
        up to v_max."""
        near = core.distances() <= self.radius
        aoi = np.broadcast_to(core.state.aoi[:, None, :], near.shape)
        local = np.where(near, aoi, -np.inf)
        sensor = np.where(near.any(axis=-1), local.argmax(axis=-1), aoi.argmax(axis=-1))
        heading, speed = _fly_toward(core, core.sensors[sensor], core.scenario.v_max)
        return heading, speed, sensor


class WeightedRule:
    """A rule that scores its assignments by an :class:`~rl.indices.AssignmentWeight` of the
    registry (``heuristics.matching_weight``), reset with each episode."""

    def __init__(self, weight: str = DEFAULT_WEIGHT) -> None:
        self.weight: AssignmentWeight = make_weight(weight)

    def reset(self, core: SwarmCore, rng: np.random.Generator) -> None:
        """Reset the weight for this episode's state."""
        self.weight.reset(core)

    def links_and_scores(self, core: SwarmCore) -> tuple[np.ndarray, np.ndarray]:
        """(B, I, J) link probabilities and this slot's scores from where the UAVs are."""
        link = core.p_link(core.distances())
        return link, self.weight.score(core, link)


def max_weight_schedule(score: np.ndarray, p: np.ndarray, poll_capacity: float = 1.0
                        ) -> np.ndarray:
    """(B, I) sensors by sequential max-weight on (B, I, J) ``score`` and links ``p``: UAV i
    picks its largest score, and a sensor already picked keeps, for the UAVs after it, the
    share 1 - c_poll p of its score that the earlier polls leave (the chance it is still
    unrefreshed: its expected residual age under ``linear``)."""
    b, n, j = score.shape
    rows = np.arange(b)
    left = np.ones((b, j))
    sensor = np.empty((b, n), dtype=np.int64)
    for i in range(n):  # I is small; the loop keeps the schedule conflict-aware
        pick = (score[:, i, :] * left).argmax(axis=1)
        sensor[:, i] = pick
        left[rows, pick] *= 1.0 - poll_capacity * p[rows, i, pick]
    return sensor


class CircularMotion:
    """The circular trajectories MADQN flies: UAV i circles the centre of its own cell of a
    square grid over the area at a fixed cruise speed (phase set by where it starts)."""

    def __init__(self, radius_frac: float = 0.35, speed_frac: float = 0.5) -> None:
        self.radius_frac, self.speed_frac = radius_frac, speed_frac

    def reset(self, core: SwarmCore) -> None:
        """Give each UAV its own cell of a square grid over the field and the circle it flies
        in it."""
        sc, n = core.scenario, core.num_uavs
        side = math.ceil(math.sqrt(n))
        cell = sc.area / side
        idx = np.arange(n)
        self.centres = np.stack([(idx % side + 0.5) * cell, (idx // side + 0.5) * cell], axis=1)
        self.radius = max(self.radius_frac * cell, 1e-9)
        rel = core.state.pos - self.centres[None]
        self.phase0 = np.arctan2(rel[..., 1], rel[..., 0])  # (B, I)
        cruise = self.speed_frac * sc.v_max
        self.omega = cruise / self.radius  # rad/s along the circle

    def velocity(self, core: SwarmCore) -> tuple[np.ndarray, np.ndarray]:
        """Heading and speed toward this slot's point on the circle (catching up if off it)."""
        t_next = (core.state.t + 1) * core.scenario.slot
        phase = self.phase0 + self.omega * t_next
        target = self.centres[None] + self.radius * np.stack([np.cos(phase), np.sin(phase)], -1)
        return _fly_toward(core, target, core.scenario.v_max)


class Circular(WeightedRule):
    """Circular trajectories with max-weight polling: the motion of MADQN without learning."""

    name = "circular"

    def __init__(self, radius_frac: float = 0.35, speed_frac: float = 0.5,
                 weight: str = SEQUENTIAL_WEIGHT) -> None:
        super().__init__(weight)
        self.motion = CircularMotion(radius_frac, speed_frac)

    def reset(self, core: SwarmCore, rng: np.random.Generator) -> None:
        """Place the circles for this episode's swarm."""
        super().reset(core, rng)
        self.motion.reset(core)

    def act(self, core: SwarmCore) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Fly the circles; poll by the max-weight schedule."""
        heading, speed = self.motion.velocity(core)
        link, score = self.links_and_scores(core)
        return heading, speed, max_weight_schedule(score, link, core.scenario.poll_capacity)


class Greedy(WeightedRule):
    """Myopic max-weight: poll by sequential max-weight, then fly toward the polled sensor at the
    candidate speed that maximises this slot's expected gain p_link(d after the move) q(s)."""

    name = "greedy"

    def __init__(self, speed_levels: int = 5, weight: str = SEQUENTIAL_WEIGHT) -> None:
        super().__init__(weight)
        self.levels = speed_levels

    def act(self, core: SwarmCore) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Max-weight schedule, then each UAV's myopic best flight toward its sensor."""
        link, score = self.links_and_scores(core)
        sensor = max_weight_schedule(score, link, core.scenario.poll_capacity)
        heading, speed = myopic_flight(core, sensor, self.levels)
        return heading, speed, sensor


def myopic_flight(core: SwarmCore, sensor: np.ndarray, levels: int = 5
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(B, I) heading toward each UAV's ``sensor`` and the candidate speed (``levels`` in
    [0, v_max]) that maximises this slot's expected gain p_link(d after the move) q(s), never
    overshooting the sensor: greedy's flight rule."""
    sc = core.scenario
    delta = core.sensors[sensor] - core.state.pos
    dist = np.linalg.norm(delta, axis=-1)
    heading = np.arctan2(delta[..., 1], delta[..., 0])
    speeds = np.linspace(0.0, sc.v_max, levels) if levels > 1 else np.zeros(1)
    # Distance after moving at each candidate speed (no overshoot past the sensor).
    after = np.abs(dist[..., None] - speeds * sc.slot)
    gain = core.p_link(after) * speed_factor(speeds, sc.v_max, sc.channel)
    speed = speeds[gain.argmax(axis=-1)]
    return heading, np.minimum(speed, dist / sc.slot)


def announce_schedule(score: np.ndarray, p: np.ndarray, rounds: int) -> np.ndarray:
    """(B, I) sensors by ``rounds`` announce-and-revise rounds on (B, I, J) scores and link
    probabilities (the beacon of the paper's protocol carries each UAV's chosen sensor).

    Round 0: every UAV claims its own best score. Each revise round: of the UAVs that
    claim one sensor, the one with the best link p_ij (ties: the lowest index) keeps it; a sole
    claimer keeps its sensor too. Every other UAV re-picks its best score among the sensors
    no keeper holds (if none is left it stays where it is); those re-picks may collide again,
    and the next round resolves them. Keepers never lose their sensor, so with I <= J at most
    I - 1 rounds leave every sensor claimed at most once.
    """
    claim = score.argmax(axis=-1)  # (B, I)
    for _ in range(rounds):
        loser, kept = resolve_claims(claim, p)
        if not loser.any():
            break
        free = ~kept
        repick = np.where(free[:, None, :], score, -np.inf).argmax(axis=-1)
        claim = np.where(loser & free.any(axis=1)[:, None], repick, claim)
    return claim


def resolve_claims(claim: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One revise round's verdict on the (B, I) claims with (B, I, J) links: (``loser``
    (B, I), the UAVs whose sensor goes to a claimer with a better link (ties: the lower
    index), ``kept`` (B, J), the sensors that have a keeper)."""
    b, n, j = p.shape
    claimed = claim[..., None] == np.arange(j)  # (B, I, J) one-hot of the claims
    winner = np.where(claimed, p, -np.inf).argmax(axis=1)  # (B, J)
    loser = winner[np.arange(b)[:, None], claim] != np.arange(n)
    return loser, claimed.any(axis=1)


class Announce(WeightedRule):
    """Announce-and-revise: every UAV claims its best sensor by its score and broadcasts
    the claim; in each of ``rounds`` revise rounds a contested sensor stays with the UAV of the
    best link and the others re-pick among the sensors nobody holds. The UAVs hover
    (``speed_frac`` = 0) or fly toward their claimed sensor at ``speed_frac`` v_max."""

    name = "announce"

    def __init__(self, rounds: int = 4, speed_frac: float = 0.0,
                 weight: str = DEFAULT_WEIGHT) -> None:
        super().__init__(weight)
        self.rounds, self.speed_frac = rounds, speed_frac

    def act(self, core: SwarmCore) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Sensors by announce-and-revise rounds; hover or fly toward the claimed sensor."""
        p, score = self.links_and_scores(core)
        sensor = announce_schedule(score, p, self.rounds)
        heading, speed = _fly_toward(core, core.sensors[sensor],
                                     self.speed_frac * core.scenario.v_max)
        return heading, speed, sensor



def matching_schedule(score: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(B, I) sensors by the one-slot max-weight assignment on (B, I, J) scores and links:
    each episode's UAVs are matched to distinct sensors so that the sum of their scores is
    largest (Hungarian algorithm). With I > J a first round matches J UAVs; the others are
    matched in further rounds on what the earlier polls leave, the scores times 1 - p of the
    UAV already on j (the chance j is still unrefreshed), so no UAV wastes its poll where a
    second one still pays."""
    if not np.all(np.isfinite(score)):
        raise ValueError("matching: the scores (ages) must be finite numbers")
    from scipy.optimize import linear_sum_assignment  # here: scipy takes ~1 s to load

    b, n, j = p.shape
    sensor = np.empty((b, n), dtype=np.int64)
    for e in range(b):  # scipy's assignment is one problem per call; I, J are small
        left, keep = np.arange(n), np.ones(j)
        while left.size:
            rows, cols = linear_sum_assignment(score[e, left] * keep, maximize=True)
            sensor[e, left[rows]] = cols
            keep[cols] *= 1.0 - p[e, left[rows], cols]
            left = np.delete(left, rows)
    return sensor


class Matching(WeightedRule):
    """The one-slot max-weight assignment (docs/model.md §4b): every slot, UAVs go to distinct
    sensors maximising the sum of their scores (``weight``, e.g. p_link(d_ij) A_j for
    ``linear``) on the realised ages; hover (``speed_frac`` = 0) or
    fly toward the assigned sensor at ``speed_frac`` v_max — at ``far_speed_frac`` v_max
    instead while it lies farther than ``far_distance`` (m; 0 = one speed), the two-speed
    flight the guide's teacher can fly (rl/guide.py FlightGuide)."""

    name = "matching"

    def __init__(self, speed_frac: float = 0.0, far_speed_frac: float = 0.0,
                 far_distance: float = 0.0, weight: str = DEFAULT_WEIGHT,
                 link_tolerance: float = 0.01, sparse_pairs: int = 250_000) -> None:
        super().__init__(weight)
        self.speed_frac = speed_frac
        self.far_speed_frac, self.far_distance = far_speed_frac, far_distance
        self.link_tolerance, self.sparse_pairs = link_tolerance, sparse_pairs
        self.sparse = None

    def reset(self, core: SwarmCore, rng: np.random.Generator) -> None:
        """The weight's episode state; on large swarms the neighbour lists of the sparse path
        (rl/sparse_assignment.py), scored by the same weight."""
        super().reset(core, rng)
        from rl.sparse_assignment import sparse_matcher
        self.sparse = sparse_matcher(core, self.weight.name, self.link_tolerance,
                                     self.sparse_pairs)

    def pairs_per_uav(self, scenario) -> int:
        """The UAV-sensor pairs per UAV that a slot works on (the memory check's)."""
        from rl.sparse_assignment import pairs_per_uav
        return pairs_per_uav(scenario, self.link_tolerance, self.sparse_pairs)

    def act(self, core: SwarmCore) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """This slot's assignment; hover or fly toward the assigned sensor."""
        if self.sparse is not None:  # large swarms: neighbour lists and an auction
            sensor = self.sparse.schedule(core)
        else:
            link, score = self.links_and_scores(core)
            sensor = matching_schedule(score, link)
        frac = self.speed_frac
        if self.far_distance > 0:
            dist = np.linalg.norm(core.sensors[sensor] - core.state.pos, axis=-1)
            frac = np.where(dist > self.far_distance, self.far_speed_frac, frac)
        heading, speed = _fly_toward(core, core.sensors[sensor], frac * core.scenario.v_max)
        return heading, speed, sensor
