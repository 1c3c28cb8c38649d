"""``ppo.guide = auto`` (the default, issue 34): the learner finds out on episodes of its own
stream whether motion pays on its scenario and whom to imitate, and records what it chose.

1. **Screen** (always; about a second at the paper's scale): the matching heuristic hovering
   and flying (``SCREEN_RULES``) on ``SCREEN_EPISODES`` episodes. Unless a flight beats
   hovering by more than ``MOTION_MARGIN``, motion does not pay: the learner is trained
   unguided (``guide = none``, the design measured at the paper's scale), with nothing else
   changed, so such runs are the unguided runs episode for episode.
2. **Search** (only where motion pays): every flight rule of ``flight-auto``
   (:data:`rl.guide.TEACHER_RULES`) and the matching equilibrium's own controller — solved in
   process (``solve-mfg``'s default 32 x 32 matching model, at most ``MFG_MAX_ITER``
   iterations) unless ``guide_solution`` names a solution — on ``SEARCH_EPISODES`` episodes,
   the same for every candidate (common random numbers). The best one becomes the teacher of
   ``guide = warm+kl`` with the motion settings of docs/rl.md "Motion where it pays"
   (``FLYING``; with the equilibrium as the teacher the action is a residual on its motion,
   ``RESIDUAL``; a key the user set away from its default keeps the user's value).

The streams are ``SeedSequence([seed, 34, k])``: none of the trainer's, the warm start's or
an evaluation's. The returned config is an ordinary one (``guide`` is never ``auto`` in it):
``train-rl`` writes it as the run's ``config.toml``, so ``--resume`` continues with the same
choice without searching again, and :class:`TeacherSearch` (the scores) goes into the run's
``teacher_search.json`` and ``summary.json``.
"""

from __future__ import annotations

import contextlib
import json
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from mfg.runs.config import to_mapping
from mfg.runs.intervals import mean_ci95
from mfg.system.scenario import Scenario
from rl.core import SwarmCore
from rl.evaluate import run_episodes
from rl.guide import TEACHER_RULES, FlightRule
from rl.mfg_motion import DEFAULT_LOOKAHEAD, HORIZON_CHOICES
from rl.train_config import AUTO_GUIDE, GUIDED_SPEEDS, PPOConfig

AUTO = AUTO_GUIDE
SCREEN_RULES = (FlightRule(0.0), FlightRule(0.15), FlightRule(0.3), FlightRule(0.15, 0.4, 400.0))
SCREEN_EPISODES = 8
SEARCH_EPISODES = 32
BATCH = 64  # episodes stepped together when controllers are scored (rl.evaluate's batch)
# A flight must beat hovering on the screen's episodes by more than this share of its AoI for
# motion to count as paying (at the paper's scale the best flight is 0.4% above hovering).
MOTION_MARGIN = 0.005
MFG_MAX_ITER = 40  # the teacher's solve: a controller, scored like the others, need not converge
MFG_TEACHER_DIR = "teacher_mfg"  # the in-process solve inside a train-rl run's folder
TEACHER_SEARCH_FILE = "teacher_search.json"  # the search's scores in a train-rl run's folder
NO_TEACHER = "none: the network takes no teacher"  # the choice where takes_a_teacher is False
# The equilibrium's candidates: its feedback motion and its lookahead at every horizon of
# evaluate-mfg's ``--lookahead-horizon auto`` (the default 8 keeps the plain name); each name ->
# the guide keys that fly it.
MFG_TEACHERS: dict[str, dict[str, Any]] = {
    "mfg": {"guide_teacher": "mfg"},
    **{"mfg lookahead" + ("" if h == DEFAULT_LOOKAHEAD.horizon else f", h = {h}"):
       {"guide_teacher": "mfg-lookahead", "guide_lookahead_horizon": h}
       for h in HORIZON_CHOICES}}
# What a flying teacher's run sets (docs/rl.md "Motion where it pays"): the teacher cloned
# and held by a constant KL of weight 5, the heading's noise narrowed, a speed that never flies
# past the chosen sensor, started at 0.25 v_max, its noise annealed.
FLYING: dict[str, Any] = {"guide": "warm+kl", "guide_coef": 5.0, "guide_anneal": 0,
                          "log_std_decay": 2.0, "speed": "arrive", "heading_log_std": -1.5,
                          "init_log_std": -1.0, "speed_bias": -1.1}
# With an equilibrium teacher the action is a residual on its motion (rl/teacher_motion.py):
# the zero output flies the teacher, so the clone starts at it instead of 2% above it
# (docs/reports/learner_auto.md, "The residual on ..."). Its returns are undiscounted: the
# teacher pays for flying out in the first slots and collects 10-20 slots later, which the
# default gamma = 0.9 discounts away (at the corner hovering looks better than the teacher under
# it), so PPO's gradient there pointed back toward hovering (the report, "Undiscounted returns").
# The trained residual flies its mean (``deterministic_eval``): its noise is exploration
# around a deterministic teacher; the mean scored below the sampled policy on 22 of 26 runs
# of docs/reports/learner_auto.md ("The lookahead's horizon in the search, and the residual's
# mean"), by 0.016 s on average.
RESIDUAL: dict[str, Any] = {"heading": "teacher", "speed": "teacher", "speed_bias": 0.0,
                            "gamma": 1.0, "gae_lambda": 0.95, "deterministic_eval": True}
# A lookahead displaces the equilibrium's feedback as the teacher only where it is surely
# better: the paired 95% CI of their difference on the search's episodes lies below 0
# (smooth_teacher). Why: the residual learns more on the feedback; at the corner depot it
# ended 1.0-1.2% below the feedback on the four training seeds that it taught, 0.2-0.7% below
# a lookahead (docs/reports/learner_auto.md, "Which equilibrium controller teaches").


@dataclass
class TeacherSearch:
    """What the search measured: the mean AoI (s) of every candidate on its episodes, the
    choice and the time it took."""

    choice: str
    screen: dict[str, float]
    search: dict[str, float] = field(default_factory=dict)
    seconds: float = 0.0
    settings: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """The record as plain data (``teacher_search.json``)."""
        return asdict(self)


def rule_name(rule: FlightRule) -> str:
    """``hover``, ``flight 0.15`` or ``flight 0.15, 0.4 beyond 400 m``."""
    if rule.speed == 0 and rule.far_distance <= 0:
        return "hover"
    far = (f", {rule.far_speed:g} beyond {rule.far_distance:g} m"
           if rule.far_distance > 0 else "")
    return f"flight {rule.speed:g}{far}"


def slot_costs(controllers: dict[str, Any], scenario: Scenario, episodes: int, seed: int,
               tag: int) -> dict[str, np.ndarray]:
    """Each controller's cost per slot and episode (T, B) on the same ``episodes`` episodes of
    the stream ``SeedSequence([seed, 34, tag])`` (common random numbers), in batches of at
    most ``BATCH`` episodes (an evaluation's memory; the search's 32 are one batch)."""
    env_ss, policy_ss = np.random.SeedSequence([seed, 34, tag]).spawn(2)
    sizes = [min(BATCH, episodes - k) for k in range(0, episodes, BATCH)]
    cores = {b: SwarmCore(scenario, b) for b in set(sizes)}
    out = {}
    for name, c in controllers.items():
        env_rng, policy_rng = np.random.default_rng(env_ss), np.random.default_rng(policy_ss)
        out[name] = np.concatenate([run_episodes(c, cores[b], env_rng, policy_rng)[0]
                                    for b in sizes], axis=1)
    return out


def score(controllers: dict[str, Any], scenario: Scenario, episodes: int, seed: int,
          tag: int) -> dict[str, float]:
    """Mean average AoI of each controller on the same ``episodes`` episodes of the stream
    ``SeedSequence([seed, 34, tag])`` (common random numbers)."""
    return {name: float(c.mean())
            for name, c in slot_costs(controllers, scenario, episodes, seed, tag).items()}


def screen_gain(screen: dict[str, float]) -> float:
    """How much lower the screen's best flight scores than hovering, a share of hovering's."""
    return 1.0 - min(v for k, v in screen.items() if k != "hover") / screen["hover"]


def motion_pays(screen: dict[str, float]) -> bool:
    """Whether a flight of the screen beats hovering by more than ``MOTION_MARGIN``."""
    best_flight = min(v for k, v in screen.items() if k != "hover")
    return best_flight < (1.0 - MOTION_MARGIN) * screen["hover"]


def takes_a_teacher(cfg: PPOConfig) -> bool:
    """Whether a guide can reach ``cfg``'s network: the sensor-centric architecture and a
    speed a teacher's motion can set (:data:`rl.train_config.GUIDED_SPEEDS`). A preset of the
    paper's flat network or of the myopic speed trains unguided under ``auto``."""
    return cfg.arch == "sensor" and cfg.speed in GUIDED_SPEEDS


def unguided(cfg: PPOConfig) -> PPOConfig:
    """``cfg`` with no guide: the guide settings back at their defaults (given under 'auto'
    for a teacher the search did not choose, they would do nothing)."""
    defaults = PPOConfig()
    return replace(cfg, guide="none", **{f.name: getattr(defaults, f.name) for f in fields(cfg)
                                         if f.name.startswith("guide_")})


def solve_teacher(scenario: Scenario, folder: Path, max_iter: int | None = MFG_MAX_ITER):
    """The matching equilibrium of ``scenario`` (``solve-mfg``'s defaults, at most
    ``max_iter`` iterations; None: the solver's own), solved in process and written to
    ``folder`` as a ``solve-mfg`` results folder (config.toml, solution.npz) that
    ``ppo.guide_solution`` reads; returns the solution with its value."""
    from mfg.modes import saved_solution, solve
    from mfg.nash import make_problem
    from mfg.runs.results import write_provenance
    from mfg.solution_file import SOLUTION_FILE, save_solution
    from mfg.solver_config import SolverConfig

    solver = SolverConfig(polling="matching",
                          **({} if max_iter is None else {"max_iter": max_iter}))
    problem = make_problem(scenario, solver)
    saved = saved_solution(problem, solve(problem, "nash"))
    folder.mkdir(parents=True, exist_ok=True)
    config = {**to_mapping(scenario), "solver": to_mapping(solver)}
    write_provenance(folder, config, scenario.seed, command=["rl.auto_guide.solve_teacher"])
    save_solution(folder / SOLUTION_FILE, saved, config)  # with its config's digest
    return saved


def mfg_candidates(scenario: Scenario, cfg: PPOConfig, folder: Path | None):
    """(solution folder, {name: controller}) of the matching equilibrium, with the feedback
    and the lookahead motion: ``guide_solution``'s when set, else solved here into ``folder``
    (None: not solved, the flight rules compete alone)."""
    from mfg.solution_file import load_solution, read_value
    from rl.teacher_motion import equilibrium_controller

    if cfg.guide_solution:
        where = Path(cfg.guide_solution)
        sol = load_solution(where)
        sol = replace(sol, u=read_value(where, sol, f"ppo.guide_solution {str(where)!r}"))
    elif folder is None:
        return None, {}
    else:
        where = folder
        sol = solve_teacher(scenario, where)
    return where, {name: equilibrium_controller(
                       sol, keys["guide_teacher"],
                       keys.get("guide_lookahead_horizon", DEFAULT_LOOKAHEAD.horizon))
                   for name, keys in MFG_TEACHERS.items()}


def smooth_teacher(per_episode: dict[str, np.ndarray], best: str) -> str:
    """``best``, or the equilibrium's feedback where ``best`` is one of its lookaheads that is
    not below the feedback beyond the search's noise: the paired 95% CI of their difference
    on the search's episodes (``per_episode``: each candidate's average AoI per episode;
    Student-t, :func:`mfg.runs.intervals.mean_ci95`) reaches 0."""
    if best == "mfg" or best not in MFG_TEACHERS or "mfg" not in per_episode:
        return best
    mean, half = mean_ci95(per_episode[best] - per_episode["mfg"])
    return "mfg" if mean + half >= 0.0 else best


def flying_settings(cfg: PPOConfig, teacher: dict[str, Any]) -> dict[str, Any]:
    """``FLYING`` and the teacher's keys, less any key the user set away from its default."""
    defaults = {f.name: f.default for f in fields(PPOConfig)}
    wanted = {**FLYING, **teacher}
    return {k: v for k, v in wanted.items()
            if k in ("guide", "guide_teacher", "guide_solution")
            or getattr(cfg, k) == defaults[k]}


def settle_guide(scenario: Scenario, cfg: PPOConfig, seed: int,
                 solution_dir: Path | None = None, say: Callable[[str], None] | None = None
                 ) -> tuple[PPOConfig, TeacherSearch | None]:
    """``cfg`` with ``guide = auto`` replaced by what the learner's own episodes choose
    (module doc) and the search's record; any other config as it is, with None. The
    equilibrium is solved into ``solution_dir`` (it must outlive the guide's loading: see
    :func:`teacher_folder`); None leaves it out of the search unless ``guide_solution``
    names one. ``say`` reports each long step."""
    say = say or (lambda text: None)
    if cfg.guide != AUTO:
        return cfg, None
    if not takes_a_teacher(cfg):  # e.g. the literal presets: nothing to search for
        return unguided(cfg), TeacherSearch(NO_TEACHER, {}, settings={"guide": "none"})
    t0 = time.perf_counter()
    screen = score({rule_name(r): r.controller() for r in SCREEN_RULES}, scenario,
                   SCREEN_EPISODES, seed, tag=1)
    if not motion_pays(screen):
        found = TeacherSearch("hover", screen, settings={"guide": "none"})
        found.seconds = time.perf_counter() - t0
        return unguided(cfg), found
    say(f"motion pays here (the screen's best flight {screen_gain(screen):.1%} below hovering):"
        f" searching the teacher on {SEARCH_EPISODES} episodes")
    candidates: dict[str, Any] = {rule_name(r): r.controller() for r in TEACHER_RULES}
    solution, equilibrium = (None, {}) if cfg.speed == "teacher" else \
        mfg_candidates(scenario, cfg, solution_dir)  # a residual on a flight rule needs one
    costs = slot_costs({**candidates, **equilibrium}, scenario, SEARCH_EPISODES, seed, tag=2)
    search = {name: float(c.mean()) for name, c in costs.items()}
    best = smooth_teacher({name: c.mean(axis=0) for name, c in costs.items()},
                          min(search, key=search.get))
    if best in equilibrium:
        teacher = equilibrium_teacher(best, solution)
    elif best == "hover":  # no flight pays on the longer search: imitate nothing
        found = TeacherSearch("hover", screen, search, settings={"guide": "none"})
        found.seconds = time.perf_counter() - t0
        return unguided(cfg), found
    else:
        rule = next(r for r in TEACHER_RULES if rule_name(r) == best)
        teacher = {"guide_teacher": "flight", "guide_flight_speed": rule.speed,
                   "guide_flight_far_speed": rule.far_speed if rule.far_distance > 0
                   else cfg.guide_flight_far_speed,
                   "guide_flight_far_distance": rule.far_distance,
                   "guide_solution": ""}  # a flight rule has no solution (a named one unused)
    settings = flying_settings(cfg, teacher)
    say(f"teacher: {best}")
    found = TeacherSearch(best, screen, search, time.perf_counter() - t0, settings)
    return replace(cfg, **settings), found


def equilibrium_teacher(name: str, solution: Path | None) -> dict[str, Any]:
    """The keys that make the equilibrium's candidate ``name`` the residual's teacher."""
    return {**MFG_TEACHERS[name], "guide_solution": str(solution), **RESIDUAL}


@contextlib.contextmanager
def teacher_folder(cfg: PPOConfig) -> Iterator[Path | None]:
    """Where a trainer built outside ``train-rl`` solves its teacher: a temporary folder,
    removed when the block ends (the guide holds the solution in memory by then), on an
    error or Ctrl-C too; None when nothing is solved (no ``auto``, or ``guide_solution``
    given)."""
    if cfg.guide != AUTO or cfg.guide_solution:
        yield None
        return
    with tempfile.TemporaryDirectory(prefix="mfaoi_teacher_") as where:
        yield Path(where)


def recorded_guide(cfg: PPOConfig, folder: Path) -> PPOConfig | None:
    """``cfg`` with ``guide = auto`` replaced by the choice ``folder``'s
    ``teacher_search.json`` recorded (a resumed run: no second search), or None when there
    is no record (or no ``auto`` to settle)."""
    record = folder / TEACHER_SEARCH_FILE
    if cfg.guide != AUTO or not record.is_file():
        return None
    settings = json.loads(record.read_text())["settings"]
    if settings.get("guide") == "none":
        return unguided(cfg)
    return replace(cfg, **settings)
