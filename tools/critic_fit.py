"""Does a run's joint value fit?  The learner's value of the taken joint action against the
discounted Monte-Carlo team return, on fresh episodes of its own acting policy: a diagnostic,
not a benchmark.

    .venv/bin/python tools/critic_fit.py results/bench_learning/baselines_1M/navigation_n4/coma/seed_0
    .venv/bin/python tools/critic_fit.py RUN [RUN ...] --episodes 20 --seed 500

The value read per learner, against the return its own regression target estimates:
  coma    Q_i(s, u) of the centralised critic for the taken u (the mean over the robots in
          play), against the team's summed reward
  qmix    Q_tot(s, u) = the mixer of the agents' Q_i(tau_i, u_i) on the state, the same
  qtran   Q_jt(s, u) of the joint action-value network, the same
  maddpg  each robot's critic Q_i(x, a_1..a_N) against that robot's own reward (every
          robot-step in play is one sample)

Plays the run's checkpoint with its acting policy (sampled, or epsilon-greedy at the
schedule's final epsilon, as in training) on episodes ``--seed``, ``--seed`` + 1, ... of the
world and config it was trained on, and compares the value with G_t = sum_k gamma^k r_{t+k},
the team's discounted return from t to the episode's end.  An episode cut by the time limit
lacks the tail its value bootstraps, so its last 100 steps (gamma^100 = 0.37 at gamma 0.99)
are left out.  Prints the returns' mean and spread, the mean value, the RMSE and the
correlation: a fitted value has an RMSE well under the returns' spread and a clearly positive
correlation, and a mean value far above the mean return is overestimation.

The COMA, QTRAN and MADDPG figures in the README (2026-12-22) come from this tool with 10 episodes.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CUT_TAIL = 100  # steps dropped at the end of a time-limit-cut episode


def joint_values(learner, algo: str, state, obs, live, actions, carry_before, carry_after):
    """The learner's value of the joint action `actions` (B, N), 0-based, taken at this step:
    (B,) for a team value, (B, N) for MADDPG's per-robot ones; the carries are the recurrent
    states before and after the step's observation."""
    import torch
    import torch.nn.functional as F

    s, o, m = (torch.as_tensor(x) for x in (state, obs, live))
    taken = torch.as_tensor(actions)
    u = F.one_hot(taken, learner.A).float()
    with torch.no_grad():
        if algo == "coma":
            q = learner.critic(s, o, u, m).gather(-1, taken[..., None]).squeeze(-1)
            return ((q * m).sum(-1) / m.sum(-1).clamp_min(1)).numpy()
        if algo == "qmix":
            from iso_mj.learners.offpolicy import with_agent_id

            q, _ = learner.agent.step(with_agent_id(o, learner.N), torch.as_tensor(carry_before))
            q_taken = q.gather(-1, taken[..., None]).squeeze(-1) * m
            return learner.mixer(q_taken, s).numpy()
        if algo == "qtran":
            return learner.mixer.joint_q(s, torch.as_tensor(carry_after), u, m).numpy()
        if algo == "maddpg":
            return learner.q_values(s, u, m).numpy()
    raise ValueError(f"{algo}: no joint value read here; supported: {', '.join(SUPPORTED)}")


SUPPORTED = ("coma", "qmix", "qtran", "maddpg")
PER_ROBOT = ("maddpg",)  # values and returns per robot, not the team's


def fit(run: Path, episodes: int, seed: int) -> dict:
    import torch

    from iso_mj.experiment.checkpoints import CheckpointError, learner_from_checkpoint, load_checkpoint, open_run

    try:
        saved, checkpoint, env = open_run(run)  # the versioned world id: a moved version is refused
    except CheckpointError as error:
        sys.exit(str(error))
    algo = saved["learner"]
    if algo not in SUPPORTED:
        sys.exit(f"{run} is a {algo} run; this tool reads the joint values of {', '.join(SUPPORTED)}")
    learner = learner_from_checkpoint(load_checkpoint(checkpoint))
    agents = env.possible_agents
    start = int(env.action_space(agents[0]).start)
    blank = np.zeros(env.observation_space(agents[0]).shape, np.float32)

    per_robot = algo in PER_ROBOT
    v_all, g_all = [], []
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        carry = learner.initial_carry(1)
        values, rewards, lives, cut = [], [], [], False
        while env.agents:
            live = np.array([a in env.agents for a in agents])
            o = np.stack([obs.get(a, blank) for a in agents])[None].astype(np.float32)
            s = env.state()[None].astype(np.float32)
            out = learner.act(o, live[None], explore=True, carry=carry)
            v = joint_values(learner, algo, s, o, live[None], out.actions - start, carry, out.carry)
            carry = out.carry
            obs, reward, _, truncated, _ = env.step({a: int(out.actions[0, i]) for i, a in enumerate(agents) if live[i]})
            r = np.array([reward.get(a, 0.0) for a in agents])
            # per robot: (N,) values and rewards; the team: one value, the summed reward
            values.append(v[0] if per_robot else np.full(1, v[0]))
            rewards.append(r if per_robot else np.full(1, r.sum()))
            lives.append(live if per_robot else np.ones(1, bool))
            cut = any(truncated.values())
        rewards_t, returns = np.stack(rewards), np.zeros((len(rewards), len(rewards[0])))
        after = np.zeros(len(rewards[0]))
        for t in reversed(range(len(rewards))):
            after = rewards_t[t] + learner.config.gamma * after
            returns[t] = after
        keep = max(0, len(rewards) - CUT_TAIL) if cut else len(rewards)
        in_play = np.stack(lives)[:keep]
        v_all.append(np.stack(values)[:keep][in_play])
        g_all.append(returns[:keep][in_play])
    v, g = np.concatenate(v_all), np.concatenate(g_all)
    if len(v) < 2:
        sys.exit("too few steps kept: play more episodes (--episodes)")
    return {"run": str(run), "learner": algo, "samples": len(v), "per_robot": per_robot, "episodes": episodes,
            "return_mean": float(g.mean()), "return_sd": float(g.std()), "value_mean": float(v.mean()),
            "rmse": float(np.sqrt(np.mean((v - g) ** 2))), "correlation": float(np.corrcoef(v, g)[0, 1])}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=Path, nargs="+", help=f"run folders (config.json, checkpoint.pt) of {', '.join(SUPPORTED)}")
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--seed", type=int, default=500, help="first episode seed (training evaluations draw their own from the run seed)")
    args = ap.parse_args()

    import torch

    torch.set_num_threads(1)
    for run in args.runs:
        r = fit(run, args.episodes, args.seed)
        what = "robot-steps" if r["per_robot"] else "steps"
        print(f"{run} ({r['learner']}): {r['samples']} {what} of {r['episodes']} acting-policy episodes; Monte-Carlo "
              f"return mean {r['return_mean']:.1f} sd {r['return_sd']:.1f}; value mean {r['value_mean']:.1f}; "
              f"RMSE {r['rmse']:.1f}; correlation {r['correlation']:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
