"""Resume checks: a checkpoint continues only the run it came from.

    current = {"env": env_fingerprint(env), "versions": versions(), "learner": ..., ...}
    payload = load_for_resume(checkpoint_path, current)      # CheckpointError / RunFolderError

``check_resume`` compares the env (its id and full config), the learner and its config,
the spec, the run settings that shape the result (RESUME_RUN_KEYS) and the versions
(iso-mj, the checkpoint format, MuJoCo, torch, numpy), and names the first field that
differs. A config field added to iso-mj after a run was saved counts as its default there. The run folder itself (lock, atomic files) is ``run_folder.RunFolder``.
"""

from __future__ import annotations

import os
from typing import Any

from pydantic_core import to_jsonable_python

from iso_mj.experiment.checkpoints import VERSION, CheckpointError, load_checkpoint
from iso_mj.experiment.run_folder import RunFolderError

__all__ = ["RESUME_RUN_KEYS", "check_resume", "config_defaults", "env_config_defaults", "env_fingerprint", "load_for_resume", "versions"]

# The run settings a resumed run must share with the run it continues (the others, such as
# `steps`, may change: resuming with more steps is how a run is extended).
RESUME_RUN_KEYS = ("seed", "num_envs", "eval_every", "eval_episodes", "max_episode_steps")


def versions() -> dict[str, str]:
    """The versions a run's results depend on."""
    import mujoco
    import numpy
    import torch

    import iso_mj

    found = {"iso_mj": iso_mj.__version__, "checkpoint_format": VERSION, "mujoco": mujoco.__version__,
             "torch": torch.__version__, "numpy": numpy.__version__}
    return {k: str(v) for k, v in found.items()}  # plain str (torch's is a str subclass YAML cannot dump)


def _inner_env(env: Any) -> Any:
    """The env that holds the world's config, looked up through wrappers."""
    inner = env
    for _ in range(8):  # wrappers keep the env they wrap in `.env`
        if getattr(inner, "config", None) is not None or getattr(inner, "env", None) is None:
            break
        inner = inner.env
    return inner


def env_fingerprint(env: Any) -> dict[str, Any]:
    """The env's id (``navigation_v0``) and full config as JSON values, looked up through wrappers."""
    inner = _inner_env(env)
    config = getattr(inner, "config", None)
    dump = config.model_dump(mode="json") if hasattr(config, "model_dump") else None
    return {"name": str(getattr(inner, "name", type(inner).__name__)), "config": dump}


def env_config_defaults(env: Any) -> dict[str, Any]:
    """`config_defaults` of the env's world config (empty for an env without one)."""
    return config_defaults(getattr(_inner_env(env), "config", None))


def config_defaults(config: Any) -> dict[str, Any]:
    """Each field's default of a pydantic config, as JSON values (what a field added after a
    run was saved meant for that run: a new option defaults to the old behaviour)."""
    fields = getattr(type(config), "model_fields", {})
    return to_jsonable_python({name: f.get_default(call_default_factory=True)
                               for name, f in fields.items() if not f.is_required()})


def _with_defaults(saved: Any, defaults: dict[str, Any] | None) -> Any:
    """`saved` (a config dict) with the fields it lacks filled from `defaults`."""
    if not defaults or not isinstance(saved, dict):
        return saved
    return {**{k: v for k, v in defaults.items() if k not in saved}, **saved}


def _differences(saved: Any, current: Any, prefix: str) -> list[str]:
    """Dotted names of the leaves that differ (a missing key differs too), in order."""
    if isinstance(saved, dict) and isinstance(current, dict):
        out = []
        for key in list(saved) + [k for k in current if k not in saved]:
            out += _differences(saved.get(key, "<missing>"), current.get(key, "<missing>"), f"{prefix}.{key}")
        return out
    return [] if saved == current else [prefix]


def _leaf(tree: Any, dotted: str) -> Any:
    for part in dotted.split(".")[1:]:
        tree = tree.get(part, "<missing>") if isinstance(tree, dict) else "<missing>"
    return tree


def check_resume(saved: dict, current: dict, where: str | os.PathLike,
                 env_defaults: dict[str, Any] | None = None, learner_defaults: dict[str, Any] | None = None) -> None:
    """RunFolderError naming the first field in which the checkpoint's resolved config `saved`
    and this run's `current` differ: env, learner, learner_config, spec, versions, and the
    run settings in RESUME_RUN_KEYS. An env or learner config field that `saved` lacks (added
    to iso-mj after the run) counts as its default, from `env_defaults` / `learner_defaults`
    (`config_defaults`), so a run saved before a new option came in still resumes."""
    saved_env = saved.get("env")
    if isinstance(saved_env, dict):
        saved_env = {**saved_env, "config": _with_defaults(saved_env.get("config"), env_defaults)}
    parts = [("env", saved_env, current.get("env")), ("versions", saved.get("versions"), current.get("versions")),
             ("learner", saved.get("learner"), current.get("learner")),
             ("learner_config", _with_defaults(saved.get("learner_config"), learner_defaults),
              current.get("learner_config")),
             ("spec", saved.get("spec"), current.get("spec"))]
    run_saved, run_now = saved.get("run") or {}, current.get("run") or {}
    parts.append(("run", {k: run_saved.get(k) for k in RESUME_RUN_KEYS}, {k: run_now.get(k) for k in RESUME_RUN_KEYS}))
    for name, theirs, mine in parts:
        diff = _differences({name: theirs}, {name: mine}, "")
        if diff:
            field = diff[0].lstrip(".")
            was, now = _leaf({name: theirs}, "." + field), _leaf({name: mine}, "." + field)
            raise RunFolderError(
                f"cannot resume {where}: {field} was {was!r} in that run, now {now!r}; resume with the same "
                "settings (and versions), or start a new run in another --out"
            )


def load_for_resume(path: str | os.PathLike | None, current: dict, env_defaults: dict[str, Any] | None = None,
                    learner_defaults: dict[str, Any] | None = None) -> dict[str, Any]:
    """The checkpoint at `path`, once it is known to continue the run `current` describes
    (its resolved config; fields added since count as the defaults given, see check_resume);
    CheckpointError without a path or a readable checkpoint."""
    if path is None:
        raise CheckpointError("--resume needs an output folder")
    payload = load_checkpoint(path)
    check_resume(payload.get("resolved_config", {}), current, path, env_defaults, learner_defaults)
    return payload
