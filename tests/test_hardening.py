"""Issue 15, hardening: each class of bad input or fault a hostile or careless user tried.

Security (checkpoints never run code; the viewer stays on this machine), physics that fails
loudly, config values checked for sanity, run folders that lose nothing, and errors a user
can read (one line on stderr, exit 2).
"""

from __future__ import annotations

import builtins
import errno
import json
import os
import pickle
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from iso_mj.cli import app
from iso_mj.config import ConfigError
from iso_mj.worlds import make_env
from iso_mj.experiment.checkpoints import FORMAT, VERSION, CheckpointError, load_checkpoint, save_checkpoint
from iso_mj.sim import PhysicsError, PlacementError

ROOT = Path(__file__).resolve().parents[1]
cli = CliRunner()
TRAIN = ["train", "--scenario", "navigation", "--agents", "2", "--algo", "random", "--steps", "20",
         "--eval-every", "10", "--num-envs", "1", "--no-progress",
         "--set", "env.max_steps=6", "--set", "run.eval_episodes=1"]


def one_error_line(result, *needles: str) -> str:
    """The single stderr line of a failed command (exit 2), checked to contain `needles`."""
    assert result.exit_code == 2, (result.exit_code, result.output, result.exception)
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


# --------------------------------------------------------------------------- security: checkpoints


class _Evil:
    """Unpickling this creates the file `marker`: what a crafted checkpoint would do."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (builtins.open, (self.marker, "w"))


def _crafted(path: Path, marker: Path, kind: str) -> Path:
    payload = {"format": FORMAT, "version": VERSION, "learner": "random", "learner_config": {}, "spec": {},
               "learner_state": {}, "runner": {}, "x": _Evil(marker)}
    path.parent.mkdir(parents=True, exist_ok=True)
    if kind == "torch":
        torch.save(payload, path)
    else:
        with open(path, "wb") as f:
            pickle.dump(payload, f, protocol=2)
    return path


@pytest.mark.parametrize("kind", ["torch", "pickle"])
@pytest.mark.parametrize("command", ["env", "record", "labels collect", "train --resume", "gain eval"])
def test_a_crafted_checkpoint_runs_nothing_on_any_load_path(tmp_path, command, kind):
    marker = tmp_path / "pwned"
    evil = _crafted(tmp_path / "run" / "checkpoint.pt", marker, kind)
    data = tmp_path / "data.npz"
    if command == "gain eval":  # a real data set, so that only the checkpoint can fail
        assert cli.invoke(app, ["labels", "collect", "-s", "navigation", "-n", "2", "-e", "1",
                                "--set", "max_steps=5", "--out", str(data)]).exit_code == 0
    args = {
        "env": ["env", "navigation", "-n", "2", "-e", "1", "--policy", str(evil)],
        "record": ["record", "-s", "navigation", "-n", "2", "-e", "1", "--policy", str(evil),
                   "--out", str(tmp_path / "r.rrd")],
        "labels collect": ["labels", "collect", "-s", "navigation", "-n", "2", "-e", "1", "--policy", str(evil),
                           "--out", str(tmp_path / "d.npz")],
        "train --resume": [*TRAIN, "--out", str(evil.parent), "--resume"],
        "gain eval": ["gain", "eval", "--checkpoint", str(evil), "--data", str(data)],
    }[command]
    result = cli.invoke(app, args)
    assert not marker.exists(), "loading the checkpoint ran its code"
    one_error_line(result, str(evil), "nothing in it was run")


def test_checkpoints_keep_numpy_state_bit_for_bit(tmp_path):
    rng = np.random.default_rng(7)
    rng.random(3)
    state = {"buffer": {"obs": np.arange(12, dtype=np.float16).reshape(3, 4), "mask": np.array([True, False]),
                        "ptr": 5, "size": np.int64(9)},
             "np_rng": rng.bit_generator.state, "mt": np.random.MT19937(3).state, "scale": np.float32(0.1),
             "tuple": (1, 2.5, None), "t": torch.arange(3)}
    save_checkpoint(tmp_path / "c.pt", {"learner": "random", "learner_config": {}, "spec": {}, "runner": {},
                                        "learner_state": state})
    back = load_checkpoint(tmp_path / "c.pt")["learner_state"]
    assert back["buffer"]["obs"].dtype == np.float16 and np.array_equal(back["buffer"]["obs"], state["buffer"]["obs"])
    assert back["buffer"]["mask"].tolist() == [True, False] and back["buffer"]["size"] == 9
    assert type(back["scale"]) is np.float32 and back["scale"] == np.float32(0.1)
    again = np.random.default_rng()
    again.bit_generator.state = back["np_rng"]
    assert again.random() == rng.random()
    mt = np.random.MT19937()
    mt.state = back["mt"]
    assert mt.random_raw() == np.random.MT19937(3).random_raw()
    assert back["tuple"] == (1, 2.5, None) and torch.equal(back["t"], torch.arange(3))
    with pytest.raises(TypeError, match="learner_state.bad"):  # nothing that could not be loaded back
        save_checkpoint(tmp_path / "d.pt", {"learner_state": {"bad": object()}})
    assert not (tmp_path / "d.pt").exists()


# --------------------------------------------------------------------------- security: the viewer


def test_replay_viewer_binds_localhost_with_analytics_off(tmp_path, monkeypatch):
    from iso_mj.viz import rerun as viz

    replay = tmp_path / "r.rrd"
    replay.write_bytes(b"")
    fake = tmp_path / "bin" / "rerun"
    fake.parent.mkdir()
    fake.write_text("#!/bin/sh\nexit 0\n")
    fake.chmod(0o755)
    launched = {}

    class FakePopen:
        def __init__(self, command, **kw):
            launched.update(command=command, env=kw.get("env"))

    monkeypatch.setattr(subprocess, "Popen", FakePopen)
    monkeypatch.setenv("PATH", f"{fake.parent}{os.pathsep}{os.environ['PATH']}")
    monkeypatch.setenv("DISPLAY", ":0")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    result = cli.invoke(app, ["replay", str(replay)])
    assert result.exit_code == 0, result.output
    command = launched["command"]
    assert command[command.index("--bind") + 1] == "127.0.0.1" and command[-1] == str(replay)
    config = Path(launched["env"]["XDG_CONFIG_HOME"]) / "rerun" / "analytics.json"
    assert json.loads(config.read_text())["analytics_enabled"] is False
    assert str(tmp_path / "cache") in launched["env"]["XDG_DATA_HOME"]  # the user's own Rerun data untouched
    monkeypatch.undo()
    real = shutil.which("rerun", path=str(Path(sys.executable).parent))
    if real:  # Rerun itself reads that config as "analytics off"
        shown = subprocess.run([real, "analytics", "config"], env=viz.viewer_env(tmp_path / "cache2"),
                               capture_output=True, text=True, timeout=60)
        assert json.loads(shown.stdout)["analytics_enabled"] is False, shown.stdout


@pytest.mark.skipif(shutil.which("strace") is None, reason="needs strace")
def test_off_screen_record_and_replay_open_no_socket(tmp_path):
    out = tmp_path / "r.rrd"
    env = {**os.environ, "DISPLAY": "", "WAYLAND_DISPLAY": "", "RERUN": "on"}
    for args in (["record", "-s", "navigation", "-n", "2", "-e", "1", "--set", "max_steps=5", "--out", str(out)],
                 ["replay", str(out)]):
        log = tmp_path / "strace.log"
        done = subprocess.run(["strace", "-f", "-qq", "-e", "trace=connect,bind,listen", "-o", str(log),
                               sys.executable, "-m", "iso_mj", *args], cwd=ROOT, env=env, capture_output=True,
                              text=True, timeout=300)
        assert done.returncode == 0, done.stderr
        calls = [line for line in log.read_text().splitlines() if "AF_INET" in line]
        assert not calls, calls


@pytest.mark.skipif(shutil.which("strace") is None or shutil.which("rerun", path=str(Path(sys.executable).parent)) is None,
                    reason="needs strace and the rerun binary")
def test_the_real_viewer_listens_on_localhost_only_and_records_no_analytics(tmp_path, monkeypatch):
    """Rerun's own viewer (headless: no display here), started as `iso-mj replay` starts it."""
    from iso_mj.viz import rerun as viz

    replay = tmp_path / "r.rrd"
    env = {**os.environ, "DISPLAY": "", "WAYLAND_DISPLAY": "", "RERUN": "on"}
    subprocess.run([sys.executable, "-m", "iso_mj", "record", "-s", "navigation", "-n", "2", "-e", "1",
                    "--set", "max_steps=3", "--out", str(replay)], cwd=ROOT, env=env, check=True, capture_output=True)
    monkeypatch.setenv("DISPLAY", ":0")
    command = viz.viewer_command(replay)
    home = tmp_path / "viewer"
    log = tmp_path / "strace.log"
    try:
        subprocess.run(["strace", "-f", "-qq", "-e", "trace=connect,bind,sendto", "-o", str(log),
                        command[0], "--headless", "--port", "auto", *command[1:]],
                       env=viz.viewer_env(home), capture_output=True, timeout=20)
    except subprocess.TimeoutExpired:  # a viewer that renders keeps running: what it did so far counts
        pass
    calls = [line for line in log.read_text().splitlines() if "AF_INET" in line]
    assert any("bind(" in line for line in calls), "the viewer did not get as far as listening"
    assert all('inet_addr("127.0.0.1")' in line for line in calls), calls  # no DNS, nothing beyond localhost
    assert not list(home.rglob("analytics/*.json")), "an analytics event was recorded"


# --------------------------------------------------------------------------- physics that fails loudly


def test_a_diverging_step_raises_physics_error_naming_world_step_and_warning():
    env = make_env("navigation", n_agents=2, seed=0)
    env.reset(seed=0)
    env.step({a: 0 for a in env.agents})
    env.data.qvel[0] = 1e12  # past mjMAXVAL: MuJoCo would reset the state and carry on silently
    with pytest.raises(PhysicsError, match=r"navigation_v0: physics failed at env step 2: mjWARN_BADQVEL") as caught:
        env.step({a: 0 for a in env.agents})
    assert (caught.value.world, caught.value.step, caught.value.warning) == ("navigation_v0", 2, "mjWARN_BADQVEL")
    # the episode is over, cleanly: counted, nothing steps until a reset
    assert env.agents == [] and env.episode_stats["physics_errors"] == 1.0
    with pytest.raises(RuntimeError, match="physics failed.*reset"):
        env.step({})
    env.reset(seed=1)
    env.step({a: 0 for a in env.agents})
    assert env.physics_error is None and "physics_errors" not in env.episode_stats


def test_a_robot_through_a_wall_is_a_physics_error():
    env = make_env("defense", n_agents=2, seed=0)
    env.reset(seed=0)
    env.data.qpos[0] = env.config.arena_size  # robot_0's x, far past the east wall
    with pytest.raises(PhysicsError, match="robot outside the arena.*robot_0"):
        env.step({a: np.zeros(2, np.float32) for a in env.agents})


def test_the_runner_ends_a_diverged_episode_counts_it_and_carries_on(tmp_path):
    from iso_mj.experiment.runner import train

    def diverging(i):
        env = make_env("navigation", n_agents=2, max_steps=8)
        step, calls = env.world.step, [0]

        def poisoned(ctrl):
            calls[0] += 1
            if calls[0] % 5 == 0:
                env.data.qvel[0] = 1e12
            step(ctrl)

        env.world.step = poisoned
        return env

    from iso_mj.learners.base import RandomLearner

    seen = []
    original = RandomLearner.observe
    RandomLearner.observe = lambda self, batch: seen.append(batch)  # what the learner is given
    try:
        summary = train(diverging, "random", {"steps": 30, "num_envs": 1, "eval_every": 30, "eval_episodes": 1},
                        out=tmp_path)
    finally:
        RandomLearner.observe = original
    assert summary["env_steps"] == 30 and summary["physics_errors"] >= 3
    # the failed steps reach the learner with every robot masked out: nothing to learn from
    blank = [b for b in seen if not b.masks.any()]
    assert len(blank) == summary["physics_errors"] and all(not b.rewards.any() for b in blank)


# --------------------------------------------------------------------------- config sanity


@pytest.mark.parametrize("world, values, field", [
    ("collection", {"heavy_mass": float("inf")}, "heavy_mass"),
    ("collection", {"reward_step": float("nan")}, "reward_step"),
    ("collection", {"heavy_mass": 1e12, "light_mass": 1e-12}, "heavy_mass"),
    ("collection", {"timestep": 0.05}, "timestep"),
    ("defense", {"max_force": 200, "max_speed": 10, "timestep": 0.05}, "timestep"),
    ("navigation", {"obstacle_radius": (0.4, float("inf"))}, "obstacle_radius"),
    ("navigation", {"arena_size": 5.0, "obstacle_radius": (0.4, 3.0)}, "obstacle_radius"),
    ("navigation", {"min_start_goal_distance": 40.0}, "min_start_goal_distance"),
    ("collection", {"depot_position": (7.0, 0.0)}, "depot"),
])
def test_config_values_are_checked_for_sanity(world, values, field):
    with pytest.raises(ConfigError, match=field):
        make_env(world, **values)


def test_the_issues_configs_are_refused_at_the_command_line():
    one_error_line(cli.invoke(app, ["env", "collection", "-e", "1", "--set", "heavy_mass=.inf"]), "heavy_mass", "finite")
    one_error_line(cli.invoke(app, ["env", "defense", "-e", "1", "--set", "max_force=200", "--set", "max_speed=10",
                                    "--set", "timestep=0.05"]), "timestep")


def test_a_placement_constraint_is_met_or_refused():
    env = make_env("navigation", n_agents=3, min_start_goal_distance=25.0)  # possible in principle, rarely met
    with pytest.raises(PlacementError, match="min_start_goal_distance"):
        env.reset(seed=0)
    env = make_env("navigation", n_agents=3, min_start_goal_distance=8.0)
    for seed in range(5):
        env.reset(seed=seed)
        starts = np.stack([env.data.qpos[env.physics.qpos_adr[i]] for i in range(3)])
        assert (np.linalg.norm(env.goals - starts, axis=1) >= 8.0).all()


# --------------------------------------------------------------------------- run folders


def test_train_into_an_existing_run_refuses_without_force(tmp_path):
    out = tmp_path / "run"
    assert cli.invoke(app, [*TRAIN, "--out", str(out)]).exit_code == 0
    before = (out / "metrics.jsonl").read_text()
    assert before.count("\n") == 2
    one_error_line(cli.invoke(app, [*TRAIN, "--out", str(out)]), "already holds a run", "--resume", "--force")
    assert (out / "metrics.jsonl").read_text() == before
    assert cli.invoke(app, [*TRAIN, "--out", str(out), "--force", "--seed", "1"]).exit_code == 0
    assert json.loads((out / "config.json").read_text())["run"]["seed"] == 1


def test_a_run_folder_has_one_owner(tmp_path):
    out = tmp_path / "run"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from iso_mj.experiment.run_folder import RunFolder; "
                               f"RunFolder.open({str(out)!r}); print('held', flush=True); time.sleep(60)"],
        cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        line = one_error_line(cli.invoke(app, [*TRAIN, "--out", str(out)]), "in use", f"pid {holder.pid}")
        assert "another --out" in line
    finally:
        holder.kill()
        holder.wait()
    assert cli.invoke(app, [*TRAIN, "--out", str(out)]).exit_code == 0  # the lock died with its owner


def test_a_failed_recording_keeps_the_old_replay(tmp_path, monkeypatch):
    from iso_mj.viz.rerun import ReplayRecorder, partial_path

    monkeypatch.setenv("RERUN", "on")
    path = tmp_path / "replay.rrd"
    path.write_bytes(b"the old replay")
    env = make_env("navigation", n_agents=2, seed=0)
    with pytest.raises(KeyboardInterrupt):
        with ReplayRecorder(path, env) as rec:
            env.reset(seed=0)
            rec.on_reset(env)
            raise KeyboardInterrupt  # a kill mid-recording
    assert path.read_bytes() == b"the old replay"
    assert partial_path(path).exists()  # what was recorded stays readable beside it
    with ReplayRecorder(path, env) as rec:
        env.reset(seed=0)
        rec.on_reset(env)
    assert path.read_bytes() != b"the old replay" and not partial_path(path).exists()


def test_metrics_are_written_atomically_and_stale_temporaries_removed(tmp_path, monkeypatch):
    from iso_mj.experiment import run_folder

    out = tmp_path / "run"
    out.mkdir()
    stale = out / ".checkpoint.pt.k1ll3d.tmp"  # what a kill -9 during a checkpoint write leaves
    stale.write_bytes(b"half a checkpoint")
    assert cli.invoke(app, [*TRAIN, "--out", str(out)]).exit_code == 0
    assert not stale.exists() and not list(out.glob(".*.tmp"))
    folder = run_folder.RunFolder.open(out, resume=True)
    before = (out / "metrics.jsonl").read_text()

    def torn(self, name, text):  # the disk fills up half-way through a write
        with run_folder.atomic_write(self.path / name, "w") as f:
            f.write(text[:5])
            raise OSError(errno.ENOSPC, "No space left on device", str(self.path / name))

    monkeypatch.setattr(run_folder.RunFolder, "write_text", torn)
    with pytest.raises(OSError):
        folder.append_jsonl("metrics.jsonl", {"eval": 3})
    folder.release()
    assert (out / "metrics.jsonl").read_text() == before and not list(out.glob(".*.tmp"))


def test_resume_refuses_a_different_env_learner_or_version_naming_the_field(tmp_path):
    out = tmp_path / "run"
    assert cli.invoke(app, [*TRAIN, "--out", str(out)]).exit_code == 0
    one_error_line(cli.invoke(app, [*TRAIN, "--out", str(out), "--resume", "--set", "env.max_speed=3"]),
                   "env.config.max_speed", "2.0", "3")
    payload = load_checkpoint(out)
    payload["resolved_config"]["versions"]["mujoco"] = "2.0.0"
    save_checkpoint(out / "checkpoint.pt", payload)
    one_error_line(cli.invoke(app, [*TRAIN, "--out", str(out), "--resume", "--steps", "30"]), "versions.mujoco", "2.0.0")


def test_resume_of_a_run_saved_before_a_config_field_existed_counts_it_as_its_default(tmp_path):
    """A new option defaults to the old behaviour, so a run saved without it still resumes,
    unless this run sets it to something else."""
    out = tmp_path / "run"
    train = [*TRAIN, "--out", str(out), "--set", "rollout_length=8"]
    train[train.index("random")] = "mappo"
    assert cli.invoke(app, train).exit_code == 0
    payload = load_checkpoint(out)
    del payload["resolved_config"]["env"]["config"]["reward_progress"]  # as if saved before they came in
    del payload["resolved_config"]["learner_config"]["gamma"]
    save_checkpoint(out / "checkpoint.pt", payload)
    assert cli.invoke(app, [*train, "--resume", "--steps", "30"]).exit_code == 0
    save_checkpoint(out / "checkpoint.pt", payload)
    one_error_line(cli.invoke(app, [*train, "--resume", "--steps", "30", "--set", "env.reward_progress=1.5"]),
                   "env.config.reward_progress", "0.0", "1.5")


def test_resume_brings_back_recent_returns(tmp_path):
    from iso_mj.experiment.runner import Runner

    run = {"steps": 40, "num_envs": 1, "eval_every": 20, "eval_episodes": 1}
    factory = lambda i: make_env("navigation", n_agents=2, max_steps=6)  # noqa: E731
    first = Runner(factory, "random", run, out=tmp_path)
    first.run()
    assert first.recent_returns
    again = Runner(factory, "random", run, out=tmp_path, resume=True)
    again.folder = None
    from iso_mj.experiment.run_folder import RunFolder

    with RunFolder.open(tmp_path, resume=True) as folder:
        again.folder = folder
        again._restore()
    assert again.recent_returns == first.recent_returns


# --------------------------------------------------------------------------- errors a user can read


def test_malformed_set_values_are_one_line():
    one_error_line(cli.invoke(app, ["env", "navigation", "--set", "max_steps"]), "key=value")
    one_error_line(cli.invoke(app, ["env", "navigation", "--set", "obstacle_radius=[0.4,"]), "not valid YAML")
    one_error_line(cli.invoke(app, [*TRAIN[:-4], "--out", "/tmp/never", "--set", "env.n_agents={"]), "not valid YAML")


def test_a_layout_that_cannot_be_placed_is_one_line():
    one_error_line(cli.invoke(app, ["env", "navigation", "-n", "200", "-e", "1", "--set", "arena_size=5"]),
                   "cannot place", "arena_size")


def test_unwritable_and_full_output_folders_are_one_line(tmp_path, monkeypatch):
    if os.geteuid() == 0:  # root writes anywhere: a read-only file system is the real refusal
        target = Path("/proc/iso_mj_run")
    else:
        target = tmp_path / "ro" / "run"
        target.parent.mkdir()
        target.parent.chmod(0o500)
    one_error_line(cli.invoke(app, [*TRAIN, "--out", str(target)]), str(target))
    from iso_mj.experiment import run_folder

    def full(path, mode="wb"):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(run_folder, "atomic_write", full)
    one_error_line(cli.invoke(app, [*TRAIN, "--out", str(tmp_path / "full")]), "disk is full", "free some space")


def test_data_files_full_of_nan_are_one_line(tmp_path):
    data = tmp_path / "data.npz"
    assert cli.invoke(app, ["labels", "collect", "-s", "navigation", "-n", "2", "-e", "1", "--set", "max_steps=5",
                            "--out", str(data)]).exit_code == 0
    with np.load(data) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["obs"] = np.full_like(arrays["obs"], np.nan)
    np.savez(data, **arrays)
    one_error_line(cli.invoke(app, ["labels", "stats", str(data)]), "obs", "finite")
    one_error_line(cli.invoke(app, ["gain", "train", "--data", str(data), "--out", str(tmp_path / "g"), "--epochs", "1"]),
                   "obs", "finite")
