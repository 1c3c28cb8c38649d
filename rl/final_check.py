"""The end of a warm-started run: the trained policy against its own warm start.

A learner that starts as its teacher's clone (``ppo.guide`` with ``warm``) and is then trained
by PPO can end a little above where it started: where the teacher is at a local optimum, PPO's
noisy gradient has nothing to find and its last updates move the policy at random. So at the
end of training both networks fly the same ``ppo.guide_final_check`` episodes of the trainer's
own stream (``SeedSequence([seed, 34, 3])``: none of the trainer's, the warm start's, the
teacher search's or an evaluation's; common random numbers), each acting as the trained policy
acts (its mean when ``deterministic_eval``; sampled, the warm start with the trained
network's action noise), and the warm start replaces the trained network only where it is
surely better: the paired 95% CI of its difference to the trained one on those episodes lies
below 0 (as the teacher search decides between the equilibrium's controllers,
:func:`rl.auto_guide.smooth_teacher`); a difference within the noise of the check's episodes
keeps what PPO learnt. The result is recorded (:class:`FinalCheck`).
"""

from __future__ import annotations

import copy
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from mfg.runs.intervals import mean_ci95
from rl.auto_guide import slot_costs

FINAL_CHECK_FILE = "final_check.json"  # in a training folder, beside teacher_search.json
FINAL_CHECK_TAG = 3  # the stream SeedSequence([seed, 34, 3]) (rl/auto_guide.py uses 1 and 2)
TRAINED, WARM_START = "trained", "warm_start"
NOISE = "log_std"  # the continuous head's log-std: a parameter of every PPO network


@dataclass(frozen=True)
class FinalCheck:
    """Both networks' mean AoI on the check's episodes (s) and which one was kept."""

    episodes: int
    trained: float
    warm_start: float
    ci95: float  # the half-width of the paired 95% CI of warm_start - trained
    kept: str

    def as_dict(self) -> dict[str, Any]:
        """Plain data (``final_check.json``, ``summary.json``, checkpoints)."""
        return asdict(self)

    def sentence(self) -> str:
        """What the check found, in one line."""
        return (f"final check on {self.episodes} episodes of its own stream: trained"
                f" {self.trained:.4f} s, warm start (the teacher's clone) {self.warm_start:.4f}"
                f" s ({self.warm_start - self.trained:+.4f} ± {self.ci95:.4f}); keeping the"
                f" {'trained policy' if self.kept == TRAINED else 'warm start'}")


def episode_aoi(policy: Any, scenario: Any, episodes: int, seed: int) -> np.ndarray:
    """``policy``'s average AoI on each of the check's ``episodes`` episodes (the stream of
    the trainer's ``seed``: :func:`rl.auto_guide.slot_costs`, tag ``FINAL_CHECK_TAG``)."""
    return slot_costs({"policy": policy}, scenario, episodes, seed,
                      FINAL_CHECK_TAG)["policy"].mean(axis=0)


def keep_better(trainer: Any, warm_start: dict[str, Any], episodes: int) -> FinalCheck:
    """Score ``trainer``'s network (a :class:`rl.mfhppo.PPOTrainer`) as trained and with the
    ``warm_start`` weights on ``episodes`` episodes of its check stream; leave the warm start
    in the network where it is surely better (module doc), else the trained weights, and
    return what was found."""
    trained = copy.deepcopy(trainer.net.state_dict())
    # the warm start flies with the action noise the trained network ends with (its log-std,
    # annealed by log_std_decay): only the means compete, also where the policy samples
    warm_start = {**warm_start, NOISE: trained[NOISE].clone()}
    scores = {}
    for name, weights in ((TRAINED, trained), (WARM_START, warm_start)):
        trainer.net.load_state_dict(weights)
        scores[name] = episode_aoi(trainer.policy(), trainer.scenario, episodes, trainer.seed)
    diff, half = mean_ci95(scores[WARM_START] - scores[TRAINED])
    kept = WARM_START if diff + half < 0 else TRAINED
    trainer.net.load_state_dict(trained if kept == TRAINED else warm_start)
    return FinalCheck(episodes, float(scores[TRAINED].mean()),
                      float(scores[WARM_START].mean()), float(half), kept)
