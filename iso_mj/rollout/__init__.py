"""The one rollout layer: K worlds stepped together as batched (K, N, ...) arrays.

Every episode loop goes through it: training and evaluation (experiment.runner),
`experiment.evaluation.run_episodes` (`iso-mj env`), data sets (intent.dataset),
replays (viz.rerun.record_episodes) and checkpoint policies.

- `Rollout` (engine.py): K worlds, one batched policy call per step, finished worlds reset
  from a seeder under the one seeding rule (`seed_episode`), subscribers fed each step.
- `WorldSlot` / `Layout` (packing.py): one world's dicts <-> rows of arrays.
- `run_episodes`, `LearnerPolicy`, `BatchPolicy` (episodes.py): E seeded episodes with a
  batch policy or a scripted ``policy(env) -> dict``.

Parallelism: processes, not threads.  MuJoCo drops the GIL inside mj_step, but in our
worlds the physics is only about half of an env step (measured on this 2-core machine,
navigation n = 4: env.step 195-240 us, of which frame_skip x mj_step 105-120 us); the
rest (observations, rewards, contacts, labels, packing) is Python under the GIL.  A
thread pool over 8 worlds was *slower* than one thread (0.38x at n = 4, 0.54x at n = 20:
the two threads hand the GIL back and forth at every mj_step), while one worker process
per core, each owning K/T worlds and answering over a pipe, ran at 0.9-2x depending on
the load of the shared machine.  So ``threads = T > 1`` means T processes: this one steps
the first K/T worlds while T - 1 forked workers (each building its own worlds from the
factory) step the rest; T = 1 steps every world in this process, the only mode where a
subscriber may read the env objects themselves (replays).
The thread pool is kept as ``backend="threads"`` so that tools/bench_train.py can measure
the choice again.
"""

from iso_mj.rollout.engine import EpisodeList, Rollout, RolloutError, StepBatch, Subscriber, WorldSeeds
from iso_mj.rollout.episodes import BatchPolicy, EpisodeStats, IntentScore, LearnerPolicy, is_batch_policy, run_episodes
from iso_mj.rollout.packing import Layout, WorldSlot, seed_episode

__all__ = [
    "BatchPolicy",
    "EpisodeList",
    "EpisodeStats",
    "IntentScore",
    "Layout",
    "LearnerPolicy",
    "Rollout",
    "RolloutError",
    "StepBatch",
    "Subscriber",
    "WorldSeeds",
    "WorldSlot",
    "is_batch_policy",
    "run_episodes",
    "seed_episode",
]
