"""The runner's subscribers: the run folder's files and the progress bar.

The runner emits events and writes nothing itself but its checkpoint; what a run leaves in
its folder comes from these loggers, subscribed first, and anything else (a progress bar,
``iso_mj.viz`` replays and scalars) subscribes the same way.

Events, in the order a run emits them (each a method of ``Callback``):

- ``on_start(info)``: total_steps, env_steps, evals (already done: a resume's count),
  resumed, num_envs, spec, config (the resolved config that config.json holds).
- ``on_train_step(info)``: env_steps, episodes, updates, steps_per_s, return, metrics.
- ``on_episode(record)``: return, length, success, episode, env_steps, world.
- ``on_metrics(record)``: an evaluation's record, before its checkpoint is written; a file
  that a resume truncates to the checkpoint's evaluations (metrics.jsonl) is written here,
  so a kill between the two leaves a line too many (cut on resume), never one too few.
- ``on_eval(record)``: the same record, once the checkpoint is written (a subscriber may
  load it: ``iso_mj.viz.replays.EvalReplays``).
- ``on_end(summary)``: the run's summary.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import yaml

from iso_mj.experiment.run_folder import RunFolder

__all__ = ["Callback", "ConfigFiles", "MetricsJsonl", "RichProgress", "SummaryJson", "jsonable", "run_folder_loggers"]


class Callback:
    """A subscriber to the runner's events (see the module docstring); override what you need."""

    def on_start(self, info: dict) -> None: ...
    def on_train_step(self, info: dict) -> None: ...
    def on_episode(self, record: dict) -> None: ...
    def on_metrics(self, record: dict) -> None: ...
    def on_eval(self, record: dict) -> None: ...
    def on_end(self, summary: dict) -> None: ...


def jsonable(x: Any) -> Any:
    """`x` with numpy numbers as Python ones and non-finite floats as None (JSON has no NaN)."""
    if isinstance(x, dict):
        return {k: jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(float(x)) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


class ConfigFiles(Callback):
    """config.json and config.yaml: the resolved config of the run, at its start."""

    def __init__(self, folder: RunFolder):
        self.folder = folder

    def on_start(self, info: dict) -> None:
        self.folder.write_json("config.json", info["config"])
        self.folder.write_text("config.yaml", yaml.safe_dump(info["config"], sort_keys=False))


class MetricsJsonl(Callback):
    """metrics.jsonl: one line per evaluation. A fresh run starts it empty; a resumed one
    keeps the lines of the evaluations its checkpoint knows of (a later line came from a
    run killed between the line and its checkpoint)."""

    def __init__(self, folder: RunFolder, name: str = "metrics.jsonl"):
        self.folder, self.name = folder, name

    def on_start(self, info: dict) -> None:
        kept = self.folder.read_jsonl(self.name)[: info["evals"]] if info["resumed"] else []
        self.folder.write_jsonl(self.name, kept)

    def on_metrics(self, record: dict) -> None:
        self.folder.append_jsonl(self.name, jsonable(record))


class SummaryJson(Callback):
    """summary.json: the run's summary, when it ends (not written for a run that failed)."""

    def __init__(self, folder: RunFolder):
        self.folder = folder

    def on_end(self, summary: dict) -> None:
        self.folder.write_json("summary.json", jsonable(summary))


def run_folder_loggers(folder: RunFolder) -> list[Callback]:
    """The loggers every run with an output folder has, in the order they must run."""
    return [ConfigFiles(folder), MetricsJsonl(folder), SummaryJson(folder)]


class RichProgress(Callback):
    """A rich progress bar: env steps, steps/s, recent training return, last eval TSR and
    intention accuracy."""

    def __init__(self, description: str = "train", console: Any = None):
        self.description, self.console = description, console
        self.progress = None
        self._tsr, self._acc = "-", "-"
        self._last = 0.0

    def on_start(self, info: dict) -> None:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        self.progress = Progress(TextColumn(self.description, markup=False), BarColumn(), MofNCompleteColumn(),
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
