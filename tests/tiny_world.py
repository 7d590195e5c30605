"""tiny_v0: one point-mass robot drives to a goal. A fourth world, written the way a new
world is added: this file and one `register(SPEC)` call, nothing else in the package.

| | |
|---|---|
| Agents | `robot_0` ... (n_agents, 1 by default) |
| Actions | `Box(-1, 1, (2,))`: a velocity command, times `max_speed` |
| Observation | (goal - position) / arena_size (2), velocity / max_speed (2) |
| Rewards | named terms: **step** `reward_step` each step, **goal** `reward_goal` on arrival |
| Termination | a robot within `goal_radius` of its goal is out of play |
| Intents | Go (moving), Wait (still); labelled online from the speed |
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from pydantic import Field

from iso_mj.config import WorldConfig
from iso_mj.envs.base import MujocoParallelEnv, StepOutcome
from iso_mj.intent.dataset import LabelledDataset
from iso_mj.intent.quality import LabelBinding, episodes, label_agreement, missing_infos, unavailable
from iso_mj.sim import World, add_mocap_markers, attach_robots, compile_world, make_arena, sample_separated
from iso_mj.worlds import WorldSpec
from iso_mj.worlds.layout import Block, ObservationLayout, contiguous_block
from iso_mj.worlds.rewards import NamedRewards

INTENTS = ("Go", "Wait")
MOVING = 0.1  # m/s: faster than this is Go


class TinyConfig(WorldConfig):
    n_agents: int = Field(1, ge=1, le=8)
    arena_size: float = Field(6.0, gt=2.0)
    max_steps: int = Field(60, ge=1)
    max_speed: float = Field(2.0, gt=0.0)
    goal_radius: float = Field(0.4, gt=0.0)
    reward_step: float = -0.01
    reward_goal: float = 1.0


class TinyPhysics:
    """Point masses and their goal markers in a walled arena."""

    def __init__(self, cfg: TinyConfig):
        arena = make_arena(cfg.arena_size, cfg.timestep)
        names = attach_robots(arena, "point_mass.xml", cfg.n_agents)
        add_mocap_markers(arena, "goal", [cfg.goal_radius] * cfg.n_agents, height=0.02, collides=False)
        self.world = compile_world(arena, names, cfg.frame_skip, mocap_prefixes=("goal",))
        w, self.n = self.world, cfg.n_agents
        axes = [[f"{r}/slide_{a}" for a in "xy"] for r in names]
        self._q = contiguous_block(np.array([w.joint_qpos_adr(j) for j in axes]), "tiny qpos")
        self._v = contiguous_block(np.array([w.joint_dof_adr(j) for j in axes]), "tiny qvel")
        self._act = np.array([w.ids("actuator", [f"{r}/drive_{a}" for a in "xy"]) for r in names])

    def positions(self) -> np.ndarray:
        return self.world.data.qpos[self._q].reshape(self.n, 2).copy()

    def velocities(self) -> np.ndarray:
        return self.world.data.qvel[self._v].reshape(self.n, 2).copy()

    def place(self, starts: np.ndarray, goals: np.ndarray) -> None:
        self.world.data.qpos[self._q] = starts.ravel()
        self.world.data.mocap_pos[self.world.mocap_ids["goal"], :2] = goals


class TinyEnv(NamedRewards, MujocoParallelEnv[TinyConfig]):
    world_name = "tiny"
    version = 0
    intents = INTENTS
    reward_term_names = ("step", "goal")

    def _build_world(self) -> World:
        cfg = self.config
        self.physics = TinyPhysics(cfg)
        self._layout = ObservationLayout([
            Block("to_goal", 2, 1.0 / cfg.arena_size), Block("velocity", 2, 1.0 / cfg.max_speed),
        ])
        return self.physics.world

    def _make_action_space(self) -> gymnasium.spaces.Box:
        return gymnasium.spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)

    def _make_observation_space(self) -> gymnasium.spaces.Box:
        return gymnasium.spaces.Box(-2.0, 2.0, (self._layout.dim,), dtype=np.float32)

    def _make_state_space(self) -> gymnasium.spaces.Box:
        return gymnasium.spaces.Box(-2.0, 2.0, (4 * self._n,), dtype=np.float32)

    def _initialize_episode(self, rng: np.random.Generator) -> None:
        half = self.config.arena_size / 2.0 - 0.5
        points = sample_separated(rng, 2 * self._n, half, radius=0.3, spacing=1.0, what="robots and goals")
        self.goals = points[self._n :]
        self.physics.place(points[: self._n], self.goals)
        self.reached = np.zeros(self._n, dtype=bool)
        self._reset_reward_terms()
        self._refresh()

    def _refresh(self) -> None:
        self.positions, self.velocities = self.physics.positions(), self.physics.velocities()

    def _actions_to_ctrl(self, actions: np.ndarray, live: np.ndarray) -> np.ndarray:
        self._ctrl[self.physics._act] = actions * self.config.max_speed * live[:, None]
        return self._ctrl

    def _after_physics(self) -> StepOutcome:
        cfg = self.config
        self._refresh()
        arrived = (np.hypot(*(self.goals - self.positions).T) < cfg.goal_radius) & self._live & ~self.reached
        self.reached |= arrived
        terms = {"step": np.full(self._n, cfg.reward_step), "goal": cfg.reward_goal * arrived}
        events = {"goals_reached": float(arrived.sum())}
        self._record_reward_terms(terms, events)
        return StepOutcome(rewards=terms["step"] + terms["goal"], terminated=arrived,
                           success=bool(self.reached.all()), events=events)

    def _observations(self) -> np.ndarray:
        obs = np.concatenate([self.goals - self.positions, self.velocities], axis=1) * self._layout.scale
        return np.clip(obs, -2.0, 2.0).astype(np.float32)

    def _infos(self) -> list[dict[str, Any]]:
        return [{"position": self.positions[i], "velocity": self.velocities[i], "reached": bool(self.reached[i])}
                for i in range(self._n)]

    def _label_intents(self) -> np.ndarray:
        return np.where(np.hypot(*self.velocities.T) > MOVING, 0, 1)

    def state(self) -> np.ndarray:
        half = self.config.arena_size / 2.0
        return np.concatenate([(self.positions / half).ravel(), (self.goals / half).ravel()]).astype(np.float32)


def tiny_heuristic(env: TinyEnv) -> dict:
    """Full speed at the goal, slowing down over the last metre."""
    to_goal = env.goals - env.positions
    command = to_goal / np.maximum(np.hypot(*to_goal.T), 1.0)[:, None]
    live = env.live
    return {a: command[i].astype(np.float32) for i, a in enumerate(env.possible_agents) if live[i]}


def tiny_quality(ds: LabelledDataset, max_windows: int, seed: int) -> tuple[dict, dict]:
    """Auto-check: a label says Go exactly when the stored velocity is above MOVING."""
    if missing_infos(ds, ("velocity",)):
        return unavailable("no info_velocity"), unavailable("no info_velocity")
    rows = np.concatenate(episodes(ds))
    labels = ds.labels[rows]
    keep = labels >= 0
    rule = np.where(np.hypot(*np.moveaxis(ds.infos["velocity"][rows], -1, 0)) > MOVING, 0, 1)
    passed = (labels[keep] == rule[keep])
    check = {"available": True, "pass_rate": float(passed.mean()) if passed.size else None, "n_checked": int(passed.size)}
    return check, {"available": True, **label_agreement(labels[keep], rule[keep])}


SPEC = WorldSpec(
    name="tiny",
    env_class=TinyEnv,
    config_class=TinyConfig,
    heuristic=tiny_heuristic,
    labels=LabelBinding(intents=INTENTS, quality=tiny_quality),
    event_info_keys={"goals_reached": "reached"},
    viz_points={"goals": "goals"},
)
