"""MAT: the Multi-Agent Transformer (Wen et al., "Multi-Agent Reinforcement Learning is a
Sequence Modeling Problem", NeurIPS 2022), on MAPPO's PPO engine: ``--algo mat``.

Reads top to bottom:

Encoder (Sec. 4, Fig. 2 left).  Each agent's observation is a token (LayerNorm -> Linear ->
GELU to d_model); ``layers`` blocks of unmasked self-attention over the N agents and an MLP
(post-LayerNorm, as the MAT code) give the representations o_hat_1..o_hat_N, and a value
head gives every agent's value V(o_hat_i).  The encoder is MAPPO's "critic" here: its
optimiser steps it, with the gradients of both losses (the policy's reach it through o_hat).

Decoder (Sec. 4, Fig. 2 right).  Token k is agent k-1's action (one-hot, Discrete; the
normalised vector, Box), token 0 a start symbol, so the sequence is shifted by one.  Each
block: causal self-attention over the action tokens, then causal attention with o_hat as
queries and the action tokens as keys and values, then an MLP.  The causal masks mean the
output for agent k reads only tokens 0..k, i.e. the actions of agents 0..k-1 (and every
agent's observation through o_hat): pi(a_k | o_1..o_N, a_0..a_{k-1}) (Eq. 5's sequential
decomposition, the Multi-Agent Advantage Decomposition theorem of Sec. 3).  An agent out of
play gives the agents after it a zero action token.

Acting is auto-regressive: one encoder call for the B worlds, then N batched decoder calls,
the k-th on tokens 0..k only (the causal mask makes the rest irrelevant), sampling a_k and
writing it into token k+1.  Training is one teacher-forced pass: the rollout's own actions,
shifted, as the decoder's input.

Loss: MAPPO's PPO (``mappo.py``: GAE on the per-agent values, clipped ratio per agent with
its own conditional log-probability, clipped Huber value loss with ValueNorm, entropy
bonus), the MAT code's objective (mat_trainer.py: L = L_clip - c_H H + c_V L_V with c_V = 1).
Minibatches hold whole team-steps, as the MAT code samples them (``_minibatches``).

Box actions: a Gaussian in normalised units around the decoder's output with a learned,
state-independent log-std (MAPPO's; the MAT code squashes it, std = sigmoid(w) / 2, and
starts at std 0.37, which is our ``log_std_init`` default), env actions clipped; the decoder
reads the unclipped samples.

Differences from the MAT code, ours: two Adam optimisers with the same learning rate over
disjoint parameters (encoder + value head; decoder + log-std) and their gradient norms
clipped apart, instead of one over both; the observation encoder has no state input (MAT's
``encode_state=False`` default); no per-agent positional embedding (MAT has none).
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np
import torch
import torch.nn.functional as F
from pydantic import Field, create_model, model_validator
from torch import Tensor, nn

from iso_mj.learners.base import ActOutput, EnvSpec, LearnerConfig, register
from iso_mj.learners.mappo import MAPPO, MAPPOConfig

__all__ = ["MAT", "MATConfig", "MATDecoder", "MATEncoder"]


class _PPOSettings(LearnerConfig):
    """MAPPO's network fields are not MAT's: MAPPO's __init__ reads them for its MLPs, which MAT replaces."""

    actor_hidden: ClassVar[tuple[int, ...]] = ()
    critic_hidden: ClassVar[tuple[int, ...]] = ()
    activation: ClassVar[str] = "tanh"
    agent_id: ClassVar[bool] = False
    recurrent: ClassVar[bool] = False  # MAT's decoder reads the team's actions, not a history
    # MAPPO's wrappers of its own actor and value, which MAT's transformer replaces
    mirror_symmetric: ClassVar[bool] = False
    mask_unavailable: ClassVar[bool] = False
    obs_norm: ClassVar[bool] = False


# MAPPO's PPO settings (descriptions and bounds as there), without its network fields
_PPO = create_model("_PPO", __base__=_PPOSettings, **{
    k: (f.annotation, f) for k, f in MAPPOConfig.model_fields.items()
    if k not in ("actor_hidden", "critic_hidden", "activation", "agent_id", "recurrent", "rnn_hidden", "chunk_length",
                 "mirror_symmetric", "mask_unavailable", "obs_norm")})


class MATConfig(_PPO):
    """MAT hyperparameters: Table 6 (d_model 128, 4 heads, 2 layers), the rest the MAT code's defaults."""

    # MAT configs of 2026-12-23 carried MAPPO's mirror_symmetric, which did nothing for MAT's nets
    dropped_fields: ClassVar[dict] = {"mirror_symmetric": False}

    d_model: int = Field(128, ge=1, description="Transformer width (Table 6: 128).")
    heads: int = Field(4, ge=1, description="Attention heads (Table 6: 4).")
    layers: int = Field(2, ge=1, description="Blocks in the encoder and in the decoder (Table 6: 2).")
    lr_actor: float = Field(5e-4, gt=0, description="Decoder learning rate (MAT code: lr 5e-4).")
    lr_critic: float = Field(5e-4, gt=0, description="Encoder and value head learning rate (MAT code: 5e-4).")
    epochs: int = Field(10, ge=1, description="PPO epochs per rollout (MAT code, MPE script: 10).")
    minibatches: int = Field(1, ge=1, description="Minibatches of whole team-steps per epoch (MAT code: 1).")
    log_std_init: float = Field(math.log(0.5 / (1 + math.exp(-1.0))),
                                description="Initial log-std of the Box Gaussian (MAT code: std sigmoid(1)/2 = 0.37).")

    @model_validator(mode="after")
    def _heads_divide(self) -> "MATConfig":
        if self.d_model % self.heads:
            raise ValueError(f"d_model ({self.d_model}) must be divisible by heads ({self.heads})")
        return self


# ---------------------------------------------------------------------------
# The transformer
# ---------------------------------------------------------------------------


def _init(layer: nn.Linear, gain: float = 0.01) -> nn.Linear:
    """The MAT code's init: orthogonal weights (gain 0.01, or ReLU's before an activation), zero bias."""
    nn.init.orthogonal_(layer.weight, gain=gain)
    if layer.bias is not None:
        nn.init.zeros_(layer.bias)
    return layer


_RELU_GAIN = math.sqrt(2.0)


class _Attention(nn.Module):
    """Multi-head attention over the agent axis, causal (agent k attends to 0..k) or not."""

    def __init__(self, d: int, heads: int, causal: bool):
        super().__init__()
        self.heads, self.causal = heads, causal
        self.key, self.query, self.value, self.proj = (_init(nn.Linear(d, d)) for _ in range(4))

    def forward(self, kv: Tensor, query: Tensor) -> Tensor:
        """kv, query: (M, L, d) -> (M, L, d)."""
        M, L, d = query.shape
        split = lambda x: x.view(M, L, self.heads, d // self.heads).transpose(1, 2)  # noqa: E731
        y = F.scaled_dot_product_attention(split(self.query(query)), split(self.key(kv)), split(self.value(kv)),
                                           is_causal=self.causal)
        return self.proj(y.transpose(1, 2).reshape(M, L, d))


def _mlp(d: int) -> nn.Sequential:
    return nn.Sequential(_init(nn.Linear(d, d), _RELU_GAIN), nn.GELU(), _init(nn.Linear(d, d)))


class _EncodeBlock(nn.Module):
    def __init__(self, d: int, heads: int):
        super().__init__()
        self.attn, self.mlp = _Attention(d, heads, causal=False), _mlp(d)
        self.ln1, self.ln2 = nn.LayerNorm(d), nn.LayerNorm(d)

    def forward(self, x: Tensor) -> Tensor:
        x = self.ln1(x + self.attn(x, x))
        return self.ln2(x + self.mlp(x))


class _DecodeBlock(nn.Module):
    def __init__(self, d: int, heads: int):
        super().__init__()
        self.attn1, self.attn2, self.mlp = _Attention(d, heads, True), _Attention(d, heads, True), _mlp(d)
        self.ln1, self.ln2, self.ln3 = nn.LayerNorm(d), nn.LayerNorm(d), nn.LayerNorm(d)

    def forward(self, x: Tensor, rep: Tensor) -> Tensor:
        x = self.ln1(x + self.attn1(x, x))
        x = self.ln2(rep + self.attn2(x, rep))  # o_hat queries the earlier agents' action tokens
        return self.ln3(x + self.mlp(x))


class MATEncoder(nn.Module):
    """Observations (M, N, d) -> (values (M, N, 1), representations o_hat (M, N, d_model))."""

    def __init__(self, obs_dim: int, d: int, heads: int, layers: int):
        super().__init__()
        self.embed = nn.Sequential(nn.LayerNorm(obs_dim), _init(nn.Linear(obs_dim, d), _RELU_GAIN), nn.GELU())
        self.ln = nn.LayerNorm(d)
        self.blocks = nn.ModuleList(_EncodeBlock(d, heads) for _ in range(layers))
        self.head = nn.Sequential(_init(nn.Linear(d, d), _RELU_GAIN), nn.GELU(), nn.LayerNorm(d), _init(nn.Linear(d, 1)))

    def forward(self, obs: Tensor) -> tuple[Tensor, Tensor]:
        x = self.ln(self.embed(obs))
        for block in self.blocks:
            x = block(x)
        return self.head(x), x


class MATDecoder(nn.Module):
    """Shifted action tokens (M, L, a_in) and o_hat (M, L, d_model) -> per-agent outputs (M, L, A):
    logits (Discrete) or Gaussian means (Box) of agents 0..L-1."""

    def __init__(self, action_in: int, action_dim: int, d: int, heads: int, layers: int, discrete: bool):
        super().__init__()
        self.embed = nn.Sequential(_init(nn.Linear(action_in, d, bias=not discrete), _RELU_GAIN), nn.GELU())
        self.ln = nn.LayerNorm(d)
        self.blocks = nn.ModuleList(_DecodeBlock(d, heads) for _ in range(layers))
        self.head = nn.Sequential(_init(nn.Linear(d, d), _RELU_GAIN), nn.GELU(), nn.LayerNorm(d),
                                  _init(nn.Linear(d, action_dim)))

    def forward(self, tokens: Tensor, rep: Tensor) -> Tensor:
        x = self.ln(self.embed(tokens))
        for block in self.blocks:
            x = block(x, rep)
        return self.head(x)


# ---------------------------------------------------------------------------
# MAPPO's actor and critic over team rows
# ---------------------------------------------------------------------------
#
# MAPPO's PPO works on rows, one per agent-step.  A MAT row carries its whole team-step:
# [team index, agent index, o_1..o_N (, action tokens 0..N-1)].  The nets below run the
# transformer once per distinct team in a batch of rows and hand each row its own agent's
# output, so MAPPO's loss code applies unchanged.


def _teams(x: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Rows (M, F) -> (one row per distinct team (U, F), each row's team (M,), each row's agent (M,))."""
    uniq, inv = torch.unique(x[:, 0], return_inverse=True)
    first = torch.zeros(len(uniq), dtype=torch.long).scatter_(0, inv, torch.arange(len(x)))
    return x[first], inv, x[:, 1].long()


class MATCritic(nn.Module):
    """V_i from the encoder: rows [team, agent, o_1..o_N] (..., F) -> (..., 1)."""

    def __init__(self, encoder: MATEncoder, n: int, obs_dim: int):
        super().__init__()
        self.encoder, self.n, self.d = encoder, n, obs_dim

    def forward(self, x: Tensor) -> Tensor:
        lead = x.shape[:-1]
        team, inv, agent = _teams(x.reshape(-1, x.shape[-1]))
        v, _ = self.encoder(team[:, 2:2 + self.n * self.d].reshape(-1, self.n, self.d))
        return v[inv, agent].reshape(*lead, 1)


class MATActor(nn.Module):
    """The decoder's output for each row's agent: rows [team, agent, o_1..o_N, tokens] (..., F) -> (..., A).

    The encoder is the critic's (not a submodule here: the critic's optimiser owns it)."""

    def __init__(self, decoder: MATDecoder, encoder: MATEncoder, n: int, obs_dim: int, action_in: int):
        super().__init__()
        self.decoder, self.n, self.d, self.a_in = decoder, n, obs_dim, action_in
        self._encoder = (encoder,)  # a tuple: not registered, not in this module's parameters or state

    def forward(self, x: Tensor) -> Tensor:
        lead = x.shape[:-1]
        team, inv, agent = _teams(x.reshape(-1, x.shape[-1]))
        nd = self.n * self.d
        _, rep = self._encoder[0](team[:, 2:2 + nd].reshape(-1, self.n, self.d))
        out = self.decoder(team[:, 2 + nd:].reshape(-1, self.n, self.a_in), rep)
        return out[inv, agent].reshape(*lead, out.shape[-1])


# ---------------------------------------------------------------------------
# The learner
# ---------------------------------------------------------------------------


@register("mat", MATConfig)
class MAT(MAPPO):
    """Encoder values, auto-regressive decoder policy, MAPPO's PPO; see the module docstring.
    Its capability flags (both action kinds, on-policy, centralised values) are MAPPO's."""

    def __init__(self, spec: EnvSpec, config: MATConfig, seed: int = 0):
        super().__init__(spec, config, seed)  # PPO state; its MLPs are replaced below
        cfg = config
        N, d, A = spec.n_agents, spec.obs_dim, spec.action_dim
        self.a_in = A + 1 if spec.discrete else A  # Discrete: one-hot plus the start symbol
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.encoder = MATEncoder(d, cfg.d_model, cfg.heads, cfg.layers)
            self.decoder = MATDecoder(self.a_in, A, cfg.d_model, cfg.heads, cfg.layers, spec.discrete)
        self.critic = MATCritic(self.encoder, N, d)
        self.actor = MATActor(self.decoder, self.encoder, N, d, self.a_in)
        actor_params = list(self.actor.parameters()) + ([self.log_std] if self.log_std is not None else [])
        self.actor_opt = torch.optim.Adam(actor_params, lr=cfg.lr_actor, eps=cfg.adam_eps)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.lr_critic, eps=cfg.adam_eps)

    # ------------------------------------------------------------------ tokens

    def _tokens(self, actions: Tensor, masks: Tensor) -> Tensor:
        """The decoder's input (..., N, a_in) from the team's actions (..., N) int (env units) or
        (..., N, A) normalised: token 0 the start symbol, token k agent k-1's action (zero if out of play)."""
        m = masks.to(torch.float32).unsqueeze(-1)
        if self.spec.discrete:
            a = F.one_hot((actions - int(self.spec.action_space.start)).clamp(0, self.A - 1), self.A).to(torch.float32)
            a = torch.cat([torch.zeros_like(a[..., :1]), a * m], -1)
            start = torch.zeros_like(a[..., :1, :])
            start[..., 0] = 1.0
        else:
            a = actions.to(torch.float32) * m
            start = torch.zeros_like(a[..., :1, :])
        return torch.cat([start, a[..., :-1, :]], -2)

    def decode(self, obs: Tensor, actions: Tensor, masks: Tensor) -> Tensor:
        """Teacher forcing: every agent's decoder output (M, N, A) given the team's actions (agent k reads a_0..a_{k-1})."""
        _, rep = self.encoder(obs)
        return self.decoder(self._tokens(actions, masks), rep)

    def _rows(self, obs: Tensor, *extra: Tensor) -> Tensor:
        """Team-steps (..., N, ·) -> rows (..., N, F): [team index, agent index, o_1..o_N, extra_1..extra_N]."""
        lead, N = obs.shape[:-2], self.N
        n_teams = int(np.prod(lead)) if lead else 1
        if n_teams >= 2**24:
            raise ValueError(f"{n_teams} team-steps in one batch: team indices are exact in float32 up to 2^24")
        team = torch.arange(n_teams, dtype=torch.float32).reshape(*lead, 1, 1).expand(*lead, N, 1)
        agent = torch.arange(N, dtype=torch.float32).reshape(N, 1).expand(*lead, N, 1)
        parts = [team, agent] + [x.reshape(*lead, 1, -1).expand(*lead, N, N * x.shape[-1]) for x in (obs, *extra)]
        return torch.cat(parts, -1)

    # ------------------------------------------------------------------ the PPO hooks

    def _actor_features(self, t: dict[str, Tensor]) -> Tensor:
        return self._rows(t["obs"], self._tokens(t["actions"], t["masks"]))

    def _critic_features(self, t: dict[str, Tensor], next_step: bool = False) -> Tensor:
        return self._rows(t["next_obs"] if next_step else t["obs"])

    def _policy_and_value(self, x_actor: Tensor, x_critic: Tensor):
        """The decoder's policy and the encoder's values from one encoder pass (the actor's and
        the critic's rows of a minibatch are the same team-steps; x_actor's rows carry the
        observations too). The gradients are those of the two separate passes: both losses
        reach the encoder either way. Two passes cost ~30% more per update."""
        team, inv, agent = _teams(x_actor)
        nd = self.N * self.spec.obs_dim
        v, rep = self.encoder(team[:, 2:2 + nd].reshape(-1, self.N, self.spec.obs_dim))
        out = self.decoder(team[:, 2 + nd:].reshape(-1, self.N, self.a_in), rep)
        return self._policy_of(out[inv, agent]), v[inv, agent]

    def _minibatches(self, sel: Tensor, n_mb: int) -> list[Tensor]:
        """Whole team-steps per minibatch (every agent in play of a team-step together, as MAT samples)."""
        team = sel.nonzero().squeeze(-1) // self.N  # the team-step of each agent-step in play, ascending
        uniq, inv = torch.unique_consecutive(team, return_inverse=True)
        if not len(uniq):
            return [team]
        perm = torch.randperm(len(uniq), generator=self.gen)
        rank = torch.empty_like(perm)
        rank[perm] = torch.arange(len(perm))
        order = torch.sort(rank[inv], stable=True).indices  # rows grouped by team, teams in random order
        sizes = torch.bincount(inv, minlength=len(uniq))[perm]
        bounds = [int(c[-1]) for c in torch.cumsum(sizes, 0).tensor_split(min(n_mb, len(uniq))) if len(c)]
        return [order[a:b] for a, b in zip([0] + bounds[:-1], bounds)]

    # ------------------------------------------------------------------ acting

    @torch.inference_mode()  # as MAPPO's: ~10% less per call than no_grad on these small batches
    def act(self, obs: np.ndarray, masks: np.ndarray, explore: bool, carry: np.ndarray | None = None) -> ActOutput:
        o = torch.as_tensor(obs, dtype=torch.float32)
        m = torch.as_tensor(masks, dtype=torch.float32)[..., None]
        B, N, A = o.shape[0], self.N, self.A
        _, rep = self.encoder(o)
        tokens = torch.zeros(B, N, self.a_in)
        if self.spec.discrete:
            tokens[:, 0, 0] = 1.0
            chosen = torch.zeros(B, N, dtype=torch.long)
        else:
            chosen = torch.zeros(B, N, A)
        for k in range(N):  # agent k reads tokens 0..k: the actions of agents 0..k-1
            out = self.decoder(tokens[:, :k + 1], rep[:, :k + 1])[:, k]
            if self.spec.discrete:
                if explore:  # Gumbel-max: a Categorical(logits) sample
                    out = out - torch.empty_like(out).exponential_(generator=self.gen).log_()
                chosen[:, k] = out.argmax(-1)
                if k + 1 < N:
                    tokens[:, k + 1, 1:] = F.one_hot(chosen[:, k], A).to(torch.float32) * m[:, k]
            else:
                if explore:
                    out = out + self.log_std.exp() * torch.randn(out.shape, generator=self.gen)
                chosen[:, k] = out
                if k + 1 < N:
                    tokens[:, k + 1] = out * m[:, k]
        if self.spec.discrete:
            return ActOutput(chosen.numpy() + int(self.spec.action_space.start), carry)
        raw = chosen.numpy()
        env = self._to_env(raw)
        if explore:
            self._last = (env, raw)  # observe() stores the unclipped sample the decoder read
        return ActOutput(env.reshape(B, N, *self._shape), carry)
