"""navigation: point-mass robots reach their own targets among obstacles (see task.py)."""

from iso_mj.config import NavigationConfig
from iso_mj.worlds.navigation.heuristic import navigation_heuristic
from iso_mj.worlds.navigation.labels import LABELS
from iso_mj.worlds.navigation.mix import navigation_mix
from iso_mj.worlds.navigation.task import NavigationEnv
from iso_mj.worlds.spec import WorldSpec

SPEC = WorldSpec(
    name="navigation",
    env_class=NavigationEnv,
    config_class=NavigationConfig,
    heuristic=navigation_heuristic,
    labels=LABELS,
    mix=navigation_mix,
    event_info_keys={"collisions": "collisions", "targets_reached": "reached"},
    team_sizes=(4, 6, 8, 10),
    viz_points={"targets": "goals"},
)
