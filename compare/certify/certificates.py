"""ε-Nash certificates of the mean-field equilibrium for finite swarms (issue 15).

The PDE's exploitability is exact for the continuum. For I real UAVs flying the equilibrium
(the feedback v* with its polling rule, :class:`rl.mfg_policy.MFGPolicy`) in the
simulator, the question is how much one UAV gains by deviating. For each swarm size I and
sensor layout of the grid this module

1. solves the scenario's mean-field equilibrium (or takes the given solution when it is the
   same scenario);
2. freezes UAVs 1 … I − 1 on the MFG controller (v* and the polling rule of the solution's
   polling model: the proportional draw, or the finite swarm's assignment for
   ``solver.polling = "matching"``) and lets UAV 0 deviate, with
   - every hand-designed deviation of :data:`DEVIATIONS` (:mod:`rl.deviation_game`;
     the polling deviations are the model's: against the assignment, the best reply to it);
     the best of them (the largest gain in the deviator's own cost on ``select_episodes``
     episodes of another seed, so that picking it does not bias its evaluation) is a lower
     bound on the best response's gain;
   - the best response trained with the project's learner (:class:`DeviationTrainer` of
     :mod:`rl.deviation_learner`: MF-HPPO's network and PPO update for one UAV; the
     others' actions come from the MFG controller at every step), ``seeds`` training seeds
     of ``train_episodes`` episodes each;
3. evaluates each deviation on the same ``eval_episodes`` common-random-number episodes as the
   undeviated swarm (the environment's draws, and the MFG UAVs' own polling draws, do not depend
   on what UAV 0 does) and reports its **gain**, undeviated minus deviated, with a paired 95%
   CI, in the swarm's cost (the average AoI) and in the deviator's **own cost**: the MFG's
   running cost of one UAV (docs/model.md §4, ℓ = (ε/2)|v|² − (age its polls remove)/J per
   second) realised in the simulator, per slot (ε/2)|v_0|² Δt − r_0 / J with r_0 the age UAV 0's
   delivery removed when it alone delivered that sensor (what the difference reward counts),
   averaged over the episode's slots;
4. fits the slope of the best deviation's own-cost gain against I on log-log axes, with its 95%
   CI (theory: ε = O(1/√I), slope −1/2, under the standard assumptions;
   :mod:`compare.certify.summary`).

Each deviation is one run of the run API (:func:`rl.run_api.run` of the MFG controller with a
:class:`rl.run_api.DeviationGame`), which plays the game (:func:`rl.deviation_game.play`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from compare.certify.summary import (  # noqa: F401  (re-exported: the certify API)
    _pool,
    best_deviation,
    best_motion_only,
    ci_text,
    fit_loglog,
    slope_text,
    summarise,
)
from compare.stats import mean_ci95
from mfg.polling_models import DEFAULT_POLLING, POLLING_MODELS, polling_model
from mfg.runs.config import UserInputError, Validated, from_mapping, setting, to_mapping
from mfg.solution_file import SavedSolution
from mfg.solver_config import SolverConfig
from mfg.system.scenario import LAYOUTS, Scenario
from rl.deviation_game import DEVIATIONS, NEEDS_RULE, DeviationResult
from rl.run_api import LEARNED, Budget, DeviationGame, Evaluation, Flight, Inputs, run
from rl.train_config import PPOConfig

# The stream tag of the episodes on which the best hand-designed deviation is chosen (1501:
# the deviator's own randomness, rl.deviation_game; 1502: the frozen swarm's polls while
# training, rl.deviation_learner).
SELECTION_TAG = 1503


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
    deviations: str = setting("auto", "Hand-designed deviations of UAV 0, comma-separated"
                              " (rl/deviation_game.py DEVIATIONS), or auto: the"
                              " solution's polling model's ("
                              + "; ".join(f"{m.name}: {m.deviations}"
                                          for m in POLLING_MODELS.values())
                              + ").", source=CERTIFY_SOURCE)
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
        self.deviation_list(None)  # the names; against which model is checked at run time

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

    def deviation_list(self, model: str | None) -> tuple[str, ...]:
        """The hand-designed deviations, in the given order, against a field of polling model
        ``model`` (solver.polling; None: the names only): ``auto`` is the model's default
        list; a deviation built on a polling rule the model's field does not fly is refused,
        naming both models."""
        entry = polling_model(DEFAULT_POLLING if model is None else model)
        text = entry.deviations if self.deviations == "auto" else self.deviations
        names = tuple(v.strip() for v in text.split(","))
        if any(v not in DEVIATIONS for v in names) or len(set(names)) != len(names):
            raise UserInputError(f"certify.deviations = {self.deviations!r} is not allowed:"
                                 f" expected auto or distinct names of {', '.join(DEVIATIONS)}")
        wrong = [v for v in names if model is not None and v in NEEDS_RULE
                 and NEEDS_RULE[v] not in entry.rules]
        if wrong:
            assumed = " or ".join(m.name for m in POLLING_MODELS.values()
                                  if NEEDS_RULE[wrong[0]] in m.rules)
            raise UserInputError(f"certify.deviations: {', '.join(wrong)} assumes the"
                                 f" {assumed} polling model, but the solution was solved with"
                                 f" solver.polling = {model!r}: use auto ({entry.deviations})")
        return names


# The named budgets of ``certify --budget NAME``: the [certify] settings a budget starts from,
# before --config and --set (which win). full: the defaults above; quick: a first run in
# about a minute on a 2-core machine (benchmarks/quick_forms.py), three swarm sizes on one
# layout, the hand-designed deviations only (no learned best response), 20 episodes each.
CERTIFY_BUDGETS = {
    "full": CertifyConfig(),
    "quick": CertifyConfig(sizes="5,10,30", layouts="uniform", train_episodes=0,
                           eval_episodes=20, select_episodes=10),
}


def budget_config(budget: str, table: dict[str, Any]) -> CertifyConfig:
    """The [certify] settings of a run: budget ``budget``'s, then ``table``'s keys."""
    return from_mapping(CertifyConfig, {**to_mapping(CERTIFY_BUDGETS[budget]), **table},
                        prefix="certify.")


# ----- evaluation ------------------------------------------------------------------------
def gain(base: DeviationResult, dev: DeviationResult) -> dict[str, float]:
    """Undeviated minus deviated, paired over the episodes, with 95% CIs (positive: the
    deviation pays)."""
    swarm, swarm_ci = mean_ci95(base.swarm - dev.swarm)
    own, own_ci = mean_ci95(base.own - dev.own)
    return {"swarm_gain": swarm, "swarm_gain_ci95": swarm_ci, "own_gain": own,
            "own_gain_ci95": own_ci, "swarm_aoi": float(dev.swarm.mean()),
            "own_cost": float(dev.own.mean())}


# ----- one cell of the grid ------------------------------------------------------------------
def solve_equilibrium(scenario: Scenario, solver: SolverConfig) -> tuple[SavedSolution, dict]:
    """The scenario's mean-field Nash equilibrium, in compare's :class:`SavedSolution` form."""
    from mfg.modes import saved_solution
    from mfg.nash import make_problem, solve_nash

    problem = make_problem(scenario, solver)
    sol = solve_nash(problem)
    return saved_solution(problem, sol), {"converged": sol.converged, "iterations": sol.iterations,
                 "exploitability": sol.exploitability,
                 "pde_average_aoi": sol.metrics.get("social_cost")}


def certify_cell(flight: Flight, scenario: Scenario, cfg: CertifyConfig, learner: PPOConfig,
                 progress=None) -> dict[str, Any]:
    """Every deviation of one (I, layout) cell against the undeviated swarm (module doc), the
    field the MFG controller of ``flight`` (its solution's polling model's rule, its motion
    cost ε), each deviation one run of the run API."""
    import time

    seed, start = scenario.seed, time.perf_counter()
    say = progress or (lambda _msg: None)
    model, motion_cost = flight.solver.polling, flight.solver.motion_cost

    def play(deviation: str | None, episodes: int, on_seed: int, train_seed: int | None = None
             ) -> tuple[DeviationResult, tuple[dict[str, Any], ...]]:
        game = DeviationGame(deviation, motion_cost, learner, train_seed)
        record = run("mfg", scenario, Budget(cfg.train_episodes, episodes), seed,
                     Evaluation(seed=on_seed, game=game), Inputs(flight=flight))
        assert record.game is not None
        return record.game, record.rows

    base = play(None, cfg.eval_episodes, seed)[0]
    select_seed = int(np.random.SeedSequence([seed, SELECTION_TAG]).generate_state(1)[0] >> 1)
    select_base = play(None, cfg.select_episodes, select_seed)[0]
    hand: dict[str, dict] = {}
    for name in cfg.deviation_list(model):
        picked = play(name, cfg.select_episodes, select_seed)[0]
        res = play(name, cfg.eval_episodes, seed)[0]
        hand[name] = {**gain(base, res),
                      "selection_own_gain": float((select_base.own - picked.own).mean())}
        say(f"{name} own gain {hand[name]['own_gain']:+.4f}")
    best = max(hand, key=lambda n: hand[n]["selection_own_gain"]) if hand else None
    learned = []
    learn = cfg.train_episodes > 0 and scenario.num_uavs <= cfg.learn_max_uavs
    for k in range(cfg.seeds if learn else 0):
        t0 = time.perf_counter()
        res, rows = play(LEARNED, cfg.eval_episodes, seed, train_seed=seed + k)
        learned.append({**gain(base, res), "seed": seed + k,
                        "train_s": time.perf_counter() - t0,
                        "train_swarm_aoi_last": float(np.mean([r["avg_aoi"]
                                                               for r in rows[-5:]]))})
        say(f"learned (seed {seed + k}) own gain {learned[-1]['own_gain']:+.4f}")
    return {"num_uavs": scenario.num_uavs, "layout": scenario.layout, "polling": model,
            "undeviated_swarm_aoi": float(base.swarm.mean()),
            "undeviated_swarm_aoi_ci95": mean_ci95(base.swarm)[1],
            "undeviated_own_cost": float(base.own.mean()),
            "hand": hand, "best_hand": best, "learned": learned,
            "learned_mean": _pool(learned), "wall_s": time.perf_counter() - start}


def cell_scenario(base: Scenario, num_uavs: int, layout: str) -> Scenario:
    """The base scenario with the cell's swarm size and sensor layout."""
    return replace(base, num_uavs=num_uavs, layout=layout)
