"""Run checkpoints: safe to load, atomic to write, with clear errors; `load_policy` for replays.

A checkpoint is one ``torch.save`` file (``<run>/checkpoint.pt``) holding the learner's
state (networks, optimisers, replay buffer, its numpy RNG), the torch RNG state, the
runner's counters and per-world seed generators, and what is needed to rebuild the
learner (its name, config and the EnvSpec).  It is written to a temporary file beside
the target and moved over it with ``os.replace``, so a kill leaves either the old or the
new checkpoint, never half of one (a stale temporary is removed when the run folder is
next opened: ``run_folder.prepare_run_folder``).

Loading never runs code.  The file holds only tensors and plain values (dicts, lists,
tuples, str, int, float, bool, None) and is read with ``torch.load(weights_only=True)``,
whose unpickler refuses any other object, so a crafted file whose ``__reduce__`` would
call a function is refused before anything runs (CheckpointError).  Numpy arrays and
scalars (replay buffers, RNG bit-generator states) are stored as their raw bytes in a
uint8 tensor beside their dtype and shape (``{"__ndarray__": bytes, "dtype", "shape"}``)
and come back bit for bit, so a resume stays exact.  ``save_checkpoint`` refuses any
other type (TypeError naming where it is), so every file it writes can be loaded.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from iso_mj.atomic import atomic_write
from iso_mj.learners.base import EnvSpec, Learner, make_learner
from iso_mj.safe_load import safe_torch_load

FORMAT = "iso-mj-run-checkpoint"
VERSION = 2  # 2: weights-only (tensors and plain values); 1 was a full pickle

__all__ = ["CheckpointError", "CheckpointPolicy", "load_checkpoint", "load_policy", "save_checkpoint"]

_ARRAY, _SCALAR = "__ndarray__", "__npscalar__"
_PLAIN = (str, int, float, bool, type(None))


class CheckpointError(ValueError):
    """A checkpoint is missing, corrupt, unsafe, or does not fit the env it is used with."""


def encode(value: Any, where: str = "checkpoint") -> Any:
    """`value` as tensors and plain containers only (what ``weights_only`` loading accepts)."""
    if isinstance(value, torch.Tensor) or isinstance(value, _PLAIN):
        return value
    if isinstance(value, (np.ndarray, np.generic)):
        array = np.asarray(value)
        if array.dtype.hasobject:
            raise TypeError(f"cannot save {where}: a numpy array of Python objects (dtype object)")
        flat = np.ascontiguousarray(array).reshape(-1).view(np.uint8)
        return {_SCALAR if isinstance(value, np.generic) else _ARRAY: torch.from_numpy(flat.copy()),
                "dtype": array.dtype.str, "shape": list(array.shape)}
    if isinstance(value, dict):
        return {k: encode(v, f"{where}.{k}") for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        items = [encode(v, f"{where}[{i}]") for i, v in enumerate(value)]
        return items if isinstance(value, list) else tuple(items)
    raise TypeError(f"cannot save {where}: {type(value).__name__} is not a tensor, numpy array or plain value")


def decode(value: Any) -> Any:
    """The inverse of `encode`: numpy arrays and scalars back, bit for bit."""
    if isinstance(value, dict):
        for tag in (_ARRAY, _SCALAR):
            if tag in value and isinstance(value[tag], torch.Tensor):
                raw = value[tag].numpy().tobytes()
                array = np.frombuffer(raw, dtype=np.dtype(value["dtype"])).reshape(value["shape"]).copy()
                return array[()] if tag == _SCALAR else array
        return {k: decode(v) for k, v in value.items()}
    if isinstance(value, list):
        return [decode(v) for v in value]
    if isinstance(value, tuple):
        return tuple(decode(v) for v in value)
    return value


def save_checkpoint(path: str | os.PathLike, payload: dict[str, Any]) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = encode({"format": FORMAT, "version": VERSION, **payload})  # TypeError before anything is written
    with atomic_write(path) as f:
        torch.save(data, f)
    return path


def load_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    path = Path(path)
    if path.is_dir():
        path = path / "checkpoint.pt"
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path}")
    payload = safe_torch_load(path, "checkpoint", CheckpointError)
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not an iso-mj run checkpoint")
    if payload.get("version") != VERSION:
        raise CheckpointError(f"{path}: checkpoint version {payload.get('version')}, this code reads {VERSION}; retrain")
    for key in ("learner", "learner_config", "spec", "learner_state", "runner"):
        if key not in payload:
            raise CheckpointError(f"checkpoint {path} lacks {key!r}")
    return decode(payload)


def learner_from_checkpoint(payload: dict[str, Any]) -> Learner:
    spec = EnvSpec.from_dict(payload["spec"])
    learner = make_learner(payload["learner"], spec, payload["learner_config"], seed=payload.get("seed", 0))
    learner.load_state_dict(payload["learner_state"])
    return learner


class CheckpointPolicy:
    """A trained learner as a policy: ``policy(env) -> {agent: action}`` (greedy).

    Its GAIN hidden state is carried between calls and zeroed when the env is at the start
    of an episode (``env.step_count == 0``) or on ``reset()``.  ``last_intent_probs``
    holds the latest (N, |I|) intention distributions (for replays), or None.
    """

    def __init__(self, learner: Learner, spec: EnvSpec):
        self.learner, self.spec = learner, spec
        self.reset()

    def reset(self) -> None:
        self.carry = self.learner.initial_carry(1)
        self.last_intent_probs: np.ndarray | None = None

    def act(self, obs: dict[str, np.ndarray], possible_agents: list[str]) -> dict:
        N, d = self.spec.n_agents, self.spec.obs_dim
        x = np.zeros((1, N, d), np.float32)
        m = np.zeros((1, N), bool)
        for i, a in enumerate(possible_agents):
            if a in obs:
                x[0, i] = np.asarray(obs[a], np.float32).reshape(-1)
                m[0, i] = True
        out = self.learner.act(x, m, explore=False, carry=self.carry)
        self.carry = out.carry
        self.last_intent_probs = None if out.intent_probs is None else out.intent_probs[0]
        return {a: out.actions[0, i] for i, a in enumerate(possible_agents) if m[0, i]}

    def __call__(self, env) -> dict:
        if getattr(env, "step_count", None) == 0:
            self.reset()
        if not hasattr(env, "_observations"):
            raise TypeError("policy(env) needs an iso-mj env; for other envs call policy.act(obs_dict, env.possible_agents)")
        rows = env._observations()
        idx = {a: i for i, a in enumerate(env.possible_agents)}
        return self.act({a: rows[idx[a]] for a in env.agents}, list(env.possible_agents))


def load_policy(path: str | os.PathLike, env=None) -> CheckpointPolicy:
    """The greedy policy of a run checkpoint; with `env`, check that it fits that env."""
    payload = load_checkpoint(path)
    spec = EnvSpec.from_dict(payload["spec"])
    if env is not None:
        from iso_mj.experiment.runner import env_spec  # the runner owns how an env maps to a spec

        got = env_spec(env)
        if (got.n_agents, got.obs_dim, str(got.action_space)) != (spec.n_agents, spec.obs_dim, str(spec.action_space)):
            raise CheckpointError(
                f"checkpoint {path} was trained for n={spec.n_agents}, obs_dim={spec.obs_dim}, "
                f"actions {spec.action_space}; this env has n={got.n_agents}, obs_dim={got.obs_dim}, "
                f"actions {got.action_space}"
            )
    payload["learner_state"] = {**payload["learner_state"], "buffer": None}
    return CheckpointPolicy(learner_from_checkpoint(payload), spec)
