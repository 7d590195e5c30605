"""The runner's loggers (iso_mj/experiment/loggers.py): the run folder's files come from
subscribers, in an order that keeps a resume exact, and duck-typed subscribers work."""

from __future__ import annotations

import json

from iso_mj.experiment.loggers import MetricsJsonl, jsonable
from iso_mj.experiment.run_folder import RunFolder
from iso_mj.experiment.runner import Callback, train
from iso_mj.worlds import make_env

RUN = {"steps": 40, "seed": 0, "num_envs": 2, "eval_every": 20, "eval_episodes": 1}


def nav(i: int):
    return make_env("navigation", n_agents=2, max_steps=15)


class Order(Callback):
    """What exists on disk at each evaluation event."""

    def __init__(self, out):
        self.out, self.seen = out, []

    def on_metrics(self, record):
        lines = (self.out / "metrics.jsonl").read_text().splitlines()
        self.seen.append(("metrics", record["eval"], len(lines), (self.out / "checkpoint.pt").exists()))

    def on_eval(self, record):
        lines = (self.out / "metrics.jsonl").read_text().splitlines()
        self.seen.append(("eval", record["eval"], len(lines), (self.out / "checkpoint.pt").exists()))


class OnlyEnd:
    """Duck-typed: no Callback base, one hook."""

    def __init__(self):
        self.summary = None

    def on_end(self, summary):
        self.summary = summary


def test_the_metrics_line_is_written_before_the_checkpoint_and_subscribers_follow_the_loggers(tmp_path):
    order, end = Order(tmp_path), OnlyEnd()
    summary = train(nav, "random", RUN, out=tmp_path, callbacks=[order, end])
    # on_metrics: the logger (subscribed first) has written the line, the checkpoint is not there yet;
    # on_eval: both are (a kill between the two leaves a line too many, which a resume cuts)
    assert order.seen == [("metrics", 1, 1, False), ("eval", 1, 1, True), ("metrics", 2, 2, True), ("eval", 2, 2, True)]
    assert end.summary == summary
    assert json.loads((tmp_path / "summary.json").read_text())["env_steps"] == 40
    assert json.loads((tmp_path / "config.json").read_text())["run"]["steps"] == 40


def test_without_an_output_folder_nothing_is_written(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    summary = train(nav, "random", RUN, callbacks=[OnlyEnd()])
    assert summary["checkpoint"] is None and list(tmp_path.iterdir()) == []


def test_metrics_jsonl_keeps_the_checkpoints_lines_on_resume_only(tmp_path):
    with RunFolder.open(tmp_path, force=True) as folder:
        log = MetricsJsonl(folder)
        folder.write_jsonl("metrics.jsonl", ['{"eval": 1}', '{"eval": 2}', '{"eval": 3}'])
        log.on_start({"evals": 2, "resumed": True})
        assert folder.read_jsonl("metrics.jsonl") == ['{"eval": 1}', '{"eval": 2}']
        log.on_metrics({"eval": 3, "tsr": float("nan")})
        assert json.loads(folder.read_jsonl("metrics.jsonl")[-1]) == {"eval": 3, "tsr": None}
        log.on_start({"evals": 2, "resumed": False})
        assert folder.read_jsonl("metrics.jsonl") == []
    assert jsonable({"a": (1, float("inf"))}) == {"a": [1, None]}
