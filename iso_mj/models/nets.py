"""Small shared building blocks of the policy-gradient learners (MAPPO, IPPO).

``ortho_mlp``: an MLP with orthogonal weights and zero biases (the PPO implementation
detail of Engstrom et al. 2020 and of the MAPPO code): hidden layers with gain
``sqrt(2)`` (ReLU) or ``5/3`` (Tanh), the output layer with its own gain (0.01 for a
policy head, so the first policy is near uniform; 1 for a value head).

``ValueNorm``: running mean and variance of the value targets with bias correction
(an exponential average debiased as Adam debiases its moments), the "ValueNorm" of the
MAPPO paper (Yu et al. 2022, section 4.1).  The value net learns normalised targets;
``denormalize`` turns its outputs back into returns for GAE.
"""

from __future__ import annotations

import math
from typing import Literal

import torch
import torch.nn.functional as F
from torch import Tensor, nn

__all__ = ["ValueNorm", "forward_fast", "ortho_mlp"]

Activation = Literal["tanh", "relu"]


def ortho_mlp(inp: int, hidden: tuple[int, ...], out: int, activation: Activation = "tanh",
              out_gain: float = 1.0) -> nn.Sequential:
    act = {"tanh": nn.Tanh, "relu": nn.ReLU}[activation]
    gain = 5.0 / 3.0 if activation == "tanh" else math.sqrt(2.0)
    layers: list[nn.Module] = []
    for h in hidden:
        lin = nn.Linear(inp, h)
        nn.init.orthogonal_(lin.weight, gain)
        nn.init.zeros_(lin.bias)
        layers += [lin, act()]
        inp = h
    head = nn.Linear(inp, out)
    nn.init.orthogonal_(head.weight, out_gain)
    nn.init.zeros_(head.bias)
    layers.append(head)
    return nn.Sequential(*layers)


_FUNCTIONAL = {nn.Tanh: torch.tanh, nn.ReLU: torch.relu}


def forward_fast(net: nn.Sequential, x: Tensor) -> Tensor:
    """``net(x)`` for an ``ortho_mlp`` without nn.Module call overhead (about half the time of
    a tiny net's forward on CPU); same numbers, for the per-step act() under no_grad."""
    for layer in net:
        x = F.linear(x, layer.weight, layer.bias) if isinstance(layer, nn.Linear) else _FUNCTIONAL[type(layer)](x)
    return x


class ValueNorm(nn.Module):
    """Debiased running mean/variance of scalar targets (buffers: saved with the module)."""

    def __init__(self, beta: float = 0.99999, eps: float = 1e-5, min_var: float = 1e-2):
        super().__init__()
        self.beta, self.eps, self.min_var = beta, eps, min_var
        self.register_buffer("mean", torch.zeros((), dtype=torch.float64))
        self.register_buffer("mean_sq", torch.zeros((), dtype=torch.float64))
        self.register_buffer("debias", torch.zeros((), dtype=torch.float64))

    def stats(self) -> tuple[Tensor, Tensor]:
        """(mean, std) as float32 scalars; (0, 1) before the first update."""
        if float(self.debias) == 0.0:
            return torch.zeros(()), torch.ones(())
        d = self.debias.clamp_min(self.eps)
        mean = self.mean / d
        var = (self.mean_sq / d - mean**2).clamp_min(self.min_var)
        return mean.float(), var.sqrt().float()

    @torch.no_grad()
    def update(self, x: Tensor) -> None:
        x = x.detach().double().reshape(-1)
        if x.numel() == 0:
            return
        b = self.beta
        self.mean.mul_(b).add_((1 - b) * x.mean())
        self.mean_sq.mul_(b).add_((1 - b) * (x**2).mean())
        self.debias.mul_(b).add_(1 - b)

    def normalize(self, x: Tensor) -> Tensor:
        mean, std = self.stats()
        return (x - mean) / std

    def denormalize(self, x: Tensor) -> Tensor:
        mean, std = self.stats()
        return x * std + mean
