"""Pieces the off-policy learners share (QMIX, QTRAN, MADDPG, COMA, ROMA, ISO-MAGCG's replay
variant), written once.

* ``StepBuffer``: a time-major ring of the runner's Transition batches, (T, B, ...) arrays
  (T steps of B worlds, N agent slots each), with a per-step ``first`` flag (the step
  starts an episode) and the learner's carry that went into ``act``.  It gives contiguous
  windows of L steps of one world (``sample_windows``: (L, M, ...) arrays, M windows) for
  recurrent learners, single transitions (L = 1, or ``sample_rows``) for feed-forward ones,
  and the whole ring (``all``) for on-policy rollouts.  A window may cross an episode boundary: the
  ``first`` flags say where the recurrent state restarts, and every step keeps its own
  ``next_obs``/``next_state``, so targets never read across a boundary.
* ``AgentRNN``: the per-agent recurrent network of pymarl's QMIX/QTRAN/COMA agents
  (obs + one-hot agent id -> Linear 64 -> ReLU -> GRUCell 64 -> Linear out), shared by
  all agents.  Windows start from the stored carry (the stored-state recipe of R2D2,
  Kapturowski et al. 2019), so episodes of any length and checkpoint cuts need no padding.
* ``EpsilonSchedule``, ``epsilon_greedy``; ``hard_update`` / ``soft_update`` of targets.
* ``EpisodeTracker``: which observed steps start an episode (from the previous step's
  end, or from ``reset_carry``, which the runner calls where it restarts worlds).
* ``RecurrentQLearner``: what QMIX and QTRAN have in common (acting epsilon-greedily with
  the agent RNN, storing, the update cadence, target updates, state); each one adds its
  mixer and loss.

The team reward of the value-decomposition and COMA learners is the sum of the agents'
rewards (the paper's ACR sums them too); MADDPG keeps one reward per agent.
"""

from __future__ import annotations

import copy
from typing import ClassVar

import numpy as np
import torch
from pydantic import Field
from torch import Tensor, nn

from iso_mj.learners.base import ActOutput, EnvSpec, Learner, LearnerConfig, NonFiniteLossError, Transition
from iso_mj.models.nets import gru_unroll

__all__ = [
    "AgentRNN",
    "EpisodeTracker",
    "EpsilonSchedule",
    "RecurrentQConfig",
    "RecurrentQLearner",
    "StepBuffer",
    "check_finite",
    "epsilon_greedy",
    "hard_update",
    "masked_mean",
    "mlp",
    "run_due_updates",
    "soft_update",
    "transition_rows",
]


# ---------------------------------------------------------------------------
# Small helpers
# ---------------------------------------------------------------------------


def mlp(inp: int, hidden: tuple[int, ...], out: int) -> nn.Sequential:
    """Linear-ReLU stack ending in a Linear."""
    layers: list[nn.Module] = []
    for h in hidden:
        layers += [nn.Linear(inp, h), nn.ReLU()]
        inp = h
    layers.append(nn.Linear(inp, out))
    return nn.Sequential(*layers)


def masked_mean(x: Tensor, m: Tensor, dim: int | None = None) -> Tensor:
    """The mean of x where m holds, over every element (dim None) or along `dim`; 0 where m never holds."""
    m = m.to(x.dtype)
    if dim is None:
        return (x * m).sum() / m.sum().clamp_min(1.0)
    return (x * m).sum(dim) / m.sum(dim).clamp_min(1.0)


def check_finite(name: str, value: Tensor) -> None:
    if not bool(torch.isfinite(value)):
        raise NonFiniteLossError(name, float(value.detach()))


@torch.no_grad()
def hard_update(target: nn.Module, source: nn.Module) -> None:
    target.load_state_dict(source.state_dict())


@torch.no_grad()
def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """theta' <- tau theta + (1 - tau) theta' (Lillicrap et al. 2016, Algorithm 1)."""
    for pt, ps in zip(target.parameters(), source.parameters()):
        pt.lerp_(ps, tau)
    for bt, bs in zip(target.buffers(), source.buffers()):
        bt.copy_(bs)


def run_due_updates(learner, ready: bool) -> dict[str, float]:
    """The gradient updates a replay learner owes (``learner._due``, one per ``update_every``
    stored transitions), each by ``learner._update_once()``; their mean metrics, {} if none.
    Before the buffer is ``ready`` nothing is owed."""
    if not ready:
        learner._due = 0.0
        return {}
    n = int(learner._due)
    learner._due -= n
    if n == 0:
        return {}
    acc: dict[str, float] = {}
    for _ in range(n):
        for k, v in learner._update_once().items():
            acc[k] = acc.get(k, 0.0) + v
    out = {k: v / n for k, v in acc.items()}
    out["train/updates"] = float(learner.n_updates)
    return out


class EpsilonSchedule:
    """Linear epsilon from `start` to `finish` over `anneal_steps` env steps, then `finish`
    (pymarl's epsilon_greedy selector: 1.0 -> 0.05 over 50k steps)."""

    def __init__(self, start: float, finish: float, anneal_steps: int):
        self.start, self.finish, self.anneal = float(start), float(finish), int(anneal_steps)

    def __call__(self, step: int) -> float:
        if step >= self.anneal:
            return self.finish
        frac = max(0, step) / self.anneal
        return self.start + frac * (self.finish - self.start)


def epsilon_greedy(q: Tensor, eps: float, rng: np.random.Generator) -> np.ndarray:
    """(B, N, A) Q values -> (B, N) actions: argmax, or uniform with probability eps."""
    greedy = q.argmax(-1).numpy()
    if eps <= 0:
        return greedy
    shape = greedy.shape
    explore = rng.random(shape) < eps
    random = rng.integers(0, q.shape[-1], size=shape)
    return np.where(explore, random, greedy)


def transition_rows(batch: Transition, spec: EnvSpec) -> dict[str, np.ndarray]:
    """The arrays of a Transition batch that the StepBuffer stores (actions flattened to (B, N, a) for Box)."""
    B, N = batch.masks.shape
    actions = batch.actions if spec.discrete else np.asarray(batch.actions).reshape(B, N, -1)
    return {"obs": batch.obs, "state": batch.state, "masks": batch.masks, "actions": actions,
            "rewards": batch.rewards, "next_obs": batch.next_obs, "next_state": batch.next_state,
            "next_masks": batch.next_masks, "terminated": batch.terminated, "truncated": batch.truncated}


# ---------------------------------------------------------------------------
# Replay: a time-major ring of (T, B, ...) steps
# ---------------------------------------------------------------------------


class StepBuffer:
    """Ring of `steps` world-steps of B worlds; see the module docstring.

    B is fixed by the first ``add`` (the runner's world count).  The ring holds ``steps`` steps,
    or, given ``capacity`` in transitions instead, capacity // B steps (at least ``min_steps``).
    ``carry_dim`` 0 stores no carry; ``labels`` adds the (T, B, N) intent labels (-1: none).
    """

    def __init__(self, spec: EnvSpec, capacity: int | None = None, steps: int | None = None,
                 carry_dim: int = 0, min_steps: int = 1, labels: bool = False):
        if (capacity is None) == (steps is None):
            raise ValueError("StepBuffer: give exactly one of capacity (transitions) or steps")
        self.spec, self.carry_dim, self.labels = spec, int(carry_dim), bool(labels)
        self.capacity, self.min_steps = capacity, int(min_steps)
        self.steps = int(steps) if steps is not None else 0
        self.B: int | None = None
        self.size = self.ptr = 0
        self.data: dict[str, np.ndarray] = {}

    def _alloc(self, B: int) -> None:
        s, N, d, S = self.spec, self.spec.n_agents, self.spec.obs_dim, self.spec.state_dim
        T = self.steps if self.capacity is None else max(self.min_steps, int(self.capacity) // B)
        act = ((T, B, N), np.int64) if s.discrete else ((T, B, N, s.action_dim), np.float32)
        self.B, self.steps = B, T
        self.data = {
            "obs": np.zeros((T, B, N, d), np.float32), "state": np.zeros((T, B, S), np.float32),
            "masks": np.zeros((T, B, N), bool), "actions": np.zeros(*act),
            "rewards": np.zeros((T, B, N), np.float32), "next_obs": np.zeros((T, B, N, d), np.float32),
            "next_state": np.zeros((T, B, S), np.float32), "next_masks": np.zeros((T, B, N), bool),
            "terminated": np.zeros((T, B, N), bool), "truncated": np.zeros((T, B), bool),
            "first": np.zeros((T, B), bool),
        }
        if self.carry_dim:
            # float16: a stored start state (R2D2's recipe), refreshed by new data only
            self.data["carry"] = np.zeros((T, B, N, self.carry_dim), np.float16)
        if self.labels:
            self.data["labels"] = np.full((T, B, N), -1, np.int64)

    def add(self, rows: dict[str, np.ndarray]) -> None:
        B = len(rows["obs"])
        if self.B is None:
            self._alloc(B)
        elif B != self.B:
            raise ValueError(f"StepBuffer holds {self.B} worlds per step; got a batch of {B}")
        for k, v in rows.items():
            self.data[k][self.ptr] = v
        self.ptr = (self.ptr + 1) % self.steps
        self.size = min(self.steps, self.size + 1)

    def __len__(self) -> int:
        """Transitions held (steps x worlds)."""
        return self.size * (self.B or 0)

    def _time_index(self, offsets: np.ndarray) -> np.ndarray:
        """Ring rows of logical times (0 = the oldest step held)."""
        return (self.ptr - self.size + offsets) % self.steps

    def sample_windows(self, rng: np.random.Generator, batch: int, length: int) -> dict[str, np.ndarray]:
        """`batch` windows of `length` consecutive steps, each of one world: (L, M, ...) arrays."""
        L = min(length, self.size)
        start = rng.integers(0, self.size - L + 1, size=batch)
        world = rng.integers(0, self.B, size=batch)
        t = self._time_index(start[None, :] + np.arange(L)[:, None])  # (L, M)
        return {k: v[t, world[None, :]] for k, v in self.data.items()}

    def sample_rows(self, rng: np.random.Generator, batch: int) -> dict[str, np.ndarray]:
        """`batch` single transitions, uniform over the (step, world) rows held: (M, ...) arrays.
        One draw per row (ISO-MAGCG's replay stream; sample_windows draws two)."""
        t, world = np.divmod(rng.integers(0, self.size * self.B, size=batch), self.B)
        return {k: v[t, world] for k, v in self.data.items()}

    def all(self) -> dict[str, np.ndarray]:
        """Every step held, oldest first: (T, B, ...)."""
        t = self._time_index(np.arange(self.size))
        return {k: v[t] for k, v in self.data.items()}

    def clear(self) -> None:
        self.size = self.ptr = 0

    # Within an episode a step's next_obs is the following step's obs, bit for bit: a checkpoint
    # keeps the next_* rows only where that fails (episode ends, the newest step): a third
    # less of QMIX/ROMA's checkpoint on navigation (96.7 -> 63.5 MB for 50k transitions; 3% of rows kept).
    SUCCESSORS: ClassVar[tuple[tuple[str, str], ...]] = (
        ("obs", "next_obs"), ("state", "next_state"), ("masks", "next_masks"))

    def state_dict(self) -> dict:
        keep = self._time_index(np.arange(self.size))
        data = {k: v[keep].copy() for k, v in self.data.items()}
        packed = {}
        for cur, nxt in self.SUCCESSORS:
            if nxt in data:
                same = successor_rows(data[cur], data[nxt])
                packed[nxt] = {"same": same, "rows": data.pop(nxt)[~same]}
        return {"B": self.B, "size": self.size, "data": data, "packed": packed}

    def load_state_dict(self, state: dict) -> None:
        self.size = self.ptr = 0
        if state["B"] is None:
            self.B, self.data = None, {}
            return
        self._alloc(int(state["B"]))
        n = int(state["size"])
        for k, v in state["data"].items():
            self.data[k][:n] = v
        # checkpoints written before packing hold every next_* row in "data" and no "packed"
        cur_of = dict((nxt, cur) for cur, nxt in self.SUCCESSORS)
        for nxt, p in state.get("packed", {}).items():
            cur, same, out = self.data[cur_of[nxt]][:n], p["same"], self.data[nxt][:n]
            out[:-1][same[:-1]] = cur[1:][same[:-1]]
            out[~same] = p["rows"]
        self.size, self.ptr = n, n % self.steps


def successor_rows(cur: np.ndarray, nxt: np.ndarray) -> np.ndarray:
    """(T, B) bool, time-major arrays: where nxt[t, b] equals cur[t + 1, b] bit for bit (False on the last step)."""
    def bits(x: np.ndarray) -> np.ndarray:  # compare bits, so that -0.0 and 0.0 stay apart
        x = np.ascontiguousarray(x)
        return x.view(f"u{x.itemsize}") if x.dtype.kind == "f" else x

    T, B = nxt.shape[:2]
    same = np.zeros((T, B), bool)
    if T > 1:
        same[:-1] = (bits(nxt[:-1]) == bits(cur[1:])).reshape(T - 1, B, -1).all(-1)
    return same


class EpisodeTracker:
    """The ``first`` flag of each observed step.  A step starts an episode when the previous
    step of that world ended one (all agents out of play, or truncated) or when the runner
    restarted the world (``reset_carry`` rows, e.g. at a checkpoint boundary)."""

    def __init__(self):
        self.prev_done: np.ndarray | None = None
        self.restarted: np.ndarray | None = None

    def note_reset(self, rows: np.ndarray) -> None:
        rows = np.asarray(rows, bool)
        self.restarted = rows.copy() if self.restarted is None or len(self.restarted) != len(rows) else self.restarted | rows

    def first(self, batch: Transition) -> np.ndarray:
        B = len(batch.masks)
        first = np.ones(B, bool) if self.prev_done is None or len(self.prev_done) != B else self.prev_done.copy()
        if self.restarted is not None and len(self.restarted) == B:
            first |= self.restarted
        self.restarted = None
        self.prev_done = np.asarray(batch.truncated, bool) | ~np.asarray(batch.next_masks).any(1)
        return first

    def state_dict(self) -> dict:
        return {"prev_done": self.prev_done, "restarted": self.restarted}

    def load_state_dict(self, state: dict) -> None:
        self.prev_done, self.restarted = state["prev_done"], state["restarted"]


# ---------------------------------------------------------------------------
# The per-agent recurrent network
# ---------------------------------------------------------------------------


class AgentRNN(nn.Module):
    """pymarl's RNNAgent: x -> Linear(H) -> ReLU -> GRUCell(H) -> Linear(out), x = [obs, one-hot id].

    ``unroll`` runs a window: x (L, M, N, in), h0 (M, N, H), first (L, M) -> outputs
    (L, M, N, out) and the hidden state after each step (L, M, N, H); the state is zeroed
    before a step flagged first (except step 0, which starts from h0 as stored).  Only the
    GRU is sequential: the input layer and the head run once on the whole window (one big
    matmul each instead of L small ones: ROMA's role-decoder head made its update 1.13x faster).
    ``head_next`` evaluates the next observation from each step's output state, so the
    target of step t reads that step's own next_obs.  Subclasses change the head (ROMA's
    role-conditioned one) by overriding ``head``.
    """

    def __init__(self, inp: int, hidden: int, out: int):
        super().__init__()
        self.hidden = hidden
        self.fc1 = nn.Linear(inp, hidden)
        self.rnn = nn.GRUCell(hidden, hidden)
        self.fc2 = nn.Linear(hidden, out)

    def head(self, h: Tensor, x: Tensor) -> Tensor:
        """Outputs (..., out) from the GRU states (..., H) and the inputs (..., in) of the same steps."""
        return self.fc2(h)

    def step(self, x: Tensor, h: Tensor) -> tuple[Tensor, Tensor]:
        shape = x.shape[:-1]
        e = torch.relu(self.fc1(x.reshape(-1, x.shape[-1])))
        h = self.rnn(e, h.reshape(-1, self.hidden)).reshape(*shape, self.hidden)
        return self.head(h, x), h

    def unroll(self, x: Tensor, h0: Tensor, first: Tensor) -> tuple[Tensor, Tensor]:
        hs = gru_unroll(self.rnn, torch.relu(self.fc1(x)), h0, first)
        return self.head(hs, x), hs

    def head_next(self, x_next: Tensor, hs: Tensor) -> tuple[Tensor, Tensor]:
        return self.step(x_next, hs)


def with_agent_id(obs: Tensor, n: int) -> Tensor:
    """(..., N, d) -> (..., N, d + N): the one-hot agent id appended (parameter sharing)."""
    eye = torch.eye(n, dtype=obs.dtype).expand(*obs.shape[:-1], n)
    return torch.cat([obs, eye], -1)


# ---------------------------------------------------------------------------
# The common part of QMIX and QTRAN
# ---------------------------------------------------------------------------


class RecurrentQConfig(LearnerConfig):
    """Settings QMIX and QTRAN share; defaults are pymarl's (Rashid et al. 2018, Appendix) unless said."""

    rnn_hidden: int = Field(64, ge=1, description="Agent GRU hidden size (pymarl: 64).")
    lr: float = Field(5e-4, gt=0, description="Learning rate (Table 6 for QMIX; pymarl for QTRAN).")
    optimizer: str = Field("rmsprop", pattern="^(rmsprop|adam)$", description="pymarl: RMSprop(alpha 0.99, eps 1e-5).")
    gamma: float = Field(0.99, ge=0, le=1, description="Discount factor.")
    batch_size: int = Field(32, ge=1, description="Windows per update (pymarl: 32 episodes).")
    seq_len: int = Field(64, ge=1, description="Steps per window; BPTT length. Ours (pymarl trains whole episodes).")
    buffer_size: int = Field(50_000, ge=1, description="Replay capacity in transitions (one world step each; pymarl: 5000 episodes).")
    learning_starts: int = Field(2_000, ge=0, description="Transitions stored before the first update.")
    update_every: float = Field(64.0, gt=0, description="Transitions stored per update (pymarl: one update per episode).")
    target_update_every: int = Field(200, ge=1, description="Updates between hard target copies (pymarl: 200 episodes).")
    tau: float = Field(0.0, ge=0, le=1, description="Soft target rate per update instead of hard copies (0 = hard).")
    epsilon_start: float = Field(1.0, ge=0, le=1, description="epsilon-greedy start (pymarl).")
    epsilon_finish: float = Field(0.05, ge=0, le=1, description="epsilon-greedy floor (pymarl).")
    epsilon_anneal_steps: int = Field(50_000, ge=0, description="Env steps of the linear epsilon anneal (pymarl).")
    double_q: bool = Field(True, description="Next actions from the online agents, valued by the targets (van Hasselt 2016).")
    grad_clip: float = Field(10.0, gt=0, description="Max gradient norm (pymarl).")


class RecurrentQLearner(Learner):
    """Agents: one AgentRNN (shared, with agent id) giving Q_i(tau_i, .); acting is epsilon-greedy."""

    discrete_actions: ClassVar[bool] = True
    continuous_actions: ClassVar[bool] = False
    on_policy: ClassVar[bool] = False
    centralised_critic: ClassVar[bool] = True

    def __init__(self, spec: EnvSpec, config: RecurrentQConfig, seed: int = 0):
        super().__init__(spec, config, seed)
        torch.manual_seed(seed)
        self.np_rng = np.random.default_rng(seed)  # replay sampling
        self.act_rng = np.random.default_rng([seed, 1])  # exploration: own stream
        self.N, self.A, self.H = spec.n_agents, spec.action_dim, config.rnn_hidden
        self.agent = AgentRNN(spec.obs_dim + self.N, self.H, self.A)
        self.agent_target = copy.deepcopy(self.agent).requires_grad_(False)
        self.buffer = StepBuffer(spec, capacity=config.buffer_size, carry_dim=self.H, min_steps=config.seq_len)
        self.tracker = EpisodeTracker()
        self.epsilon = EpsilonSchedule(config.epsilon_start, config.epsilon_finish, config.epsilon_anneal_steps)
        self.env_steps = 0
        self.n_updates = 0
        self._due = 0.0

    def _make_optimizer(self, params) -> torch.optim.Optimizer:
        c = self.config
        if c.optimizer == "rmsprop":
            return torch.optim.RMSprop(params, lr=c.lr, alpha=0.99, eps=1e-5)
        return torch.optim.Adam(params, lr=c.lr)

    # subclasses: self.mixer, self.mixer_target, self.opt and _loss(b) -> (loss, metrics)

    def _networks(self) -> list[tuple[nn.Module, nn.Module]]:
        return [(self.agent_target, self.agent), (self.mixer_target, self.mixer)]

    def _params(self) -> list[nn.Parameter]:
        return list(self.agent.parameters()) + list(self.mixer.parameters())

    # ------------------------------------------------------------------ acting

    def initial_carry(self, batch: int) -> np.ndarray:
        return np.zeros((batch, self.N, self.H), np.float32)

    def reset_carry(self, carry, rows):
        self.tracker.note_reset(rows)
        return super().reset_carry(carry, rows)

    @torch.no_grad()
    def act(self, obs, masks, explore, carry=None) -> ActOutput:
        B = obs.shape[0]
        h = torch.zeros(B, self.N, self.H) if carry is None else torch.as_tensor(carry, dtype=torch.float32)
        q, h = self.agent.step(with_agent_id(torch.as_tensor(obs, dtype=torch.float32), self.N), h)
        eps = self.epsilon(self.env_steps) if explore else 0.0
        a = epsilon_greedy(q, eps, self.act_rng) + self.spec.action_space.start
        return ActOutput(a.astype(np.int64), h.numpy())

    # ------------------------------------------------------------------ storing

    def observe(self, batch: Transition) -> None:
        B = len(batch.obs)
        rows = transition_rows(batch, self.spec)
        rows["first"] = self.tracker.first(batch)
        carry = batch.carry if batch.carry is not None else np.zeros((B, self.N, self.H), np.float32)
        rows["carry"] = carry.astype(np.float16)
        self.buffer.add(rows)
        self.env_steps += B
        self._due += B / self.config.update_every

    # ------------------------------------------------------------------ learning

    def update(self) -> dict[str, float]:
        out = run_due_updates(self, len(self.buffer) >= max(self.config.learning_starts, 1))
        if out:
            out["train/epsilon"] = self.epsilon(self.env_steps)
        return out

    def _window(self) -> dict[str, Tensor]:
        raw = self.buffer.sample_windows(self.np_rng, self.config.batch_size, self.config.seq_len)
        b = {k: torch.as_tensor(v) for k, v in raw.items()}
        b["carry"] = b["carry"].float()
        if self.spec.discrete:
            b["actions"] = b["actions"] - self.spec.action_space.start
        return b

    def _agent_qs(self, b: dict[str, Tensor]) -> dict[str, Tensor]:
        """Q_i over a window: taken-step Q (L, M, N, A) and hidden states from the online and
        target agents, and both nets' Q at each step's own next_obs."""
        N = self.N
        x, xn = with_agent_id(b["obs"], N), with_agent_id(b["next_obs"], N)
        h0 = b["carry"][0]
        q, hs = self.agent.unroll(x, h0, b["first"])
        q_next_online, hs_next = self.agent.head_next(xn, hs.detach())
        with torch.no_grad():
            _, ths = self.agent_target.unroll(x, h0, b["first"])
            q_next_target, ths_next = self.agent_target.head_next(xn, ths)
        return {"q": q, "hs": hs, "q_next_online": q_next_online.detach(), "hs_next": hs_next.detach(),
                "q_next_target": q_next_target, "ths_next": ths_next}

    def _update_once(self) -> dict[str, float]:
        b = self._window()
        loss, metrics = self._loss(b)
        check_finite("td", loss)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        gn = nn.utils.clip_grad_norm_(self._params(), self.config.grad_clip)
        self.opt.step()
        self.n_updates += 1
        if self.config.tau > 0:
            for tgt, src in self._networks():
                soft_update(tgt, src, self.config.tau)
        elif self.n_updates % self.config.target_update_every == 0:
            for tgt, src in self._networks():
                hard_update(tgt, src)
        metrics["train/grad_norm"] = float(gn)
        return metrics

    def _loss(self, b: dict[str, Tensor]) -> tuple[Tensor, dict[str, float]]:
        raise NotImplementedError

    # ------------------------------------------------------------------ state

    def _modules(self) -> dict[str, nn.Module]:
        return {"agent": self.agent, "agent_target": self.agent_target, "mixer": self.mixer,
                "mixer_target": self.mixer_target}

    def state_dict(self, include_buffer: bool = True) -> dict:
        return {"modules": {k: m.state_dict() for k, m in self._modules().items()},
                "opt": self.opt.state_dict(),
                "buffer": self.buffer.state_dict() if include_buffer else None,
                "tracker": self.tracker.state_dict(),
                "np_rng": self.np_rng.bit_generator.state, "act_rng": self.act_rng.bit_generator.state,
                "env_steps": self.env_steps, "n_updates": self.n_updates, "due": self._due}

    def load_state_dict(self, state: dict) -> None:
        for k, m in self._modules().items():
            m.load_state_dict(state["modules"][k])
        self.opt.load_state_dict(state["opt"])
        if state.get("buffer") is not None:
            self.buffer.load_state_dict(state["buffer"])
        self.tracker.load_state_dict(state["tracker"])
        self.np_rng.bit_generator.state = state["np_rng"]
        self.act_rng.bit_generator.state = state["act_rng"]
        self.env_steps, self.n_updates, self._due = int(state["env_steps"]), int(state["n_updates"]), float(state["due"])
