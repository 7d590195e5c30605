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

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from iso_mj.atomic import atomic_write
from iso_mj.experiment.spec import env_spec
from iso_mj.learners.base import EnvSpec, Learner, checkpoint_config, make_learner
from iso_mj.rollout import LearnerPolicy
from iso_mj.safe_load import safe_torch_load

FORMAT = "iso-mj-run-checkpoint"
VERSION = 2  # 2: weights-only (tensors and plain values); 1 was a full pickle

__all__ = ["CheckpointError", "CheckpointPolicy", "load_checkpoint", "load_policy", "open_run", "save_checkpoint"]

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
    config = checkpoint_config(payload["learner"], payload["learner_config"])
    learner = make_learner(payload["learner"], spec, config, seed=payload.get("seed", 0))
    learner.load_state_dict(payload["learner_state"])
    return learner


class CheckpointPolicy(LearnerPolicy):
    """A trained learner as a batch policy of the rollout layer (greedy; sampled with
    ``explore=True``): ``act(obs, masks, state)`` on the (K, N, d) arrays, its GAIN hidden
    state kept per world and zeroed where an episode starts.  Run it with
    ``iso_mj.experiment.evaluation.run_episodes`` (or any loop on iso_mj.rollout).

    ``intent_probs`` holds the last (K, N, |I|) intention distributions, ``last_intent_probs``
    those of world 0 (N, |I|), or None.  ``act_dict`` acts for one world from an observation
    dict, for code that holds dicts rather than a rollout.
    """

    def __init__(self, learner: Learner, spec: EnvSpec, explore: bool = False):
        super().__init__(learner, explore=explore)
        self.spec = spec

    @property
    def last_intent_probs(self) -> np.ndarray | None:
        return None if self.intent_probs is None else self.intent_probs[0]

    def act_dict(self, obs: dict[str, np.ndarray], possible_agents: list[str], new_episode: bool = False) -> dict:
        N, d = self.spec.n_agents, self.spec.obs_dim
        x = np.zeros((1, N, d), np.float32)
        m = np.zeros((1, N), bool)
        for i, a in enumerate(possible_agents):
            if a in obs:
                x[0, i] = np.asarray(obs[a], np.float32).reshape(-1)
                m[0, i] = True
        if new_episode or self.starts is None or len(self.starts) != 1:
            self.start(1)
        actions = self.act(x, m, None)
        return {a: actions[0, i] for i, a in enumerate(possible_agents) if m[0, i]}

    def __call__(self, env) -> dict:
        raise TypeError("a checkpoint policy acts on observations, not on the env: run it through the rollout "
                        "layer (iso_mj.experiment.evaluation.run_episodes) or call policy.act_dict(obs, agents)")


def check_fits(spec: EnvSpec, env, path) -> None:
    """CheckpointError unless `env` has the agents, observations and actions `spec` was trained on."""
    got = env_spec(env)
    if (got.n_agents, got.obs_dim, str(got.action_space)) != (spec.n_agents, spec.obs_dim, str(spec.action_space)):
        raise CheckpointError(
            f"checkpoint {path} was trained for n={spec.n_agents}, obs_dim={spec.obs_dim}, "
            f"actions {spec.action_space}; this env has n={got.n_agents}, obs_dim={got.obs_dim}, "
            f"actions {got.action_space}"
        )


def policy_from_payload(payload: dict[str, Any], explore: bool = False) -> CheckpointPolicy:
    """The policy of a loaded checkpoint (its replay buffer, if any, left out)."""
    state = dict(payload["learner_state"])
    if "buffer" in state:
        state["buffer"] = None
    learner = learner_from_checkpoint({**payload, "learner_state": state})
    return CheckpointPolicy(learner, EnvSpec.from_dict(payload["spec"]), explore=explore)


def load_policy(path: str | os.PathLike, env=None, explore: bool = False,
                payload: dict[str, Any] | None = None) -> CheckpointPolicy:
    """The greedy (or, with `explore`, sampled) policy of a run checkpoint; with `env`, check
    that it fits that env. `payload` is the checkpoint already loaded from `path`, if it is."""
    if payload is None:
        payload = load_checkpoint(path)
    if env is not None:
        check_fits(EnvSpec.from_dict(payload["spec"]), env, path)
    return policy_from_payload(payload, explore)


def open_run(folder: str | os.PathLike) -> tuple[dict[str, Any], Path, Any]:
    """A run folder's saved config (config.json), its checkpoint's path and a fresh env of the
    world and config it trained on, for diagnostics that replay a trained policy.  The env is
    made from the versioned id (navigation_v0), so a world whose version has moved on is
    refused; CheckpointError names a missing file."""
    folder = Path(folder)
    config_path, checkpoint = folder / "config.json", folder / "checkpoint.pt"
    for path in (config_path, checkpoint):
        if not path.is_file():
            raise CheckpointError(f"{path} not found: give a run folder with config.json and checkpoint.pt")
    saved = json.loads(config_path.read_text())
    from iso_mj.worlds import make_env  # only here: loading a checkpoint needs no world

    env_cfg = {k: v for k, v in saved["env"]["config"].items() if k != "seed"}
    return saved, checkpoint, make_env(saved["env"]["name"], **env_cfg)
