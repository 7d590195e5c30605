"""tools/bench_learning.py's table: end-of-budget figures from finished runs only, and a run
stopped short of its budget named, and counted only where it reached the threshold."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("bench_learning", ROOT / "tools" / "bench_learning.py")
bench = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bench)


def write_run(folder: Path, tsrs: list[float], finished: bool) -> None:
    """A run folder as the runner leaves it: one metrics line per 100k evaluation, summary.json once done."""
    folder.mkdir(parents=True)
    lines = [{"eval": i + 1, "env_steps": 100_000 * (i + 1), "tsr": t, "tsr_sampled": t, "acr": 100 * t + 1, "updates": i}
             for i, t in enumerate(tsrs)]
    (folder / "metrics.jsonl").write_text("".join(json.dumps(x) + "\n" for x in lines))
    if finished:
        last = lines[-1]
        (folder / "summary.json").write_text(json.dumps({**last, "env_steps_per_s": 100.0}))


def test_stopped_runs_count_only_in_the_threshold_column_and_are_named(tmp_path):
    write_run(tmp_path / "s0", [0.2, 0.6, 0.8], finished=True)
    write_run(tmp_path / "s1", [0.1, 0.3], finished=False)  # stopped at 200k, not yet at 0.5
    write_run(tmp_path / "s2", [0.5, 0.2], finished=False)  # stopped at 200k, reached 0.5 at 100k
    runs = {s: bench.read_run(tmp_path / f"s{s}", window=50, threshold=0.5) for s in range(3)}
    agg = bench.aggregate(runs, steps=300_000)
    assert agg["final_tsr_mean"] == pytest.approx(0.8)  # seed 0's 300k evaluation only
    assert agg["final_acr_mean"] == pytest.approx(81.0) and agg["final_tsr_ci95"] is None
    assert sorted(agg["passed"]) == [0, 2] and agg["stopped_at"] == {1: 200_000, 2: 200_000}
    table = bench.comparison_table("navigation", {"mat": agg}, threshold=0.5)
    row = next(line for line in table.splitlines() if line.startswith("| mat "))
    assert "1 + 2 stopped (seed 1 at 200k, seed 2 at 200k)" in row
    assert "2/3 (200k, stopped at 200k, 100k)" in row
    assert "| 80.0 | 80.0 | 81.0 |" in row  # the finished run's TSR %, sampled TSR %, ACR; not means with the stopped ones


def test_finished_runs_alone_read_as_before(tmp_path):
    for s, tsrs in enumerate(([0.2, 0.6], [0.4, 0.4])):
        write_run(tmp_path / f"s{s}", tsrs, finished=True)
    runs = {s: bench.read_run(tmp_path / f"s{s}", window=50, threshold=0.5) for s in range(2)}
    agg = bench.aggregate(runs, steps=200_000)
    assert agg["final_tsr_mean"] == pytest.approx(0.5) and agg["stopped_at"] == {}
    row = bench.comparison_table("navigation", {"mappo": agg}, threshold=0.5).splitlines()[2]
    assert row.startswith("| mappo | 2 | 50.0 [") and "1/2 (200k, never)" in row


def test_invocations_sharing_an_out_wait_for_one_random_policy_evaluation(tmp_path, monkeypatch, capsys):
    """Two invocations started together (one per seed) into one --out: the second finds the
    random policy's folder locked by the first and waits for its result instead of failing."""
    from iso_mj.experiment import runner
    from iso_mj.experiment.run_folder import RunFolder, RunFolderInUse

    holder = RunFolder.open(tmp_path / "random")  # the first invocation, still evaluating
    with pytest.raises(RunFolderInUse, match="in use by another iso-mj process"):
        RunFolder.open(tmp_path / "random")
    tries = []

    def train(*_args, out, **_kwargs):  # the runner's first step: take the folder's lock
        tries.append(out)
        RunFolder.open(out).release()
        return {"tsr": 1.0, "acr": 0.0}  # (a second evaluation: must not happen here)

    def first_one_finishes_meanwhile(_seconds):
        (tmp_path / "random" / "summary.json").write_text(json.dumps({"tsr": 0.0, "acr": -7.9}))
        holder.release()

    monkeypatch.setattr(runner, "train", train)
    monkeypatch.setattr(bench.time, "sleep", first_one_finishes_meanwhile)
    assert bench.random_baseline(None, {"run": {}}, tmp_path) == {"tsr": 0.0, "acr": -7.9}
    assert tries == [tmp_path / "random"] and "waiting for another invocation" in capsys.readouterr().out
