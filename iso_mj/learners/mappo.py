"""MAPPO: PPO with one shared actor and a centralised value (Yu et al. 2022), Table 6 sizes.

Reads top to bottom:

Acting.  One actor for every agent (parameter sharing): pi(a | o_i, id_i), the one-hot
agent id appended to the observation.  Discrete: a Categorical over logits.  Box: a
Gaussian over the action in normalised units [-1, 1] with a state-independent log-std
(no tanh); the env gets the sample mapped onto [low, high] and clipped, while the
log-probability is that of the unclipped sample (the clipped action is only what the
env sees).  Greedy (explore=False): argmax / the mean.

Recurrent actor (``recurrent``, rMAPPO: the MAPPO code's ``use_recurrent_policy``).  The
actor is ``GRUPolicy``: its MLP, a GRU of ``rnn_hidden`` units, the head; its state is the
learner's carry (zeroed by the runner where a world restarts) and the rollout stores the
state that went into each act.  PPO then trains on chunks of ``chunk_length`` steps of one
world: each chunk starts from its stored state and zeroes it where an episode starts inside
(where ``same_world`` says step t does not continue step t - 1, as for GAE), so the chunks
reproduce the acting policy exactly, and a minibatch is a random set of chunks.  The value
stays an MLP on its global input.

Mirror-symmetric actor (``mirror_symmetric``, for a world that declares a left-right
symmetry, ``EnvSpec.mirror``): the actor, MLP or GRU, is wrapped in ``MirrorSymmetric``, whose
logits are the mean of the net's on o and, with left and right swapped back, on the mirror
image of o; so pi(mirror(a) | mirror(o)) = pi(a | o) holds exactly, from the first update on.

Masked no-ops (``mask_unavailable``, for a world that declares them, ``EnvSpec.availability``):
the actor, outermost, gives the actions that would do nothing where their observation flag is
0 a logit of -1e9, so they are never picked, acting or training.

Input normalisation (``obs_norm``): a ``RunningNorm`` in front of each net standardises
every input column by its running mean and variance over the rollouts so far; it is updated
at the end of ``update``, so acting and training on one rollout see the same statistics.

Rollout.  ``observe`` fills a buffer of T = ``rollout_length`` steps x B worlds x N
slots; ``update`` does nothing ({}) until it is full, then runs PPO on it and empties it.
The behaviour log-probabilities and values are recomputed at the start of ``update``
with the networks that acted (they have not changed since the rollout began), so the
learner needs nothing from ``act`` but the unclipped Box samples.

Values.  MAPPO: V(s, o_i, id_i) on the env state (Transition.state), agent i's own
observation and its one-hot id: the agent-specific global state of Yu et al. (2022,
Sec. 5.2; ``critic_obs=False`` drops o_i).  Rewards are per agent, so is the value.
IPPO (``ippo.py``): V(o_i, id_i), the same learner otherwise.  The value net predicts normalised returns (``ValueNorm``).

GAE (Schulman et al. 2016), per agent slot, with lambda = 0.95:

    delta_t = r_t + gamma * b_t * V(s_{t+1}) - V(s_t)      b_t = next_masks (not terminated)
    A_t     = delta_t + gamma * lambda * c_t * A_{t+1}       c_t = step t+1 continues the episode

so a terminated agent bootstraps nothing, a truncated episode (time limit, checkpoint
boundary) bootstraps from V(s_{t+1}) of its real last state, and the recursion stops at
every episode end.  Step t+1 continues step t when the world did not truncate, its state
at t+1 is the next_state of t (a world that was reset starts elsewhere), and the agent is
in play at t+1.  Agents out of play (mask False) take no part in any loss.

Loss (per minibatch, over agents in play):

    L_actor  = -mean min(rho A, clip(rho, 1 - eps, 1 + eps) A) - entropy_coef * mean H
    L_critic = mean max(huber(V - R), huber(V_clip - R))   (normalised units; PPO value clipping)

with rho = pi / pi_old, A normalised over the rollout, R = A + V_old.  Adam (eps 1e-5) for
each net, gradient norms clipped at ``max_grad_norm``, ``epochs`` passes of
``minibatches`` minibatches.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import torch
import torch.nn.functional as F
from pydantic import Field, model_validator
from torch import Tensor, nn

from iso_mj.config import ConfigError
from iso_mj.learners.base import (
    ActOutput,
    EnvSpec,
    Learner,
    LearnerConfig,
    NonFiniteLossError,
    Transition,
    register,
)
from iso_mj.models.nets import (
    Activation, AvailableActions, GRUPolicy, MirrorSymmetric, ValueNorm, forward_fast, input_norm_of, ortho_mlp,
    with_input_norm,
)

__all__ = ["MAPPO", "MAPPOConfig", "RolloutBuffer", "gae", "same_world"]


class MAPPOConfig(LearnerConfig):
    """MAPPO hyperparameters: Table 6 where it gives them ([64, 64], clip 0.2, lambda 0.95),
    else the MAPPO code's defaults (Yu et al. 2022)."""

    actor_hidden: tuple[int, ...] = Field((64, 64), description="Actor MLP hidden sizes (Table 6: [64, 64]).")
    critic_hidden: tuple[int, ...] = Field((64, 64), description="Value MLP hidden sizes (Table 6: [64, 64]).")
    activation: Activation = Field("tanh", description="Hidden activation of both nets.")
    lr_actor: float = Field(5e-4, gt=0, description="Actor Adam learning rate (MAPPO code: 5e-4).")
    lr_critic: float = Field(5e-4, gt=0, description="Value Adam learning rate (MAPPO code: 5e-4).")
    adam_eps: float = Field(1e-5, gt=0, description="Adam epsilon (MAPPO code: 1e-5).")
    gamma: float = Field(0.99, ge=0, le=1, description="Discount factor.")
    gae_lambda: float = Field(0.95, ge=0, le=1, description="GAE lambda (Table 6: 0.95).")
    clip: float = Field(0.2, gt=0, description="PPO ratio clip epsilon (Table 6: 0.2).")
    value_clip: float = Field(0.2, ge=0, description="PPO value clipping around the old prediction, normalised units (0 = off).")
    huber_delta: float = Field(10.0, gt=0, description="Huber delta of the value loss (MAPPO code: 10).")
    rollout_length: int = Field(128, ge=1, description=(
        "T: steps per world in one rollout; an update every T x B env steps. 128 since 2026-12-21: on "
        "defense n = 8 (Discrete(9)) T = 256 never passed TSR 0 in 1M steps, T = 128 passed 0.9 (issue 17); "
        "on navigation n = 4 T = 128 learnt as fast or faster."))
    epochs: int = Field(5, ge=1, description="PPO epochs over each rollout (MAPPO code: 5-15).")
    minibatches: int = Field(4, ge=1, description="Minibatches per epoch (the rollout's agent-steps split evenly).")
    entropy_coef: float = Field(0.01, ge=0, description="Entropy bonus (MAPPO code: 0.01).")
    max_grad_norm: float = Field(10.0, gt=0, description="Gradient-norm clip per net and step (MAPPO code: 10).")
    value_norm: bool = Field(True, description="Normalise value targets with running statistics (ValueNorm).")
    advantage_norm: bool = Field(True, description="Normalise advantages over the rollout's agents in play.")
    agent_id: bool = Field(True, description="One-hot agent id appended to the actor's (and value's) input.")
    added_fields: ClassVar[dict] = {"critic_obs": False}  # runs before 2026-12-16 valued [s, id_i]

    critic_obs: bool = Field(True, description="Agent-specific global state (Yu et al. 2022, Sec. 5.2): the value "
                             "reads [s, o_i, id_i]; False: [s, id_i].")
    log_std_init: float = Field(0.0, description="Initial log-std of the Box Gaussian (normalised units).")
    recurrent: bool = Field(False, description=(
        "rMAPPO (the MAPPO code's use_recurrent_policy): the actor reads [o_i, id_i] through its MLP, a GRU of "
        "rnn_hidden units and the head, so a robot can act on what it saw before; trained on chunks of "
        "chunk_length steps that start from the GRU state stored when acting. The value stays an MLP on its "
        "global input."))
    rnn_hidden: int = Field(64, ge=1, description="GRU units of the recurrent actor (MAPPO code: hidden_size 64).")
    mirror_symmetric: bool = Field(False, description=(
        "An actor that is mirror-symmetric by construction (models.nets.MirrorSymmetric), for a world that "
        "declares a left-right symmetry (collection: Mirror in its spec table): its logits are the mean of the "
        "net's on the observation and, left and right swapped back, on its mirror image, so the policy turns "
        "right where it would turn left in the mirrored world. Collection policies trained without it turned "
        "one way on 71-99 % of their turning steps. MLP and GRU actors; Discrete actions."))
    mask_unavailable: bool = Field(False, description=(
        "Put no probability on the actions the world declares no-ops where an observation flag is 0 "
        "(EnvSpec.availability; collection: grip unless it would take hold, release unless holding): the MAPPO "
        "code's available_actions, read from the observation. Without it a no-op grip repeats the wheels' last "
        "command, so two actions do one thing (trained collection holders put 0.23-0.81 of their probability "
        "on the grip). Discrete actions."))
    obs_norm: bool = Field(False, description=(
        "Normalise each column of the actor's and the value's inputs by its running mean and variance over "
        "the rollouts so far (models.nets.RunningNorm; SB3's VecNormalize, Andrychowicz et al. 2021), "
        "clipped at 5 standard deviations. The statistics update after each PPO update, so a rollout is "
        "acted on and trained on under the same ones; they are saved in the checkpoint."))
    chunk_length: int = Field(16, ge=1, description=(
        "Steps per training chunk of the recurrent actor (MAPPO code: data_chunk_length 10); must divide "
        "rollout_length."))

    @model_validator(mode="after")
    def _chunks_divide(self) -> "MAPPOConfig":
        if self.recurrent and self.rollout_length % self.chunk_length:
            raise ValueError(f"chunk_length ({self.chunk_length}) must divide rollout_length "
                             f"({self.rollout_length}) when recurrent is on")
        return self


# ---------------------------------------------------------------------------
# GAE
# ---------------------------------------------------------------------------


def gae(rewards: np.ndarray, values: np.ndarray, next_values: np.ndarray, bootstrap: np.ndarray,
        cont: np.ndarray, gamma: float, lam: float) -> tuple[np.ndarray, np.ndarray]:
    """Advantages and returns (both shaped like `rewards`, time first).

    bootstrap[t]: 1 where V(s_{t+1}) counts (not terminated); cont[t]: 1 where step t+1
    continues the same trajectory (see the module docstring)."""
    adv = np.zeros_like(rewards, dtype=np.float32)
    last = np.zeros_like(rewards[0], dtype=np.float32)
    for t in range(len(rewards) - 1, -1, -1):
        delta = rewards[t] + gamma * next_values[t] * bootstrap[t] - values[t]
        last = delta + gamma * lam * cont[t] * last
        adv[t] = last
    return adv, adv + values


def same_world(state: np.ndarray, next_state: np.ndarray, truncated: np.ndarray) -> np.ndarray:
    """(T, B) bool: world b's step t+1 starts where its step t ended (no reset, no truncation);
    False on the rollout's last step."""
    T = len(state)
    same = np.zeros(truncated.shape, bool)
    if T > 1:
        same[:-1] = (state[1:] == next_state[:-1]).all(-1) & ~truncated[:-1]
    return same


def continuation(state: np.ndarray, next_state: np.ndarray, masks: np.ndarray, next_masks: np.ndarray,
                 truncated: np.ndarray) -> np.ndarray:
    """(T, B, N) bool: step t+1 of slot (b, i) continues the trajectory of step t."""
    same = same_world(state, next_state, truncated)
    cont = next_masks & same[..., None]
    cont[:-1] &= masks[1:]
    return cont


# ---------------------------------------------------------------------------
# Rollout buffer
# ---------------------------------------------------------------------------


class RolloutBuffer:
    """T x B transitions in preallocated arrays (allocated at the first observe, when B is known)."""

    def __init__(self, T: int, spec: EnvSpec, extra: dict[str, tuple[tuple[int, ...], type]] | None = None):
        self.T, self.spec, self.t, self.B = T, spec, 0, 0
        self.extra = dict(extra or {})  # name -> (per-slot shape after (T, B), dtype): a subclass's own fields
        self.data: dict[str, np.ndarray] = {}

    def _allocate(self, B: int) -> None:
        T, s = self.T, self.spec
        N, d, S = s.n_agents, s.obs_dim, s.state_dim
        act = ((T, B, N), np.int64) if s.discrete else ((T, B, N, s.action_dim), np.float32)
        self.B = B
        self.data = {
            "obs": np.zeros((T, B, N, d), np.float32), "state": np.zeros((T, B, S), np.float32),
            "masks": np.zeros((T, B, N), bool), "actions": np.zeros(*act),
            "rewards": np.zeros((T, B, N), np.float32), "next_obs": np.zeros((T, B, N, d), np.float32),
            "next_state": np.zeros((T, B, S), np.float32), "next_masks": np.zeros((T, B, N), bool),
            "truncated": np.zeros((T, B), bool),
            **{k: np.zeros((T, B, *shape), dtype) for k, (shape, dtype) in self.extra.items()},
        }

    @property
    def full(self) -> bool:
        return self.B > 0 and self.t >= self.T

    def add(self, rows: dict[str, np.ndarray]) -> None:
        B = len(rows["obs"])
        if B != self.B:
            if self.t:
                raise ValueError(f"rollout holds {self.B} worlds per step, got a batch of {B}")
            self._allocate(B)
        for k, v in rows.items():
            self.data[k][self.t] = v
        self.t += 1

    def state_dict(self) -> dict:
        return {"t": self.t, "B": self.B, "data": {k: v[: self.t].copy() for k, v in self.data.items()}}

    def load_state_dict(self, state: dict) -> None:
        self.t = 0
        if state["B"]:
            self._allocate(int(state["B"]))
            for k, v in state["data"].items():
                self.data[k][: len(v)] = v
        self.t = int(state["t"])


def _check(name: str, value: Tensor) -> None:
    """Raise NonFiniteLossError if the scalar `value` is NaN or inf."""
    if not bool(torch.isfinite(value)):
        raise NonFiniteLossError(name, float(value.detach()))


# ---------------------------------------------------------------------------
# The learner
# ---------------------------------------------------------------------------


@register("mappo", MAPPOConfig)
class MAPPO(Learner):
    """Shared actor with agent ids, centralised value V(s, id); see the module docstring."""

    discrete_actions = True
    continuous_actions = True
    on_policy = True
    centralised_critic: ClassVar[bool] = True

    def __init__(self, spec: EnvSpec, config: MAPPOConfig, seed: int = 0):
        super().__init__(spec, config, seed)
        cfg = config
        N, d, A = spec.n_agents, spec.obs_dim, spec.action_dim
        self.N, self.A = N, A
        self._eye = torch.eye(N) if cfg.agent_id else torch.zeros(N, 0)
        with torch.random.fork_rng(devices=[]):  # initialisation from the seed, global RNG untouched
            torch.manual_seed(seed)
            if cfg.recurrent:
                self.actor = GRUPolicy(self._actor_dim(), cfg.actor_hidden, cfg.rnn_hidden, A, cfg.activation)
            else:
                self.actor = ortho_mlp(self._actor_dim(), cfg.actor_hidden, A, cfg.activation, out_gain=0.01)
            self.critic = ortho_mlp(self._critic_dim(), cfg.critic_hidden, 1, cfg.activation, out_gain=1.0)
        if cfg.obs_norm:  # inside the mirror wrapper: each stream is normalised as it enters the net
            self.actor = with_input_norm(self.actor, self._actor_dim())
            self.critic = with_input_norm(self.critic, self._critic_dim())
        if cfg.mirror_symmetric:
            self.actor = self._mirrored(self.actor)
        if cfg.mask_unavailable:  # outermost: the mirror leaves the flags and grip / release where they are
            self.actor = self._masking(self.actor)
        self._carry_size = self.actor.hidden if cfg.recurrent else 0  # a mirrored GRU carries two states
        self.log_std = nn.Parameter(torch.full((A,), float(cfg.log_std_init))) if not spec.discrete else None
        actor_params = list(self.actor.parameters()) + ([self.log_std] if self.log_std is not None else [])
        self.actor_opt = torch.optim.Adam(actor_params, lr=cfg.lr_actor, eps=cfg.adam_eps)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.lr_critic, eps=cfg.adam_eps)
        self.value_norm = ValueNorm()
        self.gen = torch.Generator().manual_seed(seed)  # sampling and minibatch order: own stream
        # the recurrent actor's rollout also keeps the GRU state that went into each act
        extra = {"carry": ((N, self._carry_size), np.float32)} if cfg.recurrent else None
        self.buffer = RolloutBuffer(cfg.rollout_length, spec, extra)
        self.n_updates = 0
        self._last: tuple[np.ndarray, np.ndarray] | None = None  # (env actions, unclipped normalised) of the last explore act
        if not spec.discrete:
            space = spec.action_space
            low = np.asarray(space.low, np.float32).reshape(-1)
            high = np.asarray(space.high, np.float32).reshape(-1)
            self._bounded = bool(np.isfinite(low).all() and np.isfinite(high).all())
            self._low, self._high = (low, high) if self._bounded else (np.zeros_like(low), np.zeros_like(low))
            self._shape = tuple(space.shape)

    def _mirrored(self, actor: nn.Module) -> MirrorSymmetric:
        """``actor`` made mirror-symmetric with the world's Mirror (the agent-id columns stay put);
        ConfigError where the world declares none or the actions are not Discrete."""
        mirror = self.spec.mirror
        if mirror is None or not self.spec.discrete:
            raise ConfigError(
                "mirror_symmetric needs a world with Discrete actions that declares a left-right symmetry "
                "(mirror_map(): collection, with its depot on the x axis); this env declares none")
        ids = self._eye.shape[1]
        d = self.spec.obs_dim
        in_index = list(mirror.obs_index) + list(range(d, d + ids))
        in_sign = list(mirror.obs_sign) + [1.0] * ids
        return MirrorSymmetric(actor, torch.tensor(in_index), torch.tensor(in_sign), torch.tensor(mirror.action_index))

    def _masking(self, actor: nn.Module) -> AvailableActions:
        """``actor`` with the world's no-op actions masked; ConfigError where the world declares none."""
        available = self.spec.availability
        if available is None or not self.spec.discrete:
            raise ConfigError(
                "mask_unavailable needs a world with Discrete actions that declares which actions are no-ops "
                "(action_availability(): collection); this env declares none")
        return AvailableActions(actor, torch.tensor(available.actions), torch.tensor(available.columns))

    # ------------------------------------------------------------------ inputs

    def _actor_dim(self) -> int:
        """The observation and the agent id."""
        return self.spec.obs_dim + self._eye.shape[1]

    def _critic_dim(self) -> int:
        """MAPPO: the env state, the agent's own observation (``critic_obs``) and its id."""
        return self.spec.state_dim + self.spec.obs_dim * self.config.critic_obs + self._eye.shape[1]

    def _actor_in(self, obs: Tensor) -> Tensor:
        """(..., N, d) -> (..., N, d + N): the observation and the one-hot agent id."""
        if not self._eye.shape[1]:
            return obs
        return torch.cat([obs, self._eye.expand(*obs.shape[:-1], self.N)], -1)

    def _critic_in(self, obs: Tensor, state: Tensor) -> Tensor:
        """(..., N, d), (..., S) -> (..., N, S [+ d] + N): V(s, [o_i,] id_i) (IPPO overrides this).

        The agent-specific state: a value that must find agent i's own goal and distance in
        the joint state through its id alone explained < 0.25 of the return variance on
        navigation n = 4; the observation hands it over."""
        s = state.unsqueeze(-2).expand(*state.shape[:-1], self.N, state.shape[-1])
        parts = [s, obs] if self.config.critic_obs else [s]
        return torch.cat([*parts, self._eye.expand(*s.shape[:-1], self._eye.shape[1])], -1)

    # ------------------------------------------------------------------ Box units

    def _to_env(self, a: np.ndarray) -> np.ndarray:
        """Normalised [-1, 1] -> env units, clipped to the space."""
        if not self._bounded:
            return a.astype(np.float32)
        env = self._low + (a + 1.0) * 0.5 * (self._high - self._low)
        return np.clip(env, self._low, self._high).astype(np.float32)

    def _from_env(self, env: np.ndarray) -> np.ndarray:
        if not self._bounded:
            return env.astype(np.float32)
        return (2.0 * (env - self._low) / (self._high - self._low) - 1.0).astype(np.float32)

    # ------------------------------------------------------------------ acting

    def _dist(self, x: Tensor):
        return self._policy_of(self.actor(x))

    def _policy_of(self, out: Tensor):
        """The action distribution from the actor's outputs: logits (Discrete) or means (Box)."""
        if self.spec.discrete:
            return torch.distributions.Categorical(logits=out)
        return torch.distributions.Normal(out, self.log_std.exp().expand_as(out))

    def initial_carry(self, batch: int) -> np.ndarray | None:
        """The recurrent actor's GRU state (batch, N, H), zeros; None for the MLP actor."""
        return np.zeros((batch, self.N, self._carry_size), np.float32) if self.config.recurrent else None

    @torch.inference_mode()  # act outputs leave as numpy: no autograd bookkeeping at all
    def act(self, obs: np.ndarray, masks: np.ndarray, explore: bool, carry: np.ndarray | None = None) -> ActOutput:
        x = self._actor_in(torch.as_tensor(obs, dtype=torch.float32))
        if self.config.recurrent:
            h = torch.as_tensor(self.initial_carry(len(x)) if carry is None else carry)
            out, h = self.actor.step(x, h)
            return self._sample(out, explore, h.numpy())
        return self._sample(forward_fast(self.actor, x), explore, carry)

    def _sample(self, out: Tensor, explore: bool, carry: np.ndarray | None,
                intent_probs: np.ndarray | None = None) -> ActOutput:
        """Env actions from the actor's outputs (B, N, A): a sample (explore) or the mode."""
        B, N = out.shape[:2]
        if self.spec.discrete:
            if explore:  # Gumbel-max: argmax(logits + G) is a Categorical(logits) sample; -log E ~ Gumbel
                out = out - torch.empty_like(out).exponential_(generator=self.gen).log_()
            idx = out.argmax(-1)
            return ActOutput(idx.numpy() + int(self.spec.action_space.start), carry, intent_probs)
        if explore:
            noise = torch.randn(out.shape, generator=self.gen)
            out = out + self.log_std.exp() * noise
        raw = out.numpy()
        env = self._to_env(raw)
        if explore:
            self._last = (env, raw)
        return ActOutput(env.reshape(B, N, *self._shape), carry, intent_probs)

    # ------------------------------------------------------------------ storing

    def observe(self, batch: Transition) -> None:
        B = len(batch.obs)
        if self.spec.discrete:
            actions = batch.actions
        else:
            env = np.asarray(batch.actions, np.float32).reshape(B, self.N, self.A)
            last = self._last
            # the unclipped sample of the act that produced these actions, else the actions themselves
            actions = last[1] if last is not None and last[0].shape == env.shape and np.array_equal(last[0], env) \
                else self._from_env(env)
            self._last = None
        self.buffer.add({
            "obs": batch.obs, "state": batch.state, "masks": batch.masks, "actions": actions,
            "rewards": batch.rewards, "next_obs": batch.next_obs, "next_state": batch.next_state,
            "next_masks": batch.next_masks, "truncated": batch.truncated, **self._carry_row(batch),
            **self._observe_extra(batch),
        })

    def _carry_row(self, batch: Transition) -> dict[str, np.ndarray]:
        """The recurrent actor's GRU state that went into act; nothing for the MLP actor."""
        if not self.config.recurrent:
            return {}
        return {"carry": batch.carry if batch.carry is not None else self.initial_carry(len(batch.obs))}

    def _observe_extra(self, batch: Transition) -> dict[str, np.ndarray]:
        """A subclass's own per-step fields for the rollout (declared as the buffer's ``extra``)."""
        return {}

    # ------------------------------------------------------------------ learning

    def update(self) -> dict[str, float]:
        """PPO on the full rollout, then an empty buffer; {} while the rollout fills."""
        if not self.buffer.full:
            return {}
        metrics = self._ppo(self.buffer.data)
        self.buffer.t = 0
        self.n_updates += 1
        metrics["train/updates"] = float(self.n_updates)
        return metrics

    # Hooks over the rollout's tensors ``t`` (time-major (T, B, ...)); ISO-MAGCG extends them.

    def _prepare_rollout(self, t: dict[str, Tensor]) -> None:
        """Add derived tensors to ``t`` before any feature is built (nothing for MAPPO)."""

    def _actor_features(self, t: dict[str, Tensor]) -> Tensor:
        """Actor inputs (T, B, N, F) of the rollout."""
        return self._actor_in(t["obs"])

    def _critic_features(self, t: dict[str, Tensor], next_step: bool = False) -> Tensor:
        """Value inputs (T, B, N, F) at each step, or at the step after it."""
        if next_step:
            return self._critic_in(t["next_obs"], t["next_state"])
        return self._critic_in(t["obs"], t["state"])

    def _critic_forward(self, x_critic: Tensor) -> Tensor:
        """The value net on a training minibatch's inputs (ISO-MAGCG masks robots at random here)."""
        return self.critic(x_critic)

    def _policy_and_value(self, x_actor: Tensor, x_critic: Tensor):
        """(the policy, the values (M, 1)) on a training minibatch; two separate nets here (MAT's
        share an encoder and run it once)."""
        return self._dist(x_actor), self._critic_forward(x_critic)

    def _pg_weights(self, t: dict[str, Tensor]) -> Tensor | None:
        """Per agent-step weights (T, B, N) of the policy-gradient term, or None (all 1)."""
        return None

    def _before_epochs(self, x_actor: Tensor) -> None:
        """Called once before the PPO epochs with the actor inputs of the agent-steps in play
        (ISO-MAGCG evaluates its fixed pi_hat on them here, once, not in every epoch)."""

    def _actor_penalty(self, mb: Tensor, dist) -> Tensor | float:
        """An extra actor loss on a minibatch (its row indices and policy); 0 for MAPPO."""
        return 0.0

    def _after_ppo(self, t: dict[str, Tensor], returns: Tensor, out: dict[str, float]) -> None:
        """Called once after the PPO epochs with the rollout's returns (T, B, N); adds metrics to ``out``."""

    def _minibatches(self, sel: Tensor, n_mb: int) -> list[Tensor]:
        """One epoch's minibatches: index tensors into the flattened agent-steps in play (``sel``:
        (T * B * N,) bool over all slots); MAPPO: a random split of them (MAT keeps teams whole)."""
        return list(torch.randperm(int(sel.sum()), generator=self.gen).tensor_split(n_mb))

    def _ppo(self, data: dict[str, np.ndarray]) -> dict[str, float]:
        cfg = self.config
        t = {k: torch.as_tensor(v) for k, v in data.items()}
        masks = t["masks"]

        # ---- behaviour log-probs and values (the nets have not changed since the rollout began)
        with torch.no_grad():
            self._prepare_rollout(t)
            x_actor = self._actor_features(t)
            x_critic = self._critic_features(t)
            v_raw = self.critic(x_critic).squeeze(-1)
            values = self.value_norm.denormalize(v_raw)
            next_values = self.value_norm.denormalize(self.critic(self._critic_features(t, next_step=True)).squeeze(-1))
        cont = continuation(data["state"], data["next_state"], data["masks"], data["next_masks"], data["truncated"])
        adv, ret = gae(data["rewards"], values.numpy(), next_values.numpy(), data["next_masks"].astype(np.float32),
                       cont.astype(np.float32), cfg.gamma, cfg.gae_lambda)

        # ---- the agents in play, flattened
        sel = masks.reshape(-1)
        xa = x_actor.reshape(-1, x_actor.shape[-1])[sel]
        xc = x_critic.reshape(-1, x_critic.shape[-1])[sel]
        acts = t["actions"].reshape(-1, *t["actions"].shape[3:])[sel]
        adv_t = torch.as_tensor(adv).reshape(-1)[sel]
        ret_t = torch.as_tensor(ret).reshape(-1)[sel]
        _check("returns", ret_t.sum())  # before any optimiser step: the learner stays unchanged
        chunks = self._chunks(t, x_actor, sel, data) if cfg.recurrent else None
        with torch.no_grad():
            if chunks is None:
                logp_old = self._logp(self._dist(xa), acts)
            else:  # every chunk unrolled once; its agent-steps put back in the flat order
                dist, rows = self._chunk_policy(chunks)
                logp_old = torch.empty(len(rows))
                logp_old[rows] = self._logp(dist, acts[rows])
        self._before_epochs(xa)
        if cfg.advantage_norm and len(adv_t) > 1:
            adv_t = (adv_t - adv_t.mean()) / (adv_t.std() + 1e-8)
        pg_weights = self._pg_weights(t)
        if pg_weights is not None:
            adv_t = adv_t * pg_weights.reshape(-1)[sel]
        if cfg.value_norm:
            self.value_norm.update(ret_t)
            target = self.value_norm.normalize(ret_t)
            v_old = self.value_norm.normalize(values.reshape(-1)[sel])
        else:
            target, v_old = ret_t, v_raw.reshape(-1)[sel]

        # ---- epochs of minibatches
        M = len(adv_t)
        n_mb = max(1, min(cfg.minibatches, M if chunks is None else chunks["h0"].shape[0]))
        acc = {"losses/actor": 0.0, "losses/critic": 0.0, "actor/entropy": 0.0, "actor/approx_kl": 0.0,
               "actor/clip_fraction": 0.0, "grad_norm/actor": 0.0, "grad_norm/critic": 0.0}
        steps = 0
        for _ in range(cfg.epochs):
            for mb in (self._minibatches(sel, n_mb) if chunks is None
                       else torch.randperm(chunks["h0"].shape[0], generator=self.gen).tensor_split(n_mb)):
                if chunks is None:
                    dist, v = self._policy_and_value(xa[mb], xc[mb])
                else:  # mb: chunk ids -> the policy on their agent-steps, and those steps' flat rows
                    dist, mb = self._chunk_policy(chunks, mb)
                    if dist is None:  # every robot of these chunks out of play: nothing to learn from
                        continue
                    v = self._critic_forward(xc[mb])
                v = v.squeeze(-1)
                logp = self._logp(dist, acts[mb])
                entropy = dist.entropy()
                if not self.spec.discrete:
                    entropy = entropy.sum(-1)
                log_ratio = logp - logp_old[mb]
                ratio = log_ratio.exp()
                a = adv_t[mb]
                l_actor = -torch.min(ratio * a, ratio.clamp(1 - cfg.clip, 1 + cfg.clip) * a).mean() \
                    - cfg.entropy_coef * entropy.mean() + self._actor_penalty(mb, dist)
                l_v = F.huber_loss(v, target[mb], reduction="none", delta=cfg.huber_delta)
                if cfg.value_clip > 0:
                    v_clip = v_old[mb] + (v - v_old[mb]).clamp(-cfg.value_clip, cfg.value_clip)
                    l_v = torch.max(l_v, F.huber_loss(v_clip, target[mb], reduction="none", delta=cfg.huber_delta))
                l_critic = l_v.mean()
                _check("actor", l_actor)
                _check("critic", l_critic)
                self.actor_opt.zero_grad(set_to_none=True)
                self.critic_opt.zero_grad(set_to_none=True)
                (l_actor + l_critic).backward()
                g_a = nn.utils.clip_grad_norm_(self.actor_opt.param_groups[0]["params"], cfg.max_grad_norm)
                g_c = nn.utils.clip_grad_norm_(self.critic.parameters(), cfg.max_grad_norm)
                self.actor_opt.step()
                self.critic_opt.step()
                with torch.no_grad():
                    acc["losses/actor"] += float(l_actor)
                    acc["losses/critic"] += float(l_critic)
                    acc["actor/entropy"] += float(entropy.mean())
                    acc["actor/approx_kl"] += float(((ratio - 1) - log_ratio).mean())
                    acc["actor/clip_fraction"] += float(((ratio - 1).abs() > cfg.clip).float().mean())
                    acc["grad_norm/actor"] += float(g_a)
                    acc["grad_norm/critic"] += float(g_c)
                steps += 1
        out = {k: v / steps for k, v in acc.items()}
        with torch.no_grad():
            pred = values.reshape(-1)[sel]
            var = float(ret_t.var()) if M > 1 else 0.0
            out["critic/explained_variance"] = 1.0 - float((ret_t - pred).var()) / var if var > 0 else 0.0
            out["critic/value_mean"] = float(pred.mean())
            out["critic/return_mean"] = float(ret_t.mean())
            mean, std = self.value_norm.stats()
            out["value_norm/mean"], out["value_norm/std"] = float(mean), float(std)
            out["train/agent_steps"] = float(M)
            if self.log_std is not None:
                out["actor/std"] = float(self.log_std.exp().mean())
        if cfg.obs_norm:  # after the epochs: this rollout was acted on and trained on under the old statistics
            input_norm_of(self.actor).update(xa)
            input_norm_of(self.critic).update(xc)
        self._after_ppo(t, torch.as_tensor(ret), out)
        return out

    def _chunks(self, t: dict[str, Tensor], x_actor: Tensor, sel: Tensor, data: dict[str, np.ndarray]) -> dict[str, Tensor]:
        """The rollout cut into chunks of L = ``chunk_length`` steps of one world, as the
        recurrent actor trains on them: inputs (L, K, N, F) with K = T / L x B chunks, the GRU
        state stored at each chunk's first step (K, N, H), the episode starts (L, K), and each
        agent-step's row among the flattened agent-steps in play (L, K, N; -1 out of play).
        A step starts an episode where the step before it does not continue in the same world
        (``same_world``, as for GAE): there the runner reset the carry before acting."""
        T, B, N = t["masks"].shape
        first = np.ones((T, B), bool)
        first[1:] = ~same_world(data["state"], data["next_state"], data["truncated"])[:-1]
        L = self.config.chunk_length
        K = T // L * B

        def chunked(x: Tensor) -> Tensor:  # (T, B, ...) -> (L, K, ...), chunk k = (T // L) index * B + world
            return x.reshape(T // L, L, B, *x.shape[2:]).transpose(0, 1).reshape(L, K, *x.shape[2:])

        rows = torch.full((T * B * N,), -1, dtype=torch.long)
        rows[sel] = torch.arange(int(sel.sum()))
        return {"x": chunked(x_actor), "h0": chunked(t["carry"])[0], "first": chunked(torch.as_tensor(first)),
                "rows": chunked(rows.reshape(T, B, N))}

    def _chunk_policy(self, chunks: dict[str, Tensor], ids: Tensor | None = None):
        """(the policy on the agent-steps in play of chunks `ids` (all: None), their flat rows);
        the policy is None where no robot of those chunks is in play."""
        x, h0, first, rows = chunks["x"], chunks["h0"], chunks["first"], chunks["rows"]
        if ids is not None:
            x, h0, first, rows = x[:, ids], h0[ids], first[:, ids], rows[:, ids]
        rows = rows.reshape(-1)
        live = rows >= 0
        if not live.any():
            return None, rows[live]
        out = self.actor.unroll(x, h0, first).reshape(-1, self.A)
        return self._policy_of(out[live]), rows[live]

    def _logp(self, dist, actions: Tensor) -> Tensor:
        if self.spec.discrete:
            return dist.log_prob(actions - int(self.spec.action_space.start))
        return dist.log_prob(actions).sum(-1)

    # ------------------------------------------------------------------ state

    def _modules(self) -> dict[str, nn.Module]:
        return {"actor": self.actor, "critic": self.critic, "value_norm": self.value_norm}

    def state_dict(self) -> dict:
        return {
            "modules": {k: m.state_dict() for k, m in self._modules().items()},
            "log_std": None if self.log_std is None else self.log_std.detach().clone(),
            "optimizers": {"actor": self.actor_opt.state_dict(), "critic": self.critic_opt.state_dict()},
            "buffer": self.buffer.state_dict(),
            "gen": self.gen.get_state(),
            "n_updates": self.n_updates,
        }

    def load_state_dict(self, state: dict) -> None:
        for k, m in self._modules().items():
            m.load_state_dict(state["modules"][k])
        if self.log_std is not None:
            with torch.no_grad():
                self.log_std.copy_(state["log_std"])
        self.actor_opt.load_state_dict(state["optimizers"]["actor"])
        self.critic_opt.load_state_dict(state["optimizers"]["critic"])
        if state.get("buffer") is not None:  # None: a policy loaded for acting, without its rollout
            self.buffer.load_state_dict(state["buffer"])
        self.gen.set_state(state["gen"])
        self.n_updates = int(state["n_updates"])
        self._last = None
