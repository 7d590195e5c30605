"""Evaluation replays during training: a runner subscriber that records to Rerun files.

It lives in viz, not in experiment: viz subscribes to the runner's events and the runner
never imports viz (tools/import_graph.py shows the direction)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

from iso_mj.experiment.checkpoints import load_policy
from iso_mj.experiment.loggers import Callback


class EvalReplays(Callback):
    """Every `every`-th evaluation, record one greedy episode of the checkpoint just written
    to `<out>/replays/eval_<k>.rrd`, with GAIN's predicted intents next to the true ones."""

    def __init__(self, env_factory: Callable[[], Any], out: str | Path, every: int, seed: int, episodes: int = 1):
        if every < 1:
            raise ValueError(f"record every K evaluations needs K >= 1, got {every}")
        self.env_factory, self.every, self.seed, self.episodes = env_factory, every, seed, episodes
        self.folder = Path(out) / "replays"
        self.written: list[Path] = []

    def on_eval(self, record: dict) -> None:
        if record["eval"] % self.every:
            return
        from iso_mj.viz.rerun import ReplayRecorder, record_episodes  # the only rerun user

        self.folder.mkdir(parents=True, exist_ok=True)
        env = self.env_factory()
        policy = load_policy(self.folder.parent / "checkpoint.pt", env)
        path = self.folder / f"eval_{record['eval']:03d}.rrd"
        with ReplayRecorder(path, env) as recorder:
            recorder.log_metrics({"eval/tsr": record["tsr"], "eval/acr": record["acr"]})
            record_episodes(recorder, env, policy, episodes=self.episodes, seed=self.seed + 10_000)
        self.written.append(path)
