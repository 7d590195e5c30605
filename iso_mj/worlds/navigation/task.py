"""navigation_v0: point-mass robots reach their own targets among obstacles.

| | |
|---|---|
| Id | `navigation_v0` (`make_env("navigation", ...)`) |
| Agents | `robot_0` ... `robot_{n-1}`, n >= 1 (the paper uses 4, 6, 8, 10) |
| Arena | `arena_size` square (20 m), four walls, `n_obstacles` cylinders placed at random each reset |
| Robots | `agents/point_mass.xml`: sphere r = 0.25 m, 1 kg, two slide joints, velocity actuators |
| Actions | `Discrete(5)`: 0 stay, 1 +x, 2 -x, 3 +y, 4 -y, a velocity command of `max_speed` (2 m/s). `step()` takes one for each robot in `agents`; one for a robot that has left play is ignored, as in PettingZoo's own parallel envs (`iso_mj.envs.base`) |
| Physics | timestep 0.01 s (contacts between 2 m/s bodies stay resolved), `frame_skip` 10, so one env step is 0.1 s |
| Observation | `Box(-2, 2, (7 + 5K + 3M,))`, float32, clipped, in blocks: own position / (size/2) (2), own velocity / max_speed (2), (target - position) / size (2), distance to target / size (1); for the K = `n_neighbours` nearest robots, nearest first: relative positions / size (2K), relative velocities / (2 max_speed) (2K), present flags (K); for the M = `n_obstacles_observed` nearest obstacles (by gap): relative positions / size (2M), radii (M). Missing neighbours or obstacles are zeros. |
| State | `Box(-2, 2, (7n + 3 n_obstacles,))`: positions / (size/2), velocities / max_speed, targets / (size/2), reached flags, obstacle positions / (size/2), obstacle radii |
| Rewards | per robot: `reward_step` (-0.1) each step in play; `reward_target` (+10) on reaching its target; `reward_collision` (-5) for each new MuJoCo contact with another robot, a wall or an obstacle (a contact that did not exist at the previous env step); optional potential-based shaping `reward_progress` x (previous - current distance to target) while in play, off (0) by default |
| Termination | a robot that reaches its target (within `target_radius`, 0.5 m) is out of play: it stops (zero velocity command) but stays in the world as a body others can bump into |
| Truncation | after `max_steps` (200) env steps |
| Success | every robot has reached its target |
| Infos | per robot: `position`, `velocity`, `goal` (2,), `nearest_distance` (to the nearest other robot, inf when alone), `reached`, `collisions` (new contacts this step), `intent` (index into `env.intents`) |
| Reward terms | `reward_term_names` = step, target, collision, progress: `env.reward_terms` has the team's sum of each for the last step (they add up to the team's reward), `env.reward_terms_per_robot()` the (n,) arrays, `env.episode_stats` the team's `return_<term>` |
| Intents | Navigate, Avoid, Wait, Replan |

Bump the version when rewards, observations or dynamics change: results depend on it.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np

from iso_mj.config import NavigationConfig
from iso_mj.envs.base import MujocoParallelEnv, StepOutcome
from iso_mj.intent.rules import NAVIGATION_INTENTS, NavigationLabeller
from iso_mj.sim import PlacementError, World, sample_separated
from iso_mj.worlds.layout import Block, ObservationLayout
from iso_mj.worlds.kernels import navigation_observations
from iso_mj.worlds.navigation.physics import ROBOT_RADIUS, NavigationPhysics
from iso_mj.worlds.rewards import NamedRewards

# Velocity directions of the five discrete actions: stay, +x, -x, +y, -y.
MOVES = np.array([[0.0, 0.0], [1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
OBS_CLIP = 2.0


def observation_layout(cfg: NavigationConfig) -> ObservationLayout:
    """The navigation observation's column blocks (the spec table's order) and scales."""
    K, M = cfg.n_neighbours, cfg.n_obstacles_observed
    k = min(K, cfg.n_agents - 1)  # neighbours actually present
    m = min(M, cfg.n_obstacles)
    size, vmax = cfg.arena_size, cfg.max_speed
    return ObservationLayout([
        Block("position", 2, 2.0 / size),
        Block("velocity", 2, 1.0 / vmax),
        Block("to_goal", 2, 1.0 / size),
        Block("goal_distance", 1, 1.0 / size),
        Block("nb_pos", 2 * K, 1.0 / size, filled=2 * k),
        Block("nb_vel", 2 * K, 1.0 / (2.0 * vmax), filled=2 * k),
        Block("nb_present", K, filled=k),
        Block("ob_pos", 2 * M, 1.0 / size, filled=2 * m),
        Block("ob_radius", M, filled=m),
    ])


class NavigationEnv(NamedRewards, MujocoParallelEnv[NavigationConfig]):
    """See the module docstring for the spec."""

    world_name = "navigation"
    version = 0
    intents = NAVIGATION_INTENTS
    reward_term_names = ("step", "target", "collision", "progress")

    # ------------------------------------------------------------------ build

    def _build_world(self) -> World:
        cfg = self.config
        n = cfg.n_agents
        self.physics = physics = NavigationPhysics(cfg)
        self.obstacle_radii = physics.obstacle_radii
        self._layout = layout = observation_layout(cfg)  # a robot is never its own neighbour
        self._obs_columns = np.array([layout[b].start for b in ("nb_pos", "nb_vel", "nb_present", "ob_pos", "ob_radius")])
        self._nearest = np.full(n, np.inf)
        self._k = min(cfg.n_neighbours, n - 1)
        self._m = min(cfg.n_obstacles_observed, cfg.n_obstacles)
        self._labeller = NavigationLabeller(n)
        self._onsets = physics.onsets
        self._commands = MOVES * cfg.max_speed
        self._no_contacts = np.zeros(n, dtype=np.int64)
        self._step_rewards = np.full(n, cfg.reward_step)
        self._zeros = np.zeros(n)  # a term that pays nothing this step (never written to)
        return physics.world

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
        self.physics.place(starts, self.obstacle_positions, self.goals)
        self.reached = np.zeros(n, dtype=bool)
        self._onsets.reset()
        self._new_contacts = self._no_contacts
        self._labeller.reset()
        self._reset_reward_terms()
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
        self.physics.place(starts, placed, goals, at_rest=True)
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
        commands = self._commands[actions.astype(np.int64, copy=False)]  # a fresh array (fancy index)
        if len(self.agents) < self._n:  # skipped on the common all-in-play step
            commands[~live] = 0.0  # out of play: hold still
        return self.physics.set_velocity_commands(self._ctrl, commands)

    def _after_physics(self) -> StepOutcome:
        cfg = self.config
        self._refresh()
        new = self._onsets.update()
        arrived = self._goal_distance < cfg.target_radius
        arrived &= self._live
        arrived &= ~self.reached
        self.reached |= arrived
        terms = {"step": self._step_rewards, "target": cfg.reward_target * arrived, "collision": self._zeros,
                 "progress": self._zeros}
        rewards = terms["step"] + terms["target"]
        if cfg.reward_progress:
            terms["progress"] = cfg.reward_progress * (self._prev_goal_distance - self._goal_distance) * self._live
            rewards += terms["progress"]
        self._prev_goal_distance = self._goal_distance
        events = {"targets_reached": float(arrived.sum()), "collisions": 0.0}
        if new is None:
            self._new_contacts = self._no_contacts
        else:
            self._new_contacts = new.sum(axis=1)
            terms["collision"] = cfg.reward_collision * self._new_contacts
            rewards += terms["collision"]
            events["collisions"] = float((new[self._live] * self.physics.collision_weight).sum())
        self._record_reward_terms(terms, events)
        return StepOutcome(rewards=rewards, terminated=arrived, success=bool(self.reached.all()), events=events)

    def _refresh(self) -> None:
        """Read positions and velocities once per step and compute everything that depends
        on them alone: goal distances, and, in one compiled call (kernels.py), the
        observation rows and each robot's distance to its nearest neighbour."""
        self.positions = self.physics.positions()
        self.velocities = self.physics.velocities()
        to_goal = self.goals - self.positions
        self._goal_distance = np.hypot(to_goal[:, 0], to_goal[:, 1])
        L = self._layout
        self._obs = np.empty((self._n, L.dim), dtype=np.float32)  # fresh: callers keep the rows
        navigation_observations(
            self.positions, self.velocities, self.goals, self._goal_distance, self.obstacle_positions,
            self.obstacle_radii, self._k, self._m, self._obs_columns, L.scale, OBS_CLIP, self._obs, self._nearest,
        )

    def _observations(self) -> np.ndarray:
        return self._obs

    def _infos(self) -> list[dict[str, Any]]:
        # Rows by iterating (zip) rather than indexing [i] per key and robot.
        return [
            {"position": p, "velocity": v, "goal": g, "nearest_distance": d, "reached": r, "collisions": c}
            for p, v, g, d, r, c in zip(
                self.positions, self.velocities, self.goals, self._nearest.tolist(), self.reached.tolist(),
                self._new_contacts.tolist(),
            )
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

