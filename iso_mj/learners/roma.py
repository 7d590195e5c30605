"""ROMA (Wang et al., "ROMA: Multi-Agent Reinforcement Learning with Emergent Roles", ICML
2020), behind the shared learner interface: ``--algo roma``.

ROMA is QMIX (``qmix.py``: its mixer, TD loss, double Q, targets, epsilon schedule, on
``offpolicy.py``'s replay of windows) whose agents' utilities are conditioned on roles:

Roles (Sec. 3.1).  A role encoder gives each agent a role distribution p(rho_i | o_i) from
its own observation (with its one-hot id, as the ROMA code's input); Table 6's "n_roles = 4,
role dim = 64": a Categorical over ``n_roles`` roles, each with a learned ``role_dim``
embedding e_k, and the agent's role is rho_i = sum_k p_i(k) e_k (the ROMA code samples a
Gaussian role with the reparameterisation trick; with a finite role set we take the
expectation, which is differentiable and keeps the targets noise-free, while the entropy term
below drives p towards one role).  A role decoder (a hypernetwork) turns rho_i into the
weights and bias of the agent's last layer: Q_i(tau_i, .) = h_i W(rho_i) + b(rho_i), h_i the
agent's GRU state (the ``AgentRNN`` trunk, one network shared by all agents).

Identifiable roles (Sec. 3.2).  A trajectory encoder q_xi(rho_i | tau_i, o_i) reads the GRU
state before step t (detached, as the ROMA code) and o_i; the variational bound on the mutual
information I(rho_i; tau_i | o_i) gives

    L_I = E[ H(p(rho_i | o_i)) + KL(p(rho_i | o_i) || q_xi(rho_i | tau_i, o_i)) ]

(the ROMA code weighs the two terms, ``lambda_h`` and ``lambda_kl``).

Specialised roles (Sec. 3.3).  A learned dissimilarity d_phi(i, j) = |d_phi([rho_i, rho_j])|
and the mutual information of agent i's role with agent j's trajectory,
MI_ij = E_{rho ~ p_i}[log q_xi(rho | tau_j, o_j)], each min-max normalised over the pairs of
a team-step (the ROMA code), give

    L_D = [ sum_{i != j} d_ij - c * sum_{i != j} min(MI_ij + d_ij, 1) ] / N^2

(the relaxed "dissimilar roles where trajectories differ, few dissimilar pairs" objective:
the L1 term keeps D sparse, the clipped term asks every pair to be either identified or
dissimilar).  The total loss is L_TD (QMIX, Eq. 6 there) + lambda_h H + lambda_kl KL +
lambda_d L_D, minimised together with RMSprop at lr 5e-4 (Table 6).  Pairs and agents out of
play take no part.  Defaults of the weights are the ROMA code's SMAC ones.
"""

from __future__ import annotations

import copy

import torch
import torch.nn.functional as F
from pydantic import Field
from torch import Tensor, nn

from iso_mj.learners.base import EnvSpec, register
from iso_mj.learners.offpolicy import AgentRNN, check_finite, masked_mean, mlp, with_agent_id
from iso_mj.learners.qmix import QMIX, QMIXConfig

__all__ = ["ROMA", "ROMAAgent", "ROMAConfig", "role_losses"]


class ROMAConfig(QMIXConfig):
    """ROMA hyperparameters: Table 6 (4 roles, role dim 64, lr 5e-4), QMIX's for the rest, the ROMA code's loss weights."""

    n_roles: int = Field(4, ge=1, description="Roles in the role distribution (Table 6: 4).")
    role_dim: int = Field(64, ge=1, description="Role embedding size (Table 6: 64).")
    role_hidden: int = Field(64, ge=1, description="Hidden size of the role, trajectory and dissimilarity nets and the role decoder (ours).")
    lambda_h: float = Field(1e-4, ge=0, description="Weight of the role entropy H(p(rho|o)) in L_I (ROMA code: h_loss_weight 1e-4).")
    lambda_kl: float = Field(1e-4, ge=0, description="Weight of KL(p(rho|o) || q(rho|tau,o)) in L_I (ROMA code: kl_loss_weight 1e-4).")
    lambda_d: float = Field(1e-3, ge=0, description="Weight of the dissimilarity loss L_D (ROMA code: dis_loss_weight 1e-3).")
    soft_constraint: float = Field(1.0, ge=0, description="c of the clipped MI + dissimilarity term in L_D (ROMA code: 1.0).")


class ROMAAgent(AgentRNN):
    """AgentRNN's trunk (x -> Linear -> ReLU -> GRUCell) with a role-conditioned head, and ROMA's role nets."""

    def __init__(self, inp: int, hidden: int, n_actions: int, n_roles: int, role_dim: int, role_hidden: int):
        super().__init__(inp, hidden, n_actions)
        del self.fc2  # the head's weights come from the role decoder
        self.n_actions = n_actions
        self.role_encoder = mlp(inp, (role_hidden,), n_roles)  # p(rho | o)
        self.traj_encoder = mlp(hidden + inp, (role_hidden,), n_roles)  # q_xi(rho | tau, o)
        self.role_embed = nn.Parameter(torch.randn(n_roles, role_dim) / role_dim**0.5)  # e_1..e_K
        self.decoder = nn.Sequential(nn.Linear(role_dim, role_hidden), nn.LeakyReLU())
        self.decoder_w = nn.Linear(role_hidden, hidden * n_actions)
        self.decoder_b = nn.Linear(role_hidden, n_actions)
        self.dissimilarity = mlp(2 * role_dim, (role_hidden,), 1)  # d_phi

    def role_logits(self, x: Tensor) -> Tensor:
        """(..., in) -> log p(rho | o) (..., K)."""
        return F.log_softmax(self.role_encoder(x), -1)

    def traj_logits(self, h_prev: Tensor, x: Tensor) -> Tensor:
        """(..., H), (..., in) -> log q_xi(rho | tau, o) (..., K)."""
        return F.log_softmax(self.traj_encoder(torch.cat([h_prev, x], -1)), -1)

    def role(self, logp: Tensor) -> Tensor:
        """rho = sum_k p(k) e_k: (..., K) -> (..., role_dim)."""
        return logp.exp() @ self.role_embed

    def head(self, h: Tensor, x: Tensor) -> Tensor:
        """The role decoder's head: Q(tau, .) = h W(rho) + b(rho), rho from p(rho | o) of the same step's input."""
        z = self.decoder(self.role(self.role_logits(x)))
        w = self.decoder_w(z).unflatten(-1, (self.hidden, self.n_actions))
        return (h.unsqueeze(-2) @ w).squeeze(-2) + self.decoder_b(z)


def _minmax(x: Tensor, valid: Tensor) -> Tensor:
    """(..., N, N) -> values scaled to [0, 1] over the valid pairs of each (...) row (the ROMA code's normalisation)."""
    lo = x.masked_fill(~valid, float("inf")).amin((-2, -1), keepdim=True)
    hi = x.masked_fill(~valid, float("-inf")).amax((-2, -1), keepdim=True)
    lo, hi = torch.where(torch.isfinite(lo), lo, 0.0), torch.where(torch.isfinite(hi), hi, 0.0)
    return ((x - lo) / (hi - lo + 1e-12)) * valid


def role_losses(agent: ROMAAgent, logp: Tensor, logq: Tensor, rho: Tensor, masks: Tensor,
                soft_constraint: float = 1.0) -> dict[str, Tensor]:
    """ROMA's role losses over team-steps (..., N): log p (..., N, K), log q_xi (..., N, K), roles (..., N, E),
    masks (..., N) bool.  Returns the entropy H, the KL(p || q) (L_I's two terms, means over agents in play),
    L_D, and the mean normalised MI and dissimilarity over valid pairs."""
    N = masks.shape[-1]
    p = logp.exp()
    entropy = masked_mean(-(p * logp).sum(-1), masks)
    kl = masked_mean((p * (logp - logq)).sum(-1), masks)
    mi = torch.einsum("...ik,...jk->...ij", p, logq)  # MI_ij = E_{rho ~ p_i} log q_xi(rho | tau_j, o_j)
    pair = torch.cat([rho.unsqueeze(-2).expand(*rho.shape[:-2], N, N, rho.shape[-1]),
                      rho.unsqueeze(-3).expand(*rho.shape[:-2], N, N, rho.shape[-1])], -1)
    dis = agent.dissimilarity(pair).squeeze(-1).abs()  # d_ij
    valid = masks.unsqueeze(-1) & masks.unsqueeze(-2) & ~torch.eye(N, dtype=torch.bool)
    mi_n, dis_n = _minmax(mi, valid), _minmax(dis, valid)
    per_row = (dis_n.sum((-2, -1)) - soft_constraint * (torch.clamp(mi_n + dis_n, max=1.0) * valid).sum((-2, -1))) / N**2
    rows = valid.any(-1).any(-1)
    return {"entropy": entropy, "kl": kl, "dissimilarity_loss": masked_mean(per_row, rows),
            "mi": (mi_n.sum() / valid.sum().clamp_min(1)), "dissimilarity": (dis_n.sum() / valid.sum().clamp_min(1))}


@register("roma", ROMAConfig)
class ROMA(QMIX):
    """QMIX with role-conditioned agents and ROMA's role losses; see the module docstring."""

    def __init__(self, spec: EnvSpec, config: ROMAConfig, seed: int = 0):
        super().__init__(spec, config, seed)  # QMIX's mixer, buffer, schedule; its agent replaced below
        c = config
        self.agent = ROMAAgent(spec.obs_dim + self.N, self.H, self.A, c.n_roles, c.role_dim, c.role_hidden)
        self.agent_target = copy.deepcopy(self.agent).requires_grad_(False)
        self.opt = self._make_optimizer(self._params())
        self._window_roles: dict[str, Tensor] | None = None

    def role_distributions(self, obs: Tensor, h_prev: Tensor) -> tuple[Tensor, Tensor]:
        """p(rho_i | o_i) and q_xi(rho_i | tau_i, o_i), (..., N, K) each, for observations (..., N, d) and
        the GRU states before the step (..., N, H)."""
        x = with_agent_id(obs, self.N)
        return self.agent.role_logits(x).exp(), self.agent.traj_logits(h_prev, x).exp()

    def _agent_qs(self, b: dict[str, Tensor]) -> dict[str, Tensor]:
        """QMIX's window Q values, and the window's roles for ``_loss`` (the GRU state before each step)."""
        out = super()._agent_qs(b)
        x = with_agent_id(b["obs"], self.N)
        hs = out["hs"].detach()
        h_prev = torch.cat([b["carry"][:1], hs[:-1]], 0)
        h_prev[1:] = h_prev[1:] * (~b["first"][1:]).to(h_prev.dtype)[..., None, None]
        logp = self.agent.role_logits(x)
        self._window_roles = {"logp": logp, "logq": self.agent.traj_logits(h_prev, x), "rho": self.agent.role(logp)}
        return out

    def _loss(self, b: dict[str, Tensor]):
        c = self.config
        td, metrics = super()._loss(b)  # QMIX's TD loss on the role-conditioned agents
        r, self._window_roles = self._window_roles, None
        terms = role_losses(self.agent, r["logp"], r["logq"], r["rho"], b["masks"], c.soft_constraint)
        role_loss = c.lambda_h * terms["entropy"] + c.lambda_kl * terms["kl"] + c.lambda_d * terms["dissimilarity_loss"]
        check_finite("role", role_loss)
        with torch.no_grad():
            p = r["logp"].exp()
            m = b["masks"][..., None].to(p.dtype)
            usage = (p * m).sum((0, 1, 2)) / m.sum().clamp_min(1.0)
        v = {k: float(x.detach()) for k, x in terms.items()}
        metrics.update({"losses/role_mi": v["entropy"] + v["kl"], "losses/role_dissimilarity": v["dissimilarity_loss"],
                        "roles/entropy": v["entropy"], "roles/kl": v["kl"], "roles/mi": v["mi"],
                        "roles/dissimilarity": v["dissimilarity"],
                        **{f"roles/share/role_{k}": float(u) for k, u in enumerate(usage)}})
        return td + role_loss, metrics
