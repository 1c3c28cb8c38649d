"""Seconds per MF-HPPO training episode of the paper's literal design (flat observation,
per-agent networks; presets ``literal`` and ``paper-literal``) on the paper's scenario
(I = 30, J = 100, 40 slots): our per-agent networks computed batched, beside a
straightforward implementation measured in the same run (one nn.Module per agent in a
Python loop, the LSTM stepped slot by slot with nn.LSTMCell, as most public code does). Same
hyper-parameters, same PPO math, one thread.

    python benchmarks/train_bench.py                   # paper-literal (Table II networks)
    python benchmarks/train_bench.py --preset literal

(The default sensor-centric learner is one shared network: its cost is in
``benchmarks/learner_targets.py``.)

    python benchmarks/train_bench.py --scaling          # issue 22's cost targets

``--scaling`` times the default learners instead: MF-HPPO (``ppo`` preset ``default``) and
MADQN at I = 20 and J = 100, 200, 300, 400 (the paper's Fig. 3b), each point in its own process
(so each peak RSS is its own), one torch thread, and prints seconds per training episode, the
ratios J = 400 / J = 100 (target <= 4.5) and MADQN / MF-HPPO at equal J (target <= 3), the peak
memory (target < 2 GB at J = 400), the CPU-hours of Fig. 3b at the paper's budget (five seeds,
3000 episodes of each learner at each J; target <= 24) and the load beside each line.
``--madqn-set KEY=VALUE`` (repeatable) times MADQN with other settings, e.g.
``--madqn-set train_every=1`` for its old update frequency; ``--sensors-list 100,400`` times
fewer points.

Prints seconds per episode of both, their ratio, the projected time of the paper's 3000-episode
run, and peak memory (ru_maxrss) of our trainer, which runs first.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from dataclasses import replace

import numpy as np
import torch
from torch import nn

from mfg.runs.config import UserInputError, from_mapping
from mfg.runs.machine import with_load
from mfg.system.scenario import Scenario
from rl.actions import env_action
from rl.actor_critic import split_observation
from rl.core import SwarmCore
from rl.distributions import HybridDistribution
from rl.dqn_config import DQNConfig
from rl.gae import gae
from rl.madqn import DQNTrainer
from rl.mfhppo import PPOTrainer
from rl.ppo import normalise, ppo_clip_loss
from rl.train_config import PPO_ALGOS, PPOConfig, resolve
from rl.train_run import keep_freed_memory

SCALING_SENSORS = (100, 200, 300, 400)  # J at I = 20: the paper's Fig. 3b
SCALING_UAVS = 20
# the paper's budget of Fig. 3b: five seeds of 3000 training episodes per learner and J
BUDGET_SEEDS, BUDGET_EPISODES, BUDGET_TARGET_H = 5, 3000, 24.0


def mlp(inp: int, hidden: int, layers: int, out: int) -> nn.Sequential:
    mods: list[nn.Module] = []
    for k in range(layers):
        mods += [nn.Linear(inp if k == 0 else hidden, hidden), nn.ReLU()]
    return nn.Sequential(*mods, nn.Linear(hidden, out))


class NaiveAgent(nn.Module):
    """One UAV's MF-HPPO networks as separate modules."""

    def __init__(self, j: int, cfg: PPOConfig) -> None:
        super().__init__()
        mf, local = 3 + j, 2 + j + 1
        self.lstm = nn.LSTMCell(local + mf, cfg.lstm_hidden)
        self.actor_c = mlp(cfg.lstm_hidden, cfg.hidden, cfg.layers, 2)
        self.actor_d = mlp(cfg.lstm_hidden, cfg.hidden, cfg.layers, j)
        self.critic = mlp(cfg.lstm_hidden + mf, cfg.hidden, cfg.layers, 1)
        self.log_std = nn.Parameter(torch.zeros(2))

    def step(self, obs: torch.Tensor, mf: torch.Tensor, state):
        h, c = self.lstm(obs, state)
        dist = HybridDistribution(self.actor_c(h), self.log_std, self.actor_d(h))
        return dist, self.critic(torch.cat([h, mf], -1)).squeeze(-1), (h, c)


def naive_episode(agents, opt, core: SwarmCore, rng, gen, cfg: PPOConfig) -> None:
    """One PPO iteration (``num_envs`` episodes) the straightforward way."""
    sc, j, hid, batch = core.scenario, core.num_sensors, cfg.lstm_hidden, core.batch_size
    steps = sc.episode_slots
    core.reset(rng)
    states = [(torch.zeros(batch, hid), torch.zeros(batch, hid)) for _ in agents]
    buf = {k: [[] for _ in agents] for k in ("x", "mf", "u", "s", "logp", "v", "h", "c")}
    rewards = []
    with torch.no_grad():
        for _t in range(steps):
            obs = torch.from_numpy(core.observations())  # (B, I, D)
            us, ss = [], []
            for i, ag in enumerate(agents):  # a Python loop over agents
                local, mf = split_observation(obs[:, i], j)
                x = torch.cat([local, mf], -1)
                buf["h"][i].append(states[i][0])
                buf["c"][i].append(states[i][1])
                dist, v, states[i] = ag.step(x, mf, states[i])
                u, s = dist.sample(gen)
                for k, val in (("x", x), ("mf", mf), ("u", u), ("s", s),
                               ("logp", dist.log_prob(u, s)), ("v", v)):
                    buf[k][i].append(val)
                us.append(u)
                ss.append(s)
            u = torch.stack(us, 0)  # (I, B, 2)
            s = torch.stack(ss, 0)
            heading, speed, sensor = env_action(core, u, s)
            rewards.append(torch.from_numpy(-core.step(heading, speed, sensor).cost
                                            / core.aoi_scale).float())
    reward = torch.stack(rewards)  # (T, B)
    dones = torch.zeros(steps, 1, dtype=torch.bool)
    dones[-1] = True
    data = []
    for i in range(len(agents)):
        v = torch.stack(buf["v"][i])
        data.append(gae(reward, v, dones, torch.zeros(batch), cfg.gamma, cfg.gae_lambda))
    seq = cfg.sequence_length(steps)
    starts = range(0, steps, seq)
    seqs = [(k, b) for k in starts for b in range(batch)]
    for _epoch in range(cfg.epochs):
        order = torch.randperm(len(seqs), generator=gen)
        for mb in order.chunk(cfg.num_minibatches):
            loss = torch.zeros(())
            for i, ag in enumerate(agents):  # loop over agents ...
                for q in mb.tolist():
                    k, b = seqs[q]
                    idx = range(k, k + seq)
                    state = (buf["h"][i][k][b:b + 1], buf["c"][i][k][b:b + 1])
                    logps, vals, ents = [], [], []
                    for t in idx:  # ... over sequences and over slots, one LSTMCell call each
                        dist, v, state = ag.step(buf["x"][i][t][b:b + 1],
                                                 buf["mf"][i][t][b:b + 1], state)
                        logps.append(dist.log_prob(buf["u"][i][t][b:b + 1],
                                                   buf["s"][i][t][b:b + 1]))
                        vals.append(v)
                        ents.append(dist.entropy(cfg.entropy_mode))
                    adv, ret = data[i][0][list(idx), b], data[i][1][list(idx), b]
                    old = torch.cat([buf["logp"][i][t][b:b + 1] for t in idx])
                    pg, _ = ppo_clip_loss(torch.cat(logps), old, normalise(adv), cfg.clip)
                    vl = 0.5 * (torch.cat(vals) - ret).pow(2)
                    loss = loss + (pg + cfg.vf_coef * vl - cfg.ent_coef * torch.cat(ents)).mean()
            opt.zero_grad()
            loss.backward()
            for ag in agents:
                nn.utils.clip_grad_norm_(ag.parameters(), cfg.max_grad_norm)
            opt.step()


def madqn_config(sets: list[str]) -> DQNConfig:
    """MADQN's defaults with ``KEY=VALUE`` overrides (``--madqn-set``), range-checked."""
    data = {}
    for item in sets:
        key, eq, value = item.partition("=")
        if not eq:
            raise UserInputError(f"--madqn-set {item!r}: expected KEY=VALUE")
        data[key.strip()] = value.strip()
    return from_mapping(DQNConfig, data, prefix="madqn.")


def time_one(algo: str, sensors: int, episodes: int, madqn_sets: list[str] | None = None
             ) -> dict[str, float]:
    """Seconds per training episode of the default ``algo`` (mfhppo or madqn, with
    ``madqn_sets``) at I = 20 and ``sensors``, timed after one warm-up iteration; MADQN's
    replay is filled first (``learning_starts`` = 0 would change its schedule, so its warm-up
    runs until it learns at its steady rate), so both are timed at their steady cost per
    episode."""
    sc = Scenario(num_uavs=SCALING_UAVS, num_sensors=sensors, seed=0)
    if algo == "mfhppo":
        trainer = PPOTrainer(sc, resolve(PPOConfig, "default", PPO_ALGOS["mfhppo"], {}), 0)
    else:
        trainer = DQNTrainer(sc, madqn_config(madqn_sets or []), 0, episodes=3000)
    per_it = trainer.episodes_per_iteration
    trainer.iterate()
    while algo == "madqn" and trainer.replay.size < trainer.cfg.learning_starts:
        trainer.iterate()  # until every later slot takes a gradient step
    its = max(1, episodes // per_it)
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(its):
        trainer.iterate()
    # CPU seconds beside the wall clock: on a shared machine they move less with the load
    return {"s_per_episode": (time.perf_counter() - t0) / (its * per_it),
            "cpu_per_episode": (time.process_time() - c0) / (its * per_it),
            "peak_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20}


def scaling(episodes: int, madqn_episodes: int, sensors: tuple[int, ...],
            madqn_sets: list[str]) -> None:
    """Issue 22's cost targets, every point in its own process of this script (one at a time):
    ``episodes`` timed episodes of MF-HPPO per point, ``madqn_episodes`` of MADQN."""
    runs = [("mfhppo", j) for j in sensors] + [("madqn", j) for j in sensors]
    sets = [a for s in madqn_sets for a in ("--madqn-set", s)]
    print(with_load(f"I = {SCALING_UAVS}, J = {', '.join(map(str, sensors))}; {episodes} timed"
                    f" episodes per MF-HPPO point, {madqn_episodes} per MADQN point, default"
                    f" presets{' with madqn ' + ' '.join(madqn_sets) if madqn_sets else ''},"
                    " one torch thread"))
    out: dict[tuple[str, int], dict[str, float]] = {}
    for algo, j in runs:
        done = subprocess.run([sys.executable, __file__, "--one", algo, "--sensors", str(j),
                               "--episodes", str(episodes if algo == "mfhppo" else madqn_episodes),
                               *(sets if algo == "madqn" else [])],
                              capture_output=True, text=True, check=True)
        out[algo, j] = json.loads(done.stdout.strip().splitlines()[-1])
        print(with_load(f"  {algo:7s} J = {j:3d}: {out[algo, j]['s_per_episode']:.3f} s/episode"
                        f" ({out[algo, j]['cpu_per_episode']:.3f} CPU s), peak"
                        f" {out[algo, j]['peak_gb']:.2f} GB"), flush=True)
    lo, hi = sensors[0], sensors[-1]
    for key, what in (("s_per_episode", "wall"), ("cpu_per_episode", "CPU")):
        ppo = {j: out["mfhppo", j][key] for j in sensors}
        if hi != lo:
            print(f"MF-HPPO J = {hi} / J = {lo}: {ppo[hi] / ppo[lo]:.2f}x per episode, {what}"
                  f" time (target <= 4.5; the work grows {hi / lo:.0f}x)")
        for j in sensors:
            ratio = out["madqn", j][key] / ppo[j]
            print(f"MADQN / MF-HPPO at J = {j}: {ratio:.2f}x per episode, {what} time (target"
                  " <= 3)")
    print(f"peak memory at J = {hi}: MF-HPPO {out['mfhppo', hi]['peak_gb']:.2f} GB, MADQN"
          f" {out['madqn', hi]['peak_gb']:.2f} GB (target < 2)")
    if sensors == SCALING_SENSORS:
        per_episode = sum(out[a, j]["cpu_per_episode"] for a in ("mfhppo", "madqn")
                          for j in sensors)
        hours = BUDGET_SEEDS * BUDGET_EPISODES * per_episode / 3600
        print(with_load(f"Fig. 3b at the paper's budget ({BUDGET_SEEDS} seeds x"
                        f" {BUDGET_EPISODES} episodes of MF-HPPO and of MADQN at each J):"
                        f" {per_episode:.3f} CPU s per episode summed over the J and learners"
                        f" -> {hours:.1f} CPU-hours of training (target <= {BUDGET_TARGET_H:.0f}:"
                        f" {'met' if hours <= BUDGET_TARGET_H else 'MISSED'})"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scaling", action="store_true",
                    help="issue 22's cost targets of the default learners (module doc)")
    ap.add_argument("--madqn-episodes", type=int, default=16,
                    help="--scaling: timed MADQN episodes per point (one iteration)")
    ap.add_argument("--madqn-set", action="append", default=[], metavar="KEY=VALUE",
                    help="--scaling: a MADQN setting other than its default (repeatable)")
    ap.add_argument("--sensors-list", default=",".join(map(str, SCALING_SENSORS)),
                    help="--scaling: the J to time, comma-separated (default: Fig. 3b's)")
    ap.add_argument("--one", choices=("mfhppo", "madqn"), help=argparse.SUPPRESS)
    ap.add_argument("--preset", default="paper-literal", choices=("literal", "paper-literal"))
    ap.add_argument("--uavs", type=int, default=30)
    ap.add_argument("--sensors", type=int, default=100)
    ap.add_argument("--episodes", type=int, default=6, help="timed episodes of ours")
    ap.add_argument("--naive-episodes", type=int, default=2, help="timed episodes, naive")
    ap.add_argument("--num-envs", type=int, default=None,
                    help="override the preset's episodes per iteration (both implementations)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    keep_freed_memory()  # as train-rl runs: the cost measured is a training run's
    try:
        madqn_config(args.madqn_set)  # a bad setting fails here, in one line
        sensors = tuple(int(v) for v in args.sensors_list.split(","))
    except UserInputError as exc:
        ap.error(str(exc))
    except ValueError:
        ap.error(f"--sensors-list {args.sensors_list!r}: expected integers in [1, 100000],"
                 " comma-separated")
    if not sensors or min(sensors) < 1 or max(sensors) > 100000:
        ap.error(f"--sensors-list {args.sensors_list!r}: allowed J in [1, 100000]")
    if args.one:  # one point of --scaling, in its own process
        print(json.dumps(time_one(args.one, args.sensors, args.episodes, args.madqn_set)))
        return
    if args.scaling:
        scaling(args.episodes, args.madqn_episodes, tuple(sorted(sensors)), args.madqn_set)
        return
    sc = Scenario(num_uavs=args.uavs, num_sensors=args.sensors, episode_slots=40)
    extra = {} if args.num_envs is None else {"num_envs": args.num_envs}
    cfg = resolve(PPOConfig, args.preset, PPO_ALGOS["mfhppo"], extra)
    print(f"scenario I={sc.num_uavs} J={sc.num_sensors} slots={sc.episode_slots};"
          f" preset {args.preset}: hidden {cfg.layers}x{cfg.hidden}, LSTM {cfg.lstm_hidden},"
          f" {cfg.epochs} epochs, {cfg.num_minibatches} minibatches, num_envs {cfg.num_envs},"
          f" seq_len {cfg.seq_len or 'episode'}; torch threads {torch.get_num_threads()}")

    trainer = PPOTrainer(sc, cfg, seed=0)
    trainer.iterate()  # warm-up
    t0 = time.perf_counter()
    its = max(1, args.episodes // cfg.num_envs)
    for _ in range(its):
        trainer.iterate()
    ours = (time.perf_counter() - t0) / (its * cfg.num_envs)
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(with_load(f"ours (batched per-agent networks): {ours:.3f} s/episode"
                    f"  -> 3000 episodes in {3000 * ours / 60:.1f} min; peak RSS"
                    f" {peak_mb:.0f} MB"))

    naive_cfg = cfg
    torch.manual_seed(0)
    agents = [NaiveAgent(sc.num_sensors, naive_cfg) for _ in range(sc.num_uavs)]
    opt = torch.optim.Adam([p for a in agents for p in a.parameters()], lr=cfg.lr, eps=1e-5)
    core = SwarmCore(sc, cfg.num_envs)
    rng, gen = np.random.default_rng(0), torch.Generator().manual_seed(0)
    naive_episode(agents, opt, core, rng, gen, replace(naive_cfg, epochs=1))  # warm-up
    t0 = time.perf_counter()
    nits = max(1, args.naive_episodes // cfg.num_envs)
    for _ in range(nits):
        naive_episode(agents, opt, core, rng, gen, naive_cfg)
    naive = (time.perf_counter() - t0) / (nits * cfg.num_envs)
    print(with_load(f"straightforward (loop over agents, per-step LSTMCell): {naive:.3f}"
                    f" s/episode  -> 3000 episodes in {3000 * naive / 60:.1f} min"))
    print(with_load(f"speed-up: {naive / ours:.1f}x"))


if __name__ == "__main__":
    main()
