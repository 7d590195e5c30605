"""What a trained policy's robots do in collection: a behaviour check, not a benchmark.

    .venv/bin/python tools/collection_behaviour.py results/bench_learning/<run>/collection-easy_n6/mappo/seed_0
    .venv/bin/python tools/collection_behaviour.py RUN --episodes 10 --sampled --late 100

Plays a run's checkpoint (greedy, or sampled with ``--sampled``) on fresh episodes
(seeds ``--seed``, ``--seed`` + 1, ...) of the world and config it was trained on, and
reports, for the steps from ``--late`` on (after the opening rush):

* success, deliveries (light and heavy apart: a heavy one needs two robots), the step of
  each delivery and the team's return by term, per episode;
* robots holding nothing: how often they stand still (speed < 0.05 m/s), how often that
  is next to another robot (centres within ``CROWD`` m: a jam) or alone while a resource
  still needs a hand (parked), and their action mix (grip and release with nothing held
  keep the wheels' last command, so a robot whose last command was stop stays parked);
* robots holding a resource: how often they stand still, and how often next to another
  robot; how often the resource has more holders than it needs (a light one needs 1 hand,
  a heavy one 2), how often a heavy one is held alone or by its two, and their action mix;
* grips that join a resource someone already holds, out of all grips;
* pace, over the whole episode: how long a robot goes from holding nothing to a grip, how
  long a hold lasts to its delivery, how far a held resource gets towards the depot a step,
  and the turn balance (the share of the steps with the wheels turning that turn left: a
  policy that steers one way only must turn 330 degrees for a 30 degree correction);
* carrying by facing, over the whole episode too: each holder's heading against its
  resource's way to the depot (towards it, away from it, sideways), with the wheels' command
  mix and the resource's progress in each, and how often a held resource moves away from the
  depot. A hitched robot turns freely under its hitch, so towing works driving either way;
  what matters is that it drives forward when it faces the depot and backward when it faces away.

``--heuristic`` plays the scripted policy on the same world and episodes instead, for a
side-by-side reference.

The figures in the closing notes' behaviour checks come from this tool.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

ACTIONS = ("stop", "forward", "backward", "left", "right", "grip", "release")
STILL = 0.05  # m/s: a robot slower than this stands still
CROWD = 0.7  # m between robot centres (chassis radius 0.3 each): in each other's way


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="a run folder (config.json and checkpoint.pt)")
    ap.add_argument("--episodes", type=int, default=6)
    ap.add_argument("--seed", type=int, default=100, help="first episode seed (training evaluations draw their own from the run seed)")
    ap.add_argument("--sampled", action="store_true", help="sample actions instead of the greedy argmax")
    ap.add_argument("--late", type=int, default=100, help="count steps from this one on")
    ap.add_argument("--heuristic", action="store_true", help="play the scripted policy instead of the checkpoint")
    args = ap.parse_args()

    from iso_mj.experiment.checkpoints import CheckpointError, load_policy, open_run
    from iso_mj.worlds.collection.heuristic import collection_heuristic
    from iso_mj.worlds.collection.task import GRIP, LEFT, RELEASE, RIGHT

    assert ACTIONS[GRIP] == "grip" and ACTIONS[RELEASE] == "release", "ACTIONS must follow the world's action ids"

    try:
        saved, checkpoint, env = open_run(args.run)
    except CheckpointError as error:
        sys.exit(str(error))
    if not saved["env"]["name"].startswith("collection"):
        sys.exit(f"{args.run} was trained on {saved['env']['name']}; this tool reads collection runs")
    policy = None if args.heuristic else load_policy(checkpoint, env, explore=args.sampled)

    n_actions = len(ACTIONS)
    free_mix, held_mix = np.zeros(n_actions), np.zeros(n_actions)
    free_steps = free_still = free_jammed = free_parked = held_steps = held_still = held_jammed = 0
    over_held = heavy_alone = heavy_pair = grips = joins = 0
    successes = delivered = delivered_heavy = 0
    to_grip, to_delivery, progress = [], [], []  # pace: steps free before a grip, steps held before a delivery
    progress_facing = []  # the holder's facing (an index into FACINGS) of each `progress` entry
    turns = np.zeros(2)  # left, right: turning steps of every robot
    FACINGS = ("facing the depot", "facing away", "sideways")
    carry_mix = np.zeros((3, len(ACTIONS)))  # facing x wheel command of the holders
    for ep in range(args.episodes):
        obs, _ = env.reset(seed=args.seed + ep)
        new_episode = True
        free_for = np.zeros(env.n_agents, dtype=np.int64)
        held_for = np.zeros(env.n_agents, dtype=np.int64)
        arrivals = []  # "<step>L" or "<step>H" for each delivery this episode: is the episode long enough?
        while env.agents:
            if policy is None:
                acts = collection_heuristic(env)
            else:
                acts = policy.act_dict(obs, env.possible_agents, new_episode=new_episode)
            new_episode = False
            live = np.array([a in acts for a in env.possible_agents])
            a = np.array([acts.get(x, 0) for x in env.possible_agents])
            grip, holders = env.grip.copy(), env.holders()
            held = np.maximum(grip, 0)
            free = live & (grip < 0)
            holding = live & (grip >= 0)
            if env.step_count >= args.late:
                still = np.linalg.norm(env.velocities, axis=1) < STILL
                gaps = np.linalg.norm(env.positions[:, None] - env.positions[None], axis=2)
                np.fill_diagonal(gaps, np.inf)
                crowded = (gaps < CROWD).any(axis=1)
                wanted = bool((~env.delivered & (env.hands_free() > 0)).any())  # a resource still needs a hand
                free_steps += int(free.sum())
                free_still += int((free & still).sum())
                free_jammed += int((free & still & crowded).sum())
                free_parked += int((free & still & ~crowded).sum()) if wanted else 0
                held_still += int((holding & still).sum())
                held_jammed += int((holding & still & crowded).sum())
                np.add.at(free_mix, a[free], 1)
                np.add.at(held_mix, a[holding], 1)
                need = env.hands_needed()[held]
                held_steps += int(holding.sum())
                over_held += int((holding & (holders[held] > need)).sum())
                heavy_alone += int((holding & env.heavy[held] & (holders[held] == 1)).sum())
                heavy_pair += int((holding & env.heavy[held] & (holders[held] == 2)).sum())
            was_delivered, depot_gap = env.delivered.copy(), np.linalg.norm(env.resource_positions - env.depot, axis=1)
            way = env.depot - env.resource_positions[held]  # each holder's resource's way home
            facing = np.einsum("ij,ij->i", env.cos_sin, way) / np.maximum(np.linalg.norm(way, axis=1), 1e-9)
            facing = np.where(facing > 0.5, 0, np.where(facing < -0.5, 1, 2))  # towards, away, sideways
            obs, _, _, _, _ = env.step(acts)
            motion = env.motion_commands  # the wheels' command this step (grip and release keep the last one)
            turns += ((motion == LEFT) & live).sum(), ((motion == RIGHT) & live).sum()
            gap_now = np.linalg.norm(env.resource_positions - env.depot, axis=1)
            delivered_now = ~was_delivered & env.delivered
            arrivals += [f"{env.step_count}{'H' if env.heavy[r] else 'L'}" for r in np.flatnonzero(delivered_now)]
            carrying = holding & ~delivered_now[held]
            progress += (depot_gap - gap_now)[grip[carrying]].tolist()
            progress_facing += facing[carrying].tolist()
            np.add.at(carry_mix, (facing[carrying], motion[carrying]), 1)
            to_grip += free_for[free & (env.grip >= 0)].tolist()
            to_delivery += (held_for + 1)[holding & delivered_now[held]].tolist()
            free_for = np.where(env.grip < 0, np.where(free, free_for + 1, 0), 0)
            held_for = np.where(env.grip >= 0, np.where(holding, held_for + 1, 0), 0)
            took = free & (env.grip >= 0) & (a == GRIP)  # grips that took hold this step
            grips += int(took.sum())
            joins += int((took & (holders[np.maximum(env.grip, 0)] >= 1)).sum())
        stats = env.episode_stats
        successes += int(stats["success"])
        delivered += int(stats["delivered"])
        heavy_home = int((env.delivered & env.heavy).sum())
        delivered_heavy += heavy_home
        terms = " ".join(f"{k.removeprefix('return_')} {v:.1f}" for k, v in stats.items() if k.startswith("return_"))
        print(f"episode {ep} (seed {args.seed + ep}): success {int(stats['success'])}, delivered "
              f"{int(stats['delivered'])} ({heavy_home} heavy), {env.step_count} steps; return {stats['return']:.1f} ({terms}); delivered at steps "
              f"{' '.join(arrivals) or 'none'} (L light, H heavy)")

    def share(x: int, of: int) -> str:
        return f"{x / of:.2f}" if of else "n/a"

    def mix(counts: np.ndarray) -> str:
        total = counts.sum()
        return ", ".join(f"{name} {c / total:.2f}" for name, c in zip(ACTIONS, counts) if c) if total else "none"

    mode = "heuristic" if args.heuristic else "sampled" if args.sampled else "greedy"
    print(f"\n{mode}, {args.episodes} episodes: TSR {successes / args.episodes:.2f}, "
          f"{delivered / args.episodes:.1f} of {env.config.n_resources} resources delivered an episode"
          + (f", {delivered_heavy / args.episodes:.1f} of them of the {env.config.n_heavy} heavy" if env.config.n_heavy else ""))
    print(f"from step {args.late} on, robots holding nothing ({free_steps} robot-steps): still {share(free_still, free_steps)} "
          f"(jammed, another robot within {CROWD} m: {share(free_jammed, free_steps)}; parked alone while a resource needs "
          f"a hand: {share(free_parked, free_steps)}); actions: {mix(free_mix)}")
    print(f"robots holding a resource ({held_steps} robot-steps): still {share(held_still, held_steps)} (jammed "
          f"{share(held_jammed, held_steps)}), more holders than it needs {share(over_held, held_steps)}, "
          f"a heavy one alone {share(heavy_alone, held_steps)}, a heavy one by two {share(heavy_pair, held_steps)}; actions: {mix(held_mix)}")
    print(f"grips onto a resource already held: {joins} of {grips}")

    def median(x: list) -> str:
        return f"{np.median(x):.0f}" if x else "n/a"

    print(f"pace: {median(to_grip)} steps from holding nothing to a grip (median of {len(to_grip)}), "
          f"{median(to_delivery)} from a grip to its delivery (median of {len(to_delivery)}); a held resource "
          f"gets {np.mean(progress) if progress else float('nan'):.3f} m closer to the depot a step; "
          f"the wheels turn left on {share(int(turns[0]), int(turns.sum()))} of the turning steps")
    carried = int(carry_mix.sum())
    steps, faced = np.asarray(progress), np.asarray(progress_facing)
    backwards = int((steps < -0.005).sum())
    parts = [f"{name} {share(int(carry_mix[k].sum()), carried)} (wheels: {mix(carry_mix[k])}; "
             f"{steps[faced == k].mean() if (faced == k).any() else float('nan'):+.3f} m a step)"
             for k, name in enumerate(FACINGS)]
    print(f"carrying by facing ({carried} robot-steps): " + ", ".join(parts)
          + f"; the resource moves away from the depot on {share(backwards, carried)} of them")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
