"""One rollout/training loop for every learner over any PettingZoo ParallelEnv.

The runner knows no world: it gets ``env_factory(index) -> ParallelEnv`` (indices 0..K-1
train, K.. evaluate) and a learner name.  The worlds are stepped by the one rollout layer
(``iso_mj.rollout.Rollout``: K worlds as batched (K, N, ...) arrays, T worker processes
when ``threads`` > 1).  Per step it

1. asks the learner for actions for all K worlds at once (``act``), steps them, hands the
   batch of transitions to ``observe`` and calls ``update``,
2. lets the rollout reset finished worlds with the next seed of that world's generator
   (per-world seeds come from the run seed through ``numpy.random.SeedSequence.spawn``),
3. every ``eval_every`` env steps evaluates on separate worlds with a fixed set of
   evaluation seeds (also from the run seed, disjoint stream), twice: greedy actions
   (``tsr``, ``acr``: the headline figures) and sampled ones (``tsr_sampled``,
   ``acr_sampled``), writes one line of ``metrics.jsonl`` and a checkpoint.

Exact resume.  An env's mid-episode state cannot be saved for an arbitrary ParallelEnv,
so at every checkpoint the training worlds start new episodes (the interrupted episodes
are simply not counted; their stored transitions stay valid since non-terminal steps
bootstrap either way).  The uninterrupted run does the same, so ``--resume`` from the
last checkpoint reproduces the uninterrupted curve.  The sampled evaluation draws from a
forked torch generator seeded from the run seed, so it never moves the training stream.

A world whose physics fails (``iso_mj.sim.PhysicsError``) ends its episode, is counted in
``physics_errors``, and its step reaches the learner with every robot masked out (no
learner learns from a step that did not happen).

Events go to subscribers (``Callback``): on_start, on_train_step, on_episode, on_eval,
on_end.  ``RichProgress`` is the progress bar.  An env step counts one step of one world.
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import gymnasium
import numpy as np
import torch
import yaml
from pydantic import Field

from iso_mj.config import ConfigError, _Strict
from iso_mj.experiment.checkpoints import CheckpointError, load_checkpoint, save_checkpoint
from iso_mj.experiment.run_folder import RunFolder, check_resume, env_fingerprint, versions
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
from iso_mj.rollout import IntentScore, Layout, LearnerPolicy, Rollout, WorldSeeds, run_episodes

__all__ = ["Callback", "RichProgress", "RunConfig", "RunError", "Runner", "env_spec", "train"]

EnvFactory = Callable[[int], Any]  # index -> pettingzoo.ParallelEnv

SUMMARY_KEYS = ("tsr", "acr", "tsr_sampled", "acr_sampled", "ce", "cs", "intent_accuracy", "env_steps",
                "env_steps_per_s", "checkpoint")


class RunError(RuntimeError):
    """The run had to stop (a non-finite loss, a config that does not match a checkpoint)."""


class RunConfig(_Strict):
    """How long and how to run; the learner's own settings live in its config."""

    steps: int = Field(..., ge=1, description="Env steps to train (one step of one world each).")
    seed: int = Field(0, ge=0, description="Run seed: learner init, per-world and evaluation seeds.")
    num_envs: int = Field(default_factory=lambda: os.cpu_count() or 1, ge=1, le=1024, description="Worlds stepped together.")
    threads: int = Field(1, ge=1, le=256, description=(
        "Rollout workers: 1 steps the worlds in this process, T > 1 in T worker processes (iso_mj.rollout "
        "says why processes). Training and evaluation alike; results are the same for any T."))
    eval_every: int = Field(10_000, ge=1, description="Env steps between evaluations (and checkpoints).")
    eval_episodes: int = Field(10, ge=1, description=(
        "Episodes per evaluation, on fixed evaluation seeds, run twice: greedy and sampled actions."))
    torch_threads: int = Field(1, ge=1, le=256, description=(
        "torch.set_num_threads for the run (process-wide). 1 by default: small nets on a busy CPU are "
        "much faster single-threaded (measured: 7 ms vs 390 ms per tiny update on 2 loaded cores)."))
    max_episode_steps: int | None = Field(None, ge=1, description="Cut episodes after this many steps (None: the env's own limit).")


def env_spec(env, layout: Layout | None = None) -> EnvSpec:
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
    layout = layout or Layout.of(env)
    return EnvSpec(len(agents), layout.obs_dim, layout.state_dim, act, len(layout.intents), layout.intents)


class Callback:
    """A subscriber to the runner's events; override what you need."""

    def on_start(self, info: dict) -> None: ...
    def on_train_step(self, info: dict) -> None: ...
    def on_episode(self, record: dict) -> None: ...
    def on_eval(self, record: dict) -> None: ...
    def on_end(self, summary: dict) -> None: ...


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
        force: bool = False,
    ):
        self.run_cfg = run if isinstance(run, RunConfig) else _validate_run(run)
        self.learner_name = learner
        self.learner_cfg = learner_config(learner, learner_cfg)
        self.out = Path(out) if out is not None else None
        self.callbacks = list(callbacks)
        self.meta = dict(meta or {})  # e.g. {"world": "navigation", "n_agents": 4} for CE
        torch.set_num_threads(self.run_cfg.torch_threads)
        rc = self.run_cfg
        K, T = rc.num_envs, rc.threads
        ss = np.random.SeedSequence(rc.seed)
        world_ss, eval_ss = ss.spawn(2)
        self.seed_rngs = [np.random.default_rng(s) for s in world_ss.spawn(K)]
        self.eval_seeds = np.random.default_rng(eval_ss).integers(0, 2**31 - 1, size=rc.eval_episodes)
        probe = env_factory(0)
        layout = Layout.of(probe)
        self.spec = env_spec(probe, layout)
        self.learner: Learner = make_learner(learner, self.spec, self.learner_cfg, seed=rc.seed)
        # The worlds: built before the learner's buffers grow, so that forked workers stay small.
        worlds = env_factory if T > 1 else [probe] + [env_factory(i) for i in range(1, K)]
        # this process also runs the learner: its own chunk of worlds is half a worker's
        self.rollout = Rollout(worlds, K, T, layout=layout, seeder=WorldSeeds(self.seed_rngs),
                               max_episode_steps=rc.max_episode_steps, main_share=0.5)
        E = min(K, rc.eval_episodes)
        self.eval_rollout = Rollout(env_factory, E, min(T, E), first_index=K, layout=layout,
                                    max_episode_steps=rc.max_episode_steps)
        self.counters = {"env_steps": 0, "episodes": 0, "updates": 0, "evals": 0, "train_seconds": 0.0, "physics_errors": 0,
                         "curve_episodes": [], "curve_tsr": [], "last_eval": None, "last_eval_step": None,
                         "checkpoint_step": None}
        self.last_metrics: dict[str, float] = {}
        self.recent_returns: list[float] = []
        self.resume, self.force = resume, force  # force: replace a run already in `out`
        self.env_info = env_fingerprint(probe)  # what a resume must match (run_folder.check_resume)
        self.folder: RunFolder | None = None  # the locked run folder while run() runs
        self.checkpoint_path = self.out / "checkpoint.pt" if self.out is not None else None

    # ------------------------------------------------------------------ bookkeeping

    def _emit(self, event: str, payload: dict) -> None:
        for cb in self.callbacks:
            getattr(cb, event)(payload)

    def resolved_config(self) -> dict:
        return {"learner": self.learner_name, "learner_config": self.learner_cfg.model_dump(mode="json"),
                "run": self.run_cfg.model_dump(mode="json"), "spec": self.spec.to_dict(), "meta": self.meta,
                "env": self.env_info, "versions": versions()}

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
            "recent_returns": list(self.recent_returns),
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
        check_resume(payload.get("resolved_config", {}), self.resolved_config(), self.checkpoint_path)
        self.learner.load_state_dict(payload["learner_state"])
        torch.set_rng_state(payload["torch_rng"])
        for r, st in zip(self.seed_rngs, payload["seed_rngs"]):
            r.bit_generator.state = st
        self.counters = dict(payload["runner"])
        self.recent_returns = list(payload.get("recent_returns", []))
        # metrics.jsonl: keep the lines of the evaluations the checkpoint knows of
        self.folder.write_jsonl("metrics.jsonl", self.folder.read_jsonl("metrics.jsonl")[: self.counters["evals"]])

    # ------------------------------------------------------------------ stepping

    def _reset_all(self) -> None:
        self.rollout.start()  # every world: the next seed of its generator
        self.carry = self.learner.initial_carry(self.rollout.K)
        self.starts = np.ones(self.rollout.K, bool)

    def _train_step(self) -> None:
        r = self.rollout
        carry = self.learner.reset_carry(self.carry, self.starts)
        out = self.learner.act(r.obs, r.masks, explore=True, carry=carry)
        b = r.step(out.actions)  # finished worlds are reset from their seed generators
        # A world whose physics failed took no real step: its robots leave this transition
        # (mask False), so no learner learns from it.
        masks = b.masks & ~b.failed[:, None] if b.failed.any() else b.masks
        batch = Transition(
            obs=b.obs, state=b.state, masks=masks, actions=out.actions, rewards=b.rewards,
            next_obs=b.next_obs, next_state=b.next_state, next_masks=b.next_masks, terminated=b.terminated,
            truncated=b.truncated, labels=b.labels, carry=carry,
        )
        self.learner.observe(batch)
        self.counters["env_steps"] += r.K
        self.carry = out.carry
        self.starts = b.done.copy()
        for k in sorted(b.records):
            rec = b.records[k]
            self.counters["episodes"] += 1
            if "physics_error" in rec:
                self.counters["physics_errors"] = self.counters.get("physics_errors", 0) + 1
            out_rec = {"return": rec["return"], "length": rec["length"], "success": rec["success"],
                       "episode": self.counters["episodes"], "env_steps": self.counters["env_steps"], "world": k}
            self.recent_returns = (self.recent_returns + [rec["return"]])[-20:]
            self._emit("on_episode", out_rec)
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

    def _evaluate(self, explore: bool) -> dict:
        policy = LearnerPolicy(self.learner, explore=explore)
        score = IntentScore(policy)
        records, _ = run_episodes(None, policy, len(self.eval_seeds), 0, seeds=self.eval_seeds,
                                  rollout=self.eval_rollout, subscribers=[score])
        return {"tsr": task_success_rate([r["success"] for r in records]),
                "acr": average_cumulative_reward([r["return"] for r in records]),
                "intent_accuracy": score.accuracy.value,
                "mean_length": float(np.mean([r["length"] for r in records]))}

    def evaluate(self) -> dict:
        """Greedy actions (tsr, acr, intent_accuracy, mean_length: the headline figures) and
        sampled ones (the same keys with ``_sampled``), on the same evaluation seeds."""
        greedy = self._evaluate(explore=False)
        with torch.random.fork_rng(devices=[]):  # sampling never moves the training stream
            torch.manual_seed(self.run_cfg.seed * 1_000_003 + self.counters["evals"])
            sampled = self._evaluate(explore=True)
        return {**greedy, **{f"{k}_sampled": v for k, v in sampled.items()}}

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
            self.folder.append_jsonl("metrics.jsonl", _jsonable(record))
        self._checkpoint()
        self._reset_all()  # episodes restart at every checkpoint: exact resume (module docstring)
        self._emit("on_eval", record)

    # ------------------------------------------------------------------ the loop

    def run(self) -> dict:
        """Train; with `out`, hold its lock throughout (run_folder.RunFolder: one owner, no silent overwrite)."""
        self.folder = None if self.out is None else RunFolder.open(self.out, resume=self.resume, force=self.force)
        try:
            return self._run()
        finally:
            if self.folder is not None:
                self.folder.release()

    def _run(self) -> dict:
        if self.resume:
            self._restore()
        else:
            if self.out is not None:
                self.folder.write_jsonl("metrics.jsonl", [])
        if self.out is not None:
            cfg = self.resolved_config()
            self.folder.write_json("config.json", cfg)
            self.folder.write_text("config.yaml", yaml.safe_dump(cfg, sort_keys=False))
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
            self.close()
        summary = self.summary()
        if self.out is not None:
            self.folder.write_json("summary.json", _jsonable(summary))
        self._emit("on_end", summary)
        return summary

    def close(self) -> None:
        """Stop the rollout workers (run() does it when it ends)."""
        self.rollout.close()
        self.eval_rollout.close()

    def summary(self) -> dict:
        c = self.counters
        ev = c["last_eval"] or {}
        world, n = self.meta.get("world"), self.meta.get("n_agents", self.spec.n_agents)
        r_indep = load_independent_return(world, n, self.meta.get("results_root"))
        ce = cooperation_efficiency(ev.get("acr"), r_indep)
        out = {
            "tsr": ev.get("tsr"),
            "acr": ev.get("acr"),
            "tsr_sampled": ev.get("tsr_sampled"),
            "acr_sampled": ev.get("acr_sampled"),
            "ce": ce,
            "cs": convergence_speed(c["curve_episodes"], c["curve_tsr"]),
            "intent_accuracy": ev.get("intent_accuracy"),
            "env_steps": c["env_steps"],
            "env_steps_per_s": c["env_steps"] / c["train_seconds"] if c["train_seconds"] > 0 else None,
            "checkpoint": str(self.checkpoint_path) if self.checkpoint_path is not None else None,
            "episodes": c["episodes"],
            "updates": c["updates"],
            "physics_errors": c.get("physics_errors", 0),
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
          out=None, callbacks: Sequence[Callback] = (), resume: bool = False, meta: dict | None = None,
          force: bool = False) -> dict:
    """Build a Runner and run it; returns the summary."""
    return Runner(env_factory, learner, run, learner_cfg, out, callbacks, resume, meta, force).run()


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
