"""The learner interface every algorithm implements, its capability flags, and the registry.

A learner sees arrays, never an env (DESIGN.md: learners know nothing of MuJoCo):

    learner = make_learner("iso_magcg", spec, {"batch_size": 64}, seed=0)
    carry = learner.initial_carry(B)
    carry = learner.reset_carry(carry, episode_start)          # (B,) bool
    out = learner.act(obs, masks, explore=True, carry=carry)   # ActOutput
    learner.observe(Transition(...))                           # a batch of B transitions
    metrics = learner.update()                                 # {} when nothing was due

Shapes: B worlds, N = spec.n_agents slots (fixed: an agent out of play keeps its slot,
with zero observation and mask False), d = spec.obs_dim, S = spec.state_dim.

``carry`` is a learner's recurrent state between steps (GAIN's GRU hidden), an array
(B, N, H) or None; the runner keeps it per world and hands it back, never looks inside.

Learners never log or print: ``update()`` returns a flat dict of hierarchical metric
names (``losses/critic``, ``agea/weight/agent_0``) and the runner hands it to subscribers.
"""

from __future__ import annotations

import importlib
from dataclasses import asdict, dataclass
from typing import Any, Callable, ClassVar, NamedTuple

import gymnasium
import numpy as np
from pydantic import BaseModel

from iso_mj.config import ConfigError, _Strict, validate

__all__ = [
    "ActOutput",
    "Availability",
    "EnvSpec",
    "Mirror",
    "Learner",
    "LearnerConfig",
    "LEARNERS",
    "NonFiniteLossError",
    "RandomConfig",
    "RandomLearner",
    "Transition",
    "learner_config",
    "make_learner",
    "register",
]


class NonFiniteLossError(FloatingPointError):
    """A loss became NaN or inf; raised before any optimiser step, so the learner is unchanged."""

    def __init__(self, loss: str, value: float):
        self.loss, self.value = loss, value
        super().__init__(f"loss {loss!r} is {value}; stopping before the optimiser step")


@dataclass(frozen=True)
class Mirror:
    """A left-right symmetry of a world, as index maps a learner can apply to arrays.

    Mirroring the world (every robot, resource and target reflected across the arena's x
    axis) turns a robot's observation o into ``o[obs_index] * obs_sign`` and its action a
    into ``action_index[a]`` (left and right swapped), and maps the world's dynamics and
    rewards onto themselves. A policy may use it as a prior (MAPPO's ``mirror_symmetric``)."""

    obs_index: tuple[int, ...]
    obs_sign: tuple[float, ...]
    action_index: tuple[int, ...]

    def __post_init__(self):
        d, n = len(self.obs_index), len(self.action_index)
        if len(self.obs_sign) != d or sorted(self.obs_index) != list(range(d)) or sorted(self.action_index) != list(range(n)):
            raise ValueError(f"a Mirror needs permutations of range(obs_dim) and range(n_actions) and one sign per "
                             f"observation column; got {d} indices, {len(self.obs_sign)} signs, actions {self.action_index}")


@dataclass(frozen=True)
class Availability:
    """Actions that a world declares no-ops unless an observation flag is set: action
    ``actions[k]`` does something only when the robot's observation column ``columns[k]`` is
    1 (0 otherwise). A policy may mask them (MAPPO's ``mask_unavailable``), as the MAPPO
    code's ``available_actions``, here read from the observation itself."""

    actions: tuple[int, ...]
    columns: tuple[int, ...]

    def __post_init__(self):
        if len(self.actions) != len(self.columns) or len(set(self.actions)) != len(self.actions):
            raise ValueError(f"an Availability needs distinct actions, one observation column each; got actions "
                             f"{self.actions}, columns {self.columns}")


@dataclass(frozen=True)
class EnvSpec:
    """What a learner may know about the env: sizes and spaces (and its mirror symmetry, if it
    declares one), nothing else."""

    n_agents: int
    obs_dim: int
    state_dim: int
    action_space: gymnasium.Space  # the same for every agent
    n_intents: int = 0  # size of env.intents; 0 = the env gives no intention labels
    intents: tuple[str, ...] = ()
    mirror: Mirror | None = None
    availability: Availability | None = None

    @property
    def discrete(self) -> bool:
        return isinstance(self.action_space, gymnasium.spaces.Discrete)

    @property
    def action_dim(self) -> int:
        """One-hot size for Discrete, vector size for Box."""
        s = self.action_space
        return int(s.n) if isinstance(s, gymnasium.spaces.Discrete) else int(np.prod(s.shape))

    def to_dict(self) -> dict:
        s = self.action_space
        if isinstance(s, gymnasium.spaces.Discrete):
            space = {"type": "Discrete", "n": int(s.n), "start": int(s.start)}
        else:
            space = {"type": "Box", "low": np.asarray(s.low).tolist(), "high": np.asarray(s.high).tolist(),
                     "shape": list(s.shape)}
        d = asdict(self)
        d["action_space"] = space
        d["intents"] = list(self.intents)
        d["mirror"] = None if self.mirror is None else {k: list(v) for k, v in asdict(self.mirror).items()}
        d["availability"] = None if self.availability is None else {k: list(v) for k, v in asdict(self.availability).items()}
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "EnvSpec":
        sp = d["action_space"]
        if sp["type"] == "Discrete":
            space: gymnasium.Space = gymnasium.spaces.Discrete(sp["n"], start=sp.get("start", 0))
        else:
            space = gymnasium.spaces.Box(np.array(sp["low"], np.float32), np.array(sp["high"], np.float32),
                                         tuple(sp["shape"]), np.float32)
        # older checkpoints lack either: the mirror came on 2026-12-23, the availability later that day
        mirror, available = d.get("mirror"), d.get("availability")
        return cls(d["n_agents"], d["obs_dim"], d["state_dim"], space, d.get("n_intents", 0),
                   tuple(d.get("intents", ())), Mirror(**{k: tuple(v) for k, v in mirror.items()}) if mirror else None,
                   Availability(**{k: tuple(v) for k, v in available.items()}) if available else None)


class Transition(NamedTuple):
    """A batch of B one-step transitions, one row per world, N agent slots each.

    ``masks``: in play at t.  ``next_masks``: still in play after the step *ignoring
    truncation* (= masks & ~terminated), the agents whose next value is bootstrapped.
    ``terminated``: out of play for good (no bootstrap).  ``labels``: env intention
    labels at t (-1 = none).  ``carry``: the learner's carry that went into act at t.
    """

    obs: np.ndarray  # (B, N, d) float32, zeros where ~masks
    state: np.ndarray  # (B, S) float32
    masks: np.ndarray  # (B, N) bool
    actions: np.ndarray  # (B, N) int (Discrete) or (B, N, a) float (Box), env units
    rewards: np.ndarray  # (B, N) float32, zeros where ~masks
    next_obs: np.ndarray  # (B, N, d)
    next_state: np.ndarray  # (B, S)
    next_masks: np.ndarray  # (B, N) bool
    terminated: np.ndarray  # (B, N) bool
    truncated: np.ndarray  # (B,) bool: the episode was cut (time limit or checkpoint boundary)
    labels: np.ndarray  # (B, N) int64
    carry: np.ndarray | None  # (B, N, H) or None


class ActOutput(NamedTuple):
    actions: np.ndarray  # (B, N) int64 or (B, N, a) float32, env units; rows of masked agents are ignored
    carry: np.ndarray | None  # the carry for the next step
    intent_probs: np.ndarray | None = None  # (B, N, |I|) predicted intention distributions, if any


class LearnerConfig(_Strict):
    """Base of every learner config (strict: unknown keys are errors naming the field).

    ``added_fields``: fields added after checkpoints of this learner were first written,
    each with the value that rebuilds those older checkpoints (which lack the key).
    ``dropped_fields``: fields older checkpoints may hold that the config no longer has, each
    with the only value it could take there (any other value is still refused)."""

    added_fields: ClassVar[dict[str, Any]] = {}
    dropped_fields: ClassVar[dict[str, Any]] = {}


def checkpoint_config(name: str, values: dict[str, Any]) -> dict[str, Any]:
    """A learner config read from a checkpoint, with the pre-field values of `added_fields`
    where the checkpoint predates them (a new default must not reshape an old network), and
    without `dropped_fields` that hold the value they had to."""
    cls = _entry(name).config_cls
    kept = {k: v for k, v in values.items() if k not in cls.dropped_fields or v != cls.dropped_fields[k]}
    return {**cls.added_fields, **kept}


class Learner:
    """Base class: the runner's only view of an algorithm."""

    name: ClassVar[str] = ""
    discrete_actions: ClassVar[bool] = False
    continuous_actions: ClassVar[bool] = False
    on_policy: ClassVar[bool] = False
    centralised_critic: ClassVar[bool] = False

    def __init__(self, spec: EnvSpec, config: LearnerConfig, seed: int = 0):
        self.spec, self.config, self.seed = spec, config, seed

    @classmethod
    def supports(cls, spec: EnvSpec) -> str | None:
        """None if this learner can run on `spec`, else the reason it cannot."""
        if isinstance(spec.action_space, gymnasium.spaces.Discrete):
            return None if cls.discrete_actions else f"{cls.name} does not support Discrete actions"
        if isinstance(spec.action_space, gymnasium.spaces.Box):
            return None if cls.continuous_actions else f"{cls.name} does not support Box actions"
        return f"{cls.name}: unsupported action space {spec.action_space}"

    def initial_carry(self, batch: int) -> np.ndarray | None:
        return None

    def reset_carry(self, carry: np.ndarray | None, rows: np.ndarray) -> np.ndarray | None:
        """Zero the carry of the worlds in `rows` ((B,) bool) where a new episode starts."""
        if carry is None or not rows.any():
            return carry
        carry = carry.copy()
        carry[rows] = 0
        return carry

    def act(self, obs: np.ndarray, masks: np.ndarray, explore: bool, carry: np.ndarray | None = None) -> ActOutput:
        raise NotImplementedError

    def observe(self, batch: Transition) -> None:
        raise NotImplementedError

    def update(self) -> dict[str, float]:
        raise NotImplementedError

    def state_dict(self) -> dict:
        raise NotImplementedError

    def load_state_dict(self, state: dict) -> None:
        raise NotImplementedError


# ---------------------------------------------------------------------------
# Registry
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class LearnerEntry:
    cls: type[Learner]
    config_cls: type[LearnerConfig]


LEARNERS: dict[str, LearnerEntry] = {}

# Learners that live in their own module register on import; make_learner imports them on demand.
_MODULES: dict[str, str] = {"iso_magcg": "iso_mj.learners.iso_magcg",
                            "iso_magcg_replay": "iso_mj.learners.iso_magcg_replay", "mappo": "iso_mj.learners.mappo",
                            "ippo": "iso_mj.learners.ippo"}

# The baselines of issue 13 (QMIX, QTRAN, MADDPG, COMA), one module each
_MODULES.update({"qmix": "iso_mj.learners.qmix", "qtran": "iso_mj.learners.qtran",
                 "maddpg": "iso_mj.learners.maddpg", "coma": "iso_mj.learners.coma"})

# The baselines of issue 14 (MAT, ROMA)
_MODULES.update({"mat": "iso_mj.learners.mat", "roma": "iso_mj.learners.roma"})


def register(name: str, config_cls: type[LearnerConfig]) -> Callable[[type[Learner]], type[Learner]]:
    """Class decorator: ``@register("iso_magcg", ISOMAGCGConfig)``."""

    def deco(cls: type[Learner]) -> type[Learner]:
        cls.name = name
        LEARNERS[name] = LearnerEntry(cls, config_cls)
        return cls

    return deco


def _entry(name: str) -> LearnerEntry:
    if name not in LEARNERS and name in _MODULES:
        importlib.import_module(_MODULES[name])
    if name not in LEARNERS:
        known = sorted(set(LEARNERS) | set(_MODULES))
        raise ConfigError(f"unknown learner {name!r}; known learners: {', '.join(known)}")
    return LEARNERS[name]


def learner_config(name: str, values: dict[str, Any] | BaseModel | None = None) -> LearnerConfig:
    """The validated config of learner `name` (Table 5 defaults, `values` on top)."""
    entry = _entry(name)
    if isinstance(values, entry.config_cls):
        return values
    if isinstance(values, BaseModel):
        values = values.model_dump()
    return validate(entry.config_cls, dict(values or {}), f"learner {name}")


def make_learner(name: str, spec: EnvSpec, config: dict[str, Any] | BaseModel | None = None, seed: int = 0) -> Learner:
    """Build learner `name` for `spec`; a bad config or an unsupported action space raises ConfigError."""
    entry = _entry(name)
    cfg = learner_config(name, config)
    reason = entry.cls.supports(spec)
    if reason:
        raise ConfigError(reason)
    return entry.cls(spec, cfg, seed)


# ---------------------------------------------------------------------------
# The random policy (a baseline and the runner's simplest client)
# ---------------------------------------------------------------------------


class RandomConfig(LearnerConfig):
    """Uniform random actions; nothing to configure."""


@register("random", RandomConfig)
class RandomLearner(Learner):
    """Uniform actions from the action space, drawn from a seeded generator."""

    discrete_actions = True
    continuous_actions = True
    on_policy = True

    def __init__(self, spec: EnvSpec, config: LearnerConfig, seed: int = 0):
        super().__init__(spec, config, seed)
        self.rng = np.random.default_rng(seed)

    def act(self, obs, masks, explore, carry=None) -> ActOutput:
        B, N = masks.shape
        s = self.spec.action_space
        if isinstance(s, gymnasium.spaces.Discrete):
            a = self.rng.integers(s.start, s.start + s.n, size=(B, N))
        else:
            a = self.rng.uniform(s.low, s.high, size=(B, N, *s.shape)).astype(np.float32)
        return ActOutput(a, carry)

    def observe(self, batch: Transition) -> None:
        pass

    def update(self) -> dict[str, float]:
        return {}

    def state_dict(self) -> dict:
        return {"rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict) -> None:
        self.rng.bit_generator.state = state["rng"]
