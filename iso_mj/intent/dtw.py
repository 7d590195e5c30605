"""Defense intention labels: DTW windows, Ward clustering, clusters named by rules.

Paper section 3.2.4 (2): trajectories are cut into windows of Tw = 20 steps,
pairwise distances are Dynamic Time Warping distances, windows are grouped by
hierarchical agglomerative clustering with Ward linkage, and each cluster's
centroid is labelled. The paper labelled centroids by hand; here
``name_windows`` applies fixed rules to the centroid instead, so that labels
are reproducible.

Pipeline:

1. ``defense_features`` turns each defender's state into a per-step feature
   vector (``FEATURE_NAMES``): distance to the nearest alive intruder, the
   defender's own speed toward it (approach speed), distance to the base
   centre, speed, and a support flag (another defender, closer to the same
   intruder and engaging it, is within support_radius).
2. ``sliding_windows`` cuts (T, n, F) features into one window of the last
   Tw steps per step; the first Tw - 1 steps are padded by repeating the first
   frame, so every step has a label and online equals batch.
3. ``DefenseClusterLabeller.fit`` z-scores the features, computes the DTW
   distance matrix with a library (dtaidistance's C code, or tslearn), runs
   ``scipy.cluster.hierarchy.linkage(squareform(D), method="ward")`` and cuts
   the tree into n_clusters. Each cluster's centroid is its DTW medoid (the
   member with the least summed DTW distance to the others): an average of
   windows under DTW needs barycentre averaging, while the medoid is a real
   window, so the naming rules read physically consistent numbers.
4. ``predict`` gives a new window the name of its nearest centroid by DTW: the argmin
   of the same distances, found by a compiled search that skips centroids proven
   farther than the best so far (``iso_mj.intent.kernels``), so the online labeller
   costs tens of microseconds a step instead of a distance matrix through Python.

Ward on DTW distances: scipy's Ward uses the Lance-Williams update, which is
exact only for Euclidean distances. DTW is not Euclidean (not even a metric:
the triangle inequality can fail), so here Ward is a heuristic "merge the pair
that least increases within-cluster spread" criterion, the dendrogram may have
inversions, and cluster heights are not variances. We keep it because the
paper does and because it gives compact, even-sized clusters in practice; the
labels come from the nearest-medoid rule and the naming rules, not from the
heights.

DTW here is dtaidistance's: the square root of the sum, along the best warping
path, of squared Euclidean distances between frames (tslearn's cdist_dtw is
the same quantity). The paper writes the sum without the root; the root is
monotone, so nearest centroids are the same, and it keeps distances on a
Euclidean-like scale for Ward.

Naming rules on a window's mean features, in precedence order:

    Hold      slow (speed < hold_speed) within base_radius + hold_margin of the base
    Support   support flag set on at least support_fraction of the window
    Intercept approach speed toward the nearest intruder > approach_speed
    Retreat   approach speed < -approach_speed (moving away from it)
    Patrol    otherwise
"""

from __future__ import annotations

import dataclasses
import json
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy.cluster.hierarchy import fcluster, linkage
from scipy.spatial.distance import squareform

from iso_mj.atomic import atomic_write
from iso_mj.intent.checks import CheckResult, summarise_checks
from iso_mj.intent.kernels import defense_features_kernel, frame_costs, nearest_centroids, nearest_from_costs
from iso_mj.intent.rules import NO_LABEL

DEFENSE_INTENTS: tuple[str, ...] = ("Intercept", "Patrol", "Support", "Retreat", "Hold")
INTERCEPT, PATROL, SUPPORT, RETREAT, HOLD = range(5)

FEATURE_NAMES: tuple[str, ...] = (
    "intruder_distance",
    "approach_speed",
    "base_distance",
    "speed",
    "support",
)
F_DIST, F_APPROACH, F_BASE, F_SPEED, F_SUPPORT = range(5)

FORMAT_VERSION = 1
"""Version of the saved labeller file; bump it when its content changes."""
_KIND = "iso_mj.intent.DefenseClusterLabeller"
_TINY = 1e-9


class LabellerFileError(ValueError):
    """A saved labeller file that cannot be read: garbled, wrong kind or version."""


@dataclass(frozen=True)
class DefenseParams:
    """Parameters of the defense labeller. Tw = 20 is the paper's; the naming
    thresholds are ours (the paper named clusters by hand)."""

    window: int = 20
    """Tw: steps per window."""
    n_clusters: int = 5
    """Clusters cut from the Ward tree; several may get the same name."""
    approach_speed: float = 0.3
    """Intercept above this mean speed toward the nearest intruder, Retreat
    below minus this (m/s)."""
    hold_speed: float = 0.2
    """Hold needs a mean speed below this (m/s) ..."""
    base_radius: float = 3.0
    """... and a mean distance to the base centre within base_radius + hold_margin (m)."""
    hold_margin: float = 1.0
    support_radius: float = 3.0
    """Support: another defender engaging the same intruder, and closer to it,
    within this distance (m) ..."""
    support_fraction: float = 0.5
    """... on at least this share of the window's steps."""
    no_intruder_distance: float = 50.0
    """Intruder distance reported when no intruder is alive (m)."""
    max_fit_windows: int = 2000
    """fit subsamples to this many windows (the distance matrix is N^2)."""
    seed: int = 0
    """Seed of that subsampling."""
    backend: str = "auto"
    """DTW library: "dtaidistance", "tslearn", or "auto" (dtaidistance if installed)."""

    def __post_init__(self) -> None:
        if self.window < 1 or self.n_clusters < 1 or self.max_fit_windows < 2:
            raise ValueError("window and n_clusters must be >= 1, max_fit_windows >= 2")
        if self.backend not in ("auto", "dtaidistance", "tslearn"):
            raise ValueError(f"unknown DTW backend {self.backend!r}")


@dataclass(frozen=True)
class DefenseTrajectory:
    """Whole defense trajectories over T steps.

    def_pos, def_vel: (T, n, 2) defender positions and velocities.
    int_pos: (T, m, 2) intruder positions; int_alive: (T, m) bool or None.
    base: (2,) base centre.
    def_alive: (T, n) bool or None (all alive).
    """

    def_pos: np.ndarray
    def_vel: np.ndarray
    int_pos: np.ndarray
    int_alive: np.ndarray | None = None
    base: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(2))
    def_alive: np.ndarray | None = None

    def __post_init__(self) -> None:
        dp = np.asarray(self.def_pos, dtype=float)
        if dp.ndim != 3 or dp.shape[-1] != 2:
            raise ValueError(f"def_pos must be (T, n, 2), got {dp.shape}")
        dv = np.asarray(self.def_vel, dtype=float)
        if dv.shape != dp.shape:
            raise ValueError(f"def_vel has shape {dv.shape}, expected {dp.shape}")
        ip = np.asarray(self.int_pos, dtype=float)
        if ip.ndim != 3 or ip.shape[0] != dp.shape[0] or ip.shape[-1] != 2:
            raise ValueError(f"int_pos must be (T, m, 2), got {ip.shape}")
        ia = np.ones(ip.shape[:2], bool) if self.int_alive is None else np.asarray(self.int_alive, bool)
        da = np.ones(dp.shape[:2], bool) if self.def_alive is None else np.asarray(self.def_alive, bool)
        if ia.shape != ip.shape[:2] or da.shape != dp.shape[:2]:
            raise ValueError("int_alive must be (T, m) and def_alive (T, n)")
        object.__setattr__(self, "def_pos", dp)
        object.__setattr__(self, "def_vel", dv)
        object.__setattr__(self, "int_pos", ip)
        object.__setattr__(self, "int_alive", ia)
        object.__setattr__(self, "def_alive", da)
        object.__setattr__(self, "base", np.asarray(self.base, dtype=float).reshape(2))


# ---------------------------------------------------------------------------
# Features and windows
# ---------------------------------------------------------------------------


def defense_features(
    def_pos: np.ndarray,
    def_vel: np.ndarray,
    int_pos: np.ndarray,
    int_alive: np.ndarray,
    base: np.ndarray,
    params: DefenseParams = DefenseParams(),
    def_alive: np.ndarray | None = None,
) -> np.ndarray:
    """Per-step defender features (FEATURE_NAMES) for any leading shape L.

    def_pos, def_vel: (*L, n, 2); int_pos: (*L, m, 2); int_alive: (*L, m);
    base: (2,); def_alive: (*L, n) or None. Returns (*L, n, 5).

    For each defender: the distance to its nearest alive intruder (the first of equals;
    ``no_intruder_distance`` when none is alive), its velocity along the unit vector to that
    intruder (0 when none), its distance to the base, its speed, and the support flag (1 when
    another alive defender on the same nearest intruder, closer to it and approaching it
    faster than ``approach_speed``, is within ``support_radius``). One compiled loop
    (``kernels.defense_features_kernel``) serves the batch and the online labeller alike.
    """
    p = params
    def_pos = np.asarray(def_pos, dtype=np.float64)
    lead, n = def_pos.shape[:-2], def_pos.shape[-2]
    m = np.shape(int_pos)[-2]
    flat = (int(np.prod(lead, dtype=np.int64)),)
    pos = np.ascontiguousarray(def_pos).reshape(*flat, n, 2)
    vel = np.ascontiguousarray(np.broadcast_to(np.asarray(def_vel, dtype=np.float64), def_pos.shape)).reshape(*flat, n, 2)
    ipos = np.ascontiguousarray(np.broadcast_to(np.asarray(int_pos, dtype=np.float64), (*lead, m, 2))).reshape(*flat, m, 2)
    ialive = np.ascontiguousarray(np.broadcast_to(np.asarray(int_alive, dtype=bool), (*lead, m))).reshape(*flat, m)
    dalive = (np.ones((*flat, n), dtype=bool) if def_alive is None else
              np.ascontiguousarray(np.broadcast_to(np.asarray(def_alive, dtype=bool), (*lead, n))).reshape(*flat, n))
    out = np.empty((*flat, n, len(FEATURE_NAMES)))
    defense_features_kernel(
        pos, vel, ipos, ialive, dalive, np.asarray(base, dtype=np.float64).reshape(2),
        p.approach_speed, p.support_radius, p.no_intruder_distance, _TINY, out,
    )
    return out.reshape(*lead, n, len(FEATURE_NAMES))


def trajectory_features(traj: DefenseTrajectory, params: DefenseParams = DefenseParams()) -> np.ndarray:
    """Features of a whole trajectory, (T, n, 5)."""
    return defense_features(
        traj.def_pos, traj.def_vel, traj.int_pos, traj.int_alive, traj.base, params, traj.def_alive
    )


def sliding_windows(features: np.ndarray, window: int) -> np.ndarray:
    """(T, n, F) -> (T, n, window, F): the window ending at each step, the
    first window - 1 steps padded with the first frame. A read-only view."""
    pad = np.repeat(features[:1], window - 1, axis=0)
    full = np.concatenate([pad, features], axis=0)
    view = sliding_window_view(full, window, axis=0)  # (T, n, F, window)
    return np.swapaxes(view, -1, -2)


# ---------------------------------------------------------------------------
# Naming rules
# ---------------------------------------------------------------------------


def name_windows(windows: np.ndarray, params: DefenseParams = DefenseParams()) -> np.ndarray:
    """Intent of each window from its mean features: (..., Tw, 5) -> (...) int64.

    Used on cluster centroids by fit, and on every window by auto_check_defense.
    """
    p = params
    mean = np.asarray(windows, dtype=float).mean(axis=-2)
    label = np.full(mean.shape[:-1], PATROL, dtype=np.int64)
    label[mean[..., F_APPROACH] < -p.approach_speed] = RETREAT
    label[mean[..., F_APPROACH] > p.approach_speed] = INTERCEPT
    label[mean[..., F_SUPPORT] >= p.support_fraction] = SUPPORT
    hold = (mean[..., F_SPEED] < p.hold_speed) & (mean[..., F_BASE] <= p.base_radius + p.hold_margin)
    label[hold] = HOLD
    return label


# ---------------------------------------------------------------------------
# DTW by library
# ---------------------------------------------------------------------------


def _backend(name: str) -> str:
    if name != "auto":
        return name
    try:
        import dtaidistance  # noqa: F401
    except ImportError:
        return "tslearn"
    return "dtaidistance"


# Below this many pairs dtaidistance runs single-threaded: OpenMP start-up
# costs more than it saves on a step's few dozen pairs, and under CPU
# contention it made an online step 10x slower in our measurements.
_PARALLEL_PAIRS = 5000


def dtw_distances(a: np.ndarray, b: np.ndarray | None = None, backend: str = "auto") -> np.ndarray:
    """DTW distances between windows: a (N, Tw, F), b (M, Tw, F) or None -> (N, M)
    (or the symmetric (N, N) with b = None)."""
    a = np.ascontiguousarray(a, dtype=np.double)
    backend = _backend(backend)
    if backend == "tslearn":
        # Imported only here: tslearn's first import compiles numba code (seconds).
        from tslearn.metrics import cdist_dtw

        return cdist_dtw(a) if b is None else cdist_dtw(a, np.asarray(b, dtype=np.double))
    from dtaidistance import dtw_ndim

    if b is None:
        pairs = len(a) * (len(a) - 1) // 2
        d = dtw_ndim.distance_matrix_fast(a, parallel=pairs > _PARALLEL_PAIRS)
        np.fill_diagonal(d, 0.0)
        return d
    b = np.ascontiguousarray(b, dtype=np.double)
    n, m = a.shape[0], b.shape[0]
    both = np.concatenate([a, b], axis=0)
    # Only the a-by-b block is computed.
    d = dtw_ndim.distance_matrix_fast(both, block=((0, n), (n, n + m)), parallel=n * m > _PARALLEL_PAIRS)
    return d[:n, n:]


# ---------------------------------------------------------------------------
# The labeller
# ---------------------------------------------------------------------------


class DefenseClusterLabeller:
    """DTW + Ward clustering of defender windows, clusters named by rules.

    After ``fit``: ``centroids`` (k, Tw, 5) raw-feature medoid windows,
    ``names`` (k,) indices into DEFENSE_INTENTS, ``mean``/``std`` (5,) the
    feature scaling used for DTW, ``fit_clusters_`` the cluster of each fitted
    window.
    """

    def __init__(self, params: DefenseParams = DefenseParams()) -> None:
        self.params = params
        self.centroids: np.ndarray | None = None
        self.names: np.ndarray | None = None
        self.mean: np.ndarray | None = None
        self.std: np.ndarray | None = None
        self.fit_clusters_: np.ndarray | None = None
        self.fit_index_: np.ndarray | None = None

    @property
    def fitted(self) -> bool:
        return self.centroids is not None

    def _scale(self, windows: np.ndarray) -> np.ndarray:
        return (windows - self.mean) / self.std

    def _check_windows(self, windows: np.ndarray) -> np.ndarray:
        windows = np.asarray(windows, dtype=float)
        if windows.ndim != 3 or windows.shape[1:] != (self.params.window, len(FEATURE_NAMES)):
            raise ValueError(
                f"windows must be (N, {self.params.window}, {len(FEATURE_NAMES)}), got {windows.shape}"
            )
        return windows

    def fit(self, windows: np.ndarray) -> DefenseClusterLabeller:
        """Cluster windows (N, Tw, 5) and name the clusters. Returns self."""
        p = self.params
        windows = self._check_windows(windows)
        if len(windows) < 2:
            raise ValueError("fit needs at least 2 windows")
        index = np.arange(len(windows))
        if len(windows) > p.max_fit_windows:
            rng = np.random.default_rng(p.seed)
            index = np.sort(rng.choice(len(windows), p.max_fit_windows, replace=False))
        sample = windows[index]
        self.mean = sample.mean(axis=(0, 1))
        # A constant feature (e.g. no support anywhere) must not divide by zero.
        self.std = np.maximum(sample.std(axis=(0, 1)), 1e-6)
        dist = dtw_distances(self._scale(sample), backend=p.backend)
        tree = linkage(squareform(dist, checks=False), method="ward")
        k = min(p.n_clusters, len(sample))
        clusters = fcluster(tree, t=k, criterion="maxclust") - 1
        ids = np.unique(clusters)
        medoids = []
        for c in ids:
            members = np.flatnonzero(clusters == c)
            within = dist[np.ix_(members, members)].sum(axis=1)
            medoids.append(members[np.argmin(within)])
        # Renumber clusters 0..k-1 in the order of `ids`.
        remap = np.full(clusters.max() + 1, -1)
        remap[ids] = np.arange(len(ids))
        self.fit_clusters_ = remap[clusters]
        self.fit_index_ = index
        self.centroids = sample[np.asarray(medoids)].copy()
        self.names = name_windows(self.centroids, p)
        return self

    def predict_cluster(self, windows: np.ndarray) -> np.ndarray:
        """Nearest centroid by DTW of each window (N, Tw, 5) -> (N,) cluster index.

        The argmin of ``dtw_distances(windows, centroids)`` (scaled), ties to the lower
        index, computed without the full matrix (``kernels.nearest_centroids``)."""
        if not self.fitted:
            raise RuntimeError("DefenseClusterLabeller is not fitted")
        windows = self._check_windows(windows)
        frames = np.ascontiguousarray(self._scale(windows).transpose(1, 0, 2))  # (Tw, N, 5)
        return self.nearest_at(frames, np.array([self.params.window - 1]), np.zeros(len(windows), np.int64))[0]

    def nearest_at(self, frames: np.ndarray, ends: np.ndarray, hints: np.ndarray) -> np.ndarray:
        """Nearest centroid of each robot's window of scaled frames (S, n, 5) ending at each
        row of `ends` (E,) -> (E, n); `hints` (n,) the clusters to try first (any valid
        index: the result does not depend on them, only the time it takes)."""
        out = np.empty((len(ends), frames.shape[1]), dtype=np.int64)
        nearest_centroids(frames, np.asarray(ends, dtype=np.int64), self.scaled_centroids(), hints, out)
        return out

    def scaled_centroids(self) -> np.ndarray:
        """The centroids z-scored as windows are for DTW, (k, Tw, 5), computed once."""
        key = (id(self.centroids), id(self.mean), id(self.std))
        if getattr(self, "_scaled_key", None) != key:
            self._scaled = np.ascontiguousarray(self._scale(self.centroids))
            self._scaled_key = key
        return self._scaled

    def predict(self, windows: np.ndarray) -> np.ndarray:
        """Intent of each window (N, Tw, 5) -> (N,) int64 indices into DEFENSE_INTENTS."""
        return self.names[self.predict_cluster(windows)]

    def label_features(self, features: np.ndarray, alive: np.ndarray | None = None) -> np.ndarray:
        """Batch labels from per-step features (T, n, 5) -> (T, n) int64, NO_LABEL if dead.

        The window of each step is that of ``sliding_windows`` (the first frame repeated
        before the start)."""
        if not self.fitted:
            raise RuntimeError("DefenseClusterLabeller is not fitted")
        features = np.asarray(features, dtype=float)
        if features.ndim != 3 or features.shape[2] != len(FEATURE_NAMES):
            raise ValueError(f"features must be (T, n, {len(FEATURE_NAMES)}), got {features.shape}")
        T, n = features.shape[:2]
        w = self.params.window
        if T == 0:
            return np.zeros((0, n), dtype=np.int64)
        scaled = self._scale(features)
        frames = np.ascontiguousarray(np.concatenate([np.repeat(scaled[:1], w - 1, axis=0), scaled]))
        clusters = self.nearest_at(frames, np.arange(w - 1, T + w - 1), np.zeros(n, np.int64))
        labels = self.names[clusters]
        if alive is not None:
            labels = np.where(alive, labels, NO_LABEL)
        return labels

    def label_trajectory(self, traj: DefenseTrajectory) -> np.ndarray:
        """Batch labels of a whole trajectory, (T, n) int64."""
        return self.label_features(trajectory_features(traj, self.params), traj.def_alive)

    # -- persistence -------------------------------------------------------

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the fitted labeller to `path` (npz), atomically: a temporary
        file in the same folder, flushed to disk, then renamed over `path`, so
        a crash leaves either the old file or the new one, never half of one."""
        if not self.fitted:
            raise RuntimeError("DefenseClusterLabeller is not fitted")
        path = Path(path)
        arrays = {
            "kind": np.array(_KIND),
            "format_version": np.array(FORMAT_VERSION, dtype=np.int64),
            "intents": np.array(DEFENSE_INTENTS),
            "feature_names": np.array(FEATURE_NAMES),
            "params_json": np.array(json.dumps(dataclasses.asdict(self.params), sort_keys=True)),
            "centroids": self.centroids,
            "names": self.names.astype(np.int64),
            "mean": self.mean,
            "std": self.std,
        }
        with atomic_write(path) as f:
            np.savez(f, **arrays)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> DefenseClusterLabeller:
        """Read a labeller written by ``save``; LabellerFileError if the file is
        garbled, of another kind, or of another format version."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {key: z[key] for key in z.files}
        except FileNotFoundError:
            raise
        except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as e:
            raise LabellerFileError(f"{path}: not a readable labeller file ({e})") from e
        if not isinstance(data, dict) or "kind" not in data or str(data["kind"]) != _KIND:
            raise LabellerFileError(f"{path}: not a {_KIND} file")
        version = int(data.get("format_version", -1))
        if version != FORMAT_VERSION:
            raise LabellerFileError(
                f"{path}: labeller format version {version}, this code reads version "
                f"{FORMAT_VERSION}; refit the labeller"
            )
        missing = {"intents", "feature_names", "params_json", "centroids", "names", "mean", "std"} - set(data)
        if missing:
            raise LabellerFileError(f"{path}: missing fields {sorted(missing)}")
        if tuple(data["intents"].tolist()) != DEFENSE_INTENTS:
            raise LabellerFileError(f"{path}: intents {data['intents'].tolist()} != {list(DEFENSE_INTENTS)}")
        if tuple(data["feature_names"].tolist()) != FEATURE_NAMES:
            raise LabellerFileError(f"{path}: features {data['feature_names'].tolist()} != {list(FEATURE_NAMES)}")
        try:
            params = DefenseParams(**json.loads(str(data["params_json"])))
        except (TypeError, ValueError) as e:
            raise LabellerFileError(f"{path}: bad parameters ({e})") from e
        centroids = np.asarray(data["centroids"], dtype=float)
        names = np.asarray(data["names"], dtype=np.int64)
        k = len(centroids)
        if (
            centroids.shape[1:] != (params.window, len(FEATURE_NAMES))
            or names.shape != (k,)
            or names.min(initial=0) < 0
            or names.max(initial=0) >= len(DEFENSE_INTENTS)
            or data["mean"].shape != (len(FEATURE_NAMES),)
            or data["std"].shape != (len(FEATURE_NAMES),)
        ):
            raise LabellerFileError(f"{path}: inconsistent array shapes")
        out = cls(params)
        out.centroids = centroids
        out.names = names
        out.mean = np.asarray(data["mean"], dtype=float)
        out.std = np.asarray(data["std"], dtype=float)
        return out


# ---------------------------------------------------------------------------
# Online
# ---------------------------------------------------------------------------


class DefenseOnlineLabeller:
    """Online defense labels: each step's windows (the last Tw frames per defender) matched
    to the fitted centroids by DTW. A frame's DTW cell costs against every centroid frame
    are computed once, when it arrives (``kernels.frame_costs``), and kept in a ring of Tw
    slots; each step then runs only the recursion, for all centroids at once
    (``kernels.nearest_from_costs``). Equal to ``DefenseClusterLabeller.label_trajectory``
    on the same data."""

    def __init__(
        self,
        labeller: DefenseClusterLabeller,
        n_agents: int,
        base: tuple[float, float] | np.ndarray = (0.0, 0.0),
    ) -> None:
        if not labeller.fitted:
            raise ValueError("the labeller must be fitted (or loaded) first")
        self.labeller = labeller
        self.params = labeller.params
        self.n_agents = n_agents
        self.base = np.array(base, dtype=float).reshape(2)
        w, k = self.params.window, len(labeller.centroids)
        self._centroids_t = np.ascontiguousarray(labeller.scaled_centroids().transpose(1, 2, 0))  # (Tw, 5, k)
        self._costs = np.zeros((n_agents, w, w, k))  # [robot, ring slot, centroid frame, centroid]
        self._raw = np.zeros((1, n_agents, len(FEATURE_NAMES)))
        self._clusters = np.zeros(n_agents, dtype=np.int64)
        self._t = 0
        self._all_alive = np.ones(n_agents, dtype=bool)
        p = self.params
        self._constants = (p.approach_speed, p.support_radius, p.no_intruder_distance, _TINY)

    def reset(self) -> None:
        """Forget the window (call at env.reset)."""
        self._t = 0

    def step(
        self,
        def_pos: np.ndarray,
        def_vel: np.ndarray,
        int_pos: np.ndarray,
        int_alive: np.ndarray | None = None,
        def_alive: np.ndarray | None = None,
    ) -> np.ndarray:
        """Labels of this step.

        def_pos, def_vel: (n, 2); int_pos: (m, 2); int_alive: (m,) or None;
        def_alive: (n,) or None. Returns (n,) int64 into DEFENSE_INTENTS, NO_LABEL if dead.
        """
        n = self.n_agents
        if int_alive is None:
            int_alive = np.ones(len(int_pos), dtype=bool)
        alive = self._all_alive if def_alive is None else np.asarray(def_alive, dtype=bool)
        int_pos = np.asarray(int_pos, dtype=np.float64)
        defense_features_kernel(
            np.asarray(def_pos, dtype=np.float64).reshape(1, n, 2),
            np.asarray(def_vel, dtype=np.float64).reshape(1, n, 2),
            int_pos.reshape(1, -1, 2), np.asarray(int_alive, dtype=bool).reshape(1, -1),
            alive.reshape(1, n), self.base, *self._constants, self._raw,
        )
        w, lab = self.params.window, self.labeller
        frame = (self._raw[0] - lab.mean) / lab.std
        slot = self._t % w
        frame_costs(frame, self._centroids_t, self._costs[:, slot])  # straight into its ring slot
        if self._t == 0:
            self._costs[:] = self._costs[:, :1]  # same edge padding as sliding_windows
        self._t += 1
        nearest_from_costs(self._costs, self._t % w, self._clusters)
        labels = lab.names[self._clusters]
        labels[~alive] = NO_LABEL
        return labels


def auto_check_defense(
    features: np.ndarray,
    labels: np.ndarray,
    params: DefenseParams = DefenseParams(),
    alive: np.ndarray | None = None,
) -> CheckResult:
    """Re-test defense labels (T, n) by applying the naming rules to each
    label's own window (features (T, n, 5)), not to its cluster's centroid:
    the label passes when the window itself shows the behaviour it names.
    Steps before the first full window are not checked."""
    features = np.asarray(features, dtype=float)
    labels = np.asarray(labels)
    T, n = features.shape[:2]
    if labels.shape != (T, n):
        raise ValueError(f"labels have shape {labels.shape}, expected {(T, n)}")
    own = name_windows(sliding_windows(features, params.window), params)
    checked = np.zeros((T, n), dtype=bool)
    checked[params.window - 1 :] = True
    if alive is not None:
        checked &= np.asarray(alive, dtype=bool)
    return summarise_checks(labels, own == labels, checked, DEFENSE_INTENTS)
