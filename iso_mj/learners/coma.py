"""COMA (Foerster et al., "Counterfactual Multi-Agent Policy Gradients", AAAI 2018), behind
the shared learner interface.  On-policy: it learns from its own rollouts only.

* Actor (Section 4): one recurrent policy pi(u_i | tau_i) shared by the agents (GRU hidden
  64, Table 6; a one-hot agent id in its input; ``offpolicy.AgentRNN``).  Acting samples
  from it with pymarl's epsilon floor, (1 - eps) pi + eps / |A|, eps annealed 0.5 -> 0.01
  over 100k env steps (its ``multinomial`` selector); the actor loss reads the same floored
  policy, as pymarl's does.  Evaluation takes the argmax.
* Centralised critic (Section 4, "Efficient critic representation"): for agent i it reads
  [s, o_i, u^{-i} one-hot (its own slot zeroed), presence flags, agent id] and outputs
  Q(s, (u^{-i}, u'_i)) for every own action u'_i in one pass.
* Counterfactual baseline (Eq. 4): A_i(s, u) = Q(s, u) - sum_{u'_i} pi(u'_i | tau_i) Q(s, (u^{-i}, u'_i)),
  the expectation of Q over agent i's own actions with the others' actions fixed
  (``counterfactual_advantage``).  Actor loss: -E[A_i log pi(u_i | tau_i)] (A detached)
  - entropy_coef H(pi) (Table 6: entropy coefficient 1e-3).
* Critic targets: TD(lambda) returns (Section 4; lambda 0.8, pymarl) from the target critic,
  hard-copied every 200 critic steps: G_t = r_t + gamma [(1 - lambda) Q^-_{t+1} + lambda G_{t+1}].
  Q^-_{t+1} uses the actions taken at t + 1; where the rollout or the episode was cut (time
  limit, rollout end, checkpoint) the next joint action is sampled from the current policy
  at next_obs (as pymarl stores the actions chosen in the last state).
* Rollouts: ``rollout_len`` steps of every world, then one update (one pass of critic
  minibatches, then one actor step), then the rollout is dropped.  The critic takes one
  step per 8 samples, as pymarl's does (one step per time step of its batch of 8 episodes):
  with 256 samples a step (our first default) it took 4 steps per 1024-step rollout, its
  TD loss on navigation stayed at 5-13 to 1M steps, and the actor's entropy fell to ~0.1
  on that unfitted critic (results/bench_learning/baselines_1M_coma_mb256/).

The team reward is the sum of the agents' rewards; agent i's return bootstraps while it is
in play.  Optimisers: RMSprop (alpha 0.99, eps 1e-5), lr 5e-4 for both (pymarl).
"""

from __future__ import annotations

import copy

import numpy as np
import torch
import torch.nn.functional as F
from pydantic import Field
from torch import Tensor, nn

from iso_mj.learners.base import ActOutput, EnvSpec, Learner, LearnerConfig, Transition, register
from iso_mj.learners.offpolicy import (
    AgentRNN,
    EpisodeTracker,
    EpsilonSchedule,
    StepBuffer,
    check_finite,
    hard_update,
    masked_mean,
    mlp,
    transition_rows,
    with_agent_id,
)

__all__ = ["COMA", "COMAConfig", "counterfactual_advantage"]


class COMAConfig(LearnerConfig):
    """COMA hyperparameters: Table 6 (GRU hidden 64, entropy 1e-3), the rest pymarl's."""

    rnn_hidden: int = Field(64, ge=1, description="Actor GRU hidden size (Table 6: 64).")
    critic_hidden: tuple[int, ...] = Field((128, 128), description="Critic MLP hidden sizes (pymarl: 128, 128).")
    lr_actor: float = Field(5e-4, gt=0, description="Actor learning rate (pymarl).")
    lr_critic: float = Field(5e-4, gt=0, description="Critic learning rate (pymarl).")
    gamma: float = Field(0.99, ge=0, le=1, description="Discount factor.")
    td_lambda: float = Field(0.8, ge=0, le=1, description="TD(lambda) of the critic targets (pymarl).")
    entropy_coef: float = Field(1e-3, ge=0, description="Entropy bonus of the actor (Table 6).")
    rollout_len: int = Field(128, ge=2, description="Steps of every world per update. Ours (pymarl: 8 whole episodes).")
    critic_minibatch: int = Field(8, ge=1, description="Samples (world steps) per critic step; one pass per rollout "
                                  "(pymarl: one step per time step of 8 episodes).")
    target_update_every: int = Field(200, ge=1, description="Critic steps between hard target copies (pymarl).")
    grad_clip: float = Field(10.0, gt=0, description="Max gradient norm (pymarl).")
    epsilon_start: float = Field(0.5, ge=0, le=1, description="Epsilon floor of the acting policy at the start (pymarl).")
    epsilon_finish: float = Field(0.01, ge=0, le=1, description="Epsilon floor after the anneal (pymarl).")
    epsilon_anneal_steps: int = Field(100_000, ge=0, description="Env steps of the linear floor anneal (pymarl).")


def counterfactual_advantage(q_all: Tensor, pi: Tensor, actions: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Eq. 4: q_all (..., A) = Q(s, (u^{-i}, a)) for each own action a, pi (..., A), actions (...)
    -> (Q(s, u), baseline = sum_a pi(a) Q(s, (u^{-i}, a)), advantage)."""
    q_taken = q_all.gather(-1, actions[..., None]).squeeze(-1)
    baseline = (pi * q_all).sum(-1)
    return q_taken, baseline, q_taken - baseline


class COMACritic(nn.Module):
    """Q_i(s, (u^{-i}, .)) for every agent i: (..., S), (..., N, d), (..., N, A) one-hot, (..., N) -> (..., N, A)."""

    def __init__(self, state_dim: int, obs_dim: int, n: int, n_actions: int, hidden: tuple[int, ...]):
        super().__init__()
        self.n, self.A = n, n_actions
        self.net = mlp(state_dim + obs_dim + n * n_actions + 2 * n, hidden, n_actions)

    def inputs(self, state: Tensor, obs: Tensor, u: Tensor, present: Tensor) -> Tensor:
        N, A = self.n, self.A
        lead = obs.shape[:-2]
        p = present.to(obs.dtype)
        u = u * p[..., None]
        others = u[..., None, :, :].expand(*lead, N, N, A) * (1.0 - torch.eye(N, dtype=obs.dtype))[..., None]  # [i, j]: j's action, own zeroed
        parts = [state[..., None, :].expand(*lead, N, state.shape[-1]), obs, others.reshape(*lead, N, N * A),
                 p[..., None, :].expand(*lead, N, N), torch.eye(N, dtype=obs.dtype).expand(*lead, N, N)]
        return torch.cat(parts, -1)

    def forward(self, state: Tensor, obs: Tensor, u: Tensor, present: Tensor) -> Tensor:
        return self.net(self.inputs(state, obs, u, present))


@register("coma", COMAConfig)
class COMA(Learner):
    """COMA; see the module docstring."""

    discrete_actions = True
    continuous_actions = False
    on_policy = True
    centralised_critic = True

    def __init__(self, spec: EnvSpec, config: COMAConfig, seed: int = 0):
        super().__init__(spec, config, seed)
        c = config
        torch.manual_seed(seed)
        self.np_rng = np.random.default_rng(seed)  # critic minibatches
        self.torch_gen = torch.Generator().manual_seed(seed)  # action sampling
        self.N, self.A, self.H = spec.n_agents, spec.action_dim, c.rnn_hidden
        self.actor = AgentRNN(spec.obs_dim + self.N, self.H, self.A)
        self.critic = COMACritic(spec.state_dim, spec.obs_dim, self.N, self.A, tuple(c.critic_hidden))
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor_opt = torch.optim.RMSprop(self.actor.parameters(), lr=c.lr_actor, alpha=0.99, eps=1e-5)
        self.critic_opt = torch.optim.RMSprop(self.critic.parameters(), lr=c.lr_critic, alpha=0.99, eps=1e-5)
        self.buffer = StepBuffer(spec, steps=c.rollout_len, carry_dim=self.H)
        self.tracker = EpisodeTracker()
        self.n_updates = self.critic_steps = self.env_steps = 0
        self.epsilon = EpsilonSchedule(c.epsilon_start, c.epsilon_finish, c.epsilon_anneal_steps)

    # ------------------------------------------------------------------ acting

    def initial_carry(self, batch: int) -> np.ndarray:
        return np.zeros((batch, self.N, self.H), np.float32)

    def reset_carry(self, carry, rows):
        self.tracker.note_reset(rows)
        return super().reset_carry(carry, rows)

    def _policy(self, logits: Tensor) -> Tensor:
        """The acting policy: softmax with pymarl's epsilon floor at the current env step."""
        eps = self.epsilon(self.env_steps)
        return (1.0 - eps) * torch.softmax(logits, -1) + eps / self.A

    def _sample(self, logits: Tensor) -> Tensor:
        flat = self._policy(logits).reshape(-1, self.A)
        return torch.multinomial(flat, 1, generator=self.torch_gen).view(logits.shape[:-1])

    @torch.no_grad()
    def act(self, obs, masks, explore, carry=None) -> ActOutput:
        B = obs.shape[0]
        h = torch.zeros(B, self.N, self.H) if carry is None else torch.as_tensor(carry, dtype=torch.float32)
        logits, h = self.actor.step(with_agent_id(torch.as_tensor(obs, dtype=torch.float32), self.N), h)
        idx = self._sample(logits) if explore else logits.argmax(-1)
        return ActOutput((idx + self.spec.action_space.start).numpy().astype(np.int64), h.numpy())

    # ------------------------------------------------------------------ storing

    def observe(self, batch: Transition) -> None:
        rows = transition_rows(batch, self.spec)
        rows["first"] = self.tracker.first(batch)
        B = len(batch.obs)
        carry = batch.carry if batch.carry is not None else np.zeros((B, self.N, self.H), np.float32)
        rows["carry"] = carry.astype(np.float16)
        self.buffer.add(rows)
        self.env_steps += B

    # ------------------------------------------------------------------ learning

    def update(self) -> dict[str, float]:
        if self.buffer.size < self.config.rollout_len:
            return {}
        b = {k: torch.as_tensor(v) for k, v in self.buffer.all().items()}
        self.buffer.clear()
        out = self._learn(b)
        self.n_updates += 1
        out["train/updates"] = float(self.n_updates)
        return out

    def _learn(self, b: dict[str, Tensor]) -> dict[str, float]:
        c, N, A = self.config, self.N, self.A
        T = b["obs"].shape[0]
        start = self.spec.action_space.start
        acts = (b["actions"] - start).clamp_min(0)
        mask, nmask = b["masks"], b["next_masks"]
        u = F.one_hot(acts, A).float()
        x, xn = with_agent_id(b["obs"], N), with_agent_id(b["next_obs"], N)

        # ---- actor over the rollout (from the stored carry), and next actions where the data has none
        logits, hs = self.actor.unroll(x, b["carry"][0].float(), b["first"])
        with torch.no_grad():
            logits_next, _ = self.actor.head_next(xn, hs)
            sampled_next = self._sample(logits_next)
            done = b["truncated"] | ~nmask.any(-1)  # (T, B): the episode ended at t
            cont = torch.zeros_like(done)
            cont[:-1] = ~done[:-1] & ~b["first"][1:]
            stored_next = torch.cat([acts[1:], acts[-1:]], 0)
            u_next = F.one_hot(torch.where(cont[..., None], stored_next, sampled_next), A).float()
            q_next = self.critic_target(b["next_state"], b["next_obs"], u_next, nmask)
            q_next = q_next.gather(-1, u_next.argmax(-1, keepdim=True)).squeeze(-1)  # (T, B, N)
            # TD(lambda) returns, backwards; one-step where the next step is not in the rollout
            r = b["rewards"].sum(-1, keepdim=True).expand(-1, -1, N)
            boot = nmask.float()
            G = torch.zeros_like(q_next)
            nxt = torch.zeros_like(q_next[0])
            for t in reversed(range(T)):
                lam = c.td_lambda * cont[t].float()[:, None]
                G[t] = r[t] + c.gamma * boot[t] * (q_next[t] + lam * (nxt - q_next[t]))
                nxt = G[t]

        # ---- critic: one pass of minibatches over the rollout's world steps
        flat = {k: b[k].flatten(0, 1) for k in ("state", "obs", "masks")}
        flat_u, flat_a, flat_G = u.flatten(0, 1), acts.flatten(0, 1), G.flatten(0, 1)
        perm = self.np_rng.permutation(flat_u.shape[0])
        closs = []
        for s in range(0, len(perm), c.critic_minibatch):
            idx = torch.as_tensor(perm[s:s + c.critic_minibatch])
            m = flat["masks"][idx]
            q_all = self.critic(flat["state"][idx], flat["obs"][idx], flat_u[idx], m)
            q_taken = q_all.gather(-1, flat_a[idx][..., None]).squeeze(-1)
            loss = masked_mean((q_taken - flat_G[idx]) ** 2, m)
            check_finite("critic", loss)
            self.critic_opt.zero_grad(set_to_none=True)
            loss.backward()
            nn.utils.clip_grad_norm_(self.critic.parameters(), c.grad_clip)
            self.critic_opt.step()
            self.critic_steps += 1
            closs.append(float(loss.detach()))
            if self.critic_steps % c.target_update_every == 0:
                hard_update(self.critic_target, self.critic)

        # ---- actor: counterfactual advantages (Eq. 4)
        with torch.no_grad():
            q_all = self.critic(b["state"], b["obs"], u, mask)
        pi = self._policy(logits)
        logp = pi.log()
        _, baseline, adv = counterfactual_advantage(q_all, pi.detach(), acts)
        logp_taken = logp.gather(-1, acts[..., None]).squeeze(-1)
        entropy = -(pi * logp).sum(-1)
        l_actor = -masked_mean(adv * logp_taken, mask) - c.entropy_coef * masked_mean(entropy, mask)
        check_finite("actor", l_actor)
        self.actor_opt.zero_grad(set_to_none=True)
        l_actor.backward()
        gn = nn.utils.clip_grad_norm_(self.actor.parameters(), c.grad_clip)
        self.actor_opt.step()
        return {"losses/critic": float(np.mean(closs)), "losses/actor": float(l_actor.detach()),
                "actor/entropy": float(masked_mean(entropy.detach(), mask)),
                "actor/advantage": float(masked_mean(adv, mask)), "train/grad_norm": float(gn),
                "train/epsilon": self.epsilon(self.env_steps)}

    # ------------------------------------------------------------------ state

    def _modules(self) -> dict[str, nn.Module]:
        return {"actor": self.actor, "critic": self.critic, "critic_target": self.critic_target}

    def state_dict(self) -> dict:
        return {"modules": {k: m.state_dict() for k, m in self._modules().items()},
                "actor_opt": self.actor_opt.state_dict(), "critic_opt": self.critic_opt.state_dict(),
                "buffer": self.buffer.state_dict(), "tracker": self.tracker.state_dict(),
                "np_rng": self.np_rng.bit_generator.state, "torch_gen": self.torch_gen.get_state(),
                "n_updates": self.n_updates, "critic_steps": self.critic_steps, "env_steps": self.env_steps}

    def load_state_dict(self, state: dict) -> None:
        for k, m in self._modules().items():
            m.load_state_dict(state["modules"][k])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        if state.get("buffer") is not None:  # None: a policy loaded for acting, without its rollout
            self.buffer.load_state_dict(state["buffer"])
        self.tracker.load_state_dict(state["tracker"])
        self.np_rng.bit_generator.state = state["np_rng"]
        self.torch_gen.set_state(state["torch_gen"])
        self.n_updates, self.critic_steps = int(state["n_updates"]), int(state["critic_steps"])
        self.env_steps = int(state.get("env_steps", 0))  # absent in checkpoints before the epsilon floor
