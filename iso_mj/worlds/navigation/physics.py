"""The physics of navigation: MJCF composition, cached ids and named accessors.

The task (task.py) reads and writes the simulation only through this class, in the manner
of dm_control's `Physics` subclasses (`cart_position()`): it never indexes qpos by hand.
"""

from __future__ import annotations

import mujoco
import numpy as np

from iso_mj.config import NavigationConfig
from iso_mj.sim import (
    KIND_ROBOT,
    KIND_STATIC,
    ContactOnsets,
    add_mocap_markers,
    attach_robots,
    compile_world,
    make_arena,
)
from iso_mj.worlds.layout import contiguous_block

ROBOT_RADIUS = 0.25


class NavigationPhysics:
    """The compiled navigation world: n point masses (`agents/point_mass.xml`, two slide
    joints and two velocity actuators each), `n_obstacles` mocap cylinders and n mocap
    target rings, in a walled arena."""

    def __init__(self, cfg: NavigationConfig):
        n = cfg.n_agents
        arena = make_arena(cfg.arena_size, cfg.timestep)
        names = attach_robots(arena, "point_mass.xml", n)
        low, high = cfg.obstacle_radius
        self.obstacle_radii = np.linspace(low, high, cfg.n_obstacles) if cfg.n_obstacles else np.empty(0)
        add_mocap_markers(arena, "obstacle", list(self.obstacle_radii), height=1.0)
        add_mocap_markers(
            arena, "target", [cfg.target_radius] * n, height=0.02, rgba=(0.2, 0.9, 0.3, 0.8), collides=False,
            mesh="zone_ring.stl",
        )
        world = compile_world(arena, names, cfg.frame_skip, mocap_prefixes=("obstacle", "target"))
        world.model.opt.timestep = cfg.timestep
        self.world = world
        self.model, self.data = world.model, world.data
        self.n = n

        # Ids and index arrays, resolved once.
        self.qpos_adr = np.stack(
            [world.joint_qpos_adr([f"{r}/slide_x" for r in names]), world.joint_qpos_adr([f"{r}/slide_y" for r in names])],
            axis=1,
        )
        qvel_adr = np.stack(
            [world.joint_dof_adr([f"{r}/slide_x" for r in names]), world.joint_dof_adr([f"{r}/slide_y" for r in names])],
            axis=1,
        )
        self._actuator_ids = np.stack(
            [world.ids("actuator", [f"{r}/drive_x" for r in names]), world.ids("actuator", [f"{r}/drive_y" for r in names])],
            axis=1,
        )
        # The point masses' slide joints are attached in order, so their qpos and qvel are
        # contiguous blocks: one slice per step instead of a fancy index.
        self._qpos_slice = contiguous_block(self.qpos_adr, "point-mass qpos")
        self._qvel_slice = contiguous_block(qvel_adr, "point-mass qvel")
        self._obstacles = world.mocap_ids["obstacle"]
        self._targets = world.mocap_ids["target"]
        # Contacts that count as collisions: with robots, walls and obstacles.
        self.onsets = ContactOnsets(world, np.isin(world.geom_kind, (KIND_ROBOT, KIND_STATIC)))
        # A robot-robot contact is seen from both robots; weight it 1/2 to count it once.
        self.collision_weight = np.where(world.geom_kind == KIND_ROBOT, 0.5, 1.0)

    # ------------------------------------------------------------------ accessors

    def positions(self) -> np.ndarray:
        """(n, 2) robot positions (a copy)."""
        return self.data.qpos[self._qpos_slice].reshape(self.n, 2).copy()

    def velocities(self) -> np.ndarray:
        """(n, 2) robot velocities (a copy)."""
        return self.data.qvel[self._qvel_slice].reshape(self.n, 2).copy()

    def place(self, starts: np.ndarray, obstacles: np.ndarray, goals: np.ndarray, *, at_rest: bool = False) -> None:
        """Put robots at `starts`, obstacle cylinders at `obstacles`, target rings at `goals`
        ((k, 2) each); with `at_rest`, zero every velocity and recompute the derived state."""
        self.data.qpos[self.qpos_adr] = starts
        if at_rest:
            self.data.qvel[:] = 0.0
        self.data.mocap_pos[self._obstacles, :2] = obstacles
        self.data.mocap_pos[self._targets, :2] = goals
        if at_rest:
            mujoco.mj_forward(self.model, self.data)

    def set_velocity_commands(self, ctrl: np.ndarray, commands: np.ndarray) -> np.ndarray:
        """Write (n, 2) velocity commands into the actuator array `ctrl`; returns it."""
        ctrl[self._actuator_ids] = commands
        return ctrl

