"""The learners' raw network output as the simulator's action (:func:`env_action`): the
heading and speed parametrisations of ``ppo.heading`` and ``ppo.speed``."""

from __future__ import annotations

import numpy as np
import torch

from rl.core import SwarmCore
from rl.distributions import to_env_action
from rl.guide import FlightRule
from rl.heuristics import myopic_flight


def env_action(core: SwarmCore, u: torch.Tensor, sensor: torch.Tensor, heading: str = "absolute",
               speed: str = "free", rule: FlightRule | None = None,
               teacher: tuple[np.ndarray, np.ndarray] | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One step's (I, B) actions -> the core's (B, I) heading, speed, sensor arrays. A
    ``relative`` heading is measured from the bearing of the chosen sensor; an ``arrive`` speed
    is the free one capped at the chosen sensor's distance per slot (the matching flight's
    rule: a UAV on its way never flies past it); a ``myopic`` speed is 2 sigmoid(u_s) times
    greedy's myopic best speed toward it; a ``teacher`` speed is 2 sigmoid(u_s) times the
    flight ``rule``'s speed toward it, never past it (a residual on the teacher's flight), or,
    with no rule, 2 sigmoid(u_s) times the equilibrium ``teacher``'s speed (B, I); a
    ``teacher`` heading is measured from the ``teacher``'s heading (:mod:`rl.teacher_motion`);
    a ``toward`` heading is the ``teacher``'s turned toward the chosen sensor's bearing by the
    fraction u_h clipped to [-1, 1] (0 flies the teacher, 1 flies straight at the sensor)."""
    angle, free_speed = to_env_action(u.double(), core.scenario.v_max)
    angle, sensor_np = angle.T.numpy(), sensor.T.numpy()
    if heading == "teacher":
        angle = angle + teacher[0]
    elif heading == "toward":
        delta = core.sensors[sensor_np] - core.state.pos
        off = np.arctan2(delta[..., 1], delta[..., 0]) - teacher[0]
        turn = np.clip(angle / np.pi, -1.0, 1.0)
        angle = teacher[0] + turn * (np.remainder(off + np.pi, 2 * np.pi) - np.pi)
    if speed == "teacher" and rule is None:
        factor = 2.0 * torch.sigmoid(u[..., 1].double()).T.numpy()
        return angle, np.minimum(factor * teacher[1], core.scenario.v_max), sensor_np
    if heading == "relative":
        delta = core.sensors[sensor_np] - core.state.pos
        angle = angle + np.arctan2(delta[..., 1], delta[..., 0])
    if speed == "myopic":
        best = myopic_flight(core, sensor_np)[1]
        factor = 2.0 * torch.sigmoid(u[..., 1].double()).T.numpy()
        return angle, np.minimum(factor * best, core.scenario.v_max), sensor_np
    if speed == "teacher":
        dist = np.linalg.norm(core.sensors[sensor_np] - core.state.pos, axis=-1)
        factor = 2.0 * torch.sigmoid(u[..., 1].double()).T.numpy()
        base = rule.fraction(torch.from_numpy(dist)).numpy() * core.scenario.v_max
        return angle, np.minimum(np.minimum(factor * base, core.scenario.v_max),
                                 dist / core.scenario.slot), sensor_np
    if speed == "arrive":
        dist = np.linalg.norm(core.sensors[sensor_np] - core.state.pos, axis=-1)
        return angle, np.minimum(free_speed.T.numpy(), dist / core.scenario.slot), sensor_np
    return angle, free_speed.T.numpy(), sensor_np
