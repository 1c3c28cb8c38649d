"""The guide's vocabulary (``ppo.guide`` and its settings, rl/guide.py): its parts, its
teachers, and which parts make each guide setting act (``setting(acts_with=...)``: a guide
setting given where it does nothing is refused, naming the part that would use it)."""

from __future__ import annotations

from typing import Any

from mfg.runs.config import UserInputError

# Where a user reads about the guide settings (they came with issue 15).
GUIDE_PARTS = ("warm", "kl", "value")  # what rl.guide can add to the loss
NO_GUIDE = "none"
AUTO_GUIDE = "auto"  # the teacher chosen on the learner's own episodes (rl/auto_guide.py)
GUIDE_SOURCE = 'ours (docs/rl.md, "Guided by the equilibrium")'
# Whom the guide imitates: the solved mean field's controller, or the matching flight at a
# fixed speed fraction (given, or the best on the teacher's own episodes: rl.guide.FlightGuide).
EQUILIBRIUM_TEACHERS = ("mfg", "mfg-lookahead")  # the teachers flown from a solve-mfg solution
GUIDE_TEACHERS = (*EQUILIBRIUM_TEACHERS, "flight", "flight-auto")

def guide_parts(spec: str) -> frozenset[str]:
    """The parts of a ``ppo.guide`` value ("none", or parts of GUIDE_PARTS joined by '+',
    each at most once: a part named twice does no more than once); ``auto`` has none until
    rl.auto_guide settles it."""
    if spec in (NO_GUIDE, AUTO_GUIDE):
        return frozenset()
    parts = [p.strip() for p in spec.split("+")]
    bad = [p for p in parts if p not in GUIDE_PARTS]
    if bad or not parts:
        raise UserInputError(f"ppo.guide = {spec!r} is not allowed: expected {NO_GUIDE!r} or"
                             f" a '+'-joined list of {', '.join(GUIDE_PARTS)}")
    twice = sorted({p for p in parts if parts.count(p) > 1})
    if twice:
        raise UserInputError(f"ppo.guide = {spec!r} names {twice[0]!r} twice: the second does"
                             " nothing; name each part once")
    return frozenset(parts)


def guided_by(*parts: str) -> tuple[Any, str]:
    """``acts_with`` of a guide setting: it acts when ppo.guide includes one of ``parts``."""
    # under 'auto' the search may choose warm+kl: a setting given then is kept for it
    return (lambda cfg: cfg.guide == AUTO_GUIDE or bool(guide_parts(cfg.guide) & set(parts)),
            "ppo.guide including " + " or ".join(repr(p) for p in parts))


def flown_by(*teachers: str) -> tuple[Any, str]:
    """``acts_with`` of a flight teacher's setting: it acts when that teacher imitates."""
    return (lambda cfg: cfg.guide == AUTO_GUIDE or (bool(guide_parts(cfg.guide) & {"warm", "kl"})
            and cfg.guide_teacher in teachers),
            f"ppo.guide including 'warm' or 'kl' and ppo.guide_teacher = {teachers[0]!r}")
