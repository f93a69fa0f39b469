"""Networks shared by more than one module, with no method in them.

- :class:`AuthorsLayerNorm`: ``gamma (x - mean) / (std + eps) + beta`` with the unbiased
  std, the layer norm of ``yeshenpy/ERL-Re2``'s ``core/ddpg.py`` (read, not copied);
- :class:`Encoder`: a state encoder, Linear -> LayerNorm -> tanh per layer (tanh alone
  without the norm): ERL-Re2's shared state embedding, and the encoder of a policy file
  of ``arch`` "encoder_head" (:mod:`terl_ray.core.policy`).

Its users: ERL-Re2's learner (:mod:`terl_ray.algorithms.erl_re2.learner`) and the policy
files; the parameter names (``layers.<k>.weight``, ``gamma``, ``beta``) are what both
store, so they do not change.
"""

from __future__ import annotations

from typing import Sequence

import torch
from torch import nn


class AuthorsLayerNorm(nn.Module):
    """``core/ddpg.py`` ``LayerNorm``: ``gamma (x - mean) / (std + eps) + beta``, unbiased std."""

    def __init__(self, features: int, eps: float = 1e-6):
        super().__init__()
        self.gamma = nn.Parameter(torch.ones(features))
        self.beta = nn.Parameter(torch.zeros(features))
        self.eps = eps

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        mean = x.mean(-1, keepdim=True)
        std = x.std(-1, keepdim=True)
        return self.gamma * (x - mean) / (std + self.eps) + self.beta


class Encoder(nn.Module):
    """``shared_state_embedding``: Linear -> LN -> tanh, twice (400, ls)."""

    def __init__(self, obs_dim: int, sizes: Sequence[int], layer_norm: bool):
        super().__init__()
        self.layers = nn.ModuleList()
        dims = [obs_dim, *sizes]
        for a, b in zip(dims, dims[1:]):
            self.layers.append(nn.Linear(a, b))
            if layer_norm:
                self.layers.append(AuthorsLayerNorm(b))
        self.layer_norm = layer_norm

    def forward(self, s: torch.Tensor) -> torch.Tensor:
        x = s
        for m in self.layers:
            x = m(x)
            if isinstance(m, AuthorsLayerNorm) or not self.layer_norm:
                x = torch.tanh(x)
        return x
