"""Policies by name, for the commands that run one: heuristic, random, or a checkpoint.

A scripted policy is ``policy(env) -> {agent: action}`` (it reads the world itself and runs
inside each world's process); a checkpoint gives a batch policy (`CheckpointPolicy`) that
acts for every world of the rollout at once from its arrays. Every episode loop takes
either (iso_mj.rollout.run_episodes)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from iso_mj.envs.base import MujocoParallelEnv
from iso_mj.worlds.scripted import Policy, heuristic_for, random_policy
from iso_mj.rollout import BatchPolicy

POLICY_HELP = ("heuristic | random | noisy[:EPS] (heuristic, each action random with prob. EPS, default 0.3) | "
               "mix[:CHECKPOINT] (data-gathering mix: waits, yields, detours over the heuristic or a checkpoint) | "
               "PATH to a training checkpoint")


def noisy(policy: Policy, epsilon: float) -> Policy:
    """`policy` with each robot's action replaced, with probability `epsilon`, by a sample
    of its action space. The coin and the sample come from the action space's own seeded
    generator, so a seeded episode stays reproducible. Gives labelled data sets the
    variety (waits, turns) that a clean heuristic rarely shows."""
    if not 0.0 <= epsilon <= 1.0:
        raise ValueError(f"noisy policy: epsilon must be in [0, 1], got {epsilon}")

    def act(env: MujocoParallelEnv) -> dict:
        actions = policy(env)
        for agent in actions:
            space = env.action_space(agent)
            if space.np_random.random() < epsilon:
                actions[agent] = space.sample()
        return actions

    return act


def mix_policy(env: MujocoParallelEnv, checkpoint: str | None = None) -> Policy | BatchPolicy:
    """The data-gathering mix of `env`'s world (its spec's `mix`) over its heuristic, or (with
    `checkpoint`, a run checkpoint's path) over that trained policy."""
    from iso_mj.worlds import WORLDS

    world = env.world_name
    spec = WORLDS.get(world)
    if spec is None or spec.mix is None:
        have = ", ".join(sorted(name for name, s in WORLDS.items() if s.mix is not None))
        raise ValueError(f"no data-gathering mix for world {world!r}; available: {have}")
    inner = None
    if checkpoint is not None:
        if not Path(checkpoint).is_file():
            raise ValueError(f"mix:{checkpoint}: no checkpoint file at {checkpoint}")
        from iso_mj.experiment.checkpoints import load_policy

        inner = load_policy(checkpoint, env)
    return spec.mix(env, inner)


def checkpoint_payload(spec: str) -> dict[str, Any] | None:
    """The loaded checkpoint that the policy `spec` names (a file), or None for a scripted
    policy: load it once, read its env settings, then pass it to `resolve_policy`."""
    if not Path(spec).is_file():
        return None
    from iso_mj.experiment.checkpoints import load_checkpoint

    return load_checkpoint(spec)


def checkpoint_env_settings(payload: dict[str, Any] | None, world: str) -> dict[str, Any]:
    """The env settings that a checkpoint (`checkpoint_payload`) was trained with, to play it
    in `world` as it trained (its reward options, observation blocks, team size); {} for a
    scripted policy (None), for another world or for a checkpoint that predates the record.
    The caller's own settings go on top."""
    if payload is None:
        return {}
    from iso_mj.experiment.evaluation import trained_env_config

    return trained_env_config(payload, world)


def resolve_policy(spec: str, env: MujocoParallelEnv, explore: bool = False,
                   payload: dict[str, Any] | None = None) -> Policy | BatchPolicy:
    """The policy called `spec` for `env`; a path loads a trained learner's checkpoint (greedy,
    or sampled with `explore`: a ValueError for any other policy, which has no greedy form),
    unless the caller has loaded it already (`payload`, from `checkpoint_payload`)."""
    if explore and not Path(spec).is_file():
        raise ValueError(f"sampled actions need a checkpoint policy (a run's checkpoint.pt); {spec!r} is not a "
                         f"file. The scripted policies ({POLICY_HELP.split(' | mix')[0]}) always act as they are")
    if spec == "heuristic":
        return heuristic_for(env.world_name)
    if spec == "random":
        return random_policy
    if spec == "noisy" or spec.startswith("noisy:"):
        epsilon = spec.partition(":")[2]
        try:
            value = float(epsilon) if epsilon else 0.3
        except ValueError:
            raise ValueError(f"noisy policy: {epsilon!r} is not a number; use e.g. noisy:0.3") from None
        return noisy(heuristic_for(env.world_name), value)
    if spec == "mix" or spec.startswith("mix:"):  # data-gathering mixes (iso_mj.intent.gathering)
        return mix_policy(env, spec.partition(":")[2] or None)
    path = Path(spec)
    if path.exists():
        from iso_mj.experiment.checkpoints import load_policy

        return load_policy(path, env, explore=explore, payload=payload)
    raise ValueError(f"unknown policy {spec!r}: expected {POLICY_HELP} (no file at {path})")
