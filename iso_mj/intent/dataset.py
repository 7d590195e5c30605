"""Labelled data sets of intentions: collected from an env, saved atomically as one .npz.

Layout of the file (S = steps recorded, n = robots, every array indexed by step first):

| key | shape | what |
|---|---|---|
| obs | (S, n, d_obs) float32 | observations before the step's action (zeros out of play) |
| state | (S, d_state) float32 | env.state() at the same instant |
| actions | (S, n, ...) | the actions taken (zeros out of play) |
| labels | (S, n) int64 | infos[agent]["intent"], index into meta["intents"]; -1 out of play or unlabelled |
| alive | (S, n) bool | robot in play |
| episode | (S,) int64 | episode id |
| step | (S,) int64 | step within the episode |
| positions | (S, n, 2) float32 | infos[agent]["position"] |
| info_<key> | (S, n, ...) | every other numeric per-robot info (velocity, goal, ...) |
| meta | JSON string | world, env id, intents, n_agents, obs_dim, policy, seeds, format version |

Pure numpy: the env is duck-typed (a PettingZoo ParallelEnv with `state()` and `intents`).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from iso_mj.atomic import atomic_write

DATASET_VERSION = 1
# What every labelled data set holds (dtype kind, ndim); state and actions are optional,
# so that hand-made or synthetic intention data sets load too.
CORE = {
    "obs": (np.floating, 3),
    "labels": (np.integer, 2),
    "alive": (np.bool_, 2),
    "episode": (np.integer, 1),
    "step": (np.integer, 1),
    "positions": (np.floating, 3),
}
OPTIONAL = ("state", "actions")


class DatasetError(ValueError):
    """A data set file is missing, unreadable, of another version, or incomplete."""


@dataclass
class LabelledDataset:
    """The arrays of the table above; `state` and `actions` may be None."""

    obs: np.ndarray
    labels: np.ndarray
    alive: np.ndarray
    episode: np.ndarray
    step: np.ndarray
    positions: np.ndarray
    state: np.ndarray | None = None
    actions: np.ndarray | None = None
    infos: dict[str, np.ndarray] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)
    path: str = ""

    @property
    def intents(self) -> list[str]:
        return list(self.meta["intents"])

    def __len__(self) -> int:
        return len(self.step)

    def episodes(self) -> dict[int, np.ndarray]:
        """Episode id -> its row indices, sorted by step."""
        order = np.lexsort((self.step, self.episode))
        cuts = np.flatnonzero(np.diff(self.episode[order])) + 1
        return {int(self.episode[rows[0]]): rows for rows in np.split(order, cuts) if len(rows)}


def collect_dataset(
    env: Any,
    policy: Callable[[Any], dict] | Any,
    episodes: int,
    seed: int,
    policy_name: str = "",
    on_episode: Callable[[int], None] | None = None,
    *,
    num_envs: int = 1,
    threads: int = 1,
) -> LabelledDataset:
    """Run `episodes` episodes (seeds seed, seed + 1, ..., the rollout layer's seeding rule)
    and record every step, in episode order.

    `env`: one env, or a factory ``index -> env`` for `num_envs` worlds in `threads` workers.
    `policy`: a scripted ``policy(env) -> dict`` or a batch policy (a checkpoint's).
    A robot's row is `alive` while it is in play at that instant (as the rollout's masks)."""
    from iso_mj.rollout import Layout, Subscriber, run_episodes  # pure numpy, as this module

    probe = env if hasattr(env, "possible_agents") else env(0)
    layout = Layout.of(probe)
    agents = list(layout.agents)
    n = len(agents)
    obs_dim = probe.observation_space(agents[0]).shape
    keys = ("obs", "state", "actions", "labels", "alive", "episode", "step", "positions")
    done_rows: dict[int, dict[str, list]] = {}

    class Record(Subscriber):
        def __init__(self):
            self.rows: dict[int, dict[str, list]] = {}
            self.infos: dict[int, dict] = {}
            self.t: dict[int, int] = {}

        def on_reset(self, rollout, world, infos) -> None:
            self.rows[world] = {k: [] for k in keys}
            self.rows[world]["infos"] = {}
            self.infos[world], self.t[world] = infos or {}, 0

        def on_step(self, rollout, batch) -> None:
            for k in np.flatnonzero(batch.active):
                rows, infos, alive = self.rows[k], self.infos[k], batch.masks[k]
                labels = np.full(n, -1, dtype=np.int64)
                positions = np.zeros((n, 2), dtype=np.float32)
                for i in np.flatnonzero(alive):
                    info = infos.get(agents[i], {})
                    labels[i] = int(info.get("intent", -1))
                    positions[i] = np.asarray(info["position"])[:2]
                _append_infos(rows["infos"], infos, agents, alive, len(rows["step"]))
                for key, value in (("obs", batch.obs[k].reshape(n, *obs_dim)), ("state", batch.state[k]),
                                   ("actions", batch.actions[k]), ("labels", labels), ("alive", alive.copy()),
                                   ("episode", int(rollout.episode[k])), ("step", self.t[k]),
                                   ("positions", positions)):
                    rows[key].append(value)
                self.t[k] += 1
                self.infos[k] = batch.raw[k][1]

        def on_episode(self, rollout, world, record) -> None:
            done_rows[record["episode"]] = self.rows.pop(world)
            if on_episode is not None:
                on_episode(record["episode"])

    run_episodes(env, policy, episodes, seed, num_envs=num_envs, threads=threads, subscribers=[Record()],
                 keep_infos=True)
    ordered = [done_rows[e] for e in sorted(done_rows)]
    arrays = {k: np.asarray([x for rows in ordered for x in rows[k]]) for k in keys}
    info_keys = [k for k in ordered[0]["infos"] if all(k in rows["infos"] and len(rows["infos"][k]) == len(rows["step"])
                                                       for rows in ordered)]
    infos = {k: np.asarray([x for rows in ordered for x in rows["infos"][k]]) for k in info_keys}
    meta = {
        "version": DATASET_VERSION,
        "world": getattr(probe, "world_name", type(probe).__name__),
        "env": getattr(probe, "name", ""),
        "intents": list(getattr(probe, "intents", ())),
        "n_agents": n,
        "obs_dim": int(np.prod(obs_dim)),
        "policy": policy_name,
        "seeds": [seed, seed + episodes - 1],
        "episodes": episodes,
    }
    return LabelledDataset(**arrays, infos=infos, meta=meta)


def _append_infos(info_rows: dict[str, list], infos: dict, agents: list[str], alive: np.ndarray, row: int) -> None:
    """Stack numeric per-robot infos (not labels or positions, kept apart) into fixed arrays."""
    live_infos = [infos[a] for a, on in zip(agents, alive) if on]
    if not live_infos:
        return
    for key, value in live_infos[0].items():
        if key in ("intent", "position"):
            continue
        value = np.asarray(value)
        if value.dtype.kind not in "biuf":
            continue
        if key not in info_rows:
            if row:  # a key that appears late cannot be aligned; skip it
                continue
            info_rows[key] = []
        frame = np.zeros((len(agents), *value.shape), dtype=np.float32 if value.dtype.kind == "f" else value.dtype)
        for i, agent in enumerate(agents):
            if alive[i]:
                frame[i] = infos[agent][key]
        info_rows[key].append(frame)


def check_writable(path: str | os.PathLike[str]) -> Path:
    """`path` as a Path if a file can be created there; else DatasetError saying why.

    Called before a long collection, so that a bad --out fails at once."""
    path = Path(path)
    if path.is_dir():
        raise DatasetError(f"cannot write {path}: it is a folder; give a file name such as {path / 'labels.npz'}")
    if not path.parent.is_dir():
        raise DatasetError(f"cannot write {path}: folder {path.parent} does not exist")
    if not os.access(path.parent, os.W_OK):
        raise DatasetError(f"cannot write {path}: no write permission in {path.parent}")
    return path


def save_dataset(dataset: LabelledDataset, path: str | os.PathLike[str]) -> Path:
    """Write `dataset` to `path` (.npz) atomically: a temporary file in the same folder,
    flushed to disk, then renamed over `path`. A crash leaves the old file or none."""
    path = check_writable(path)
    arrays = {key: getattr(dataset, key) for key in (*CORE, *OPTIONAL) if getattr(dataset, key) is not None}
    arrays.update({f"info_{k}": v for k, v in dataset.infos.items()})
    arrays["meta"] = np.array(json.dumps(dataset.meta))
    with atomic_write(path) as f:
        np.savez_compressed(f, **arrays)
    return path


def load_dataset(path: str | os.PathLike[str]) -> LabelledDataset:
    """Read and check a data set written by `save_dataset` (or by hand in the same layout).

    Raises DatasetError naming the file and what is wrong: missing keys, a wrong dtype
    or shape, labels outside the intents, another format version."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"no data set at {path}")
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as error:  # zipfile/np errors: the message names the file
        raise DatasetError(f"{path} is not a readable iso-mj data set (.npz): {error}") from None
    missing = [k for k in (*CORE, "meta") if k not in arrays]
    if missing:
        raise DatasetError(f"{path}: missing keys {missing} (has {sorted(arrays)})")
    try:
        meta = json.loads(str(arrays.pop("meta")))
    except json.JSONDecodeError as error:
        raise DatasetError(f"{path}: meta is not a JSON string: {error}") from None
    if not isinstance(meta, dict) or not isinstance(meta.get("intents"), list) or not meta["intents"]:
        raise DatasetError(f"{path}: meta must be a JSON object with a non-empty 'intents' list")
    if meta.get("version", DATASET_VERSION) != DATASET_VERSION:
        raise DatasetError(f"{path} has data set version {meta.get('version')}; this iso-mj reads version {DATASET_VERSION}")
    for key, (kind, ndim) in CORE.items():
        a = arrays[key]
        if not np.issubdtype(a.dtype, kind) or a.ndim != ndim:
            raise DatasetError(f"{path}: {key} must be {kind.__name__} with {ndim} dims, got {a.dtype} {a.shape}")
    S, n, _ = arrays["obs"].shape
    if S == 0:
        raise DatasetError(f"{path}: empty data set")
    for key, shape in {"labels": (S, n), "alive": (S, n), "episode": (S,), "step": (S,), "positions": (S, n, 2)}.items():
        if arrays[key].shape != shape:
            raise DatasetError(f"{path}: {key} has shape {arrays[key].shape}, expected {shape} (obs is {arrays['obs'].shape})")
    labels, n_intents = arrays["labels"], len(meta["intents"])
    if labels.min() < -1 or labels.max() >= n_intents:
        raise DatasetError(f"{path}: labels must be in [-1, {n_intents - 1}] for {n_intents} intents, got [{labels.min()}, {labels.max()}]")
    for key in ("obs", "positions", "state", "actions"):  # NaN or inf would poison every model trained on it
        a = arrays.get(key)
        if a is not None and np.issubdtype(a.dtype, np.floating) and not np.isfinite(a).all():
            bad = int((~np.isfinite(a)).sum())
            raise DatasetError(f"{path}: {key} holds {bad} values that are not finite (NaN or inf) of {a.size}; "
                               "the data set is damaged: collect it again with `iso-mj labels collect`")
    infos = {k[len("info_"):]: arrays.pop(k) for k in list(arrays) if k.startswith("info_")}
    return LabelledDataset(
        obs=arrays["obs"].astype(np.float32, copy=False),
        labels=labels.astype(np.int64, copy=False),
        alive=arrays["alive"],
        episode=arrays["episode"].astype(np.int64, copy=False),
        step=arrays["step"].astype(np.int64, copy=False),
        positions=arrays["positions"].astype(np.float32, copy=False),
        state=arrays.get("state"),
        actions=arrays.get("actions"),
        infos=infos,
        meta=meta,
        path=str(path),
    )
