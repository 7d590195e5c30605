"""Labelled data sets: complete, readable, atomic."""

import numpy as np
import pytest

from iso_mj import make_env
from iso_mj.worlds.navigation.heuristic import navigation_heuristic
from iso_mj.intent.dataset import DatasetError, collect_dataset, load_dataset, save_dataset


@pytest.fixture(scope="module")
def dataset():
    env = make_env("navigation", n_agents=4)
    return collect_dataset(env, navigation_heuristic, episodes=3, seed=0, policy_name="heuristic")


def test_collected_dataset_is_complete_and_consistent(dataset):
    S = len(dataset)
    assert S > 100  # a few hundred steps of navigation
    assert dataset.obs.shape == (S, 4, 31) and dataset.obs.dtype == np.float32
    assert dataset.labels.shape == dataset.alive.shape == (S, 4)
    assert dataset.state.shape[0] == S and dataset.positions.shape == (S, 4, 2)
    assert sorted(set(dataset.episode.tolist())) == [0, 1, 2]
    # Labels exactly where robots are in play; every label names an intent.
    assert ((dataset.labels >= 0) == dataset.alive).all()
    assert dataset.labels.max() < len(dataset.intents) == 4
    # Steps restart at 0 with each episode.
    starts = np.flatnonzero(dataset.step == 0)
    np.testing.assert_array_equal(dataset.episode[starts], [0, 1, 2])
    assert {"velocity", "goal", "nearest_distance"} <= set(dataset.infos)


def test_round_trip(dataset, tmp_path):
    path = save_dataset(dataset, tmp_path / "nav.npz")
    back = load_dataset(path)
    for key in ("obs", "state", "actions", "labels", "alive", "episode", "step", "positions"):
        np.testing.assert_array_equal(getattr(back, key), getattr(dataset, key))
    np.testing.assert_array_equal(back.infos["goal"], dataset.infos["goal"])
    assert back.meta == dataset.meta and back.intents == ["Navigate", "Avoid", "Wait", "Replan"]


def test_crash_while_writing_keeps_the_old_file_and_leaves_no_temp(dataset, tmp_path, monkeypatch):
    path = save_dataset(dataset, tmp_path / "nav.npz")
    before = path.read_bytes()

    def crash(*args, **kwargs):
        args[0].write(b"PK\x03\x04 half a zip")
        raise KeyboardInterrupt("killed mid-write")

    monkeypatch.setattr(np, "savez_compressed", crash)
    with pytest.raises(KeyboardInterrupt):
        save_dataset(dataset, path)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["nav.npz"]
    assert len(load_dataset(path)) == len(dataset)


def test_bad_paths_and_files_are_clear_errors(dataset, tmp_path):
    with pytest.raises(DatasetError, match="does not exist"):
        save_dataset(dataset, tmp_path / "missing" / "x.npz")
    with pytest.raises(DatasetError, match="no data set"):
        load_dataset(tmp_path / "none.npz")
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"not a zip")
    with pytest.raises(DatasetError, match="not a readable"):
        load_dataset(garbage)
    partial = tmp_path / "partial.npz"
    np.savez(partial, obs=np.zeros(3))
    with pytest.raises(DatasetError, match="missing keys"):
        load_dataset(partial)


def test_env_labels_follow_the_rules():
    env = make_env("navigation", n_agents=2, n_obstacles=0)
    env.reset(seed=0)
    env.set_layout(starts=[[-5.0, 0.0], [5.0, 5.0]], goals=[[5.0, 0.0], [5.0, -5.0]])
    seen = []
    for _ in range(6):
        _, _, _, _, infos = env.step({"robot_0": 1, "robot_1": 0})  # 0 drives to its goal, 1 stays
        seen.append((env.intents[infos["robot_0"]["intent"]], env.intents[infos["robot_1"]["intent"]]))
    assert seen[-1] == ("Navigate", "Wait")
