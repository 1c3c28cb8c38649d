"""The mean-field equilibrium as a controller in the simulator (docs/model.md §5).

Each UAV flies the equilibrium feedback v*(x, t) of a ``solve-mfg`` solution, interpolated
bilinearly between cell centres at its own position, and polls by one of three rules:

- ``polling="sample"``: sensor j with probability π_j ∝ A_j p_link(|x − y_j|), A the realised
  ages the simulator holds, x the UAV's position at the slot's start;
- ``polling="max"``: the τ → 0 limit, the max-weight choice argmax_j A_j p_link(|x − y_j|);
- ``polling="matching"``: the finite swarm's max-weight assignment on the realised ages
  (:func:`rl.heuristics.matching_schedule`, scored by ``weight``, one of
  :data:`rl.indices.WEIGHTS`: ``heuristics.matching_weight``), the controller of a solution
  solved with ``solver.polling = "matching"`` (docs/model.md §4b), whose gains are that
  assignment's. On a swarm of more than ``heuristics.sparse_pairs`` UAV-sensor pairs it runs
  as the heuristic's does, on neighbour lists within the link radius of
  ``heuristics.link_tolerance`` and an auction (rl/sparse_assignment.py), so a UAV's cost per
  slot depends on the sensors within its radius, not on J (docs/performance.md, section (h));
- ``polling="expected"``: the PDE's own continuum rule, sensor j with probability
  π_j ∝ a_j(t_k) p_link(|x̂ − y_j|), where a(t_k) are the *solution's* expected ages at the slot's
  start and x̂ = reflect(x + v Δt) is the deterministic part of where the UAV polls from (the
  simulator moves first, then polls). The polls then depend on the ages only through the
  deterministic a(t), as in the PDE, which is what the AoI consistency check
  (:func:`compare.evaluation.consistency.aoi_gap_vs_swarm_size`) needs. The solution file does
  not record
  the solver's polling temperature τ: pass ``temperature`` (the weights become
  (a_j p_link)^(1/τ), docs/model.md §4), 1 by default.

The motion is one of :data:`rl.mfg_motion.MOTION_RULES`: ``feedback`` (v*, the default) or
``lookahead`` (with ``polling="matching"``: a one-slot lookahead of the HJB's step on the
realised gain of the assigned sensor, :class:`rl.mfg_motion.Lookahead`, which needs the
solution's value u: :func:`with_value`). It then runs like any other :class:`rl.policy.Policy`.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from mfg.grid import bilinear
from mfg.polling_models import POLLING_MODELS, polling_model
from mfg.runs.config import UserInputError
from mfg.solution_file import SavedSolution, check_matches, read_value
from mfg.solver_config import SolverConfig
from mfg.system.scenario import Scenario
from rl.core import SwarmCore, reflect
from rl.evaluate import run_episodes
from rl.heuristics import HeuristicConfig, matching_schedule
from rl.indices import DEFAULT_WEIGHT, make_weight
from rl.mfg_motion import (
    AUTO_EPISODES,
    DEFAULT_LOOKAHEAD,
    HORIZON_CHOICES,
    Lookahead,
    check_motion,
)

__all__ = ["ASSIGNMENT_RULE", "CONTROLLER_KEYS", "POLLING_RULES", "MFGPolicy", "controller_pairs",
           "pick_horizon", "polling_rule", "solved_controller", "with_value"]

# the simulator's polling rules (the module docstring); a polling model's entry names those
# that fly its solutions (mfg.polling_models.PollingModel.rules)
POLLING_RULES = ("sample", "max", "expected", "matching")
# the [heuristics] keys the controller's matching rule reads: its weight and its sparse path
CONTROLLER_KEYS = frozenset({"heuristics.matching_weight", "heuristics.link_tolerance",
                             "heuristics.sparse_pairs"})
HEURISTICS = HeuristicConfig()  # the matching rule's sparse-path defaults are the heuristic's
ASSIGNMENT_RULE = "matching"  # the rule that polls the finite swarm's assignment


def polling_rule(model: str, rule: str | None) -> str:
    """The simulator's polling rule for a solution solved with polling model ``model``: the
    model's first rule when ``rule`` is None; a rule of another model is refused, naming
    both (the PDE's gains and prediction are those of its own model)."""
    rules = polling_model(model).rules
    if rule is None:
        return rules[0]
    if rule not in rules:
        others = [m.name for m in POLLING_MODELS.values() if rule in m.rules]
        other = " or ".join(others) or "no"
        resolve = f", or solve again with --set solver.polling={others[0]}" if others else ""
        raise UserInputError(f"--polling {rule} flies the {other} polling model, but the"
                             f" solution was solved with solver.polling = {model!r}: use"
                             f" --polling {' or '.join(rules)}{resolve}")
    return rule


def solved_controller(solution: SavedSolution, solver: SolverConfig,
                      weight: str = DEFAULT_WEIGHT) -> MFGPolicy:
    """The MFG controller of a solution solved with ``solver`` (its ``SolverConfig``): v* and
    its own polling model's rule (the matching model's assignment scored by ``weight``, or the
    continuum rule at the solver's ``polling_temperature``), as every command that flies a
    solution unasked does."""
    return MFGPolicy(solution, polling=polling_rule(solver.polling, None),
                     temperature=solver.polling_temperature, weight=weight)


def with_value(folder: str | Path, sol: SavedSolution) -> SavedSolution:
    """``sol`` (read from ``folder`` by :func:`mfg.solution_file.load_solution`) with its value
    u, which the lookahead motion needs."""
    where = f"solution file {str(folder)!r}"
    return replace(sol, u=read_value(folder, sol, where))


def controller_pairs(polling: str, scenario: Scenario, link_tolerance: float,
                     sparse_pairs: int) -> int:
    """The UAV-sensor pairs per UAV that a slot of the controller with polling rule
    ``polling`` works on (the memory check's): the matching rule's neighbour lists on a large
    swarm (rl/sparse_assignment.py), otherwise every sensor."""
    from rl.sparse_assignment import pairs_per_uav

    if polling != ASSIGNMENT_RULE:
        return scenario.num_sensors
    return pairs_per_uav(scenario, link_tolerance, sparse_pairs)


class MFGPolicy:
    """Equilibrium feedback v*(x, t) plus a polling rule (module docstring)."""

    name = "mfg"

    def __init__(self, solution: SavedSolution, polling: str = "sample",
                 temperature: float = 1.0, motion: str = "feedback",
                 lookahead: Lookahead = DEFAULT_LOOKAHEAD, weight: str = DEFAULT_WEIGHT,
                 link_tolerance: float = HEURISTICS.link_tolerance,
                 sparse_pairs: int = HEURISTICS.sparse_pairs) -> None:
        if check_motion(motion) == "lookahead" and polling != ASSIGNMENT_RULE:
            raise UserInputError(f"motion = 'lookahead' flies toward the assignment's sensor:"
                                 f" it needs polling = {ASSIGNMENT_RULE!r}, got {polling!r}")
        if polling not in POLLING_RULES:
            raise UserInputError(f"polling = {polling!r} is not allowed: expected"
                                 f" {', '.join(POLLING_RULES)}")
        if not 0.05 <= temperature <= 100.0:  # SolverConfig.polling_temperature's range
            raise UserInputError(f"temperature = {temperature!r} is out of range: allowed"
                                 " [0.05, 100]")
        if motion == "lookahead" and solution.u is None:
            raise UserInputError("motion = 'lookahead' needs the solution's value u (read it"
                                 " with rl.mfg_policy.with_value)")
        self.sol, self.polling, self.temperature = solution, polling, temperature
        self.motion, self.lookahead = motion, lookahead
        self.weight = make_weight(weight)  # the matching rule's score
        # the matching rule's path, as the matching heuristic's (heuristics.link_tolerance,
        # heuristics.sparse_pairs): neighbour lists and an auction on large swarms
        self.link_tolerance, self.sparse_pairs = link_tolerance, sparse_pairs
        self.sparse = None  # the reset's SparseMatcher on a large swarm

    def reset(self, core: SwarmCore, rng: np.random.Generator) -> None:
        """Check that the solution fits this core's scenario, keep the policy's generator and,
        for the matching rule on a large swarm, build its neighbour lists."""
        from rl.sparse_assignment import sparse_matcher  # scipy's k-d tree: loaded when used

        check_matches(self.sol, core)
        self.rng = rng
        self.weight.reset(core)
        self.sparse = (sparse_matcher(core, self.weight.name, self.link_tolerance,
                                      self.sparse_pairs)
                       if self.polling == ASSIGNMENT_RULE else None)

    def pairs_per_uav(self, scenario: Scenario) -> int:
        """The UAV-sensor pairs per UAV that a slot works on (the memory check's)."""
        return controller_pairs(self.polling, scenario, self.link_tolerance, self.sparse_pairs)

    def _step_index(self, core: SwarmCore) -> int:
        """The PDE step at the slot's start (the PDE may take several steps per slot)."""
        per_slot = self.sol.vx.shape[0] // core.scenario.episode_slots
        return min(core.state.t * per_slot, self.sol.vx.shape[0] - 1)

    def velocity(self, core: SwarmCore) -> tuple[np.ndarray, np.ndarray]:
        """Heading and speed (capped at v_max) of the equilibrium feedback v*(x, t) at each UAV's
        position (bilinear in space, this slot's PDE step)."""
        k = self._step_index(core)
        pos = core.state.pos
        vx = bilinear(self.sol.vx[k], self.sol.x, pos)
        vy = bilinear(self.sol.vy[k], self.sol.x, pos)
        return np.arctan2(vy, vx), np.minimum(np.hypot(vx, vy), core.scenario.v_max)

    def _expected_weights(self, core: SwarmCore, heading: np.ndarray, speed: np.ndarray
                          ) -> np.ndarray:
        """(B, I, J) weights (a_j(t_k) p_link(|x̂ − y_j|))^(1/τ), x̂ where the UAV will poll from
        but for the position noise."""
        step = speed * core.scenario.slot
        ahead = core.state.pos + np.stack([step * np.cos(heading), step * np.sin(heading)], -1)
        ahead = reflect(ahead, core.scenario.area)
        p = core.p_link(np.linalg.norm(ahead[:, :, None, :] - core.sensors[None, None], axis=-1))
        w = p * self.sol.aoi[self._step_index(core)]
        return w if self.temperature == 1.0 else w ** (1.0 / self.temperature)

    def assignment(self, core: SwarmCore) -> np.ndarray:
        """(B, I) the matching rule's sensors: the dense assignment on every pair, or on a
        large swarm the auction on each UAV's neighbour list (rl/sparse_assignment.py), whose
        cost per UAV depends on the sensors in its link radius, not on J."""
        if self.sparse is not None:
            return self.sparse.schedule(core)
        p = core.p_link(core.distances())
        return matching_schedule(self.weight.score(core, p), p)

    def act(self, core: SwarmCore) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Fly v* and poll by the chosen rule: ``max`` the largest weight, otherwise a sensor
        drawn in proportion to its weight (realised ages, or ``expected``: the PDE's expected
        ages from where the UAV will poll)."""
        heading, speed = self.velocity(core)
        if self.polling == ASSIGNMENT_RULE:
            sensor = self.assignment(core)
            if self.motion == "lookahead":
                heading, speed = self.lookahead.velocity(core, self.sol, sensor,
                                                         (heading, speed))
            return heading, speed, sensor
        if self.polling == "expected":
            w = self._expected_weights(core, heading, speed)
        else:
            diff = core.state.pos[:, :, None, :] - core.sensors[None, None]
            w = core.p_link(np.linalg.norm(diff, axis=-1)) * core.state.aoi[:, None, :]
        if self.polling == "max":
            return heading, speed, w.argmax(axis=-1)
        cdf = np.cumsum(w, axis=-1)
        u = self.rng.random(cdf.shape[:-1] + (1,)) * cdf[..., -1:]
        sensor = np.minimum((cdf < u).sum(axis=-1), core.num_sensors - 1)
        return heading, speed, sensor


def pick_horizon(sol: SavedSolution, scenario: Scenario, seed: int,
                 choices: tuple[int, ...] = HORIZON_CHOICES,
                 episodes: int = AUTO_EPISODES) -> int:
    """The horizon of ``choices`` whose lookahead has the lowest average AoI on ``episodes``
    episodes of its own stream (the same episodes for every choice; none of an evaluation's:
    the stream of ``SeedSequence([seed, 21, 3])``). ``sol`` must hold its value u."""
    env_ss = np.random.SeedSequence([seed, 21, 3])
    core = SwarmCore(scenario, episodes)
    scores = []
    for horizon in choices:
        policy = MFGPolicy(sol, polling=ASSIGNMENT_RULE, motion="lookahead",
                           lookahead=Lookahead(horizon=horizon))
        cost, _ = run_episodes(policy, core, np.random.default_rng(env_ss),
                               np.random.default_rng(0))
        scores.append(float(cost.mean()))
    return choices[int(np.argmin(scores))]
