"""Per-agent networks computed batched: every layer holds the weights of all I agents stacked
along a leading agent axis, so one ``baddbmm`` evaluates I separate networks at once (no Python
loop over agents). With ``shared=True`` a layer holds one weight used by every agent (parameter
sharing; pair it with an agent embedding in the input).

Tensor layout: agent first, ``(I, N, features)`` for feed-forward layers, and
``(T, I, N, features)`` for sequences through :class:`AgentLSTM`.
"""

from __future__ import annotations

import math

import torch
from torch import nn


def _orthogonal_stack(weight: torch.Tensor, gain: float) -> None:
    """Orthogonal init of each agent's (in, out) slice, as ``nn.init.orthogonal_`` on (out, in)."""
    with torch.no_grad():
        for w in weight.view(-1, *weight.shape[-2:]):
            nn.init.orthogonal_(w.T, gain=gain)


class AgentLinear(nn.Module):
    """I affine maps ``y_i = x_i W_i + b_i`` evaluated as one batched matrix product."""

    def __init__(self, num_agents: int, in_features: int, out_features: int, *,
                 shared: bool = False, gain: float = math.sqrt(2.0)) -> None:
        super().__init__()
        n = 1 if shared else num_agents
        self.num_agents, self.shared = num_agents, shared
        self.weight = nn.Parameter(torch.empty(n, in_features, out_features))
        self.bias = nn.Parameter(torch.zeros(n, 1, out_features))
        _orthogonal_stack(self.weight, gain)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x: (I, N, in) -> (I, N, out)."""
        if self.shared:
            return torch.addmm(self.bias[0], x.reshape(-1, x.shape[-1]), self.weight[0]).view(
                *x.shape[:-1], -1)
        return torch.baddbmm(self.bias, x, self.weight)


class AgentMLP(nn.Module):
    """Per-agent MLP: hidden layers with ReLU (the paper's activation), a linear output layer."""

    def __init__(self, num_agents: int, in_features: int, hidden: tuple[int, ...],
                 out_features: int, *, shared: bool = False, out_gain: float = 1.0) -> None:
        super().__init__()
        sizes = (in_features, *hidden)
        self.hidden = nn.ModuleList(
            AgentLinear(num_agents, a, b, shared=shared) for a, b in zip(sizes, sizes[1:],
                                                                          strict=False))
        self.out = AgentLinear(num_agents, sizes[-1], out_features, shared=shared, gain=out_gain)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Apply each agent's MLP to its own rows of ``x`` (I, ..., in_features)."""
        for layer in self.hidden:
            x = torch.relu(layer(x))
        return self.out(x)


class AgentLSTM(nn.Module):
    """I separate LSTMs (PyTorch gate order i, f, g, o), run over a whole sequence.

    The input projection of all T steps is one batched product; only the recurrence steps
    through time. ``starts[t, n]`` (bool) resets sequence n's state to zero before step t: an
    episode begins there. Equal to ``nn.LSTM`` per agent with ``W_ih = weight_ih[i].T``.
    """

    def __init__(self, num_agents: int, in_features: int, hidden: int, *,
                 shared: bool = False) -> None:
        super().__init__()
        n = 1 if shared else num_agents
        self.num_agents, self.hidden_size, self.shared = num_agents, hidden, shared
        self.weight_ih = nn.Parameter(torch.empty(n, in_features, 4 * hidden))
        self.weight_hh = nn.Parameter(torch.empty(n, hidden, 4 * hidden))
        self.bias = nn.Parameter(torch.zeros(n, 1, 4 * hidden))
        _orthogonal_stack(self.weight_ih, 1.0)
        _orthogonal_stack(self.weight_hh, 1.0)

    def initial_state(self, batch: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Zero (h, c), each (I, batch, hidden_size)."""
        z = torch.zeros(self.num_agents, batch, self.hidden_size, dtype=self.weight_hh.dtype)
        return z, z.clone()

    def forward(self, x: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor],
                starts: torch.Tensor | None = None,
                ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        """x: (T, I, N, in); state: (h, c) each (I, N, H); starts: (T, N) bool or None.

        Returns the outputs (T, I, N, H) and the final (h, c).
        """
        steps, agents, batch, _ = x.shape
        w_ih, w_hh, bias = self.weight_ih, self.weight_hh, self.bias
        if self.shared:
            w_ih, w_hh, bias = (w.expand(agents, *w.shape[1:]) for w in (w_ih, w_hh, bias))
        # All steps' input projections at once: (I, T*N, in) @ (I, in, 4H).
        xs = x.permute(1, 0, 2, 3).reshape(agents, steps * batch, -1)
        proj = torch.baddbmm(bias, xs, w_ih).view(agents, steps, batch, -1)
        h, c = state
        keep = None if starts is None else (~starts).to(x.dtype)[:, None, :, None]  # (T,1,N,1)
        outs = []
        for t in range(steps):
            if keep is not None:
                h, c = h * keep[t], c * keep[t]
            gates = torch.baddbmm(proj[:, t], h, w_hh)
            i, f, g, o = gates.chunk(4, dim=-1)
            c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
            h = torch.sigmoid(o) * torch.tanh(c)
            outs.append(h)
        return torch.stack(outs), (h, c)
