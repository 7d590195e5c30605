"""Replays: record short episodes of every world and read the .rrd back with Rerun's own reader
(`rerun.chunk.RrdReader`, through `iso_mj.viz.rerun.read_replay`)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from iso_mj.worlds import WORLDS, make_env
from iso_mj.worlds.scripted import random_policy
from iso_mj.viz import rerun as viz

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def rerun_on(monkeypatch):
    # conftest switches stray Rerun logging off; a replay is asked for explicitly.
    monkeypatch.setenv("RERUN", "on")


def _rows(chunks: list, column: str) -> list[tuple[int, object]]:
    """(step, value) of every row of an entity's chunks that holds `column`, sorted by step."""
    out = []
    for chunk in chunks:
        batch = chunk.to_record_batch()
        if column not in batch.schema.names or "step" not in batch.schema.names:
            continue
        out += zip(batch.column("step").to_pylist(), batch.column(column).to_pylist())
    return sorted(out, key=lambda row: row[0])


def _static(chunks: list, column: str) -> list:
    values = []
    for chunk in chunks:
        batch = chunk.to_record_batch()
        if chunk.is_static and column in batch.schema.names:
            values += batch.column(column).to_pylist()
    return values


def _latest(rows: list[tuple[int, object]], step: int):
    """The value in effect at `step` (Rerun's latest-at; the last row logged wins a tie)."""
    before = [value for at, value in rows if at <= step]
    return before[-1] if before else None


def _record(world: str, path: Path, steps: int, **recorder_kw):
    env = make_env(world, n_agents=3, seed=0, max_steps=steps)
    policy = random_policy
    sampled, sampled_quat = {}, {}
    with viz.ReplayRecorder(path, env, **recorder_kw) as rec:
        env.reset(seed=0)
        for i, agent in enumerate(env.possible_agents):
            env.action_space(agent).seed(i)
        rec.on_reset(env)
        run = 0
        while env.agents:
            _, rewards, _, _, infos = env.step(policy(env))
            run += 1
            rec.on_step(env, rewards, infos)
            if run == steps // 2:  # the simulator's poses at a sampled step
                sampled = {b: env.data.xpos[b].copy() for b in rec.scene.body_ids}
                sampled_quat = {b: env.data.xquat[b].copy() for b in rec.scene.body_ids}
        scene = rec.scene
    return env, scene, run, sampled, sampled_quat


@pytest.mark.parametrize("world", sorted(WORLDS))
def test_replay_of_each_world_reads_back(tmp_path, world):
    path = tmp_path / f"{world}.rrd"
    env, scene, steps_run, xpos, xquat = _record(world, path, steps=12)
    chunks = viz.read_replay(path)

    # The scene: axes, static meshes, one entity per moving body with its meshes below it.
    assert "/world" in chunks
    assert any(p.startswith("/world/static/") for p in chunks), sorted(chunks)
    for b, body_path in zip(scene.body_ids, scene.body_paths):
        assert "/" + body_path in chunks, f"no entity for body {env.model.body(b).name}"
    for g, geom_path in scene.body_geoms:
        assert _static(chunks["/" + geom_path], "Mesh3D:vertex_positions"), geom_path
    for robot in env.possible_agents:
        assert f"/reward/{robot}" in chunks
    assert "/world/trails" in chunks

    # One reward row per env step run, at steps 1..N.
    team = _rows(chunks["/reward/team"], "Scalars:scalars")
    assert [at for at, _ in team] == list(range(1, steps_run + 1))

    # Poses at the sampled step equal the simulator's (Rerun quaternions are xyzw).
    sample = steps_run // 2 if steps_run >= 12 else None
    if sample:
        for b, body_path in zip(scene.body_ids, scene.body_paths):
            rows = _rows(chunks["/" + body_path], "Transform3D:translation")
            np.testing.assert_allclose(_latest(rows, sample)[0], xpos[b], atol=1e-5)
            quats = _rows(chunks["/" + body_path], "Transform3D:quaternion")
            np.testing.assert_allclose(_latest(quats, sample)[0], np.roll(xquat[b], -1), atol=1e-5)

    # Intent classes come with their names.
    context = _static(chunks["/world/intent"], "AnnotationContext:context")[0][0]
    assert [c["class_description"]["info"]["label"] for c in context] == list(env.intents)


def test_record_episodes_logs_intents_attention_and_metrics(tmp_path):
    env = make_env("navigation", n_agents=4, seed=1, max_steps=10)
    path = tmp_path / "nav.rrd"
    C = len(env.intents)
    rng = np.random.default_rng(0)

    class FakeLearner:
        """A policy that keeps predicted intention distributions, as a trained checkpoint does."""

        last_intent_probs = None

        def __call__(self, e):
            self.last_intent_probs = rng.dirichlet(np.ones(C), size=e.n_agents)
            return random_policy(e)

    with viz.ReplayRecorder(path, env, flush_every=3) as rec:
        stats = viz.record_episodes(rec, env, FakeLearner(), episodes=2, seed=1)
        rec.log_attention(rng.random((4, 4)), threshold=0.5)
        rec.log_metrics({"eval/tsr": 0.5, "intent/accuracy": 0.7, "agea/weight/agent_3": 0.25, "agea/phi": -1.0})
        total = rec.step
    assert len(stats) == 2 and total > 0
    chunks = viz.read_replay(path)
    for name in ("eval/tsr", "intent/accuracy", "agea/weight/agent_3", "agea/phi", "intent/step_accuracy"):
        assert f"/{name}" in chunks, name
    for intent in env.intents:
        rows = _rows(chunks[f"/intent/prob/robot_2/{intent}"], "Scalars:scalars")
        assert len(rows) == total
    true = _rows(chunks["/world/intent/true"], "Points3D:class_ids")
    predicted = _rows(chunks["/world/intent/predicted"], "Points3D:class_ids")
    assert len(true) == len(predicted) == total
    assert all(0 <= k < C for _, ids in true for k in ids)
    edges = _rows(chunks["/world/attention"], "LineStrips3D:strips")
    assert len(edges) == 1
    assert len(_rows(chunks["/reward/team"], "Scalars:scalars")) == total
    # The episode timeline: each reward row names its episode.
    episodes = {
        e for chunk in chunks["/reward/team"] for e in chunk.to_record_batch().column("episode").to_pylist()
    }
    assert episodes == {0, 1}


@pytest.mark.filterwarnings("ignore:RRD file has no footer")
def test_killed_recording_is_readable_up_to_the_last_flush(tmp_path):
    path = tmp_path / "killed.rrd"
    script = textwrap.dedent(
        f"""
        import os, sys, time
        os.environ["RERUN"] = "on"
        from iso_mj import make_env
        from iso_mj.worlds.scripted import random_policy
        from iso_mj.viz.rerun import ReplayRecorder
        env = make_env("navigation", n_agents=3, seed=0, max_steps=100000)
        rec = ReplayRecorder({str(path)!r}, env, flush_every=5, flush_seconds=1e9)
        env.reset(seed=0); rec.on_reset(env)
        flushed = 0
        while True:
            _, rewards, _, _, infos = env.step(random_policy(env))
            rec.on_step(env, rewards, infos)
            if rec.flushed_steps != flushed:
                flushed = rec.flushed_steps
                print(flushed, flush=True)
            time.sleep(0.002)
        """
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", script], stdout=subprocess.PIPE, text=True, cwd=ROOT,
        env={**os.environ, "RERUN": "on"},
    )
    flushed = 0
    deadline = time.monotonic() + 45
    try:
        while flushed < 20 and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            flushed = int(line)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait()
    assert flushed >= 20, "the recording subprocess did not get going"
    assert not path.exists()  # a killed recording never takes the replay's name (atomic rename on close)
    chunks = viz.read_replay(viz.partial_path(path))  # no footer: the stream reader still reads it
    steps = [at for at, _ in _rows(chunks["/reward/team"], "Scalars:scalars")]
    assert steps[: flushed] == list(range(1, flushed + 1))
    assert "/world/bodies/robot_0/body" in chunks


def test_bad_paths_are_clear_errors_and_write_nothing(tmp_path):
    env = make_env("navigation", n_agents=2, seed=0)
    missing = tmp_path / "no_such_folder" / "replay.rrd"
    with pytest.raises(ValueError, match="no_such_folder"):
        viz.ReplayRecorder(missing, env)
    assert not missing.parent.exists()
    with pytest.raises(ValueError, match=r"\.rrd"):
        viz.ReplayRecorder(tmp_path / "replay.txt", env)
    assert not (tmp_path / "replay.txt").exists()

    if os.geteuid() == 0:  # root writes anywhere a mode allows nothing; /proc refuses new files
        locked = Path("/proc/iso_mj_replay.rrd")
    else:
        folder = tmp_path / "locked"
        folder.mkdir()
        folder.chmod(0o500)
        locked = folder / "replay.rrd"
    with pytest.raises(PermissionError, match=str(locked)):
        viz.ReplayRecorder(locked, env)
    assert not locked.exists()
    assert list(tmp_path.iterdir()) == [] or all(p.name == "locked" for p in tmp_path.iterdir())


def test_rerun_off_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setenv("RERUN", "off")
    with pytest.raises(RuntimeError, match="RERUN"):
        viz.ReplayRecorder(tmp_path / "x.rrd", make_env("navigation", n_agents=2, seed=0))


def test_body_paths_never_nest_transforms():
    paths = viz.body_entity_paths(["robot_0/body", "robot_0/body/arm", "target_0"])
    assert paths[0] == "world/bodies/robot_0/body"
    assert paths[2] == "world/bodies/target_0"
    assert not paths[1].startswith(paths[0] + "/")


def test_cli_record_and_replay(tmp_path):
    from typer.testing import CliRunner

    from iso_mj.cli import app

    runner = CliRunner(env={"COLUMNS": "400"})
    out = tmp_path / "replay.rrd"
    result = runner.invoke(
        app, ["record", "--scenario", "navigation", "--agents", "3", "--policy", "random", "--episodes", "1",
              "--seed", "0", "--out", str(out), "--set", "max_steps=8"],
        env={"RERUN": "on"},
    )
    assert result.exit_code == 0, result.output
    assert out.exists() and "iso-mj replay" in result.output
    assert len(_rows(viz.read_replay(out)["/reward/team"], "Scalars:scalars")) == 8

    result = runner.invoke(app, ["record", "--out", str(tmp_path / "nope" / "r.rrd")], env={"RERUN": "on"})
    assert result.exit_code == 2 and "does not exist" in result.output

    result = runner.invoke(app, ["replay", str(tmp_path / "missing.rrd")])
    assert result.exit_code == 2 and "no replay file" in result.output
    result = runner.invoke(app, ["replay", str(out)], env={"DISPLAY": "", "WAYLAND_DISPLAY": ""})
    assert result.exit_code == 0 and f"rerun {out}" in result.output


def test_training_log_is_a_runner_subscriber(tmp_path):
    log = viz.TrainingLog(tmp_path / "train.rrd")
    log.on_train_step({"env_steps": 10, "metrics": {"agea/phi": -1.5, "loss": 0.3}, "steps_per_s": 100.0})
    for k, tsr in enumerate((0.2, 0.6)):
        log.on_eval({"env_steps": 100 * (k + 1), "tsr": tsr, "acr": -3.0, "intent_accuracy": None,
                     "agea/weight/agent_3": 0.25, "eval": k + 1})
    log.on_end({})
    chunks = viz.read_replay(tmp_path / "train.rrd")
    for name in ("eval/tsr", "eval/acr", "agea/weight/agent_3", "agea/phi", "train/loss"):
        assert f"/{name}" in chunks, sorted(chunks)
    assert "/intent/accuracy" not in chunks  # None is left out
    rows = []
    for chunk in chunks["/eval/tsr"]:
        batch = chunk.to_record_batch()
        rows += zip(batch.column("env_steps").to_pylist(), batch.column("Scalars:scalars").to_pylist())
    assert sorted(rows) == [(100, [0.2]), (200, [0.6])]


def test_train_record_every_writes_readable_eval_replays(tmp_path):
    import json

    from typer.testing import CliRunner

    from iso_mj.cli import app

    tiny = dict(actor_hidden=[16], critic_hidden=[16], gain_hidden=8, gain_heads=2, gain_layers=1,
                rollout_length=16, gain_batch=8)
    args = ["train", "--scenario", "navigation", "--agents", "3", "--steps", "60", "--eval-every", "30",
            "--num-envs", "1", "--record-every", "2", "--out", str(tmp_path / "run"), "--no-progress",
            "--set", "env.max_steps=15", "--set", "run.eval_episodes=1"]
    args += [x for k, v in tiny.items() for x in ("--set", f"{k}={json.dumps(v)}")]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    # Two evaluations, a replay at every second one: exactly eval_002.
    replays = sorted((tmp_path / "run" / "replays").glob("*.rrd"))
    assert [p.name for p in replays] == ["eval_002.rrd"]
    chunks = viz.read_replay(replays[0])
    assert len(_rows(chunks["/reward/team"], "Scalars:scalars")) == 15  # one greedy episode of max_steps
    assert any(path.startswith("/intent/prob/robot_0/") for path in chunks)  # GAIN's predictions went in
