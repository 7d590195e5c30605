"""Fit the defense intention labeller (DTW + Ward, paper 3.2.4 (2)) on defense_v0 windows.

    .venv/bin/python tools/fit_defense_labeller.py            # writes assets/labellers/defense_v0.npz

Episodes of the defense world are run with the scripted heuristic (intercepting,
supporting), with uniform random forces (wandering), and with a mix of roles
drawn per defender and episode (heuristic, random, hold a post near the base,
flee the nearest intruder), so that every intent's behaviour occurs in the
windows, at several team sizes; every defender's Tw-step windows of the features
of ``iso_mj.intent.dtw`` (rebuilt from the recorded infos, as ``iso-mj labels
stats`` does) are pooled, ``DefenseClusterLabeller.fit`` clusters a seeded
subsample and names the clusters, and the fitted labeller is saved, then read
back and checked to predict the same labels. The file name carries the env
version: refit and bump it with the env (``defense_v1.npz``) when the
dynamics change. The summary printed at the end (clusters, names, label
shares, self-consistency with the window naming rules) is the fit's record.

Never fit on synthetic windows: the centroids must be windows of the world
the labeller runs in.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from iso_mj import make_env
from iso_mj.worlds.defense.heuristic import defense_heuristic
from iso_mj.worlds.scripted import random_policy
from iso_mj.intent.dataset import collect_dataset
from iso_mj.intent.dtw import DEFENSE_INTENTS, DefenseClusterLabeller, DefenseParams, name_windows, sliding_windows
from iso_mj.worlds.defense.labels import defense_dataset_features

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = ROOT / "assets" / "labellers" / "defense_v0.npz"
ROLES = ("heuristic", "random", "hold", "retreat")


class RolePolicy:
    """Each defender plays one role per episode (ROLES, drawn with a seeded RNG).

    hold: go to a post 2 m from the base centre (at the origin, as in the
    heuristic) with a PD force command and stay there; retreat: full force away
    from the nearest active intruder; heuristic and random: those policies'
    commands for that defender.
    """

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self.roles: np.ndarray | None = None
        self.posts: np.ndarray | None = None

    def new_episode(self, _episode: int = -1) -> None:
        self.roles = None  # drawn at the first step, when the team size is known

    def __call__(self, env) -> dict:
        n = len(env.possible_agents)
        if self.roles is None:
            self.roles = self.rng.integers(0, len(ROLES), n)
            angle = self.rng.uniform(0, 2 * np.pi, n)
            self.posts = 2.0 * np.stack([np.cos(angle), np.sin(angle)], axis=1)
        pos, vel = env.positions, env.velocities
        command = np.zeros((n, 2))
        hold = self.posts - pos
        command[:] = (2.0 * hold - 1.5 * vel) / max(env.config.max_speed, 1e-9)
        active = np.flatnonzero(env.active)
        if len(active):
            q = env.intruder_positions[active]
            away = pos[:, None] - q[None]
            nearest = away[np.arange(n), np.argmin(np.linalg.norm(away, axis=2), axis=1)]
            flee = nearest / np.maximum(np.linalg.norm(nearest, axis=1, keepdims=True), 1e-9)
            command[self.roles == ROLES.index("retreat")] = flee[self.roles == ROLES.index("retreat")]
        command /= np.maximum(np.linalg.norm(command, axis=1, keepdims=True), 1.0)
        scripted = defense_heuristic(env)
        sampled = random_policy(env)
        out = {}
        for i, agent in enumerate(env.possible_agents):
            if agent not in scripted:
                continue
            role = ROLES[self.roles[i]]
            out[agent] = {"heuristic": scripted[agent], "random": sampled[agent]}.get(
                role, command[i].astype(np.float32)
            )
        return out


POLICIES = ("heuristic", "random", "roles")


def collect_windows(agents: list[int], episodes: int, seed: int, params: DefenseParams) -> tuple[np.ndarray, dict]:
    """Full Tw-step windows (N, Tw, 5) of every defender in play, from both policies."""
    pooled, record = [], {}
    for n in agents:
        env = make_env("defense", n_agents=n, seed=seed, intent_labels=False)
        for name in POLICIES:
            if name == "roles":
                policy = RolePolicy(seed + n)
                ds = collect_dataset(env, policy, episodes, seed, name, on_episode=policy.new_episode)
            else:
                policy = {"heuristic": defense_heuristic, "random": random_policy}[name]
                ds = collect_dataset(env, policy, episodes, seed, name)
            count = 0
            for ep in np.unique(ds.episode):
                rows = np.flatnonzero(ds.episode == ep)
                rows = rows[np.argsort(ds.step[rows])]
                windows = sliding_windows(defense_dataset_features(ds, rows, params), params.window)
                # Padded windows (the first Tw - 1 steps) repeat one frame: not real behaviour.
                keep = ds.alive[rows].copy()
                keep[: params.window - 1] = False
                pooled.append(windows[keep])
                count += int(keep.sum())
            record[f"n={n} {name}"] = {"episodes": episodes, "steps": len(ds), "windows": count}
    return np.concatenate(pooled), record


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=int, nargs="+", default=[8, 12], help="team sizes to run")
    parser.add_argument("--episodes", type=int, default=4, help="episodes per team size and policy")
    parser.add_argument("--seed", type=int, default=0)
    # 30, not DefenseParams' 5: cut at 5 the Ward tree of our windows names no
    # cluster Support or Hold (so the online labeller could never say them);
    # at 30 every intent has clusters. Several clusters may share a name.
    parser.add_argument("--clusters", type=int, default=30)
    parser.add_argument("--max-fit-windows", type=int, default=DefenseParams().max_fit_windows)
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = parser.parse_args()

    params = DefenseParams(n_clusters=args.clusters, max_fit_windows=args.max_fit_windows, seed=args.seed)
    start = time.perf_counter()
    windows, record = collect_windows(args.agents, args.episodes, args.seed, params)
    collected = time.perf_counter() - start
    labeller = DefenseClusterLabeller(params).fit(windows)
    fitted = time.perf_counter() - start - collected

    args.out.parent.mkdir(parents=True, exist_ok=True)
    labeller.save(args.out)
    back = DefenseClusterLabeller.load(args.out)
    check = windows[np.random.default_rng(args.seed).choice(len(windows), min(2000, len(windows)), replace=False)]
    predicted = back.predict(check)
    if not np.array_equal(predicted, labeller.predict(check)):
        raise SystemExit(f"{args.out} does not read back to the same labeller")

    sizes = np.bincount(labeller.fit_clusters_, minlength=len(labeller.names))
    own = name_windows(check, params)
    summary = {
        "out": str(args.out),
        "windows": int(len(windows)),
        "fit_windows": int(len(labeller.fit_index_)),
        "runs": record,
        "clusters": [
            {"name": DEFENSE_INTENTS[k], "fit_members": int(s)} for k, s in zip(labeller.names, sizes)
        ],
        "intents_without_cluster": [name for k, name in enumerate(DEFENSE_INTENTS) if k not in labeller.names],
        "label_share_on_held_windows": {
            name: float((predicted == k).mean()) for k, name in enumerate(DEFENSE_INTENTS)
        },
        "agreement_with_window_naming": float((predicted == own).mean()),
        "seconds": {"collect": round(collected, 1), "fit": round(fitted, 1)},
    }
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
