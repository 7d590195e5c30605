"""defense's data-gathering mix (iso_mj.intent.gathering.DefenseMix) bound to the env,
over the heuristic (it reads the intruders from the env, so not over a checkpoint)."""

from __future__ import annotations

from iso_mj.intent.gathering import DefenseMix, ScriptedMix
from iso_mj.rollout import BatchPolicy
from iso_mj.worlds.defense.heuristic import defense_heuristic
from iso_mj.worlds.defense.task import DefenseEnv


def defense_mix(env: DefenseEnv, inner: BatchPolicy | None = None) -> ScriptedMix:
    """The mix over the heuristic; ValueError for a checkpoint (no observation-level mix)."""
    if inner is not None:
        raise ValueError(f"mix over a checkpoint: {env.world_name} has no observation-level mix, only `mix` over its heuristic")
    return ScriptedMix(DefenseMix(), defense_heuristic)
