"""Videos (.mp4) of episodes and the camera stream of a Rerun replay, from env.render()."""

import os

import imageio_ffmpeg
import numpy as np
import pytest

from iso_mj.atomic import partial_path
from iso_mj.worlds import make_env
from iso_mj.worlds.registry import WORLDS
from iso_mj.viz.video import VideoFrames, VideoWriter, record_video

HEURISTIC = WORLDS["navigation"].heuristic


def _env(**kwargs):
    return make_env("navigation", n_agents=3, max_steps=20, render_mode="rgb_array", **kwargs)


def read_video(path):
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = reader.__next__()
    frames = [np.frombuffer(f, dtype=np.uint8).reshape(meta["size"][1], meta["size"][0], 3) for f in reader]
    return meta, frames


def test_record_video_writes_one_frame_per_reset_and_step(tmp_path):
    env = _env()
    path = tmp_path / "episodes.mp4"
    steps = []

    def counted(e):
        steps.append(e.step_count)
        return HEURISTIC(e)

    writer = VideoWriter(path, env.metadata["render_fps"])
    stats = record_video(writer, env, counted, episodes=2, seed=0)
    assert len(stats) == 2
    meta, frames = read_video(path)
    assert len(frames) == writer.frames == len(steps) + 2  # each episode's first frame, then one per step
    assert meta["fps"] == pytest.approx(env.metadata["render_fps"])
    assert frames[0].shape == (480, 480, 3)
    assert np.abs(frames[0].astype(int) - frames[10].astype(int)).mean() > 0.05  # robots moved
    assert not partial_path(path).exists()


def test_a_bad_video_path_fails_before_anything_is_written(tmp_path):
    env = _env()
    for bad, message in ((tmp_path / "x.avi", "must end in .mp4"), (tmp_path / "no" / "x.mp4", "does not exist"),
                         (tmp_path, "must end in .mp4")):
        with pytest.raises(ValueError, match=message):
            VideoWriter(bad, 10)
    (tmp_path / "dir.mp4").mkdir()
    with pytest.raises(ValueError, match="it is a folder"):
        VideoWriter(tmp_path / "dir.mp4", 10)
    with pytest.raises(ValueError, match="render_mode='rgb_array'"):
        VideoFrames(VideoWriter(tmp_path / "y.mp4", 10), make_env("navigation", n_agents=2))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dir.mp4"]


def test_a_recording_that_fails_keeps_the_old_video_and_leaves_no_partial_file(tmp_path):
    path = tmp_path / "v.mp4"
    path.write_bytes(b"the old video")
    calls = {"n": 0}

    def failing(env):
        calls["n"] += 1
        if calls["n"] > 5:
            raise RuntimeError("policy broke")
        return HEURISTIC(env)

    with pytest.raises(RuntimeError, match="policy broke"):
        record_video(VideoWriter(path, 10), _env(), failing, episodes=1, seed=0)
    assert path.read_bytes() == b"the old video"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["v.mp4"]


def test_frames_of_another_size_or_type_are_refused(tmp_path):
    with VideoWriter(tmp_path / "v.mp4", 10) as writer:
        writer.append(np.zeros((64, 96, 3), np.uint8))
        with pytest.raises(ValueError, match="the first was"):
            writer.append(np.zeros((64, 64, 3), np.uint8))
        with pytest.raises(ValueError, match=r"\(H, W, 3\) uint8"):
            writer.append(np.zeros((64, 96, 3), np.float32))
    assert read_video(tmp_path / "v.mp4")[1][0].shape == (64, 96, 3)


def test_a_replay_can_carry_the_camera_stream(tmp_path, monkeypatch):
    monkeypatch.setenv("RERUN", "on")
    from iso_mj.viz.rerun import ReplayRecorder, read_replay, record_episodes

    env = _env()
    with pytest.raises(ValueError, match="render_mode='rgb_array'"):
        ReplayRecorder(tmp_path / "no.rrd", make_env("navigation", n_agents=2), camera=True)
    path = tmp_path / "cam.rrd"
    with ReplayRecorder(path, env, camera=True) as recorder, VideoWriter(tmp_path / "v.mp4", 10) as writer:
        record_episodes(recorder, env, HEURISTIC, episodes=1, seed=0, subscribers=[VideoFrames(writer, env)])
    chunks = read_replay(path)
    blobs = [chunk for chunk in chunks["/camera/overview"]]
    rows = sum(len(chunk) for chunk in blobs)
    assert rows == recorder.step + 1 == writer.frames  # the reset frame, then one per step
    plain = tmp_path / "plain.rrd"
    with ReplayRecorder(plain, env) as recorder:
        record_episodes(recorder, env, HEURISTIC, episodes=1, seed=0)
    assert "/camera/overview" not in read_replay(plain)
    # JPEG keeps the stream small: well under the raw 480 x 480 x 3 bytes a frame.
    assert os.path.getsize(path) - os.path.getsize(plain) < 0.2 * rows * 480 * 480 * 3


# --------------------------------------------------------------------------- iso-mj record --video

def _record(*args):
    from typer.testing import CliRunner

    from iso_mj.cli import app

    return CliRunner().invoke(app, ["record", "--agents", "2", "--episodes", "1", "--set", "max_steps=8", *args])


def test_record_video_alone_writes_only_the_video(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = _record("--video", "v.mp4")
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["v.mp4"]  # no replay.rrd
    assert "frames of 480 x 480" in result.output
    assert len(read_video(tmp_path / "v.mp4")[1]) == 9  # the reset, then 8 steps


def test_record_video_beside_a_replay_with_its_camera_stream(tmp_path, monkeypatch):
    monkeypatch.setenv("RERUN", "on")
    from iso_mj.viz.rerun import read_replay

    result = _record("--out", str(tmp_path / "r.rrd"), "--video", str(tmp_path / "v.mp4"), "--camera")
    assert result.exit_code == 0, result.output
    assert sum(len(c) for c in read_replay(tmp_path / "r.rrd")["/camera/overview"]) == 9
    assert len(read_video(tmp_path / "v.mp4")[1]) == 9


def test_record_with_a_bad_video_path_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.setenv("RERUN", "on")
    result = _record("--out", str(tmp_path / "r.rrd"), "--video", str(tmp_path / "missing" / "v.mp4"))
    assert result.exit_code == 2 and "folder" in result.output and "does not exist" in result.output
    result = _record("--out", str(tmp_path / "r.rrd"), "--video", str(tmp_path / "v.gif"))
    assert result.exit_code == 2 and "must end in .mp4" in result.output
    result = _record("--video", str(tmp_path / "v.mp4"), "--camera")
    assert result.exit_code == 2 and "--camera puts camera images in the .rrd replay" in result.output
    assert list(tmp_path.iterdir()) == []
