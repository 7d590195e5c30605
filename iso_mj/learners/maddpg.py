"""MADDPG (Lowe et al., "Multi-Agent Actor-Critic for Mixed Cooperative-Competitive
Environments", NeurIPS 2017), behind the shared learner interface.

* An actor mu_i(o_i) and one centralised critic Q_i(x, a_1, ..., a_N) per agent (Section
  4.1, Eq. 4-6).  The critics have their own weights each: the N networks are evaluated
  together as one batched ensemble (``AgentwiseMLP``).  The actors are one network with a
  one-hot agent id in its input (``shared_actor``, the default since 2026-12-22, as EPyMARL's
  MADDPG), so mu_i still reads only o_i; ``shared_actor=False`` gives each agent its own
  actor, as the paper and the authors' code.  Why the default moved: on navigation n = 4
  the unshared actors reached greedy TSR 0.5 within 1M on 2 of 3 seeds, the shared one on
  3 of 3 (README).
  x is the env's global state; an agent out of play gives a zero action and a presence
  flag 0 to the critics.  Actors and critics are [400, 300] ReLU MLPs (Table 6).
* Critic (Eq. 6): L(theta_i) = E (Q_i(x, a) - y_i)^2,
  y_i = r_i + gamma Q_i'(x', a'_1..a'_N) with a'_j = mu_j'(o'_j) from the target actors.
* Actor (Eq. 5): grad J = E grad_theta mu_i(o_i) grad_{a_i} Q_i(x, a_1..a_N) at a_i = mu_i(o_i),
  the other agents' actions taken from the replay batch (as the authors' code).
* Discrete actions: the Gumbel-softmax (Section 4.1 and the code's SoftCategoricalPd): the
  actor's action in the critic is the soft sample softmax(logits + g), temperature 1, also
  for the target actions; acting samples argmax(logits + g), i.e. from softmax(logits);
  greedy evaluation takes argmax(logits).  The code's regulariser 1e-3 mean(logits^2) is kept.
  The authors' env took that soft vector as the action, so their critic trained on soft
  vectors; ours stores the index acted on, so the critic trains on one-hot actions and meets
  soft ones only in the target and the actor's gradient.  ``gumbel_hard`` (off by default, so
  Table 6's runs stand) makes both one-hot too: the straight-through Gumbel-softmax (Jang et
  al. 2017, Sec. 2.2), as EPyMARL's and maddpg-pytorch's MADDPG do.  Every update logs the
  target critic's Q at the soft sample and at its one-hot argmax (``critic/q_next_soft`` and
  ``critic/q_next_hard``, on 256 of the batch's rows), which says how far the soft input moves the target.
* Box actions: a deterministic tanh actor mapped onto [low, high] with Gaussian
  exploration noise (DDPG); the code's Gaussian policy is not reproduced.
* The authors' settings otherwise: Adam, gamma 0.95, tau 0.01 soft targets, batch 1024,
  an update every 100 env steps, gradient norm clipped to 0.5.  lr = 1e-2 for both, per
  Table 6 (and the code).  Replay holds 1e5 transitions (the code: 1e6; ours keeps the
  checkpoints small).
"""

from __future__ import annotations

import copy
import math
from typing import ClassVar

import gymnasium
import numpy as np
import torch
import torch.nn.functional as F
from pydantic import Field
from torch import Tensor, nn

from iso_mj.learners.base import ActOutput, EnvSpec, Learner, LearnerConfig, Transition, register
from iso_mj.learners.offpolicy import (StepBuffer, check_finite, masked_mean, run_due_updates, soft_update,
                                      transition_rows, with_agent_id)

__all__ = ["MADDPG", "MADDPGConfig", "AgentwiseMLP"]

DIAG_ROWS = 256  # batch rows on which the soft and one-hot targets are compared


class MADDPGConfig(LearnerConfig):
    """MADDPG hyperparameters: Table 6 (actor/critic [400, 300], lr 1e-2), the rest the authors' code."""

    actor_hidden: tuple[int, ...] = Field((400, 300), description="Actor MLP hidden sizes per agent (Table 6).")
    critic_hidden: tuple[int, ...] = Field((400, 300), description="Critic MLP hidden sizes per agent (Table 6).")
    lr_actor: float = Field(1e-2, gt=0, description="Actor learning rate (Table 6: alpha = 1e-2).")
    lr_critic: float = Field(1e-2, gt=0, description="Critic learning rate (Table 6: alpha = 1e-2).")
    gamma: float = Field(0.95, ge=0, le=1, description="Discount factor (the authors' code).")
    tau: float = Field(0.01, gt=0, le=1, description="Soft target update rate (the authors' code).")
    batch_size: int = Field(1024, ge=1, description="Replay batch size (the authors' code).")
    buffer_size: int = Field(100_000, ge=1, description="Replay capacity in transitions (code: 1e6).")
    learning_starts: int = Field(10_000, ge=0, description="Transitions stored before the first update (code: 25600).")
    update_every: float = Field(100.0, gt=0, description="Transitions stored per update (code: every 100 steps).")
    grad_clip: float = Field(0.5, gt=0, description="Max gradient norm (the authors' code).")
    gumbel_tau: float = Field(1.0, gt=0, description="Gumbel-softmax temperature (code: 1).")
    logit_reg: float = Field(1e-3, ge=0, description="Weight of mean(logits^2) in the actor loss (code: 1e-3).")
    gumbel_hard: bool = Field(False, description="Discrete: the critic's policy actions (target and actor loss) "
                              "one-hot, gradients straight through the soft sample; False: the soft sample, "
                              "as the authors' code.")
    explore_noise: float = Field(0.1, ge=0, description="Gaussian exploration std for Box actions (normalised units).")
    shared_actor: bool = Field(True, description="One actor for all agents, a one-hot agent id in its input "
                               "(parameter sharing, as EPyMARL's MADDPG); each output still reads only its own "
                               "o_i. False: one actor per agent, as the paper and the authors' code (greedy TSR "
                               "0.5 on navigation n = 4 within 1M on 2 of 3 seeds; shared: 3 of 3, README).")
    added_fields: ClassVar[dict] = {"shared_actor": False}  # runs before 2026-12-22 had one actor per agent


class AgentwiseLinear(nn.Module):
    """N independent Linear layers applied at once: (N, M, in) -> (N, M, out)."""

    def __init__(self, n: int, inp: int, out: int):
        super().__init__()
        bound = 1.0 / math.sqrt(inp)  # nn.Linear's default init, per agent
        self.weight = nn.Parameter(torch.empty(n, inp, out).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.empty(n, 1, out).uniform_(-bound, bound))

    def forward(self, x: Tensor) -> Tensor:
        return torch.baddbmm(self.bias, x, self.weight)


class AgentwiseMLP(nn.Module):
    """N separate ReLU MLPs (one per agent, no shared weights): (N, M, in) -> (N, M, out)."""

    def __init__(self, n: int, inp: int, hidden: tuple[int, ...], out: int):
        super().__init__()
        sizes = [inp, *hidden, out]
        self.layers = nn.ModuleList(AgentwiseLinear(n, a, b) for a, b in zip(sizes[:-1], sizes[1:]))

    def forward(self, x: Tensor) -> Tensor:
        for k, layer in enumerate(self.layers):
            x = layer(x)
            if k < len(self.layers) - 1:
                x = torch.relu(x)
        return x


@register("maddpg", MADDPGConfig)
class MADDPG(Learner):
    """MADDPG; see the module docstring."""

    discrete_actions = True
    continuous_actions = True
    on_policy = False
    centralised_critic = True

    def __init__(self, spec: EnvSpec, config: MADDPGConfig, seed: int = 0):
        super().__init__(spec, config, seed)
        c = config
        torch.manual_seed(seed)
        self.np_rng = np.random.default_rng(seed)
        self.torch_gen = torch.Generator().manual_seed(seed)
        N, d, S, A = spec.n_agents, spec.obs_dim, spec.state_dim, spec.action_dim
        self.N, self.A = N, A
        if isinstance(spec.action_space, gymnasium.spaces.Box):
            self._low = torch.as_tensor(np.asarray(spec.action_space.low, np.float32).reshape(-1))
            self._high = torch.as_tensor(np.asarray(spec.action_space.high, np.float32).reshape(-1))
        # shared: one MLP (an ensemble of 1) over every agent's (o_i, id) row
        self.actor = (AgentwiseMLP(1, d + N, tuple(c.actor_hidden), A) if c.shared_actor
                      else AgentwiseMLP(N, d, tuple(c.actor_hidden), A))
        self.critic = AgentwiseMLP(N, S + N * (A + 1), tuple(c.critic_hidden), 1)
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=c.lr_actor)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=c.lr_critic)
        self.buffer = StepBuffer(spec, capacity=c.buffer_size)
        self._due = 0.0
        self.n_updates = 0

    # ------------------------------------------------------------------ networks

    def actor_out(self, obs: Tensor, target: bool = False) -> Tensor:
        """(M, N, d) -> (M, N, A): agent i's output reads o_i only (and, shared, its id)."""
        net = self.actor_target if target else self.actor
        if self.config.shared_actor:
            M, N = obs.shape[:2]
            return net(with_agent_id(obs, N).reshape(1, M * N, -1)).reshape(M, N, -1)
        return net(obs.transpose(0, 1)).transpose(0, 1)

    def q_values(self, state: Tensor, actions: Tensor, present: Tensor, target: bool = False) -> Tensor:
        """Q_i(x, a_1..a_N) for every i: state (M, S), actions (M, N, A) or per-critic (N, M, N, A),
        present (M, N) -> (M, N)."""
        net = self.critic_target if target else self.critic
        M = state.shape[0]
        if actions.dim() == 3:
            actions = actions[None].expand(self.N, -1, -1, -1)
        joint = torch.cat([actions * present[None, ..., None], present[None, ..., None].expand(self.N, -1, -1, 1).to(actions.dtype)], -1)
        x = torch.cat([state[None].expand(self.N, -1, -1), joint.reshape(self.N, M, -1)], -1)
        return net(x).squeeze(-1).transpose(0, 1)

    def _gumbel_soft(self, logits: Tensor) -> Tensor:
        u = torch.rand(logits.shape, generator=self.torch_gen).clamp_(1e-10, 1.0 - 1e-7)
        return torch.softmax((logits - torch.log(-torch.log(u))) / self.config.gumbel_tau, -1)

    @staticmethod
    def _one_hot_of(soft: Tensor) -> Tensor:
        """The one-hot argmax of a soft sample, with the soft sample's gradient (straight-through)."""
        hard = F.one_hot(soft.argmax(-1), soft.shape[-1]).to(soft.dtype)
        return hard - soft.detach() + soft

    def _policy(self, out: Tensor) -> Tensor:
        """Actor outputs -> the critic's action input: a Gumbel-softmax sample (one-hot with
        ``gumbel_hard``) or tanh."""
        if not self.spec.discrete:
            return torch.tanh(out)
        soft = self._gumbel_soft(out)
        return self._one_hot_of(soft) if self.config.gumbel_hard else soft

    def _encode(self, actions: Tensor) -> Tensor:
        if self.spec.discrete:
            return F.one_hot((actions - self.spec.action_space.start).clamp_min(0), self.A).float()
        return 2.0 * (actions.float() - self._low) / (self._high - self._low) - 1.0

    # ------------------------------------------------------------------ acting

    @torch.no_grad()
    def act(self, obs, masks, explore, carry=None) -> ActOutput:
        out = self.actor_out(torch.as_tensor(obs, dtype=torch.float32))
        B, N = masks.shape
        if self.spec.discrete:
            idx = (self._gumbel_soft(out) if explore else out).argmax(-1)
            return ActOutput((idx + self.spec.action_space.start).numpy().astype(np.int64), carry)
        a = torch.tanh(out)
        if explore and self.config.explore_noise > 0:
            a = (a + self.config.explore_noise * torch.randn(a.shape, generator=self.torch_gen)).clamp(-1.0, 1.0)
        env_a = torch.minimum(torch.maximum(self._low + (a + 1.0) * 0.5 * (self._high - self._low), self._low), self._high)
        return ActOutput(env_a.numpy().astype(np.float32).reshape(B, N, *self.spec.action_space.shape), carry)

    # ------------------------------------------------------------------ storing and learning

    def observe(self, batch: Transition) -> None:
        self.buffer.add(transition_rows(batch, self.spec))
        self._due += len(batch.obs) / self.config.update_every

    def update(self) -> dict[str, float]:
        return run_due_updates(self, len(self.buffer) >= max(self.config.learning_starts, 1))

    def _update_once(self) -> dict[str, float]:
        c, N = self.config, self.N
        raw = self.buffer.sample_windows(self.np_rng, c.batch_size, 1)
        b = {k: torch.as_tensor(v[0]) for k, v in raw.items()}
        mask, nmask = b["masks"], b["next_masks"]
        fm = mask.float()

        # ---- critics (Eq. 6)
        diag = {}
        with torch.no_grad():
            out_next = self.actor_out(b["next_obs"], target=True)
            if self.spec.discrete:
                soft = self._gumbel_soft(out_next)
                hard = self._one_hot_of(soft)
                q_next = self.q_values(b["next_state"], hard if c.gumbel_hard else soft, nmask, target=True)
                # the other input on DIAG_ROWS rows of the same sample: a whole second forward cost ~8 %
                # of an update, for a diagnostic
                k = slice(0, DIAG_ROWS)
                q_other = self.q_values(b["next_state"][k], (soft if c.gumbel_hard else hard)[k], nmask[k], target=True)
                q_soft, q_hard = (q_other, q_next[k]) if c.gumbel_hard else (q_next[k], q_other)
                diag = {"critic/q_next_soft": float(masked_mean(q_soft, nmask[k])),
                        "critic/q_next_hard": float(masked_mean(q_hard, nmask[k]))}
            else:
                q_next = self.q_values(b["next_state"], torch.tanh(out_next), nmask, target=True)
            y = b["rewards"] + c.gamma * (~b["terminated"]).float() * q_next
        a_taken = self._encode(b["actions"])
        q = self.q_values(b["state"], a_taken, mask)
        l_critic = (((q - y) ** 2) * fm).sum(0).div(fm.sum(0).clamp_min(1.0)).sum()  # sum_i L(theta_i)
        check_finite("critic", l_critic)
        self.critic_opt.zero_grad(set_to_none=True)
        l_critic.backward()
        nn.utils.clip_grad_norm_(self.critic.parameters(), c.grad_clip)
        self.critic_opt.step()

        # ---- actors (Eq. 5): critic i gets a_i = mu_i(o_i), the others' actions from the batch
        logits = self.actor_out(b["obs"])
        a_own = self._policy(logits)
        eye = torch.eye(N, dtype=torch.bool)[:, None, :, None]  # (critic i, 1, slot j, 1)
        joint = torch.where(eye, a_own[None], a_taken[None])  # (N, M, N, A)
        q_pi = self.q_values(b["state"], joint, mask)  # (M, N): [m, i] = Q_i(x, mu_i(o_i), a_-i)
        pg = -((q_pi * fm).sum(0) / fm.sum(0).clamp_min(1.0)).sum()
        reg = ((logits**2).mean(-1) * fm).sum() / fm.sum().clamp_min(1.0)
        l_actor = pg + c.logit_reg * reg
        check_finite("actor", l_actor)
        self.actor_opt.zero_grad(set_to_none=True)
        l_actor.backward()
        nn.utils.clip_grad_norm_(self.actor.parameters(), c.grad_clip)
        self.actor_opt.step()
        self.critic.zero_grad(set_to_none=True)  # the actor loss left gradients there; never stepped

        soft_update(self.actor_target, self.actor, c.tau)
        soft_update(self.critic_target, self.critic, c.tau)
        self.n_updates += 1
        return {"losses/critic": float(l_critic.detach()), "losses/actor": float(l_actor.detach()),
                "critic/q_mean": float((q.detach() * fm).sum() / fm.sum().clamp_min(1.0)), **diag}

    # ------------------------------------------------------------------ state

    def _modules(self) -> dict[str, nn.Module]:
        return {"actor": self.actor, "critic": self.critic, "actor_target": self.actor_target,
                "critic_target": self.critic_target}

    def state_dict(self, include_buffer: bool = True) -> dict:
        return {"modules": {k: m.state_dict() for k, m in self._modules().items()},
                "actor_opt": self.actor_opt.state_dict(), "critic_opt": self.critic_opt.state_dict(),
                "buffer": self.buffer.state_dict() if include_buffer else None,
                "np_rng": self.np_rng.bit_generator.state, "torch_gen": self.torch_gen.get_state(),
                "due": self._due, "n_updates": self.n_updates}

    def load_state_dict(self, state: dict) -> None:
        for k, m in self._modules().items():
            m.load_state_dict(state["modules"][k])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        if state.get("buffer") is not None:
            self.buffer.load_state_dict(state["buffer"])
        self.np_rng.bit_generator.state = state["np_rng"]
        self.torch_gen.set_state(state["torch_gen"])
        self._due, self.n_updates = float(state["due"]), int(state["n_updates"])
