"""Networks of the recurrent SAC: observation embedders, the squashed Gaussian policy, Q networks.

Embedder interface (one for all three variants, so the algorithm never branches on it):
``forward_seq(obs[B, T, D], state) -> (z[B, T, H], state)`` and ``initial_state(B)``; the
state is ``None`` for stateless embedders. ``lstm`` is the paper's (one LSTM layer); ``ff`` a
one-layer feedforward embedder; ``none`` passes observations through.
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0


def space_size(space, name: str = "space") -> int:
    """The length of a flat (1-D) space's vectors: the input or output size of a network built
    for it. ``name`` says which space in the error for anything else."""
    shape = getattr(space, "shape", None)
    if shape is None or len(shape) != 1 or int(shape[0]) < 1:
        raise ValueError(f"{name} must be a 1-D space of vectors (e.g. a Box of shape (n,)), got {space!r}")
    return int(shape[0])


def mlp(sizes: list[int], out_activation: bool = False) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2 or out_activation:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class Embedder(nn.Module):
    """Base class: obs sequences -> embedding sequences."""

    out_dim: int
    recurrent: bool = False

    def initial_state(self, batch: int, device=None):
        return None

    def forward_seq(self, obs: torch.Tensor, state=None):
        raise NotImplementedError


class NoEmbedder(Embedder):
    def __init__(self, obs_dim: int, embed_dim: int = 0):
        super().__init__()
        self.out_dim = obs_dim

    def forward_seq(self, obs, state=None):
        return obs, None


class FeedforwardEmbedder(Embedder):
    def __init__(self, obs_dim: int, embed_dim: int):
        super().__init__()
        self.out_dim = embed_dim
        self.net = nn.Sequential(nn.Linear(obs_dim, embed_dim), nn.ReLU())

    def forward_seq(self, obs, state=None):
        return self.net(obs), None


class LSTMEmbedder(Embedder):
    recurrent = True

    def __init__(self, obs_dim: int, embed_dim: int):
        super().__init__()
        self.out_dim = embed_dim
        self.lstm = nn.LSTM(obs_dim, embed_dim, num_layers=1, batch_first=True)

    def initial_state(self, batch: int, device=None):
        z = torch.zeros(1, batch, self.out_dim, device=device)
        return (z, z.clone())

    def forward_seq(self, obs, state=None):
        if state is None:
            state = self.initial_state(obs.shape[0], obs.device)
        out, state = self.lstm(obs, state)
        return out, state


EMBEDDERS = {"lstm": LSTMEmbedder, "ff": FeedforwardEmbedder, "none": NoEmbedder}


def make_embedder(kind: str, obs_dim: int, embed_dim: int) -> Embedder:
    if kind not in EMBEDDERS:
        raise ValueError(f"embedder must be one of {sorted(EMBEDDERS)}, got {kind!r}")
    return EMBEDDERS[kind](obs_dim, embed_dim)


class SquashedGaussianPolicy(nn.Module):
    """tanh-squashed Gaussian over actions in [-1, 1]^A; log-std clamped to [-20, 2]."""

    def __init__(self, in_dim: int, act_dim: int, hidden: list[int]):
        super().__init__()
        self.body = mlp([in_dim, *hidden], out_activation=True)
        self.mean = nn.Linear(hidden[-1], act_dim)
        self.log_std = nn.Linear(hidden[-1], act_dim)

    def forward(self, z: torch.Tensor, deterministic: bool = False, with_log_prob: bool = True):
        h = self.body(z)
        mean = self.mean(h)
        if deterministic:
            return torch.tanh(mean), None
        log_std = self.log_std(h).clamp(LOG_STD_MIN, LOG_STD_MAX)
        std = log_std.exp()
        u = mean + std * torch.randn_like(mean)
        a = torch.tanh(u)
        if not with_log_prob:
            return a, None
        # log N(u) - log|d tanh/du|, the latter in the numerically stable softplus form.
        log_prob = (-0.5 * ((u - mean) / std) ** 2 - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
        log_prob = log_prob - (2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u))).sum(-1)
        return a, log_prob


class QNetwork(nn.Module):
    def __init__(self, in_dim: int, act_dim: int, hidden: list[int]):
        super().__init__()
        self.net = mlp([in_dim + act_dim, *hidden, 1])

    def forward(self, z: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([z, a], dim=-1)).squeeze(-1)
