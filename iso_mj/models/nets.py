"""Small shared building blocks of the policy-gradient learners (MAPPO, IPPO).

``ortho_mlp``: an MLP with orthogonal weights and zero biases (the PPO implementation
detail of Engstrom et al. 2020 and of the MAPPO code): hidden layers with gain
``sqrt(2)`` (ReLU) or ``5/3`` (Tanh), the output layer with its own gain (0.01 for a
policy head, so the first policy is near uniform; 1 for a value head).

``GRUPolicy``: the recurrent actor of rMAPPO (the MAPPO code's ``use_recurrent_policy``):
``ortho_mlp``'s hidden layers, a GRU cell, a linear head; ``gru_unroll`` runs a GRU cell over a
window from a stored start state, zeroing it before steps that start an episode (the
off-policy learners' ``AgentRNN`` uses it too).

``MirrorSymmetric``: an actor (an ``ortho_mlp`` or a ``GRUPolicy``) made mirror-symmetric by
construction, for a world that declares a left-right symmetry (``EnvSpec.mirror``): the
outputs are the mean of the net's on the observation and, mapped back, on its mirror image.

``AvailableActions``: an actor whose logits put no probability on the actions a world
declares no-ops where an observation flag is 0 (``EnvSpec.availability``): the MAPPO code's
``available_actions`` masking (Huang and Ontanon 2022 on why masking beats learning to avoid
them), read from the input.

``RunningNorm``: per-column running mean and variance of a net's inputs (the observation
normalisation of SB3's ``VecNormalize`` and of Andrychowicz et al. 2021, "What matters in
on-policy RL", who found it helps on most tasks); ``with_input_norm`` puts one in front of an
``ortho_mlp`` or a ``GRUPolicy``. The learner updates it between rollouts, never while acting,
so a rollout is acted on and trained on under the same statistics.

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

__all__ = ["AvailableActions", "GRUPolicy", "MirrorSymmetric", "RunningNorm", "ValueNorm", "forward_fast", "gru_unroll",
           "input_norm_of", "ortho_mlp", "with_input_norm"]

Activation = Literal["tanh", "relu"]


def ortho_layers(inp: int, hidden: tuple[int, ...], activation: Activation = "tanh") -> list[nn.Module]:
    """The hidden layers of ``ortho_mlp`` (Linear, activation, ...): gain sqrt(2) (ReLU) or 5/3 (Tanh)."""
    act = {"tanh": nn.Tanh, "relu": nn.ReLU}[activation]
    gain = 5.0 / 3.0 if activation == "tanh" else math.sqrt(2.0)
    layers: list[nn.Module] = []
    for h in hidden:
        lin = nn.Linear(inp, h)
        nn.init.orthogonal_(lin.weight, gain)
        nn.init.zeros_(lin.bias)
        layers += [lin, act()]
        inp = h
    return layers


def ortho_mlp(inp: int, hidden: tuple[int, ...], out: int, activation: Activation = "tanh",
              out_gain: float = 1.0) -> nn.Sequential:
    layers = ortho_layers(inp, hidden, activation)
    head = nn.Linear(hidden[-1] if hidden else inp, out)
    nn.init.orthogonal_(head.weight, out_gain)
    nn.init.zeros_(head.bias)
    layers.append(head)
    return nn.Sequential(*layers)


_FUNCTIONAL = {nn.Tanh: torch.tanh, nn.ReLU: torch.relu}


def forward_fast(net: nn.Module, x: Tensor) -> Tensor:
    """``net(x)`` for an ``ortho_mlp`` without nn.Module call overhead (about half the time of
    a tiny net's forward on CPU); same numbers, for the per-step act() under no_grad. A net
    that is not an ``nn.Sequential`` (``MirrorSymmetric``) is simply called."""
    if not isinstance(net, nn.Sequential):
        return net(x)
    for layer in net:
        if isinstance(layer, nn.Linear):
            x = F.linear(x, layer.weight, layer.bias)
        elif isinstance(layer, RunningNorm):
            x = layer(x)
        else:
            x = _FUNCTIONAL[type(layer)](x)
    return x


class RunningNorm(nn.Module):
    """x -> clamp((x - mean) / sqrt(var + eps), -clip, clip) per column, with the mean and
    variance of every row passed to ``update`` so far (Chan et al.'s parallel merge, in float64;
    buffers, so they are saved with the module). The identity before the first update. A
    column that has been constant (an empty slot) has var 0: a value off it later is clipped."""

    def __init__(self, dim: int, clip: float = 5.0, eps: float = 1e-8):
        super().__init__()
        self.clip, self.eps = clip, eps
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))
        self.register_buffer("mean", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("var", torch.ones(dim, dtype=torch.float64))
        self._refresh()

    def _refresh(self) -> None:
        # what forward uses, computed once per update, not per call
        self._identity = float(self.count) == 0.0
        self._shift = self.mean.float()
        self._scale = (self.var + self.eps).rsqrt().float()

    def _load_from_state_dict(self, *args, **kwargs) -> None:
        super()._load_from_state_dict(*args, **kwargs)
        self._refresh()

    def forward(self, x: Tensor) -> Tensor:
        if self._identity:
            return x
        return ((x - self._shift) * self._scale).clamp(-self.clip, self.clip)

    @torch.no_grad()
    def update(self, x: Tensor) -> None:
        """Merge the rows of x (M, dim) into the statistics."""
        x = x.detach().double().reshape(-1, self.mean.shape[0])
        m = x.shape[0]
        if m == 0:
            return
        mean, var = x.mean(0), x.var(0, unbiased=False)
        n = self.count
        total = n + m
        delta = mean - self.mean
        self.var.copy_((self.var * n + var * m + delta**2 * n * m / total) / total)
        self.mean.add_(delta * m / total)
        self.count.fill_(total)
        self._refresh()


def with_input_norm(net: nn.Module, dim: int) -> nn.Module:
    """``net`` (an ``ortho_mlp`` or a ``GRUPolicy``) reading its input through a ``RunningNorm``
    of ``dim`` columns: first in the Sequential, or first in the GRU actor's trunk."""
    if isinstance(net, GRUPolicy):
        net.trunk = nn.Sequential(RunningNorm(dim), *net.trunk)
        return net
    if isinstance(net, nn.Sequential):
        return nn.Sequential(RunningNorm(dim), *net)
    raise TypeError(f"with_input_norm takes an ortho_mlp or a GRUPolicy, not {type(net).__name__}")


def input_norm_of(net: nn.Module) -> RunningNorm:
    """The ``RunningNorm`` that ``with_input_norm`` put into ``net`` (inside any wrapper)."""
    for module in net.modules():
        if isinstance(module, RunningNorm):
            return module
    raise ValueError(f"{type(net).__name__} has no RunningNorm")


def gru_unroll(cell: nn.GRUCell, e: Tensor, h0: Tensor, first: Tensor) -> Tensor:
    """The GRU states (L, M, N, H) after each step of a window: inputs e (L, M, N, in), start
    states h0 (M, N, H), first (L, M) bool: the state is zeroed before a step flagged first,
    except step 0, which starts from h0 as stored (the carry that went into act then)."""
    L, M, N = e.shape[:3]
    H = h0.shape[-1]
    keep = (~first).to(e.dtype).repeat_interleave(N, dim=1)[..., None]  # (L, M * N, 1)
    e = e.reshape(L, M * N, e.shape[-1])
    h = h0.reshape(M * N, H)
    hs = []
    for t in range(L):
        if t > 0:
            h = h * keep[t]
        h = cell(e[t], h)
        hs.append(h)
    return torch.stack(hs).reshape(L, M, N, H)


class GRUPolicy(nn.Module):
    """rMAPPO's actor: x -> ``ortho_layers`` trunk -> GRUCell(H) -> Linear(out),
    orthogonal weights and zero biases throughout (the head's gain 0.01: a near-uniform first
    policy), as the MAPPO code's R_Actor (its LayerNorms left out, as in our MLP actor).
    ``step`` acts: x (..., in), h (..., H) -> (outputs, new h).  ``unroll`` trains on windows:
    the trunk and the head run once on the whole window, only the GRU steps in sequence."""

    def __init__(self, inp: int, hidden: tuple[int, ...], rnn_hidden: int, out: int,
                 activation: Activation = "tanh", out_gain: float = 0.01):
        super().__init__()
        self.hidden = rnn_hidden
        self.trunk = nn.Sequential(*ortho_layers(inp, hidden, activation))
        width = hidden[-1] if hidden else inp
        self.rnn = nn.GRUCell(width, rnn_hidden)
        for name, w in self.rnn.named_parameters():
            if name.startswith("weight"):
                nn.init.orthogonal_(w)
            else:
                nn.init.zeros_(w)
        self.head = nn.Linear(rnn_hidden, out)
        nn.init.orthogonal_(self.head.weight, out_gain)
        nn.init.zeros_(self.head.bias)

    def step(self, x: Tensor, h: Tensor) -> tuple[Tensor, Tensor]:
        shape = x.shape[:-1]
        e = self.trunk(x.reshape(-1, x.shape[-1]))
        h = self.rnn(e, h.reshape(-1, self.hidden)).reshape(*shape, self.hidden)
        return self.head(h), h

    def unroll(self, x: Tensor, h0: Tensor, first: Tensor) -> Tensor:
        """Outputs (L, M, N, out) of a window x (L, M, N, in) from h0 (M, N, H); see ``gru_unroll``."""
        return self.head(gru_unroll(self.rnn, self.trunk(x), h0, first))


class MirrorSymmetric(nn.Module):
    """out(x) = (f(x) + f(m(x))[out_index]) / 2, with m(x) = x[in_index] * in_sign a mirror
    (an involution) of the input and out_index the mirror of the outputs (a Discrete
    policy's logits: left and right swapped). Then out(m(x)) = out(x)[out_index] exactly: the
    policy acts on a mirrored observation as the mirror image of how it acts on the original,
    so it cannot settle on turning one way (collection policies trained without it turned one
    way on 71-99 % of their turning steps). Wraps an ``ortho_mlp`` (``forward``) or a ``GRUPolicy`` (``step``, ``unroll``; the GRU
    runs on both streams, so the carry is two GRU states side by side: ``hidden`` = 2 H)."""

    def __init__(self, net: nn.Module, in_index: Tensor, in_sign: Tensor, out_index: Tensor):
        super().__init__()
        self.net = net
        self.register_buffer("in_index", torch.as_tensor(in_index, dtype=torch.long))
        self.register_buffer("in_sign", torch.as_tensor(in_sign, dtype=torch.float32))
        self.register_buffer("out_index", torch.as_tensor(out_index, dtype=torch.long))
        self.hidden = 2 * net.hidden if isinstance(net, GRUPolicy) else 0

    def mirror(self, x: Tensor) -> Tensor:
        """The mirror image of inputs x (..., in)."""
        return x[..., self.in_index] * self.in_sign

    def _merge(self, y: Tensor, y_mirror: Tensor) -> Tensor:
        return 0.5 * (y + y_mirror[..., self.out_index])

    def forward(self, x: Tensor) -> Tensor:
        both = forward_fast(self.net, torch.stack([x, self.mirror(x)]))  # one batched pass for the two
        return self._merge(both[0], both[1])

    def step(self, x: Tensor, h: Tensor) -> tuple[Tensor, Tensor]:
        H = self.net.hidden
        y, h = self.net.step(torch.stack([x, self.mirror(x)]), torch.stack([h[..., :H], h[..., H:]]))
        return self._merge(y[0], y[1]), torch.cat([h[0], h[1]], -1)

    def unroll(self, x: Tensor, h0: Tensor, first: Tensor) -> Tensor:
        """As ``GRUPolicy.unroll``: x (L, M, N, in), h0 (M, N, 2 H) -> outputs (L, M, N, out)."""
        H, M = self.net.hidden, x.shape[1]
        y = self.net.unroll(torch.cat([x, self.mirror(x)], 1), torch.cat([h0[..., :H], h0[..., H:]], 0),
                            torch.cat([first, first], 1))
        return self._merge(y[:, :M], y[:, M:])


class AvailableActions(nn.Module):
    """out(x) = f(x) with logit ``actions[k]`` set to -1e9 (probability 0) where the input
    column ``columns[k]`` is below 0.5: a Discrete policy that never picks an action its world
    declares a no-op there. The mask reads x itself, so acting and training mask alike. Wraps
    an ``ortho_mlp``, a ``GRUPolicy`` or a ``MirrorSymmetric`` (``forward``, ``step``, ``unroll``;
    the carry is the wrapped net's)."""

    MASKED = -1e9  # not -inf: exp gives exactly 0 and entropy's p log p stays 0, never NaN

    def __init__(self, net: nn.Module, actions: Tensor, columns: Tensor):
        super().__init__()
        self.net = net
        self.register_buffer("actions", torch.as_tensor(actions, dtype=torch.long))
        self.register_buffer("columns", torch.as_tensor(columns, dtype=torch.long))
        self.hidden = getattr(net, "hidden", 0)

    def _masked(self, x: Tensor, out: Tensor) -> Tensor:
        off = x[..., self.columns] < 0.5  # (..., k): the action is a no-op here
        masked = out[..., self.actions].masked_fill(off, self.MASKED)
        return out.index_copy(-1, self.actions, masked)

    def forward(self, x: Tensor) -> Tensor:
        return self._masked(x, forward_fast(self.net, x))

    def step(self, x: Tensor, h: Tensor) -> tuple[Tensor, Tensor]:
        out, h = self.net.step(x, h)
        return self._masked(x, out), h

    def unroll(self, x: Tensor, h0: Tensor, first: Tensor) -> Tensor:
        return self._masked(x, self.net.unroll(x, h0, first))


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
