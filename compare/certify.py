"""ε-Nash certificates of the mean-field equilibrium for finite swarms (issue 15).

The PDE's exploitability is exact for the continuum. For I real UAVs flying the equilibrium
(the feedback v* with its polling rule, :class:`rl.mfg_policy.MFGPolicy`) in the
simulator, the question is how much one UAV gains by deviating. For each swarm size I and
sensor layout of the grid this module

1. solves the scenario's mean-field equilibrium (or takes the given solution when it is the
   same scenario);
2. freezes UAVs 1 … I − 1 on the MFG controller and lets UAV 0 deviate, with
   - every hand-designed deviation of :data:`DEVIATIONS`; the best of them (the largest gain in
     the deviator's own cost on ``select_episodes`` episodes of another seed, so that picking
     it does not bias its evaluation) is a lower bound on the best response's gain;
   - the best response trained with the project's learner (:class:`DeviationTrainer`: MF-HPPO's
     network and PPO update for one UAV; the others' actions come from the MFG controller at
     every step), ``seeds`` training seeds of ``train_episodes`` episodes each;
3. evaluates each deviation on the same ``eval_episodes`` common-random-number episodes as the
   undeviated swarm (the environment's draws, and the MFG UAVs' own polling draws, do not depend
   on what UAV 0 does) and reports its **gain**, undeviated minus deviated, with a paired 95%
   CI, in the swarm's cost (the average AoI) and in the deviator's **own cost**: the MFG's
   running cost of one UAV (docs/model.md §4, ℓ = (ε/2)|v|² − (age its polls remove)/J per
   second) realised in the simulator, per slot (ε/2)|v_0|² Δt − r_0 / J with r_0 the age UAV 0's
   delivery removed when it alone delivered that sensor (what the difference reward counts),
   averaged over the episode's slots;
4. fits the slope of the best deviation's own-cost gain against I on log-log axes, with its 95%
   CI (theory: ε = O(1/√I), slope −1/2, under the standard assumptions).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Protocol

import numpy as np
import torch

from mfg.runs.config import UserInputError, Validated, setting
from mfg.solver_config import SolverConfig
from mfg.system.scenario import LAYOUTS, Scenario
from rl.core import SwarmCore
from rl.distributions import to_env_action
from rl.evaluate import episode_rngs, mean_ci95
from rl.heuristics import myopic_flight
from rl.methods import make_heuristic
from rl.mfg_policy import MFGPolicy, Solution
from rl.mfhppo import PPOTrainer, build_network
from rl.observation import observe
from rl.sensor_obs import difference_reward
from rl.train_config import PPOConfig

# Stream tags: the deviator's own randomness, the frozen swarm's polls while training, and the
# episodes on which the best hand-designed deviation is chosen.
DEVIATOR_TAG, TRAINING_FIELD_TAG, SELECTION_TAG = 1501, 1502, 1503


def _int_list(name: str, text: str, lo: int, hi: int) -> tuple[int, ...]:
    try:
        values = tuple(int(v, 10) for v in text.split(","))
    except ValueError:
        raise UserInputError(f"certify.{name} = {text!r} is not a comma-separated list of"
                             " integers") from None
    bad = [v for v in values if not lo <= v <= hi]
    if bad or len(set(values)) != len(values):
        raise UserInputError(f"certify.{name} = {text!r} is out of range: allowed distinct"
                             f" integers in [{lo}, {hi}]")
    return tuple(sorted(values))


# Where a user reads what these settings do and what they gave (the committed page).
CERTIFY_SOURCE = "ours (docs/reports/certify.md)"

@dataclass(frozen=True)
class CertifyConfig(Validated):
    """The ``[certify]`` table of ``mfaoi-compare certify``."""

    sizes: str = setting("5,10,30,100,300", "Swarm sizes I, comma-separated, each in [1,"
                         " 100000].", source=CERTIFY_SOURCE)
    layouts: str = setting("uniform,normal", "Sensor layouts, comma-separated (of the"
                           " scenario's layouts; 'file' is not allowed).", source=CERTIFY_SOURCE)
    deviations: str = setting("hover,myopic,mfg-max,mfg-aware,greedy", "Hand-designed"
                              " deviations of UAV 0, comma-separated (compare/certify.py"
                              " DEVIATIONS).", source=CERTIFY_SOURCE)
    train_episodes: int = setting(400, "Training episodes of the learned best response per"
                                  " seed and cell; 0 = the hand-designed deviations only.",
                                  lo=0, hi=10**7, source=CERTIFY_SOURCE)
    learn_max_uavs: int = setting(100000, "Train the learned best response only for swarm sizes"
                                  " up to this (above it, the hand-designed deviations only:"
                                  " training cost grows with I).", lo=0, hi=100000,
                                  source=CERTIFY_SOURCE)
    seeds: int = setting(1, "Training seeds of the learned best response per cell (seed, seed"
                         " + 1, ...).", lo=1, hi=100, source=CERTIFY_SOURCE)
    eval_episodes: int = setting(100, "Common-random-number evaluation episodes per"
                                 " deviation.", lo=2, hi=10**6, source=CERTIFY_SOURCE)
    select_episodes: int = setting(50, "Episodes (of another seed) on which the best"
                                   " hand-designed deviation is chosen.", lo=2, hi=10**6,
                                   source=CERTIFY_SOURCE)

    def check(self) -> None:
        """Every list parses and names only what exists (one-line errors)."""
        self.swarm_sizes()
        self.layout_list()
        self.deviation_list()

    def swarm_sizes(self) -> tuple[int, ...]:
        """The swarm sizes I, sorted."""
        return _int_list("sizes", self.sizes, 1, 100000)

    def layout_list(self) -> tuple[str, ...]:
        """The sensor layouts, in the given order."""
        names = tuple(v.strip() for v in self.layouts.split(","))
        allowed = [v for v in LAYOUTS if v != "file"]
        if any(v not in allowed for v in names) or len(set(names)) != len(names):
            raise UserInputError(f"certify.layouts = {self.layouts!r} is not allowed: expected"
                                 f" distinct names of {', '.join(allowed)}")
        return names

    def deviation_list(self) -> tuple[str, ...]:
        """The hand-designed deviations, in the given order."""
        names = tuple(v.strip() for v in self.deviations.split(","))
        if any(v not in DEVIATIONS for v in names) or len(set(names)) != len(names):
            raise UserInputError(f"certify.deviations = {self.deviations!r} is not allowed:"
                                 f" expected distinct names of {', '.join(DEVIATIONS)}")
        return names


def check_learner(cfg: PPOConfig) -> None:
    """The best-response learner is MF-HPPO's sensor-centric network for one UAV, without the
    options that need the whole swarm's policy (announce rounds, myopic speed, shaping, a
    guide)."""
    for name, ok in (("arch", cfg.arch == "sensor"), ("announce_rounds", not cfg.announce_rounds),
                     ("speed", cfg.speed == "free"), ("shaping", not cfg.shaping),
                     ("guide", cfg.guide == "none")):
        if not ok:
            raise UserInputError(f"ppo.{name} = {getattr(cfg, name)!r} is not available for"
                                 " the deviating UAV's best response (it learns alone against"
                                 " the frozen MFG swarm): keep the default")


# ----- deviations of UAV 0 ---------------------------------------------------------------
Action = tuple[np.ndarray, np.ndarray, np.ndarray]  # heading, speed, sensor; (B,) each


class Deviation(Protocol):
    """UAV 0's controller while the others fly the MFG policy; ``act`` sees the MFG's action
    for the whole swarm this slot, (B, I) each, and returns UAV 0's (B,) each."""

    name: str

    def reset(self, core: SwarmCore, rng: np.random.Generator) -> None:
        """Start of an episode batch, with UAV 0's own random stream."""

    def act(self, core: SwarmCore, field: Action) -> Action:
        """UAV 0's action for this slot, (B,) each."""


class FieldMotion:
    """Flies v* as the equilibrium does, polls by ``rule``: 'mfg' the MFG's own draw (no
    deviation: the gain is 0 exactly), 'max' the max-weight sensor argmax_j A_j p_0j, 'aware'
    the max-weight sensor discounted by the chance that one of the other UAVs delivers it,
    A_j p_0j Π_{k≥1} (1 − c π_kj p_kj) with π_kj ∝ A_j p_kj their polling rule (a deviation
    that knows how the equilibrium polls)."""

    def __init__(self, rule: str) -> None:
        self.rule, self.name = rule, {"mfg": "mfg", "max": "mfg-max", "aware": "mfg-aware"}[rule]

    def reset(self, core: SwarmCore, rng: np.random.Generator) -> None:
        """Start of an episode batch."""
        pass

    def act(self, core: SwarmCore, field: Action) -> Action:
        """UAV 0's action for this slot, (B,) each."""
        heading, speed, sensor = (a[:, 0] for a in field)
        if self.rule == "mfg":
            return heading, speed, sensor
        link = core.p_link(core.distances())  # (B, I, J)
        age = core.state.aoi  # (B, J)
        weight = age * link[:, 0]
        if self.rule == "aware" and core.num_uavs > 1:
            others = link[:, 1:] * age[:, None, :]
            pi = others / np.maximum(others.sum(-1, keepdims=True), 1e-300)
            hit = np.minimum(core.scenario.poll_capacity * pi * link[:, 1:], 1.0 - 1e-12)
            weight = weight * np.exp(np.log1p(-hit).sum(axis=1))
        return heading, speed, weight.argmax(axis=-1)


class FieldPolling:
    """A motion-only deviation: UAV 0 polls by the MFG's own draw (the polling rule the mean
    field fixes) but moves otherwise: 'hover' (speed 0) or 'myopic' (toward the drawn sensor at
    greedy's myopic best speed, :func:`rl.heuristics.myopic_flight`). In the MFG the control is
    the velocity only, so these are the deviations its Nash property speaks of."""

    def __init__(self, motion: str) -> None:
        self.motion, self.name = motion, motion

    def reset(self, core: SwarmCore, rng: np.random.Generator) -> None:
        """Start of an episode batch."""
        pass

    def act(self, core: SwarmCore, field: Action) -> Action:
        """UAV 0's action for this slot, (B,) each."""
        heading, speed, sensor = (a[:, 0] for a in field)
        if self.motion == "hover":
            return heading, np.zeros_like(speed), sensor
        head, spd = myopic_flight(core, field[2])
        return head[:, 0], spd[:, 0], sensor


class HeuristicDeviation:
    """UAV 0 acts as the named heuristic would for it (computed for the whole swarm's state;
    UAV 0 comes first in greedy's sequential schedule, so it takes its own best sensor)."""

    def __init__(self, name: str) -> None:
        self.name, self.policy = name, make_heuristic(name)

    def reset(self, core: SwarmCore, rng: np.random.Generator) -> None:
        """Start of an episode batch."""
        self.policy.reset(core, rng)

    def act(self, core: SwarmCore, field: Action) -> Action:
        """UAV 0's action for this slot, (B,) each."""
        return tuple(a[:, 0] for a in self.policy.act(core))


DEVIATIONS = {
    "mfg": lambda: FieldMotion("mfg"),
    "hover": lambda: FieldPolling("hover"),
    "myopic": lambda: FieldPolling("myopic"),
    "mfg-max": lambda: FieldMotion("max"),
    "mfg-aware": lambda: FieldMotion("aware"),
    **{name: (lambda n=name: HeuristicDeviation(n))
       for name in ("greedy", "namas", "circular", "rstd")},
}
# The deviations that keep the MFG's polling rule and change the motion only (the MFG's game).
MOTION_ONLY = ("mfg", "hover", "myopic")


def deviator_action(core: SwarmCore, u: torch.Tensor, sensor: torch.Tensor,
                    cfg: PPOConfig) -> Action:
    """UAV 0's raw network output u (B, 2) and sensor (B,) -> heading, speed, sensor (B,), as
    :func:`rl.mfhppo.env_action` maps a swarm's (relative heading: from the sensor's
    bearing)."""
    angle, speed = to_env_action(u.double(), core.scenario.v_max)
    angle, sensor_np = angle.numpy(), sensor.numpy()
    if cfg.heading == "relative":
        delta = core.sensors[sensor_np] - core.state.pos[:, 0]
        angle = angle + np.arctan2(delta[:, 1], delta[:, 0])
    return angle, speed.numpy(), sensor_np


class LearnedDeviation:
    """The trained best response acting for UAV 0 (its LSTM state kept between slots)."""

    def __init__(self, net: torch.nn.Module, cfg: PPOConfig, name: str = "learned") -> None:
        self.net, self.cfg, self.name = net, cfg, name
        self._gen = torch.Generator()
        self._state = None

    def reset(self, core: SwarmCore, rng: np.random.Generator) -> None:
        """Start of an episode batch."""
        self._state = self.net.initial_state(core.batch_size)
        self._gen.manual_seed(int(rng.integers(0, 2**62)))

    @torch.no_grad()
    def act(self, core: SwarmCore, field: Action) -> Action:
        """UAV 0's action for this slot, (B,) each."""
        dist, _, self._state = self.net(observe(core, self.cfg)[:, :1], self._state)
        u, sensor = (dist.mode() if self.cfg.deterministic_eval else dist.sample(self._gen))
        return deviator_action(core, u[0, 0], sensor[0, 0], self.cfg)


def with_deviation(field: Action, own: Action) -> Action:
    """The swarm's (B, I) action with UAV 0's replaced."""
    out = tuple(np.array(a, copy=True) for a in field)
    for whole, mine in zip(out, own, strict=True):
        whole[:, 0] = mine
    return out


def own_slot_cost(core: SwarmCore, removable: np.ndarray, speed0: np.ndarray,
                  sensor: np.ndarray, success: np.ndarray, motion_cost: float) -> np.ndarray:
    """(B,) UAV 0's running cost this slot: (ε/2)|v|² Δt − r_0 / J (module doc), s."""
    removed = difference_reward(removable, sensor, success, 1.0)[:, 0]
    v = np.clip(speed0, 0.0, core.scenario.v_max)
    return 0.5 * motion_cost * v * v * core.scenario.slot - removed / core.num_sensors


# ----- evaluation ------------------------------------------------------------------------
@dataclass
class DeviationResult:
    """Per-episode scores of one deviation (or of the undeviated swarm)."""

    name: str
    swarm: np.ndarray  # (K,) the swarm's average AoI, s
    own: np.ndarray  # (K,) UAV 0's own cost per slot, s


def run_deviation(sol: Solution, deviation: Deviation | None, scenario: Scenario,
                  episodes: int, seed: int, motion_cost: float,
                  batch_size: int = 50) -> DeviationResult:
    """UAVs 1 … I − 1 on the MFG controller, UAV 0 on ``deviation`` (None: the MFG's too),
    over ``episodes`` episodes of ``seed``. The environment's and the MFG UAVs' random numbers
    are those of :func:`rl.evaluate.evaluate` for this seed whatever UAV 0 does."""
    env_rng, field_rng = episode_rngs(seed)
    own_rng = np.random.default_rng(np.random.SeedSequence([seed, DEVIATOR_TAG]))
    field = MFGPolicy(sol, polling="sample")
    swarm, own = [], []
    left = episodes
    while left > 0:
        core = SwarmCore(scenario, min(batch_size, left))
        core.reset(env_rng)
        field.reset(core, field_rng)
        if deviation is not None:
            deviation.reset(core, own_rng)
        costs, mine = [], []
        done = False
        while not done:
            action = field.act(core)
            if deviation is not None:
                action = with_deviation(action, deviation.act(core, action))
            removable = core.residual_age()
            res = core.step(*action)
            costs.append(res.cost)
            mine.append(own_slot_cost(core, removable, action[1][:, 0], action[2],
                                      res.success, motion_cost))
            done = res.done
        swarm.append(np.mean(costs, axis=0))
        own.append(np.mean(mine, axis=0))
        left -= core.batch_size
    return DeviationResult(getattr(deviation, "name", "mfg"), np.concatenate(swarm),
                           np.concatenate(own))


def gain(base: DeviationResult, dev: DeviationResult) -> dict[str, float]:
    """Undeviated minus deviated, paired over the episodes, with 95% CIs (positive: the
    deviation pays)."""
    swarm, swarm_ci = mean_ci95(base.swarm - dev.swarm)
    own, own_ci = mean_ci95(base.own - dev.own)
    return {"swarm_gain": swarm, "swarm_gain_ci95": swarm_ci, "own_gain": own,
            "own_gain_ci95": own_ci, "swarm_aoi": float(dev.swarm.mean()),
            "own_cost": float(dev.own.mean())}


# ----- the best response, learned ----------------------------------------------------------
class DeviationTrainer(PPOTrainer):
    """MF-HPPO's network and PPO update for UAV 0 alone; UAVs 1 … I − 1 fly the MFG controller
    at every step. Its reward is minus its own cost, in the learner's units (× J / scale: the
    difference reward less the motion cost), so at I = 1 with ε = 0 it is the ordinary learner
    for one UAV, bit for bit."""

    def __init__(self, scenario: Scenario, cfg: PPOConfig, seed: int, solution: Solution,
                 motion_cost: float) -> None:
        check_learner(cfg)
        super().__init__(scenario, cfg, seed)
        self.field = MFGPolicy(solution, polling="sample")
        self.field_rng = np.random.default_rng(np.random.SeedSequence([seed,
                                                                       TRAINING_FIELD_TAG]))
        self.motion_cost = motion_cost

    def build_network(self, scenario: Scenario, cfg: PPOConfig) -> torch.nn.Module:
        """One UAV's network (the deviator's), not the swarm's."""
        return build_network(replace(scenario, num_uavs=1), cfg)

    @torch.no_grad()
    def collect(self):
        """One rollout of num_envs episodes: UAV 0 samples from the network, the others fly the
        MFG controller; UAV 0's reward is minus its own cost (class doc)."""
        from rl.buffer import Rollout

        core, net, sc, cfg = self.core, self.net, self.scenario, self.cfg
        steps, batch = sc.episode_slots, cfg.num_envs
        core.reset(self.env_rng)
        self.field.reset(core, self.field_rng)
        state = net.initial_state(batch)
        rec: dict[str, list[torch.Tensor]] = {k: [] for k in
                                               ("obs", "u", "sensor", "logp", "value", "h", "c")}
        costs = np.empty((steps, batch))
        rewards = np.empty((steps, 1, batch), dtype=np.float32)
        for t in range(steps):
            rec["h"].append(state[0])
            rec["c"].append(state[1])
            obs = observe(core, cfg)[:, :1]  # (1, 1, B, D): UAV 0's
            dist, value, state = net(obs, state)
            u, sensor = dist.sample(self.gen)
            field = self.field.act(core)
            action = with_deviation(field, deviator_action(core, u[0, 0], sensor[0, 0], cfg))
            removable = core.residual_age()
            res = core.step(*action)
            costs[t] = res.cost
            own = own_slot_cost(core, removable, action[1][:, 0], action[2], res.success,
                                self.motion_cost)
            rewards[t, 0] = -own * core.num_sensors / core.aoi_scale
            for k, v in (("obs", obs), ("u", u), ("sensor", sensor), ("logp",
                         dist.log_prob(u, sensor)), ("value", self._denormalise(value))):
                rec[k].append(v[0])
        starts = torch.zeros(steps, batch, dtype=torch.bool)
        starts[0] = True
        roll = Rollout(**{k: torch.stack(v) for k, v in rec.items()},
                       reward=torch.from_numpy(rewards), starts=starts, mask=None)
        return roll, costs

    def deviation(self, name: str = "learned") -> LearnedDeviation:
        """The trained best response as a :class:`Deviation`."""
        return LearnedDeviation(self.net, self.cfg, name)


# ----- one cell of the grid ------------------------------------------------------------------
def solve_equilibrium(scenario: Scenario, solver: SolverConfig) -> tuple[Solution, dict]:
    """The scenario's mean-field Nash equilibrium, in compare's :class:`Solution` form."""
    from mfg.nash import make_problem, solve_nash

    problem = make_problem(scenario, solver)
    sol = solve_nash(problem)
    out = Solution(x=problem.grid.centres_1d, y=problem.grid.centres_1d, t=problem.times,
                   m=sol.flow.m, vx=sol.vx, vy=sol.vy, aoi=sol.aoi,
                   sensors=problem.ages.sensors)
    return out, {"converged": sol.converged, "iterations": sol.iterations,
                 "exploitability": sol.exploitability,
                 "pde_average_aoi": sol.metrics.get("social_cost")}


def certify_cell(sol: Solution, scenario: Scenario, cfg: CertifyConfig, learner: PPOConfig,
                 motion_cost: float, progress=None) -> dict[str, Any]:
    """Every deviation of one (I, layout) cell against the undeviated swarm (module doc)."""
    import time

    seed, start = scenario.seed, time.perf_counter()
    say = progress or (lambda _msg: None)
    base = run_deviation(sol, None, scenario, cfg.eval_episodes, seed, motion_cost)
    select_seed = int(np.random.SeedSequence([seed, SELECTION_TAG]).generate_state(1)[0] >> 1)
    select_base = run_deviation(sol, None, scenario, cfg.select_episodes, select_seed,
                                motion_cost)
    hand: dict[str, dict] = {}
    for name in cfg.deviation_list():
        picked = run_deviation(sol, DEVIATIONS[name](), scenario, cfg.select_episodes,
                               select_seed, motion_cost)
        res = run_deviation(sol, DEVIATIONS[name](), scenario, cfg.eval_episodes, seed,
                            motion_cost)
        hand[name] = {**gain(base, res),
                      "selection_own_gain": float((select_base.own - picked.own).mean())}
        say(f"{name} own gain {hand[name]['own_gain']:+.4f}")
    best = max(hand, key=lambda n: hand[n]["selection_own_gain"]) if hand else None
    learned = []
    learn = cfg.train_episodes > 0 and scenario.num_uavs <= cfg.learn_max_uavs
    for k in range(cfg.seeds if learn else 0):
        t0 = time.perf_counter()
        trainer = DeviationTrainer(scenario, learner, seed + k, sol, motion_cost)
        rows = []
        while trainer.episodes_done < cfg.train_episodes:
            rows.append(trainer.iterate())
        res = run_deviation(sol, trainer.deviation(), scenario, cfg.eval_episodes, seed,
                            motion_cost)
        learned.append({**gain(base, res), "seed": seed + k,
                        "train_s": time.perf_counter() - t0,
                        "train_swarm_aoi_last": float(np.mean([r["avg_aoi"]
                                                               for r in rows[-5:]]))})
        say(f"learned (seed {seed + k}) own gain {learned[-1]['own_gain']:+.4f}")
    return {"num_uavs": scenario.num_uavs, "layout": scenario.layout,
            "undeviated_swarm_aoi": float(base.swarm.mean()),
            "undeviated_swarm_aoi_ci95": mean_ci95(base.swarm)[1],
            "undeviated_own_cost": float(base.own.mean()),
            "hand": hand, "best_hand": best, "learned": learned,
            "learned_mean": _pool(learned), "wall_s": time.perf_counter() - start}


def _pool(runs: list[dict]) -> dict[str, float] | None:
    """The mean over training seeds of the learned gains; its CI combines the seeds' paired
    CIs (independent seeds) when there is one seed per run, else the spread over seeds."""
    if not runs:
        return None
    out = {}
    for key in ("own_gain", "swarm_gain"):
        vals = np.array([r[key] for r in runs])
        if len(runs) == 1:
            out[key], out[key + "_ci95"] = float(vals[0]), runs[0][key + "_ci95"]
        else:
            out[key], out[key + "_ci95"] = mean_ci95(vals)
    return out


def best_motion_only(cell: dict[str, Any]) -> tuple[str, float, float] | None:
    """(name, own gain, CI) of the best motion-only hand-designed deviation (by its own gain
    on the selection episodes), or None when the cell has none."""
    names = [n for n in cell["hand"] if n in MOTION_ONLY]
    if not names:
        return None
    best = max(names, key=lambda n: cell["hand"][n]["selection_own_gain"])
    return best, cell["hand"][best]["own_gain"], cell["hand"][best]["own_gain_ci95"]


def best_deviation(cell: dict[str, Any]) -> tuple[str, float, float]:
    """(name, own gain, its CI) of the cell's best deviation found: the learned best response
    (pooled over seeds) or the best hand-designed one, whichever gains more."""
    options = []
    if cell["best_hand"] is not None:
        h = cell["hand"][cell["best_hand"]]
        options.append((cell["best_hand"], h["own_gain"], h["own_gain_ci95"]))
    if cell["learned_mean"] is not None:
        m = cell["learned_mean"]
        options.append(("learned", m["own_gain"], m["own_gain_ci95"]))
    return max(options, key=lambda o: o[1])


def fit_loglog(sizes: np.ndarray, gains: np.ndarray,
               ci95: np.ndarray | None = None) -> dict[str, float] | None:
    """Least-squares slope of log(gain) against log(I) with its 95% CI (Student t on n − 2
    degrees of freedom), over the gains resolved above 0 (gain > its CI half-width, when
    ``ci95`` is given; else gain > 0): a log of noise around 0 has no slope to fit. None with
    fewer than 3 such points."""
    keep = gains > (0.0 if ci95 is None else np.nan_to_num(np.asarray(ci95), nan=np.inf))
    x, y = np.log(sizes[keep]), np.log(gains[keep])
    n = len(x)
    if n < 3:
        return None
    from scipy import stats

    fit = stats.linregress(x, y)
    half = float(stats.t.ppf(0.975, n - 2) * fit.stderr)
    return {"slope": float(fit.slope), "slope_ci95": half, "intercept": float(fit.intercept),
            "points": int(n), "r2": float(fit.rvalue ** 2),
            "within_ci_of_minus_half": bool(abs(fit.slope + 0.5) <= half)}


def cell_scenario(base: Scenario, num_uavs: int, layout: str) -> Scenario:
    """The base scenario with the cell's swarm size and sensor layout."""
    return replace(base, num_uavs=num_uavs, layout=layout)


def summarise(cells: list[dict[str, Any]], layouts: tuple[str, ...]) -> dict[str, Any]:
    """Per layout: the best deviation's own and swarm gains over I and the log-log slopes."""
    out = {}
    for layout in layouts:
        rows = sorted((c for c in cells if c["layout"] == layout), key=lambda c: c["num_uavs"])
        sizes = np.array([c["num_uavs"] for c in rows], dtype=float)
        best = [best_deviation(c) for c in rows]
        own = np.array([b[1] for b in best])
        own_ci = np.array([b[2] for b in best])
        chosen = [(c["hand"][b[0]] if b[0] != "learned" else c["learned_mean"])
                  for c, b in zip(rows, best, strict=True)]
        swarm = np.array([g["swarm_gain"] for g in chosen])
        swarm_ci = np.array([g["swarm_gain_ci95"] for g in chosen])
        fits = {"best_own": fit_loglog(sizes, own, own_ci),
                "best_swarm": fit_loglog(sizes, swarm, swarm_ci)}
        motion = [best_motion_only(c) for c in rows]
        if motion and all(m is not None for m in motion):
            fits["motion_own"] = fit_loglog(sizes, np.array([m[1] for m in motion]),
                                            np.array([m[2] for m in motion]))
        learned = [c["learned_mean"] for c in rows]
        has = np.array([m is not None for m in learned], dtype=bool)
        if has.any():
            fits["learned_own"] = fit_loglog(
                sizes[has], np.array([m["own_gain"] for m in learned if m is not None]),
                np.array([m["own_gain_ci95"] for m in learned if m is not None]))
        out[layout] = {"sizes": sizes.astype(int).tolist(), "best": [b[0] for b in best],
                       "best_own_gain": own.tolist(),
                       "best_own_gain_ci95": [b[2] for b in best],
                       "best_swarm_gain": swarm.tolist(), "fits": fits,
                       "motion_only": motion}
    return out


def slope_text(fit: dict[str, float] | None) -> str:
    """A fit as 'slope ± CI (points, R²)' for the report page."""
    if fit is None:
        return "not fitted (fewer than 3 gains resolved above 0)"
    return (f"{fit['slope']:+.2f} ± {fit['slope_ci95']:.2f} ({fit['points']} points,"
            f" R² {fit['r2']:.2f})")


def ci_text(value: float, half: float, digits: int = 4) -> str:
    """Mean ± CI half-width as text (the mean alone when the CI is undefined)."""
    return f"{value:+.{digits}f} ± {half:.{digits}f}" if math.isfinite(half) else \
        f"{value:+.{digits}f}"
