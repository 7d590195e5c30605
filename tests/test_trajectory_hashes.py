"""Behaviour is pinned: fixed seeds give the trajectories recorded before issue 16's move.

For each world (and a preset), a seeded random-action rollout is hashed: observations,
state, rewards, terminations, truncations and the online intention labels, rounded to
1e-5 so that the hash pins behaviour, not the last float bit.  The hashes in
``tests/data/trajectory_hashes.json`` were recorded before the worlds were moved into
packages; a refactor must leave them unchanged.  A deliberate behaviour change bumps the
world's version and re-records the hash on purpose:

    ISO_MJ_RECORD_HASHES=1 .venv/bin/python -m pytest tests/test_trajectory_hashes.py
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np
import pytest

from iso_mj.worlds.registry import make_env

HASHES = Path(__file__).parent / "data" / "trajectory_hashes.json"
CASES = {
    "navigation": {"n_agents": 4},
    "navigation-n8": {"n_agents": 8},
    "collection": {"n_agents": 6},
    "collection-easy": {"n_agents": 6},
    "defense": {"n_agents": 8},
}
STEPS = 120


def _world_name(case: str) -> str:
    return case if case == "collection-easy" else case.split("-")[0]


def trajectory_hash(case: str, seed: int = 3) -> tuple[str, str]:
    """(hash, versioned world name) of a seeded random rollout of `case`."""
    env = make_env(_world_name(case), seed=seed, intent_labels=True, **CASES[case])
    rng = np.random.default_rng(seed)
    digest = hashlib.sha256()

    def add(array) -> None:
        digest.update(np.round(np.asarray(array, dtype=np.float64), 5).tobytes())

    obs, infos = env.reset(seed=seed)
    for _ in range(STEPS):
        agents = list(env.agents)
        if not agents:
            obs, infos = env.reset(seed=int(rng.integers(1 << 30)))
            agents = list(env.agents)
        for a in agents:
            add(obs[a])
            add([infos[a].get("intent", -2)])
        add(env.state())
        # Actions drawn from our own rng, not the spaces' sample(): gymnasium's seeding stays out.
        actions = {}
        for a in agents:
            space = env.action_space(a)
            if hasattr(space, "n"):
                actions[a] = int(rng.integers(space.n))
            else:
                actions[a] = rng.uniform(space.low, space.high).astype(space.dtype)
        obs, rewards, terms, truncs, infos = env.step(actions)
        for a in agents:
            add([rewards[a], float(terms[a]), float(truncs[a])])
    name = f"{case.split('-')[0]}_v{env.version}"
    env.close()
    return digest.hexdigest(), name


@pytest.mark.parametrize("case", sorted(CASES))
def test_trajectories_match_the_recorded_hashes(case):
    got, name = trajectory_hash(case)
    recorded = json.loads(HASHES.read_text()) if HASHES.exists() else {}
    if os.environ.get("ISO_MJ_RECORD_HASHES"):
        recorded[case] = {"world": name, "sha256": got}
        HASHES.write_text(json.dumps(recorded, indent=2, sort_keys=True) + "\n")
    assert case in recorded, f"no recorded hash for {case!r}; record with ISO_MJ_RECORD_HASHES=1"
    assert recorded[case]["world"] == name, (
        f"{case}: recorded for {recorded[case]['world']}, this is {name}: re-record after a version bump")
    assert got == recorded[case]["sha256"], f"{case}: the seeded trajectory changed ({name})"
