"""A teacher improved by rollouts (Bertsekas' rollout algorithm; issue 34): one step of
approximate policy iteration on top of a base controller (the teacher ``ppo.guide = auto``
picks), scored by simulation on *sampled* futures.

At every ``commit``-th of the first ``RolloutSettings.slots`` slots of an episode, for every
UAV, the base action is compared with a few deviations of that UAV alone
(``RolloutSettings.speeds``: the base heading and sensor at another speed, hovering among
them, held for ``commit`` slots), every other UAV keeping its base action. Each candidate
is scored by simulating the slot and the rest of the episode (or ``horizon`` slots) with the
base controller, on ``samples`` futures drawn from the teacher's own generator: never the
episode's own draws (those are its future, and a policy that read them would be
clairvoyant) nor an evaluation's. Every candidate of an episode sees the same sampled
futures (common random numbers, :class:`SharedFuture`), so a difference is the deviation's
effect and not the draws'. Each UAV's best deviation is kept where its estimated gain beats
the base action by ``margin`` standard errors; then the joint choices — none, all kept
deviations at once, and the better half of them — are scored again on fresh futures and
the best is flown. The base action is always a candidate, so by the policy improvement
theorem the improved controller is, up to the estimates' noise, no worse than the base in
expectation (tested on a tiny scenario with a paired CI). ``model = "expected"`` scores the
candidates on one deterministic future instead (:class:`ExpectedCore`).

Cost: per improved slot and episode, (1 + I (len(speeds))) x samples rollouts of the slots
left, plus 3 x samples for the joint choice; the rollouts run as one batched simulator
(``chunk`` rollouts at a time).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mfg.runs.config import UserInputError
from mfg.system.channel import speed_factor
from rl.core import StepResult, SwarmCore, SwarmState, reflect

__all__ = ["ROLLOUT_MODELS", "ExpectedCore", "RolloutSettings", "RolloutTeacher",
           "SharedFuture"]

# How a rollout simulates the future: "sampled" draws it (the simulator itself, on futures of
# the teacher's own stream); "expected" flies it without noise and ages the sensors in
# expectation (certainty equivalence: one deterministic future, no sampling noise).
ROLLOUT_MODELS = ("sampled", "expected")


@dataclass(frozen=True)
class RolloutSettings:
    """How the base controller is improved (module docstring): the first ``slots`` slots of
    an episode; per UAV the base action at each speed fraction of ``speeds`` (of v_max; 0
    hovers), held for ``commit`` slots; ``samples`` sampled futures per candidate
    (``model``: :data:`ROLLOUT_MODELS`); ``horizon`` slots simulated (0: to the episode's
    end); a deviation kept where its gain exceeds ``margin`` standard errors; at most
    ``chunk`` rollouts simulated at once."""

    slots: int = 10
    speeds: tuple[float, ...] = (0.0, 0.5, 1.0)
    samples: int = 4
    horizon: int = 0
    margin: float = 1.0
    chunk: int = 2048
    model: str = "sampled"
    commit: int = 1

    def __post_init__(self) -> None:
        if not isinstance(self.slots, int) or not 0 <= self.slots <= 10_000:
            raise UserInputError(f"rollout slots = {self.slots!r} is out of range: allowed"
                                 " integers in [0, 10000]")
        if not self.speeds or any(not 0.0 <= s <= 1.0 for s in self.speeds):
            raise UserInputError(f"rollout speeds = {self.speeds!r}: allowed one or more"
                                 " fractions of v_max in [0, 1]")
        if self.model not in ROLLOUT_MODELS:
            raise UserInputError(f"rollout model = {self.model!r}: expected one of"
                                 f" {', '.join(ROLLOUT_MODELS)}")
        least = 2 if self.model == "sampled" else 1
        if not isinstance(self.samples, int) or not least <= self.samples <= 1000:
            raise UserInputError(f"rollout samples = {self.samples!r} is out of range:"
                                 f" allowed integers in [{least}, 1000] for the"
                                 f" {self.model} model")
        if not isinstance(self.horizon, int) or not 0 <= self.horizon <= 10_000:
            raise UserInputError(f"rollout horizon = {self.horizon!r} is out of range:"
                                 " allowed integers in [0, 10000] (0: to the episode's end)")
        if not 0.0 <= self.margin <= 10.0:
            raise UserInputError(f"rollout margin = {self.margin!r} is out of range: allowed"
                                 " [0, 10] standard errors")
        if not isinstance(self.commit, int) or not 1 <= self.commit <= 10_000:
            raise UserInputError(f"rollout commit = {self.commit!r} is out of range: allowed"
                                 " integers in [1, 10000] slots")
        if not isinstance(self.chunk, int) or self.chunk < 1:
            raise UserInputError(f"rollout chunk = {self.chunk!r} is out of range: allowed"
                                 " integers >= 1")


class SharedFuture:
    """The simulator's generator for a batch of rollouts laid out as (E, C, M) — episodes,
    candidates, samples — that draws each slot's randomness once per (episode, sample) and
    gives it to every candidate: common random numbers across the candidates. Implements the
    three draws :meth:`rl.core.SwarmCore.step` makes."""

    def __init__(self, rng: np.random.Generator, episodes: int, candidates: int,
                 samples: int) -> None:
        self.rng, self.shape = rng, (episodes, candidates, samples)

    def _shared(self, draw: Callable[[tuple[int, ...]], np.ndarray],
                shape: tuple[int, ...]) -> np.ndarray:
        e, c, m = self.shape
        one = draw((e, 1, m, *shape[1:]))
        return np.broadcast_to(one, (e, c, m, *shape[1:])).reshape(shape)

    def standard_normal(self, shape: tuple[int, ...]) -> np.ndarray:
        """Position noise, shared across candidates."""
        return self._shared(self.rng.standard_normal, shape)

    def random(self, shape: tuple[int, ...]) -> np.ndarray:
        """Poll uniforms, shared across candidates."""
        return self._shared(self.rng.random, shape)

    def exponential(self, size: tuple[int, ...]) -> np.ndarray:
        """Poisson-sampling draws, shared across candidates."""
        return self._shared(lambda s: self.rng.exponential(size=s), size)


class ExpectedCore(SwarmCore):
    """The simulator with its randomness replaced by its expectation: no position noise, and
    each sensor's age A_j <- dt + A_j prod_i (1 - p_ij) over the UAVs i polling it (the
    expected age after the slot's polls; generate-at-will only). Its ``rng`` is never drawn."""

    def step(self, heading: np.ndarray, speed: np.ndarray, sensor: np.ndarray) -> StepResult:
        """One slot of the expected dynamics (class docstring)."""
        st, sc = self.state, self.scenario
        spd = np.clip(np.asarray(speed, dtype=float), 0.0, sc.v_max)
        dt = sc.slot
        st.pos[..., 0] += spd * np.cos(heading) * dt
        st.pos[..., 1] += spd * np.sin(heading) * dt
        st.pos[:] = reflect(st.pos, sc.area)
        d = np.linalg.norm(st.pos - self.sensors[sensor], axis=-1)
        p = self.p_link(d) * speed_factor(spd, sc.v_max, sc.channel) * sc.poll_capacity
        hit = sensor[..., None] == np.arange(self.num_sensors)  # (B, I, J)
        miss = np.where(hit, 1.0 - p[..., None], 1.0).prod(axis=1)  # (B, J)
        st.aoi[:] = dt + st.aoi * miss
        st.heading[:], st.speed[:], st.sensor[:] = heading, spd, sensor
        st.t += 1
        return StepResult(cost=st.aoi.mean(axis=1), success=p > 0.5,
                          clipped=spd != speed, done=st.t >= sc.episode_slots)


def _repeat_state(st: SwarmState, rows: np.ndarray, copies: int) -> SwarmState:
    """The state of episodes ``rows``, each repeated ``copies`` times (consecutive rows)."""

    def rep(a: np.ndarray | None) -> np.ndarray | None:
        return None if a is None else np.repeat(a[rows], copies, axis=0)

    return SwarmState(pos=rep(st.pos), aoi=rep(st.aoi), t=st.t, heading=rep(st.heading),
                      speed=rep(st.speed), sensor=rep(st.sensor),
                      sample_age=rep(st.sample_age))


class RolloutTeacher:
    """The base controller improved by rollouts at an episode's first slots (module
    docstring); a :class:`rl.policy.Policy`. ``make_base()`` builds a fresh base controller
    (one for the episodes, one per rollout batch); ``seed`` seeds the generator of the sampled
    futures (its own stream: none of the episodes')."""

    def __init__(self, make_base: Callable[[], object], settings: RolloutSettings,
                 seed: int, name: str = "rollout") -> None:
        self.make_base, self.settings, self.name = make_base, settings, name
        self.base = make_base()
        self.future = np.random.default_rng(np.random.SeedSequence([seed, 34, 11]))
        self.improved = 0  # UAV-slots where a deviation was flown (diagnostics)
        self.decided = 0  # UAV-slots decided by rollouts

    def reset(self, core: SwarmCore, rng: np.random.Generator) -> None:
        """Start the episodes: the base controller's reset, no deviation held."""
        self.base.reset(core, rng)
        self.override, self.until = None, 0

    def act(self, core: SwarmCore) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The base action; at every ``commit``-th slot while ``t < settings.slots`` the
        rollouts choose which UAVs deviate (their speeds, held for ``commit`` slots)."""
        heading, speed, sensor = self.base.act(core)
        t, s = core.state.t, self.settings
        if t < s.slots and t % s.commit == 0:
            self.override, self.until = self.improve(core), t + s.commit
        if self.override is not None and t < self.until:
            speed = np.where(np.isnan(self.override), speed, self.override)
        return heading, speed, sensor

    # ----- the rollouts --------------------------------------------------------------------
    def candidates(self, core: SwarmCore) -> np.ndarray:
        """(B, K, I) speed overrides (NaN: the base's speed) of the K = 1 + I len(speeds)
        single-UAV candidates: none (k = 0, the base), then UAV i at each speed fraction."""
        b, n = core.state.pos.shape[:2]
        fr = np.asarray(self.settings.speeds) * core.scenario.v_max
        cand = np.full((b, 1 + n * len(fr), n), np.nan)
        for i in range(n):
            cand[:, 1 + i * len(fr):1 + (i + 1) * len(fr), i] = fr
        return cand

    def simulate(self, core: SwarmCore, rows: np.ndarray, override: np.ndarray) -> np.ndarray:
        """(E, K, M) the summed cost, over the horizon, of the base controller from the state
        of episodes ``rows`` with the speed overrides (E, K, I) (NaN: none) held for
        ``commit`` slots, on sampled futures (or the expected one)."""
        st, s = core.state, self.settings
        e, k, n = override.shape
        m = s.samples
        if s.model == "expected" and st.sample_age is not None:
            raise UserInputError("rollout model = 'expected' ages sensors that are polled at"
                                 " will: with scenario.sampling_rate > 0 use 'sampled'")
        model = ExpectedCore if s.model == "expected" else SwarmCore
        sim = model(core.scenario, e * k * m, sensors=core.sensors)
        sim.state = _repeat_state(st, rows, k * m)
        sim.rng = SharedFuture(self.future, e, k, m)
        base = self.make_base()
        base.reset(sim, np.random.default_rng(0))
        held = np.repeat(override.reshape(e * k, n), m, axis=0)
        free = np.isnan(held)
        left = core.scenario.episode_slots - st.t
        slots = left if s.horizon == 0 else min(s.horizon, left)
        total = np.zeros(e * k * m)
        for slot in range(slots):
            heading, speed, sensor = base.act(sim)
            if slot < s.commit:
                speed = np.where(free, speed, held)
            total += sim.step(heading, speed, sensor).cost
        return total.reshape(e, k, m)

    def _batched(self, core: SwarmCore, override: np.ndarray) -> np.ndarray:
        """:meth:`simulate` in chunks of at most ``settings.chunk`` rollouts (whole episodes)."""
        per = override.shape[1] * self.settings.samples
        step = max(1, self.settings.chunk // per)
        rows = np.arange(len(override))
        return np.concatenate([self.simulate(core, rows[a:a + step], override[a:a + step])
                               for a in range(0, len(rows), step)])

    def improve(self, core: SwarmCore) -> np.ndarray:
        """(B, I) speed overrides (NaN: the base's): each UAV's best single deviation where it
        beats the base by ``margin`` standard errors, then the best of three joint
        choices (none, all of them, the better half)."""
        b, n = core.state.pos.shape[:2]
        per_speed = len(self.settings.speeds)
        cost = self._batched(core, self.candidates(core))  # (B, K, M)
        diff = cost[:, 1:] - cost[:, :1]  # (B, K-1, M): < 0 is better than the base
        gain = diff.mean(-1)
        se = (diff.std(-1, ddof=1) / np.sqrt(diff.shape[-1]) if diff.shape[-1] > 1
              else np.zeros_like(gain))
        gain = gain.reshape(b, n, per_speed)
        ok = gain < -self.settings.margin * se.reshape(b, n, per_speed)
        best = np.where(ok, gain, np.inf).argmin(-1)  # (B, I)
        best_gain = np.take_along_axis(gain, best[..., None], -1)[..., 0]
        keep = np.take_along_axis(ok, best[..., None], -1)[..., 0]
        chosen = np.asarray(self.settings.speeds)[best] * core.scenario.v_max
        half = keep.copy()
        for r in np.flatnonzero(keep.sum(1) > 1):
            half[r] &= best_gain[r] <= np.median(best_gain[r][keep[r]])
        joint = np.stack([np.full((b, n), np.nan), np.where(keep, chosen, np.nan),
                          np.where(half, chosen, np.nan)], 1)  # (B, 3, I)
        pick = self._batched(core, joint).mean(-1).argmin(1)
        flown = joint[np.arange(b), pick]
        self.decided += b * n
        self.improved += int((~np.isnan(flown)).sum())
        return flown
