"""Defense labels: DTW + Ward clustering recovers planted clusters, naming
rules, online == batch, and the saved labeller file (round trip, versions,
garbled files, atomic writes)."""

from __future__ import annotations

import os

import numpy as np
import pytest

from iso_mj.intent import (
    DEFENSE_INTENTS,
    FEATURE_NAMES,
    NO_LABEL,
    DefenseClusterLabeller,
    DefenseOnlineLabeller,
    DefenseParams,
    DefenseTrajectory,
    LabellerFileError,
    auto_check_defense,
    defense_features,
    dtw_distances,
    name_windows,
    sliding_windows,
    trajectory_features,
)

INT, PAT, SUP, RET, HOL = (DEFENSE_INTENTS.index(k) for k in ("Intercept", "Patrol", "Support", "Retreat", "Hold"))
TW = 20
DT = 0.1


def family_window(kind: str, rng: np.random.Generator) -> np.ndarray:
    """One synthetic (Tw, 5) feature window of a behaviour family, with a random
    onset (so that DTW's warping matters) and noise."""
    t = np.arange(TW)
    onset = int(rng.integers(0, 6))
    ramp = np.clip(t - onset, 0, None) / (TW - onset)
    noise = lambda s: rng.normal(0, s, TW)  # noqa: E731
    if kind == "Intercept":
        approach = 1.0 * (ramp > 0) + noise(0.05)
        dist = 14 - 8 * ramp + noise(0.1)
        base, speed, sup = 9 + 2 * ramp + noise(0.1), 1.0 + noise(0.05), np.zeros(TW)
    elif kind == "Support":
        approach = 0.8 * (ramp > 0) + noise(0.05)
        dist = 15 - 6 * ramp + noise(0.1)
        base, speed, sup = 9 + 2 * ramp + noise(0.1), 0.8 + noise(0.05), np.ones(TW)
    elif kind == "Retreat":
        approach = -0.9 * (ramp > 0) + noise(0.05)
        dist = 5 + 7 * ramp + noise(0.1)
        base, speed, sup = 10 - 6 * ramp + noise(0.1), 0.9 + noise(0.05), np.zeros(TW)
    elif kind == "Hold":
        approach = noise(0.03)
        dist = 12 + noise(0.2)
        base, speed, sup = 2.5 + noise(0.1), np.abs(noise(0.04)), np.zeros(TW)
    elif kind == "Patrol":
        approach = 0.4 * np.sin(2 * np.pi * (t + onset) / TW) + noise(0.05)
        dist = 12 + np.cos(2 * np.pi * (t + onset) / TW) + noise(0.1)
        base, speed, sup = 7 + noise(0.1), 0.7 + noise(0.05), np.zeros(TW)
    else:
        raise ValueError(kind)
    return np.stack([dist, approach, base, speed, sup], axis=-1)


def planted(kinds: tuple[str, ...], per: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    wins = np.stack([family_window(k, rng) for k in kinds for _ in range(per)])
    truth = np.repeat(np.arange(len(kinds)), per)
    order = rng.permutation(len(wins))
    return wins[order], truth[order]


@pytest.fixture(scope="module")
def five_family_labeller() -> DefenseClusterLabeller:
    kinds = ("Intercept", "Patrol", "Support", "Retreat", "Hold")
    wins, _ = planted(kinds, per=30, seed=0)
    return DefenseClusterLabeller(DefenseParams(n_clusters=5)).fit(wins)


def test_intent_tuple_matches_the_paper():
    assert DEFENSE_INTENTS == ("Intercept", "Patrol", "Support", "Retreat", "Hold")


def test_ward_on_dtw_recovers_three_planted_families_and_names_them():
    kinds = ("Intercept", "Hold", "Retreat")
    wins, truth = planted(kinds, per=40, seed=1)
    lab = DefenseClusterLabeller(DefenseParams(n_clusters=3)).fit(wins)
    clusters = lab.fit_clusters_
    # Every cluster is one family and every family one cluster (a bijection).
    table = np.zeros((3, 3), dtype=int)
    np.add.at(table, (truth, clusters), 1)
    assert (np.sort(table, axis=1)[:, :-1] == 0).all(), table
    assert (np.sort(table, axis=0)[:-1] == 0).all(), table
    # The centroid of each family's cluster is named after the family.
    for f, kind in enumerate(kinds):
        c = int(np.argmax(table[f]))
        assert DEFENSE_INTENTS[lab.names[c]] == kind
    # Fresh windows of each family are predicted by nearest centroid.
    new, new_truth = planted(kinds, per=20, seed=2)
    pred = lab.predict(new)
    expect = np.array([DEFENSE_INTENTS.index(k) for k in kinds])[new_truth]
    assert (pred == expect).mean() == 1.0


def test_five_families_get_all_five_names(five_family_labeller):
    lab = five_family_labeller
    assert sorted(lab.names.tolist()) == sorted(range(5))
    kinds = ("Intercept", "Patrol", "Support", "Retreat", "Hold")
    new, truth = planted(kinds, per=20, seed=3)
    expect = np.array([DEFENSE_INTENTS.index(k) for k in kinds])[truth]
    assert (lab.predict(new) == expect).mean() >= 0.98


def test_dtw_is_a_library_distance_and_absorbs_time_shifts():
    rng = np.random.default_rng(4)
    a = family_window("Intercept", rng)
    shifted = np.concatenate([a[:1].repeat(3, 0), a[:-3]])
    other = family_window("Retreat", rng)
    d = dtw_distances(np.stack([a]), np.stack([shifted, other]))
    euclid = np.linalg.norm(a - shifted)
    assert d[0, 0] < 0.5 * euclid  # warping absorbs the shift
    assert d[0, 1] > 5 * d[0, 0]
    sym = dtw_distances(np.stack([a, shifted, other]))
    np.testing.assert_allclose(sym, sym.T)
    np.testing.assert_allclose(np.diag(sym), 0)
    np.testing.assert_allclose(sym[0, 1:], d[0])


def test_tslearn_and_dtaidistance_agree():
    pytest.importorskip("dtaidistance")
    pytest.importorskip("tslearn")
    wins, _ = planted(("Intercept", "Hold"), per=4, seed=5)
    np.testing.assert_allclose(
        dtw_distances(wins, backend="tslearn"), dtw_distances(wins, backend="dtaidistance"), rtol=1e-9
    )


# ---------------------------------------------------------------------------
# Naming rules
# ---------------------------------------------------------------------------


def const_window(dist=10.0, approach=0.0, base=8.0, speed=0.5, support=0.0) -> np.ndarray:
    return np.tile([dist, approach, base, speed, support], (TW, 1)).astype(float)


@pytest.mark.parametrize(
    "window, expect",
    [
        (const_window(approach=0.5, speed=0.6), INT),
        (const_window(approach=-0.5, speed=0.6), RET),
        (const_window(approach=0.1, speed=0.6), PAT),
        (const_window(approach=0.5, speed=0.6, support=1.0), SUP),
        (const_window(base=3.5, speed=0.1), HOL),
        # Precedence: Hold > Support > Intercept.
        (const_window(base=2.0, speed=0.1, approach=0.1, support=1.0), HOL),
        (const_window(approach=0.9, speed=1.0, support=0.6), SUP),
        # Slow but far from the base is not Hold.
        (const_window(base=8.0, speed=0.1), PAT),
        # Support on under support_fraction of the window is not Support.
        (const_window(approach=0.5, speed=0.6, support=0.4), INT),
    ],
)
def test_naming_rules(window, expect):
    assert name_windows(window) == expect
    assert name_windows(window[None])[0] == expect


# ---------------------------------------------------------------------------
# Features from trajectories, online == batch
# ---------------------------------------------------------------------------


def scene(T: int = 80) -> tuple[DefenseTrajectory, np.ndarray]:
    """Five defenders with one behaviour each, one intruder, base at the origin.

    0 chases the intruder (Intercept), 1 follows 0 at 1.5 m (Support),
    2 sits at the base (Hold), 3 runs from the intruder (Retreat), 4 sweeps
    back and forth across the intruder's line of sight (Patrol).
    """
    t = np.arange(T) * DT
    intruder = np.stack([20 - 0.5 * t, np.zeros(T)], -1)[:, None, :]
    pos = np.zeros((T, 5, 2))
    pos[:, 0] = np.stack([4 + 1.0 * t, np.full(T, 2.0)], -1)
    pos[:, 1] = pos[:, 0] - [1.5, 0]
    pos[:, 2] = [1.0, 1.0]
    pos[:, 3] = np.stack([12 - 0.9 * t, np.full(T, -6.0)], -1)
    pos[:, 4] = np.stack([np.full(T, -8.0), 6 * np.sin(0.25 * t)], -1)
    vel = np.gradient(pos, DT, axis=0)
    traj = DefenseTrajectory(pos, vel, intruder, None, np.zeros(2))
    return traj, np.array([INT, SUP, HOL, RET, PAT])


def test_features_of_a_hand_built_scene():
    traj, _ = scene()
    f = trajectory_features(traj)
    assert f.shape == (traj.def_pos.shape[0], 5, len(FEATURE_NAMES))
    t = 10
    np.testing.assert_allclose(f[t, 0, 0], np.linalg.norm(traj.int_pos[t, 0] - traj.def_pos[t, 0]))
    assert f[t, 0, 1] > 0.9  # defender 0 closes at ~1 m/s
    # Defender 3 moves away: its velocity along the unit vector to the intruder.
    u = traj.int_pos[t, 0] - traj.def_pos[t, 3]
    assert f[t, 3, 1] == pytest.approx(traj.def_vel[t, 3] @ u / np.linalg.norm(u))
    assert f[t, 3, 1] < -0.5
    assert f[t, 2, 3] == pytest.approx(0.0) and f[t, 2, 2] == pytest.approx(np.sqrt(2))
    assert f[t, 1, 4] == 1.0 and f[t, 0, 4] == 0.0  # 1 backs up 0, not the other way
    # No alive intruder: fixed distance, no approach, no support.
    g = defense_features(traj.def_pos[t], traj.def_vel[t], traj.int_pos[t], np.array([False]), np.zeros(2))
    assert (g[:, 0] == DefenseParams().no_intruder_distance).all()
    assert (g[:, 1] == 0).all() and (g[:, 4] == 0).all()


def test_scene_labels_and_online_equals_batch():
    traj, expect = scene()
    feats = trajectory_features(traj)
    # Fit on the scene itself: each defender's windows form one behaviour.
    wins = sliding_windows(feats, TW)[TW:].reshape(-1, TW, 5)
    lab = DefenseClusterLabeller(DefenseParams(n_clusters=5)).fit(wins)
    batch = lab.label_trajectory(traj)
    # After the first full window every defender gets its behaviour's name.
    full = batch[TW:]
    assert (full == expect).mean() > 0.95, [np.bincount(full[:, i], minlength=5) for i in range(5)]
    online = DefenseOnlineLabeller(lab, 5)
    got = np.stack([online.step(traj.def_pos[t], traj.def_vel[t], traj.int_pos[t]) for t in range(len(feats))])
    np.testing.assert_array_equal(got, batch)
    # After reset the online labeller starts a new window.
    online.reset()
    np.testing.assert_array_equal(online.step(traj.def_pos[0], traj.def_vel[0], traj.int_pos[0]), batch[0])
    # The auto-check applies the naming rules to each window.
    check = auto_check_defense(feats, batch)
    assert check.pass_rate > 0.95
    wrong = np.roll(batch, 1, axis=1)
    assert auto_check_defense(feats, wrong).pass_rate < 0.1


def test_dead_defenders_and_sliding_window_padding():
    traj, _ = scene(T=30)
    alive = np.ones((30, 5), dtype=bool)
    alive[10:, 3] = False
    traj = DefenseTrajectory(traj.def_pos, traj.def_vel, traj.int_pos, None, np.zeros(2), alive)
    wins, _ = planted(("Intercept", "Hold", "Retreat"), per=10, seed=6)
    lab = DefenseClusterLabeller(DefenseParams(n_clusters=3)).fit(wins)
    out = lab.label_trajectory(traj)
    assert (out[10:, 3] == NO_LABEL).all() and (out[:10, 3] != NO_LABEL).all()
    online = DefenseOnlineLabeller(lab, 5)
    got = np.stack(
        [online.step(traj.def_pos[t], traj.def_vel[t], traj.int_pos[t], None, alive[t]) for t in range(30)]
    )
    np.testing.assert_array_equal(got, out)
    f = trajectory_features(traj)
    w = sliding_windows(f, TW)
    np.testing.assert_array_equal(w[0], np.repeat(f[0][:, None], TW, axis=1))
    np.testing.assert_array_equal(w[25], np.swapaxes(f[6:26], 0, 1))


def test_fit_subsamples_and_validates_shapes():
    wins, _ = planted(("Intercept", "Hold"), per=30, seed=7)
    lab = DefenseClusterLabeller(DefenseParams(n_clusters=2, max_fit_windows=20)).fit(wins)
    assert len(lab.fit_index_) == 20 and len(lab.centroids) == 2
    with pytest.raises(ValueError):
        lab.predict(wins[:, :10])
    with pytest.raises(RuntimeError):
        DefenseClusterLabeller().predict(wins)
    with pytest.raises(ValueError):
        DefenseOnlineLabeller(DefenseClusterLabeller(), 3)


# ---------------------------------------------------------------------------
# Saved labeller
# ---------------------------------------------------------------------------


def test_save_load_round_trip(tmp_path, five_family_labeller):
    lab = five_family_labeller
    path = tmp_path / "defense_labeller.npz"
    lab.save(path)
    back = DefenseClusterLabeller.load(path)
    assert back.params == lab.params
    np.testing.assert_array_equal(back.centroids, lab.centroids)
    np.testing.assert_array_equal(back.names, lab.names)
    new, _ = planted(("Intercept", "Patrol", "Support", "Retreat", "Hold"), per=5, seed=8)
    np.testing.assert_array_equal(back.predict(new), lab.predict(new))
    assert sorted(os.listdir(tmp_path)) == ["defense_labeller.npz"]


def rewrite(path, **changes):
    with np.load(path) as z:
        data = {k: z[k] for k in z.files}
    data.update(changes)
    with open(path, "wb") as f:
        np.savez(f, **data)


def test_wrong_version_kind_or_names_raise_clear_errors(tmp_path, five_family_labeller):
    path = tmp_path / "lab.npz"
    five_family_labeller.save(path)
    rewrite(path, format_version=np.array(99))
    with pytest.raises(LabellerFileError, match="version 99.*reads version 1"):
        DefenseClusterLabeller.load(path)
    five_family_labeller.save(path)
    rewrite(path, kind=np.array("something.else"))
    with pytest.raises(LabellerFileError, match="not a"):
        DefenseClusterLabeller.load(path)
    five_family_labeller.save(path)
    rewrite(path, intents=np.array(["A", "B"]))
    with pytest.raises(LabellerFileError, match="intents"):
        DefenseClusterLabeller.load(path)
    five_family_labeller.save(path)
    rewrite(path, names=np.array([0, 1, 7, 2, 3]))
    with pytest.raises(LabellerFileError, match="inconsistent"):
        DefenseClusterLabeller.load(path)


def test_garbled_and_truncated_files_raise_clear_errors(tmp_path, five_family_labeller):
    junk = tmp_path / "junk.npz"
    junk.write_bytes(np.random.default_rng(0).bytes(500))
    with pytest.raises(LabellerFileError, match="not a readable labeller file"):
        DefenseClusterLabeller.load(junk)
    good = tmp_path / "good.npz"
    five_family_labeller.save(good)
    cut = tmp_path / "cut.npz"
    cut.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(LabellerFileError):
        DefenseClusterLabeller.load(cut)
    with pytest.raises(FileNotFoundError):
        DefenseClusterLabeller.load(tmp_path / "absent.npz")


def test_save_is_atomic(tmp_path, monkeypatch, five_family_labeller):
    path = tmp_path / "lab.npz"
    five_family_labeller.save(path)
    before = path.read_bytes()

    def crash(f, **arrays):
        f.write(b"PK\x03\x04 half a file")
        raise RuntimeError("crash in the middle of writing")

    monkeypatch.setattr(np, "savez", crash)
    with pytest.raises(RuntimeError, match="crash"):
        five_family_labeller.save(path)
    with pytest.raises(RuntimeError, match="crash"):
        five_family_labeller.save(tmp_path / "new.npz")
    monkeypatch.undo()
    # The old file is intact, the new one never appeared, no temporary is left.
    assert path.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["lab.npz"]
    DefenseClusterLabeller.load(path)


def test_nearest_centroid_kernel_is_the_library_argmin_whatever_the_hints():
    """predict's compiled search (hint first, LB_Kim and row abandoning) gives exactly the
    argmin of dtaidistance's DTW distances, on the shipped labeller's 30 centroids."""
    from iso_mj.resources import asset_path

    lab = DefenseClusterLabeller.load(asset_path("labellers/defense_v0.npz"))
    rng = np.random.default_rng(0)
    # Windows near each centroid (where pruning bites) and far from all (where it cannot).
    near = lab.centroids[rng.integers(len(lab.centroids), size=300)] + rng.normal(0, 0.3, (300, TW, 5)) * lab.std
    far = lab.mean + rng.normal(0, 2.0, (200, TW, 5)) * lab.std
    wins = np.concatenate([near, far])
    scaled = (wins - lab.mean) / lab.std
    expect = np.argmin(dtw_distances(scaled, lab.scaled_centroids(), backend="dtaidistance"), axis=1)
    np.testing.assert_array_equal(lab.predict_cluster(wins), expect)
    frames = np.ascontiguousarray(scaled.transpose(1, 0, 2))
    for hints in (np.zeros(len(wins), np.int64), rng.integers(len(lab.centroids), size=len(wins))):
        np.testing.assert_array_equal(lab.nearest_at(frames, np.array([TW - 1]), hints)[0], expect)


def test_features_equal_a_plain_numpy_reading_of_the_rules():
    rng = np.random.default_rng(1)
    T, n, m = 50, 6, 3
    pos, vel = rng.uniform(-8, 8, (T, n, 2)), rng.normal(0, 1, (T, n, 2))
    ipos, ialive = rng.uniform(-8, 8, (T, m, 2)), rng.random((T, m)) < 0.7
    dalive = rng.random((T, n)) < 0.9
    p = DefenseParams()
    got = defense_features(pos, vel, ipos, ialive, np.zeros(2), p, dalive)
    for t in range(T):
        d = np.where(ialive[t], np.linalg.norm(ipos[t][None] - pos[t][:, None], axis=-1), np.inf)
        k = d.argmin(axis=1)
        near = d[np.arange(n), k]
        anyone = ialive[t].any()
        u = (ipos[t][k] - pos[t]) / np.maximum(near, 1e-9)[:, None]
        approach = np.where(anyone, (vel[t] * u).sum(-1), 0.0)
        dist = np.where(anyone, near, p.no_intruder_distance)
        np.testing.assert_allclose(got[t, :, 0], dist)
        np.testing.assert_allclose(got[t, :, 1], approach, atol=1e-12)
        np.testing.assert_allclose(got[t, :, 2], np.linalg.norm(pos[t], axis=-1))
        np.testing.assert_allclose(got[t, :, 3], np.linalg.norm(vel[t], axis=-1))
        for i in range(n):
            lead = [j for j in range(n) if j != i and dalive[t, j] and k[j] == k[i] and dist[j] < dist[i]
                    and approach[j] > p.approach_speed and np.linalg.norm(pos[t, i] - pos[t, j]) < p.support_radius]
            assert got[t, i, 4] == float(anyone and bool(lead))
