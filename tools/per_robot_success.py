"""Which robots of a navigation checkpoint reach their targets: per-robot reach rates over
greedy (or sampled) episodes, beside the team's TSR and the product of the rates (what TSR
would be if the robots failed independently).  A diagnostic for learners whose TSR sits low:
is the team short of coordination, or is each robot a weak driver?

    .venv/bin/python tools/per_robot_success.py RUN [RUN ...] --episodes 20 --seed 1000 [--sampled]

RUN is a navigation run folder (config.json and checkpoint.pt); the env is the one the run
trained on, and episode e resets with seed + e.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "disable")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from iso_mj.experiment.checkpoints import CheckpointError, load_policy, open_run  # noqa: E402


def reach_rates(run: Path, episodes: int, seed: int, sampled: bool) -> tuple[np.ndarray, float]:
    """(N,) the share of episodes in which each robot reached its target, and the team's TSR."""
    try:
        saved, checkpoint, env = open_run(run)
    except CheckpointError as error:
        sys.exit(str(error))
    if not saved["env"]["name"].startswith("navigation"):
        sys.exit(f"{run} was trained on {saved['env']['name']}; this tool reads navigation runs")
    policy = load_policy(checkpoint, env, explore=sampled)
    reached = np.zeros((episodes, env.n_agents), bool)
    success = np.zeros(episodes, bool)
    for e in range(episodes):
        obs, _ = env.reset(seed=seed + e)
        new_episode = True
        while env.agents:
            actions = policy.act_dict(obs, env.possible_agents, new_episode=new_episode)
            new_episode = False
            obs, _, _, _, infos = env.step(actions)
            for i, agent in enumerate(env.possible_agents):
                reached[e, i] |= bool(infos.get(agent, {}).get("reached", False))
        success[e] = bool(env.episode_stats["success"])
    return reached.mean(0), float(success.mean())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", type=Path, help="navigation run folders")
    ap.add_argument("--episodes", type=int, default=20, help="episodes per run (default 20)")
    ap.add_argument("--seed", type=int, default=1000, help="reset seed of the first episode (default 1000)")
    ap.add_argument("--sampled", action="store_true", help="sample actions instead of greedy ones")
    args = ap.parse_args()
    for run in args.runs:
        rates, tsr = reach_rates(run, args.episodes, args.seed, args.sampled)
        print(f"{run}: reach {' / '.join(f'{r:.2f}' for r in rates)} (mean {rates.mean():.2f}, "
              f"product {np.prod(rates):.2f}), TSR {tsr:.2f}")


if __name__ == "__main__":
    main()
