"""navigation_v0: point-mass robots reach their own targets among obstacles.

| | |
|---|---|
| Id | `navigation_v0` (`make_env("navigation", ...)`) |
| Agents | `robot_0` ... `robot_{n-1}`, n >= 1 (the paper uses 4, 6, 8, 10) |
| Arena | `arena_size` square (20 m), four walls, `n_obstacles` cylinders placed at random each reset |
| Robots | `agents/point_mass.xml`: sphere r = 0.25 m, 1 kg, two slide joints, velocity actuators |
| Actions | `Discrete(5)`: 0 stay, 1 +x, 2 -x, 3 +y, 4 -y, a velocity command of `max_speed` (2 m/s) |
| Physics | timestep 0.01 s (contacts between 2 m/s bodies stay resolved), `frame_skip` 10, so one env step is 0.1 s |
| Observation | `Box(-2, 2, (7 + 5K + 3M,))`, float32, clipped, in blocks: own position / (size/2) (2), own velocity / max_speed (2), (target - position) / size (2), distance to target / size (1); for the K = `n_neighbours` nearest robots, nearest first: relative positions / size (2K), relative velocities / (2 max_speed) (2K), present flags (K); for the M = `n_obstacles_observed` nearest obstacles (by gap): relative positions / size (2M), radii (M). Missing neighbours or obstacles are zeros. |
| State | `Box(-2, 2, (7n + 3 n_obstacles,))`: positions / (size/2), velocities / max_speed, targets / (size/2), reached flags, obstacle positions / (size/2), obstacle radii |
| Rewards | per robot: `reward_step` (-0.1) each step in play; `reward_target` (+10) on reaching its target; `reward_collision` (-5) for each new MuJoCo contact with another robot, a wall or an obstacle (a contact that did not exist at the previous env step); optional potential-based shaping `reward_progress` x (previous - current distance to target) while in play, off (0) by default |
| Termination | a robot that reaches its target (within `target_radius`, 0.5 m) is out of play: it stops (zero velocity command) but stays in the world as a body others can bump into |
| Truncation | after `max_steps` (200) env steps |
| Success | every robot has reached its target |
| Infos | per robot: `position`, `velocity`, `goal` (2,), `nearest_distance` (to the nearest other robot, inf when alone), `reached`, `collisions` (new contacts this step), `intent` (index into `env.intents`) |
| Intents | Navigate, Avoid, Wait, Replan |

Bump the version when rewards, observations or dynamics change: results depend on it.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import mujoco
import numpy as np

from iso_mj.config import NavigationConfig
from iso_mj.envs.base import MujocoParallelEnv, StepOutcome
from iso_mj.intent.rules import NAVIGATION_INTENTS, NavigationLabeller
from iso_mj.sim import (
    KIND_ROBOT,
    KIND_STATIC,
    ContactOnsets,
    PlacementError,
    World,
    add_mocap_markers,
    attach_robots,
    compile_world,
    make_arena,
    sample_separated,
)

# Velocity directions of the five discrete actions: stay, +x, -x, +y, -y.
MOVES = np.array([[0.0, 0.0], [1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
ROBOT_RADIUS = 0.25
OBS_CLIP = 2.0


class ObservationLayout:
    """Column blocks of the navigation observation (the spec table's order) and their scales."""

    def __init__(self, cfg: NavigationConfig):
        K, M = cfg.n_neighbours, cfg.n_obstacles_observed
        self.k = min(K, cfg.n_agents - 1)  # neighbours actually present
        self.m = min(M, cfg.n_obstacles)
        base = 7
        self.nb_pos = slice(base, base + 2 * self.k)
        self.nb_vel = slice(base + 2 * K, base + 2 * K + 2 * self.k)
        self.nb_present = slice(base + 4 * K, base + 4 * K + self.k)
        base += 5 * K
        self.ob_pos = slice(base, base + 2 * self.m)
        self.ob_radius = slice(base + 2 * M, base + 2 * M + self.m)
        self.dim = base + 3 * M
        size, vmax = cfg.arena_size, cfg.max_speed
        scale = np.ones(self.dim, dtype=np.float32)
        scale[0:2] = 2.0 / size
        scale[2:4] = 1.0 / vmax
        scale[4:7] = 1.0 / size
        scale[7 : 7 + 2 * K] = 1.0 / size
        scale[7 + 2 * K : 7 + 4 * K] = 1.0 / (2.0 * vmax)
        scale[base : base + 2 * M] = 1.0 / size
        self.scale = scale


class NavigationEnv(MujocoParallelEnv[NavigationConfig]):
    """See the module docstring for the spec."""

    world_name = "navigation"
    version = 0
    intents = NAVIGATION_INTENTS

    # ------------------------------------------------------------------ build

    def _build_world(self) -> World:
        cfg = self.config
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

        # Ids and index arrays, resolved once.
        self._qpos_adr = np.stack(
            [world.joint_qpos_adr([f"{r}/slide_x" for r in names]), world.joint_qpos_adr([f"{r}/slide_y" for r in names])],
            axis=1,
        )
        self._qvel_adr = np.stack(
            [world.joint_dof_adr([f"{r}/slide_x" for r in names]), world.joint_dof_adr([f"{r}/slide_y" for r in names])],
            axis=1,
        )
        self._actuator_ids = np.stack(
            [world.ids("actuator", [f"{r}/drive_x" for r in names]), world.ids("actuator", [f"{r}/drive_y" for r in names])],
            axis=1,
        )
        # The point masses' slide joints are attached in order, so their qpos and qvel are
        # contiguous blocks: one slice per step instead of a fancy index.
        self._qpos_slice = _as_slice(self._qpos_adr)
        self._qvel_slice = _as_slice(self._qvel_adr)
        self._self_distance = np.diag(np.full(n, np.inf))
        self._rows = np.arange(n)[:, None]
        self._layout = ObservationLayout(cfg)  # a robot is never its own neighbour
        self._labeller = NavigationLabeller(n)
        # Contacts that count as collisions: with robots, walls and obstacles.
        self._collides = np.isin(world.geom_kind, (KIND_ROBOT, KIND_STATIC))
        self._onsets = ContactOnsets(world, self._collides)
        self._commands = MOVES * cfg.max_speed
        self._no_contacts = np.zeros(n, dtype=np.int64)
        self._step_rewards = np.full(n, cfg.reward_step)
        # A robot-robot contact is seen from both robots; count it once in the episode stats.
        self._collision_weight = np.where(world.geom_kind == KIND_ROBOT, 0.5, 1.0)
        return world

    def _make_action_space(self) -> gymnasium.spaces.Discrete:
        return gymnasium.spaces.Discrete(len(MOVES))

    def _obs_dim(self) -> int:
        return self._layout.dim

    def _make_observation_space(self) -> gymnasium.spaces.Box:
        return gymnasium.spaces.Box(-OBS_CLIP, OBS_CLIP, (self._obs_dim(),), dtype=np.float32)

    def _make_state_space(self) -> gymnasium.spaces.Box:
        dim = 7 * self.config.n_agents + 3 * self.config.n_obstacles
        return gymnasium.spaces.Box(-OBS_CLIP, OBS_CLIP, (dim,), dtype=np.float32)

    # ------------------------------------------------------------------ episode

    def _initialize_episode(self, rng: np.random.Generator) -> None:
        cfg = self.config
        n, half = cfg.n_agents, cfg.arena_size / 2.0
        margin = 0.3  # keeps bodies off the walls at the start
        self.obstacle_positions = sample_separated(
            rng, cfg.n_obstacles, half - margin, radius=self.obstacle_radii, spacing=1.0, what="obstacles"
        )
        obstacles = (self.obstacle_positions, self.obstacle_radii)
        starts = sample_separated(
            rng, n, half - margin, radius=ROBOT_RADIUS, spacing=0.5, avoid=obstacles, what="robots"
        )
        self.goals = self._sample_goals(rng, starts, obstacles, half - margin)
        world = self.world
        self.data.qpos[self._qpos_adr] = starts
        self.data.mocap_pos[world.mocap_ids["obstacle"], :2] = self.obstacle_positions
        self.data.mocap_pos[world.mocap_ids["target"], :2] = self.goals
        self.reached = np.zeros(n, dtype=bool)
        self._onsets.reset()
        self._new_contacts = self._no_contacts
        self._labeller.reset()
        self._refresh()
        self._prev_goal_distance = self._goal_distance

    def set_layout(
        self,
        starts: np.ndarray,
        goals: np.ndarray,
        obstacles: np.ndarray | None = None,
    ) -> None:
        """Place robots, targets and (optionally) obstacles by hand, at rest; for scripted
        scenarios and tests. Call after reset(); obstacles not given are moved far away."""
        n = self._n
        starts, goals = np.asarray(starts, float).reshape(n, 2), np.asarray(goals, float).reshape(n, 2)
        placed = np.full((self.config.n_obstacles, 2), 10.0 * self.config.arena_size)
        if obstacles is not None:
            obstacles = np.asarray(obstacles, float).reshape(-1, 2)
            placed[: len(obstacles)] = obstacles
        self.obstacle_positions, self.goals = placed, goals
        self.data.qpos[self._qpos_adr] = starts
        self.data.qvel[:] = 0.0
        self.data.mocap_pos[self.world.mocap_ids["obstacle"], :2] = placed
        self.data.mocap_pos[self.world.mocap_ids["target"], :2] = goals
        mujoco.mj_forward(self.model, self.data)
        self._onsets.reset()
        self._refresh()
        self._prev_goal_distance = self._goal_distance

    def _sample_goals(self, rng, starts, obstacles, half) -> np.ndarray:
        cfg = self.config
        goals = np.empty_like(starts)
        centres, radii = obstacles
        for i, start in enumerate(starts):
            for _ in range(100):
                goal = sample_separated(
                    rng, 1, half, radius=cfg.target_radius, spacing=0.5,
                    avoid=(np.vstack([centres, goals[:i]]), np.append(radii, np.full(i, cfg.target_radius))),
                    what="targets",
                )[0]
                if np.linalg.norm(goal - start) >= cfg.min_start_goal_distance:
                    break
            else:  # the config's constraint is met or refused, never relaxed
                raise PlacementError(
                    f"cannot place a target {cfg.min_start_goal_distance:g} m or more from robot_{i}'s start in a "
                    f"{cfg.arena_size:g} m arena with {cfg.n_obstacles} obstacles (100 tries); lower "
                    "min_start_goal_distance or use a larger arena_size"
                )
            goals[i] = goal
        return goals

    # ------------------------------------------------------------------ step hooks

    def _actions_to_ctrl(self, actions: np.ndarray, live: np.ndarray) -> np.ndarray:
        commands = self._commands[actions.astype(np.int64)]
        commands[~live] = 0.0  # out of play: hold still
        self._ctrl[self._actuator_ids] = commands
        return self._ctrl

    def _after_physics(self) -> StepOutcome:
        cfg = self.config
        self._refresh()
        new = self._onsets.update()
        arrived = self._goal_distance < cfg.target_radius
        arrived &= self._live
        arrived &= ~self.reached
        self.reached |= arrived
        rewards = self._step_rewards + cfg.reward_target * arrived
        if cfg.reward_progress:
            rewards += cfg.reward_progress * (self._prev_goal_distance - self._goal_distance) * self._live
        self._prev_goal_distance = self._goal_distance
        events = {"targets_reached": float(arrived.sum()), "collisions": 0.0}
        if new is None:
            self._new_contacts = self._no_contacts
        else:
            self._new_contacts = new.sum(axis=1)
            rewards += cfg.reward_collision * self._new_contacts
            events["collisions"] = float((new[self._live] * self._collision_weight).sum())
        return StepOutcome(rewards=rewards, terminated=arrived, success=bool(self.reached.all()), events=events)

    def _refresh(self) -> None:
        """Read positions and velocities once per step; everything else uses these."""
        n = self._n
        self.positions = self.data.qpos[self._qpos_slice].reshape(n, 2).copy()
        self.velocities = self.data.qvel[self._qvel_slice].reshape(n, 2).copy()
        delta = self.positions[None, :, :] - self.positions[:, None, :]  # [i, j] = p_j - p_i
        self._rel = delta
        self._dist = np.hypot(delta[..., 0], delta[..., 1])
        self._dist += self._self_distance
        to_goal = self.goals - self.positions
        self._goal_distance = np.hypot(to_goal[:, 0], to_goal[:, 1])

    def _observations(self) -> np.ndarray:
        # Few, whole-block numpy operations: at small n the cost is per call, not per element.
        n, L = self._n, self._layout
        obs = np.zeros((n, L.dim), dtype=np.float32)
        obs[:, 0:2] = self.positions
        obs[:, 2:4] = self.velocities
        obs[:, 4:6] = self.goals - self.positions
        obs[:, 6] = self._goal_distance
        if L.k:
            nearest = np.argsort(self._dist, axis=1)[:, : L.k]
            rows = self._rows
            obs[:, L.nb_pos] = self._rel[rows, nearest].reshape(n, -1)
            obs[:, L.nb_vel] = (self.velocities[nearest] - self.velocities[:, None, :]).reshape(n, -1)
            obs[:, L.nb_present] = 1.0
        if L.m:
            rel = self.obstacle_positions[None, :, :] - self.positions[:, None, :]
            gap = np.hypot(rel[..., 0], rel[..., 1])
            gap -= self.obstacle_radii
            nearest = np.argsort(gap, axis=1)[:, : L.m]
            obs[:, L.ob_pos] = rel[self._rows, nearest].reshape(n, -1)
            obs[:, L.ob_radius] = self.obstacle_radii[nearest]
        obs *= L.scale  # one multiply normalises every column (see the spec table)
        np.minimum(obs, OBS_CLIP, out=obs)
        np.maximum(obs, -OBS_CLIP, out=obs)
        return obs

    def _infos(self) -> list[dict[str, Any]]:
        nearest = (self._dist.min(axis=1) if self._n > 1 else np.full(1, np.inf)).tolist()
        reached, collisions = self.reached.tolist(), self._new_contacts.tolist()
        positions, velocities, goals = self.positions, self.velocities, self.goals
        return [
            {
                "position": positions[i],
                "velocity": velocities[i],
                "goal": goals[i],
                "nearest_distance": nearest[i],
                "reached": reached[i],
                "collisions": collisions[i],
            }
            for i in range(self._n)
        ]

    def _label_intents(self) -> np.ndarray:
        # The paper's rules (iso_mj.intent.rules): Navigate, Avoid, Wait, Replan.
        return self._labeller.step(self.positions, self.velocities, self.goals, self._live)

    def state(self) -> np.ndarray:
        half, vmax = self.config.arena_size / 2.0, self.config.max_speed
        parts = [
            (self.positions / half).ravel(),
            (self.velocities / vmax).ravel(),
            (self.goals / half).ravel(),
            self.reached.astype(np.float64),
            (self.obstacle_positions / half).ravel(),
            self.obstacle_radii,
        ]
        return np.clip(np.concatenate(parts), -OBS_CLIP, OBS_CLIP).astype(np.float32)


def _as_slice(adr: np.ndarray) -> slice:
    """The (n, 2) address array as one slice; the MJCF attaches joints in order."""
    flat = adr.ravel()
    if not np.array_equal(flat, np.arange(flat[0], flat[0] + len(flat))):
        raise RuntimeError("point-mass joints are not contiguous in qpos; attach robots before anything with joints")
    return slice(int(flat[0]), int(flat[0]) + len(flat))
