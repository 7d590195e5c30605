"""QMIX (Rashid et al., "QMIX: Monotonic Value Function Factorisation for Deep Multi-Agent
Reinforcement Learning", ICML 2018), behind the shared learner interface.

* Agents (Section 4.2): one recurrent Q network Q_i(tau_i, u_i) shared by all agents, a
  one-hot agent id in its input (``offpolicy.AgentRNN``; pymarl also feeds the last action,
  we do not).  Acting is epsilon-greedy on Q_i, epsilon annealed 1.0 -> 0.05 over 50k steps.
* Mixing network (Section 4.3, Fig. 2): Q_tot = w2^T ELU(w1^T Q + b1) + b2, whose weights
  w1 (N x 32) and w2 (32 x 1) are made by hypernetworks on the state s and passed through
  an absolute value, so dQ_tot / dQ_i >= 0 (Eq. 5: the monotonicity constraint).  b1 is a
  linear function of s, b2 a two-layer network (the state-dependent V(s)).  Table 6's
  "[64, 32]": hypernetwork hidden 64, mixing embedding 32 (pymarl: hypernet_embed 64,
  mixing_embed_dim 32).
* Loss (Eq. 6): sum_b (y_tot - Q_tot(tau, u, s))^2, y_tot = r + gamma Q_tot^-(tau', u', s')
  with u' = argmax of the *online* agents' Q at tau' (double Q, as pymarl) valued by the
  target agents and target mixer; targets are hard copies every 200 updates.

Agents out of play contribute Q_i = 0 to the mixer; the team reward is the sum of the
agents' rewards; the team bootstraps while any agent is still in play.
"""

from __future__ import annotations

import copy

import torch
from pydantic import Field
from torch import Tensor, nn

from iso_mj.learners.base import EnvSpec, register
from iso_mj.learners.offpolicy import RecurrentQConfig, RecurrentQLearner, masked_mean

__all__ = ["QMIX", "QMIXConfig", "QMixer"]


class QMIXConfig(RecurrentQConfig):
    """QMIX hyperparameters: Table 6 (mixing [64, 32], lr 5e-4), the rest pymarl's defaults."""

    hypernet_hidden: int = Field(64, ge=1, description="Hypernetwork hidden size (Table 6: 64).")
    mixing_embed: int = Field(32, ge=1, description="Mixing network embedding size (Table 6: 32).")


class QMixer(nn.Module):
    """Q_tot(Q_1..Q_N, s): (..., N), (..., S) -> (...); non-negative mixing weights."""

    def __init__(self, n_agents: int, state_dim: int, hyper_hidden: int = 64, embed: int = 32):
        super().__init__()
        self.n, self.embed = n_agents, embed
        self.hyper_w1 = nn.Sequential(nn.Linear(state_dim, hyper_hidden), nn.ReLU(), nn.Linear(hyper_hidden, n_agents * embed))
        self.hyper_w2 = nn.Sequential(nn.Linear(state_dim, hyper_hidden), nn.ReLU(), nn.Linear(hyper_hidden, embed))
        self.hyper_b1 = nn.Linear(state_dim, embed)
        self.hyper_b2 = nn.Sequential(nn.Linear(state_dim, embed), nn.ReLU(), nn.Linear(embed, 1))

    def weights(self, state: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """w1 (..., N, E) >= 0, b1 (..., E), w2 (..., E) >= 0, b2 (...)."""
        w1 = torch.abs(self.hyper_w1(state)).unflatten(-1, (self.n, self.embed))
        w2 = torch.abs(self.hyper_w2(state))
        return w1, self.hyper_b1(state), w2, self.hyper_b2(state).squeeze(-1)

    def forward(self, qs: Tensor, state: Tensor) -> Tensor:
        w1, b1, w2, b2 = self.weights(state)
        hidden = nn.functional.elu((qs.unsqueeze(-2) @ w1).squeeze(-2) + b1)
        return (hidden * w2).sum(-1) + b2


@register("qmix", QMIXConfig)
class QMIX(RecurrentQLearner):
    """QMIX; see the module docstring."""

    def __init__(self, spec: EnvSpec, config: QMIXConfig, seed: int = 0):
        super().__init__(spec, config, seed)
        self.mixer = QMixer(self.N, spec.state_dim, config.hypernet_hidden, config.mixing_embed)
        self.mixer_target = copy.deepcopy(self.mixer).requires_grad_(False)
        self.opt = self._make_optimizer(self._params())

    def _loss(self, b: dict[str, Tensor]):
        c = self.config
        out = self._agent_qs(b)
        mask, nmask = b["masks"], b["next_masks"]
        q_taken = out["q"].gather(-1, b["actions"].clamp_min(0)[..., None]).squeeze(-1) * mask
        q_tot = self.mixer(q_taken, b["state"])  # (L, M)
        with torch.no_grad():
            if c.double_q:
                a_next = out["q_next_online"].argmax(-1, keepdim=True)
                q_next = out["q_next_target"].gather(-1, a_next).squeeze(-1)
            else:
                q_next = out["q_next_target"].max(-1).values
            q_tot_next = self.mixer_target(q_next * nmask, b["next_state"])
            r = b["rewards"].sum(-1)
            y = r + c.gamma * nmask.any(-1).float() * q_tot_next  # Eq. 6 target
        valid = mask.any(-1)
        td = q_tot - y
        loss = masked_mean(td**2, valid)
        return loss, {"losses/td": float(loss.detach()), "q/q_tot": float(masked_mean(q_tot.detach(), valid)),
                      "q/target": float(masked_mean(y, valid))}
