"""Critic diagnostic for the replay ISO-MAGCG (issue 12): mean Q against Monte-Carlo returns.

    .venv/bin/python tools/diag_replay_q.py runs/replay12/navigation_n4/iso_magcg_replay/seed_0

Two measures, on a run folder's checkpoint (its replay buffer included):

* **replay**: the stored transitions, each world's steps oldest first, cut into episodes
  where the replay ring's ``first`` flag starts one (a time limit, a reset at an
  evaluation, or every robot done).  G_t = r_t + gamma (1 - terminated_t) G_{t+1} per
  robot, 0 past the end.  That is the return of the policy that *collected* the row
  (older policies for old rows), the measure issue 12 reported; the newest ``--recent``
  fraction is reported apart, as the closest to the current policy.
* **fresh**: ``--episodes`` new episodes of the current policy, sampled actions (the
  policy whose value the twin-min target estimates), G_t as above.

Q(s_t, a_t, p_t) is Q1 (and min(Q1, Q2) where the learner has twin critics) at the stored
action and GAIN's p_t.  For each it prints mean Q, mean G, their correlation and mean
Q - G over robot-steps in play; "exact" rows are those whose episode ended with the
robot terminated (no truncated tail in G), "head" rows those or rows with >= 150 steps
left in their episode (the critic bootstraps through the time limit, so on late rows of
a truncated episode a truncated G is not what Q estimates).  Writes JSON with ``--out``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


HEAD = 150  # "head" rows: at least this many steps left in the episode (truncated tail weight <= gamma^150)


def returns(rewards: np.ndarray, terminated: np.ndarray, gamma: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """G (T, N) of one episode; exact (T, N): the robot terminated before the episode ended
    (no truncated tail); head (T, N): exact or at least HEAD steps left."""
    T, N = rewards.shape
    G = np.zeros((T, N))
    exact = np.zeros((T, N), bool)
    g, ex = np.zeros(N), np.zeros(N, bool)
    for t in range(T - 1, -1, -1):
        g = np.where(terminated[t], rewards[t], rewards[t] + gamma * g)
        ex = terminated[t] | ex
        G[t], exact[t] = g, ex
    left = (T - np.arange(T))[:, None]
    return G, exact, exact | (left >= HEAD)


def summarise(q: np.ndarray, g: np.ndarray) -> dict:
    if len(q) < 2:
        return {"n": int(len(q))}
    return {"n": int(len(q)), "q_mean": float(q.mean()), "mc_mean": float(g.mean()),
            "corr": float(np.corrcoef(q, g)[0, 1]), "bias": float((q - g).mean()),
            "rmse": float(np.sqrt(((q - g) ** 2).mean()))}


def q_values(learner, obs, state, masks, actions, carry, probs=None):
    """Q1 and min(Q1, Q2) (or Q1 again) (B, N) at the taken actions."""
    import torch

    with torch.no_grad():
        o, m = torch.as_tensor(obs), torch.as_tensor(masks)
        if learner.gain is not None:
            if probs is None:
                _, p = learner._intents(learner.gain, o, torch.as_tensor(carry).float(), m)
            else:
                p = torch.as_tensor(probs) * m[..., None]
        else:
            p = o.new_zeros(*m.shape, 0)
        slots = torch.cat([learner._encode_actions(torch.as_tensor(actions), m), p], -1)
        s = torch.as_tensor(state)
        q1 = learner.critic(s, slots, m)
        q2 = learner.critic2(s, slots, m) if hasattr(learner, "critic2") else q1
        return q1.numpy(), torch.minimum(q1, q2).numpy()


def replay_measure(learner, gamma: float, recent: float) -> dict:
    """Q against G over the replay ring: each world's steps, oldest first, cut into episodes
    where the next step starts one (the buffer's ``first`` flag)."""
    d = learner.buffer.all()  # (T, B, ...) oldest first
    T, B, N = d["masks"].shape
    q1 = np.zeros((T, B, N), np.float32)
    qm = np.zeros_like(q1)
    for lo in range(0, T, 512):
        sl = slice(lo, min(T, lo + 512))
        flat = {k: d[k][sl].reshape(-1, *d[k].shape[2:]) for k in ("obs", "state", "masks", "actions", "carry")}
        a, b = q_values(learner, flat["obs"], flat["state"], flat["masks"], flat["actions"],
                        flat["carry"].astype(np.float32))
        q1[sl], qm[sl] = a.reshape(-1, B, N), b.reshape(-1, B, N)
    G = np.zeros((T, B, N))
    exact = np.zeros((T, B, N), bool)
    head = np.zeros((T, B, N), bool)
    for k in range(B):
        starts = np.flatnonzero(d["first"][1:, k]) + 1  # an episode starts there
        for ep in np.split(np.arange(T), starts):
            # the oldest segment may begin mid-episode: its G is still exact (it looks forward);
            # the newest may be cut by the present, like a truncation
            G[ep, k], exact[ep, k], head[ep, k] = returns(d["rewards"][ep, k], d["terminated"][ep, k], gamma)
    m = d["masks"]
    newest = np.zeros((T, 1, 1), bool)
    newest[int(T * (1 - recent)):] = True
    out = {"rows": int(T * B), "recent_fraction": recent}
    for name, sel in (("all", m), ("recent", m & newest), ("head", m & head), ("exact", m & exact)):
        out[name] = {"q1": summarise(q1[sel], G[sel]), "qmin": summarise(qm[sel], G[sel])}
    return out


def fresh_measure(learner, env_factory, episodes: int, seed: int, gamma: float, num_envs: int) -> dict:
    from iso_mj.rollout.engine import Subscriber
    from iso_mj.rollout.episodes import LearnerPolicy, run_episodes

    policy = LearnerPolicy(learner, explore=True)
    per_world: dict[int, list] = {}
    done_eps: list = []

    class Rec(Subscriber):
        def on_step(self, rollout, batch):
            q1, qm = q_values(learner, batch.obs, batch.state, batch.masks, batch.actions, None,
                              probs=policy.intent_probs)
            for k in np.flatnonzero(batch.active):
                per_world.setdefault(k, []).append((q1[k], qm[k], batch.rewards[k], batch.terminated[k], batch.masks[k]))
                if batch.done[k]:
                    done_eps.append(per_world.pop(k))

    run_episodes(env_factory, policy, episodes, seed, num_envs=num_envs, subscribers=[Rec()])
    qs1, qsm, gs, ms, exs, hs = [], [], [], [], [], []
    for ep in done_eps:
        q1, qm, r, term, m = (np.stack(x) for x in zip(*ep))
        G, ex, hd = returns(r, term, gamma)
        qs1.append(q1), qsm.append(qm), gs.append(G), ms.append(m), exs.append(ex), hs.append(hd)
    q1, qm, G, m, ex, hd = (np.concatenate(x) for x in (qs1, qsm, gs, ms, exs, hs))
    out = {"episodes": len(done_eps)}
    for name, sel in (("all", m), ("head", m & hd), ("exact", m & ex)):
        out[name] = {"q1": summarise(q1[sel], G[sel]), "qmin": summarise(qm[sel], G[sel])}
    return out


def main() -> int:
    import torch

    torch.set_num_threads(1)
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="an iso_magcg_replay run folder (config.json and checkpoint.pt)")
    ap.add_argument("--episodes", type=int, default=16)
    ap.add_argument("--seed", type=int, default=777_000)
    ap.add_argument("--recent", type=float, default=0.25)
    ap.add_argument("--out")
    args = ap.parse_args()
    res = measure(args.run, args.episodes, args.seed, args.recent)
    for where in ("replay", "fresh"):
        for sub, v in res[where].items():
            if isinstance(v, dict):
                for q, s in v.items():
                    if "q_mean" in s:
                        print(f"{where:>6} {sub:>6} {q:>4}: n {s['n']:6d}  mean Q {s['q_mean']:+7.2f}  MC {s['mc_mean']:+7.2f}"
                              f"  corr {s['corr']:+.2f}  bias {s['bias']:+6.2f}  rmse {s['rmse']:.2f}")
                    else:
                        print(f"{where:>6} {sub:>6} {q:>4}: n {s['n']}")
    if args.out:
        Path(args.out).write_text(json.dumps(res, indent=2) + "\n")
    return 0


def measure(run: Path, episodes: int, seed: int, recent: float) -> dict:
    """Both measures on a run folder's checkpoint, with fresh episodes of the world it trained on."""
    from iso_mj.experiment.checkpoints import CheckpointError, learner_from_checkpoint, load_checkpoint, open_run
    from iso_mj.worlds import make_env

    try:
        saved, checkpoint, _ = open_run(run)  # the versioned world id: a moved version is refused
    except CheckpointError as error:
        sys.exit(str(error))
    if saved["learner"] != "iso_magcg_replay":
        sys.exit(f"{run} is a {saved['learner']} run; this tool reads iso_magcg_replay's replay ring and critics")
    payload = load_checkpoint(checkpoint)
    learner = learner_from_checkpoint(payload)
    gamma = float(learner.config.gamma)
    env_cfg = {k: v for k, v in saved["env"]["config"].items() if k != "seed"}
    return {"checkpoint": str(checkpoint), "env_steps": payload["runner"].get("env_steps"),
            "updates": getattr(learner, "n_updates", None), "gamma": gamma,
            "replay": replay_measure(learner, gamma, recent),
            "fresh": fresh_measure(learner, lambda i: make_env(saved["env"]["name"], **env_cfg),
                                   episodes, seed, gamma, int(saved["run"]["num_envs"]))}


if __name__ == "__main__":
    raise SystemExit(main())
