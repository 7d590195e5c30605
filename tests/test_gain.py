"""GAIN (iso_mj.models.gain) and its trainer: shapes, masks, equivariance, loss, learning, checkpoints."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from iso_mj.models.gain import GAIN, EdgeAttention, GAINConfig, HierarchicalAttention, intention_loss, knn_edges
from iso_mj.models.gain_training import (
    GAINCheckpointError,
    evaluate_gain,
    load_gain_checkpoint,
    load_intent_dataset,
    save_gain_checkpoint,
    train_gain,
)

KINDS = ["dense", "sparse", "hierarchical", "mlp"]


def small(kind="dense", **kw) -> GAINConfig:
    base = dict(obs_dim=5, n_intents=3, hidden=16, heads=4, layers=2, attention=kind, sparse_k=3, n_groups=2)
    base.update(kw)
    return GAINConfig(**base)


def model(cfg: GAINConfig, seed: int = 0) -> GAIN:
    torch.manual_seed(seed)
    return GAIN(cfg).double().eval()


# ---------------------------------------------------------------------------
# Synthetic labelled data (in the tests, not the package)
# ---------------------------------------------------------------------------


def synthetic_dataset(path, n_episodes=40, T=20, N=4, radius=2.2, arena=6.0, seed=0, pad=1):
    """Agents wander in a box; obs = own (x, y, vx, vy) only; label 1 ("Near") when another
    agent in play is within ``radius``, else 0 ("Alone"): the label needs the others.
    The last ``pad`` agent slots are padding (alive False, garbage obs)."""
    rng = np.random.default_rng(seed)
    N_tot = N + pad
    obs, labels, alive, ep, st, pos = [], [], [], [], [], []
    for e in range(n_episodes):
        p = rng.uniform(0, arena, (N, 2))
        v = rng.normal(0, 0.3, (N, 2))
        for t in range(T):
            v = 0.8 * v + rng.normal(0, 0.15, (N, 2))
            p = np.clip(p + v, 0, arena)
            d = np.linalg.norm(p[:, None] - p[None], axis=-1) + np.eye(N) * 1e9
            lab = (d.min(1) < radius).astype(np.int64)
            o = np.full((N_tot, 4), 1e3, np.float32)  # garbage in padded slots
            o[:N, :2], o[:N, 2:] = p, v
            pp = np.zeros((N_tot, 2), np.float32)
            pp[:N] = p
            obs.append(o)
            pos.append(pp)
            labels.append(np.concatenate([lab, -np.ones(pad, np.int64)]))
            alive.append(np.arange(N_tot) < N)
            ep.append(e)
            st.append(t)
    meta = {"world": "synthetic", "intents": ["Alone", "Near"], "n_agents": N_tot, "obs_dim": 4, "version": 1}
    np.savez(
        path,
        obs=np.stack(obs).astype(np.float32),
        labels=np.stack(labels).astype(np.int64),
        alive=np.stack(alive),
        episode=np.array(ep, np.int64),
        step=np.array(st, np.int64),
        positions=np.stack(pos).astype(np.float32),
        meta=json.dumps(meta),
    )
    return path


# ---------------------------------------------------------------------------
# Shapes and masks
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("kind", KINDS)
def test_shapes_and_sequence(kind):
    m = model(small(kind))
    B, T, N = 2, 3, 6
    obs = torch.randn(B, N, 5, dtype=torch.float64)
    out = m.forward_step(obs, positions=torch.randn(B, N, 2, dtype=torch.float64))
    assert out.probs.shape == (B, N, 3) and out.logits.shape == (B, N, 3)
    assert out.hidden.shape == (B, N, 16) and out.node_features.shape == (B, N, 16)
    torch.testing.assert_close(out.probs.sum(-1), torch.ones(B, N, dtype=torch.float64))
    if kind == "dense":
        assert out.attention.shape == (B, 4, N, N)
    elif kind == "sparse":
        assert isinstance(out.attention, EdgeAttention) and out.attention.weights.shape[1] == 4
    elif kind == "hierarchical":
        assert isinstance(out.attention, HierarchicalAttention)
        assert out.attention.inter.shape == (B, 4, 2, 2) and out.attention.groups.shape == (B, N)
    else:
        assert out.attention is None
    seq = m.forward_sequence(torch.randn(B, T, N, 5, dtype=torch.float64), positions=torch.randn(B, T, N, 2, dtype=torch.float64))
    assert seq.probs.shape == (B, T, N, 3) and seq.hidden.shape == (B, T, N, 16)


@pytest.mark.parametrize("kind", KINDS)
def test_sequence_matches_steps_and_reset(kind):
    """forward_sequence == forward_step in a loop; episode_start zeroes the carried hidden."""
    m = model(small(kind))
    B, T, N = 2, 4, 5
    obs = torch.randn(B, T, N, 5, dtype=torch.float64)
    pos = torch.randn(B, T, N, 2, dtype=torch.float64)
    start = torch.zeros(B, T, dtype=torch.bool)
    start[0, 2] = True
    seq = m.forward_sequence(obs, positions=pos, episode_start=start)
    h = None
    for t in range(T):
        o = m.forward_step(obs[:, t], h, positions=pos[:, t], reset_mask=start[:, t])
        torch.testing.assert_close(o.logits, seq.logits[:, t])
        h = o.hidden
    fresh = m.forward_step(obs[:, 2], positions=pos[:, 2])  # zero hidden
    torch.testing.assert_close(seq.logits[0, 2], fresh.logits[0])


@pytest.mark.parametrize("kind", KINDS)
def test_padded_agent_changes_nothing(kind):
    """Adding masked agents (with garbage, even NaN, inputs) leaves real agents' outputs unchanged."""
    m = model(small(kind))
    torch.manual_seed(1)
    B, N, P = 2, 5, 3
    obs = torch.randn(B, N, 5, dtype=torch.float64)
    pos = torch.randn(B, N, 2, dtype=torch.float64)
    hid = torch.randn(B, N, 16, dtype=torch.float64)
    ref = m.forward_step(obs, hid, positions=pos)
    obs_p = torch.cat([obs, torch.full((B, P, 5), float("nan"), dtype=torch.float64)], 1)
    pos_p = torch.cat([pos, torch.zeros(B, P, 2, dtype=torch.float64)], 1)  # on top of the others
    hid_p = torch.cat([hid, torch.randn(B, P, 16, dtype=torch.float64)], 1)
    mask = torch.arange(N + P) < N
    out = m.forward_step(obs_p, hid_p, mask=mask.expand(B, -1), positions=pos_p)
    torch.testing.assert_close(out.logits[:, :N], ref.logits)
    torch.testing.assert_close(out.node_features[:, :N], ref.node_features)
    # Masked agents: defined outputs.
    assert torch.isfinite(out.probs).all()
    torch.testing.assert_close(out.probs[:, N:], torch.full((B, P, 3), 1 / 3, dtype=torch.float64))
    assert (out.hidden[:, N:] == 0).all() and (out.node_features[:, N:] == 0).all()


def test_attention_rows_sum_to_one_over_real_neighbours():
    m = model(small("dense"))
    B, N = 3, 6
    mask = torch.ones(B, N, dtype=torch.bool)
    mask[1, 4:] = False
    mask[2, 1] = False
    out = m.forward_step(torch.randn(B, N, 5, dtype=torch.float64), mask=mask)
    a = out.attention  # (B, K, N, N)
    real = mask[:, None, :, None].expand_as(a)
    sums = a.sum(-1)
    torch.testing.assert_close(sums[mask[:, None, :].expand_as(sums)], torch.ones(int(mask.sum()) * 4, dtype=torch.float64))
    assert (sums[~mask[:, None, :].expand_as(sums)] == 0).all()  # masked rows empty
    assert (a * ~mask[:, None, None, :] != 0).sum() == 0  # masked columns never attended
    assert torch.isfinite(a).all() and real.shape == a.shape

    ms = model(small("sparse", sparse_k=2))
    es = ms.forward_step(torch.randn(B, N, 5, dtype=torch.float64), mask=mask).attention
    dense = es.to_dense(B)
    s = dense.sum(-1)
    torch.testing.assert_close(s[mask[:, None, :].expand_as(s)], torch.ones(int(mask.sum()) * 4, dtype=torch.float64))
    assert (dense * ~mask[:, None, None, :] != 0).sum() == 0
    assert (dense != 0).sum(-1).max() <= 3  # k = 2 neighbours + self


def test_sparse_with_covering_radius_equals_dense():
    dense_cfg = small("dense", layers=3)
    md = model(dense_cfg)
    ms = GAIN(small("sparse", layers=3, sparse_k=None, sparse_radius=1e6)).double().eval()
    ms.load_state_dict(md.state_dict())  # same parameters
    B, N = 2, 7
    obs = torch.randn(B, N, 5, dtype=torch.float64)
    pos = torch.randn(B, N, 2, dtype=torch.float64)
    mask = torch.ones(B, N, dtype=torch.bool)
    mask[1, 5:] = False
    od = md.forward_step(obs, mask=mask, positions=pos)
    os_ = ms.forward_step(obs, mask=mask, positions=pos)
    torch.testing.assert_close(os_.logits, od.logits)
    torch.testing.assert_close(os_.attention.to_dense(B), od.attention)
    # Gradients agree too.
    od.logits.sum().backward()
    os_.logits.sum().backward()
    for (n1, p1), (_, p2) in zip(md.named_parameters(), ms.named_parameters()):
        torch.testing.assert_close(p1.grad, p2.grad, msg=n1)


def test_chunked_edge_ops_gradcheck(monkeypatch):
    """The chunked message/edge-score autograd functions have correct gradients, across chunks."""
    import iso_mj.models.gain as G

    monkeypatch.setattr(G, "_EDGE_CHUNK_FLOATS", 7)  # many chunks
    torch.manual_seed(0)
    M, K, dk, E = 6, 2, 3, 20
    src, dst = torch.randint(0, M, (E,)), torch.randint(0, M, (E,))
    alpha = torch.rand(E, K, dtype=torch.float64, requires_grad=True)
    z = torch.randn(M, K, dk, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda a, z: G._EdgeAggregate.apply(a, z, src, dst), (alpha, z))
    u, v, a = (torch.randn(*s, dtype=torch.float64, requires_grad=True) for s in ((M, 4), (M, 4), (4,)))
    assert torch.autograd.gradcheck(lambda u, v, a: G._EdgeScore.apply(u, v, a, src, dst), (u, v, a))


def test_knn_edges_respects_k_radius_and_mask():
    pos = torch.tensor([[[0.0, 0], [1, 0], [3, 0], [10, 0], [0.5, 0]]])
    mask = torch.tensor([[True, True, True, True, False]])
    b, dst, src = knn_edges(pos, mask, k=1, radius=None)
    pairs = set(zip(dst.tolist(), src.tolist()))
    assert pairs == {(0, 1), (1, 0), (2, 1), (3, 2), (0, 0), (1, 1), (2, 2), (3, 3)}
    b, dst, src = knn_edges(pos, mask, k=None, radius=2.5)
    pairs = set(zip(dst.tolist(), src.tolist())) - {(i, i) for i in range(4)}
    assert pairs == {(0, 1), (1, 0), (1, 2), (2, 1)}


@pytest.mark.parametrize("kind", ["dense", "sparse", "mlp"])
def test_permuting_agents_permutes_outputs(kind):
    m = model(small(kind))
    B, N = 2, 6
    obs = torch.randn(B, N, 5, dtype=torch.float64)
    pos = torch.rand(B, N, 2, dtype=torch.float64) * 10
    mask = torch.ones(B, N, dtype=torch.bool)
    mask[0, 2] = False
    perm = torch.randperm(N)
    a = m.forward_step(obs, mask=mask, positions=pos)
    b = m.forward_step(obs[:, perm], mask=mask[:, perm], positions=pos[:, perm])
    torch.testing.assert_close(b.logits, a.logits[:, perm])
    if kind == "dense":
        torch.testing.assert_close(b.attention, a.attention[:, :, perm][:, :, :, perm])


def test_hierarchical_groups_are_spatial_and_balanced():
    m = model(small("hierarchical", n_groups=4))
    B, N = 1, 16
    # Four tight clusters at the corners.
    centres = torch.tensor([[0.0, 0], [10, 0], [0, 10], [10, 10]], dtype=torch.float64)
    pos = (centres[:, None] + 0.1 * torch.randn(4, 4, 2, dtype=torch.float64)).reshape(1, N, 2)
    perm = torch.randperm(N)
    pos = pos[:, perm]
    out = m.forward_step(torch.randn(B, N, 5, dtype=torch.float64), positions=pos)
    g = out.attention.groups[0]
    cluster = (torch.arange(N) // 4)[perm]
    for c in range(4):
        assert len(set(g[cluster == c].tolist())) == 1  # one group per cluster
    assert sorted(torch.bincount(g).tolist()) == [4, 4, 4, 4]


# ---------------------------------------------------------------------------
# Loss
# ---------------------------------------------------------------------------


def test_loss_matches_hand_computation():
    logits = torch.tensor([[[2.0, 0.0], [0.0, 1.0], [5.0, 5.0]]], dtype=torch.float64)  # (S=1, N=3, C=2)
    labels = torch.tensor([[0, -1, 1]])
    mask = torch.tensor([[True, True, False]])
    lam = 0.5
    loss, st = intention_loss(logits, labels, mask, lam)

    def softmax(v):
        e = [math.exp(x) for x in v]
        return [x / sum(e) for x in e]

    p0, p1 = softmax([2.0, 0.0]), softmax([0.0, 1.0])
    ce = -math.log(p0[0])  # agent 1 unlabelled, agent 2 masked
    pbar = [(p0[c] + p1[c]) / 2 for c in range(2)]
    kl = sum(p[c] * math.log(p[c] / pbar[c]) for p in (p0, p1) for c in range(2))
    assert loss.item() == pytest.approx(ce / 1 + lam * kl / 2, rel=1e-12)
    loss_sum, _ = intention_loss(logits, labels, mask, lam, reduction="sum")
    assert loss_sum.item() == pytest.approx(ce + lam * kl, rel=1e-12)
    assert st["n_labelled"] == 1 and st["n_real"] == 2
    # A fully masked row contributes nothing and no NaN.
    l2, _ = intention_loss(logits, labels, torch.zeros_like(mask), lam)
    assert l2.item() == 0.0


# ---------------------------------------------------------------------------
# Training, learning, checkpoints
# ---------------------------------------------------------------------------


@pytest.fixture
def one_thread():
    """Small nets run several times faster on one thread than on two (and deterministically)."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def test_gain_learns_interaction_labels_and_round_trips(tmp_path, one_thread):
    """A small GAIN fits labels that depend on the other agents, well above the majority rate
    (about 0.83 against 0.62 on held-out episodes, in ~12 s on one CPU thread)."""
    data = synthetic_dataset(tmp_path / "train.npz", n_episodes=60, seed=0)
    val = synthetic_dataset(tmp_path / "val.npz", n_episodes=12, seed=1)
    cfg = GAINConfig(hidden=32, heads=4, layers=2)
    res = train_gain(data, tmp_path / "run", cfg, val_path=val, epochs=30, batch=4, lr=1e-3, patience=10, seed=0,
                     window=20, burn_in=0, progress=False)
    v = res["val"]
    assert v["accuracy"] >= v["majority_rate"] + 0.12, v
    assert (tmp_path / "run" / "confusion.png").stat().st_size > 0
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert set(metrics["val"]["per_class"]) == {"Alone", "Near"}
    assert np.array(metrics["val"]["confusion"]).sum() == v["n"]
    ev = evaluate_gain(res["checkpoint"], val)
    assert ev["accuracy"] == pytest.approx(v["accuracy"])
    assert ev["confusion"] == v["confusion"]


def test_training_is_deterministic(tmp_path, one_thread):
    data = synthetic_dataset(tmp_path / "d.npz", n_episodes=10, T=8)
    cfg = GAINConfig(hidden=8, heads=2, layers=1)
    kw = dict(epochs=2, batch=4, patience=5, seed=3, window=8, burn_in=0, progress=False)
    a = train_gain(data, tmp_path / "a", cfg, **kw)
    b = train_gain(data, tmp_path / "b", cfg, **kw)
    assert a["history"] == b["history"]
    assert a["data"]["val_episodes"] == 2  # episode split without --val


@pytest.mark.parametrize("kind", KINDS)
def test_checkpoint_round_trip(tmp_path, kind):
    torch.manual_seed(0)
    m = GAIN(small(kind)).eval()
    m.obs_shift.fill_(0.5)
    path = tmp_path / "gain.pt"
    save_gain_checkpoint(path, m, ["a", "b", "c"], {"note": "x"})
    m2, info = load_gain_checkpoint(path)
    assert info["config"] == m.config and info["intents"] == ["a", "b", "c"] and info["extra"] == {"note": "x"}
    obs, pos = torch.randn(2, 6, 5), torch.randn(2, 6, 2)
    torch.testing.assert_close(m2.forward_step(obs, positions=pos).logits, m.forward_step(obs, positions=pos).logits)
    assert not list(tmp_path.glob("*.tmp"))


def test_bad_checkpoint_gives_clear_error(tmp_path):
    bad = tmp_path / "corrupt.pt"
    bad.write_bytes(b"this is not a checkpoint")
    with pytest.raises(GAINCheckpointError, match="corrupt"):
        load_gain_checkpoint(bad)
    other = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(3)}, other)
    with pytest.raises(GAINCheckpointError, match="not a GAIN checkpoint"):
        load_gain_checkpoint(other)
    with pytest.raises(FileNotFoundError, match="not found"):
        load_gain_checkpoint(tmp_path / "missing.pt")


def test_malformed_dataset_gives_clear_error(tmp_path):
    p = tmp_path / "bad.npz"
    np.savez(p, obs=np.zeros((3, 2, 4), np.float32))
    with pytest.raises(ValueError, match="missing keys"):
        load_intent_dataset(p)


def test_config_validation():
    with pytest.raises(ValueError, match="divisible"):
        GAINConfig(hidden=10, heads=4)
    with pytest.raises(ValueError, match="attention"):
        GAINConfig(attention="star")
    with pytest.raises(ValueError, match="obs_dim"):
        GAIN(GAINConfig())


# ---------------------------------------------------------------------------
# Trainer options: metrics, regularisation, early stopping, test set
# ---------------------------------------------------------------------------


def test_classification_metrics_macro_f1_by_hand():
    from iso_mj.models.gain_training import classification_metrics

    y = np.array([0, 0, 0, 1, 1, 2])
    p = np.array([0, 0, 1, 1, 0, 0])
    m = classification_metrics(y, p, ["a", "b", "c", "d"])  # "d" has no support: left out of the macro mean
    f1_a = 2 * (2 / 4) * (2 / 3) / (2 / 4 + 2 / 3)
    f1_b = 2 * (1 / 2) * (1 / 2) / 1.0
    assert m["per_class"]["a"]["f1"] == pytest.approx(f1_a)
    assert m["per_class"]["c"]["f1"] == 0.0
    assert m["macro_f1"] == pytest.approx((f1_a + f1_b + 0.0) / 3)
    assert m["macro_recall"] == pytest.approx((2 / 3 + 1 / 2 + 0) / 3)


def test_label_smoothing_term_matches_its_formula():
    from iso_mj.models.gain_training import _smoothing_term

    torch.manual_seed(0)
    logits = torch.randn(2, 3, 4, dtype=torch.float64)
    labels = torch.tensor([[0, 3, -1], [2, 1, 1]])
    mask = torch.tensor([[True, True, True], [True, False, True]])
    eps = 0.2
    logp = torch.log_softmax(logits, -1)
    sel = mask & (labels >= 0)
    ce = -logp[sel].gather(-1, labels[sel][:, None]).squeeze(-1)
    smoothed = ((1 - eps) * ce + eps * (-logp[sel].mean(-1))).mean()
    assert float(ce.mean() + _smoothing_term(logits, labels, mask, eps)) == pytest.approx(float(smoothed))


def test_regularised_training_with_test_set_and_time_budget(tmp_path, one_thread):
    data = synthetic_dataset(tmp_path / "d.npz", n_episodes=12, T=10)
    test = synthetic_dataset(tmp_path / "t.npz", n_episodes=4, T=10, seed=5)
    cfg = GAINConfig(hidden=8, heads=2, layers=2)
    kw = dict(epochs=3, batch=4, patience=5, seed=1, window=10, burn_in=0, progress=False, weight_decay=0.01,
              dropout=0.2, label_smoothing=0.1, obs_noise=0.05, select="macro_f1", lr_decay=0.5, lr_patience=1)
    a = train_gain(data, tmp_path / "a", cfg, test_path=test, **kw)
    b = train_gain(data, tmp_path / "b", cfg, test_path=test, **kw)
    assert a["history"] == b["history"]  # deterministic with every regulariser on
    assert a["held_out"] == "test" and a["accuracy"] == a["test"]["accuracy"]
    assert a["test"]["n"] == int((load_intent_dataset(test).labels >= 0).sum())
    assert a["training"]["dropout"] == 0.2 and a["best_val"]["select"] == "macro_f1"
    # The dropout hooks are gone: the saved model is deterministic in train mode too.
    m, _ = load_gain_checkpoint(a["checkpoint"])
    assert not any(mod._forward_pre_hooks for mod in m.modules())
    ds = load_intent_dataset(test)
    obs = torch.from_numpy(ds.obs[None, :10])
    mask = torch.from_numpy(ds.alive[None, :10])
    m.train()
    torch.testing.assert_close(m.forward_sequence(obs, mask).logits, m.forward_sequence(obs, mask).logits)
    # A time budget of zero stops after the first epoch, and says so.
    c = train_gain(data, tmp_path / "c", cfg, **{**kw, "max_seconds": 0.0})
    assert len(c["history"]) == 1 and c["stopped"].startswith("time budget")
    with pytest.raises(ValueError, match="select"):
        train_gain(data, tmp_path / "d", cfg, **{**kw, "select": "f2"})
    with pytest.raises(ValueError, match="dropout"):
        train_gain(data, tmp_path / "e", cfg, **{**kw, "dropout": 1.0})


def test_dropout_hooks_act_in_training_mode_only():
    from iso_mj.models.gain_training import _add_dropout

    m = model(small("dense", layers=2)).float()
    obs = torch.randn(2, 3, 5)
    hooks = _add_dropout(m, 0.5)
    m.train()
    assert not torch.equal(m(obs).logits, m(obs).logits)
    m.eval()
    torch.testing.assert_close(m(obs).logits, m(obs).logits)
    for h in hooks:
        h.remove()
    m.train()
    torch.testing.assert_close(m(obs).logits, m(obs).logits)
