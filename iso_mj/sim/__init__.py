"""World building and stepping: MJCF composed with dm_control.mjcf, compiled once."""

from iso_mj.sim.placement import PlacementError, sample_separated
from iso_mj.sim.world import (
    KIND_DEPOT,
    KIND_INTRUDER,
    KIND_NONE,
    KIND_RESOURCE,
    KIND_ROBOT,
    KIND_STATIC,
    ContactOnsets,
    ContactPairs,
    PhysicsError,
    World,
    add_mocap_markers,
    attach_robots,
    compile_world,
    make_arena,
)

__all__ = [
    "KIND_DEPOT", "KIND_INTRUDER", "KIND_NONE", "KIND_RESOURCE", "KIND_ROBOT", "KIND_STATIC",
    "ContactOnsets", "ContactPairs", "PhysicsError", "PlacementError", "World", "add_mocap_markers", "attach_robots",
    "compile_world", "make_arena", "sample_separated",
]
