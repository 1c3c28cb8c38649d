"""The one run API: :func:`run` takes a method of the registry (a name of
:data:`rl.methods.VARIANTS`), a scenario, a :class:`Budget`, the run's seed and the
:class:`Evaluation` that scores it, makes the method's policy (a heuristic built, a learner
trained, the MFG controller flown, a BenchMARL actor trained or read back) and evaluates it with
common random numbers (:func:`rl.evaluate.evaluate`), and returns one :class:`Record`.

Every run of one method goes through it: ``train-rl`` (:mod:`rl.cli`, :mod:`rl.train_command`),
``mfaoi-compare evaluate-mfg``, the grid's cells (:mod:`compare.engine.cell_runs`), the seeds
plans' cells (:mod:`compare.seeds.cells`) and certify's cells
(:func:`compare.certify.certificates.certify_cell`): those score the MFG controller in a
deviation game (:class:`DeviationGame`: UAV 0 deviates, hand-designed or a learned best
response, while the others fly the method's policy; :mod:`rl.deviation_game`), one run per
deviation, and read the game's scores from :attr:`Record.game`. What a kind of method needs
besides the common arguments comes in :class:`Inputs` (a learner's training folder, the MFG
controller's solution); each caller writes the record into its own files. The MFG solve
itself is not here: the solution is solved before, in process and cached by its settings
(:mod:`compare.engine.equilibrium`), never through a command line.

Imported by the heuristics' commands too: torch loads only when a learner or BenchMARL runs.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mfg.runs.config import UserInputError
from mfg.runs.progress import progress as progress_bar
from mfg.solution_file import SavedSolution, SolutionOptions, load_solution_scenario
from mfg.solver_config import SolverConfig
from mfg.system.scenario import Scenario
from rl.deviation_game import DEVIATIONS, Deviation, DeviationResult, play
from rl.discrete_task import FixedMotion
from rl.evaluate import EvalResult, evaluate
from rl.heuristics import HeuristicConfig
from rl.indices import DEFAULT_WEIGHT
from rl.methods import Kind, Variant, make_heuristic, variant
from rl.mfg_motion import Lookahead
from rl.mfg_policy import CONTROLLER_KEYS, MFGPolicy, polling_rule
from rl.policy import Policy, Trainer
from rl.train_config import PAPER_EPISODES, PPOConfig

if TYPE_CHECKING:  # torch: imported only when a learner trains
    from rl.train_run import LearnerRun

Rows = tuple[dict[str, Any], ...]  # a training's metrics rows (episode, avg_aoi, ...)
CHECKPOINT_EVERY = 100  # episodes between a learner's periodic checkpoints


@dataclass(frozen=True)
class Budget:
    """How long a run trains (learners only) and on how many episodes it is scored."""

    train_episodes: int = PAPER_EPISODES
    eval_episodes: int = 100

    def scaled(self, train_episodes: int | None = None, eval_episodes: int | None = None,
               ) -> Budget:
        """This budget with the given counts replaced (None keeps a count)."""
        return replace(self, **{k: v for k, v in (("train_episodes", train_episodes),
                                                   ("eval_episodes", eval_episodes))
                                if v is not None})


LEARNED = "learned"  # DeviationGame.deviation: the best response trained against the field


@dataclass(frozen=True)
class DeviationGame:
    """Score a run as one deviation of an ε-Nash certificate: UAVs 1 … I − 1 fly the method's
    policy (the field: a method that trains nothing, the MFG controller in ``certify``), UAV 0
    flies ``deviation``: a name of :data:`rl.deviation_game.DEVIATIONS`, :data:`LEARNED` (the
    best response trained with ``learner`` against the field for the budget's training
    episodes from ``train_seed``, None: the run's seed; :mod:`rl.deviation_learner`) or None
    (the field's policy too: the undeviated swarm); UAV 0's own cost counts motion at
    ``motion_cost`` (ε)."""

    deviation: str | None = None
    motion_cost: float = 0.0
    learner: PPOConfig = field(default_factory=PPOConfig)
    train_seed: int | None = None


@dataclass(frozen=True)
class Evaluation:
    """Which episodes score a run: those of ``seed`` (None: the run's seed) on ``scenario``
    (None: the run's), the policy's own randomness from ``policy_seed`` (None: ``seed``'s);
    ``progress`` labels a progress bar (None: none) whose plain lines ``prog`` prefixes;
    ``game``: scored as a deviation game (None: the method's policy alone)."""

    seed: int | None = None
    policy_seed: int | None = None
    scenario: Scenario | None = None
    progress: str | None = None
    prog: str = "train-rl"
    game: DeviationGame | None = None


@dataclass(frozen=True)
class Flight:
    """How the MFG controller flies a solution: its arrays, the solver settings it was solved
    with (its polling model, temperature), the polling rule (None: the model's own), the
    motion (``feedback`` or ``lookahead``), the matching rule's weight and its sparse path
    (``heuristics.link_tolerance``, ``heuristics.sparse_pairs``: the matching heuristic's)."""

    solution: SavedSolution
    solver: SolverConfig
    polling: str | None = None
    motion: str = "feedback"
    lookahead: Lookahead = field(default_factory=Lookahead)
    weight: str = DEFAULT_WEIGHT
    link_tolerance: float = HeuristicConfig().link_tolerance
    sparse_pairs: int = HeuristicConfig().sparse_pairs


@dataclass(frozen=True)
class BenchmarlRun:
    """A BenchMARL run's folder and the plan's MF-HPPO settings its batch follows; a sampled
    run given its sibling's actor (``sibling``, with that run's curve) reads it back."""

    work: Path
    ppo: PPOConfig
    sibling: Path | None = None
    sibling_curve: Rows = ()


@dataclass(frozen=True)
class Inputs:
    """What a kind of method needs besides the common arguments: a heuristic's parameters, a
    learner's resolved run (:class:`rl.train_run.LearnerRun`: config, folders, resume), the MFG
    controller's :class:`Flight`, a BenchMARL run."""

    heuristics: HeuristicConfig = field(default_factory=HeuristicConfig)
    training: LearnerRun | None = None
    checkpoint_every: int = CHECKPOINT_EVERY
    training_progress: bool = False
    flight: Flight | None = None
    benchmarl: BenchmarlRun | None = None


@dataclass(frozen=True)
class Record:
    """One run's outcome: the evaluation, the training's metrics rows (none for a method that
    does not train; a learned deviation's in a game), the seconds it took to make the policy,
    the policy itself and, for a learner, its trainer (its weights and episode count); in a
    deviation game, the game's scores (the swarm's and UAV 0's own cost per episode)."""

    method: str
    seed: int
    result: EvalResult
    rows: Rows
    train_seconds: float
    policy: Policy
    trainer: Trainer | None = None
    game: DeviationResult | None = None

    @property
    def curve(self) -> list[list[float]]:
        """The training curve as ``[episode, avg_aoi]`` pairs."""
        return [[r["episode"], r["avg_aoi"]] for r in self.rows]


Made = tuple[Policy, Rows, "Trainer | None"]


def _heuristic(method: Variant, scenario: Scenario, budget: Budget, inputs: Inputs) -> Made:
    return make_heuristic(method.algo, inputs.heuristics), (), None


def _learner(method: Variant, scenario: Scenario, budget: Budget, inputs: Inputs) -> Made:
    from rl.train_run import run_training  # torch

    if inputs.training is None:
        raise ValueError(f"{method.name} trains: give its run (Inputs.training)")
    if inputs.training.scenario != scenario:
        raise ValueError("the learner's run was resolved for another scenario")
    run = replace(inputs.training, episodes=budget.train_episodes,
                  eval_episodes=budget.eval_episodes, discrete=method.discrete,
                  name=method.name)
    trainer, rows, _ = run_training(run, inputs.checkpoint_every, inputs.training_progress)
    return trainer.policy(method.algo), tuple(rows), trainer


def _mfg(method: Variant, scenario: Scenario, budget: Budget, inputs: Inputs) -> Made:
    f = inputs.flight
    if f is None:
        raise ValueError("the MFG controller flies a solution: give it (Inputs.flight)")
    policy = MFGPolicy(f.solution, polling=polling_rule(f.solver.polling, f.polling),
                       temperature=f.solver.polling_temperature, motion=f.motion,
                       lookahead=f.lookahead, weight=f.weight,
                       link_tolerance=f.link_tolerance, sparse_pairs=f.sparse_pairs)
    return policy, (), None


def _benchmarl(method: Variant, scenario: Scenario, budget: Budget, inputs: Inputs) -> Made:
    b = inputs.benchmarl
    if b is None:
        raise ValueError(f"{method.name} trains: give its run (Inputs.benchmarl)")
    benchmarl_task = benchmarl_module(method.name)
    if b.sibling is not None:
        policy = benchmarl_task.load_benchmarl(method.algo, scenario, scenario.seed, b.sibling,
                                               b.work)
        rows: Rows = b.sibling_curve
    else:
        policy, trained = benchmarl_task.train_benchmarl(method.algo, scenario,
                                                         budget.train_episodes, scenario.seed,
                                                         b.work, b.ppo)
        rows = tuple(trained)
    policy.deterministic = not method.sampled
    return policy, rows, None


def benchmarl_module(method: str):
    """:mod:`rl.benchmarl_task` (the optional benchmarl extra); without it, one line saying
    that ``method`` needs it."""
    try:
        from rl import benchmarl_task
    except ImportError as exc:
        raise UserInputError(f"method {method!r} needs the benchmarl extra (pip install -e"
                             f" '.[benchmarl]'): {exc}") from None
    return benchmarl_task


# How each kind of method makes its policy (and its training rows): the one dispatch.
MAKERS: dict[Kind, Callable[[Variant, Scenario, Budget, Inputs], Made]] = {
    Kind.HEURISTIC: _heuristic, Kind.LEARNER: _learner, Kind.MFG: _mfg,
    Kind.BENCHMARL: _benchmarl}


def run(method: str, scenario: Scenario, budget: Budget, seed: int,
        evaluation: Evaluation = Evaluation(), inputs: Inputs = Inputs()) -> Record:
    """Make ``method``'s policy on ``scenario`` with ``seed`` (training it for
    ``budget.train_episodes`` where it learns), on the discrete variant's fixed motion where
    the variant says so, and score it on ``budget.eval_episodes`` episodes of ``evaluation``
    with common random numbers."""
    chosen = variant(method)
    scenario = replace(scenario, seed=seed)
    if evaluation.game is not None:
        return _play_game(chosen, scenario, budget, seed, evaluation, inputs)
    start = time.perf_counter()
    policy, rows, trainer = MAKERS[chosen.kind](chosen, scenario, budget, inputs)
    train_s = time.perf_counter() - start
    if chosen.discrete:
        policy = FixedMotion(policy, "hover")
    flown = evaluation.scenario if evaluation.scenario is not None else scenario
    episodes = budget.eval_episodes
    with progress_bar(episodes, evaluation.progress or "", prog=evaluation.prog,
                      enabled=evaluation.progress is not None) as bar:
        result = evaluate(policy, flown, episodes,
                          seed if evaluation.seed is None else evaluation.seed,
                          policy_seed=evaluation.policy_seed, progress=bar.update)
        bar.set_postfix_str(f"evaluation avg AoI {result.mean:.3f} s over {episodes}"
                            " episodes")
    return Record(method, seed, result, rows, train_s, policy, trainer)


def _play_game(chosen: Variant, scenario: Scenario, budget: Budget, seed: int,
               evaluation: Evaluation, inputs: Inputs) -> Record:
    """:func:`run` of a deviation game (:class:`DeviationGame`): the deviation made (trained,
    for :data:`LEARNED`), then played against a fresh field on the evaluation's episodes."""
    game = evaluation.game
    assert game is not None
    if chosen.trains or chosen.discrete:
        raise ValueError(f"a deviation game's field is a method that trains nothing on the"
                         f" full task, not {chosen.name}")
    if evaluation.policy_seed is not None:
        raise ValueError("a deviation game draws the field's randomness from its episodes'"
                         " seed: give no policy_seed")

    def field() -> Policy:  # a fresh one for each use: the trainer's, the evaluation's
        return MAKERS[chosen.kind](chosen, scenario, budget, inputs)[0]

    start = time.perf_counter()
    deviation, rows = _deviation(game, field, scenario, budget, seed)
    train_s = time.perf_counter() - start
    flown = evaluation.scenario if evaluation.scenario is not None else scenario
    episodes, policy = budget.eval_episodes, field()
    with progress_bar(episodes, evaluation.progress or "", prog=evaluation.prog,
                      enabled=evaluation.progress is not None) as bar:
        scores = play(policy, deviation, flown, episodes,
                      seed if evaluation.seed is None else evaluation.seed, game.motion_cost,
                      progress=bar.update)
    result = EvalResult(scores.name, scores.swarm, scores.costs.max(axis=0), scores.clipped,
                        scores.costs)
    return Record(chosen.name, seed, result, rows, train_s, policy, game=scores)


def _deviation(game: DeviationGame, field: Callable[[], Policy], scenario: Scenario,
               budget: Budget, seed: int) -> tuple[Deviation | None, Rows]:
    """The game's deviation of UAV 0 (None: none) and, learned, its training rows."""
    if game.deviation is None:
        return None, ()
    if game.deviation != LEARNED:
        if game.deviation not in DEVIATIONS:
            raise ValueError(f"unknown deviation {game.deviation!r}: expected {LEARNED} or"
                             f" one of {', '.join(DEVIATIONS)}")
        return DEVIATIONS[game.deviation](), ()
    from rl.deviation_learner import DeviationTrainer  # torch

    trainer = DeviationTrainer(scenario, game.learner,
                               seed if game.train_seed is None else game.train_seed, field(),
                               game.motion_cost)
    rows = []
    while trainer.episodes_done < budget.train_episodes:
        rows.append(trainer.iterate())
    return trainer.deviation(), tuple(rows)


def flown_solution(options: SolutionOptions, command: str, uses_heuristics: bool = False
                   ) -> tuple[SavedSolution, Scenario, dict[str, Any]]:
    """The solution of ``options.solution`` and its scenario with the command line's overrides
    and seed (:func:`mfg.solution_file.load_solution_scenario`) with the ``[heuristics]``
    table: free to set where a heuristic runs (``density --policy NAME``); elsewhere
    (``command``, named in the refusal) only the keys of
    :data:`rl.mfg_policy.CONTROLLER_KEYS` (the MFG controller's matching rule reads them:
    its weight and its sparse path), the rest refused as unused."""
    unused = {} if uses_heuristics else {
        "heuristics": f"no heuristic runs in {command} with the MFG policy"}
    return load_solution_scenario(options, {"heuristics": HeuristicConfig}, unused,
                                  used=CONTROLLER_KEYS)

