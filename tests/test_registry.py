"""The registry is the one place that names a world, and what it holds is the worlds' own
word: reward terms that add up to the reward, event keys the world emits, versions."""

import numpy as np
import pytest

from iso_mj.worlds import WORLDS, make_env
from iso_mj.worlds.rewards import RETURN_PREFIX
from iso_mj.worlds.spec import info_value


def _shaping_on(world: str) -> dict[str, float]:
    """Every optional reward term of the world's config (a `reward_*` field that is 0 by
    default: navigation's progress, collection's approach, carry and contact) switched on:
    0.5, or -0.5 for a cost (a field bounded by <= 0)."""
    fields = WORLDS[world].config_class.model_fields
    cost = lambda f: any(getattr(m, "le", None) == 0 for m in f.metadata)  # noqa: E731
    return {name: -0.5 if cost(f) else 0.5 for name, f in fields.items() if name.startswith("reward_") and f.default == 0}


@pytest.mark.parametrize("world", sorted(WORLDS))
def test_the_named_reward_terms_add_up_to_the_reward_with_shaping_on(world):
    spec = WORLDS[world]
    shaping = _shaping_on(world)
    env = make_env(world, n_agents=3, max_steps=600, **shaping)  # long enough for collection's robots to bump once
    assert spec.reward_term_names, f"{world} names no reward terms"
    policy = spec.heuristic  # scripted, so that shaped terms (a carry, say) come up at all
    obs, _ = env.reset(seed=1)
    paid = dict.fromkeys(spec.reward_term_names, 0.0)
    total, nonzero = 0.0, set()
    while env.agents:
        _, rewards, _, _, _ = env.step(policy(env))
        terms = env.reward_terms
        assert tuple(terms) == spec.reward_term_names
        assert sum(terms.values()) == pytest.approx(sum(rewards.values()), abs=1e-9)
        per_robot = env.reward_terms_per_robot()
        for agent, value in rewards.items():
            i = env.possible_agents.index(agent)
            assert sum(v[i] for v in per_robot.values()) == pytest.approx(value, abs=1e-9)
        for term, value in terms.items():
            paid[term] += value
            if value:
                nonzero.add(term)
        total += sum(rewards.values())
    stats = env.episode_stats
    for term in spec.reward_term_names:
        assert stats[RETURN_PREFIX + term] == pytest.approx(paid[term], abs=1e-9)
    assert sum(stats[RETURN_PREFIX + t] for t in spec.reward_term_names) == pytest.approx(stats["return"], abs=1e-6)
    assert stats["return"] == pytest.approx(total, abs=1e-9)
    for name in shaping:  # a switched-on shaping term really paid something
        term = name.removeprefix("reward_")
        if term in spec.reward_term_names:
            assert term in nonzero, f"{world}: {term} paid nothing with {name} = {shaping[name]}"


@pytest.mark.parametrize("world", sorted(WORLDS))
def test_the_event_info_keys_are_counters_and_infos_the_world_emits(world):
    """Every entry of the spec's event_info_keys names an episode counter the world counts
    and a per-robot info key it reports (issue 16: `grips`, `deliveries` and `intercepting`
    named things no world emitted)."""
    spec = WORLDS[world]
    env = make_env(world, n_agents=3, max_steps=5)
    _, infos = env.reset(seed=0)
    _, _, _, _, infos = env.step({a: env.action_space(a).sample() for a in env.agents})
    for counter, key in spec.event_info_keys.items():
        assert counter in env.episode_stats, f"{world}: counter {counter!r} not in episode_stats {sorted(env.episode_stats)}"
        for agent, info in infos.items():
            assert info_value(info, key) is not None, f"{world}: info key {key!r} not in {agent}'s infos {sorted(info)}"


def test_versions_and_ids_come_from_the_env_classes():
    for name, spec in WORLDS.items():
        assert spec.name == name == spec.env_class.world_name
        assert spec.id == f"{name}_v{spec.env_class.version}" == make_env(name, n_agents=1).name


def test_world_family_reads_plain_names_versioned_ids_and_presets():
    from iso_mj.worlds.registry import world_family

    for name in ("collection", "collection_v1", "collection-easy", "collection-hard"):
        assert world_family(name) == "collection"
    assert world_family("navigation_v0") == "navigation" != world_family("defense")
    assert world_family("my_world_v2") == "my_world"  # an underscore inside a name is kept


@pytest.mark.parametrize("world", sorted(WORLDS))
def test_viz_logs_the_worlds_own_reward_terms_and_they_add_up(tmp_path, monkeypatch, world):
    """Issue 16: viz re-derived navigation's reward without reward_progress, so the logged
    terms did not add up with shaping on. Now it logs the world's own terms."""
    from iso_mj.viz import rerun as viz

    monkeypatch.setenv("RERUN", "on")
    spec = WORLDS[world]
    env = make_env(world, n_agents=3, max_steps=40, seed=0, **_shaping_on(world))
    path = tmp_path / f"{world}.rrd"
    with viz.ReplayRecorder(path, env) as recorder:
        viz.record_episodes(recorder, env, spec.heuristic, episodes=1, seed=0)
    chunks = viz.read_replay(path)

    def rows(entity: str) -> dict[int, float]:
        out = {}
        for chunk in chunks[entity]:
            batch = chunk.to_record_batch()
            for step, value in zip(batch.column("step").to_pylist(), batch.column("Scalars:scalars").to_pylist()):
                out[step] = value[0]
        return out

    team = rows("/reward/team")
    terms = {term: rows(f"/reward/{term}") for term in spec.reward_term_names}
    assert len(team) == 40
    for step, value in team.items():
        assert sum(t[step] for t in terms.values()) == pytest.approx(value, abs=1e-4), step
    assert not any(e.startswith("/reward/return_") for e in chunks)
