"""Does a COMA run's critic fit?  Q(s, u) of the taken joint action against the discounted
Monte-Carlo team return, on fresh sampled episodes: a diagnostic, not a benchmark.

    .venv/bin/python tools/coma_critic_fit.py results/bench_learning/baselines_1M/navigation_n4/coma/seed_0
    .venv/bin/python tools/coma_critic_fit.py RUN --episodes 20 --seed 500

Plays the run's checkpoint with its own acting policy (sampled, as in training) on episodes
``--seed``, ``--seed`` + 1, ... of the world and config it was trained on.  At every step it
reads the critic's Q_i(s, u) for the actions taken (the mean over the robots in play: the
critic's target is the team's return, the same for every robot) and compares it with
G_t = sum_k gamma^k r_{t+k}, the team's discounted return from t to the episode's end.  An
episode cut by the time limit lacks the tail its critic bootstraps, so its last 100 steps
(gamma^100 = 0.37 at gamma 0.99) are left out.  Prints the returns' mean and spread, the
mean Q, the RMSE and the correlation: a fitted critic has an RMSE well under the returns'
spread and a clearly positive correlation.

The COMA figures in the README (2026-12-22) come from this tool with 10 episodes.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CUT_TAIL = 100  # steps dropped at the end of a time-limit-cut episode


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="a COMA run folder (config.json and checkpoint.pt)")
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--seed", type=int, default=500, help="first episode seed (training evaluations draw their own from the run seed)")
    args = ap.parse_args()

    import torch

    torch.set_num_threads(1)
    from iso_mj.experiment.checkpoints import learner_from_checkpoint, load_checkpoint
    from iso_mj.worlds import make_env

    config_path, checkpoint = args.run / "config.json", args.run / "checkpoint.pt"
    for path in (config_path, checkpoint):
        if not path.is_file():
            sys.exit(f"{path} not found: give a run folder with config.json and checkpoint.pt")
    saved = json.loads(config_path.read_text())
    if saved["learner"] != "coma":
        sys.exit(f"{args.run} is a {saved['learner']} run; this tool reads COMA's critic")
    learner = learner_from_checkpoint(load_checkpoint(checkpoint))
    # the versioned id (navigation_v0): make_env refuses a world whose version has moved on
    env = make_env(saved["env"]["name"], **{k: v for k, v in saved["env"]["config"].items() if k != "seed"})
    agents = env.possible_agents
    start = int(env.action_space(agents[0]).start)
    blank = np.zeros(env.observation_space(agents[0]).shape, np.float32)

    q_all, g_all = [], []
    for ep in range(args.episodes):
        obs, _ = env.reset(seed=args.seed + ep)
        carry = learner.initial_carry(1)
        q_steps, rewards, cut = [], [], False
        while env.agents:
            live = np.array([a in env.agents for a in agents])
            o = np.stack([obs.get(a, blank) for a in agents])[None].astype(np.float32)
            s = env.state()[None].astype(np.float32)
            out = learner.act(o, live[None], explore=True, carry=carry)
            carry = out.carry
            with torch.no_grad():
                taken = torch.as_tensor(out.actions - start)
                u = torch.nn.functional.one_hot(taken, learner.A).float()
                q = learner.critic(torch.as_tensor(s), torch.as_tensor(o), u, torch.as_tensor(live[None]))
                q = q.gather(-1, taken[..., None]).squeeze(-1)[0].numpy()
            obs, reward, _, truncated, _ = env.step({a: int(out.actions[0, i]) for i, a in enumerate(agents) if live[i]})
            q_steps.append(float(q[live].mean()))
            rewards.append(float(sum(reward.values())))
            cut = any(truncated.values())
        returns = np.zeros(len(rewards))
        after = 0.0
        for t in reversed(range(len(rewards))):
            after = rewards[t] + learner.config.gamma * after
            returns[t] = after
        keep = max(0, len(rewards) - CUT_TAIL) if cut else len(rewards)
        q_all.append(np.array(q_steps[:keep]))
        g_all.append(returns[:keep])
    q, g = np.concatenate(q_all), np.concatenate(g_all)
    if len(q) < 2:
        sys.exit("too few steps kept: play more episodes (--episodes)")
    print(f"{args.run}: {len(q)} steps of {args.episodes} sampled episodes; Monte-Carlo return mean {g.mean():.1f} "
          f"sd {g.std():.1f}; Q mean {q.mean():.1f}; RMSE {np.sqrt(np.mean((q - g) ** 2)):.1f}; "
          f"correlation {np.corrcoef(q, g)[0, 1]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
