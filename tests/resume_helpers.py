"""Pieces the resume tests share: a simulated kill at an evaluation and a run's curve."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

from iso_mj.experiment.runner import Callback


class Kill(Exception):
    """Stands for the process being killed."""


class KillAt(Callback):
    """Simulates a kill right after the checkpoint of evaluation `at` (or runs `action` there)."""

    def __init__(self, at: int, action: Callable[[], None] | None = None):
        self.at, self.action = at, action

    def on_eval(self, record):
        if record["eval"] == self.at:
            if self.action is not None:
                self.action()
            else:
                raise Kill()


def curve(path: Path) -> list[dict]:
    """The run folder's evaluation records, in order."""
    return [json.loads(line) for line in (path / "metrics.jsonl").read_text().splitlines()]
