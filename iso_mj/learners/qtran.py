"""QTRAN-base (Son et al., "QTRAN: Learning to Factorize with Transformation for Cooperative
Multi-Agent Reinforcement Learning", ICML 2019), behind the shared learner interface.

* Individual Q_i(tau_i, u_i): the recurrent agents of QMIX (``offpolicy.AgentRNN``,
  shared, agent id), acting epsilon-greedily; decentralised execution uses only these.
* Joint action-value Q_jt(tau, u) and state value V_jt(tau) -- the transformation network,
  Table 6's [64, 64]: Q_jt = MLP([s, sum_i e(h_i, u_i)]) with e an encoding of the agent's
  hidden state and one-hot action (the "qtran_paper" architecture of pymarl, Section 3.1),
  V_jt = MLP(s).
* Losses (Section 3.2, Eq. 6-8), with ubar = the greedy joint action of the Q_i:

    L_td   = (Q_jt(tau, u) - y)^2,     y = r + gamma Q_jt^-(tau', ubar')
    L_opt  = (sum_i Q_i(ubar_i) - Q_jt(tau, ubar).detach() + V_jt)^2
    L_nopt = (min(sum_i Q_i(u_i) - Q_jt(tau, u).detach() + V_jt, 0))^2
    L      = L_td + lambda_opt L_opt + lambda_nopt L_nopt

  Q_jt is detached in L_opt and L_nopt ("Q_jt-hat" in the paper: the constraints move the
  Q_i and V_jt towards a factorisation of Q_jt, not Q_jt towards them).  ubar' comes from the
  online agents (double Q, as pymarl) and is valued by the target networks.
* Table 6 gives one "lambda = 5e-3"; we read it as the weight of both constraint losses
  (lambda_opt = lambda_nopt; pymarl uses 1 and 0.1).  The Q_i heads learn from the
  constraint losses only, and Adam/RMSprop steps hardly depend on a loss's scale there.

Theorem 1 of the paper: Q_jt is factorised by the Q_i (greedy actions agree) iff the
constraint terms vanish (= 0 at ubar, >= 0 elsewhere); ``constraint_losses`` is that
check, and tests/test_baselines.py uses it on hand-built matrix games.
"""

from __future__ import annotations

import copy

import torch
import torch.nn.functional as F
from pydantic import Field
from torch import Tensor, nn

from iso_mj.learners.base import EnvSpec, register
from iso_mj.learners.offpolicy import RecurrentQConfig, RecurrentQLearner, masked_mean, mlp

__all__ = ["QTRAN", "QTRANConfig", "QTranMixer", "constraint_losses"]


class QTRANConfig(RecurrentQConfig):
    """QTRAN-base hyperparameters: Table 6 (transformation network [64, 64], lambda 5e-3), the rest pymarl's."""

    transform_hidden: tuple[int, ...] = Field((64, 64), description="Q_jt and V_jt MLP hidden sizes (Table 6).")
    lambda_opt: float = Field(5e-3, ge=0, description="Weight of L_opt (Table 6's lambda; pymarl: 1).")
    lambda_nopt: float = Field(5e-3, ge=0, description="Weight of L_nopt (Table 6's lambda; pymarl: 0.1).")


class QTranMixer(nn.Module):
    """Q_jt(s, h, u) and V_jt(s): (..., S), (..., N, H), (..., N, A) one-hot, (..., N) mask -> (...), (...)."""

    def __init__(self, state_dim: int, hidden: int, n_actions: int, sizes: tuple[int, ...]):
        super().__init__()
        e = hidden + n_actions
        self.encode = nn.Sequential(nn.Linear(e, e), nn.ReLU(), nn.Linear(e, e))
        self.q = mlp(state_dim + e, sizes, 1)
        self.v = mlp(state_dim, sizes, 1)

    def joint_q(self, state: Tensor, h: Tensor, u: Tensor, mask: Tensor) -> Tensor:
        enc = (self.encode(torch.cat([h, u], -1)) * mask[..., None].to(h.dtype)).sum(-2)
        return self.q(torch.cat([state, enc], -1)).squeeze(-1)

    def value(self, state: Tensor) -> Tensor:
        return self.v(state).squeeze(-1)


def constraint_losses(q_sum_greedy: Tensor, q_jt_greedy: Tensor, q_sum_taken: Tensor, q_jt_taken: Tensor,
                      v: Tensor, valid: Tensor | None = None) -> tuple[Tensor, Tensor]:
    """(L_opt, L_nopt) of Eq. 7 and 8 (Q_jt detached); each argument has one entry per sample."""
    if valid is None:
        valid = torch.ones_like(v, dtype=torch.bool)
    opt = q_sum_greedy - q_jt_greedy.detach() + v
    nopt = (q_sum_taken - q_jt_taken.detach() + v).clamp(max=0.0)
    return masked_mean(opt**2, valid), masked_mean(nopt**2, valid)


@register("qtran", QTRANConfig)
class QTRAN(RecurrentQLearner):
    """QTRAN-base; see the module docstring."""

    def __init__(self, spec: EnvSpec, config: QTRANConfig, seed: int = 0):
        super().__init__(spec, config, seed)
        self.mixer = QTranMixer(spec.state_dim, self.H, self.A, tuple(config.transform_hidden))
        self.mixer_target = copy.deepcopy(self.mixer).requires_grad_(False)
        self.opt = self._make_optimizer(self._params())

    def _loss(self, b: dict[str, Tensor]):
        c = self.config
        out = self._agent_qs(b)
        mask, nmask = b["masks"], b["next_masks"]
        q, hs = out["q"], out["hs"]
        fm = mask.to(q.dtype)
        u = F.one_hot(b["actions"].clamp_min(0), self.A).to(q.dtype)
        q_jt = self.mixer.joint_q(b["state"], hs, u, mask)
        v = self.mixer.value(b["state"])
        with torch.no_grad():  # L_td target (Eq. 6)
            q_src = out["q_next_online"] if c.double_q else out["q_next_target"]
            u_next = F.one_hot(q_src.argmax(-1), self.A).to(q.dtype)
            q_jt_next = self.mixer_target.joint_q(b["next_state"], out["ths_next"], u_next, nmask)
            y = b["rewards"].sum(-1) + c.gamma * nmask.any(-1).to(q.dtype) * q_jt_next
        valid = mask.any(-1)
        l_td = masked_mean((q_jt - y) ** 2, valid)
        q_max, a_max = q.max(-1)
        u_bar = F.one_hot(a_max, self.A).to(q.dtype)
        q_jt_bar = self.mixer.joint_q(b["state"], hs, u_bar, mask)  # online nets, as pymarl (authors' advice)
        q_taken = q.gather(-1, b["actions"].clamp_min(0)[..., None]).squeeze(-1)
        l_opt, l_nopt = constraint_losses((q_max * fm).sum(-1), q_jt_bar, (q_taken * fm).sum(-1), q_jt, v, valid)
        loss = l_td + c.lambda_opt * l_opt + c.lambda_nopt * l_nopt
        return loss, {"losses/td": float(l_td.detach()), "losses/opt": float(l_opt.detach()),
                      "losses/nopt": float(l_nopt.detach()), "losses/total": float(loss.detach()),
                      "q/q_jt": float(masked_mean(q_jt.detach(), valid)), "q/v": float(masked_mean(v.detach(), valid))}
