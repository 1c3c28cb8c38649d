"""The equilibrium teacher's motion at the simulator's state, for the learner's residual
parametrisation (``ppo.heading = teacher``, ``ppo.speed = teacher`` with an equilibrium
teacher; issue 34): the network's raw heading is an angle added to the teacher's heading and
its raw speed u_s scales the teacher's speed by 2 sigmoid(u_s), so the zero output flies the
teacher exactly and what the network learns is a correction to it.

The teacher is the controller of ``ppo.guide_teacher`` (``mfg``: the feedback v*(x, t);
``mfg-lookahead``: the lookahead toward the assigned sensor) of the solution in
``ppo.guide_solution``, loaded once per process (:func:`teacher_motion`); a trained policy
restored from its ``policy.pt`` reads the same folder (:func:`solution_folder`: a ``train-rl``
run's own ``teacher_mfg``), which must still be there.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

import numpy as np

from rl.core import SwarmCore
from rl.guide_parts import EQUILIBRIUM_TEACHERS


def uses_teacher_motion(cfg: Any) -> bool:
    """Whether the config's action is a residual on the equilibrium teacher's motion (a
    guided config; unguided, ``speed = teacher`` is the flight rule's residual)."""
    from rl.train_config import TEACHER_HEADINGS, guide_parts

    return bool(guide_parts(cfg.guide)) and cfg.guide_teacher in EQUILIBRIUM_TEACHERS and (
        cfg.heading in TEACHER_HEADINGS or cfg.speed == "teacher")


def solution_folder(solution: str) -> Path:
    """The folder of ``ppo.guide_solution``; a teacher that ``train-rl`` solved in its
    training folder (``.NAME.training/teacher_mfg``, :func:`rl.train_run.work_dir`) is found
    in the finished run's ``NAME/teacher_mfg`` once the run has been renamed."""
    from mfg.solution_file import SOLUTION_FILE

    folder = Path(solution)
    if folder.name == SOLUTION_FILE:
        folder = folder.parent
    work = folder.parent
    if not folder.exists() and work.name.startswith(".") and work.name.endswith(".training"):
        finished = work.parent / work.name[1:-len(".training")] / folder.name
        if finished.exists():
            return finished
    return folder


def equilibrium_controller(sol: Any, teacher: str, horizon: int, weight: str | None = None):
    """The controller of equilibrium teacher ``teacher`` (``mfg``: the feedback v*;
    ``mfg-lookahead``: the lookahead of ``horizon`` slots, which needs ``sol``'s value u),
    polling the assignment scored by ``weight`` (None: the default weight)."""
    from rl.mfg_motion import Lookahead
    from rl.mfg_policy import ASSIGNMENT_RULE, MFGPolicy

    motion = "lookahead" if teacher == "mfg-lookahead" else "feedback"
    return MFGPolicy(sol, polling=ASSIGNMENT_RULE, motion=motion,
                     lookahead=Lookahead(horizon=horizon),
                     **({} if weight is None else {"weight": weight}))


@functools.lru_cache(maxsize=4)
def _controller(solution: str, teacher: str, weight: str, horizon: int):
    from mfg.solution_file import load_solution
    from rl.mfg_policy import with_value

    folder = solution_folder(solution)
    return equilibrium_controller(with_value(folder, load_solution(folder)), teacher, horizon,
                                  weight)


def preload(cfg: Any, weight: str) -> None:
    """Load the teacher of a config that flies the residual now, while its folder exists (a
    trainer's temporary solve is removed once its guide has loaded: rl/auto_guide.py)."""
    if uses_teacher_motion(cfg):
        _controller(cfg.guide_solution, cfg.guide_teacher, weight, cfg.guide_lookahead_horizon)


def teacher_motion(cfg: Any, core: SwarmCore, weight: str) -> tuple[np.ndarray, np.ndarray]:
    """(B, I) heading and speed the teacher flies at the core's state (module docstring);
    its assignment (the lookahead's) scored by ``weight``, the learner's."""
    policy = _controller(cfg.guide_solution, cfg.guide_teacher, weight,
                         cfg.guide_lookahead_horizon)
    if policy.motion == "feedback":  # v*(x, t): no assignment needed
        return policy.velocity(core)
    policy.weight.reset(core)
    heading, speed, _ = policy.act(core)
    return heading, speed
