"""The sensor-centric MF-HPPO agent: one permutation-equivariant network shared by every UAV.

Per UAV and slot (observation layout in :mod:`rl.sensor_obs`):

1. a shared **encoder** maps each sensor's feature row x_ij to e_ij (the same weights for every
   sensor, so J can change without retraining);
2. the encodings are **pooled** (mean and max over sensors), joined with the context (own
   position, t/T, the continuous mean field) and an optional agent embedding, and fed to the
   **LSTM** state layer (paper §V-D) — or straight on without it;
3. the **sensor-scoring head** gives logit_ij = w · relu(U [e_ij, x_ij] + V z_i + b): one set of
   weights across sensors (of the encoder's width), z_i the LSTM state;
4. the **continuous head** (heading and speed) sees z_i and the chosen sensor's [e_ij*, x_ij*],
   so log pi(u, j) = log pi_d(j) + log pi_c(u | j) (still the paper's sum of the two heads'
   log-probabilities, eq. 36, with the continuous head conditioned on the discrete choice);
   its speed output starts near hovering (``speed_bias``), its heading's noise on its own
   (``heading_log_std``: narrow enough that a flight goes somewhere);
5. the **critic** sees z_i, the pooled encodings and the context (the mean field included).

Tensor layout as :class:`rl.actor_critic.ActorCritic`: (T, I, N, features), agent axis second;
the LSTM state (h, c) is (I, N, H) each.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from rl.distributions import ConditionalHybridDistribution
from rl.sensor_obs import (
    ASSIGNMENT_GROUPS,
    CONTEXT_FEATURES,
    MEAN_FIELD_CONTEXT,
    MEAN_FIELD_SENSOR,
    SENSOR_FEATURES,
    split_sensor_observation,
)

State = tuple[torch.Tensor, torch.Tensor]


def orthogonal_linear(n_in: int, n_out: int, gain: float = math.sqrt(2.0),
                      bias: bool = True) -> nn.Linear:
    """CleanRL's init: orthogonal weights with ``gain``, zero bias."""
    layer = nn.Linear(n_in, n_out, bias=bias)
    nn.init.orthogonal_(layer.weight, gain)
    if bias:
        nn.init.zeros_(layer.bias)
    return layer


def _mlp(n_in: int, hidden: int, layers: int, n_out: int, out_gain: float) -> nn.Sequential:
    mods: list[nn.Module] = []
    for k in range(layers):
        mods += [orthogonal_linear(n_in if k == 0 else hidden, hidden), nn.ReLU()]
    mods.append(orthogonal_linear(hidden if layers else n_in, n_out, gain=out_gain))
    return nn.Sequential(*mods)


class SensorScoringHead(nn.Module):
    """logit_ij = w · relu(U x_ij + V z_i + b), one set of weights across sensors: x_ij the
    per-sensor input (..., J, D) (encoding and raw features), z_i the UAV's state (..., S).
    Used by the actor (:class:`SensorActorCritic`) and MADQN's Q head (``rl.madqn``)."""

    def __init__(self, per_sensor: int, state: int, width: int, out_gain: float) -> None:
        super().__init__()
        self.sensor = orthogonal_linear(per_sensor, width)
        self.state = orthogonal_linear(state, width, bias=False)
        self.out = orthogonal_linear(width, 1, gain=out_gain)

    def forward(self, parts: tuple[torch.Tensor, ...], z: torch.Tensor) -> torch.Tensor:
        """One score per sensor: w . relu(U per_sensor + W z + b), (..., J), the per-sensor
        input given as ``parts`` (..., J, D_k) whose concatenation is per_sensor: U's column
        blocks multiply them one by one, so the (B I J)-sized concatenation is never made."""
        hidden = self.state(z)[..., None, :] + self.sensor.bias
        start = 0
        for x in parts:
            width = x.shape[-1]
            hidden = hidden + torch.nn.functional.linear(
                x, self.sensor.weight[:, start:start + width])
            start += width
        return self.out(torch.relu(hidden)).squeeze(-1)


def pool(enc: torch.Tensor) -> torch.Tensor:
    """Mean and max of the per-sensor encodings over the sensors (..., J, E) -> (..., 2E). The
    max's backward (one index per channel) is 3x cheaper than ``amax``'s (which spreads the
    gradient over ties: among the ReLU outputs they are zeros, whose gradient is 0 anyway)."""
    return torch.cat([enc.mean(dim=-2), enc.max(dim=-2).values], dim=-1)


class SensorActorCritic(nn.Module):
    """Shared sensor-centric actor-critic (module doc). ``shared`` is always true here."""

    shared = True

    def __init__(self, num_agents: int, num_sensors: int, *, encoder: int = 32,
                 hidden: int = 64, layers: int = 2, lstm_hidden: int = 64,
                 use_lstm: bool = True, mean_field: bool = True, embedding: int = 0,
                 init_log_std: float = 0.0, speed_bias: float = 0.0,
                 heading_log_std: float | None = None,
                 assignment: tuple[str, ...] = ("assigned",)) -> None:
        super().__init__()
        n_feat, n_ctx = len(SENSOR_FEATURES), len(CONTEXT_FEATURES)
        self.num_agents, self.num_sensors, self.use_lstm = num_agents, num_sensors, use_lstm
        self.mean_field = mean_field
        # Without the mean field the other UAVs' choices are masked out of the input; the
        # assignment's feature groups not in ``assignment`` likewise (its ablations).
        hidden_features = {f for g, names in ASSIGNMENT_GROUPS.items() if g not in assignment
                           for f in names}
        if not mean_field:
            hidden_features |= {*MEAN_FIELD_SENSOR, *MEAN_FIELD_CONTEXT}
        self.register_buffer("feature_mask", torch.tensor(
            [0.0 if f in hidden_features else 1.0 for f in SENSOR_FEATURES]))
        self.register_buffer("context_mask", torch.tensor(
            [0.0 if f in hidden_features else 1.0 for f in CONTEXT_FEATURES]))
        self.encode = nn.Sequential(orthogonal_linear(n_feat, encoder), nn.ReLU(),
                                    orthogonal_linear(encoder, encoder), nn.ReLU())
        self.embedding = (nn.Parameter(0.1 * torch.randn(num_agents, embedding))
                          if embedding else None)
        self.trunk = orthogonal_linear(2 * encoder + n_ctx + embedding, lstm_hidden)
        self.lstm = nn.LSTM(lstm_hidden, lstm_hidden) if use_lstm else None
        if self.lstm is not None:
            for name, p in self.lstm.named_parameters():
                (nn.init.orthogonal_ if "weight" in name else nn.init.zeros_)(p)
        per_sensor = encoder + n_feat
        # The scoring head runs once per (UAV, sensor) pair, like the encoder: it has the
        # encoder's width (the pairs dominate the cost: J times the per-UAV heads').
        self.score = SensorScoringHead(per_sensor, lstm_hidden, encoder, out_gain=0.01)
        self.actor_c = _mlp(lstm_hidden + per_sensor, hidden, layers, 2, out_gain=0.01)
        with torch.no_grad():
            self.actor_c[-1].bias[1] = speed_bias  # speed = v_max sigmoid(u_s): near hovering
        self.critic = _mlp(lstm_hidden + 2 * encoder + n_ctx, hidden, layers, 1, out_gain=1.0)
        # (heading, speed): the heading's own start, since a heading drawn within pi of any
        # direction makes every flight a random walk, and then only hovering pays
        self.log_std = nn.Parameter(torch.tensor(
            [float(init_log_std if heading_log_std is None else heading_log_std),
             float(init_log_std)]))

    @property
    def state_size(self) -> int:
        """Width of the recurrent state (the trunk's output), 0 without the LSTM."""
        return self.trunk.out_features if self.lstm is not None else 0

    def initial_state(self, batch: int) -> State:
        """Zero (h, c), each (I, batch, state_size)."""
        z = torch.zeros(self.num_agents, batch, self.state_size, dtype=self.log_std.dtype)
        return z, z.clone()

    def _recur(self, x: torch.Tensor, state: State, starts: torch.Tensor | None,
               ) -> tuple[torch.Tensor, State]:
        """x (T, I, N, H) through the LSTM from ``state``; a start flag resets to zero."""
        steps, agents, batch, width = x.shape
        h, c = (s.reshape(1, agents * batch, -1) for s in state)
        if starts is not None and bool(starts[1:].any()):
            # An episode begins inside the sequence: step through it (never in our rollouts,
            # where every sequence lies inside one episode).
            outs = []
            for t in range(steps):
                keep = (~starts[t]).to(x.dtype).repeat(agents)[None, :, None]
                o, (h, c) = self.lstm(x[t:t + 1].reshape(1, agents * batch, width),
                                      (h * keep, c * keep))
                outs.append(o)
            out = torch.cat(outs)
        else:
            if starts is not None:
                keep = (~starts[0]).to(x.dtype).repeat(agents)[None, :, None]
                h, c = h * keep, c * keep
            out, (h, c) = self.lstm(x.reshape(steps, agents * batch, width), (h, c))
        return (out.view(steps, agents, batch, -1),
                (h.view(agents, batch, -1), c.view(agents, batch, -1)))

    def forward(self, obs: torch.Tensor, state: State, starts: torch.Tensor | None = None,
                ) -> tuple[ConditionalHybridDistribution, torch.Tensor, State]:
        """obs: (T, I, N, J F + C) -> (distribution over (T, I, N), values (T, I, N), state)."""
        steps, agents, batch, _ = obs.shape
        rows, ctx = split_sensor_observation(obs, self.num_sensors)
        rows, ctx = rows * self.feature_mask, ctx * self.context_mask
        enc = self.encode(rows)  # (T, I, N, J, E)
        pooled = pool(enc)
        parts = [pooled, ctx]
        if self.embedding is not None:
            parts.append(self.embedding[None, :, None, :].expand(steps, agents, batch, -1))
        z = torch.relu(self.trunk(torch.cat(parts, dim=-1)))
        if self.lstm is not None:
            z, state = self._recur(z, state, starts)
        logits = self.score((enc, rows), z)  # (T, I, N, J)
        value = self.critic(torch.cat([z, pooled, ctx], dim=-1)).squeeze(-1)

        def mean_given(sensor: torch.Tensor) -> torch.Tensor:
            chosen = torch.cat([x.gather(-2, sensor[..., None, None].expand(
                *sensor.shape, 1, x.shape[-1])).squeeze(-2) for x in (enc, rows)], dim=-1)
            return self.actor_c(torch.cat([z, chosen], dim=-1))

        log_std = self.log_std.expand(steps, agents, batch, 2)
        return ConditionalHybridDistribution(logits, mean_given, log_std), value, state
