"""How well the learner's warm start copies its teacher (issue 34, the corner's gap): builds
the trainer of a scenario of ``benchmarks/learner_targets.py`` with the given ``ppo`` keys
(its behaviour cloning included, no PPO episode), then flies the clone's mode on the search's
own 32 episodes (``rl.auto_guide.score``, tag 2: none of the evaluation's) beside the teacher,
and along the clone's trajectory on 8 of them compares its action with the teacher's at the
same state: the share of UAV-slots on the teacher's sensor, the mean speeds and the mean
heading error where the teacher moves. One JSON line.

    python benchmarks/teacher_clone.py corner guide=warm+kl guide_teacher=mfg \\
        guide_solution=runs/gap_corner/teacher_mfg guide_coef=5 guide_anneal=0 \\
        log_std_decay=2 speed=arrive heading_log_std=-1.5 init_log_std=-1 speed_bias=-1.1 \\
        [guide_motion_weight=10] [guide_bc_steps=1000 guide_bc_episodes=64]
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from learner_targets import SCENARIOS  # noqa: E402

from rl.auto_guide import score  # noqa: E402
from rl.core import SwarmCore  # noqa: E402
from rl.mfhppo import PPOTrainer  # noqa: E402
from rl.ppo_policy import PPOPolicy  # noqa: E402
from rl.train_run import resolve_configs  # noqa: E402


def agreement(trainer: PPOTrainer, episodes: int = 8) -> dict[str, float]:
    """The clone's mode against the teacher's action at the clone's own states."""
    sc = trainer.scenario
    clone = PPOPolicy(trainer.net, trainer.cfg, True, "clone", trainer.matching_weight)
    teacher = trainer.guide.controller()
    core = SwarmCore(sc, episodes)
    core.reset(np.random.default_rng(np.random.SeedSequence([0, 34, 2]).spawn(2)[0]))
    clone.reset(core, np.random.default_rng(0))
    teacher.reset(core, np.random.default_rng(0))
    same, speed, t_speed, dh = [], [], [], []
    for _ in range(sc.episode_slots):
        th, ts, tj = teacher.act(core)
        h, s, j = clone.act(core)
        moving = ts > 0.05 * sc.v_max
        same.append((j == tj).mean())
        speed.append(s.mean())
        t_speed.append(ts.mean())
        if moving.any():
            dh.append(np.abs(np.angle(np.exp(1j * (h - th))))[moving].mean())
        core.step(h, s, j)
    return {"sensor_agree": float(np.mean(same)), "speed": float(np.mean(speed)),
            "teacher_speed": float(np.mean(t_speed)), "heading_error_rad": float(np.mean(dh))}


def main() -> None:
    torch.set_num_threads(1)
    scen, sets = sys.argv[1], sys.argv[2:]
    overrides = [*(f"{k}={v}" for k, v in SCENARIOS[scen].items()), "seed=0",
                 *(f"ppo.{s}" for s in sets)]
    scenario, cfg = resolve_configs("mfhppo", "default", None, overrides)
    t0 = time.perf_counter()
    trainer = PPOTrainer(scenario, cfg, 0)
    clone = PPOPolicy(trainer.net, trainer.cfg, True, "clone", trainer.matching_weight)
    found = score({"teacher": trainer.guide.controller(), "clone mode": clone}, scenario, 32, 0,
                  tag=2)
    print(json.dumps({"scenario": scen, "sets": sets, **found,
                      "clone_over_teacher_pct": 100 * (found["clone mode"] / found["teacher"] - 1),
                      **agreement(trainer), **trainer.guide_stats,
                      "seconds": time.perf_counter() - t0, "load": os.getloadavg()[0]}),
          flush=True)


if __name__ == "__main__":
    main()
