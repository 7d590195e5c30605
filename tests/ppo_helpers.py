"""A piece the MAPPO actor-wrapper tests share: the policy PPO's epochs start from."""

from __future__ import annotations

import torch


def record_training_start(learner, seen: dict) -> None:
    """Make `learner`'s next update record, before its first epoch, the policy it trains from:
    ``seen["logits"]`` (one row per agent-step in play, in the flat order of the rollout; the
    recurrent actor's chunks put back in that order) and ``seen["x"]``, the actor inputs."""

    def spy(xa):
        with torch.no_grad():
            if learner.config.recurrent:
                t = {k: torch.as_tensor(v) for k, v in learner.buffer.data.items()}
                chunks = learner._chunks(t, learner._actor_features(t), t["masks"].reshape(-1), learner.buffer.data)
                dist, rows = learner._chunk_policy(chunks)
                seen["logits"] = torch.empty_like(dist.logits).index_copy(0, rows, dist.logits)
            else:
                seen["logits"] = learner._dist(xa).logits
        seen["x"] = xa

    learner._before_epochs = spy
