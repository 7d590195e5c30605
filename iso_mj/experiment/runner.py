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
   ``acr_sampled``), emits the record (``metrics.jsonl`` gets one line) and writes a checkpoint.

Exact resume.  An env's mid-episode state cannot be saved for an arbitrary ParallelEnv,
so at every checkpoint the training worlds start new episodes (the interrupted episodes
are simply not counted; their stored transitions stay valid since non-terminal steps
bootstrap either way).  The uninterrupted run does the same, so ``--resume`` from the
last checkpoint reproduces the uninterrupted curve.  The sampled evaluation draws from a
forked torch generator seeded from the run seed, so it never moves the training stream.

A world whose physics fails (``iso_mj.sim.PhysicsError``) ends its episode, is counted in
``physics_errors``, and its step reaches the learner with every robot masked out (no
learner learns from a step that did not happen).

The runner does the loop only.  Events go to subscribers (``loggers.Callback``): on_start,
on_train_step, on_episode, on_metrics, on_eval, on_end; the run folder's files
(config.json/yaml, metrics.jsonl, summary.json) come from ``loggers.run_folder_loggers``,
subscribed ahead of the caller's callbacks, and ``loggers.RichProgress`` is the progress
bar.  The runner writes only the checkpoint; ``resume.load_for_resume`` checks that a
checkpoint continues this run, ``spec.env_spec`` maps an env to the learner's EnvSpec.  An
env step counts one step of one world.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch

from iso_mj.experiment.checkpoints import save_checkpoint
from iso_mj.experiment.loggers import Callback, RichProgress, run_folder_loggers
from iso_mj.experiment.metrics import (
    average_cumulative_reward,
    convergence_speed,
    cooperation_efficiency_of_run,
    task_success_rate,
)
from iso_mj.experiment.resume import config_defaults, env_config_defaults, env_fingerprint, load_for_resume, versions
from iso_mj.experiment.run_config import RunConfig, validate_run
from iso_mj.experiment.run_folder import RunFolder
from iso_mj.experiment.spec import env_spec
from iso_mj.learners.base import Learner, NonFiniteLossError, Transition, learner_config, make_learner
from iso_mj.rollout import IntentScore, Layout, LearnerPolicy, Rollout, WorldSeeds, run_episodes
from iso_mj.worlds.rewards import split_episode_stats

# Callback, RichProgress, RunConfig and env_spec live in loggers.py, run_config.py and spec.py;
# re-exported for callers.
__all__ = ["Callback", "RichProgress", "RunConfig", "RunError", "Runner", "env_spec", "train"]

EnvFactory = Callable[[int], Any]  # index -> pettingzoo.ParallelEnv

SUMMARY_KEYS = ("tsr", "acr", "tsr_sampled", "acr_sampled", "ce", "cs", "intent_accuracy", "env_steps",
                "env_steps_per_s", "checkpoint")


class RunError(RuntimeError):
    """The run had to stop (a non-finite loss, a config that does not match a checkpoint)."""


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
        self.run_cfg = run if isinstance(run, RunConfig) else validate_run(run)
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
        self.env_info = env_fingerprint(probe)  # what a resume must match (resume.check_resume)
        self.env_defaults = env_config_defaults(probe)  # what a field a saved run lacks meant then
        self.folder: RunFolder | None = None  # the locked run folder while run() runs
        self.subscribers: list[Callback] = list(self.callbacks)  # run(): the folder's loggers first
        self.checkpoint_path = self.out / "checkpoint.pt" if self.out is not None else None

    # ------------------------------------------------------------------ bookkeeping

    def _emit(self, event: str, payload: dict) -> None:
        for cb in self.subscribers:
            handler = getattr(cb, event, None)  # a duck-typed subscriber needs only the hooks it uses
            if handler is not None:
                handler(payload)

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
        payload = load_for_resume(self.checkpoint_path, self.resolved_config(), self.env_defaults,
                                  config_defaults(self.learner_cfg))
        self.learner.load_state_dict(payload["learner_state"])
        torch.set_rng_state(payload["torch_rng"])
        for r, st in zip(self.seed_rngs, payload["seed_rngs"]):
            r.bit_generator.state = st
        self.counters = dict(payload["runner"])
        self.recent_returns = list(payload.get("recent_returns", []))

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
        terms: dict[str, list[float]] = {}  # each reward term's team return: what the policy earns by name
        for r in records:
            for key, value in split_episode_stats(r["stats"])[0].items():
                terms.setdefault(f"return/{key}", []).append(value)
        return {"tsr": task_success_rate([r["success"] for r in records]),
                "acr": average_cumulative_reward([r["return"] for r in records]),
                "intent_accuracy": score.accuracy.value,
                "mean_length": float(np.mean([r["length"] for r in records])),
                **{key: float(np.mean(values)) for key, values in sorted(terms.items())}}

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
        self._emit("on_metrics", record)  # before the checkpoint: loggers.py says why
        self._checkpoint()
        self._reset_all()  # episodes restart at every checkpoint: exact resume (module docstring)
        self._emit("on_eval", record)

    # ------------------------------------------------------------------ the loop

    def run(self) -> dict:
        """Train; with `out`, hold its lock throughout (run_folder.RunFolder: one owner, no silent overwrite)."""
        self.folder = None if self.out is None else RunFolder.open(self.out, resume=self.resume, force=self.force)
        self.subscribers = (run_folder_loggers(self.folder) if self.folder is not None else []) + self.callbacks
        try:
            return self._run()
        finally:
            if self.folder is not None:
                self.folder.release()

    def _run(self) -> dict:
        if self.resume:
            self._restore()
        self._reset_all()
        rc = self.run_cfg
        self._emit("on_start", {"total_steps": rc.steps, "env_steps": self.counters["env_steps"],
                                "evals": self.counters["evals"], "resumed": self.resume,
                                "num_envs": rc.num_envs, "spec": self.spec, "config": self.resolved_config()})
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
        self._emit("on_end", summary)  # loggers.SummaryJson writes summary.json
        return summary

    def close(self) -> None:
        """Stop the rollout workers (run() does it when it ends)."""
        self.rollout.close()
        self.eval_rollout.close()

    def summary(self) -> dict:
        c = self.counters
        ev = c["last_eval"] or {}
        world, n = self.meta.get("world"), self.meta.get("n_agents", self.spec.n_agents)
        ce, ce_note = cooperation_efficiency_of_run(ev.get("acr"), world, n, self.meta.get("results_root"))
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
        if ce_note is not None:
            out["ce_note"] = ce_note
        return out


def train(env_factory: EnvFactory, learner: str, run: dict | RunConfig, learner_cfg: dict | None = None,
          out=None, callbacks: Sequence[Callback] = (), resume: bool = False, meta: dict | None = None,
          force: bool = False) -> dict:
    """Build a Runner and run it; returns the summary."""
    return Runner(env_factory, learner, run, learner_cfg, out, callbacks, resume, meta, force).run()
