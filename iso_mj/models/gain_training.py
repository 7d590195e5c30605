"""Supervised training and evaluation of GAIN on a labelled intention data set.

Used by ``iso-mj gain train`` / ``iso-mj gain eval``; also usable from Python.

Data set (.npz, written by ``iso_mj.intent.dataset``); S rows, one per (episode, step):

=============  ================  ===============================================
key            dtype, shape      meaning
=============  ================  ===============================================
obs            float32 (S,N,d)   per-agent observation
labels         int64 (S,N)       intention index into meta["intents"], -1 = none
alive          bool (S,N)        agent in play (False: padded or out of play)
episode        int64 (S,)        episode id
step           int64 (S,)        step within the episode
positions      float32 (S,N,2)   agent positions (sparse / hierarchical graphs)
meta           JSON str          world, intents, n_agents, obs_dim, version
=============  ================  ===============================================

Training: episodes are cut into windows of ``window`` steps (truncated BPTT);
each window is prefixed by up to ``burn_in`` earlier steps of its episode that
warm the GRU up and carry no loss.  The GRU state is zero at a window's first
row.  Validation (same windows) drives early stopping; the best state is
checkpointed.  Final metrics run the GRU over whole episodes with the hidden
state carried, as when acting.

Three data roles, never mixed: the *training* episodes; the *validation*
episodes (``val_path``, or a seeded share of the training file), which choose
the epoch (early stopping) and nothing else; the *test* episodes
(``test_path``, a data set of other seeds), on which the held-out figures are
reported.  Without a test set the validation figures are the held-out ones
(and are optimistic by the choice of epoch).

Regularisation (all off by default, so that a plain call trains as before):

* ``weight_decay``: decoupled weight decay (AdamW) on the weights, not on
  biases, LayerNorm gains or the observation normalisation buffers;
* ``dropout``: dropout on the node features entering every graph layer after
  the first and the intention head (forward pre-hooks on those modules, active
  in training mode only and removed afterwards: the network file is untouched
  and a checkpoint holds no dropout);
* ``label_smoothing`` eps: the cross-entropy term becomes
  ``(1 - eps) CE + eps * mean_c(-log p_c)`` over the labelled agents (the KL
  term of the intention loss is unchanged);
* ``obs_noise`` sigma: Gaussian noise of sigma training standard deviations
  added to every observation feature of a training batch.

Early stopping: ``select`` names the validation figure that picks the best
epoch ("loss", "accuracy" or "macro_f1"); training stops after ``patience``
epochs without an improvement of more than ``min_delta``, or when
``max_seconds`` of training have passed (the best epoch so far is kept).
``lr_decay`` < 1 multiplies the learning rate by that factor after every
``lr_patience`` epochs without improvement.
"""

from __future__ import annotations

import json
import os
import random
from pathlib import Path
from typing import IO, Callable

import numpy as np
import torch

from iso_mj.atomic import atomic_write
from iso_mj.config import validate
from iso_mj.intent.dataset import LabelledDataset, load_dataset
from iso_mj.models.gain import GAIN, GAINConfig
from iso_mj.models.gain_config import GAINTrainingConfig
from iso_mj.provenance import provenance

__all__ = [
    "CHECKPOINT_FORMAT",
    "CHECKPOINT_VERSION",
    "GAINCheckpointError",
    "IntentDataset",
    "classification_metrics",
    "evaluate_gain",
    "load_gain_checkpoint",
    "load_intent_dataset",
    "save_gain_checkpoint",
    "train_gain",
]

CHECKPOINT_FORMAT = "iso-mj/gain"
CHECKPOINT_VERSION = 1
# ---------------------------------------------------------------------------
# Data
# ---------------------------------------------------------------------------


# One loader for every labelled data set: iso_mj.intent.dataset checks keys, dtypes,
# shapes and label range; GAIN reads obs, labels, alive, episode, step and positions.
IntentDataset = LabelledDataset
load_intent_dataset = load_dataset


def _windows(rows_by_ep: list[np.ndarray], window: int, burn_in: int) -> tuple[np.ndarray, np.ndarray]:
    """(W, T) row indices (-1 = time padding) and (W, T) loss flags, T = window + burn_in."""
    T = window + burn_in
    idx, keep = [], []
    for rows in rows_by_ep:
        for s in range(0, len(rows), window):
            b0 = max(0, s - burn_in)
            seg = rows[b0 : s + window]
            r = np.full(T, -1, dtype=np.int64)
            k = np.zeros(T, dtype=bool)
            r[: len(seg)] = seg
            k[s - b0 : len(seg)] = True
            idx.append(r)
            keep.append(k)
    if not idx:
        return np.zeros((0, T), np.int64), np.zeros((0, T), bool)
    return np.stack(idx), np.stack(keep)


class _Tensors:
    """The data set as tensors on a device, gathered by (B, T) row-index arrays."""

    def __init__(self, ds: IntentDataset, device: torch.device):
        self.obs = torch.from_numpy(ds.obs).to(device)
        self.labels = torch.from_numpy(ds.labels).to(device)
        self.alive = torch.from_numpy(ds.alive).to(device)
        self.pos = torch.from_numpy(ds.positions).to(device)
        self.device = device

    def batch(self, idx: np.ndarray, keep: np.ndarray | None = None):
        i = torch.from_numpy(idx).to(self.device)
        valid = i >= 0
        j = i.clamp_min(0)
        obs, pos = self.obs[j], self.pos[j]  # (B, T, N, .)
        mask = self.alive[j] & valid[..., None]
        lab_ok = valid if keep is None else valid & torch.from_numpy(keep).to(self.device)
        labels = torch.where(lab_ok[..., None], self.labels[j], torch.full_like(self.labels[j], -1))
        return obs, mask, pos, labels


# ---------------------------------------------------------------------------
# Checkpoints
# ---------------------------------------------------------------------------


class GAINCheckpointError(ValueError):
    """A checkpoint file that exists but is not a readable GAIN checkpoint."""


def _atomic_write(path: Path, write: Callable[[IO], None]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path) as f:
        write(f)


def save_gain_checkpoint(path: str | os.PathLike, model: GAIN, intents: list[str], extra: dict | None = None) -> None:
    """Write {format, format_version, config, state_dict, intents, extra} atomically (temp + os.replace)."""
    payload = {
        "format": CHECKPOINT_FORMAT,
        "format_version": CHECKPOINT_VERSION,
        "config": model.config.to_dict(),
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "intents": list(intents),
        "extra": extra or {},
    }
    _atomic_write(Path(path), lambda f: torch.save(payload, f))


def load_gain_checkpoint(path: str | os.PathLike, map_location: str | torch.device = "cpu") -> tuple[GAIN, dict]:
    """Load (model in eval mode, info {intents, config, extra, format_version}).

    FileNotFoundError if the file is missing; GAINCheckpointError (a
    ValueError) naming the file if it is corrupt, not a GAIN checkpoint, of a
    newer format version, or its weights do not fit its config.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"GAIN checkpoint not found: {path}")
    from iso_mj.safe_load import safe_torch_load  # weights only: refuses anything that could run code

    payload = safe_torch_load(path, "GAIN checkpoint", GAINCheckpointError)
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise GAINCheckpointError(f"{path}: not a GAIN checkpoint (no format tag {CHECKPOINT_FORMAT!r})")
    version = payload.get("format_version")
    if not isinstance(version, int) or version > CHECKPOINT_VERSION:
        raise GAINCheckpointError(f"{path}: checkpoint format version {version!r}, this code reads <= {CHECKPOINT_VERSION}")
    try:
        config = GAINConfig.from_dict(payload["config"])
        model = GAIN(config)
        model.load_state_dict(payload["state_dict"])
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise GAINCheckpointError(f"{path}: checkpoint does not rebuild a GAIN ({type(exc).__name__}: {exc})") from exc
    model.to(map_location).eval()
    info = {
        "intents": list(payload.get("intents", [])),
        "config": config,
        "extra": payload.get("extra", {}),
        "format_version": version,
    }
    return model, info


# ---------------------------------------------------------------------------
# Metrics
# ---------------------------------------------------------------------------


def classification_metrics(y_true: np.ndarray, y_pred: np.ndarray, intents: list[str]) -> dict:
    """Accuracy, majority-class rate, per-class precision/recall/F1/support, confusion [true][pred].

    ``macro_f1`` and ``macro_recall`` average over the classes present in ``y_true``
    (a class with no support has no recall to average)."""
    C = len(intents)
    y_true = np.asarray(y_true, dtype=np.int64)
    y_pred = np.asarray(y_pred, dtype=np.int64)
    conf = np.zeros((C, C), dtype=np.int64)
    np.add.at(conf, (y_true, y_pred), 1)
    n = int(conf.sum())
    tp = np.diag(conf)
    support = conf.sum(1)
    predicted = conf.sum(0)
    per_class = {}
    f1s = []
    for c, name in enumerate(intents):
        precision = float(tp[c] / predicted[c]) if predicted[c] else 0.0
        recall = float(tp[c] / support[c]) if support[c] else 0.0
        f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
        per_class[name] = {"precision": precision, "recall": recall, "f1": f1, "support": int(support[c])}
        if support[c]:
            f1s.append(f1)
    return {
        "n": n,
        "accuracy": float(tp.sum() / n) if n else 0.0,
        "majority_rate": float(support.max() / n) if n else 0.0,
        "macro_f1": float(np.mean(f1s)) if f1s else 0.0,
        "macro_recall": float(np.mean([per_class[k]["recall"] for k, c in zip(intents, support) if c])) if n else 0.0,
        "per_class": per_class,
        "confusion": conf.tolist(),
        "intents": list(intents),
    }


def _plot_confusion(metrics: dict, path: Path, title: str) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    conf = np.asarray(metrics["confusion"], dtype=float)
    names = metrics["intents"]
    rows = conf.sum(1, keepdims=True)
    frac = np.divide(conf, rows, out=np.zeros_like(conf), where=rows > 0)
    C = len(names)
    fig = Figure(figsize=(1.2 * C + 2.5, 1.1 * C + 2))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    im = ax.imshow(frac, vmin=0, vmax=1, cmap="Blues")
    ax.set_xticks(range(C), names, rotation=45, ha="right")
    ax.set_yticks(range(C), names)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    for i in range(C):
        for j in range(C):
            ax.text(j, i, f"{int(conf[i, j])}", ha="center", va="center", color="white" if frac[i, j] > 0.5 else "black", fontsize=8)
    ax.set_title(f"{title}  (accuracy {metrics['accuracy']:.3f}, n={metrics['n']})", fontsize=9)
    fig.colorbar(im, ax=ax, fraction=0.046, label="row share")
    fig.tight_layout()
    _atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=120))


@torch.no_grad()
def _predict_episodes(
    model: GAIN, data: _Tensors, rows_by_ep: list[np.ndarray], batch: int
) -> tuple[np.ndarray, np.ndarray, float]:
    """Run whole episodes (hidden carried): labelled (y_true, y_pred) of alive agents, and the mean loss."""
    model.eval()
    ys, ps = [], []
    tot, n = 0.0, 0
    order = sorted(range(len(rows_by_ep)), key=lambda e: len(rows_by_ep[e]))
    for b0 in range(0, len(order), batch):
        eps = [rows_by_ep[e] for e in order[b0 : b0 + batch]]
        T = max(len(r) for r in eps)
        idx = np.full((len(eps), T), -1, dtype=np.int64)
        for k, r in enumerate(eps):
            idx[k, : len(r)] = r
        obs, mask, pos, labels = data.batch(idx)
        out = model.forward_sequence(obs, mask=mask, positions=pos)
        loss, st = model.loss(out, labels, mask)
        tot += float(loss) * max(1, st["n_labelled"])
        n += max(1, st["n_labelled"])
        sel = mask & (labels >= 0)
        ys.append(labels[sel].cpu().numpy())
        ps.append(out.logits.argmax(-1)[sel].cpu().numpy())
    if not ys:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), float("nan")
    return np.concatenate(ys), np.concatenate(ps), tot / max(1, n)


def _window_eval(model: GAIN, data: _Tensors, idx: np.ndarray, keep: np.ndarray, batch: int
                 ) -> tuple[float, np.ndarray, np.ndarray]:
    """Mean per-agent loss over windows (weighted by labelled agents), and the labelled
    (y_true, y_pred) of the loss-carrying steps."""
    model.eval()
    tot, n = 0.0, 0
    ys, ps = [], []
    with torch.no_grad():
        for b0 in range(0, len(idx), batch):
            obs, mask, pos, labels = data.batch(idx[b0 : b0 + batch], keep[b0 : b0 + batch])
            out = model.forward_sequence(obs, mask=mask, positions=pos)
            loss, st = model.loss(out, labels, mask)
            w = max(1, st["n_labelled"])
            tot += float(loss.detach()) * w
            n += w
            sel = mask & (labels >= 0)
            ys.append(labels[sel].cpu().numpy())
            ps.append(out.logits.argmax(-1)[sel].cpu().numpy())
    y = np.concatenate(ys) if ys else np.zeros(0, np.int64)
    p = np.concatenate(ps) if ps else np.zeros(0, np.int64)
    return tot / max(1, n), y, p


def _window_loss(model: GAIN, data: _Tensors, idx: np.ndarray, keep: np.ndarray, batch: int) -> float:
    """Mean per-agent loss over windows (weighted by labelled agents)."""
    return _window_eval(model, data, idx, keep, batch)[0]


def _smoothing_term(logits: torch.Tensor, labels: torch.Tensor, mask: torch.Tensor, eps: float) -> torch.Tensor:
    """What label smoothing adds to the mean CE: eps * mean over labelled agents of
    (mean_c(-log p_c) - CE), so that CE becomes (1 - eps) CE + eps mean_c(-log p_c)."""
    lab = mask & (labels >= 0)
    if not bool(lab.any()):
        return logits.new_zeros(())
    logp = torch.log_softmax(logits[lab], -1)
    ce = -logp.gather(-1, labels[lab][:, None]).squeeze(-1)
    return eps * (-logp.mean(-1) - ce).mean()


def _add_dropout(model: GAIN, p: float) -> list:
    """Dropout on the features entering graph layers 2.. and the intention head (training
    mode only); returns the hook handles to remove."""
    if p <= 0:
        return []

    def hook(module, args):
        if not module.training:
            return None
        return (torch.nn.functional.dropout(args[0], p, True), *args[1:])

    targets = [*list(model.layers)[1:], model.intent_head]
    return [m.register_forward_pre_hook(hook) for m in targets]


def _param_groups(model: GAIN, weight_decay: float) -> list[dict]:
    """Weight decay on weight matrices only (not biases, LayerNorm gains, buffers)."""
    decay, plain = [], []
    for name, prm in model.named_parameters():
        (decay if prm.dim() >= 2 else plain).append(prm)
    return [{"params": decay, "weight_decay": weight_decay}, {"params": plain, "weight_decay": 0.0}]


_TRAINING = GAINTrainingConfig()  # train_gain's defaults


def _resolve_device(device: str | torch.device | None) -> torch.device:
    if device is None:
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(device)


def _seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


# ---------------------------------------------------------------------------
# Train / evaluate
# ---------------------------------------------------------------------------


def train_gain(
    data_path: str | os.PathLike,
    out_dir: str | os.PathLike,
    config: GAINConfig | None = None,
    val_path: str | os.PathLike | None = None,
    *,
    test_path: str | os.PathLike | None = None,
    # the training settings: defaults, bounds and descriptions in GAINTrainingConfig
    epochs: int = _TRAINING.epochs,
    batch: int = _TRAINING.batch,
    lr: float = _TRAINING.lr,
    patience: int = _TRAINING.patience,
    seed: int = _TRAINING.seed,
    window: int = _TRAINING.window,
    burn_in: int = _TRAINING.burn_in,
    val_fraction: float = _TRAINING.val_fraction,
    grad_clip: float = _TRAINING.grad_clip,
    weight_decay: float = _TRAINING.weight_decay,
    dropout: float = _TRAINING.dropout,
    label_smoothing: float = _TRAINING.label_smoothing,
    obs_noise: float = _TRAINING.obs_noise,
    select: str = _TRAINING.select,
    min_delta: float = _TRAINING.min_delta,
    max_seconds: float | None = _TRAINING.max_seconds,
    lr_decay: float = _TRAINING.lr_decay,
    lr_patience: int = _TRAINING.lr_patience,
    device: str | torch.device | None = None,
    progress: bool = True,
    on_epoch: Callable[[dict], None] | None = None,
) -> dict:
    """Train GAIN on ``data_path``; write ``out_dir/gain.pt``, ``metrics.json``, ``confusion.png``.

    ``config``'s obs_dim / n_intents are filled from the data (a non-zero
    value that disagrees raises).  Validation: ``val_path`` if given, else a
    ``val_fraction`` share of the episodes (at least one when there are two or
    more; split by a ``seed``-ed shuffle).  ``test_path``: a held-out data set
    reported as "test" (and as the headline "accuracy"), never used to choose
    anything.  Adam with lr (Table 5's intent learning rate 5e-4; AdamW when
    ``weight_decay`` > 0), gradient clipping, the regularisers and early
    stopping of the module docstring; the best weights are kept.
    ``on_epoch`` gets {"epoch", "train/loss", "val/loss", "val/accuracy",
    "val/macro_f1", "lr"} after every epoch.  Deterministic for a
    given seed on CPU (``max_seconds`` aside, which stops by the clock).

    Returns the metrics dict written to metrics.json: "val" (accuracy,
    majority_rate, macro_f1, per_class, confusion, ...), "train" (same on the
    training episodes), "test" (with ``test_path``), "history", "best_epoch",
    "stopped" (why training ended), "training" (the settings), "config",
    "checkpoint", "data", "provenance".
    """
    import time

    given = {k: v for k, v in locals().items() if k in GAINTrainingConfig.model_fields}
    settings = validate(GAINTrainingConfig, given, "GAIN training")  # ConfigError (a ValueError) naming the field
    _seed_everything(seed)
    dev = _resolve_device(device)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ds = load_intent_dataset(data_path)
    config = config or GAINConfig()
    d, C = ds.obs.shape[2], len(ds.intents)
    for name, want in (("obs_dim", d), ("n_intents", C)):
        have = getattr(config, name)
        if have not in (0, want):
            raise ValueError(f"config.{name}={have} but the data set {ds.path} has {want}")
    config = config.replace(obs_dim=d, n_intents=C)

    def matching(path) -> IntentDataset:
        other = load_intent_dataset(path)
        if other.intents != ds.intents or other.obs.shape[1:] != ds.obs.shape[1:]:
            raise ValueError(
                f"data set {path} does not match training set: intents {other.intents} vs {ds.intents}, "
                f"obs {other.obs.shape[1:]} vs {ds.obs.shape[1:]}"
            )
        return other

    train_eps = ds.episodes()
    if val_path is not None:
        vds = matching(val_path)
        train_rows = list(train_eps.values())
        val_rows = list(vds.episodes().values())
    else:
        vds = ds
        ids = sorted(train_eps)
        perm = np.random.default_rng(seed).permutation(len(ids))
        n_val = int(round(val_fraction * len(ids))) if len(ids) > 1 else 0
        n_val = max(1, n_val) if len(ids) > 1 else 0
        val_ids = {ids[k] for k in perm[:n_val]}
        train_rows = [train_eps[e] for e in ids if e not in val_ids]
        val_rows = [train_eps[e] for e in ids if e in val_ids]
    tds = matching(test_path) if test_path is not None else None

    model = GAIN(config).to(dev)
    train_flat = np.concatenate(train_rows)
    alive = ds.alive[train_flat]
    feats = ds.obs[train_flat][alive]
    if len(feats):
        model.obs_shift.copy_(torch.from_numpy(feats.mean(0)))
        model.obs_scale.copy_(torch.from_numpy(np.maximum(feats.std(0), 1e-6)))

    tdata = _Tensors(ds, dev)
    vdata = tdata if vds is ds else _Tensors(vds, dev)
    t_idx, t_keep = _windows(train_rows, window, burn_in)
    v_idx, v_keep = _windows(val_rows, window, burn_in)
    groups = _param_groups(model, weight_decay)
    opt = torch.optim.AdamW(groups, lr=lr) if weight_decay > 0 else torch.optim.Adam(model.parameters(), lr=lr)
    gen = np.random.default_rng(seed)
    noise_gen = torch.Generator(device=dev).manual_seed(seed)
    hooks = _add_dropout(model, dropout)

    ckpt = out / "gain.pt"
    history: list[dict] = []
    epoch_seconds: list[float] = []  # apart from the history, which is deterministic
    sign = 1.0 if select == "loss" else -1.0  # minimise loss, maximise accuracy / macro-F1
    best, best_epoch, bad, since_decay = float("inf"), -1, 0, 0
    best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
    stopped = "epochs"
    t0 = time.perf_counter()
    from tqdm.auto import tqdm

    bar = tqdm(range(1, epochs + 1), desc="gain train", unit="epoch", disable=not progress)
    for epoch in bar:
        model.train()
        order = gen.permutation(len(t_idx))
        tot, n = 0.0, 0
        for b0 in range(0, len(order), batch):
            sel = order[b0 : b0 + batch]
            obs, mask, pos, labels = tdata.batch(t_idx[sel], t_keep[sel])
            if obs_noise:
                noise = torch.randn(obs.shape, generator=noise_gen, device=dev, dtype=obs.dtype)
                obs = obs + obs_noise * model.obs_scale * noise
            outp = model.forward_sequence(obs, mask=mask, positions=pos)
            loss, st = model.loss(outp, labels, mask)
            if label_smoothing:
                loss = loss + _smoothing_term(outp.logits, labels, mask, label_smoothing)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            if grad_clip:
                torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip)
            opt.step()
            w = max(1, st["n_labelled"])
            tot += float(loss.detach()) * w
            n += w
        train_loss = tot / max(1, n)
        if len(v_idx):
            val_loss, yv, pv = _window_eval(model, vdata, v_idx, v_keep, batch)
            vm = classification_metrics(yv, pv, ds.intents)
        else:
            val_loss, vm = train_loss, {"accuracy": float("nan"), "macro_f1": float("nan")}
        rec = {"epoch": epoch, "train/loss": train_loss, "val/loss": val_loss, "val/accuracy": vm["accuracy"],
               "val/macro_f1": vm["macro_f1"], "lr": opt.param_groups[0]["lr"]}
        history.append(rec)
        epoch_seconds.append(round(time.perf_counter() - t0, 2))
        score = sign * {"loss": val_loss, "accuracy": vm["accuracy"], "macro_f1": vm["macro_f1"]}[select]
        if select != "loss" and not len(v_idx):
            score = train_loss
        if score < best - min_delta:
            best, best_epoch, bad, since_decay = score, epoch, 0, 0
            best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
            save_gain_checkpoint(ckpt, model, ds.intents, {"epoch": epoch, "val_loss": val_loss, "meta": ds.meta})
        else:
            bad += 1
            since_decay += 1
            if lr_decay < 1.0 and since_decay >= lr_patience:
                for g in opt.param_groups:
                    g["lr"] *= lr_decay
                since_decay = 0
        bar.set_postfix(train=f"{train_loss:.4f}", val=f"{val_loss:.4f}", best=best_epoch)
        if on_epoch is not None:
            on_epoch(rec)
        if bad >= patience:
            stopped = f"patience ({patience} epochs without a better validation {select})"
            break
        if max_seconds is not None and time.perf_counter() - t0 >= max_seconds:
            stopped = f"time budget ({max_seconds:g} s)"
            break
    bar.close()
    for h in hooks:
        h.remove()
    train_seconds = time.perf_counter() - t0
    model.load_state_dict(best_state)
    if best_epoch < 0:  # no epoch ran
        save_gain_checkpoint(ckpt, model, ds.intents, {"epoch": 0, "meta": ds.meta})

    yv, pv, lv = _predict_episodes(model, vdata, val_rows, batch)
    yt, pt, lt = _predict_episodes(model, tdata, train_rows, batch)
    val_metrics = {**classification_metrics(yv, pv, ds.intents), "loss": lv}
    train_metrics = {**classification_metrics(yt, pt, ds.intents), "loss": lt}
    result = {
        "val": val_metrics,
        "train": train_metrics,
    }
    if tds is not None:
        yx, px, lx = _predict_episodes(model, _Tensors(tds, dev), list(tds.episodes().values()), batch)
        result["test"] = {**classification_metrics(yx, px, ds.intents), "loss": lx}
    held = result.get("test", val_metrics)
    result.update({
        "accuracy": held["accuracy"],
        "macro_f1": held["macro_f1"],
        "held_out": "test" if tds is not None else "val",
        "history": history,
        "best_epoch": best_epoch,
        "best_val": {"select": select, "value": sign * best if best_epoch > 0 else None},
        "best_val_loss": history[best_epoch - 1]["val/loss"] if best_epoch > 0 else float("inf"),
        "stopped": stopped,
        "train_seconds": round(train_seconds, 1),
        "epoch_seconds": epoch_seconds,
        "training": settings.model_dump(exclude={"seed"}),
        "config": config.to_dict(),
        "checkpoint": str(ckpt),
        "data": {"train": str(data_path), "val": None if val_path is None else str(val_path),
                 "test": None if test_path is None else str(test_path),
                 "world": ds.meta.get("world"), "train_episodes": len(train_rows), "val_episodes": len(val_rows),
                 "test_episodes": None if tds is None else len(tds.episodes())},
        "seed": seed,
        "provenance": provenance(),
    })
    _atomic_write(out / "metrics.json", lambda f: f.write(json.dumps(result, indent=2).encode()))
    plotted, which = (result["test"], "test") if tds is not None else (val_metrics, "validation")
    _plot_confusion(plotted, out / "confusion.png", f"GAIN {ds.meta.get('world', '')} {which}")
    return result


def evaluate_gain(
    checkpoint: str | os.PathLike,
    data_path: str | os.PathLike,
    *,
    batch: int = 32,
    device: str | torch.device | None = None,
    out_dir: str | os.PathLike | None = None,
) -> dict:
    """Metrics of a checkpoint on every episode of a data set (hidden carried over each episode).

    Returns {"accuracy", "majority_rate", "per_class", "confusion", "n",
    "intents", "loss", "checkpoint", "data"}; with ``out_dir`` also writes
    metrics.json and confusion.png there.  The data set's intents and obs
    size must match the checkpoint's.
    """
    dev = _resolve_device(device)
    model, info = load_gain_checkpoint(checkpoint, map_location=dev)
    ds = load_intent_dataset(data_path)
    if info["intents"] and ds.intents != info["intents"]:
        raise ValueError(f"data set intents {ds.intents} differ from the checkpoint's {info['intents']}")
    if ds.obs.shape[2] != model.config.obs_dim:
        raise ValueError(f"data set obs_dim {ds.obs.shape[2]} differs from the checkpoint's {model.config.obs_dim}")
    data = _Tensors(ds, dev)
    rows = list(ds.episodes().values())
    y, p, loss = _predict_episodes(model, data, rows, batch)
    metrics = classification_metrics(y, p, ds.intents)
    metrics.update(loss=loss, checkpoint=str(checkpoint), data=str(data_path), provenance=provenance())
    if out_dir is not None:
        o = Path(out_dir)
        _atomic_write(o / "metrics.json", lambda f: f.write(json.dumps(metrics, indent=2).encode()))
        _plot_confusion(metrics, o / "confusion.png", f"GAIN {ds.meta.get('world', '')} eval")
    return metrics
