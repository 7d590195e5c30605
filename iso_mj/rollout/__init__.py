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
thread pool of 2 over 8 worlds was *slower* than one thread (0.38x at n = 4, 0.54x at
n = 20: the threads hand the GIL back and forth at every mj_step).  Two independent
processes each ran as fast as one alone (about 2x in total); one pipe-driven worker per
core came out between 0.5x and 0.9x of serial in a first test while the shared machine
filled up, and with every core taken by other work no scheme gains (tools/bench_train.py
measures it again).  So ``threads = T > 1`` means T processes: this one steps a chunk
of the worlds while T - 1 forked workers (each building its own worlds from the factory)
step the rest; T = 1 steps every world in this process, the only mode where a subscriber
may read the env objects themselves (replays).  The thread pool is kept as
``backend="threads"`` so that the choice can be measured again.
"""

from iso_mj.rollout.engine import EpisodeList, Rollout, RolloutError, StepBatch, Subscriber, WorldSeeds
from iso_mj.rollout.episodes import BatchPolicy, EpisodeStats, IntentAccuracy, IntentScore, LearnerPolicy, is_batch_policy, run_episodes
from iso_mj.rollout.packing import Layout, WorldSlot, seed_episode

__all__ = [
    "BatchPolicy",
    "EpisodeList",
    "EpisodeStats",
    "IntentAccuracy",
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
