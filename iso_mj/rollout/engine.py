"""`Rollout`: K worlds stepped together as batched (K, N, ...) arrays.

    rollout = Rollout(lambda i: make_env("navigation", n_agents=4), num_envs=8, threads=2)
    rollout.reset([(seed, 0) for seed in seeds])          # every world: (seed, episode)
    while ...:
        actions = policy(rollout.obs, rollout.masks)       # one batched call, (K, N) or (K, N, a)
        batch = rollout.step(actions)                      # a StepBatch; finished worlds are
                                                           # reset from `rollout.seeder`
    rollout.close()

Worlds are split into T contiguous chunks.  T = 1 steps them in this process; T > 1 steps
chunk 0 in this process and each other chunk in a worker process of its own (see the
package docstring for why processes, not threads), which owns its worlds and answers over
a pipe with the chunk's packed arrays; this process steps its chunk while they step theirs.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
import traceback
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, NamedTuple, Sequence

import numpy as np

from iso_mj.rollout.packing import Layout, WorldSlot

__all__ = ["EpisodeList", "Rollout", "RolloutError", "StepBatch", "Subscriber", "WorldSeeds"]

EnvFactory = Callable[[int], Any]
BACKENDS = ("serial", "threads", "processes")


class RolloutError(RuntimeError):
    """A world failed inside a worker (the message carries the worker's traceback)."""


class StepBatch(NamedTuple):
    """One step of K worlds.  Rows of worlds that were idle (`active` False) are zeros."""

    obs: np.ndarray  # (K, N, d) float32 at t, zeros where ~masks
    state: np.ndarray  # (K, S) float32 at t
    masks: np.ndarray  # (K, N) bool: in play at t
    labels: np.ndarray  # (K, N) int64 at t (-1 none)
    actions: np.ndarray  # (K, N) int64 or (K, N, a): what was sent
    rewards: np.ndarray  # (K, N) float32
    terminated: np.ndarray  # (K, N) bool
    truncated: np.ndarray  # (K,) bool: cut (time limit, max_episode_steps) with agents in play
    done: np.ndarray  # (K,) bool: the episode ended at this step
    next_obs: np.ndarray  # (K, N, d) the step's observations (terminal ones included)
    next_state: np.ndarray  # (K, S)
    next_masks: np.ndarray  # (K, N) masks & ~terminated
    active: np.ndarray  # (K,) bool: worlds stepped
    failed: np.ndarray  # (K,) bool: the physics failed (the episode was cut; next rows = rows at t)
    records: dict  # world -> episode record of the episodes that ended
    raw: list | None  # per world (reward dict, infos dict) when keep_infos, else None


class Subscriber:
    """Fed by the rollout: override what you need.  `on_step` sees the worlds right after the
    step (before finished ones are reset); `on_episode` then `on_reset` follow for each world
    that finished and starts again."""

    def on_reset(self, rollout: "Rollout", world: int, infos: dict | None) -> None: ...
    def on_step(self, rollout: "Rollout", batch: StepBatch) -> None: ...
    def on_episode(self, rollout: "Rollout", world: int, record: dict) -> None: ...


class WorldSeeds:
    """Training seeds: world k's episodes take seeds from its own generator (spawned from the
    run seed), episode 0 of each seed under the seeding rule."""

    def __init__(self, rngs: Sequence[np.random.Generator]):
        self.rngs = list(rngs)

    def __call__(self, world: int) -> tuple[int, int] | None:
        return int(self.rngs[world].integers(0, 2**31 - 1)), 0


class EpisodeList:
    """Episodes 0 .. E-1 of `seed`, handed out in order to whichever world is free; or, with
    `seeds`, episode e is episode 0 of seeds[e] (the runner's evaluation seeds)."""

    def __init__(self, seed: int = 0, episodes: int | None = None, seeds: Sequence[int] | None = None):
        self.seed, self.seeds, self.next = int(seed), None if seeds is None else [int(s) for s in seeds], 0
        self.episodes = len(self.seeds) if self.seeds is not None else int(episodes)

    def __call__(self, world: int) -> tuple[int, int, int] | None:
        if self.next >= self.episodes:
            return None
        e = self.next
        self.next += 1
        return (self.seed, e, e) if self.seeds is None else (self.seeds[e], 0, e)


class _Chunk:
    """A contiguous set of worlds and their arrays; stepped in this process or in a worker."""

    def __init__(self, envs: list, layout: Layout, max_len, env_policy, keep_infos: bool):
        self.slots = [WorldSlot(e, layout, max_len, env_policy, keep_infos) for e in envs]
        k, N, d, S = len(envs), layout.n, layout.obs_dim, layout.state_dim
        self.obs = np.zeros((k, N, d), np.float32)
        self.masks = np.zeros((k, N), bool)
        self.labels = np.full((k, N), -1, np.int64)
        self.state = np.zeros((k, S), np.float32)
        self.act_shape = (k, N, *layout.action_shape)
        self.act_dtype = layout.action_dtype

    def reset(self, jobs: list[tuple[int, int, int]]) -> tuple:
        infos = {}
        for j, seed, episode in jobs:
            info = self.slots[j].reset(seed, episode, self.obs[j], self.masks[j], self.labels[j], self.state[j])
            if info is not None:
                infos[j] = info
        return self.obs, self.masks, self.labels, self.state, infos

    def step(self, actions: np.ndarray | None, active: np.ndarray) -> tuple:
        k = len(self.slots)
        out_actions = np.zeros(self.act_shape, self.act_dtype) if actions is None else actions
        next_obs = np.zeros_like(self.obs)
        rewards = np.zeros(self.masks.shape, np.float64)
        terminated = np.zeros(self.masks.shape, bool)
        next_state = np.zeros_like(self.state)
        truncated = np.zeros(k, bool)
        done = np.zeros(k, bool)
        failed = np.zeros(k, bool)
        records, raw = {}, {}
        for j, slot in enumerate(self.slots):
            if not active[j]:  # an idle world: nothing in play
                self.masks[j], self.labels[j] = False, -1
                continue
            tr, dn, rec, rw = slot.step(None if actions is None else actions[j], out_actions[j], next_obs[j],
                                        rewards[j], terminated[j], next_state[j], self.masks[j], self.labels[j])
            truncated[j], done[j] = tr, dn
            if rec is not None:
                records[j] = rec
                if "physics_error" in rec:  # no step happened: the next rows are the last ones
                    next_obs[j], next_state[j], failed[j] = self.obs[j], self.state[j], True
            if rw is not None:
                raw[j] = rw
        env_seconds = sum(slot.env_seconds for slot in self.slots)
        for slot in self.slots:
            slot.env_seconds = 0.0
        # the next instant: zeros for agents out of play
        self.obs = next_obs * self.masks[..., None]
        self.state = next_state.copy()
        return (out_actions, rewards.astype(np.float32), terminated, truncated, done, next_obs, next_state,
                self.obs, self.masks, self.labels, failed, records, raw, env_seconds)


# --------------------------------------------------------------------------- worker processes


def _worker(conn, factory: EnvFactory, indices: list[int], layout: Layout, max_len, env_policy, keep_infos) -> None:
    try:
        chunk = _Chunk([factory(i) for i in indices], layout, max_len, env_policy, keep_infos)
        conn.send(("ok", None))
    except BaseException:
        conn.send(("error", traceback.format_exc()))
        return
    while True:
        try:
            cmd, payload = conn.recv()
        except EOFError:
            return
        if cmd == "close":
            return
        try:
            if cmd == "step":
                out = chunk.step(*payload)
            elif cmd == "reset":
                out = chunk.reset(*payload)
            elif cmd == "call":  # run a function on every env of the chunk (tests, inspection)
                out = [payload(slot.env) for slot in chunk.slots]
            else:
                raise ValueError(f"unknown command {cmd!r}")
            conn.send(("ok", out))
        except BaseException:
            conn.send(("error", traceback.format_exc()))


class _Remote:
    """The parent's end of one worker."""

    def __init__(self, ctx, factory, indices, layout, max_len, env_policy, keep_infos):
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker, args=(child, factory, indices, layout, max_len, env_policy, keep_infos),
                                daemon=True)
        self.proc.start()
        child.close()
        self.indices = indices

    def send(self, cmd: str, payload: Any) -> None:
        self.conn.send((cmd, payload))

    def recv(self):
        try:
            status, out = self.conn.recv()
        except EOFError:
            raise RolloutError(f"rollout worker for worlds {self.indices} died (exit code {self.proc.exitcode})") from None
        if status != "ok":
            raise RolloutError(f"rollout worker for worlds {self.indices} failed:\n{out}")
        return out

    def close(self) -> None:
        try:
            self.conn.send(("close", None))
        except (BrokenPipeError, OSError):
            pass
        self.proc.join(timeout=5)
        if self.proc.is_alive():
            self.proc.terminate()
        self.conn.close()


# --------------------------------------------------------------------------- the engine


def _split_worlds(K: int, T: int, main_share: float = 1.0) -> list[tuple[int, int]]:
    """T contiguous (start, stop) chunks of K worlds: chunk 0 gets `main_share` of an even share
    (at least one world), the others split the rest evenly."""
    first = K if T == 1 else min(K - (T - 1), max(1, int(round(K / T * main_share))))
    rest = np.linspace(first, K, T).round().astype(int)
    edges = [0, *rest.tolist()]
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]


@dataclass
class _Stats:
    steps: int = 0  # env steps (one step of one world each)
    seconds: float = 0.0  # wall time inside step (worlds, packing, transfers, scripted policies; not a batch policy)
    env_seconds: float = 0.0  # time inside env.step, summed over worlds (and so over workers)
    episodes: int = 0


class Rollout:
    """K worlds as batched arrays; see the module docstring.

    `worlds`: a factory ``index -> env`` (with `num_envs`; indices `first_index` ...) or a list
    of env objects (stepped in this process).  `env_policy`: a scripted ``policy(env) -> dict``
    run inside each world's process when `step()` gets no actions.  `seeder(world)` gives the
    (seed, episode) of the next episode of a world that finished, or None to leave it idle.
    `backend`: serial (T = 1), processes (default for T > 1) or threads (kept to measure).
    `main_share`: with processes, this process's chunk holds `main_share` of an even share of
    the worlds (at least one), the workers the rest: the runner gives 0.5, since this process
    also runs the learner between steps.
    """

    def __init__(
        self,
        worlds: EnvFactory | Sequence[Any],
        num_envs: int | None = None,
        threads: int = 1,
        *,
        first_index: int = 0,
        env_policy: Callable[[Any], dict] | None = None,
        seeder: Callable[[int], tuple[int, int] | None] | None = None,
        subscribers: Iterable[Subscriber] = (),
        max_episode_steps: int | None = None,
        keep_infos: bool = False,
        use_state: bool | None = None,
        layout: Layout | None = None,
        backend: str | None = None,
        main_share: float = 1.0,
    ):
        if callable(worlds) and not isinstance(worlds, (list, tuple)):
            if num_envs is None:
                raise ValueError("Rollout(factory) needs num_envs")
            factory, envs = worlds, None
        else:
            envs = list(worlds)
            factory = None
            if num_envs is not None and num_envs != len(envs):
                raise ValueError(f"num_envs={num_envs} but {len(envs)} envs given")
            num_envs = len(envs)
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        if threads < 1:
            raise ValueError(f"threads must be >= 1, got {threads}")
        threads = min(threads, num_envs)
        backend = backend or ("serial" if threads == 1 else "processes")
        if backend not in BACKENDS:
            raise ValueError(f"unknown rollout backend {backend!r}; known: {', '.join(BACKENDS)}")
        if backend == "processes" and envs is not None:
            backend = "threads" if threads > 1 else "serial"  # env objects live here
        if backend == "serial":
            threads = 1
        self.K, self.T, self.backend = num_envs, threads, backend
        self.seeder = seeder
        self.subscribers = list(subscribers)
        self.keep_infos = keep_infos
        probe = envs[0] if envs is not None else None
        if layout is None:
            probe = probe if probe is not None else factory(first_index)
            layout = Layout.of(probe, use_state)
        self.layout = layout
        self.bounds = _split_worlds(num_envs, threads, main_share if backend == "processes" else 1.0)
        self._remotes: list[_Remote] = []
        self._chunks: list[_Chunk] = []
        self._pool = None
        if backend == "processes":
            # T - 1 worker processes own chunks 1 .. T-1; this process steps chunk 0 meanwhile,
            # so that T processes share T cores (the main one does not sit idle in recv)
            ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
            self._remotes = [_Remote(ctx, factory, list(range(first_index + a, first_index + b)), layout,
                                     max_episode_steps, env_policy, keep_infos) for a, b in self.bounds[1:]]
            a, b = self.bounds[0]
            local = [probe if (i == 0 and probe is not None) else factory(first_index + i) for i in range(a, b)]
            self._chunks = [_Chunk(local, layout, max_episode_steps, env_policy, keep_infos)]
            for r in self._remotes:
                r.recv()
            self._parts = [self._chunks[0], *self._remotes]
            self.envs = None
        else:
            if envs is None:
                envs = [probe if (i == 0 and probe is not None) else factory(first_index + i) for i in range(num_envs)]
            self.envs = envs
            self._chunks = [_Chunk(envs[a:b], layout, max_episode_steps, env_policy, keep_infos) for a, b in self.bounds]
            self._parts = list(self._chunks)
            if backend == "threads":
                self._pool = ThreadPoolExecutor(max_workers=threads)
        N, d, S = layout.n, layout.obs_dim, layout.state_dim
        self.obs = np.zeros((num_envs, N, d), np.float32)
        self.masks = np.zeros((num_envs, N), bool)
        self.labels = np.full((num_envs, N), -1, np.int64)
        self.state = np.zeros((num_envs, S), np.float32)
        self.active = np.zeros(num_envs, bool)
        self.episode = np.full(num_envs, -1, np.int64)  # the episode index each world runs
        self.seed = np.zeros(num_envs, np.int64)
        self.starts = np.zeros(num_envs, bool)  # worlds whose episode started since the last step
        self.stats = _Stats()
        self._closed = False

    # ------------------------------------------------------------------ plumbing

    def _split(self, x: np.ndarray) -> list[np.ndarray]:
        return [x[a:b] for a, b in self.bounds]

    def _map(self, method: str, calls: list[tuple[int, tuple]]) -> list:
        """`method(*args)` on the parts named in `calls` [(part, args)]: remote ones first (they
        work while this process does its own part), then this process's, then the answers."""
        if self._pool is not None:
            return list(self._pool.map(lambda ia: getattr(self._parts[ia[0]], method)(*ia[1]), calls))
        out: dict[int, Any] = {}
        for i, args in calls:
            if isinstance(self._parts[i], _Remote):
                self._parts[i].send(method, args)
        try:
            for i, args in calls:
                if not isinstance(self._parts[i], _Remote):
                    out[i] = getattr(self._parts[i], method)(*args)
        except BaseException:
            for i, _ in calls:  # take the workers' answers, so that the pipes stay in step
                if isinstance(self._parts[i], _Remote):
                    try:
                        self._parts[i].recv()
                    except RolloutError:
                        pass
            raise
        for i, _ in calls:
            if i not in out:
                out[i] = self._parts[i].recv()
        return [out[i] for i, _ in calls]

    def call(self, fn: Callable[[Any], Any]) -> list:
        """`fn(env)` for every world, wherever it lives (fn must be picklable for workers)."""
        if self.envs is not None:
            return [fn(e) for e in self.envs]
        for r in self._remotes:
            r.send("call", fn)
        return [fn(slot.env) for slot in self._chunks[0].slots] + [x for r in self._remotes for x in r.recv()]

    # ------------------------------------------------------------------ episodes

    def reset(self, jobs: Sequence[tuple | None] | dict[int, tuple | None]) -> None:
        """Start episodes: `jobs[k]` = (seed, episode[, episode id]) for world k (the seeding
        rule: reset(seed + episode)), None to leave it idle.  A dict resets only the worlds it
        names."""
        items = jobs.items() if isinstance(jobs, dict) else enumerate(jobs)
        per_chunk: list[list] = [[] for _ in self.bounds]
        touched = []
        for k, job in items:
            c = next(i for i, (a, b) in enumerate(self.bounds) if a <= k < b)
            if job is None:
                self.active[k] = False
                self.masks[k] = False
                self.obs[k] = 0.0
                self.labels[k] = -1
                self.state[k] = 0.0
                continue
            seed, episode = job[0], job[1]
            per_chunk[c].append((k - self.bounds[c][0], int(seed), int(episode)))
            self.active[k], self.seed[k], self.starts[k] = True, seed, True
            self.episode[k] = job[2] if len(job) > 2 else episode
            touched.append(k)
        calls = [(i, jobs_c) for i, jobs_c in enumerate(per_chunk) if jobs_c]
        if not calls:
            return
        results = list(zip([i for i, _ in calls], self._map("reset", [(i, (jobs_c,)) for i, jobs_c in calls])))
        infos_all = {}
        for i, (obs, masks, labels, state, infos) in results:
            a = self.bounds[i][0]
            for j, _, _ in per_chunk[i]:
                self.obs[a + j], self.masks[a + j], self.labels[a + j], self.state[a + j] = obs[j], masks[j], labels[j], state[j]
            infos_all.update({a + j: v for j, v in infos.items()})
        for k in touched:
            for s in self.subscribers:
                s.on_reset(self, k, infos_all.get(k))

    def start(self) -> None:
        """Every world starts its first episode from the seeder."""
        if self.seeder is None:
            raise ValueError("Rollout.start() needs a seeder")
        self.reset([self.seeder(k) for k in range(self.K)])

    def step(self, actions: np.ndarray | None = None) -> StepBatch:
        """Step every active world: `actions` (K, N, ...) in env units, or None for the env
        policy.  Finished worlds are reset from the seeder (or go idle) before it returns."""
        if not self.active.any():
            raise RuntimeError("Rollout.step(): no world is active (reset first)")
        t0 = time.perf_counter()
        obs, state, masks, labels, active = self.obs, self.state, self.masks, self.labels, self.active.copy()
        if actions is not None:
            actions = np.asarray(actions)
            if actions.shape[:2] != masks.shape:
                raise ValueError(f"actions must be (K, N, ...) = {masks.shape + self.layout.action_shape}, got {actions.shape}")
        acts = [None] * len(self.bounds) if actions is None else self._split(actions)
        outs = self._map("step", [(i, (a, active[lo:hi])) for i, (a, (lo, hi)) in enumerate(zip(acts, self.bounds))])
        if len(outs) == 1:
            (out_actions, rewards, terminated, truncated, done, next_obs, next_state, obs_n, masks_n, labels_n,
             failed, records, raw, env_s) = outs[0]
            records = dict(records)
            raw_all = raw
        else:
            cat = [np.concatenate([o[i] for o in outs]) for i in range(11)]
            (out_actions, rewards, terminated, truncated, done, next_obs, next_state, obs_n, masks_n, labels_n,
             failed) = cat
            records, raw_all = {}, {}
            for (a, _), o in zip(self.bounds, outs):
                records.update({a + j: r for j, r in o[11].items()})
                raw_all.update({a + j: r for j, r in o[12].items()})
            env_s = sum(o[13] for o in outs)
        # copies where a reset would otherwise write into this batch's arrays (next_state) or
        # where a chunk in this process overwrites in place (masks, labels); obs_n is new
        self.obs, self.state = obs_n, next_state.copy()
        if len(outs) == 1 and not self._remotes:
            masks_n, labels_n = masks_n.copy(), labels_n.copy()
        self.masks, self.labels = masks_n, labels_n
        self.stats.steps += int(active.sum())
        self.stats.env_seconds += env_s
        self.starts = np.zeros(self.K, bool)
        batch = StepBatch(obs, state, masks, labels, out_actions, rewards, terminated, truncated, done, next_obs,
                          next_state, masks & ~terminated, active, failed, records,
                          [raw_all.get(k) for k in range(self.K)] if self.keep_infos else None)
        self.stats.seconds += time.perf_counter() - t0
        for s in self.subscribers:
            s.on_step(self, batch)
        if records:
            for k, rec in records.items():
                rec.update(world=k, episode=int(self.episode[k]), seed=int(self.seed[k]))
                self.stats.episodes += 1
                for s in self.subscribers:
                    s.on_episode(self, k, rec)
            nxt = {k: (self.seeder(k) if self.seeder is not None else None) for k in sorted(records)}
            t1 = time.perf_counter()
            self.reset(nxt)
            self.stats.seconds += time.perf_counter() - t1
        return batch

    # ------------------------------------------------------------------ lifetime

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for r in self._remotes:
            r.close()
        if self._pool is not None:
            self._pool.shutdown(wait=True)

    def __enter__(self) -> "Rollout":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass
