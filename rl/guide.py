"""Learning guided by the solved mean field (issue 15; docs/rl.md, "Guided by the equilibrium").

A ``solve-mfg`` solution (``ppo.guide_solution``) can guide MF-HPPO in three ways, chosen by
``ppo.guide`` as a '+'-joined list of parts (``"warm+kl"``; ``"none"`` = unguided):

- ``warm``: **behaviour cloning** before PPO. The MFG controller
  (:class:`rl.mfg_policy.MFGPolicy`: the feedback v* and the polling rule of the solution's
  model, below) flies ``guide_bc_episodes`` episodes; the actor is fitted to it for
  ``guide_bc_steps`` gradient steps on the loss below, each on a PPO minibatch's worth of
  those episodes (num_envs / num_minibatches; the critic is left as it is).
- ``kl``: a **regulariser** added to the PPO loss, β(e) · [KL(π*_d ‖ π_θ,d) + L2], with β
  annealed linearly from ``guide_coef`` to 0 over the first ``guide_anneal`` training episodes.
- ``value``: **potential-based shaping** by the HJB value, Φ_i = −u(x_i, t) J / scale (the
  value is a UAV's cost-to-go in seconds of AoI summed over sensors, J/scale turns it into the
  units of the difference reward), added through the trainer's potential hook as
  ``guide_value_weight`` (γ Φ(s') − Φ(s)), Φ = 0 past the horizon: it cannot change which
  policies are optimal (Ng et al. 1999), only what the critic has to learn.

The loss toward the MFG policy, per UAV and slot, is computed from the observation alone (it
holds everything the MFG controller reads: the ages, the links, the UAV's position and t/T), so
the rollout buffer needs nothing more:

- discrete: KL(π* ‖ π_θ) = Σ_j π*_j (log π*_j − log π_θ(j)) (forward KL: the
  behaviour-cloning cross-entropy up to a constant), π* the polling rule of the model the
  solution was solved with (``solver.polling`` in its ``config.toml``): for ``proportional``
  π*_j ∝ age_j · link_j, the MFG's sampling rule; for ``matching`` the one-hot of the
  sensor the finite swarm's max-weight assignment gives the UAV (the controller
  ``MFGPolicy(polling="matching")`` flies), which the observation's ``assigned`` feature
  carries. A learner that does not see that feature (``ppo.assignment`` without
  ``assigned``) cannot imitate it, and such a guide is refused;
- continuous: the squared distance of the continuous head's mean given the reference sensor
  (the one the UAV drew in the rollout, the MFG's draw in behaviour cloning) to the raw action
  that flies v*: speed logit(|v*| / v_max), heading (angle(v*) − bearing of that sensor) / π
  (``ppo.heading = relative``; the angle itself for ``absolute``), wrapped to [−1, 1) and
  weighted by |v*| / v_max, since a heading matters only as far as the UAV moves; the whole
  L2 times ``guide_motion_weight`` (0: the polling rule alone is imitated).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mfg.grid import bilinear
from mfg.polling_models import POLLING_MODELS
from mfg.runs.config import UserInputError
from mfg.solution_file import (
    SOLUTION_FILE,
    check_matches,
    check_solved_for,
    load_solution,
    read_value,
    solved_config,
)
from mfg.system.scenario import Scenario
from rl.core import SwarmCore
from rl.evaluate import run_episodes
from rl.guide_parts import EQUILIBRIUM_TEACHERS
from rl.indices import DEFAULT_WEIGHT, make_weight
from rl.mfg_motion import DEFAULT_LOOKAHEAD
from rl.sensor_obs import CONTEXT_FEATURES, SENSOR_FEATURES, split_sensor_observation
from rl.train_config import TEACHER_HEADINGS, assignment_groups, guide_parts

# The speed target's logit is taken of |v*| / v_max clipped into this range (0 would be -inf).
SPEED_FRACTION_RANGE = (0.01, 0.99)
_AGE, _LINK, _DX, _DY, _DIST, _ASSIGNED = (SENSOR_FEATURES.index(f) for f in
                                            ("age", "link", "dx", "dy", "dist", "assigned"))
_X, _Y, _T = (CONTEXT_FEATURES.index(f) for f in ("x", "y", "t"))


@dataclass(frozen=True)
class PolicyTargets:
    """The MFG controller's action at a batch of observations (...,): its sensor
    probabilities (..., J), the speed's raw target logit(|v*|/v_max), the heading angle of v*
    and the weight |v*|/v_max of the heading term."""

    probs: torch.Tensor
    speed_u: torch.Tensor
    heading: torch.Tensor
    heading_weight: torch.Tensor


class Guide:
    """A solved mean field as the learner sees it: targets, the guide loss and the potential."""

    recorded = False  # targets read from the observation, not recorded from the teacher's acts
    # ppo.heading / ppo.speed = teacher: the action is a residual on this teacher's motion
    # (rl/teacher_motion.py), so the targets of the continuous head are its zero
    residual_heading = residual_speed = False

    def __init__(self, solution, value: np.ndarray, scenario: Scenario, relative_heading: bool,
                 solution_dir: Path, polling: str = "proportional",
                 motion_weight: float = 1.0, weight: str = DEFAULT_WEIGHT) -> None:
        self.sol, self.value, self.scenario = solution, value, scenario
        self.weight = weight  # the assignment's (heuristics.matching_weight), as the learner's
        self.relative_heading, self.solution_dir = relative_heading, solution_dir
        self.polling = polling  # the solver's polling model (solver.polling)
        self.motion_weight = motion_weight  # of the L2 toward v* (ppo.guide_motion_weight)
        self.per_slot = solution.vx.shape[0] // scenario.episode_slots

    # ----- the MFG policy at an observation -------------------------------------------------
    def velocity(self, pos: np.ndarray, slot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """v* (vx, vy) at positions (..., 2), m, in slots (...,) (the PDE step at each slot's
        start, as :class:`rl.mfg_policy.MFGPolicy` reads it)."""
        vx, vy = np.zeros(slot.shape), np.zeros(slot.shape)
        for t in np.unique(slot):
            at = slot == t
            k = min(int(t) * self.per_slot, self.sol.vx.shape[0] - 1)
            vx[at] = bilinear(self.sol.vx[k], self.sol.x, pos[at])
            vy[at] = bilinear(self.sol.vy[k], self.sol.x, pos[at])
        return vx, vy

    @torch.no_grad()
    def targets(self, obs: torch.Tensor, sensor: torch.Tensor | None = None) -> PolicyTargets:
        """The MFG controller's action at flat sensor-centric observations (..., J F + C)
        (v* does not depend on the reference ``sensor``)."""
        sc = self.scenario
        rows, ctx = split_sensor_observation(obs, sc.num_sensors)
        probs = self.polling_probs(rows)
        ctx_np = ctx.double().numpy()
        pos = ctx_np[..., [_X, _Y]] * sc.area
        slot = np.rint(ctx_np[..., _T] * sc.episode_slots).astype(np.int64)
        vx, vy = self.velocity(pos, slot)
        frac = np.minimum(np.hypot(vx, vy), sc.v_max) / sc.v_max
        clipped = np.clip(frac, *SPEED_FRACTION_RANGE)
        return PolicyTargets(probs=probs.float(),
                             speed_u=torch.from_numpy(np.log(clipped / (1 - clipped))).float(),
                             heading=torch.from_numpy(np.arctan2(vy, vx)).float(),
                             heading_weight=torch.from_numpy(frac).float())

    def polling_probs(self, rows: torch.Tensor) -> torch.Tensor:
        """(..., J) the MFG controller's sensor probabilities at sensor rows (..., J, F): the
        assignment's one-hot (where the controller polls the assignment) or π_j ∝ age_j
        link_j."""
        if polls_assignment(self.polling):
            return rows[..., _ASSIGNED].double()
        weight = (rows[..., _AGE] * rows[..., _LINK]).double()
        total = weight.sum(-1, keepdim=True)
        uniform = torch.full_like(weight, 1.0 / weight.shape[-1])
        return torch.where(total > 0, weight / total.clamp_min(1e-300), uniform)

    def loss(self, dist, obs: torch.Tensor, sensor: torch.Tensor,
             targets: PolicyTargets | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(KL, L2) per sample (...,) of the policy ``dist`` (unmasked) toward the MFG's, the
        continuous head read at the reference ``sensor`` (...,) (module doc); the L2 times
        ``motion_weight``."""
        tg = self.targets(obs, sensor) if targets is None else targets
        kl = (torch.xlogy(tg.probs, tg.probs) - tg.probs * dist.log_probs).sum(-1)
        mean = dist.mean_given(sensor)  # (..., 2) raw (heading, speed)
        heading = tg.heading
        if self.relative_heading:
            rows, _ = split_sensor_observation(obs, self.scenario.num_sensors)
            idx = sensor[..., None, None].expand(*sensor.shape, 1, rows.shape[-1])
            chosen = rows.gather(-2, idx).squeeze(-2)
            heading = heading - torch.atan2(chosen[..., _DY], chosen[..., _DX])
        if self.residual_heading:
            heading = torch.zeros_like(heading)
        dh = torch.remainder(mean[..., 0] - heading / math.pi + 1.0, 2.0) - 1.0
        ds = mean[..., 1] - (0.0 if self.residual_speed else tg.speed_u)
        return kl, self.motion_weight * (tg.heading_weight * dh * dh + ds * ds)

    # ----- the HJB value as a potential ------------------------------------------------------
    def value_potential(self, core: SwarmCore) -> np.ndarray:
        """(B, I) Φ_i = −u(x_i, t) J / scale at the state's slot (module doc)."""
        k = min(core.state.t * self.per_slot, self.value.shape[0] - 1)
        u = bilinear(self.value[k], self.sol.x, core.state.pos)
        return -u * core.num_sensors / core.aoi_scale

    def controller(self):
        """The teacher as a controller in the simulator (what ``warm`` clones): the MFG's."""
        from rl.mfg_policy import MFGPolicy, polling_rule

        return MFGPolicy(self.sol, polling=polling_rule(self.polling, None), weight=self.weight)

    # ----- warm start ----------------------------------------------------------------------
    def behaviour_clone(self, net: torch.nn.Module, cfg: Any, seed: int) -> dict[str, float]:
        """Fit the actor of ``net`` to the MFG controller on its own episodes (module doc); uses
        its own random streams, so the PPO episodes that follow are the unguided run's."""
        from rl.observation import observe

        env_ss, policy_ss, torch_ss = np.random.SeedSequence([seed, 15]).spawn(3)
        episodes = cfg.guide_bc_episodes
        core = SwarmCore(self.scenario, episodes)
        core.reset(np.random.default_rng(env_ss))
        teacher = self.controller()
        teacher.reset(core, np.random.default_rng(policy_ss))
        features = make_weight(self.weight)  # the learner's own assignment features
        features.reset(core)
        obs, sensors, acted = [], [], []
        for _ in range(self.scenario.episode_slots):
            action = teacher.act(core)
            obs.append(observe(core, cfg, features)[0])
            sensors.append(torch.from_numpy(action[2].T.copy()))
            if self.recorded:  # a teacher whose targets are its own actions (LookaheadGuide)
                acted.append(self.action_targets(core, action))
            core.step(*action)
        obs_t, sensor_t = torch.stack(obs), torch.stack(sensors)  # (T, I, B, D), (T, I, B)
        targets = (self.unpack(torch.stack(acted)) if self.recorded
                   else self.targets(obs_t, sensor_t))
        gen = torch.Generator().manual_seed(int(torch_ss.generate_state(1)[0]))
        opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, eps=cfg.adam_eps)
        # a PPO minibatch's worth of episodes per step (whole episodes: the LSTM runs through)
        batch = min(max(1, cfg.num_envs // cfg.num_minibatches), episodes)
        first = last = float("nan")
        for step in range(cfg.guide_bc_steps):
            idx = torch.randperm(episodes, generator=gen)[:batch]
            dist, _, _ = net(obs_t[:, :, idx], net.initial_state(batch))
            tg = PolicyTargets(*(getattr(targets, f)[:, :, idx] for f in
                                 ("probs", "speed_u", "heading", "heading_weight")))
            kl, l2 = self.loss(dist, obs_t[:, :, idx], sensor_t[:, :, idx], tg)
            loss = (kl + l2).mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), cfg.max_grad_norm)
            opt.step()
            last = float(loss.detach())
            first = last if step == 0 else first
        return {"bc_loss_first": first, "bc_loss_last": last}


@dataclass(frozen=True)
class FlightRule:
    """A matching flight: toward the assigned sensor at ``speed`` v_max, at ``far_speed``
    v_max while the sensor lies farther than ``far_distance`` m (0: one speed)."""

    speed: float
    far_speed: float = 0.0
    far_distance: float = 0.0

    def fraction(self, dist_m: torch.Tensor) -> torch.Tensor:
        """The speed fraction at distances (m) to the reference sensor (before the arrive cap)."""
        near = torch.full_like(dist_m, self.speed)
        if self.far_distance <= 0:
            return near
        return torch.where(dist_m > self.far_distance, self.far_speed, near)

    def controller(self, weight: str = DEFAULT_WEIGHT):
        """The matching heuristic flying this rule, its assignment scored by ``weight``."""
        from rl.heuristics import Matching

        return Matching(self.speed, self.far_speed, self.far_distance, weight)


def teacher_rule(cfg: Any) -> FlightRule:
    """The flight rule of a config's ``guide_flight_*`` keys (the 'flight' teacher's)."""
    return FlightRule(cfg.guide_flight_speed, cfg.guide_flight_far_speed,
                      cfg.guide_flight_far_distance)


# ``guide_teacher = flight-auto`` chooses among these on AUTO_EPISODES episodes of its own
# stream: every fixed fraction of benchmarks/learner_targets.py's flight table, and two-speed
# flights (slower near the sensor, where a poll is nearly sure and speed costs link quality,
# faster while it is far).
AUTO_EPISODES = 32
TEACHER_RULES = (*(FlightRule(f) for f in (0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5)),
                 *(FlightRule(near, far, d) for near in (0.0, 0.1, 0.15, 0.2, 0.25)
                   for far in (0.3, 0.4, 0.6) for d in (250.0, 300.0, 400.0)))


class LookaheadGuide(Guide):
    """The matching equilibrium's controller with the lookahead motion as the teacher
    (``ppo.guide_teacher = mfg-lookahead``; the motion is :class:`rl.mfg_motion.Lookahead`).
    Its velocity needs the simulator's state (the realised residual age of the assigned
    sensor, the links from candidate positions, u along the equilibrium's path), which the
    observation holds only in part: the trainer records the teacher's own action at every state
    of the rollout (:meth:`action_targets`) and the loss reads them back (:meth:`unpack`); the
    warm start records them on the teacher's episodes."""

    recorded = True
    horizon = DEFAULT_LOOKAHEAD.horizon  # ppo.guide_lookahead_horizon, set by load_guide

    def controller(self):
        """The matching equilibrium's controller, lookahead motion (value u included), its
        assignment scored by the learner's weight."""
        from rl.teacher_motion import equilibrium_controller

        return equilibrium_controller(replace(self.sol, u=self.value), "mfg-lookahead",
                                      self.horizon, self.weight)

    def action_targets(self, core: SwarmCore, action=None) -> torch.Tensor:
        """(I, B, J + 3) the teacher's action at the core's state (``action``: already taken,
        (heading, speed, sensor) each (B, I)) as [one-hot of its sensor, logit of its speed
        fraction, its heading, the heading's weight |v| / v_max]."""
        if action is None:
            if not hasattr(self, "_teacher"):
                self._teacher = self.controller()
                self._teacher.reset(core, np.random.default_rng(0))  # its polls are no draw
            action = self._teacher.act(core)
        heading, speed, sensor = (np.asarray(a).T for a in action)  # (I, B)
        frac = np.minimum(speed, core.scenario.v_max) / core.scenario.v_max
        clipped = np.clip(frac, *SPEED_FRACTION_RANGE)
        onehot = np.eye(core.num_sensors)[sensor]
        rest = np.stack([np.log(clipped / (1 - clipped)), heading, frac], -1)
        return torch.from_numpy(np.concatenate([onehot, rest], -1)).float()

    def unpack(self, recorded: torch.Tensor) -> PolicyTargets:
        """The :class:`PolicyTargets` of recorded targets (..., J + 3)."""
        j = self.scenario.num_sensors
        return PolicyTargets(probs=recorded[..., :j], speed_u=recorded[..., j],
                             heading=recorded[..., j + 1], heading_weight=recorded[..., j + 2])


class FlightGuide(Guide):
    """The matching flight as the teacher (``ppo.guide_teacher = flight``, issue 22): the
    sensor the slot's max-weight assignment gives the UAV (the observation's ``assigned``
    mark) and a flight toward the reference sensor by a :class:`FlightRule` that never passes
    it (:class:`rl.heuristics.Matching`); ``rule = None`` (``flight-auto``) takes the best of
    ``TEACHER_RULES`` on episodes of its own stream, never the evaluation's."""

    def __init__(self, scenario: Scenario, relative_heading: bool, rule: FlightRule | None,
                 arrive: bool, motion_weight: float = 1.0, weight: str = DEFAULT_WEIGHT,
                 residual: bool = False) -> None:
        self.sol = self.value = self.solution_dir = None
        self.weight = weight  # the assignment's (heuristics.matching_weight)
        self.scenario, self.relative_heading, self.polling = scenario, relative_heading, "matching"
        self.motion_weight, self.arrive, self._rule = motion_weight, arrive, rule
        self.residual = residual  # speed = teacher: the raw speed 0 flies the rule itself

    @property
    def rule(self) -> FlightRule:
        """The teacher's flight (searched once, on first use, for ``flight-auto``)."""
        if self._rule is None:
            self._rule = best_flight_rule(self.scenario, AUTO_EPISODES, self.scenario.seed,
                                          weight=self.weight)
        return self._rule

    @torch.no_grad()
    def targets(self, obs: torch.Tensor, sensor: torch.Tensor | None = None) -> PolicyTargets:
        """The flight's action at observations (..., J F + C), its continuous part given the
        reference ``sensor`` (...,) (default: the assignment's): toward that sensor at the
        rule's fraction (``speed = arrive`` caps it at the sensor itself; ``free`` needs the
        cap in the target, min(fraction, dist / (slot v_max)))."""
        sc = self.scenario
        rows, _ = split_sensor_observation(obs, sc.num_sensors)
        probs = rows[..., _ASSIGNED].double()
        if sensor is None:
            sensor = probs.argmax(-1)
        idx = sensor[..., None, None].expand(*sensor.shape, 1, rows.shape[-1])
        chosen = rows.gather(-2, idx).squeeze(-2).double()
        dist_m = chosen[..., _DIST] * sc.area
        frac = self.rule.fraction(dist_m)
        if not self.arrive:
            frac = torch.minimum(frac, dist_m / (sc.slot * sc.v_max))
        clipped = frac.clamp(*SPEED_FRACTION_RANGE)
        speed_u = torch.zeros_like(frac) if self.residual else torch.logit(clipped)
        return PolicyTargets(probs=probs.float(), speed_u=speed_u.float(),
                             heading=torch.atan2(chosen[..., _DY], chosen[..., _DX]).float(),
                             heading_weight=frac.float())

    def controller(self):
        """The matching heuristic flying the teacher's rule."""
        return self.rule.controller(self.weight)

    def value_potential(self, core: SwarmCore) -> np.ndarray:
        """Refused: a hand rule has no value function to shape with (guide part 'value' needs
        an equilibrium teacher)."""
        raise RuntimeError("the flight teacher has no value function (guide part 'value')")


def best_flight_rule(scenario: Scenario, episodes: int, seed: int,
                     rules: tuple[FlightRule, ...] = TEACHER_RULES,
                     weight: str = DEFAULT_WEIGHT) -> FlightRule:
    """The rule of ``rules`` whose matching flight (scored by ``weight``) has the lowest
    average AoI on ``episodes`` episodes of its own stream (the same episodes for every rule:
    common random numbers; the stream is none of the trainer's or the evaluation's)."""
    env_ss = np.random.SeedSequence([seed, 22, 1])
    core = SwarmCore(scenario, episodes)
    scores = [run_episodes(rule.controller(weight), core, np.random.default_rng(env_ss),
                           np.random.default_rng(0))[0].mean(axis=1).sum() for rule in rules]
    return rules[int(np.argmin(scores))]


def anneal(coef: float, anneal_episodes: int, episodes_done: int) -> float:
    """β(e) = coef · max(0, 1 − e / anneal_episodes); constant when anneal_episodes = 0."""
    if anneal_episodes == 0:
        return coef
    return coef * max(0.0, 1.0 - episodes_done / anneal_episodes)


def load_guide(cfg: Any, scenario: Scenario, weight: str = DEFAULT_WEIGHT) -> Guide | None:
    """The guide of a PPO config (None when ``ppo.guide = none``), its assignment scored by
    ``weight`` (the learner's); a missing, corrupt or mismatched solution is a one-line
    error."""
    parts = guide_parts(cfg.guide)
    if not parts:
        return None
    if cfg.guide_teacher not in EQUILIBRIUM_TEACHERS:
        check_imitable(cfg, f"ppo.guide_teacher = {cfg.guide_teacher!r}",
                       "polls the matching assignment's sensor")
        rule = teacher_rule(cfg) if cfg.guide_teacher == "flight" else None
        return FlightGuide(replace(scenario), cfg.heading == "relative", rule,
                           cfg.speed in ("arrive", "teacher"), cfg.guide_motion_weight,
                           weight, residual=cfg.speed == "teacher")
    folder = Path(cfg.guide_solution)
    if folder.name == SOLUTION_FILE:
        folder = folder.parent
    guide_class = LookaheadGuide if cfg.guide_teacher == "mfg-lookahead" else Guide
    where = f"ppo.guide_solution {str(folder)!r}"
    sol = load_solution(folder)
    check_matches(sol, SwarmCore(scenario, 1), label=where)
    check_solved_for(folder, scenario, where)
    polling = solved_polling(folder, where)
    if polls_assignment(polling):
        others = " or ".join(repr(m) for m in POLLING_MODELS if not polls_assignment(m))
        check_imitable(cfg, where, f"was solved with solver.polling = {polling!r} (the"
                       " controller polls the assignment's sensor)", ", or guide with a"
                       f" solver.polling = {others} solution")
    value = read_value(folder, sol, where)
    guide = guide_class(sol, value, replace(scenario), cfg.heading == "relative", folder,
                        polling, cfg.guide_motion_weight, weight)
    guide.residual_heading = cfg.heading in TEACHER_HEADINGS  # its zero flies the teacher
    guide.residual_speed = cfg.speed == "teacher"
    guide.horizon = cfg.guide_lookahead_horizon
    return guide


def polls_assignment(model: str) -> bool:
    """Whether the controller of polling model ``model`` polls the finite swarm's assignment
    (the learner then sees its choice only through the ``assigned`` feature)."""
    from rl.mfg_policy import ASSIGNMENT_RULE, polling_rule

    return polling_rule(model, None) == ASSIGNMENT_RULE


def solved_polling(folder: Path, where: str) -> str:
    """The polling model (``solver.polling``) the folder's solution was solved with."""
    _, sections = solved_config(folder, f"{where} has no config.toml (name a solve-mfg"
                                        " results folder)")
    return sections["solver"].polling


def check_imitable(cfg: Any, where: str, what: str, alternative: str = "") -> None:
    """A teacher that polls the assignment's sensor (``where`` ``what``), which the learner
    sees only through the ``assigned`` feature: refuse it, naming both settings, when
    ``ppo.assignment`` hides that feature (``alternative``: another way out to name)."""
    if "assigned" not in assignment_groups(cfg.assignment):
        raise UserInputError(f"{where} {what}, but ppo.assignment = {cfg.assignment!r} hides"
                             " the assignment from the learner, which cannot imitate it: set"
                             f" ppo.assignment to include 'assigned'{alternative}")
