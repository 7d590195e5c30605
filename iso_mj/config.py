"""Typed, validated configs.

Defaults live here, once; `scenarios/<world>.yaml` overrides them, and keyword
overrides (from `make_env` or the CLI) override the YAML. Every model forbids unknown
keys, so a typo is an error that names the field and lists the allowed ones.

Values are checked for sanity, not only for type: every number must be finite (no inf or
NaN anywhere), everything placed must fit inside the arena, and the physics limits keep
MuJoCo's contacts resolved:

- timestep <= 0.01 s: MuJoCo's contacts (and collection's hitches) use solref time constant
  0.02 s, and MuJoCo needs timestep <= time constant / 2; above it, it silently softens
  every contact (robots sink into each other and into walls).
- speeds <= 10 m/s: with the timestep limit a body moves at most 0.1 m per physics step,
  half a wall's thickness (0.2 m) and under half a robot's radius (0.25 m), so nothing
  passes through a wall or another body between two contact checks.
- masses of collection resources in [0.01, 1000] kg, within a factor of about 500 of a
  robot's 4.5 kg: extreme ratios make MuJoCo's contact solver ill-conditioned (1e12 kg
  against 1e-12 kg set mjWARN_BADQACC within 2 s of simulated time).

A step that still goes wrong raises `iso_mj.sim.PhysicsError` (see `iso_mj.envs.base`).
"""

from __future__ import annotations

from typing import Any, TypeVar

import math

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from iso_mj.resources import scenario_yaml

NAVIGATION_WALL_MARGIN = 0.3  # placement keeps bodies this far off the walls (navigation.py)


class ConfigError(ValueError):
    """A config value is unknown or out of range; the message says which and what is allowed."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True, allow_inf_nan=False)


class WorldConfig(_Strict):
    """Fields every world shares."""

    n_agents: int = Field(4, ge=1, le=256, description="Number of robots.")
    seed: int = Field(0, ge=0, description="Seed of the first reset when reset() gets none.")
    max_steps: int = Field(200, ge=1, le=100_000, description="Env steps before truncation.")
    timestep: float = Field(0.01, gt=0.0, le=0.01, description=(
        "MuJoCo timestep (s); at most 0.01, half the contacts' solref time constant (0.02 s), above which "
        "MuJoCo softens every contact."))
    frame_skip: int = Field(10, ge=1, le=100, description="Physics steps per env step.")
    arena_size: float = Field(20.0, gt=2.0, le=500.0, description="Side of the square arena (m).")
    intent_labels: bool = Field(True, description="Compute the online intention label of each robot in infos.")


class NavigationConfig(WorldConfig):
    """navigation_v0: point masses reach their own targets among obstacles."""

    n_obstacles: int = Field(6, ge=0, le=200, description="Random cylinders placed at each reset.")
    obstacle_radius: tuple[float, float] = Field((0.4, 0.9), description="Smallest and largest obstacle radius (m).")
    target_radius: float = Field(0.5, gt=0.0, le=5.0, description="A robot within this distance of its target has reached it (m).")
    max_speed: float = Field(2.0, gt=0.0, le=10.0, description="Speed of a move command (m/s); at most 10, so a robot moves <= 0.1 m (half a wall's thickness) per physics step.")
    min_start_goal_distance: float = Field(4.0, ge=0.0, description="Targets are at least this far from their robot's start (m); a layout that cannot meet it is refused (PlacementError), never relaxed.")
    n_neighbours: int = Field(3, ge=0, le=32, description="Nearest robots in each observation (zero-padded).")
    n_obstacles_observed: int = Field(3, ge=0, le=32, description="Nearest obstacles in each observation (zero-padded).")
    reward_target: float = Field(10.0, description="Reward on reaching the target.")
    reward_collision: float = Field(-5.0, description="Reward for each new contact with a robot, wall or obstacle.")
    reward_step: float = Field(-0.1, description="Reward per step while the robot is in play.")
    reward_progress: float = Field(0.0, description="Optional potential-based shaping: reward_progress x (previous - current distance to target) per step in play (Ng et al. 1999); 0 = the paper's reward.")

    @model_validator(mode="after")
    def _radius_range(self) -> "NavigationConfig":
        low, high = self.obstacle_radius
        if not 0.0 < low <= high:
            raise ValueError(f"obstacle_radius must be (low, high) with 0 < low <= high, got {self.obstacle_radius}")
        room = self.arena_size / 2.0 - NAVIGATION_WALL_MARGIN  # what placement may use of each half-side
        if high >= room:
            raise ValueError(f"obstacle_radius {high} does not fit in a {self.arena_size:g} m arena; "
                             f"it must be below {room:g} m (arena_size / 2 - {NAVIGATION_WALL_MARGIN})")
        if self.target_radius >= room:
            raise ValueError(f"target_radius {self.target_radius} does not fit in a {self.arena_size:g} m arena; "
                             f"it must be below {room:g} m")
        # A start lies in the square of half-side room - 0.25 (a robot's radius), a target in
        # that of half-side room - target_radius: the farthest apart they can be is corner to corner.
        reach = math.sqrt(2.0) * (2.0 * room - 0.25 - self.target_radius)
        if self.min_start_goal_distance >= reach:
            raise ValueError(f"min_start_goal_distance {self.min_start_goal_distance:g} m cannot be met in a "
                             f"{self.arena_size:g} m arena (the farthest a target can be is {reach:.3g} m)")
        return self


class DefenseConfig(WorldConfig):
    """defense_v0: point-mass defenders intercept scripted intruders before they reach the base."""

    n_agents: int = Field(8, ge=1, le=256, description="Number of defenders.")
    max_steps: int = Field(300, ge=1, le=100_000, description="Env steps before truncation.")
    arena_size: float = Field(25.0, gt=2.0, le=500.0, description="Side of the square arena (m).")
    n_intruders: int = Field(5, ge=1, le=64, description="Scripted intruders, all spawned on the arena edge at reset.")
    base_radius: float = Field(1.5, gt=0.0, le=20.0, description="An intruder whose centre is this close to the base centre breaches it (m).")
    ring_radius: float = Field(6.0, gt=0.0, le=100.0, description="Area-control ring around the base (m).")
    spawn_radius: float = Field(5.0, gt=0.0, le=100.0, description="Defenders start within this distance of the base centre, outside the base (m).")
    max_force: float = Field(10.0, gt=0.0, le=200.0, description="Defender force at a unit command (N).")
    max_speed: float = Field(2.5, gt=0.0, le=10.0, description="Defender speed at a unit force command (m/s); joint damping = max_force / max_speed. At most 10: <= 0.1 m (half a wall's thickness) per physics step.")
    intruder_force: float = Field(6.0, gt=0.0, le=200.0, description="Intruder force at a unit command (N).")
    intruder_speed: float = Field(1.5, gt=0.0, le=10.0, description="Intruder top speed (m/s); damping = intruder_force / intruder_speed. At most 10, as max_speed.")
    dodge_radius: float = Field(3.0, ge=0.0, le=50.0, description="An intruder dodges the nearest defender closer than this (m).")
    dodge_gain: float = Field(1.5, ge=0.0, le=10.0, description="Weight of the dodge against heading for the base (0: no dodging).")
    capture_margin: float = Field(0.05, ge=0.0, le=1.0, description="Contact margin (= gap) of intruder geoms: MuJoCo lists a defender contact from this surface distance, forces start at touch (m).")
    support_radius: float = Field(3.0, gt=0.0, le=50.0, description="Defenders this close to an intruder at its interception engage it (m).")
    n_intruders_observed: int = Field(3, ge=1, le=32, description="Nearest intruders in play in each observation (zero-padded).")
    n_neighbours: int = Field(3, ge=0, le=32, description="Nearest defenders in each observation (zero-padded).")
    reward_interception: float = Field(8.0, description="To each defender in contact with an intruder at its interception.")
    reward_support: float = Field(3.0, description="To each defender within support_radius of an intercepted intruder, when two or more are.")
    reward_area: float = Field(0.01, description="To every defender, each step with no active intruder inside the ring.")
    reward_ring: float = Field(-0.05, description="To every defender, each step, per active intruder inside the ring.")
    reward_breach: float = Field(-10.0, description="To every defender when an intruder breaches the base (the episode fails).")

    @model_validator(mode="after")
    def _zones(self) -> "DefenseConfig":
        half = self.arena_size / 2.0
        if not self.base_radius < self.ring_radius < half:
            raise ValueError(
                f"need base_radius < ring_radius < arena_size / 2, got {self.base_radius}, {self.ring_radius}, {half}"
            )
        if not self.base_radius + 0.5 < self.spawn_radius < half:
            raise ValueError(
                f"spawn_radius must lie in (base_radius + 0.5, arena_size / 2), got {self.spawn_radius}"
            )
        return self


class CollectionConfig(WorldConfig):
    """collection_v1: wheeled robots grip resources and bring them to a depot."""

    n_agents: int = Field(6, ge=1, le=64, description="Number of robots (the paper uses 6, 8, 10, 12).")
    max_steps: int = Field(600, ge=1, le=100_000, description="Env steps before truncation.")
    arena_size: float = Field(15.0, gt=4.0, le=500.0, description="Side of the square arena (m).")
    n_resources: int = Field(10, ge=1, le=64, description="Resources placed at random each reset.")
    n_heavy: int = Field(3, ge=0, le=64, description="How many of the resources are heavy (the first n_heavy).")
    light_radius: float = Field(0.2, gt=0.05, le=1.0, description="Radius of a light resource cylinder (m).")
    light_mass: float = Field(1.0, ge=0.01, le=1000.0, description="Mass of a light resource (kg); in [0.01, 1000], within ~500x of a robot's 4.5 kg, so that MuJoCo's contact solver stays well conditioned.")
    heavy_radius: float = Field(0.5, gt=0.05, le=2.0, description="Radius of a heavy resource cylinder (m); wide enough for two robots side by side.")
    heavy_mass: float = Field(8.5, ge=0.01, le=1000.0, description="Mass of a heavy resource (kg): its static friction (0.5 x 8.5 kg x g = 42 N) is 1.4 x what one robot's wheels push at stall (30 N) and 1/1.4 of two robots' (60 N). In [0.01, 1000], as light_mass.")
    resource_friction: float = Field(0.5, gt=0.0, le=2.0, description="Sliding friction of resources on the floor (their geoms take priority over the floor's).")
    depot_position: tuple[float, float] = Field((0.0, 0.0), description="Centre of the depot disc (m); the whole disc must lie inside the arena.")
    depot_radius: float = Field(2.0, gt=0.1, le=10.0, description="A resource whose centre is inside this disc is delivered (m).")
    drive_torque: float = Field(1.2, gt=0.0, le=1.2, description="Wheel torque of forward/backward (N m; the motors' ctrlrange is 1.2).")
    turn_torque: float = Field(0.8, gt=0.0, le=1.2, description="Wheel torque (opposite signs) of turning in place (N m).")
    d_coop: float = Field(3.0, gt=0.0, description="Two robots gripping the same heavy resource within this distance carry it together (m).")
    n_resources_observed: int = Field(4, ge=0, le=64, description="Nearest undelivered resources in each observation (zero-padded).")
    n_neighbours: int = Field(3, ge=0, le=32, description="Nearest robots in each observation (zero-padded).")
    reward_delivery: float = Field(5.0, description="Reward to each robot gripping a resource when it is delivered.")
    reward_coop: float = Field(1.0, description="Per metre of new progress (closer to the depot than the resource has ever been) of a heavy resource that two robots carry together, to each of them; holding still or going back and forth pays nothing.")
    reward_step: float = Field(-0.01, description="Reward per step per robot (efficiency: finish sooner).")
    reward_contact: float = Field(0.0, le=0.0, description="Optional congestion cost (<= 0): per step, to each robot touching another robot (a MuJoCo contact), unless the two hold the same resource; 0 = off. For robots that block each other's way (idle ones parked in the depot, holders pushing into them).")
    reward_approach: float = Field(0.0, description="Optional potential-based shaping (per metre): a robot that holds nothing gets closer to the reach of the nearest undelivered resource; 0 = off. See the spec table in iso_mj/worlds/collection/task.py.")
    reward_carry: float = Field(0.0, description="Optional potential-based shaping (per metre): the resource a robot holds gets closer to the depot's edge; 0 = off. See the spec table in iso_mj/worlds/collection/task.py.")
    shaping_discount: float = Field(1.0, gt=0.0, le=1.0, description="The shaping reward is shaping_discount x the next potential - the last one (Ng et al. 1999's F = gamma Phi' - Phi). 1 = the plain change (a discounting learner then values gripping early and releasing late); set it to the learner's gamma (0.99) for shaping that leaves the optimal policy unchanged.")
    split_among_holders: bool = Field(False, description="Split a resource's delivery reward and carry potential equally among the robots holding it, aim the approach potential at the nearest resource that still needs a hand (a light one nobody holds, a heavy one held by fewer than two) and count a hold beyond the hands a resource needs at its share, so piling onto a resource someone already tows lowers the team's shaping potential. False = each holder is paid in full (collection_v1 as first published).")
    observe_motion: bool = Field(False, description="Append the wheels' current motion command (one-hot: stop, forward, backward, left, right) to each observation. Grip and release keep the last command, so the motors run on a command the robot cannot otherwise see (only its effect, through the velocity, and none when blocked). False = collection_v1 as first published.")
    observe_neighbour_velocity: bool = Field(False, description="Append the M nearest robots' velocities, in the observer's frame / 1.5 m/s, to each observation (after the motion block). Two robots towing a heavy resource must pull the same way, and without it a robot sees its partner's position and grip flag but not where the partner is going. False = collection_v1 as first published.")
    carry_needs_hands: bool = Field(False, description="A held resource's carry potential counts only while it has the hands it needs to move (a heavy one 2): gripping a heavy resource alone gives no carry shaping and letting go of it takes none back, and both holders gain when the second one hitches. False = a heavy resource held alone, which cannot move, carries its potential like a towed one (collection_v1 as first published).")
    shaping_own_deliveries: bool = Field(False, description="The shaping potentials' delivered count K is, for each robot, the resources it held as they entered the depot, not the team's: a delivery raises its holders' potentials and leaves everyone else's as they were. False = every delivery raises every robot's potentials by g reward_approach + d reward_carry (collection_v1 as first published), which with shaping on is most of each robot's return and comes from the team's deliveries, not its own.")
    hands_limit: bool = Field(False, description="A resource takes only the hands it needs to move (a light one 1, a heavy one 2): a grip onto a resource that has them is a no-op (the wheels keep their last command), and the observation's grip-would-take-hold bit says so. False = any number of robots may hold one (collection_v1 as first published).")

    @model_validator(mode="after")
    def _heavy_count(self) -> "CollectionConfig":
        if self.n_heavy > self.n_resources:
            raise ValueError(f"n_heavy ({self.n_heavy}) must be <= n_resources ({self.n_resources})")
        half = self.arena_size / 2.0
        x, y = self.depot_position
        if max(abs(x), abs(y)) + self.depot_radius > half:
            raise ValueError(f"the depot (centre {self.depot_position}, radius {self.depot_radius:g} m) must lie inside "
                             f"the arena (|x|, |y| + depot_radius <= arena_size / 2 = {half:g} m)")
        return self


C = TypeVar("C", bound=BaseModel)


def _describe(error: ValidationError, model: type[BaseModel], where: str) -> str:
    lines = []
    allowed = ", ".join(model.model_fields)
    for err in error.errors():
        field = ".".join(str(p) for p in err["loc"]) or "(config)"
        if not err["loc"]:  # a check across fields (a model validator): its message says it all
            lines.append(f"{where}: {err['msg'].removeprefix('Value error, ')}")
        elif err["type"] == "extra_forbidden":
            lines.append(f"{where}: unknown field {field!r}; allowed fields: {allowed}")
        else:
            lines.append(f"{where}: {field} = {err.get('input')!r}: {err['msg']}")
    return "\n".join(lines)


def validate(model: type[C], values: dict[str, Any], where: str) -> C:
    """Build `model` from `values`, turning pydantic's errors into one ConfigError."""
    try:
        return model.model_validate(values)
    except ValidationError as error:
        raise ConfigError(_describe(error, model, where)) from None


def load_world_config(world: str, model: type[C], overrides: dict[str, Any]) -> C:
    """The world's YAML defaults with `overrides` on top, validated."""
    path = scenario_yaml(world)
    with open(path) as f:
        values = yaml.safe_load(f) or {}
    if not isinstance(values, dict):
        raise ConfigError(f"{path}: expected a mapping of field: value, got {type(values).__name__}")
    return validate(model, {**values, **overrides}, where=f"{world} config")
