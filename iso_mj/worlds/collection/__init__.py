"""collection: wheeled robots grip resources and bring them to a depot (see task.py)."""

from iso_mj.config import CollectionConfig
from iso_mj.worlds.collection.heuristic import collection_heuristic
from iso_mj.worlds.collection.labels import LABELS
from iso_mj.worlds.collection.task import CollectionEnv
from iso_mj.worlds.spec import WorldSpec

SPEC = WorldSpec(
    name="collection",
    env_class=CollectionEnv,
    config_class=CollectionConfig,
    heuristic=collection_heuristic,
    labels=LABELS,
    # A delivery pays its holders (or, pushed in, everyone), coop the robots of a pair.
    event_info_keys={"delivered": "reward/delivery", "coop_steps": "reward/coop"},
    team_sizes=(6, 8, 10, 12),
    viz_points={"resources": "resource_positions", "depot": "depot"},
)
