"""How the MFG controller moves: the registry of its motion rules (:data:`MOTION_RULES`) and
the one-slot lookahead (:class:`Lookahead`), the rule that uses the equilibrium *and* the finite
swarm's realised state (docs/mfg.md, "The controller's motion on the 2500 m field").

- ``feedback`` (the default): every UAV flies the equilibrium feedback v*(x, t) at its position
  (:meth:`rl.mfg_policy.MFGPolicy.velocity`), whatever the realised ages and the other UAVs.
- ``lookahead``: every UAV first gets its sensor j from the finite swarm's max-weight
  assignment on the realised ages (``polling = "matching"``), then picks its velocity v from a
  small candidate set — headings toward y_j (never passing it) and along v*(x, t), speeds
  ``speed_levels`` in [0, v_max] — maximising the HJB's one-slot step with the realised gain
  in place of the mean field's for the next ``horizon`` slots:

      (q(|v|) + h) p_link(|x' - y_j|) (A_j - S_j)  +  J (-u(X_h(x'), t + 1 + h))
          -  J (eps/2)|v|^2 dt

  with x' = reflect(x + v dt) where the UAV polls from (the position noise left out),
  h = min(horizon, the slots left after this one), X_h(x') the point that v* carries x' to in
  h slots (the equilibrium's own path), u the equilibrium's value (a UAV's cost-to-go in s of
  AoI / J, ``solution.npz``'s ``u``) and eps a motion cost (0 by default: the simulator scores
  the AoI alone; the game's 1e-4 flew worse on the tuning episodes). The first term is this
  slot's expected removed age (q the speed penalty of the poll); the second counts the same
  link for the h slots after it, a one-sample estimate of what the position is worth to
  *this* UAV in the finite swarm (the sensor it was assigned, at its realised age); the third
  is the equilibrium's value after those h slots, where its plan takes the UAV: since
  u(x', t + 1) = (the mean field's gain along that path for h slots) + u(X_h(x'), t + 1 + h),
  the realised gain *replaces* the mean field's for h slots instead of being counted beside
  it. (Counted beside it, h = 8 lost to the best fixed flight from the central depot; read at
  x' itself, as if the UAV hovered h slots, it lost to v* from the held-out depot, where the
  plan moves the UAVs fast: docs/mfg.md.) With h = 0 the rule is the HJB's own step on the
  realised gain.

Why: on the 2500 m field the UAVs start uniform over uniform sensors, so the population is
nearly stationary and v*(x, t) has little to plan (mean |v*| 0.6 m/s); what a finite swarm
gains by flying is where *its* UAVs are against *its* sensors' realised ages, which is not in
x. From a depot the population's motion is what matters, and u carries it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mfg.grid import bilinear
from mfg.runs.config import UserInputError
from mfg.solution_file import SavedSolution
from mfg.system.channel import speed_factor
from rl.core import SwarmCore, reflect

__all__ = ["AUTO_EPISODES", "DEFAULT_LOOKAHEAD", "HORIZON_CHOICES", "MOTION_RULES", "Lookahead",
           "check_motion"]

MOTION_RULES = ("feedback", "lookahead")
# The lookahead's horizon: chosen among 0, 4, 8, 12 on the episodes of seed 1 (not the
# evaluation's seed 0) on the 2500 m field and the central depot, the two scenarios whose
# targets need the controller to fly well, and the held-out depot (docs/mfg.md): the field
# needs h >= 8; the central depot does better at 4 but is still below the best fixed flight at 8.
DEFAULT_HORIZON = 8
# ``--lookahead-horizon auto`` (rl.mfg_policy.pick_horizon) picks among these on
# AUTO_EPISODES episodes of its own stream (as the guide's flight-auto picks its flight rule,
# rl.guide.best_flight_rule)
HORIZON_CHOICES = (0, 4, 8, 12)
AUTO_EPISODES = 32


def check_motion(motion: str) -> str:
    """``motion`` if it is a registered motion rule, else a one-line error naming them."""
    if motion not in MOTION_RULES:
        raise UserInputError(f"motion = {motion!r} is not allowed: expected"
                             f" {', '.join(MOTION_RULES)}")
    return motion


@dataclass(frozen=True)
class Lookahead:
    """The lookahead motion's settings (module docstring): ``horizon`` slots of realised gain
    before the equilibrium's value takes over, ``speed_levels`` candidate speeds in
    [0, v_max] on each heading, ``motion_cost`` a motion cost eps (0: the simulator scores
    the AoI alone; ``solver.motion_cost`` is the game's)."""

    horizon: int = DEFAULT_HORIZON
    speed_levels: int = 11
    motion_cost: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.horizon, int) or not 0 <= self.horizon <= 10_000:
            raise UserInputError(f"lookahead horizon = {self.horizon!r} is out of range:"
                                 " allowed integers in [0, 10000] slots")
        if not isinstance(self.speed_levels, int) or not 1 <= self.speed_levels <= 1000:
            raise UserInputError(f"lookahead speed_levels = {self.speed_levels!r} is out of"
                                 " range: allowed integers in [1, 1000]")
        if not 0.0 <= self.motion_cost <= 1.0:  # SolverConfig.motion_cost's range
            raise UserInputError(f"lookahead motion_cost = {self.motion_cost!r} is out of"
                                 " range: allowed [0, 1]")

    def candidates(self, core: SwarmCore, sensor: np.ndarray, feedback: tuple[np.ndarray,
                   np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """(heading, speed), each (B, I, C): toward each UAV's ``sensor`` at every candidate
        speed capped where it would pass the sensor, then along v*'s heading at every speed."""
        sc = core.scenario
        delta = core.sensors[sensor] - core.state.pos
        dist = np.linalg.norm(delta, axis=-1)
        speeds = (np.linspace(0.0, sc.v_max, self.speed_levels) if self.speed_levels > 1
                  else np.zeros(1))
        levels = len(speeds)
        toward = np.arctan2(delta[..., 1], delta[..., 0])
        heading = np.concatenate([np.repeat(toward[..., None], levels, -1),
                                  np.repeat(feedback[0][..., None], levels, -1)], -1)
        speed = np.concatenate([np.minimum(speeds, dist[..., None] / sc.slot),
                                np.broadcast_to(speeds, dist.shape + (levels,))], -1)
        return heading, speed

    def velocity(self, core: SwarmCore, sol: SavedSolution, sensor: np.ndarray,
                 feedback: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """(B, I) heading and speed: the candidate of the largest score (module docstring);
        ties go to the first candidate, hovering."""

        if sol.u is None:
            raise ValueError("motion = 'lookahead' needs the solution's value u: load it"
                             " with rl.mfg_policy.with_value")
        sc = core.scenario
        heading, speed = self.candidates(core, sensor, feedback)
        step = sc.slot * speed
        ahead = core.state.pos[..., None, :] + np.stack([step * np.cos(heading),
                                                         step * np.sin(heading)], -1)
        ahead = reflect(ahead, sc.area)
        link = core.p_link(np.linalg.norm(ahead - core.sensors[sensor][..., None, :], axis=-1))
        gain = np.take_along_axis(core.residual_age(), sensor, axis=1)[..., None] * link
        h = min(self.horizon, sc.episode_slots - core.state.t - 1)
        per_slot = sol.vx.shape[0] // sc.episode_slots
        planned = ahead
        for slot in range(core.state.t + 1, core.state.t + 1 + h):  # X_h(x'): follow v*
            k = min(slot * per_slot, sol.vx.shape[0] - 1)  # the field at the slot's start
            v = np.stack([bilinear(sol.vx[k], sol.x, planned),
                          bilinear(sol.vy[k], sol.x, planned)], -1)
            norm = np.linalg.norm(v, axis=-1, keepdims=True)
            v *= np.minimum(1.0, sc.v_max / np.maximum(norm, 1e-300))  # as the UAVs fly it
            planned = reflect(planned + sc.slot * v, sc.area)
        after = sol.u[min((core.state.t + 1 + h) * per_slot, sol.u.shape[0] - 1)]
        num_sensors = len(sol.sensors)
        score = ((speed_factor(speed, sc.v_max, sc.channel) + h) * gain
                 - num_sensors * bilinear(after, sol.x, planned)
                 - num_sensors * 0.5 * self.motion_cost * speed**2 * sc.slot)
        best = score.argmax(axis=-1)[..., None]
        return (np.take_along_axis(heading, best, -1)[..., 0],
                np.take_along_axis(speed, best, -1)[..., 0])


DEFAULT_LOOKAHEAD = Lookahead()  # frozen: one shared default is safe
