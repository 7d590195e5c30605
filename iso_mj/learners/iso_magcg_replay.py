"""ISO-MAGCG, the paper's Algorithm 1 (replay buffer, target networks): ``--algo iso_magcg_replay``.

The default ISO-MAGCG (``iso_magcg.py``) runs on the on-policy engine; this replay core
stays available and is reported beside it. Reads top to bottom against Algorithm 1,
with the mends of issue 12 marked **[mend]**.

Upper level (3.3.1).  GAIN (``iso_mj.models.gain``) reads every agent's observation
history through its GRU (the hidden state is the runner's ``carry``) and gives the
intention distributions p_i^t of all agents.  L_intent = CE(y_i, p_i) + lambda KL(p_i ||
p_bar) on the env's labels ``infos[agent]["intent"]`` (label -1 = none: KL only).

Lower level (3.3.2).  One actor shared by all agents (parameter sharing; a one-hot agent
id is part of its input), pi(o_i, id_i, p_i, p_1..p_N), and a centralised critic with
one output per agent, Q_j(s, [a_1, p_1, m_1], ..., [a_N, p_N, m_N]) where m is the
presence flag (0 for a robot out of play: its action and p inputs are zero).  Both are
[256, 128, 64] ReLU MLPs (Table 5).  Replay buffer; target copies of the critics, the
actor and GAIN.

**[mend] Twin critics, clipped double-Q target** (TD3, Fujimoto et al. 2018; SAC).  Two
critics Q1, Q2 of the same shape, initialised apart, both trained on the same TD target

    y_j = r_j + gamma (1 - terminated_j) min(Q1'_j, Q2'_j)(s', a', p')

with p' from the target GAIN at s' (its GRU started from this step's hidden state) and
a' from the target actor: for Discrete actions a' is *sampled* from its softmax (SAC's
target: Q then values the stochastic policy that acts and that the actor's expectation
below maximises; an argmax target valued a greedy policy nobody ran), for Box a' =
tanh(.) + clip(N(0, target_noise), +-target_noise_clip) (TD3's target smoothing), in the
normalised units.  Taking the min of two independently trained estimates holds back the
overestimation that a faster target otherwise feeds on (issue 12: tau 0.05 with one
critic gave Q +8.3 against a return of -5.3).  Without the twin, nothing did.

The min has a price: E[min(Q1', Q2')] = mean - E|Q1' - Q2'| / 2, a per-backup bias that
the bootstrap compounds over the horizon 1/(1 - gamma).  Measured (navigation n = 4,
``tools/bench_learning.py``'s small nets, one seed): mean |Q1' - Q2'| = 0.36 at 24k env
steps, and mean Q fell -4.8 / -13.7 / -21.4 at 8k / 16k / 24k steps against Monte-Carlo
returns of -6 to -8 (``tools/diag_replay_q.py``), where the single-critic code stood at
+1.1 against -7.1 at 24k.  ``twin_pessimism`` = beta generalises the target to
mean(Q1', Q2') - beta |Q1' - Q2'| / 2 (beta = 1 is exactly the min, the default, as
TD3; beta = 0 the mean): beta = 0.25 gave Q -5.1 against -7.2 at 16k steps (the newest
quarter of the replay: -6.4 against -6.1), and is the benchmark's setting.

**[mend] Target updates that propagate within the budget.**  Values travel one Bellman
backup per target refresh, so with soft updates the horizon 1/(1 - gamma) needs about
1/(tau (1 - gamma)) updates: 20k at Table 5's tau = 0.005, more than a benchmark makes.
The default here is tau = 0.05 (2k updates; Table 5 says 0.005, kept reachable by
``--set tau=0.005``); the twin min is what makes that safe.  ``target_update_every`` = K
> 0 instead copies the networks outright every K updates (DQN style) and ignores tau.

Discrete actions: the actor gives logits; acting samples from softmax (explore) or takes
argmax.  Box actions: Tanh output mapped onto [low, high]; exploration adds
N(0, explore_noise) in the normalised units.

**[mend] Random robot masking of the critic's input** (as counterfactual critics are
trained, e.g. COMA's / the on-policy default's value).  In every critic batch, each row
picks one focal robot uniformly among those in play, and every *other* robot in play is
masked out with probability ``critic_mask_prob`` (action and p zeroed, presence 0: the
encoding of a robot out of play, ``agea.mask_agents``); the TD target is unchanged (it
is computed from the unmasked next step).  Output Q_j is trained only on rows where j is
itself unmasked, so no robot's own action value is ever fitted with its own slot hidden;
a masked robot's own output gets no loss on that row.  The critic thus learns Q_j of the
team with some members' decisions unknown -- exactly what ``agea.coalition_values`` asks
for V(N \\ i) (robot i's presence 0 whatever its reached flag in s says), which before
was an input the critic never saw.  Masking is on only where AGEA uses it (``agea=True``).

Bi-level objective and gradient flow (3.3.3) -- what "co-evolution" means here
------------------------------------------------------------------------------
    L_total = alpha1 L_intent + alpha2 sum_j (L_Q1_j + L_Q2_j)     (one backward, two optimisers)

* L_intent updates GAIN only (lr_intent).
* L_Q updates both critics (lr_critic, one Adam) AND GAIN: the critics read p_t with its
  graph attached, so the TD errors backpropagate through p into the GRU and the
  attention layers.  GAIN thus learns intentions that are both true to the labels and
  useful to value prediction.  That is the co-evolution.  Target values use no gradient.
* ``iso=False`` (``--ablate iso``): p is detached before the critics, so GAIN is trained
  apart, by L_intent alone, and the lower level only reads its output.
* The actor loss never reaches GAIN or the critics' parameters (p detached, only the
  actor's optimiser steps); it is not part of L_total, as in the paper.
* ``gain=False`` (``--ablate gain``): no GAIN, no p anywhere.

AGEA (3.4, ``agea.py``).  After the critic step, V(N) and V(N \\ i) come from
``agea.coalition_values`` on min(Q1, Q2) with the actor's greedy actions, contributions
from ``agea.contributions`` (normalised by their spread across robots), w =
softmax(c / agea_tau).  pi_hat is an EMA of the actor (rate beta).  The actor's loss is
minus the potential at each agent's best response to the others' estimated policies:

**[mend] Discrete: the exact expectation over agent i's own actions** in place of the
straight-through Gumbel-softmax sample (whose forward value is one action and whose
gradient is a biased surrogate; with a joint critic it drove the entropy from 1.61 to
0.45 in 15k steps).  One sample a_-i ~ pi_hat (per row, shared by every i) stands for
the others; the critic is evaluated for every one of agent i's A actions in one batched
call of N * A * B rows (no gradient: only pi carries it), and

    V_i = mean_b sum_a pi(a | o_i) Qmin_i(s, a_i = a, a_-i ~ pi_hat, p)
    L_actor = - sum_i w_i V_i + mu/2 sum_i mean_b ||pi_i - pi_hat_i||^2 - entropy_coef H(pi)

with Qmin = min(Q1, Q2) (SAC's actor; the same conservative value the target uses) and
pi_i the action probabilities.  Its gradient pi_a (Q_a - V) is the exact policy
gradient of the expectation, with no sampling noise from agent i's own action.
``actor/greedy_is_best`` logs how often the actor's argmax is the critic's best action.

Box: the deterministic policy gradient through Q1 (TD3's actor), a_i = tanh(pi(o_i))
in agent i's slot, a_-i = tanh(pi_hat(o_-i)), pi_i the action in ||.||^2.

``agea=False`` (``--ablate agea``): w_i = 1/n.  Every update returns ``agea/phi``,
``agea/weight/agent_j``, ``agea/weight_min``, ``agea/weight_max``,
``agea/contribution/agent_j``, and ``critic/q_mean``, ``critic/q2_mean``,
``critic/target_mean``, ``critic/masked_fraction``, ``actor/entropy``.

Choices the paper leaves open, ours: the twin critics and their beta, the target's sampled
next action, tau = 0.05, the masking scheme and probability (0.25, the on-policy
default's), one pi_hat sample for the others, Qmin for the discrete actor and Q1 for Box.
``tools/diag_replay_q.py`` measures mean Q against Monte-Carlo returns of a checkpoint.
"""

from __future__ import annotations

import copy
import itertools
from typing import Callable

import gymnasium
import numpy as np
import torch
import torch.nn.functional as F
from pydantic import Field
from torch import Tensor, nn

from iso_mj.learners.agea import PolicyEstimate, agea_weights, coalition_values, contributions, mask_agents, potential
from iso_mj.learners.base import (
    ActOutput,
    EnvSpec,
    Learner,
    Transition,
    register,
)
from iso_mj.learners.gain_settings import ISOSettings
from iso_mj.learners.offpolicy import StepBuffer, check_finite, masked_mean, mlp, run_due_updates
from iso_mj.models.gain import GAIN

__all__ = ["ISOMAGCGReplay", "ISOMAGCGReplayConfig", "action_values", "expected_values", "mlp"]

Critic = Callable[[Tensor, Tensor, Tensor], Tensor]


class ISOMAGCGReplayConfig(ISOSettings):
    """ISO-MAGCG hyperparameters; defaults are the paper's Table 5 where it gives them."""

    actor_hidden: tuple[int, ...] = Field((256, 128, 64), description="Actor MLP hidden sizes (Table 5), ReLU.")
    critic_hidden: tuple[int, ...] = Field((256, 128, 64), description="Critic MLP hidden sizes (Table 5), ReLU.")
    lr_actor: float = Field(3e-4, gt=0, description="Actor learning rate (Table 5).")
    lr_critic: float = Field(1e-3, gt=0, description="Critic learning rate (Table 5).")
    gamma: float = Field(0.99, ge=0, le=1, description="Discount factor (Table 5).")
    tau: float = Field(0.05, gt=0, le=1, description="Soft target update coefficient (Table 5: 0.005, too slow to "
                                                     "propagate values in a benchmark's updates; module docstring).")
    target_update_every: int = Field(0, ge=0, description="K > 0: copy the targets outright every K updates (tau unused).")
    twin_pessimism: float = Field(1.0, ge=0, le=1, description="beta of the twin target mean - beta |Q1' - Q2'| / 2: "
                                                               "1 = min(Q1', Q2') (TD3), 0 = their mean.")
    batch_size: int = Field(256, ge=1, description="Replay batch size (Table 5).")
    buffer_size: int = Field(100_000, ge=1, description="Replay capacity in transitions (one world step each). Ours.")
    learning_starts: int = Field(1000, ge=0, description="Transitions stored before the first update. Ours.")
    update_every: float = Field(1.0, gt=0, description="Transitions stored per gradient update (K worlds add K per step). Ours.")
    agea_beta: float = Field(0.01, gt=0, le=1, description="AGEA EMA rate beta of the policy estimates.")
    critic_mask_prob: float = Field(0.25, ge=0, lt=1, description="Chance that each non-focal robot is masked out of a "
                                                                  "critic training input (with agea; module docstring).")
    entropy_coef: float = Field(0.01, ge=0, description="Entropy bonus of the discrete actor (keeps exploring). Ours.")
    explore_noise: float = Field(0.1, ge=0, description="Std of the Gaussian exploration noise for Box actions (normalised units).")
    target_noise: float = Field(0.2, ge=0, description="Box: std of TD3's target policy smoothing noise (normalised units).")
    target_noise_clip: float = Field(0.5, ge=0, description="Box: clip of the target smoothing noise.")
    grad_clip: float = Field(10.0, gt=0, description="Max gradient norm per optimiser step.")
    agent_id: bool = Field(True, description="One-hot agent id in the shared actor's input.")


class CentralCritic(nn.Module):
    """Q_j(s, slots, presence) for every agent j: (M, S), (M, N, F), (M, N) -> (M, N)."""

    def __init__(self, state_dim: int, n: int, slot_dim: int, hidden: tuple[int, ...]):
        super().__init__()
        self.net = mlp(state_dim + n * (slot_dim + 1), hidden, n)

    def forward(self, state: Tensor, slots: Tensor, present: Tensor) -> Tensor:
        M = slots.shape[0]
        x = torch.cat([slots, present[..., None].to(slots.dtype)], -1).reshape(M, -1)
        return self.net(torch.cat([state, x], -1))


def action_values(critic: Critic, state: Tensor, others: Tensor, p: Tensor, present: Tensor) -> Tensor:
    """Q_i(s, a_i = a, a_-i = others_-i, p) for every agent i and each of its A actions, in
    one critic call of N * A * B rows: state (B, S), others (B, N, A) the one-hot actions
    standing for the other agents, p (B, N, I), present (B, N) -> (B, N, A)."""
    B, N, A = others.shape
    eye_a = torch.eye(A, dtype=others.dtype)
    own = torch.eye(N, dtype=torch.bool)[:, None, None, :, None]  # (N_i, 1, 1, N_j, 1): slot j is i's own
    joint = torch.where(own, eye_a[None, :, None, None, :], others[None, None])  # (N, A, B, N, A)
    joint = joint * present[None, None, ..., None].to(others.dtype)
    slots = torch.cat([joint, p[None, None].expand(N, A, B, N, p.shape[-1])], -1)
    M = N * A * B
    q = critic(state[None, None].expand(N, A, B, state.shape[-1]).reshape(M, -1), slots.reshape(M, N, -1),
               present[None, None].expand(N, A, B, N).reshape(M, N)).view(N, A, B, N)
    return q.diagonal(dim1=0, dim2=3).permute(1, 2, 0)  # [b, i, a] = Q_i at a_i = a


def expected_values(probs: Tensor, q_table: Tensor, present: Tensor) -> Tensor:
    """V_i = mean over the rows where i is in play of sum_a pi(a | o_i) Q_i(.., a_i = a, ..):
    probs, q_table (B, N, A), present (B, N) -> (N,)."""
    return masked_mean((probs * q_table).sum(-1), present, dim=0)


@register("iso_magcg_replay", ISOMAGCGReplayConfig)
class ISOMAGCGReplay(Learner):
    """The paper's Algorithm 1 with issue 12's mends; see the module docstring."""

    discrete_actions = True
    continuous_actions = True
    on_policy = False
    centralised_critic = True

    def __init__(self, spec: EnvSpec, config: ISOMAGCGReplayConfig, seed: int = 0):
        super().__init__(spec, config, seed)
        cfg = config
        torch.manual_seed(seed)  # network initialisation
        self.np_rng = np.random.default_rng(seed)  # replay sampling
        self.torch_gen = torch.Generator().manual_seed(seed)  # exploration, target/pi_hat samples, masking: own stream
        N, d, S, A = spec.n_agents, spec.obs_dim, spec.state_dim, spec.action_dim
        self.N, self.A = N, A
        self.I = (spec.n_intents or cfg.fallback_intents) if cfg.gain else 0
        if isinstance(spec.action_space, gymnasium.spaces.Box):
            self._low = torch.as_tensor(np.asarray(spec.action_space.low, np.float32).reshape(-1))
            self._high = torch.as_tensor(np.asarray(spec.action_space.high, np.float32).reshape(-1))

        # Upper level
        self.gain: GAIN | None = None
        if cfg.gain:
            self.gain = GAIN(cfg.gain_config(obs_dim=d, n_intents=self.I))
            self.gain_target = copy.deepcopy(self.gain).requires_grad_(False)
            self.gain_opt = torch.optim.Adam(self.gain.parameters(), lr=cfg.lr_intent)
        # Lower level
        actor_in = d + (N if cfg.agent_id else 0) + self.I + N * self.I
        self.actor = mlp(actor_in, cfg.actor_hidden, A)
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.pi_hat = PolicyEstimate(self.actor, cfg.agea_beta)
        self.critic = CentralCritic(S, N, A + self.I, cfg.critic_hidden)  # Q1
        self.critic2 = CentralCritic(S, N, A + self.I, cfg.critic_hidden)  # Q2 (its own initialisation)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.critic2_target = copy.deepcopy(self.critic2).requires_grad_(False)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr_actor)
        self.critic_opt = torch.optim.Adam(itertools.chain(self.critic.parameters(), self.critic2.parameters()),
                                           lr=cfg.lr_critic)

        self.buffer = StepBuffer(spec, capacity=cfg.buffer_size, carry_dim=cfg.gain_hidden if cfg.gain else 0,
                                 labels=True)
        self._eye = torch.eye(N)
        self._due = 0.0
        self.n_updates = 0

    # ------------------------------------------------------------------ encodings

    def _actor_in(self, obs: Tensor, p: Tensor) -> Tensor:
        B, N, _ = obs.shape
        parts = [obs]
        if self.config.agent_id:
            parts.append(self._eye.expand(B, N, N))
        if self.I:
            parts += [p, p.reshape(B, 1, N * self.I).expand(B, N, N * self.I)]
        return torch.cat(parts, -1)

    def _encode_actions(self, actions: Tensor, mask: Tensor) -> Tensor:
        """Env actions (B, N) int or (B, N, a) -> critic action inputs (B, N, A), zero where masked."""
        if self.spec.discrete:
            a = F.one_hot((actions - self.spec.action_space.start).clamp_min(0), self.A).float()
        else:
            a = 2.0 * (actions.float() - self._low) / (self._high - self._low) - 1.0
        return a * mask[..., None].float()

    def _policy_action(self, logits: Tensor) -> Tensor:
        """Greedy critic-input action from actor outputs: one-hot argmax or tanh."""
        if self.spec.discrete:
            return F.one_hot(logits.argmax(-1), self.A).float()
        return torch.tanh(logits)

    def _sample_one_hot(self, logits: Tensor) -> Tensor:
        """One-hot samples from softmax(logits) (..., A), from the learner's own generator."""
        flat = torch.softmax(logits, -1).reshape(-1, self.A)
        idx = torch.multinomial(flat, 1, generator=self.torch_gen).view(logits.shape[:-1])
        return F.one_hot(idx, self.A).to(logits.dtype)

    def _intents(self, gain: GAIN, obs: Tensor, hidden: Tensor | None, mask: Tensor):
        out = gain.forward_step(obs, hidden, mask)
        return out, out.probs * mask[..., None].to(out.probs.dtype)

    def q_min(self, state: Tensor, slots: Tensor, present: Tensor) -> Tensor:
        """min(Q1, Q2) of the online critics."""
        return torch.minimum(self.critic(state, slots, present), self.critic2(state, slots, present))

    # ------------------------------------------------------------------ acting

    def initial_carry(self, batch: int) -> np.ndarray | None:
        if self.gain is None:
            return None
        return np.zeros((batch, self.N, self.config.gain_hidden), np.float32)

    @torch.no_grad()
    def act(self, obs: np.ndarray, masks: np.ndarray, explore: bool, carry: np.ndarray | None = None) -> ActOutput:
        o = torch.as_tensor(obs, dtype=torch.float32)
        m = torch.as_tensor(masks, dtype=torch.bool)
        B, N, _ = o.shape
        probs_np = None
        if self.gain is not None:
            h = None if carry is None else torch.as_tensor(carry, dtype=torch.float32)
            out, p = self._intents(self.gain, o, h, m)
            carry = out.hidden.numpy()
            probs_np = out.probs.numpy()
        else:
            p = o.new_zeros(B, N, 0)
        logits = self.actor(self._actor_in(o, p))
        if self.spec.discrete:
            if explore:
                flat = torch.softmax(logits, -1).reshape(-1, self.A)
                idx = torch.multinomial(flat, 1, generator=self.torch_gen).view(B, N)
            else:
                idx = logits.argmax(-1)
            actions = (idx + self.spec.action_space.start).numpy().astype(np.int64)
        else:
            a = torch.tanh(logits)
            if explore and self.config.explore_noise > 0:
                noise = torch.randn(a.shape, generator=self.torch_gen)
                a = (a + self.config.explore_noise * noise).clamp(-1.0, 1.0)
            env_a = self._low + (a + 1.0) * 0.5 * (self._high - self._low)
            env_a = torch.minimum(torch.maximum(env_a, self._low), self._high)
            actions = env_a.numpy().astype(np.float32).reshape(B, N, *self.spec.action_space.shape)
        return ActOutput(actions, carry, probs_np)

    # ------------------------------------------------------------------ storing

    def observe(self, batch: Transition) -> None:
        B = len(batch.obs)
        rows = {
            "obs": batch.obs, "state": batch.state, "masks": batch.masks,
            "actions": batch.actions if self.spec.discrete else batch.actions.reshape(B, self.N, -1),
            "rewards": batch.rewards, "next_obs": batch.next_obs, "next_state": batch.next_state,
            "next_masks": batch.next_masks, "terminated": batch.terminated, "labels": batch.labels,
        }
        if self.gain is not None and batch.carry is not None:
            rows["carry"] = batch.carry.astype(np.float16)
        self.buffer.add(rows)
        self._due += B / self.config.update_every

    # ------------------------------------------------------------------ learning

    def ready(self) -> bool:
        return len(self.buffer) >= max(self.config.learning_starts, 1)

    def update(self) -> dict[str, float]:
        """Run the gradient updates due since the last call; mean metrics, {} if none."""
        return run_due_updates(self, self.ready())

    def _batch(self) -> dict[str, Tensor]:
        raw = self.buffer.sample_rows(self.np_rng, self.config.batch_size)
        b = {k: torch.as_tensor(v) for k, v in raw.items()}
        if "carry" in b:
            b["carry"] = b["carry"].float()
        return b

    def critic_masks(self, mask: Tensor) -> tuple[Tensor, Tensor]:
        """Random robot masking of a critic batch (module docstring): mask (B, N) in play ->
        (present (B, N) the critic's presence input, fit (B, N) the outputs given a loss).
        Each row keeps one focal robot in play and drops each other robot in play with
        probability critic_mask_prob; an output is fitted only where its own robot is kept."""
        q = self.config.critic_mask_prob
        if q <= 0 or not self.config.agea:
            return mask, mask
        B, N = mask.shape
        score = torch.rand((B, N), generator=self.torch_gen)
        focal = F.one_hot(torch.where(mask, score, -1.0).argmax(-1), N).bool()  # uniform among those in play
        drop = (torch.rand((B, N), generator=self.torch_gen) < q) & mask & ~focal
        keep = mask & ~drop
        return keep, keep

    def td_target(self, rewards: Tensor, terminated: Tensor, next_state: Tensor, slots_next: Tensor,
                  next_mask: Tensor) -> Tensor:
        """y = r + gamma (1 - terminated) min(Q1', Q2')(s', slots') (B, N), no gradient (with
        twin_pessimism beta < 1: mean(Q1', Q2') - beta |Q1' - Q2'| / 2 in place of the min)."""
        with torch.no_grad():
            q1 = self.critic_target(next_state, slots_next, next_mask)
            q2 = self.critic2_target(next_state, slots_next, next_mask)
            beta = self.config.twin_pessimism
            q = torch.minimum(q1, q2) if beta == 1.0 else 0.5 * (q1 + q2) - 0.5 * beta * (q1 - q2).abs()
            return rewards + self.config.gamma * (~terminated).to(rewards.dtype) * q

    def _next_actions(self, next_obs: Tensor, p_next: Tensor) -> Tensor:
        """a' of the TD target: sampled from the target actor (Discrete) or its smoothed tanh (Box)."""
        logits = self.actor_target(self._actor_in(next_obs, p_next))
        if self.spec.discrete:
            return self._sample_one_hot(logits)
        a = torch.tanh(logits)
        if self.config.target_noise > 0:
            c = self.config.target_noise_clip
            noise = (torch.randn(a.shape, generator=self.torch_gen) * self.config.target_noise).clamp(-c, c)
            a = (a + noise).clamp(-1.0, 1.0)
        return a

    def actor_values(self, logits: Tensor, hat_logits: Tensor, state: Tensor, p: Tensor,
                     mask: Tensor) -> tuple[Tensor, Tensor | None]:
        """V_i (N,) of each agent's best response to pi_hat (module docstring), with the
        gradient to the actor; and for Discrete the (B, N, A) table of Qmin values used."""
        N, B = self.N, logits.shape[0]
        if self.spec.discrete:
            others = self._sample_one_hot(hat_logits)  # a_-i ~ pi_hat, one sample per row
            with torch.no_grad():
                q_table = action_values(self.q_min, state, others, p, mask)
            return expected_values(torch.softmax(logits, -1), q_table, mask), q_table
        a_cur, a_hat = torch.tanh(logits), torch.tanh(hat_logits)
        eye = self._eye.bool()[:, None, :, None]  # (N_i, 1, N_j, 1): slot j is i's own
        joint = torch.where(eye, a_cur[None], a_hat[None]) * mask[None, ..., None]  # (N, B, N, A)
        slots = torch.cat([joint, p[None].expand(N, B, N, self.I)], -1)
        q_br = self.critic(state[None].expand(N, B, -1).reshape(N * B, -1), slots.reshape(N * B, N, -1),
                           mask[None].expand(N, B, N).reshape(N * B, N)).view(N, B, N)
        return masked_mean(q_br.diagonal(dim1=0, dim2=2), mask, dim=0), None  # Q1, as TD3

    def _update_once(self) -> dict[str, float]:
        cfg, N = self.config, self.N
        b = self._batch()
        obs, mask, nmask = b["obs"], b["masks"], b["next_masks"]
        B = obs.shape[0]
        metrics: dict[str, float] = {}

        # ---- upper level: intentions p_t (with graph) and L_intent (3.3.1)
        if self.gain is not None:
            out, p = self._intents(self.gain, obs, b["carry"], mask)
            l_intent, st = self.gain.loss(out, b["labels"], mask)
            check_finite("intent", l_intent)
            metrics["losses/intent"], metrics["intent/ce"], metrics["intent/kl"] = float(l_intent.detach()), st["ce"], st["kl"]
            lab = mask & (b["labels"] >= 0)
            if bool(lab.any()):
                metrics["intent/train_accuracy"] = float((out.logits.argmax(-1) == b["labels"])[lab].float().mean())
            p_critic = p if cfg.iso else p.detach()  # co-evolution switch
            with torch.no_grad():
                _, p_next = self._intents(self.gain_target, b["next_obs"], out.hidden.detach(), nmask)
        else:
            l_intent = obs.new_zeros(())
            p = p_critic = p_next = obs.new_zeros(B, N, 0)

        # ---- lower level: twin critics, clipped double-Q target, random robot masking (3.3.2)
        with torch.no_grad():
            a_next = self._next_actions(b["next_obs"], p_next)
            slots_next = torch.cat([a_next * nmask[..., None], p_next], -1)
            y = self.td_target(b["rewards"], b["terminated"], b["next_state"], slots_next, nmask)
        present, fit = self.critic_masks(mask)
        slots, present = mask_agents(torch.cat([self._encode_actions(b["actions"], mask), p_critic], -1), mask, ~present)
        q1 = self.critic(b["state"], slots, present)
        q2 = self.critic2(b["state"], slots, present)
        l_q = masked_mean((q1 - y) ** 2, fit, dim=0).sum() + masked_mean((q2 - y) ** 2, fit, dim=0).sum()
        check_finite("critic", l_q)
        l_total = cfg.alpha1 * l_intent + cfg.alpha2 * l_q  # (3.3.3)
        self.critic_opt.zero_grad(set_to_none=True)
        if self.gain is not None:
            self.gain_opt.zero_grad(set_to_none=True)
        l_total.backward()
        nn.utils.clip_grad_norm_(itertools.chain(self.critic.parameters(), self.critic2.parameters()), cfg.grad_clip)
        self.critic_opt.step()
        if self.gain is not None:
            nn.utils.clip_grad_norm_(self.gain.parameters(), cfg.grad_clip)
            self.gain_opt.step()
        metrics["losses/critic"], metrics["losses/total"] = float(l_q.detach()), float(l_total.detach())
        metrics["critic/q_mean"] = float(masked_mean(q1.detach(), fit, dim=0).mean())
        metrics["critic/q2_mean"] = float(masked_mean(q2.detach(), fit, dim=0).mean())
        metrics["critic/target_mean"] = float(masked_mean(y, fit, dim=0).mean())
        metrics["critic/masked_fraction"] = float((mask & ~fit).sum() / mask.sum().clamp_min(1))

        # ---- AGEA: contributions and weights from coalition values of min(Q1, Q2) (3.4.1)
        p_a = p.detach()
        x_a = self._actor_in(obs, p_a)
        logits = self.actor(x_a)
        with torch.no_grad():
            slots_pi = torch.cat([self._policy_action(logits) * mask[..., None], p_a], -1)
            v_full, v_wo = coalition_values(self.q_min, b["state"], slots_pi, mask)
            v_i = masked_mean(self.q_min(b["state"], slots_pi, mask), mask, dim=0)  # V_i under greedy pi
            c = contributions(v_full, v_wo, mask, cfg.agea_eps)
            active = mask.any(0)
            if cfg.agea:
                w = agea_weights(c, cfg.agea_tau, active)
            else:
                w = active.float() / active.float().sum().clamp_min(1.0)
            hat_logits = self.pi_hat(x_a)

        # ---- AGEA: best response to the estimates pi_hat of the others (3.4.2)
        v_br, q_table = self.actor_values(logits, hat_logits, b["state"], p_a, mask)
        if self.spec.discrete:
            pi, pi_hat = torch.softmax(logits, -1), torch.softmax(hat_logits, -1)
        else:
            pi, pi_hat = torch.tanh(logits), torch.tanh(hat_logits)
        dist2 = masked_mean(((pi - pi_hat) ** 2).sum(-1), mask, dim=0)  # (N,) ||pi_i - pi_hat_i||^2
        l_actor = -(w * v_br).sum() + 0.5 * cfg.agea_mu * dist2.sum()
        if self.spec.discrete:
            ent = -(pi * torch.log_softmax(logits, -1)).sum(-1)
            entropy = masked_mean(ent.reshape(-1), mask.reshape(-1), dim=0)
            if cfg.entropy_coef > 0:
                l_actor = l_actor - cfg.entropy_coef * entropy
            metrics["actor/entropy"] = float(entropy.detach())
            best = (logits.detach().argmax(-1) == q_table.argmax(-1)).float()
            metrics["actor/greedy_is_best"] = float(masked_mean(best.reshape(-1), mask.reshape(-1), dim=0))
        check_finite("actor", l_actor)
        self.actor_opt.zero_grad(set_to_none=True)
        l_actor.backward()
        nn.utils.clip_grad_norm_(self.actor.parameters(), cfg.grad_clip)
        self.actor_opt.step()
        self.critic.zero_grad(set_to_none=True)  # the Box actor loss left gradients there; never stepped
        self.critic2.zero_grad(set_to_none=True)

        # ---- EMA estimates, target updates (soft, or hard every K)
        self.pi_hat.update(self.actor)
        self.n_updates += 1
        hard = cfg.target_update_every > 0
        if not hard or self.n_updates % cfg.target_update_every == 0:
            rate = 1.0 if hard else cfg.tau
            with torch.no_grad():
                pairs = [(self.actor_target, self.actor), (self.critic_target, self.critic),
                         (self.critic2_target, self.critic2)]
                if self.gain is not None:
                    pairs.append((self.gain_target, self.gain))
                for tgt, src in pairs:
                    for pt, ps in zip(tgt.parameters(), src.parameters()):
                        pt.lerp_(ps, rate)
                    for bt, bs in zip(tgt.buffers(), src.buffers()):
                        bt.copy_(bs)

        # ---- potential (3.4.3) and weights, every update
        with torch.no_grad():
            phi = potential(w, v_i, dist2.detach(), cfg.agea_mu)
        metrics["losses/actor"] = float(l_actor.detach())
        metrics["agea/phi"] = float(phi)
        live = w[active] if bool(active.any()) else w
        metrics["agea/weight_min"], metrics["agea/weight_max"] = float(live.min()), float(live.max())
        for i in range(N):
            metrics[f"agea/weight/agent_{i}"] = float(w[i])
            metrics[f"agea/contribution/agent_{i}"] = float(c[i])
        return metrics

    # ------------------------------------------------------------------ state

    def _modules(self) -> dict[str, nn.Module]:
        mods: dict[str, nn.Module] = {"actor": self.actor, "actor_target": self.actor_target, "pi_hat": self.pi_hat,
                                      "critic": self.critic, "critic_target": self.critic_target,
                                      "critic2": self.critic2, "critic2_target": self.critic2_target}
        if self.gain is not None:
            mods["gain"], mods["gain_target"] = self.gain, self.gain_target
        return mods

    def _optims(self) -> dict[str, torch.optim.Optimizer]:
        opts = {"actor_opt": self.actor_opt, "critic_opt": self.critic_opt}
        if self.gain is not None:
            opts["gain_opt"] = self.gain_opt
        return opts

    def state_dict(self, include_buffer: bool = True) -> dict:
        return {
            "modules": {k: m.state_dict() for k, m in self._modules().items()},
            "optimizers": {k: o.state_dict() for k, o in self._optims().items()},
            "buffer": self.buffer.state_dict() if include_buffer else None,
            "np_rng": self.np_rng.bit_generator.state,
            "torch_gen": self.torch_gen.get_state(),
            "due": self._due,
            "n_updates": self.n_updates,
        }

    def load_state_dict(self, state: dict) -> None:
        if state.get("buffer") is not None and "ptr" in state["buffer"]:  # checked before anything loads
            # the flat ring of before 2026-12-22, which did not record the world count
            raise ValueError("this iso_magcg_replay checkpoint holds its replay buffer in the flat format of "
                             "before 2026-12-22, which cannot be resumed; its policy still loads for "
                             "evaluation (iso-mj env --checkpoint), or train anew")
        for k, m in self._modules().items():
            m.load_state_dict(state["modules"][k])
        for k, o in self._optims().items():
            o.load_state_dict(state["optimizers"][k])
        if state.get("buffer") is not None:
            self.buffer.load_state_dict(state["buffer"])
        self.np_rng.bit_generator.state = state["np_rng"]
        self.torch_gen.set_state(state["torch_gen"])
        self._due = float(state["due"])
        self.n_updates = int(state["n_updates"])
