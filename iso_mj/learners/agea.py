"""AGEA: the Adaptive Group Game Equilibrium Algorithm (paper section 3.4), as pure pieces.

ISO-MAGCG (``iso_magcg.py``) calls these every update; they hold no state but the EMA
policy estimate.

Coalition values from the centralised critic (3.4.1)
---------------------------------------------------
The critic maps (state s, per-agent slots x_j = [a_j, p_j], presence flags m_j) to one
value per agent, Q_j(s, x, m).  The value of a coalition S of agents is

    V(S) = sum_{j in S} Q_j(s, x_S, m_S)

where x_S, m_S are the slots with every agent outside S *masked out*: its action and
intention inputs set to zero and its presence flag to 0 (the same encoding the critic
is trained on for robots out of play, so a masked slot is a state the critic knows).
The global state s is not edited: the runner cannot know an env's state layout, and the
robot's body is still in the world: V(N \\ i) is "the team without agent i's decision".
So V(N \\ i) depends on agent i only through s, never through a_i or p_i.

Contributions and weights (eq. for c_i and w_i)
----------------------------------------------
The paper's c_i = (V(N) - V(N \\ i)) / V(N) divides by the team value, which sits near
zero for much of training here (returns cross zero as shaping and step costs cancel):
measured on navigation, c reached +-6.3 and the softmax put 0.989 of the weight on one
robot, so the shared actor learned from one robot only. We keep the paper's numerator,
the marginal contribution averaged over the batch where i is in play,

    m_i = mean_b [V_b(N) - V_b(N \\ i)]

and put it on the scale of its own spread across the robots in play:

    c_i = (m_i - mean_j m_j) / (std_j m_j + eps * mean_b |V_b(N)| + 1e-6)

Softmax ignores the shift, so only the scale differs from the paper: the ranking of the
robots is the paper's, and the weights are the same whatever the sign or size of V(N).
Robots that contribute equally get c = 0 and equal weights; a robot that contributes
nothing, beside others that do, gets the lowest c. Standardised values of n robots lie
within +-(n - 1)/sqrt(n), which bounds how far the weights can spread (at n = 4 and
tau = 1 the largest weight is at most about 20x the smallest); spreads below eps of the
team value count as noise and give uniform weights.

    w_i = exp(c_i / tau) / sum_j exp(c_j / tau)     (over agents in play in the batch)

Potential (3.4.3)
-----------------
    Phi = sum_i w_i V_i - mu/2 sum_i ||pi_i - pi_i*||^2

with V_i = mean_b Q_i(s, pi(o), p).  pi_i* (the optimal strategy) is unknown; the
equilibrium estimate pi_hat_i stands in for it, so the second term is the same proximal
term that regularises each best response.
"""

from __future__ import annotations

import copy
from typing import Callable

import torch
from torch import Tensor, nn

Critic = Callable[[Tensor, Tensor, Tensor], Tensor]  # (state (M,S), slots (M,N,F), present (M,N)) -> (M,N)

__all__ = [
    "PolicyEstimate",
    "agea_weights",
    "coalition_values",
    "contributions",
    "mask_agents",
    "potential",
]


def mask_agents(slots: Tensor, present: Tensor, drop: Tensor) -> tuple[Tensor, Tensor]:
    """Mask out the agents where ``drop`` (..., N) is True: zero slots, presence 0."""
    keep = present & ~drop
    return slots * keep[..., None].to(slots.dtype), keep


def coalition_values(critic: Critic, state: Tensor, slots: Tensor, present: Tensor) -> tuple[Tensor, Tensor]:
    """V(N) (B,) and V(N \\ i) (N, B) for every agent i, in one batched critic call."""
    B, N, F = slots.shape
    q_full = critic(state, slots, present)
    v_full = (q_full * present.to(q_full.dtype)).sum(-1)
    eye = torch.eye(N, dtype=torch.bool, device=slots.device)  # row i drops agent i
    drop = eye[:, None, :].expand(N, B, N)
    s_i, m_i = mask_agents(slots[None].expand(N, B, N, F), present[None].expand(N, B, N), drop)
    q = critic(state[None].expand(N, *state.shape).reshape(N * B, -1), s_i.reshape(N * B, N, F), m_i.reshape(N * B, N))
    q = q.view(N, B, N)
    v_without = (q * m_i.to(q.dtype)).sum(-1)
    return v_full, v_without


def contributions(v_full: Tensor, v_without: Tensor, live: Tensor, eps: float) -> Tensor:
    """c_i (N,) from V(N) (B,), V(N \\ i) (N, B) and live (B, N): the marginal contributions,
    centred and divided by their spread across robots (module docstring); 0 for robots
    never in play."""
    w = live.T.to(v_full.dtype)  # (N, B)
    n = w.sum(-1)
    active = n > 0
    marginal = ((v_full[None] - v_without) * w).sum(-1) / n.clamp_min(1.0)
    if not bool(active.any()):
        return torch.zeros_like(marginal)
    m = marginal[active]
    spread = m.std(unbiased=False) if m.numel() > 1 else torch.zeros((), dtype=m.dtype)
    scale = spread + eps * v_full.abs().mean() + 1e-6
    return torch.where(active, (marginal - m.mean()) / scale, torch.zeros_like(marginal))


def agea_weights(c: Tensor, tau: float, active: Tensor | None = None) -> Tensor:
    """w = softmax(c / tau) over the active agents (N,) bool; inactive agents get 0; sums to 1."""
    logits = c / tau
    if active is not None and bool(active.any()):
        logits = logits.masked_fill(~active, float("-inf"))
    return torch.softmax(logits, -1)


def potential(weights: Tensor, values: Tensor, dist2: Tensor, mu: float) -> Tensor:
    """Phi = sum_i w_i V_i - mu/2 sum_i ||pi_i - pi_i*||^2 (dist2 (N,) the squared distances)."""
    return (weights * values).sum() - 0.5 * mu * dist2.sum()


class PolicyEstimate(nn.Module):
    """pi_hat: an exponential moving average of a policy network's parameters (3.4.2),

        pi_hat <- (1 - beta) pi_hat + beta pi

    The actor is shared by all agents (parameter sharing, agent id in its input), so one
    estimate network gives every agent's estimated policy pi_hat_j(o_j).
    """

    def __init__(self, policy: nn.Module, beta: float):
        super().__init__()
        self.net = copy.deepcopy(policy)
        for p in self.net.parameters():
            p.requires_grad_(False)
        self.beta = beta

    @torch.no_grad()
    def update(self, policy: nn.Module) -> None:
        for hat, p in zip(self.net.parameters(), policy.parameters()):
            hat.lerp_(p, self.beta)

    def forward(self, x: Tensor) -> Tensor:
        return self.net(x)
