"""Running a policy for whole episodes (through iso_mj.rollout) and summarising them (TSR, return, collisions)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from iso_mj.envs.base import MujocoParallelEnv
from iso_mj.worlds.rewards import split_episode_stats
from iso_mj.worlds.scripted import Policy
from iso_mj.experiment.metrics import average_cumulative_reward, task_success_rate
from iso_mj.rollout import BatchPolicy, Subscriber, seed_episode
from iso_mj.rollout import run_episodes as _run


@dataclass
class EpisodeSummary:
    """Totals of a set of episodes, one entry per episode."""

    returns: list[float] = field(default_factory=list)
    successes: list[float] = field(default_factory=list)
    lengths: list[int] = field(default_factory=list)
    events: dict[str, list[float]] = field(default_factory=dict)  # the world's counters (collisions, ...)
    return_terms: dict[str, list[float]] = field(default_factory=dict)  # each reward term's team return
    env_steps: int = 0
    seconds: float = 0.0

    @property
    def tsr(self) -> float | None:
        """Task success rate: the share of episodes that succeeded (None before any episode)."""
        return task_success_rate(self.successes)

    @property
    def mean_return(self) -> float | None:
        """ACR: the mean over episodes of the team return (None before any episode)."""
        return average_cumulative_reward(self.returns)

    @property
    def steps_per_second(self) -> float:
        return self.env_steps / self.seconds if self.seconds > 0 else float("nan")

    def mean_event(self, name: str) -> float:
        values = self.events.get(name, [])
        return float(np.mean(values)) if values else 0.0


def reset_episode(env: MujocoParallelEnv, seed: int, episode: int) -> tuple[dict, dict]:
    """The one seeding rule (iso_mj.rollout.seed_episode): reset(seed + episode) and each agent's
    action space seeded from the same numbers, so that episode k of a seeded run (random
    actions included) is the same wherever it runs."""
    return seed_episode(env, seed, episode)


class _Hooks(Subscriber):
    def __init__(self, on_episode):
        self.on_episode_cb = on_episode

    def on_episode(self, rollout, world, record) -> None:
        if self.on_episode_cb is not None:
            self.on_episode_cb(record["episode"], record["stats"])


def run_episodes(
    env: MujocoParallelEnv | Callable[[int], MujocoParallelEnv],
    policy: Policy | BatchPolicy,
    episodes: int,
    seed: int,
    on_step: Callable[[], None] | None = None,
    on_episode: Callable[[int, dict], None] | None = None,
    *,
    num_envs: int = 1,
    threads: int = 1,
) -> EpisodeSummary:
    """Run episodes 0 .. `episodes` - 1 of `seed` (reset seeds seed, seed + 1, ...) through the
    rollout layer and summarise them in episode order.

    `env`: one env, or a factory ``index -> env`` for `num_envs` worlds in `threads` workers.
    `policy`: a scripted ``policy(env) -> dict`` or a batch policy (a checkpoint's).
    `on_step()` after each (batched) step; `on_episode(episode, episode_stats)` as each ends.
    `seconds` counts the time inside env.step only (per worker, when threads > 1)."""
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if hasattr(env, "possible_agents") and num_envs > 1:
        raise ValueError("run_episodes: num_envs > 1 needs an env factory (index -> env), not one env")
    worlds = env
    records, rollout = _run(worlds, policy, episodes, seed, num_envs=num_envs, threads=threads,
                            subscribers=[_Hooks(on_episode)], on_step=on_step)
    summary = EpisodeSummary()
    for rec in records:
        stats = dict(rec["stats"])
        summary.returns.append(stats.pop("return", rec["return"]))
        summary.successes.append(stats.pop("success", rec["success"]))
        stats.pop("failure", None)
        summary.lengths.append(rec["length"])
        terms, events = split_episode_stats(stats)  # reward by term (iso_mj.worlds.rewards), not an event
        for key, value in terms.items():
            summary.return_terms.setdefault(key, []).append(value)
        for key, value in events.items():
            summary.events.setdefault(key, []).append(value)
    summary.env_steps = rollout.stats.steps
    summary.seconds = rollout.stats.env_seconds / rollout.T
    return summary


# --------------------------------------------------------------------------- checkpoints under noise

PAPER_NOISE_CLAIM = {"sigma": 0.1, "tsr_drop_percent": 3.2}  # the paper: sigma = 0.1 costs 3.2% TSR


def trained_env_config(payload: dict, world: str | None = None) -> dict:
    """The env settings a checkpoint was trained with that differ from `world`'s own (default:
    the world it trained on), for playing it there as it trained: its run's resolved world
    config, the seed left out; {} when `world` is another world, or for a checkpoint that
    predates the record."""
    from iso_mj.worlds.registry import world_config, world_family

    resolved = payload.get("resolved_config") or {}
    trained = resolved.get("env") or {}
    meta = resolved.get("meta") or {}
    name = meta.get("world") or trained.get("name")
    if not name or (world is not None and world_family(world) != world_family(name)):
        return {}
    settings = {**(trained.get("config") or {}), **(meta.get("env") or {})}
    settings.pop("seed", None)
    own = world_config(world or name)[1].model_dump(mode="json")
    as_json = json.loads(json.dumps(settings))  # tuples and lists compare alike
    return {k: v for k, v in settings.items() if own.get(k, object()) != as_json[k]}


def checkpoint_world(payload: dict, world: str | None = None, n_agents: int | None = None,
                     overrides: dict | None = None) -> tuple[str, int, dict, dict]:
    """(world, n, env config, action adapter record) a checkpoint was trained on (its run's
    resolved world config and meta), with what the caller overrides on top."""
    meta = (payload.get("resolved_config") or {}).get("meta") or {}
    world = world or meta.get("world")
    if not world:
        raise ValueError("the checkpoint does not name its world (an older run?): pass --scenario")
    config = trained_env_config(payload, world)
    trained_n = config.pop("n_agents", None)
    n = n_agents or trained_n or meta.get("n_agents") or payload["spec"]["n_agents"]
    return world, int(n), {**config, **(overrides or {})}, meta.get("action_adapter") or {}


def noise_sweep(
    checkpoint: str,
    sigmas: list[float],
    episodes: int,
    seed: int = 0,
    *,
    num_envs: int = 1,
    threads: int = 1,
    world: str | None = None,
    n_agents: int | None = None,
    overrides: dict | None = None,
    on_episode: Callable[[], None] | None = None,
) -> dict:
    """TSR and ACR of a run checkpoint, greedy and sampled, with `ObservationNoise(sigma)` on
    the observations (the state is left clean), for each sigma: episodes 0 .. E - 1 of `seed`,
    the same episodes (and the same noise draws) for every sigma.  Greedy figures do not depend
    on `num_envs`; sampled ones draw from a torch generator seeded with `seed`, batched over
    the worlds, so they do."""
    import torch

    from iso_mj.worlds import make_env
    from iso_mj.envs.wrappers import DiscretiseActions, ObservationNoise
    from iso_mj.experiment.checkpoints import EnvSpec, check_fits, load_checkpoint, policy_from_payload

    if not sigmas:
        raise ValueError("noise sweep: give at least one sigma, e.g. --noise 0,0.1")
    if any(not (s >= 0.0) for s in sigmas):
        raise ValueError(f"noise sweep: every sigma must be >= 0, got {sigmas}")
    payload = load_checkpoint(checkpoint)
    name, n, env_cfg, adapter = checkpoint_world(payload, world, n_agents, overrides)

    def factory_for(sigma: float):
        def make(i: int):
            env = make_env(name, n_agents=n, **env_cfg)
            if adapter.get("wrapper") == "DiscretiseActions":
                env = DiscretiseActions(env, int(adapter["k"]))
            return ObservationNoise(env, sigma, seed=seed) if sigma > 0 else env
        return make

    check_fits(EnvSpec.from_dict(payload["spec"]), factory_for(0.0)(0), checkpoint)
    rows = []
    for sigma in sigmas:
        row: dict[str, Any] = {"sigma": float(sigma), "episodes": episodes}
        for explore, suffix in ((False, ""), (True, "_sampled")):
            policy = policy_from_payload(payload, explore=explore)
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(seed)
                s = run_episodes(factory_for(sigma), policy, episodes, seed, num_envs=num_envs, threads=threads,
                                 on_episode=(lambda i, st: on_episode()) if on_episode else None)
            row[f"tsr{suffix}"], row[f"acr{suffix}"] = s.tsr, s.mean_return
        rows.append(row)
    clean = next((r for r in rows if r["sigma"] == 0.0), None)
    for r in rows:
        for suffix in ("", "_sampled"):
            base, tsr = (clean or {}).get(f"tsr{suffix}"), r[f"tsr{suffix}"]
            r[f"tsr_drop{suffix}"] = None if base is None or tsr is None else base - tsr
            r[f"tsr_drop_percent{suffix}"] = (None if base in (None, 0) or tsr is None
                                              else 100.0 * (base - tsr) / base)
    return {"checkpoint": str(checkpoint), "world": name, "n_agents": n, "env": env_cfg, "seed": seed,
            "episodes": episodes, "num_envs": num_envs, "rows": rows,
            "headline": "tsr (greedy actions); tsr_sampled beside it",
            "paper_claim": PAPER_NOISE_CLAIM}


def write_noise_report(result: dict, json_path, png_path) -> None:
    """The sweep as JSON and as a PNG of TSR and ACR against sigma (greedy and sampled), each
    written atomically."""
    import json

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from iso_mj.atomic import atomic_write

    with atomic_write(json_path, "w") as f:
        f.write(json.dumps(result, indent=2) + "\n")
    rows = result["rows"]
    sig = [r["sigma"] for r in rows]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.6))
    for suffix, style, label in (("", "o-", "greedy"), ("_sampled", "s--", "sampled")):
        ax1.plot(sig, [np.nan if r[f"tsr{suffix}"] is None else r[f"tsr{suffix}"] for r in rows], style, label=label)
        ax2.plot(sig, [np.nan if r[f"acr{suffix}"] is None else r[f"acr{suffix}"] for r in rows], style, label=label)
    claim = result.get("paper_claim") or {}
    clean = next((r for r in rows if r["sigma"] == 0.0 and r["tsr"] is not None), None)
    if claim and clean:
        ax1.plot([claim["sigma"]], [clean["tsr"] * (1 - claim["tsr_drop_percent"] / 100)], "k*", markersize=10,
                 label=f"paper: -{claim['tsr_drop_percent']}% at σ={claim['sigma']}")
    ax1.set(xlabel="observation noise σ", ylabel="TSR", ylim=(-0.02, 1.02), title="task success rate")
    ax2.set(xlabel="observation noise σ", ylabel="ACR", title="average cumulative reward")
    ax1.legend(fontsize=8)
    ax2.legend(fontsize=8)
    fig.suptitle(f"{result['world']} n={result['n_agents']}, {result['episodes']} episodes per σ", fontsize=10)
    fig.tight_layout()
    with atomic_write(png_path) as f:
        fig.savefig(f, format="png", dpi=120)
    plt.close(fig)
