"""The PPO learners' training config (MF-HPPO and its baselines): a frozen dataclass, every
field a :func:`mfg.runs.config.setting` (its doc is the ``--help`` text), plus named presets
and the resolution every learner's config goes through (MADQN's dataclass is
:mod:`rl.dqn_config`).

Resolution order: defaults -> preset -> the algorithm's fixed switches -> TOML file -> ``--set``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

from mfg.runs.config import UserInputError, Validated, from_mapping, merge, setting
from rl.guide_parts import (
    AUTO_GUIDE,
    EQUILIBRIUM_TEACHERS,
    GUIDE_SOURCE,
    GUIDE_TEACHERS,
    flown_by,
    guide_parts,
    guided_by,
)

# The hybrid policy's entropy: the joint's (sum) or the paper's product of the two heads'.
ENTROPY_MODES = ("sum", "product")
# Network architectures: the sensor-centric shared network (rl.sensor_net) or the paper's
# literal flat observation and MLP heads (rl.actor_critic).
ARCHITECTURES = ("sensor", "flat")
# Rewards: each UAV's exact one-slot counterfactual of the team cost, or the team's -c(t).
REWARDS = ("difference", "team")
REWARD_DOC = ("Per-UAV reward: 'difference' = the exact one-slot counterfactual of the team cost"
              " (the age UAV i's delivery removed when it alone delivered that sensor), 'team'"
              " = -c(t) for every UAV (the paper). The reported metric is the swarm's AoI"
              " either way.")
# PPO's rewards add 'lasting': the difference reward times the (discounted) slots its removal
# lasts, the exact counterfactual of the episode's team cost (rl.sensor_obs.lasting_reward).
PPO_REWARDS = (*REWARDS, "lasting")
PPO_REWARD_DOC = (REWARD_DOC + " 'lasting' = the difference reward times the (discounted) number"
                  " of slots the removal lasts, until that sensor's next delivery: summed"
                  " over the episode it is the team's AoI, where the one-slot credit"
                  " undiscounted sums to the ages at the horizon.")
# The heading output: relative to the bearing of the chosen sensor, or an absolute angle.
HEADINGS = ("relative", "absolute", "teacher", "toward")
# The headings measured from the equilibrium teacher's (rl/teacher_motion.py): 0 flies it.
TEACHER_HEADINGS = ("teacher", "toward")
# The speed output: v_max sigmoid(u); the same never flying past the chosen sensor in one slot
# (the matching flight's rule); or a learned multiple 2 sigmoid(u) of greedy's myopic best speed
# toward the chosen sensor (a residual around a hand-written flight rule).
SPEEDS = ("free", "arrive", "myopic", "teacher")
# The speeds that can fly the MFG's v*: 'arrive' differs from it only where v* would carry the
# UAV past the chosen sensor within the slot.
GUIDED_SPEEDS = ("free", "arrive", "teacher")
GUIDE_FILTERS = ("none", "advantage", "episode")
# What PPO trains on with announce rounds: every claim of the slot, or its last draw only.
ANNOUNCE_LOGPS = ("claims", "final")


@dataclass(frozen=True)
class PPOConfig(Validated):
    """MF-HPPO and its PPO baselines (paper §V, Table II)."""

    arch: str = setting("sensor", "Network: 'sensor' = per-sensor features, a shared"
                        " permutation-equivariant encoder and a sensor-scoring head"
                        " (rl/sensor_net.py); 'flat' = the paper's literal flat observation"
                        " with MLP heads over J outputs (rl/actor_critic.py).",
                        choices=ARCHITECTURES, source="ours (docs/rl.md)")
    encoder: int = setting(16, "Width of the per-sensor encoder (arch = sensor).", lo=1,
                           hi=4096, source="ours, measured")
    candidates: int = setting(0, "Large swarms: each UAV sees and scores only its K best"
                              " sensors in reach (rl/sensor_topk.py); 0 = every sensor.", lo=0,
                              hi=100000, source="ours (docs/performance.md)")
    reward: str = setting("difference", PPO_REWARD_DOC,
                          choices=PPO_REWARDS, source="ours (docs/rl.md)")
    assignment: str = setting("assigned", "What the network sees of this slot's"
                              " max-weight assignment, which each UAV computes from what it"
                              " observes (arch = sensor; rl/sensor_obs.py): 'none', or a"
                              " '+'-joined list of 'assigned' (1 on the sensor it gives the"
                              " UAV) and 'prices' (the least dual price of each sensor, the"
                              " UAV's slack on it and its marginal value).",
                              source="ours (docs/rl.md)")
    value_norm: bool = setting(True, "Normalise the critic's targets by running mean and std"
                               " (MAPPO's value normalisation).", source="MAPPO")
    target_kl: float = setting(0.01, "Stop the epoch loop once a minibatch's approximate KL"
                               " exceeds 1.5 x this; 0 = never stop early.", lo=0.0, hi=10.0,
                               source="Stable-Baselines3 / CleanRL")
    heading: str = setting("relative", "Heading output: 'relative' = angle from the bearing to"
                           " the chosen sensor (0 flies toward it), 'absolute' = the angle"
                           " itself, 'teacher' = angle from the equilibrium teacher's heading"
                           " (0 flies it; needs guide_teacher = 'mfg' or 'mfg-lookahead'),"
                           " 'toward' = the teacher's heading turned toward the chosen sensor"
                           " by the fraction u (0 flies the teacher, 1 flies at the sensor).",
                           choices=HEADINGS, source="ours (docs/rl.md)")
    speed_bias: float = setting(-3.0, "Initial bias of the raw speed output (speed = v_max"
                                " sigmoid(u)): -3 starts near hovering (0.05 v_max).",
                                lo=-20.0, hi=20.0, source="ours, measured (docs/rl.md)")
    speed: str = setting("free", "Speed output: 'free' = v_max sigmoid(u_s); 'arrive' = the"
                         " same, capped at the distance to the chosen sensor per slot (never"
                         " past it: the matching flight's rule); 'myopic' = 2"
                         " sigmoid(u_s) times greedy's myopic best speed toward the chosen"
                         " sensor (a learned residual around that flight rule; pair it with"
                         " speed_bias = 0, where the multiple is 1); 'teacher': so, of the"
                         " guide_flight_* rule's speed, never past it, or of the equilibrium"
                         " teacher's (guide_teacher = 'mfg' or 'mfg-lookahead').", choices=SPEEDS,
                         source="ours (docs/rl.md)")
    shaping: float = setting(0.0, "Weight k of potential-based reward shaping k (gamma"
                             " Phi(s') - Phi(s)), Phi_i = the age within UAV i's reach"
                             " (sum_j (A_j - S_j) p_ij / scale; Phi = 0 after the last slot);"
                             " rewards moving toward old sensors without changing which"
                             " policies are optimal (Ng et al. 1999). 0 = off.", lo=0.0,
                             hi=1000.0, source="ours (docs/rl.md)")
    announce_rounds: int = setting(0, "Announce-and-revise rounds inside a slot: each UAV"
                                   " broadcasts its chosen sensor (the paper's beacon), a"
                                   " contested sensor stays with the best link and the other"
                                   " claimers draw again from their policy with the kept"
                                   " sensors masked (arch = sensor).", lo=0, hi=16,
                                   source="ours (docs/rl.md)")
    announce_logp: str = setting("claims", "What PPO trains on with announce rounds: 'claims' ="
                                 " the log-probability of every claim a UAV made in the slot"
                                 " (the ones it lost to a better link too, each under the"
                                 " mask it was drawn with); 'final' = the last draw's only"
                                 " (a lost claim then carries no gradient, so nothing stops"
                                 " the policy spreading onto sensors it will lose).",
                                 choices=ANNOUNCE_LOGPS, source='ours (docs/rl.md, "In-slot'
                                 ' coordination")')
    announce_charge: bool = setting(True, "With announce rounds, charge a UAV that keeps a"
                                    " contested sensor with what the best-linked claimer it"
                                    " beat loses by drawing again (expected p (A - S) / scale"
                                    " of that sensor less of its final one), so taking"
                                    " another's sensor in the rounds no longer pays the taker"
                                    " (the difference reward alone leaves that loss out;"
                                    " reward = team has it already and is not charged).",
                                    source='ours (docs/rl.md, "In-slot coordination")')
    use_lstm: bool = setting(True, "LSTM state layer before the heads (paper §V-D).",
                             source="paper §V-D")
    mean_field: bool = setting(True, "Mean field of the other UAVs' last actions in the actors'"
                               " input and the critic (Yang et al. 2018).", source="paper eq. 35")
    shared: bool = setting(True, "One network for all UAVs (parameter sharing, MAPPO-style)"
                           " instead of per-agent networks (arch = flat only).",
                           source="MAPPO; ours, measured")
    embedding: int = setting(0, "Agent-embedding size of a shared network, 0 = none.", lo=0,
                             hi=1024, source="ours")
    link_obs: bool = setting(False, "Append each UAV's link probability p_link(d_ij) to every"
                             " sensor to its observation (the UAV knows where the sensors"
                             " are; SwarmCore's observation has only its own position).",
                             source="ours")
    hidden: int = setting(64, "Width of the hidden layers of actors and critic.", lo=1,
                          hi=65536, source="ours, measured (paper: 256), docs/rl.md")
    layers: int = setting(2, "Hidden layers of actors and critic.", lo=1, hi=16,
                          source="paper Table II")
    lstm_hidden: int = setting(64, "LSTM state size (the paper does not give it).", lo=1,
                               hi=65536, source="ours, measured, docs/rl.md")
    init_log_std: float = setting(0.0, "Initial log-std of the continuous head's speed output"
                                  " (raw units).", lo=-10.0, hi=5.0, source="CleanRL")
    heading_log_std: float = setting(0.0, "Initial log-std of the continuous head's heading"
                                     " output (raw units: the heading's std is pi exp of it,"
                                     " so 0 flies in any direction and -1.5 within about 40"
                                     " degrees of the mean).", lo=-10.0, hi=5.0,
                                     source='ours, measured (docs/rl.md, "Motion where it pays")')
    lr: float = setting(1e-3, "Adam learning rate (actors, critic, LSTM).", lo=0.0, lo_open=True,
                        hi=1.0, source="ours, measured (paper: 3e-4), docs/rl.md")
    adam_eps: float = setting(1e-5, "Adam epsilon.", lo=0.0, lo_open=True, hi=1.0,
                              source="CleanRL")
    gamma: float = setting(0.9, "Discount factor.", lo=0.0, hi=1.0,
                           source="ours, measured (paper: 0.99), docs/rl.md")
    gae_lambda: float = setting(0.9, "GAE lambda.", lo=0.0, hi=1.0,
                                source="ours, measured (CleanRL: 0.95)")
    clip: float = setting(0.2, "PPO clip threshold epsilon.", lo=0.0, lo_open=True, hi=10.0,
                          source="paper Table II")
    epochs: int = setting(4, "PPO epochs per rollout.", lo=1, hi=1000,
                          source="ours, measured (paper: 8)")
    num_minibatches: int = setting(4, "Minibatches per epoch (sequences of seq_len slots).",
                                   lo=1, hi=100000, source="paper Table II (read as 4 minibatches)")
    seq_len: int = setting(0, "Slots per training sequence, 0 for the whole episode; must divide"
                           " episode_slots. A sequence starts from the LSTM state recorded in the"
                           " rollout.", lo=0, hi=100000, source="ours")
    vf_coef: float = setting(0.5, "K1: weight of the critic loss.", lo=0.0, hi=1000.0,
                             source="CleanRL (paper: 0.2)")
    ent_coef: float = setting(0.01, "K2: weight of the entropy bonus.", lo=0.0, hi=1000.0,
                              source="CleanRL (paper: 3)")
    entropy_mode: str = setting("sum", "Hybrid entropy: sum H_c + H_d (the joint's entropy) or"
                                " product H_c * H_d (the paper).", choices=ENTROPY_MODES,
                                source="ours (paper: product)")
    max_grad_norm: float = setting(0.5, "Gradient-norm clip, per agent.", lo=0.0, lo_open=True,
                                   hi=1e6, source="CleanRL")
    update_pairs: int = setting(2**17, "Largest number of (UAV, sensor) pairs of one forward"
                                " and backward pass in the update (arch = sensor): a"
                                " minibatch is split over groups of UAVs and the gradients"
                                " added, so the per-pair activations stay small at large J."
                                " Changes the speed only (the gradient is the same up to"
                                " float rounding).", lo=1, hi=10**9,
                                source="ours, measured (docs/rl.md)")
    num_envs: int = setting(8, "Episodes simulated in parallel per PPO iteration (a rollout is"
                            " one 40-slot episode of each).", lo=1, hi=100000,
                            source="ours, measured (docs/rl.md)")
    log_std_decay: float = setting(0.0, "Annealing of the continuous head's noise: its"
                                   " log-std (heading and speed) is capped, before each"
                                   " rollout, at its initial value minus log_std_decay x"
                                   " min(1, episodes / log_std_decay_episodes), so the sampled"
                                   " policy approaches its mode; 0 = off (learned freely).",
                                   lo=0.0, hi=20.0,
                                   source='ours, measured (docs/rl.md, "Motion where it pays")')
    log_std_decay_episodes: int = setting(800, "Training episodes over which the log-std cap"
                                          " of log_std_decay falls to its lowest.", lo=1,
                                          hi=10**8, source="ours")
    deterministic_eval: bool = setting(False, "Evaluate with the mean speed/heading and the most"
                                       " likely sensor instead of sampling.", source="ours")
    # ----- guided by the solved mean field (issue 15, rl/guide.py) -----
    guide: str = setting("auto", "Learning guided by a teacher: 'auto' (its own episodes"
                         " choose unguided or warm+kl toward the best teacher:"
                         " rl/auto_guide.py), 'none', or a"
                         " '+'-joined list of 'warm' (behaviour-clone the MFG controller"
                         " before PPO), 'kl' (KL + L2 toward the MFG policy in the loss,"
                         " annealed), 'value' (the HJB value u(x, t) as a shaping potential);"
                         " needs guide_solution.", source='ours (docs/reports/learner_auto.md)')
    guide_solution: str = setting("", "The solve-mfg results folder (or its solution.npz) that"
                                  " guides the learner; it must be solved for this scenario"
                                  " (all settings but the seed, and the same sensors).",
                                  source=GUIDE_SOURCE)
    guide_teacher: str = setting("mfg", "Whom 'warm' and 'kl' imitate: 'mfg' = the controller"
                                 " of guide_solution ('mfg-lookahead': with the lookahead"
                                 " motion, rl/mfg_motion.py); 'flight' = the matching heuristic"
                                 " flying toward its assigned sensor at guide_flight_speed"
                                 " v_max (no solution needed); 'flight-auto' = the same by"
                                 " the best of the fixed fractions 0, 0.05, ..., 0.5 and"
                                 " 45 two-speed rules (rl/guide.py TEACHER_RULES) on 32"
                                 " episodes of its own stream.", choices=GUIDE_TEACHERS,
                                 acts_with=guided_by("warm", "kl"),
                                 source='ours (docs/rl.md, "Motion where it pays")')
    guide_flight_speed: float = setting(0.25, "The 'flight' teacher's speed toward its"
                                        " assigned sensor, fraction of v_max.", lo=0.0,
                                        hi=1.0, acts_with=flown_by("flight"),
                                        source='ours (docs/rl.md, "Motion where it'
                                        ' pays": the best fraction on the 2500 m field and'
                                        ' the depot)')
    guide_flight_far_distance: float = setting(0.0, "The 'flight' teacher flies at"
                                               " guide_flight_far_speed while its sensor lies"
                                               " farther than this, m (0: one speed).",
                                               lo=0.0, hi=1e6, acts_with=flown_by("flight"),
                                               source="ours")
    guide_flight_far_speed: float = setting(0.4, "The 'flight' teacher's speed beyond"
                                            " guide_flight_far_distance, fraction of v_max.",
                                            lo=0.0, hi=1.0, acts_with=flown_by("flight"),
                                            source="ours")
    guide_lookahead_horizon: int = setting(8, "The 'mfg-lookahead' teacher's horizon h, slots"
                                           " of realised gain before the equilibrium's value"
                                           " (rl/mfg_motion.py; 8 is evaluate-mfg's).",
                                           lo=0, hi=10_000, acts_with=flown_by("mfg-lookahead"),
                                           source='ours (docs/mfg.md, "The controller\'s'
                                           ' motion on the 2500 m field")')
    guide_coef: float = setting(1.0, "Weight of the 'kl' regulariser at the start (KL over the"
                                " sensors + L2 of the continuous head).", lo=0.0, hi=1000.0,
                                acts_with=guided_by("kl"),
                                source=GUIDE_SOURCE)
    guide_anneal: int = setting(400, "Training episodes over which the 'kl' weight falls"
                                " linearly to 0; 0 = constant.", lo=0, hi=10**8,
                                acts_with=guided_by("kl"),
                                source=GUIDE_SOURCE)
    guide_filter: str = setting("none", "Where 'kl' applies: 'none' everywhere; 'advantage'"
                                " where the sampled action's advantage is <= 0; 'episode' in"
                                " the episodes the teacher, flown on them, scored lower.",
                                choices=GUIDE_FILTERS, source="ours")
    guide_motion_weight: float = setting(1.0, "Weight of the continuous head's L2 toward v*"
                                         " beside the KL over the sensors, in 'kl' and 'warm'"
                                         " (0: imitate the polling rule only, where the"
                                         " equilibrium's flight is not worth imitating).",
                                         lo=0.0, hi=1000.0, acts_with=guided_by("warm", "kl"),
                                         source=GUIDE_SOURCE)
    guide_value_weight: float = setting(1.0, "Weight k of the 'value' shaping k (gamma Phi(s')"
                                        " - Phi(s)), Phi_i = -u(x_i, t) J / scale.", lo=0.0,
                                        lo_open=True, hi=1000.0, acts_with=guided_by("value"),
                                        source=GUIDE_SOURCE)
    guide_bc_episodes: int = setting(16, "'warm': episodes of the MFG controller to clone.",
                                     lo=1, hi=100000, acts_with=guided_by("warm"),
                                     source=GUIDE_SOURCE)
    guide_bc_steps: int = setting(200, "'warm': gradient steps of behaviour cloning (each on"
                                  " num_envs / num_minibatches of those episodes).", lo=1,
                                  hi=10**6,
                                  acts_with=guided_by("warm"),
                                  source=GUIDE_SOURCE)
    guide_final_check: int = setting(128, "'warm': at the end of training the trained policy"
                                     " and its warm start (the teacher's clone) fly this many"
                                     " episodes of the trainer's own stream; the warm start is"
                                     " kept where the paired 95% CI of its difference lies"
                                     " below 0 (0: keep the trained one).",
                                     lo=0, hi=100000, acts_with=guided_by("warm"),
                                     source="ours")

    def sequence_length(self, episode_slots: int) -> int:
        """Slots per training sequence: ``seq_len``, or the whole episode when it is 0."""
        return self.seq_len or episode_slots

    def check(self) -> None:
        """Refuse combinations that cannot work (per-agent sensor networks, announce rounds or link
        features on the wrong architecture, a final check with no CI)."""
        if self.guide_final_check == 1:
            raise UserInputError("guide_final_check = 1 is out of range: allowed 0 (off) or"
                                 " [2, 100000] (its paired 95% CI needs two episodes)")
        if self.arch == "sensor" and not self.shared:
            raise UserInputError("shared = false (per-agent networks) needs arch = 'flat': the"
                                 " sensor-centric network is one network for every UAV")
        if self.arch == "flat" and self.announce_rounds:
            raise UserInputError(f"announce_rounds = {self.announce_rounds} needs arch ="
                                 " 'sensor' (the flat observation has no announcements)")
        if self.arch == "sensor" and self.link_obs:
            raise UserInputError("link_obs = true applies to arch = 'flat' (the sensor-centric"
                                 " observation has the links already)")
        if self.candidates and (self.arch != "sensor" or self.announce_rounds or "prices" in
                                assignment_groups(self.assignment) or guide_parts(self.guide)):
            raise UserInputError(f"candidates = {self.candidates} needs arch = 'sensor', no"
                                 " announce rounds, no guide and no 'prices' assignment group")
        assignment_groups(self.assignment)
        self._check_guide()

    def _check_guide(self) -> None:
        if self.heading in TEACHER_HEADINGS and (
                not guide_parts(self.guide) or self.guide_teacher not in EQUILIBRIUM_TEACHERS):
            raise UserInputError(f"heading = {self.heading!r} is measured from the equilibrium"
                                 " teacher's heading: it needs guide = warm, kl or both and"
                                 " guide_teacher = 'mfg' or 'mfg-lookahead'")
        if not guide_parts(self.guide):  # 'auto' is settled before training (rl/auto_guide.py)
            if self.guide_solution and self.guide != AUTO_GUIDE:
                raise UserInputError(f"guide_solution = {self.guide_solution!r} is set but"
                                     " guide = 'none': choose the guide's parts too")
            return
        if self.guide_teacher not in EQUILIBRIUM_TEACHERS:
            if "value" in guide_parts(self.guide) or self.guide_solution:
                raise UserInputError(f"guide_teacher = {self.guide_teacher!r} has no solution:"
                                     " guide = 'value' and guide_solution need guide_teacher"
                                     " = 'mfg'")
        elif not self.guide_solution:
            raise UserInputError(f"guide = {self.guide!r} needs guide_solution = the folder of"
                                 " a solve-mfg run for this scenario")
        if self.arch != "sensor" or self.speed not in GUIDED_SPEEDS:
            raise UserInputError(f"guide = {self.guide!r} needs arch = 'sensor' and speed ="
                                 " 'free' or 'arrive' (the MFG targets are read from the"
                                 " sensor-centric observation; a myopic speed cannot fly v*)")

    def check_scenario(self, episode_slots: int) -> None:
        """Refuse a seq_len that does not divide the episode, or more minibatches than a rollout has
        sequences."""
        if episode_slots % self.sequence_length(episode_slots):
            raise UserInputError(f"seq_len = {self.seq_len} must divide episode_slots ="
                                 f" {episode_slots}")
        seqs = (episode_slots // self.sequence_length(episode_slots)) * self.num_envs
        if self.num_minibatches > seqs:
            raise UserInputError(f"num_minibatches = {self.num_minibatches} exceeds the {seqs}"
                                 " sequences of a rollout (num_envs * episode_slots / seq_len)")


def assignment_groups(spec: str) -> tuple[str, ...]:
    """The assignment feature groups a ``ppo.assignment`` string names (() for 'none')."""
    from rl.sensor_obs import ASSIGNMENT_GROUPS

    if spec == "none":
        return ()
    parts = tuple(spec.split("+"))
    bad = [p for p in parts if p not in ASSIGNMENT_GROUPS]
    if bad or len(set(parts)) != len(parts):
        raise UserInputError(f"assignment = {spec!r}: expected 'none' or a '+'-joined list of"
                             " distinct " + ", ".join(map(repr, ASSIGNMENT_GROUPS)))
    return parts


PPO_ALGOS: dict[str, dict[str, Any]] = {
    "mfhppo": {"use_lstm": True, "mean_field": True},
    "mfhppo-nolstm": {"use_lstm": False, "mean_field": True},
    "ppo": {"use_lstm": False, "mean_field": False},
}

# The paper's literal design (flat observation, per-agent networks, team reward, absolute
# heading from a standing start): the ablation baseline of docs/rl.md, with the PPO settings
# this project measured for it before the sensor-centric design.
LITERAL = {"arch": "flat", "shared": False, "embedding": 8, "reward": "team",
           "value_norm": False, "target_kl": 0.0, "heading": "absolute", "speed_bias": 0.0,
           "lstm_hidden": 32, "lr": 1e-3, "epochs": 8, "num_envs": 16}

PRESETS: dict[str, dict[str, Any]] = {
    "default": {},
    "literal": LITERAL,
    # In-slot coordination through the beacons: 4 announce-and-revise rounds (trained on every
    # claim, the taker of a contested sensor charged the displaced UAV's loss: the defaults of
    # announce_logp / announce_charge), with the motion settings of "Motion where it pays" at
    # the default's near-hovering start (0.05 v_max toward the chosen sensor, its noise
    # annealed): at the paper's scale they take it below the matching heuristic (docs/rl.md,
    # "Announce rounds at the paper's scale").
    "announce": {"announce_rounds": 4, "speed": "arrive", "heading_log_std": -1.5,
                 "init_log_std": -1.0, "log_std_decay": 1.0},
    # + speed as a learned multiple of greedy's myopic flight speed toward the chosen sensor.
    "announce-myopic": {"announce_rounds": 4, "speed": "myopic", "speed_bias": 0.0},
    # Behaviour-clone the MFG controller before PPO (issue 15): ahead of the unguided learner
    # at the paper's scale in the one seed measured (docs/rl.md); name the solution with
    # ppo.guide_solution.
    "warm": {"guide": "warm"},
    # Table II of the paper on the sensor-centric network; "mini batch size 4" of a 40-slot
    # rollout read as 4 minibatches of 10-slot sequences (each starting from its recorded LSTM
    # state), one episode per iteration; "2 x 256" are the heads and the LSTM (the per-sensor
    # encoder keeps its own width).
    "paper": {"lr": 3e-4, "hidden": 256, "layers": 2, "lstm_hidden": 256, "clip": 0.2,
              "gamma": 0.99, "gae_lambda": 0.95, "epochs": 8, "num_envs": 1, "num_minibatches": 4,
              "seq_len": 10,
              "vf_coef": 0.2, "ent_coef": 3.0, "entropy_mode": "product"},
    # The paper's Table II on its literal design (what this project ran before issue 10).
    "paper-literal": {**LITERAL, "lr": 3e-4, "hidden": 256, "layers": 2, "lstm_hidden": 256,
                      "clip": 0.2, "gamma": 0.99, "gae_lambda": 0.95, "epochs": 8,
                      "num_envs": 1, "num_minibatches": 4, "seq_len": 10, "vf_coef": 0.2,
                      "ent_coef": 3.0, "entropy_mode": "product"},
}
PAPER_EPISODES = 3000


def preset_settings(cls: type, preset: str, fixed: Mapping[str, Any]) -> dict[str, Any]:
    """The settings beneath a file's: the preset's (those ``cls`` has), then the algorithm's
    fixed switches."""
    if preset not in PRESETS:
        raise UserInputError(f"--preset {preset!r} is unknown: expected one of "
                             + ", ".join(PRESETS))
    names = {f.name for f in fields(cls)}
    return merge({k: v for k, v in PRESETS[preset].items() if k in names}, fixed)


def resolve(cls: type, preset: str, fixed: dict[str, Any], data: dict[str, Any],
            prefix: str = "") -> Any:
    """Defaults -> preset -> fixed switches of the algorithm -> file/--set ``data``."""
    base = preset_settings(cls, preset, fixed)
    for key in fixed:
        if key in data:
            raise UserInputError(f"{key} is fixed by the algorithm; choose another --algo")
    return from_mapping(cls, merge(base, data), prefix=prefix)
