"""Per-agent batched networks against a loop over separate torch modules; the LSTM's
sequence, recorded-state and reset handling; the rollout cut into sequences."""

import pytest
import torch
from torch import nn

from mfg.system.scenario import Scenario
from rl.actor_critic import ActorCritic, clip_grad_per_agent
from rl.buffer import Rollout, to_sequences
from rl.networks import AgentLinear, AgentLSTM, AgentMLP

torch.set_num_threads(1)


def _linear_from(layer: AgentLinear, i: int) -> nn.Linear:
    ref = nn.Linear(*layer.weight.shape[1:]).double()
    with torch.no_grad():
        ref.weight.copy_(layer.weight[i].T)
        ref.bias.copy_(layer.bias[i, 0])
    return ref


def _lstm_from(lstm: AgentLSTM, i: int) -> nn.LSTM:
    ref = nn.LSTM(lstm.weight_ih.shape[1], lstm.hidden_size).double()
    with torch.no_grad():
        ref.weight_ih_l0.copy_(lstm.weight_ih[i].T)
        ref.weight_hh_l0.copy_(lstm.weight_hh[i].T)
        ref.bias_ih_l0.copy_(lstm.bias[i, 0])
        ref.bias_hh_l0.zero_()
    return ref


def test_agent_mlp_equals_loop_over_separate_networks():
    torch.manual_seed(0)
    agents, n, d = 5, 7, 6
    mlp = AgentMLP(agents, d, (16, 12), 3).double()
    x = torch.randn(agents, n, d, dtype=torch.float64)
    out = mlp(x)
    for i in range(agents):
        layers = [_linear_from(lay, i) for lay in mlp.hidden]
        h = x[i]
        for lay in layers:
            h = torch.relu(lay(h))
        assert torch.allclose(out[i], _linear_from(mlp.out, i)(h), atol=1e-12)
    # Each agent's output depends on its own weights only.
    loss = out[2].sum()
    loss.backward()
    g = mlp.hidden[0].weight.grad
    assert g[2].abs().sum() > 0 and g[[0, 1, 3, 4]].abs().sum() == 0


def test_shared_layer_applies_one_weight_to_every_agent():
    torch.manual_seed(1)
    lay = AgentLinear(4, 3, 2, shared=True).double()
    x = torch.randn(4, 5, 3, dtype=torch.float64)
    ref = _linear_from(lay, 0)
    assert torch.allclose(lay(x), ref(x), atol=1e-12)


def test_agent_lstm_equals_nn_lstm_per_agent():
    torch.manual_seed(2)
    steps, agents, n, d, hid = 9, 4, 3, 5, 6
    lstm = AgentLSTM(agents, d, hid).double()
    with torch.no_grad():
        lstm.bias.normal_()
    x = torch.randn(steps, agents, n, d, dtype=torch.float64)
    h0 = torch.randn(agents, n, hid, dtype=torch.float64)
    c0 = torch.randn(agents, n, hid, dtype=torch.float64)
    out, (h, c) = lstm(x, (h0, c0))
    for i in range(agents):
        ref_out, (rh, rc) = _lstm_from(lstm, i)(x[:, i], (h0[i:i + 1], c0[i:i + 1]))
        assert torch.allclose(out[:, i], ref_out, atol=1e-12)
        assert torch.allclose(h[i], rh[0], atol=1e-12) and torch.allclose(c[i], rc[0], atol=1e-12)


def test_lstm_resets_where_episodes_start():
    """A sequence with a start flag at step 4 equals two separate runs, the second from zero."""
    torch.manual_seed(3)
    steps, agents, n, d, hid = 8, 3, 2, 4, 5
    lstm = AgentLSTM(agents, d, hid).double()
    x = torch.randn(steps, agents, n, d, dtype=torch.float64)
    h0 = torch.randn(agents, n, hid, dtype=torch.float64)
    starts = torch.zeros(steps, n, dtype=torch.bool)
    starts[4, 1] = True  # only sequence 1 starts a new episode at step 4
    out, _ = lstm(x, (h0, h0.clone()), starts)
    first, state = lstm(x[:4], (h0, h0.clone()))
    cont, _ = lstm(x[4:], state)
    fresh, _ = lstm(x[4:], lstm.initial_state(n))
    assert torch.allclose(out[:4], first)
    assert torch.allclose(out[4:, :, 0], cont[:, :, 0])  # no reset: carries the state on
    assert torch.allclose(out[4:, :, 1], fresh[:, :, 1])  # reset: as from the zero state
    assert not torch.allclose(cont[:, :, 1], fresh[:, :, 1])


def test_sequences_resume_from_the_recorded_state():
    """Cutting a rollout into chunks, each run from its recorded state, reproduces the
    values and log-probabilities of stepping the whole episode one slot at a time."""
    torch.manual_seed(4)
    sc = Scenario(num_uavs=3, num_sensors=4)
    net = ActorCritic(3, 4, hidden=8, lstm_hidden=6).double()
    steps, batch, dim = 12, 2, 2 + 4 + 7 + 1
    obs = torch.rand(steps, 3, batch, dim, dtype=torch.float64)
    state = net.initial_state(batch)
    state = (state[0].double(), state[1].double())
    rec = {k: [] for k in ("h", "c", "value", "logp", "u", "sensor")}
    gen = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for t in range(steps):
            rec["h"].append(state[0])
            rec["c"].append(state[1])
            dist, value, state = net(obs[t:t + 1], state)
            u, sensor = dist.sample(gen)
            rec["u"].append(u[0])
            rec["sensor"].append(sensor[0])
            rec["logp"].append(dist.log_prob(u, sensor)[0])
            rec["value"].append(value[0])
    starts = torch.zeros(steps, batch, dtype=torch.bool)
    starts[0] = True
    zeros = torch.zeros(steps, 3, batch, dtype=torch.float64)
    roll = Rollout(obs=obs, reward=torch.zeros(steps, batch), starts=starts, advantages=zeros,
                   returns=zeros, **{k: torch.stack(v) for k, v in rec.items()})
    seqs = to_sequences(roll, 4)
    assert seqs.count == 3 * batch
    with torch.no_grad():
        dist, value, _ = net(seqs.obs, (seqs.h0, seqs.c0), seqs.starts)
        logp = dist.log_prob(seqs.u, seqs.sensor)
    assert torch.allclose(value, seqs.value, atol=1e-12)
    assert torch.allclose(logp, seqs.logp, atol=1e-12)
    # Sequence s = k * B + b holds slots k*L .. k*L + L - 1 of episode b.
    assert torch.equal(seqs.obs[:, :, 1 * batch + 1], obs[4:8, :, 1])
    sub = seqs.select(torch.tensor([5, 0]))
    assert torch.equal(sub.obs[:, :, 0], obs[8:12, :, 1]) and sub.h0.shape == (3, 2, 6)
    _ = sc


def test_per_agent_gradient_clipping_is_separate():
    torch.manual_seed(5)
    net = ActorCritic(3, 4, hidden=8, lstm_hidden=6)
    for p in net.parameters():
        p.grad = torch.zeros_like(p)
        p.grad[0] = 10.0  # agent 0: huge gradient
        p.grad[1] = 1e-3  # agent 1: tiny gradient, must be left as it is
    norms = clip_grad_per_agent(net, 0.5)
    after = torch.zeros(3)
    for p in net.parameters():
        after += p.grad.reshape(3, -1).pow(2).sum(1)
    assert float(after[0].sqrt()) == pytest.approx(0.5, rel=1e-4)
    assert float(after[1].sqrt()) == pytest.approx(float(norms[1]), rel=1e-6)
    assert float(after[2]) == 0.0


def test_shared_network_with_embedding_gives_agents_different_outputs():
    torch.manual_seed(6)
    net = ActorCritic(3, 4, hidden=8, lstm_hidden=6, shared=True)
    obs = torch.rand(1, 1, 2, 2 + 4 + 7 + 1).expand(1, 3, 2, -1)  # same observation for all
    dist, value, _ = net(obs, net.initial_state(2))
    assert not torch.allclose(value[0, 0], value[0, 1])
    n_shared = sum(p.numel() for p in net.parameters())
    n_sep = sum(p.numel() for p in ActorCritic(3, 4, hidden=8, lstm_hidden=6).parameters())
    assert n_shared < n_sep
