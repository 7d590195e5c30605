"""A fourth world touches its own file and one registry line (issue 16): tests/tiny_world.py,
registered here, runs through everything that reads the registry (make_env, the scripted
and random episode loops, `iso-mj env`, label quality, viz recording) with nothing else
in the package changed."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import tiny_world
from iso_mj.experiment.policies import resolve_policy
from iso_mj.intent.dataset import collect_dataset
from iso_mj.rollout import run_episodes
from iso_mj.worlds import WORLDS, label_quality, make_env, register, unregister
from iso_mj.worlds.scripted import heuristic_for

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture()
def tiny():
    register(tiny_world.SPEC)  # the one registry line
    yield tiny_world.SPEC
    unregister("tiny")


def test_the_package_names_no_test_world():
    assert "tiny" not in WORLDS
    named = re.compile(r"""["']tiny["'_]|tiny_world|TinyEnv""")
    for path in (ROOT / "iso_mj").rglob("*.py"):
        assert not named.search(path.read_text()), path


def test_make_env_by_name_and_versioned_id_and_pettingzoo_api(tiny):
    env = make_env("tiny", max_steps=30)
    assert isinstance(env, tiny_world.TinyEnv) and env.name == "tiny_v0" == tiny.id
    assert make_env("tiny_v0", n_agents=2).n_agents == 2  # pydantic defaults: no scenarios/tiny.yaml needed
    with pytest.raises(ValueError, match="tiny_v0"):
        make_env("tiny_v3")
    with pytest.raises(ValueError, match="goal_radius"):
        make_env("tiny", goal_radius=-1.0)
    parallel_api_test(env, num_cycles=40)


def test_heuristic_and_random_episode_loops(tiny):
    env = make_env("tiny", n_agents=2)
    assert heuristic_for("tiny") is tiny_world.tiny_heuristic is resolve_policy("heuristic", env)
    records, _ = run_episodes(env, resolve_policy("heuristic", env), 3, seed=0)
    assert [r["stats"]["success"] for r in records] == [1.0, 1.0, 1.0]
    assert all(r["stats"]["goals_reached"] == 2.0 for r in records)
    records, _ = run_episodes(env, resolve_policy("random", env), 2, seed=0)
    assert all(r["stats"]["return_step"] < 0 for r in records)
    with pytest.raises(ValueError, match="no data-gathering mix for world 'tiny'"):
        resolve_policy("mix", env)


def test_iso_mj_env_evaluates_it(tiny):
    from typer.testing import CliRunner

    from iso_mj.cli import app

    result = CliRunner().invoke(app, ["env", "tiny", "--episodes", "2", "--agents", "1"])
    assert result.exit_code == 0, result.output
    assert "tiny_v0" in result.output and "1.00" in result.output  # TSR 1.00 for the heuristic


def test_label_quality_uses_its_binding(tiny):
    env = make_env("tiny")
    ds = collect_dataset(env, tiny_world.tiny_heuristic, episodes=2, seed=0, policy_name="heuristic")
    q = label_quality(ds)
    assert q["world"] == "tiny" and q["auto_check"]["available"] and q["auto_check"]["pass_rate"] == 1.0
    assert set(q["class_distribution"]) == set(tiny_world.INTENTS)


def test_viz_records_it(tiny, tmp_path, monkeypatch):
    from iso_mj.viz import rerun as viz

    monkeypatch.setenv("RERUN", "on")
    env = make_env("tiny", n_agents=2)
    path = tmp_path / "tiny.rrd"
    with viz.ReplayRecorder(path, env) as recorder:
        stats = viz.record_episodes(recorder, env, tiny_world.tiny_heuristic, episodes=1, seed=0)
    assert stats[0]["success"] == 1.0
    chunks = viz.read_replay(path)
    assert {"/world/goals", "/reward/step", "/reward/goal", "/world/events/goals_reached", "/world/intent/true"} <= set(chunks)

    def column(entity: str, name: str) -> list:
        return [v for chunk in chunks[entity] for v in chunk.to_record_batch().column(name).to_pylist()]

    team = np.array([v[0] for v in column("/reward/team", "Scalars:scalars")])
    terms = sum(np.array([v[0] for v in column(f"/reward/{t}", "Scalars:scalars")]) for t in tiny.reward_term_names)
    np.testing.assert_allclose(terms, team, atol=1e-5)
    lines = [row[0] for row in column("/events", "TextLog:text")]
    assert sorted(lines) == ["goals_reached +1 (robot_0)", "goals_reached +1 (robot_1)"]  # who, from its `reached`
