"""The learner against its own teacher (issue 34's "improvement over the teacher" screens):
trains MF-HPPO on a scenario of ``benchmarks/learner_targets.py`` with the given ``ppo`` keys,
then evaluates it and the teacher it imitated (``trainer.guide.controller()``) on the 100
common-random-number evaluation episodes of seed 0, and prints one JSON line: both means, the
paired difference with its 95% CI (for the policy as its config acts, and for its mode and its
sampled policy each), the trained network's before the final check against its warm start
(``trained``; ``rl/final_check.py``) and what the check found, the training time and the
load. With no keys the run is the default
(``guide = auto`` chooses its teacher on the trainer's own episodes):

    python benchmarks/teacher_screen.py corner 800 auto seed=1

    python benchmarks/teacher_screen.py field2500 240 adv guide=warm+kl guide_teacher=flight \\
        guide_flight_speed=0.2 guide_flight_far_speed=0.6 guide_flight_far_distance=400 \\
        guide_coef=5 guide_anneal=0 log_std_decay=2 heading_log_std=-1.5 init_log_std=-1 \\
        log_std_decay_episodes=240 speed=arrive speed_bias=-1.1 guide_filter=advantage

Arguments: SCENARIO EPISODES NAME KEY=V ... (the ``ppo.`` keys; ``seed=K`` the trainer's seed,
default 0: its weights' and episodes' streams, on the scenario of seed 0 (the sensors a
guide's solution was solved on), evaluated on the episodes of seed 0);
the learner's per-episode AoI goes to ``runs/improve_SCENARIO_NAME.csv``.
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
from learner_targets import EVAL_EPISODES, EVAL_SEED, SCENARIOS  # noqa: E402

from compare.stats import mean_ci95  # noqa: E402
from mfg.runs.config import from_mapping  # noqa: E402
from mfg.system.scenario import Scenario  # noqa: E402
from rl.evaluate import evaluate  # noqa: E402
from rl.final_check import TRAINED  # noqa: E402
from rl.mfhppo import PPOTrainer  # noqa: E402
from rl.ppo_policy import PPOPolicy  # noqa: E402
from rl.train_run import resolve_configs  # noqa: E402


def main() -> None:
    torch.set_num_threads(1)
    scen, episodes, name, sets = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4:]
    seed = int(next((s.split("=", 1)[1] for s in sets if s.startswith("seed=")), 0))
    sets = [s for s in sets if not s.startswith("seed=")]
    overrides = [*(f"{k}={v}" for k, v in SCENARIOS[scen].items()), "seed=0",
                 *(f"ppo.{s}" for s in sets)]
    scenario, cfg = resolve_configs("mfhppo", "default", None, overrides)
    t0, load0 = time.perf_counter(), os.getloadavg()[0]
    trainer = PPOTrainer(scenario, cfg, seed)
    while trainer.episodes_done < episodes:
        trainer.iterate()
    ev = from_mapping(Scenario, {**SCENARIOS[scen], "seed": EVAL_SEED})
    t1 = time.perf_counter()
    trained = evaluate(trainer.policy(), ev, EVAL_EPISODES, EVAL_SEED)  # before the check
    t2 = time.perf_counter()
    check = trainer.finish()  # the final check against the warm start (rl/final_check.py)
    train_s = t1 - t0 + time.perf_counter() - t2  # training and the check, not the evaluation
    kept_trained = check is None or check.kept == TRAINED
    ours = trained if kept_trained else evaluate(trainer.policy(), ev, EVAL_EPISODES, EVAL_SEED)
    # the other of (sampled, mode): the config's deterministic_eval decides which "ours" is
    other = evaluate(PPOPolicy(trainer.net, trainer.cfg, not trainer.cfg.deterministic_eval,
                               "other", trainer.matching_weight), ev, EVAL_EPISODES, EVAL_SEED)
    sampled, mode = (other, ours) if trainer.cfg.deterministic_eval else (ours, other)
    teacher = evaluate(trainer.guide.controller(), ev, EVAL_EPISODES, EVAL_SEED)
    d, h = mean_ci95(ours.avg_aoi - teacher.avg_aoi)
    dm, hm = mean_ci95(mode.avg_aoi - teacher.avg_aoi)
    ds, hs = mean_ci95(sampled.avg_aoi - teacher.avg_aoi)
    Path("runs").mkdir(exist_ok=True)
    np.savetxt(f"runs/improve_{scen}_{name}.csv", ours.avg_aoi)
    print(json.dumps({"scenario": scen, "name": name, "episodes": episodes, "seed": seed,
                      "sets": sets,
                      "ours": ours.mean, "ours_ci": ours.ci95, "teacher": teacher.mean,
                      "minus_teacher": d, "ci": h, "pct": 100 * d / teacher.mean,
                      "deterministic_eval": trainer.cfg.deterministic_eval,
                      "mode": mode.mean, "mode_minus_teacher": dm, "mode_ci": hm,
                      "sampled": sampled.mean, "sampled_minus_teacher": ds, "sampled_ci": hs,
                      "trained": trained.mean,
                      "trained_minus_teacher": mean_ci95(trained.avg_aoi - teacher.avg_aoi)[0],
                      "final_check": None if check is None else check.as_dict(),
                      "train_s": train_s, "load": [load0, os.getloadavg()[0]],
                      **({"choice": search.choice}
                         if (search := trainer.teacher_search) is not None else {})}),
          flush=True)


if __name__ == "__main__":
    main()
