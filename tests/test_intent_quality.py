"""Table 2 of a labelled data set (iso_mj.intent.quality) and `iso-mj labels stats`."""

import json

import numpy as np
import pytest

from iso_mj import make_env
from iso_mj.worlds.navigation.heuristic import navigation_heuristic
from iso_mj.intent.dataset import LabelledDataset, collect_dataset, save_dataset
from iso_mj.intent.dtw import DEFENSE_INTENTS, name_windows, sliding_windows
from iso_mj.intent.quality import cluster_agreement, hungarian_mapping, label_agreement
from iso_mj.intent.rules import COLLECTION_INTENTS, NAVIGATE, label_collection
from iso_mj.worlds import label_quality as dataset_quality  # the world's binding, looked up by ds.meta["world"]
from iso_mj.worlds.collection.labels import collection_trajectory
from iso_mj.worlds.defense.labels import defense_dataset_features


@pytest.fixture(scope="module")
def nav():
    env = make_env("navigation", n_agents=4)
    return collect_dataset(env, navigation_heuristic, episodes=3, seed=0, policy_name="heuristic")


@pytest.fixture(scope="module")
def nav_table(nav):
    return dataset_quality(nav, max_windows=300)


def _copy(ds: LabelledDataset, **changes) -> LabelledDataset:
    fields = {k: getattr(ds, k) for k in ("obs", "state", "actions", "labels", "alive", "episode", "step", "positions")}
    fields["infos"] = dict(ds.infos)
    fields["meta"] = dict(ds.meta)
    fields.update(changes)
    return LabelledDataset(**fields)


# --------------------------------------------------------------------------- navigation table


def test_navigation_table_counts_add_up(nav, nav_table):
    q = nav_table
    total = int((nav.labels >= 0).sum())
    assert q["total_labels"] == total > 0
    counts = [row["count"] for row in q["class_distribution"].values()]
    assert sum(counts) == total
    assert list(q["class_distribution"]) == ["Navigate", "Avoid", "Wait", "Replan"]
    assert sum(row["share"] for row in q["class_distribution"].values()) == pytest.approx(1.0)
    for k, row in enumerate(q["class_distribution"].values()):
        assert row["count"] == int((nav.labels == k).sum())


def test_navigation_pass_rate_in_range_and_consistent(nav_table):
    check = nav_table["auto_check"]
    assert check["available"] and check["method"] == "auto_check_navigation"
    assert 0.0 <= check["pass_rate"] <= 1.0
    per = check["per_intent"]
    assert sum(p["n_checked"] for p in per.values()) == check["n_checked"]
    assert sum(p["n_passed"] for p in per.values()) == check["n_passed"]
    assert check["pass_rate"] == pytest.approx(check["n_passed"] / check["n_checked"])
    for p in per.values():
        assert p["pass_rate"] is None if p["n_checked"] == 0 else 0.0 <= p["pass_rate"] <= 1.0


def test_navigate_pass_rate_equals_independent_recount(nav, nav_table):
    # Navigate passes when the goal distance shrinks over the next 2 steps, the
    # robot in play throughout; counted here with plain loops over episodes.
    checked = passed = 0
    for ep in np.unique(nav.episode):
        rows = np.flatnonzero(nav.episode == ep)
        rows = rows[np.argsort(nav.step[rows])]
        dgoal = np.linalg.norm(nav.infos["goal"][rows] - nav.positions[rows], axis=-1)
        alive, labels = nav.alive[rows], nav.labels[rows]
        for t in range(len(rows) - 2):
            for i in range(nav.labels.shape[1]):
                if labels[t, i] == NAVIGATE and alive[t : t + 3, i].all():
                    checked += 1
                    passed += bool(dgoal[t + 2, i] < dgoal[t, i])
    got = nav_table["auto_check"]["per_intent"]["Navigate"]
    assert got["n_checked"] == checked > 0
    assert got["n_passed"] == passed
    assert got["pass_rate"] == pytest.approx(passed / checked)


def test_navigation_agreement_against_dtw_clusters(nav_table):
    a = nav_table["agreement"]
    assert a["available"] and "DTW + Ward" in a["labeller_b"]
    assert a["n"] == min(300, nav_table["total_labels"])
    assert 0.0 <= a["agreement"] <= 1.0
    assert a["kappa"] is None or -1.0 <= a["kappa"] <= 1.0
    assert set(a["mapping"].values()) <= set(nav_table["intents"])
    json.dumps(nav_table, allow_nan=False)  # plain JSON, no NaN


# --------------------------------------------------------------------------- agreement on planted labels


def test_identical_labels_agree_fully():
    labels = np.random.default_rng(0).integers(0, 4, 500)
    out = label_agreement(labels, labels)
    assert out["agreement"] == 1.0 and out["kappa"] == pytest.approx(1.0) and out["n"] == 500


def test_permuted_cluster_naming_is_recovered():
    rng = np.random.default_rng(1)
    labels = rng.integers(0, 4, 400)
    perm = np.array([2, 0, 3, 1])  # label k lands in cluster perm[k]
    clusters = perm[labels]
    assert label_agreement(labels, clusters)["agreement"] < 0.5
    out = cluster_agreement(labels, clusters)
    assert out["agreement"] == 1.0 and out["kappa"] == pytest.approx(1.0)
    assert out["mapping"] == {int(perm[k]): k for k in range(4)}
    # With 10% of the windows in a wrong cluster the mapping still holds.
    noisy = clusters.copy()
    flip = rng.random(400) < 0.1
    noisy[flip] = rng.integers(0, 4, flip.sum())
    assert hungarian_mapping(labels, noisy) == out["mapping"]
    assert 0.85 < cluster_agreement(labels, noisy)["agreement"] < 1.0


def test_more_clusters_than_labels_all_mapped():
    labels = np.array([0, 0, 0, 1, 1, 1])
    clusters = np.array([5, 5, 7, 9, 9, 9])
    mapping = hungarian_mapping(labels, clusters)
    assert mapping == {5: 0, 9: 1, 7: 0}
    assert cluster_agreement(labels, clusters)["agreement"] == 1.0


def test_kappa_undefined_for_one_class():
    out = label_agreement(np.zeros(10, int), np.zeros(10, int))
    assert out["agreement"] == 1.0 and out["kappa"] is None
    assert label_agreement(np.zeros(0, int), np.zeros(0, int))["agreement"] is None


# --------------------------------------------------------------------------- unavailable checks


def test_unknown_world_is_unavailable(nav):
    q = dataset_quality(_copy(nav, meta={**nav.meta, "world": "warehouse"}))
    assert q["total_labels"] == int((nav.labels >= 0).sum())  # still counted
    for section in ("auto_check", "agreement"):
        assert q[section]["available"] is False and "warehouse" in q[section]["reason"]
        assert "pass_rate" not in q[section] and "agreement" not in q[section]


def test_missing_info_key_is_unavailable(nav):
    infos = {k: v for k, v in nav.infos.items() if k != "goal"}
    q = dataset_quality(_copy(nav, infos=infos))
    assert q["auto_check"]["available"] is False and "info_goal" in q["auto_check"]["reason"]
    assert q["agreement"]["available"] is False and "info_goal" in q["agreement"]["reason"]


def test_no_labels_is_unavailable(nav):
    q = dataset_quality(_copy(nav, labels=np.full_like(nav.labels, -1)))
    assert q["total_labels"] == 0
    assert all(row["share"] is None for row in q["class_distribution"].values())
    assert q["auto_check"]["available"] is False and q["agreement"]["available"] is False
    assert q["unlabelled_in_play"] == int(nav.alive.sum())


def test_labels_outside_intents_are_unavailable(nav):
    labels = nav.labels.copy()
    labels[0, 0] = 9
    q = dataset_quality(_copy(nav, labels=labels))
    assert q["auto_check"]["available"] is False and "not indices" in q["auto_check"]["reason"]


# --------------------------------------------------------------------------- collection and defense on hand-built data


def _dataset(world, intents, positions, infos, labels):
    T, n = labels.shape
    return LabelledDataset(
        obs=np.zeros((T, n, 1), np.float32), state=np.zeros((T, 1), np.float32),
        actions=np.zeros((T, n), np.int64), labels=labels, alive=np.ones((T, n), bool),
        episode=np.zeros(T, np.int64), step=np.arange(T), positions=positions.astype(np.float32),
        infos=infos, meta={"world": world, "intents": list(intents), "n_agents": n},
    )


def test_collection_rules_against_proximity_only():
    # Robot 0 drives to resource 0 at (5, 0); robot 1 drives away from everything
    # (Explore by the rules, Collect by proximity, which ignores the heading).
    T, R = 30, 2
    t = np.arange(T) * 0.1
    pos = np.stack([np.stack([t, np.zeros(T)], -1), np.stack([-2 - t, np.full(T, 4.0)], -1)], axis=1)
    vel = np.broadcast_to(np.array([[1.0, 0.0], [-1.0, 0.0]]), (T, 2, 2)).copy()
    res = np.broadcast_to(np.array([[5.0, 0.0], [6.0, 6.0]]), (T, 2, R, 2)).copy()
    infos = {
        "velocity": vel, "heading": np.broadcast_to(np.array([0.0, np.pi]), (T, 2)).copy(),
        "grip": np.full((T, 2), -1), "resource_positions": res,
        "delivered": np.zeros((T, 2, R), bool), "depot": np.zeros((T, 2, 2)),
    }
    ds = _dataset("collection", COLLECTION_INTENTS, pos, infos, np.zeros((T, 2), np.int64))
    rules = label_collection(collection_trajectory(ds, np.arange(T)))
    ds.labels = rules
    q = dataset_quality(ds)
    assert q["auto_check"]["available"] and 0.0 <= q["auto_check"]["pass_rate"] <= 1.0
    a = q["agreement"]
    assert a["available"] and "proximity only" in a["labeller_b"]
    assert (rules[:, 1] == COLLECTION_INTENTS.index("Explore")).all()
    assert a["agreement"] == pytest.approx(0.5)  # robot 0 agrees, robot 1 does not


def test_defense_agreement_with_window_naming():
    # Two defenders, one intruder at (10, 0): robot 0 closes in, robot 1 holds at the base.
    T = 40
    t = np.arange(T) * 0.1
    pos = np.stack([np.stack([t, np.zeros(T)], -1), np.full((T, 2), 0.5)], axis=1)
    vel = np.stack([np.tile([1.0, 0.0], (T, 1)), np.zeros((T, 2))], axis=1)
    intruder = np.array([10.0, 0.0])
    rel = intruder - pos
    infos = {
        "velocity": vel, "base_distance": np.linalg.norm(pos, axis=-1),
        "nearest_intruder": rel, "nearest_intruder_distance": np.linalg.norm(rel, axis=-1),
    }
    ds = _dataset("defense", DEFENSE_INTENTS, pos, infos, np.zeros((T, 2), np.int64))
    features = defense_dataset_features(ds, np.arange(T))
    ds.labels = name_windows(sliding_windows(features, 20))
    assert set(ds.labels[:, 0]) == {DEFENSE_INTENTS.index("Intercept")}
    assert set(ds.labels[:, 1]) == {DEFENSE_INTENTS.index("Hold")}
    q = dataset_quality(ds)
    assert q["auto_check"]["pass_rate"] == 1.0 and q["auto_check"]["n_checked"] == 2 * (T - 19)
    assert q["agreement"]["agreement"] == 1.0 and q["agreement"]["kappa"] == pytest.approx(1.0)
    missing = _copy(ds, infos={k: v for k, v in infos.items() if k != "nearest_intruder"})
    assert "info_nearest_intruder" in dataset_quality(missing)["auto_check"]["reason"]


# --------------------------------------------------------------------------- command


def test_labels_stats_command(nav, tmp_path):
    from typer.testing import CliRunner

    from iso_mj.cli import app

    path = save_dataset(nav, tmp_path / "nav.npz")
    runner = CliRunner()
    result = runner.invoke(app, ["labels", "stats", str(path), "--json", "--max-windows", "300"])
    assert result.exit_code == 0, result.output
    q = json.loads(result.output)
    assert q == json.loads(json.dumps(dataset_quality(nav, max_windows=300)))
    result = runner.invoke(app, ["labels", "stats", str(path), "--max-windows", "300"])
    assert result.exit_code == 0 and "Navigate" in result.output and "kappa" in result.output
    result = runner.invoke(app, ["labels", "stats", str(tmp_path / "missing.npz")])
    assert result.exit_code == 2 and "no data set" in result.output


def test_defense_features_from_infos_match_the_true_intruders():
    from iso_mj.worlds.registry import WORLDS

    if "defense" not in WORLDS:
        pytest.skip("the defense world is not registered yet")
    from iso_mj.worlds.defense.heuristic import defense_heuristic
    from iso_mj.intent.dtw import defense_features

    env = make_env("defense", n_agents=8)
    truth = []

    def policy(env):  # features from every intruder, read before the step, as collect_dataset records
        truth.append(defense_features(env.positions.copy(), env.velocities.copy(), env.intruder_positions.copy(),
                                      env.active.copy(), np.zeros(2)))
        return defense_heuristic(env)

    ds = collect_dataset(env, policy, episodes=1, seed=3)
    rebuilt = defense_dataset_features(ds, np.arange(len(ds)))
    np.testing.assert_allclose(rebuilt, np.asarray(truth), atol=1e-4)
    assert np.asarray(truth)[..., 4].any()  # the support flag is exercised
