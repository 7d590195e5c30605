"""ISO-MAGCG on the on-policy engine (paper sections 3.3-3.5): ``--algo iso_magcg``.

The learner is MAPPO's PPO (``mappo.py``: rollout, GAE, clipping, value normalisation)
with the paper's three parts added through MAPPO's hooks. The paper's Algorithm 1 (a
replay buffer and soft target updates) is ``iso_magcg_replay.py``; measured on our
navigation, that core did not learn (issue 12), so this one is the default.

Upper level: GAIN (3.3.1)
-------------------------
GAIN (``iso_mj.models.gain``) reads each robot's observation through its GRU (the hidden
state is the runner's ``carry``) and its graph attention, and gives every robot's
intention distribution p_i. Acting: p = GAIN(o_t, h_t) for all robots in one call.

Lower level: the intention-conditioned actor-critic (3.3.2)
-----------------------------------------------------------
    pi(a | o_i, id_i, p_i, p_1..p_N)                  one actor shared by all robots
    V_i(s, id_i, p_1 m_1..p_N m_N, m_1..m_N, o_i)     one centralised value, per robot

m_j is robot j's presence flag (0 out of play: its p inputs are zero). o_i is MAPPO's
agent-specific state (``critic_obs``, on by default; runs from before 2026-12-16 load
without it): on navigation a value that had to find robot i's own goal and distance in
the joint state through its id alone explained < 0.25 of the return variance (MAPPO's
docstring), and this value read the same flat input. Both nets are the paper's Table 5
[256, 128, 64] ReLU MLPs; the learning rates are Table 5's (actor 3e-4, critic 1e-3,
GAIN 5e-4).

Co-evolution (3.3.3): L_total = alpha1 L_intent + alpha2 L_V
-------------------------------------------------------------
The PPO epochs use p as it was when the robots acted (stored by ``observe``, detached: the
ratio pi/pi_old needs the inputs that acted; p_{t+1} for the bootstrap is the next stored
p, so GAIN runs again only on episode ends). After them, GAIN takes ``gain_epochs`` steps on minibatches of
``gain_batch`` team-steps (Table 5's batch 256):

    L_intent = CE(y_i, p_i) + lambda KL(p_i || p_bar)      on the env's labels (-1: KL only)
    L_V      = huber(V(s, id, p(theta_GAIN)) - R)          the value loss, through p

so the value error backpropagates into the GRU and the attention layers (only GAIN's
optimiser steps in this phase). ``iso=False`` (``--ablate iso``) drops L_V from GAIN's
loss: GAIN is trained apart, by L_intent alone. GAIN's GRU is trained one step deep
from the stored hidden state that acted (truncated BPTT of length 1, as recurrent PPO
codes do with stored states). ``gain=False`` (``--ablate gain``): no GAIN, no p.

AGEA (3.4): contribution weights on the policy gradient
-------------------------------------------------------
At each update, before the PPO epochs, the value gives each coalition's worth on
``gain_batch`` sampled team-steps (``agea.coalition_values``): V(N) = sum_j V_j with
every robot present, V(N \\ i) = sum_{j != i} V_j with robot i's p and presence zeroed.
The value is trained on such inputs: in every minibatch each other robot is masked out
of a robot's value input with probability ``agea_mask_prob`` (its p and presence zeroed;
the target is unchanged), as counterfactual critics are, so V(N \\ i) is never asked of
an input it never saw. Contributions are normalised by their spread across robots
(``agea.contributions``), w = softmax(c / tau), and robot i's policy-gradient term is
multiplied by n w_i (uniform weights give 1). ``agea=False``: w_i = 1/n.

pi_hat (3.4.2) is an EMA of the actor's parameters (rate ``agea_beta`` per update, 0.2: a
slower EMA lags the whole run and the proximal term then holds the policy back, measured
in the field's description); the proximal term
mu/2 ||pi_i - pi_hat_i||^2 is taken as the divergence mu/2 KL(pi_i || pi_hat_i) (the
paper leaves the distance open) and added to the actor's loss. Every update logs
``agea/weight/agent_i``, ``agea/weight_min``, ``agea/weight_max``, ``agea/contribution/agent_i``,
``agea/effective_robots`` (1 / sum_i w_i^2: n for uniform weights, 1 when one robot takes all)
and the potential ``agea/phi`` = sum_i w_i V_i - mu/2 sum_i KL_i (3.4.3), on ``gain_batch`` team-steps.

Choices the paper leaves open, ours: the PPO core and its defaults (``mappo.py``); one
step-deep GRU training; the KL as the proximal distance; the masking probability; GAIN
trained after, not inside, the PPO epochs.
"""

from __future__ import annotations

from typing import ClassVar, Literal

import numpy as np
import torch
import torch.nn.functional as F
from pydantic import Field, model_validator
from torch import Tensor

from iso_mj.learners.agea import PolicyEstimate, agea_weights, coalition_values, contributions
from iso_mj.learners.base import ActOutput, EnvSpec, NonFiniteLossError, Transition, register
from iso_mj.learners.mappo import MAPPO, MAPPOConfig, RolloutBuffer, same_world
from iso_mj.learners.gain_settings import ISOSettings
from iso_mj.models.gain import GAIN
from iso_mj.models.nets import forward_fast

__all__ = ["ISOMAGCG", "ISOMAGCGConfig"]


class ISOMAGCGConfig(MAPPOConfig, ISOSettings):
    """ISO-MAGCG hyperparameters: Table 5 where it gives them, MAPPO's PPO defaults otherwise."""

    actor_hidden: tuple[int, ...] = Field((256, 128, 64), description="Actor MLP hidden sizes (Table 5).")
    critic_hidden: tuple[int, ...] = Field((256, 128, 64), description="Value MLP hidden sizes (Table 5).")
    activation: Literal["tanh", "relu"] = Field("relu", description="Hidden activation (Table 5: ReLU).")
    lr_actor: float = Field(3e-4, gt=0, description="Actor learning rate (Table 5).")
    lr_critic: float = Field(1e-3, gt=0, description="Value learning rate (Table 5).")
    rollout_length: int = Field(256, ge=1, description=(
        "T: steps per world in one rollout. 256, MAPPO's old default: ISO-MAGCG's figures (issue 12) were "
        "measured with it and have not been re-measured at MAPPO's 128."))
    gain_epochs: int = Field(4, ge=0, description="GAIN steps per update, after the PPO epochs (ours).")
    gain_batch: int = Field(256, ge=1, description="Team-steps per GAIN step and per AGEA estimate (Table 5 batch size).")
    agea_beta: float = Field(0.2, gt=0, le=1, description=(
        "EMA rate beta of pi_hat, per update (the paper gives none). Measured on navigation n = 4: at 0.01 "
        "pi_hat lags the whole run and the proximal term holds the policy back (entropy 1.30 and greedy TSR "
        "0.30 at 200k steps); at 0.2 it learns as with mu = 0 (entropy 0.58, sampled TSR 0.90 at 160k)."))
    agea_mask_prob: float = Field(0.25, ge=0, lt=1, description="Chance that each other robot is masked out of a value input in training.")

    @model_validator(mode="after")
    def _feed_forward(self) -> "ISOMAGCGConfig":
        if self.recurrent:
            raise ValueError("recurrent: ISO-MAGCG's actor is an MLP on [o_i, GAIN's intention] (Eq. 7); "
                             "the recurrent actor is MAPPO's and IPPO's")
        if self.mirror_symmetric:
            raise ValueError("mirror_symmetric: ISO-MAGCG's actor also reads GAIN's intentions, which have no "
                             "mirror map; the mirror-symmetric actor is MAPPO's and IPPO's")
        return self


@register("iso_magcg", ISOMAGCGConfig)
class ISOMAGCG(MAPPO):
    """MAPPO's PPO + GAIN intentions + AGEA weights; see the module docstring."""

    centralised_critic: ClassVar[bool] = True

    def __init__(self, spec: EnvSpec, config: ISOMAGCGConfig, seed: int = 0):
        cfg = config
        self.I = (spec.n_intents or cfg.fallback_intents) if cfg.gain else 0
        super().__init__(spec, config, seed)  # actor and value sized through _actor_dim / _critic_dim
        N, d = spec.n_agents, spec.obs_dim
        self.gain: GAIN | None = None
        if cfg.gain:
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(seed + 1)
                self.gain = GAIN(cfg.gain_config(obs_dim=d, n_intents=self.I))
            self.gain_opt = torch.optim.Adam(self.gain.parameters(), lr=cfg.lr_intent, eps=cfg.adam_eps)
        self.pi_hat = PolicyEstimate(self.actor, cfg.agea_beta)
        self._hat_out: Tensor | None = None  # pi_hat's outputs on this update's rows (_before_epochs)
        self._np_rng = np.random.default_rng(seed + 2)  # GAIN/AGEA minibatches and value masking: own stream
        self._weights = torch.full((N,), 1.0 / N)
        self._contributions: Tensor | None = None  # c_i behind the weights of this update (logged)
        H = cfg.gain_hidden if cfg.gain else 0
        extra = {"labels": ((N,), np.int64)}
        if cfg.gain:  # the carry that acted, and GAIN's p as it acted (so the update needs no second pass)
            extra.update(carry=((N, H), np.float32), probs=((N, self.I), np.float32))
        self.buffer = RolloutBuffer(cfg.rollout_length, spec, extra)
        self._acted: tuple[np.ndarray, np.ndarray | None, np.ndarray] | None = None  # (obs, carry, probs) of the last explore act

    # ------------------------------------------------------------------ inputs

    def _actor_dim(self) -> int:
        return self.spec.obs_dim + self._eye.shape[1] + self.I + self.spec.n_agents * self.I

    def _critic_dim(self) -> int:
        N = self.spec.n_agents
        return self.spec.state_dim + N + N * self.I + N + self.spec.obs_dim * self.config.critic_obs

    def _intent_actor_in(self, obs: Tensor, p: Tensor) -> Tensor:
        """(..., N, d), (..., N, I) -> [o_i, id_i, p_i, p_1..p_N] per robot."""
        N = self.spec.n_agents
        x = self._actor_in(obs)
        if not self.I:
            return x
        flat = p.reshape(*p.shape[:-2], 1, N * self.I).expand(*p.shape[:-2], N, N * self.I)
        return torch.cat([x, p, flat], -1)

    def _value_in(self, state: Tensor, obs: Tensor, p: Tensor, present: Tensor) -> Tensor:
        """(M, S), (M, N, d), (M, N, I), (M, N) bool -> (M, N, F): V_i's input
        [s, id_i, p_j m_j, m_j, o_i] (o_i only with ``critic_obs``)."""
        N, S = self.spec.n_agents, state.shape[-1]
        m = present.to(state.dtype)
        pm = (p * m[..., None]).reshape(*p.shape[:-2], N * self.I)
        row = torch.cat([state, pm, m], -1)  # the same for every robot, then its id and observation
        row = row.unsqueeze(-2).expand(*row.shape[:-1], N, row.shape[-1])
        eye = torch.eye(N).expand(*row.shape[:-2], N, N)
        own = [obs] if self.config.critic_obs else []
        return torch.cat([row[..., :S], eye, row[..., S:], *own], -1)

    def _value_fn(self, state: Tensor, slots: Tensor, present: Tensor) -> Tensor:
        """V_j for every robot j, (M, N), from per-robot slots [p_j, o_j]: the signature
        ``agea.coalition_values`` expects. Masking robot i's slot zeroes p_i and o_i; o_i
        only enters V_i, which V(N \\ i) leaves out, so every V_j it sums sees its own o_j."""
        p, obs = slots[..., : self.I], slots[..., self.I:]
        return self.critic(self._value_in(state, obs, p, present)).squeeze(-1)

    # ------------------------------------------------------------------ acting

    def initial_carry(self, batch: int) -> np.ndarray | None:
        if self.gain is None:
            return None
        return np.zeros((batch, self.spec.n_agents, self.config.gain_hidden), np.float32)

    @torch.inference_mode()  # act outputs leave as numpy: no autograd bookkeeping at all
    def act(self, obs: np.ndarray, masks: np.ndarray, explore: bool, carry: np.ndarray | None = None) -> ActOutput:
        o = torch.as_tensor(obs, dtype=torch.float32)
        if self.gain is None:
            return self._sample(forward_fast(self.actor, self._actor_in(o)), explore, carry)
        m = torch.as_tensor(masks, dtype=torch.bool)
        h = None if carry is None else torch.as_tensor(carry, dtype=torch.float32)
        g = self.gain.forward_step(o, h, m)
        p = g.probs * m[..., None]
        out = forward_fast(self.actor, self._intent_actor_in(o, p))
        probs = g.probs.numpy()
        if explore:
            self._acted = (obs, carry, probs)
        return self._sample(out, explore, g.hidden.numpy(), probs)

    def _observe_extra(self, batch: Transition) -> dict[str, np.ndarray]:
        rows = {"labels": batch.labels}
        if self.gain is not None:
            B = len(batch.obs)
            carry = batch.carry if batch.carry is not None else \
                np.zeros((B, self.spec.n_agents, self.config.gain_hidden), np.float32)
            rows["carry"], rows["probs"] = carry, self._acted_probs(batch.obs, carry, batch.masks)
        return rows

    def _acted_probs(self, obs: np.ndarray, carry: np.ndarray, masks: np.ndarray) -> np.ndarray:
        """GAIN's (B, N, I) distributions of the act that produced this transition, else computed
        now (a caller that fed ``observe`` without our ``act``)."""
        acted, self._acted = self._acted, None
        if acted is not None and acted[2].shape[:2] == obs.shape[:2] and np.array_equal(acted[0], obs) \
                and acted[1] is not None and np.array_equal(acted[1], carry):
            return acted[2]
        with torch.no_grad():
            p, _, _ = self._intents(torch.as_tensor(obs, dtype=torch.float32), torch.as_tensor(carry),
                                    torch.as_tensor(masks, dtype=torch.bool))
        return p.numpy()

    # ------------------------------------------------------------------ the PPO hooks

    def _intents(self, obs: Tensor, carry: Tensor, mask: Tensor):
        """GAIN over (..., N, d) team-steps from their stored hidden states: (p masked, new hidden)."""
        lead = obs.shape[:-2]
        N = self.spec.n_agents
        flat = lambda x: x.reshape(-1, N, *x.shape[len(lead) + 1:])  # noqa: E731
        g = self.gain.forward_step(flat(obs), flat(carry), flat(mask))
        p = (g.probs * flat(mask)[..., None]).reshape(*lead, N, self.I)
        return p, g, g.hidden.reshape(*lead, N, -1)

    def _prepare_rollout(self, t: dict[str, Tensor]) -> None:
        N = self.spec.n_agents
        if self.gain is None:
            t["p"] = t["next_p"] = t["obs"].new_zeros(*t["obs"].shape[:-1], 0)
        else:  # p_t as the robots acted on it, and p_{t+1} for the value's bootstrap
            t["p"] = t["probs"] * t["masks"][..., None]
            t["next_p"] = self._next_intents(t)
        self._weights = self._agea_weights(t) if self.config.agea else torch.full((N,), 1.0 / N)

    def _next_intents(self, t: dict[str, Tensor]) -> Tensor:
        """p_{t+1} (T, B, N, I): the stored p of step t+1 where the world went on from step t
        with the same robots in play (it acted on next_obs with the hidden after t); GAIN
        (which has not stepped since the rollout began) on the other rows: episode ends and
        the rollout's last step."""
        same = torch.as_tensor(same_world(t["state"].numpy(), t["next_state"].numpy(), t["truncated"].numpy()))
        same[:-1] &= (t["masks"][1:] == t["next_masks"][:-1]).all(-1)
        next_p = torch.zeros_like(t["p"])
        next_p[:-1] = torch.where(same[:-1, :, None, None], t["p"][1:], next_p[:-1])
        ti, bi = (~same).nonzero(as_tuple=True)
        if len(ti):
            _, _, hidden = self._intents(t["obs"][ti, bi], t["carry"][ti, bi], t["masks"][ti, bi])
            next_p[ti, bi], _, _ = self._intents(t["next_obs"][ti, bi], hidden, t["next_masks"][ti, bi])
        return next_p

    def _actor_features(self, t: dict[str, Tensor]) -> Tensor:
        return self._intent_actor_in(t["obs"], t["p"])

    def _critic_features(self, t: dict[str, Tensor], next_step: bool = False) -> Tensor:
        if next_step:
            return self._value_in(t["next_state"], t["next_obs"], t["next_p"], t["next_masks"])
        return self._value_in(t["state"], t["obs"], t["p"], t["masks"])

    def _critic_forward(self, x: Tensor) -> Tensor:
        """Random masking of the other robots (module docstring), then the value net."""
        q = self.config.agea_mask_prob
        if q <= 0 or not self.config.agea:
            return self.critic(x)
        N, S, I = self.spec.n_agents, self.spec.state_dim, self.I
        me = x[:, S:S + N] > 0.5  # the one-hot id: never mask a robot out of its own value
        drop = torch.as_tensor(self._np_rng.random((len(x), N)) < q) & ~me
        keep = (~drop).to(x.dtype)
        x = x.clone()
        if I:
            x[:, S + N:S + N + N * I] *= keep.repeat_interleave(I, dim=1)
        x[:, S + N + N * I:S + N + N * I + N] *= keep  # presence; o_i after it is the robot's own
        return self.critic(x)

    def _pg_weights(self, t: dict[str, Tensor]) -> Tensor | None:
        if not self.config.agea:
            return None
        return (self.spec.n_agents * self._weights).expand_as(t["masks"].to(torch.float32))

    def _before_epochs(self, x_actor: Tensor) -> None:
        self._hat_out = None  # pi_hat moves only after the epochs: its outputs are computed once
        if self.config.agea_mu > 0:
            with torch.no_grad():
                self._hat_out = self.pi_hat(x_actor)

    def _actor_penalty(self, mb: Tensor, dist) -> Tensor | float:
        if self._hat_out is None:
            return 0.0
        return 0.5 * self.config.agea_mu * self._kl_to_hat(dist, self._hat_out[mb]).mean()

    def _kl_to_hat(self, dist, hat_out: Tensor) -> Tensor:
        """KL(pi || pi_hat) per row, pi_hat given by its outputs (the same log-std for Box)."""
        if self.spec.discrete:
            return torch.distributions.kl_divergence(dist, torch.distributions.Categorical(logits=hat_out))
        hat = torch.distributions.Normal(hat_out, dist.scale.detach())
        return torch.distributions.kl_divergence(dist, hat).sum(-1)

    # ------------------------------------------------------------------ AGEA

    def _team_sample(self, t: dict[str, Tensor]) -> Tensor:
        """Indices of up to ``gain_batch`` team-steps (flattened T x B) that hold a robot in play."""
        live = t["masks"].reshape(-1, self.spec.n_agents).any(-1).nonzero().squeeze(-1)
        k = min(self.config.gain_batch, len(live))
        return live[torch.as_tensor(self._np_rng.choice(len(live), size=k, replace=False))] if k else live

    def _agea_weights(self, t: dict[str, Tensor]) -> Tensor:
        N, S = self.spec.n_agents, self.spec.state_dim
        idx = self._team_sample(t)
        if not len(idx):
            return torch.full((N,), 1.0 / N)
        M = t["masks"].shape[0] * t["masks"].shape[1]  # team-steps (explicit: p may have |I| = 0)
        state = t["state"].reshape(M, S)[idx]
        slots = torch.cat([t["p"].reshape(M, N, self.I), t["obs"].reshape(M, N, -1)], -1)[idx]
        present = t["masks"].reshape(-1, N)[idx]
        v_full, v_without = coalition_values(self._value_fn, state, slots, present)
        c = contributions(v_full, v_without, present, self.config.agea_eps)
        self._contributions = c
        return agea_weights(c, self.config.agea_tau, present.any(0))

    # ------------------------------------------------------------------ after PPO: GAIN, pi_hat, logs

    def _after_ppo(self, t: dict[str, Tensor], returns: Tensor, out: dict[str, float]) -> None:
        cfg = self.config
        N = self.spec.n_agents
        w = self._weights
        out["agea/weight_min"], out["agea/weight_max"] = float(w.min()), float(w.max())
        # how many robots' data the weighted policy gradient effectively uses (n when uniform)
        out["agea/effective_robots"] = float(1.0 / (w ** 2).sum())
        for i in range(N):
            out[f"agea/weight/agent_{i}"] = float(w[i])
        if cfg.agea and self._contributions is not None:
            for i in range(N):
                out[f"agea/contribution/agent_{i}"] = float(self._contributions[i])
        with torch.no_grad():  # the potential Phi = sum_i w_i V_i - mu/2 sum_i KL_i, on gain_batch team-steps
            idx = self._team_sample(t)
            M = t["masks"].shape[0] * t["masks"].shape[1]  # explicit: p may have |I| = 0
            rows = lambda x: x.reshape(M, *x.shape[2:])[idx]  # noqa: E731  (T, B, ...) -> the sampled team-steps
            obs, p, masks = rows(t["obs"]), rows(t["p"]), rows(t["masks"])
            x_a = self._intent_actor_in(obs, p)  # only the sample's inputs are built
            kl = self._kl_to_hat(self._dist(x_a), self.pi_hat(x_a))  # (k, N)
            m = masks.to(torch.float32)
            v = self.value_norm.denormalize(self.critic(self._value_in(rows(t["state"]), obs, p, masks)).squeeze(-1))
            per_v = (v * m).sum(0) / m.sum(0).clamp_min(1)
            per_kl = (kl * m).sum(0) / m.sum(0).clamp_min(1)
            out["agea/phi"] = float((w * per_v).sum() - 0.5 * cfg.agea_mu * per_kl.sum())
            out["agea/kl_to_pi_hat"] = float(per_kl.mean())
        self.pi_hat.update(self.actor)
        if self.gain is not None:
            out.update(self._train_gain(t, returns))

    def _train_gain(self, t: dict[str, Tensor], returns: Tensor) -> dict[str, float]:
        """alpha1 L_intent + alpha2 L_V (module docstring); only GAIN's optimiser steps."""
        cfg = self.config
        N, S, d = self.spec.n_agents, self.spec.state_dim, self.spec.obs_dim
        flat = lambda x, *tail: x.reshape(-1, *tail)  # noqa: E731
        obs, carry, masks = flat(t["obs"], N, d), flat(t["carry"], N, cfg.gain_hidden), flat(t["masks"], N)
        labels, state = flat(t["labels"], N), flat(t["state"], S)
        target = self.value_norm.normalize(flat(returns, N)) if cfg.value_norm else flat(returns, N)
        acc = {"losses/intent": 0.0, "intent/ce": 0.0, "intent/kl": 0.0, "losses/gain_value": 0.0,
               "intent/train_accuracy": 0.0, "grad_norm/gain": 0.0}
        steps = 0
        for _ in range(cfg.gain_epochs):
            idx = self._team_sample(t)
            if not len(idx):
                break
            p, g, _ = self._intents(obs[idx], carry[idx], masks[idx])
            l_intent, st = self.gain.loss(g, labels[idx], masks[idx])
            loss = cfg.alpha1 * l_intent
            l_v = torch.zeros(())
            if cfg.iso and cfg.alpha2 > 0:  # co-evolution: the value error reaches GAIN through p
                v = self.critic(self._value_in(state[idx], obs[idx], p, masks[idx])).squeeze(-1)
                m = masks[idx]
                l_v = F.huber_loss(v[m], target[idx][m], delta=cfg.huber_delta)
                loss = loss + cfg.alpha2 * l_v
            if not bool(torch.isfinite(loss)):
                raise NonFiniteLossError("intent", float(loss.detach()))
            self.gain_opt.zero_grad(set_to_none=True)
            self.critic_opt.zero_grad(set_to_none=True)
            loss.backward()
            self.critic_opt.zero_grad(set_to_none=True)  # the value net learns in the PPO epochs only
            gn = torch.nn.utils.clip_grad_norm_(self.gain.parameters(), cfg.max_grad_norm)
            self.gain_opt.step()
            with torch.no_grad():
                lab = masks[idx] & (labels[idx] >= 0)
                hit = (g.probs.argmax(-1) == labels[idx]) & lab
                acc["intent/train_accuracy"] += float(hit.sum()) / max(1, int(lab.sum()))
            acc["losses/intent"] += float(l_intent.detach())
            acc["intent/ce"] += st["ce"]
            acc["intent/kl"] += st["kl"]
            acc["losses/gain_value"] += float(l_v.detach())
            acc["grad_norm/gain"] += float(gn)
            steps += 1
        return {k: v / max(1, steps) for k, v in acc.items()}

    # ------------------------------------------------------------------ state

    def _modules(self) -> dict:
        mods = {**super()._modules(), "pi_hat": self.pi_hat}
        if self.gain is not None:
            mods["gain"] = self.gain
        return mods

    def state_dict(self) -> dict:
        state = super().state_dict()
        state["np_rng"] = self._np_rng.bit_generator.state
        state["weights"] = self._weights.clone()
        if self.gain is not None:
            state["optimizers"]["gain"] = self.gain_opt.state_dict()
        return state

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self._np_rng.bit_generator.state = state["np_rng"]
        self._weights = state["weights"].clone()
        self._acted = None
        if self.gain is not None:
            self.gain_opt.load_state_dict(state["optimizers"]["gain"])
            buf = state.get("buffer")
            if buf is not None and buf["t"] and "probs" not in buf["data"]:  # a rollout saved before p was stored
                d, k = self.buffer.data, self.buffer.t
                with torch.no_grad():
                    p, _, _ = self._intents(torch.as_tensor(d["obs"][:k]), torch.as_tensor(d["carry"][:k]),
                                            torch.as_tensor(d["masks"][:k]))
                d["probs"][:k] = p.numpy()
