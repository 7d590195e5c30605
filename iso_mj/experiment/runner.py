"""One rollout/training loop for every learner over any PettingZoo ParallelEnv.

The runner knows no world: it gets ``env_factory(index) -> ParallelEnv`` (indices 0..K-1
train, K evaluates) and a learner name.  Per step it

1. turns the K worlds' dicts into fixed-size arrays (B = K worlds, N = len(possible_agents)
   slots; an agent out of play keeps its slot with zero observation and mask False),
2. asks the learner for actions (``act``), steps the K worlds (a thread pool when K > 1:
   MuJoCo releases the GIL in mj_step), hands the batch of transitions to ``observe`` and
   calls ``update``,
3. resets finished worlds with the next seed of that world's generator (per-world seeds
   come from the run seed through ``numpy.random.SeedSequence.spawn``),
4. every ``eval_every`` env steps runs ``eval_episodes`` greedy episodes on a separate env
   with a fixed set of evaluation seeds (also from the run seed, disjoint stream), writes
   one line of ``metrics.jsonl`` and a checkpoint.

Exact resume.  An env's mid-episode state cannot be saved for an arbitrary ParallelEnv,
so at every checkpoint the training worlds start new episodes (the interrupted episodes
are simply not counted; their stored transitions stay valid since non-terminal steps
bootstrap either way).  The uninterrupted run does the same, so ``--resume`` from the
last checkpoint reproduces the uninterrupted curve.

Events go to subscribers (``Callback``): on_start, on_train_step, on_episode, on_eval,
on_end.  ``RichProgress`` is the progress bar.  An env step counts one step of one world.
"""

from __future__ import annotations

import json
import math
import os
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, Callable, Sequence

import gymnasium
import numpy as np
import torch
import yaml
from pydantic import Field

from iso_mj.config import ConfigError, _Strict
from iso_mj.experiment.checkpoints import CheckpointError, load_checkpoint, save_checkpoint
from iso_mj.experiment.metrics import (
    IntentAccuracy,
    average_cumulative_reward,
    convergence_speed,
    cooperation_efficiency,
    independent_result_path,
    load_independent_return,
    task_success_rate,
)
from iso_mj.learners.base import EnvSpec, Learner, NonFiniteLossError, Transition, learner_config, make_learner

__all__ = ["Callback", "RichProgress", "RunConfig", "RunError", "Runner", "env_spec", "train"]

EnvFactory = Callable[[int], Any]  # index -> pettingzoo.ParallelEnv

SUMMARY_KEYS = ("tsr", "acr", "ce", "cs", "intent_accuracy", "env_steps", "env_steps_per_s", "checkpoint")


class RunError(RuntimeError):
    """The run had to stop (a non-finite loss, a config that does not match a checkpoint)."""


class RunConfig(_Strict):
    """How long and how to run; the learner's own settings live in its config."""

    steps: int = Field(..., ge=1, description="Env steps to train (one step of one world each).")
    seed: int = Field(0, ge=0, description="Run seed: learner init, per-world and evaluation seeds.")
    num_envs: int = Field(default_factory=lambda: os.cpu_count() or 1, ge=1, le=1024, description="Worlds stepped together.")
    eval_every: int = Field(10_000, ge=1, description="Env steps between evaluations (and checkpoints).")
    eval_episodes: int = Field(10, ge=1, description="Greedy episodes per evaluation, on fixed evaluation seeds.")
    torch_threads: int = Field(1, ge=1, le=256, description=(
        "torch.set_num_threads for the run (process-wide). 1 by default: small nets on a busy CPU are "
        "much faster single-threaded (measured: 7 ms vs 390 ms per tiny update on 2 loaded cores)."))
    max_episode_steps: int | None = Field(None, ge=1, description="Cut episodes after this many steps (None: the env's own limit).")


def env_spec(env) -> EnvSpec:
    """The EnvSpec of a ParallelEnv (all agents must share one observation and action space)."""
    agents = list(env.possible_agents)
    if not agents:
        raise ConfigError("env has no possible_agents")
    act, ob = env.action_space(agents[0]), env.observation_space(agents[0])
    for a in agents[1:]:
        if env.action_space(a) != act or env.observation_space(a).shape != ob.shape:
            raise ConfigError(f"agents must share one action and observation space; {a!r} differs from {agents[0]!r}")
    if not isinstance(act, (gymnasium.spaces.Discrete, gymnasium.spaces.Box)):
        raise ConfigError(f"unsupported action space {act}: the runner handles Discrete and Box")
    obs_dim = int(np.prod(ob.shape))
    state_dim = _state_dim(env, len(agents), obs_dim)
    intents = tuple(getattr(env, "intents", ()) or ())
    return EnvSpec(len(agents), obs_dim, state_dim, act, len(intents), intents)


def _has_state(env) -> bool:
    try:
        env.reset(seed=0)
        env.state()
        return True
    except NotImplementedError:
        return False


def _state_dim(env, n: int, obs_dim: int) -> int:
    space = getattr(env, "state_space", None)
    if space is not None and getattr(space, "shape", None):
        return int(np.prod(space.shape))
    if _has_state(env):
        return int(np.asarray(env.state()).size)
    return n * obs_dim  # fallback: the concatenated observations


class Callback:
    """A subscriber to the runner's events; override what you need."""

    def on_start(self, info: dict) -> None: ...
    def on_train_step(self, info: dict) -> None: ...
    def on_episode(self, record: dict) -> None: ...
    def on_eval(self, record: dict) -> None: ...
    def on_end(self, summary: dict) -> None: ...


class _Slots:
    """One world seen as fixed-size arrays."""

    def __init__(self, env, spec: EnvSpec, use_state: bool):
        self.env, self.spec, self.use_state = env, spec, use_state
        self.agents = list(env.possible_agents)
        self.index = {a: i for i, a in enumerate(self.agents)}
        N, d = spec.n_agents, spec.obs_dim
        self.obs = np.zeros((N, d), np.float32)
        self.mask = np.zeros(N, bool)
        self.labels = np.full(N, -1, np.int64)
        self.state = np.zeros(spec.state_dim, np.float32)
        self.ep_return = 0.0
        self.ep_len = 0

    def _fill(self, obs: dict, infos: dict) -> tuple[np.ndarray, np.ndarray]:
        N, d = self.spec.n_agents, self.spec.obs_dim
        x = np.zeros((N, d), np.float32)
        labels = np.full(N, -1, np.int64)
        for a, o in obs.items():
            i = self.index[a]
            x[i] = np.asarray(o, np.float32).reshape(-1)
            lab = (infos.get(a) or {}).get("intent", -1)
            labels[i] = -1 if lab is None else int(lab)
        return x, labels

    def _state(self, x: np.ndarray) -> np.ndarray:
        if self.use_state:
            return np.asarray(self.env.state(), np.float32).reshape(-1)
        return x.reshape(-1).copy()

    def reset(self, seed: int) -> None:
        obs, infos = self.env.reset(seed=int(seed))
        self.obs, self.labels = self._fill(obs, infos or {})
        self.mask = np.zeros(self.spec.n_agents, bool)
        for a in self.env.agents:
            self.mask[self.index[a]] = True
        self.state = self._state(self.obs)
        self.ep_return, self.ep_len = 0.0, 0

    def step(self, actions: np.ndarray, max_len: int | None) -> dict:
        live = [a for a in self.env.agents]
        act = {a: actions[self.index[a]] for a in live}
        obs, rew, term, trunc, infos = self.env.step(act)
        N = self.spec.n_agents
        next_obs, next_labels = self._fill(obs, infos or {})
        rewards = np.zeros(N, np.float32)
        terminated = np.zeros(N, bool)
        for a in live:
            i = self.index[a]
            rewards[i] = float(rew.get(a, 0.0))
            terminated[i] = bool(term.get(a, False))
        self.ep_return += float(rewards.sum())
        self.ep_len += 1
        truncated = any(bool(trunc.get(a, False)) for a in live)
        done = not self.env.agents or (max_len is not None and self.ep_len >= max_len)
        truncated = truncated or (done and not terminated[self.mask].all())
        next_state = self._state(next_obs)
        out = {"next_obs": next_obs, "rewards": rewards, "terminated": terminated, "truncated": truncated,
               "next_state": next_state, "done": done}
        # the world's current arrays for the next act
        new_mask = np.zeros(N, bool)
        for a in self.env.agents:
            new_mask[self.index[a]] = True
        self.mask = new_mask
        self.obs = next_obs * new_mask[:, None]
        self.labels = np.where(new_mask, next_labels, -1)
        self.state = next_state
        return out

    def episode_record(self) -> dict:
        stats = getattr(self.env, "episode_stats", None) or {}
        success = stats.get("success")
        return {"return": self.ep_return, "length": self.ep_len,
                "success": None if success is None else float(success)}


class Runner:
    """Train `learner` on worlds from `env_factory`; results in `out` (see the module docstring)."""

    def __init__(
        self,
        env_factory: EnvFactory,
        learner: str,
        run: RunConfig | dict,
        learner_cfg: dict | None = None,
        out: str | os.PathLike | None = None,
        callbacks: Sequence[Callback] = (),
        resume: bool = False,
        meta: dict | None = None,
    ):
        self.run_cfg = run if isinstance(run, RunConfig) else _validate_run(run)
        self.learner_name = learner
        self.learner_cfg = learner_config(learner, learner_cfg)
        self.out = Path(out) if out is not None else None
        self.callbacks = list(callbacks)
        self.meta = dict(meta or {})  # e.g. {"world": "navigation", "n_agents": 4} for CE
        torch.set_num_threads(self.run_cfg.torch_threads)
        K = self.run_cfg.num_envs
        self.envs = [env_factory(i) for i in range(K)]
        self.eval_env = env_factory(K)
        self.spec = env_spec(self.envs[0])
        self.use_state = _has_state(self.envs[0]) if not getattr(self.envs[0], "state_space", None) else True
        self.learner: Learner = make_learner(learner, self.spec, self.learner_cfg, seed=self.run_cfg.seed)
        self.worlds = [_Slots(e, self.spec, self.use_state) for e in self.envs]
        self.eval_world = _Slots(self.eval_env, self.spec, self.use_state)
        ss = np.random.SeedSequence(self.run_cfg.seed)
        world_ss, eval_ss = ss.spawn(2)
        self.seed_rngs = [np.random.default_rng(s) for s in world_ss.spawn(K)]
        self.eval_seeds = np.random.default_rng(eval_ss).integers(0, 2**31 - 1, size=self.run_cfg.eval_episodes)
        self.pool = ThreadPoolExecutor(max_workers=K) if K > 1 else None
        self.counters = {"env_steps": 0, "episodes": 0, "updates": 0, "evals": 0, "train_seconds": 0.0,
                         "curve_episodes": [], "curve_tsr": [], "last_eval": None, "last_eval_step": None,
                         "checkpoint_step": None}
        self.last_metrics: dict[str, float] = {}
        self.recent_returns: list[float] = []
        self.resume = resume
        self.checkpoint_path = self.out / "checkpoint.pt" if self.out is not None else None

    # ------------------------------------------------------------------ bookkeeping

    def _emit(self, event: str, payload: dict) -> None:
        for cb in self.callbacks:
            getattr(cb, event)(payload)

    def resolved_config(self) -> dict:
        return {"learner": self.learner_name, "learner_config": self.learner_cfg.model_dump(mode="json"),
                "run": self.run_cfg.model_dump(mode="json"), "spec": self.spec.to_dict(), "meta": self.meta}

    def _payload(self) -> dict:
        return {
            "learner": self.learner_name,
            "learner_config": self.learner_cfg.model_dump(mode="json"),
            "spec": self.spec.to_dict(),
            "seed": self.run_cfg.seed,
            "learner_state": self.learner.state_dict(),
            "torch_rng": torch.get_rng_state(),
            "seed_rngs": [r.bit_generator.state for r in self.seed_rngs],
            "runner": dict(self.counters),
            "resolved_config": self.resolved_config(),
        }

    def _checkpoint(self) -> None:
        if self.checkpoint_path is None:
            return
        self.counters["checkpoint_step"] = self.counters["env_steps"]
        save_checkpoint(self.checkpoint_path, self._payload())

    def _restore(self) -> None:
        if self.checkpoint_path is None:
            raise CheckpointError("--resume needs an output folder")
        payload = load_checkpoint(self.checkpoint_path)
        mine = self.resolved_config()
        theirs = payload.get("resolved_config", {})
        for key in ("learner", "learner_config", "spec"):
            if theirs.get(key) != mine[key]:
                raise RunError(f"cannot resume {self.checkpoint_path}: its {key} differs from this run's")
        for key in ("seed", "num_envs", "eval_every", "eval_episodes", "max_episode_steps"):
            if theirs.get("run", {}).get(key) != mine["run"][key]:
                raise RunError(f"cannot resume {self.checkpoint_path}: run {key} was {theirs.get('run', {}).get(key)!r}, now {mine['run'][key]!r}")
        self.learner.load_state_dict(payload["learner_state"])
        torch.set_rng_state(payload["torch_rng"])
        for r, st in zip(self.seed_rngs, payload["seed_rngs"]):
            r.bit_generator.state = st
        self.counters = dict(payload["runner"])
        # metrics.jsonl: keep the lines of the evaluations the checkpoint knows of
        mpath = self.out / "metrics.jsonl"
        lines = mpath.read_text().splitlines()[: self.counters["evals"]] if mpath.exists() else []
        mpath.write_text("".join(line + "\n" for line in lines))

    # ------------------------------------------------------------------ stepping

    def _reset_all(self) -> None:
        for w, rng in zip(self.worlds, self.seed_rngs):
            w.reset(int(rng.integers(0, 2**31 - 1)))
        self.carry = self.learner.initial_carry(len(self.worlds))
        self.starts = np.ones(len(self.worlds), bool)

    def _step_worlds(self, actions: np.ndarray) -> list[dict]:
        max_len = self.run_cfg.max_episode_steps
        if self.pool is None:
            return [w.step(actions[k], max_len) for k, w in enumerate(self.worlds)]
        return list(self.pool.map(lambda k: self.worlds[k].step(actions[k], max_len), range(len(self.worlds))))

    def _train_step(self) -> None:
        W = self.worlds
        carry = self.learner.reset_carry(self.carry, self.starts)
        obs = np.stack([w.obs for w in W])
        masks = np.stack([w.mask for w in W])
        state = np.stack([w.state for w in W])
        labels = np.stack([w.labels for w in W])
        out = self.learner.act(obs, masks, explore=True, carry=carry)
        results = self._step_worlds(out.actions)
        terminated = np.stack([r["terminated"] for r in results])
        batch = Transition(
            obs=obs, state=state, masks=masks, actions=out.actions,
            rewards=np.stack([r["rewards"] for r in results]),
            next_obs=np.stack([r["next_obs"] for r in results]),
            next_state=np.stack([r["next_state"] for r in results]),
            next_masks=masks & ~terminated, terminated=terminated,
            truncated=np.array([r["truncated"] for r in results]),
            labels=labels, carry=carry,
        )
        self.learner.observe(batch)
        self.counters["env_steps"] += len(W)
        self.carry = out.carry
        self.starts = np.zeros(len(W), bool)
        for k, r in enumerate(results):
            if r["done"]:
                rec = W[k].episode_record()
                self.counters["episodes"] += 1
                rec.update(episode=self.counters["episodes"], env_steps=self.counters["env_steps"], world=k)
                self.recent_returns = (self.recent_returns + [rec["return"]])[-20:]
                self._emit("on_episode", rec)
                W[k].reset(int(self.seed_rngs[k].integers(0, 2**31 - 1)))
                self.starts[k] = True
        try:
            metrics = self.learner.update()
        except NonFiniteLossError as error:
            where = (f"the last good checkpoint is {self.checkpoint_path} (env step {self.counters['checkpoint_step']})"
                     if self.counters["checkpoint_step"] is not None else "no checkpoint was written yet")
            raise RunError(f"stopped at env step {self.counters['env_steps']}: {error}; {where}") from error
        if metrics:
            self.last_metrics = metrics
            self.counters["updates"] = int(metrics.get("train/updates", self.counters["updates"]))

    # ------------------------------------------------------------------ evaluation

    def evaluate(self) -> dict:
        w = self.eval_world
        acc = IntentAccuracy()
        returns, successes, lengths = [], [], []
        for seed in self.eval_seeds:
            w.reset(int(seed))
            carry = self.learner.initial_carry(1)
            done = False
            while not done:
                out = self.learner.act(w.obs[None], w.mask[None], explore=False, carry=carry)
                acc.update(out.intent_probs, w.labels[None], w.mask[None])
                carry = out.carry
                done = w.step(out.actions[0], self.run_cfg.max_episode_steps)["done"]
            rec = w.episode_record()
            returns.append(rec["return"])
            successes.append(rec["success"])
            lengths.append(rec["length"])
        return {"tsr": task_success_rate(successes), "acr": average_cumulative_reward(returns),
                "intent_accuracy": acc.value, "mean_length": float(np.mean(lengths))}

    def _do_eval(self) -> None:
        ev = self.evaluate()
        c = self.counters
        c["evals"] += 1
        record = {"eval": c["evals"], "env_steps": c["env_steps"], "episodes": c["episodes"], "updates": c["updates"],
                  **ev, "train/return": float(np.mean(self.recent_returns)) if self.recent_returns else None,
                  **{k: v for k, v in self.last_metrics.items()}}
        c["curve_episodes"].append(c["episodes"])
        c["curve_tsr"].append(ev["tsr"])
        c["last_eval"], c["last_eval_step"] = ev, c["env_steps"]
        if self.out is not None:
            with open(self.out / "metrics.jsonl", "a") as f:
                f.write(json.dumps(_jsonable(record)) + "\n")
        self._checkpoint()
        self._reset_all()  # episodes restart at every checkpoint: exact resume (module docstring)
        self._emit("on_eval", record)

    # ------------------------------------------------------------------ the loop

    def run(self) -> dict:
        if self.out is not None:
            self.out.mkdir(parents=True, exist_ok=True)
        if self.resume:
            self._restore()
        else:
            if self.out is not None:
                (self.out / "metrics.jsonl").write_text("")
        if self.out is not None:
            cfg = self.resolved_config()
            (self.out / "config.json").write_text(json.dumps(cfg, indent=2) + "\n")
            (self.out / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
        self._reset_all()
        rc = self.run_cfg
        self._emit("on_start", {"total_steps": rc.steps, "env_steps": self.counters["env_steps"],
                                "num_envs": rc.num_envs, "spec": self.spec})
        next_eval = (self.counters["env_steps"] // rc.eval_every + 1) * rc.eval_every
        try:
            while self.counters["env_steps"] < rc.steps:
                t0 = time.perf_counter()
                self._train_step()
                self.counters["train_seconds"] += time.perf_counter() - t0
                c = self.counters
                self._emit("on_train_step", {
                    "env_steps": c["env_steps"], "episodes": c["episodes"], "updates": c["updates"],
                    "steps_per_s": c["env_steps"] / c["train_seconds"] if c["train_seconds"] else None,
                    "return": float(np.mean(self.recent_returns)) if self.recent_returns else None,
                    "metrics": self.last_metrics,
                })
                if c["env_steps"] >= next_eval:
                    self._do_eval()
                    next_eval += rc.eval_every
            if self.counters["last_eval_step"] != self.counters["env_steps"]:
                self._do_eval()  # the final evaluation and checkpoint
        finally:
            if self.pool is not None:
                self.pool.shutdown(wait=True)
        summary = self.summary()
        if self.out is not None:
            (self.out / "summary.json").write_text(json.dumps(_jsonable(summary), indent=2) + "\n")
        self._emit("on_end", summary)
        return summary

    def summary(self) -> dict:
        c = self.counters
        ev = c["last_eval"] or {}
        world, n = self.meta.get("world"), self.meta.get("n_agents", self.spec.n_agents)
        r_indep = load_independent_return(world, n, self.meta.get("results_root"))
        ce = cooperation_efficiency(ev.get("acr"), r_indep)
        out = {
            "tsr": ev.get("tsr"),
            "acr": ev.get("acr"),
            "ce": ce,
            "cs": convergence_speed(c["curve_episodes"], c["curve_tsr"]),
            "intent_accuracy": ev.get("intent_accuracy"),
            "env_steps": c["env_steps"],
            "env_steps_per_s": c["env_steps"] / c["train_seconds"] if c["train_seconds"] > 0 else None,
            "checkpoint": str(self.checkpoint_path) if self.checkpoint_path is not None else None,
            "episodes": c["episodes"],
            "updates": c["updates"],
            "learner": self.learner_name,
        }
        if ce is None:
            out["ce_note"] = ("unavailable: no independent-learner result at "
                              f"{independent_result_path(world, n, self.meta.get('results_root'))}" if world
                              else "unavailable: no world name for an independent-learner result")
        return out


def _validate_run(values: dict) -> RunConfig:
    from iso_mj.config import validate

    return validate(RunConfig, values, "run")


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(float(x)) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


def train(env_factory: EnvFactory, learner: str, run: dict | RunConfig, learner_cfg: dict | None = None,
          out=None, callbacks: Sequence[Callback] = (), resume: bool = False, meta: dict | None = None) -> dict:
    """Build a Runner and run it; returns the summary."""
    return Runner(env_factory, learner, run, learner_cfg, out, callbacks, resume, meta).run()


class RichProgress(Callback):
    """A rich progress bar: env steps, steps/s, recent training return, last eval TSR and
    intention accuracy."""

    def __init__(self, description: str = "train", console=None):
        self.description, self.console = description, console
        self.progress = None
        self._tsr, self._acc = "-", "-"
        self._last = 0.0

    def on_start(self, info: dict) -> None:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        self.progress = Progress(TextColumn(self.description), BarColumn(), MofNCompleteColumn(),
                                 TextColumn("{task.fields[stats]}"), TimeElapsedColumn(),
                                 console=self.console, transient=False)
        self.progress.start()
        self.task = self.progress.add_task("train", total=info["total_steps"], completed=info["env_steps"], stats="")

    def on_train_step(self, info: dict) -> None:
        now = time.monotonic()
        if now - self._last < 0.25:
            return
        self._last = now
        sps, ret = info.get("steps_per_s"), info.get("return")
        stats = f"{sps:,.0f} steps/s" if sps else "- steps/s"
        stats += f" | return {ret:.1f}" if ret is not None else " | return -"
        stats += f" | TSR {self._tsr} | intent acc {self._acc}"
        self.progress.update(self.task, completed=info["env_steps"], stats=stats)

    def on_eval(self, record: dict) -> None:
        tsr, acc = record.get("tsr"), record.get("intent_accuracy")
        self._tsr = f"{tsr:.2f}" if tsr is not None else "n/a"
        self._acc = f"{acc:.2f}" if acc is not None else "n/a"

    def on_end(self, summary: dict) -> None:
        if self.progress is not None:
            self.progress.update(self.task, completed=summary["env_steps"])
            self.progress.stop()
