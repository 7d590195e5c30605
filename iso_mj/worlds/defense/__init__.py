"""defense: point-mass defenders intercept scripted intruders (see task.py)."""

from iso_mj.config import DefenseConfig
from iso_mj.worlds.defense.heuristic import defense_heuristic
from iso_mj.worlds.defense.labels import LABELS
from iso_mj.worlds.defense.mix import defense_mix
from iso_mj.worlds.defense.task import DefenseEnv
from iso_mj.worlds.spec import WorldSpec

SPEC = WorldSpec(
    name="defense",
    env_class=DefenseEnv,
    config_class=DefenseConfig,
    heuristic=defense_heuristic,
    labels=LABELS,
    mix=defense_mix,
    event_info_keys={"interceptions": "interceptions"},
    team_sizes=(8, 10, 12, 15),
    viz_points={"intruders": "intruder_positions"},
)
