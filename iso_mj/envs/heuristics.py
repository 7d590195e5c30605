"""Scripted policies: a reference for the demo, the tests and the intention labels.

Each takes the env (it may read the world's true state, as a scripted expert does) and
returns an action dict for the agents in play. `random_policy` samples the action spaces.
"""

from __future__ import annotations

import weakref
from typing import Callable

import numpy as np

from iso_mj.envs.base import MujocoParallelEnv

Policy = Callable[[MujocoParallelEnv], dict]


def random_policy(env: MujocoParallelEnv) -> dict:
    """Uniform samples from each agent's (seeded) action space."""
    return {agent: env.action_space(agent).sample() for agent in env.agents}


def _steer(
    positions: np.ndarray,
    goals: np.ndarray,
    others: np.ndarray,
    obstacles: np.ndarray,
    obstacle_radii: np.ndarray,
    *,
    robot_radius: float,
    influence: float,
) -> np.ndarray:
    """Desired directions (n, 2): attraction to the goal plus repulsion from nearby bodies.

    The repulsion has a tangential part (always turning the same way) so that two robots
    meeting head-on slide past each other instead of stopping face to face.
    """
    to_goal = goals - positions
    distance = np.linalg.norm(to_goal, axis=1, keepdims=True)
    desired = to_goal / np.maximum(distance, 1e-6)

    def push(away: np.ndarray, gap: np.ndarray) -> np.ndarray:
        # away: (n, k, 2) from the body to the robot; gap: (n, k) free distance between surfaces.
        strength = np.clip((influence - gap) / influence, 0.0, None) ** 2
        unit = away / np.maximum(np.linalg.norm(away, axis=2, keepdims=True), 1e-6)
        tangent = np.stack([-unit[..., 1], unit[..., 0]], axis=2)
        return ((2.0 * unit + 1.0 * tangent) * strength[..., None]).sum(axis=1)

    if len(others):
        away = positions[:, None, :] - others[None, :, :]
        gap = np.linalg.norm(away, axis=2) - 2 * robot_radius
        gap[np.isclose(np.linalg.norm(away, axis=2), 0.0)] = np.inf  # itself
        desired = desired + push(away, gap)
    if len(obstacles):
        away = positions[:, None, :] - obstacles[None, :, :]
        gap = np.linalg.norm(away, axis=2) - obstacle_radii[None, :] - robot_radius
        desired = desired + push(away, gap)
    return desired


def navigation_heuristic(env: MujocoParallelEnv) -> dict:
    """Goal seeking with collision avoidance for navigation_v0.

    The desired direction (goal attraction + repulsion with a tangential bias) is mapped
    to the discrete move whose direction best matches it.
    """
    from iso_mj.envs.navigation import MOVES, ROBOT_RADIUS

    live = env.live
    desired = _steer(
        env.positions,
        env.goals,
        env.positions,
        env.obstacle_positions,
        env.obstacle_radii,
        robot_radius=ROBOT_RADIUS,
        influence=1.0,
    )
    scores = desired @ MOVES[1:].T  # (n, 4) alignment with +x, -x, +y, -y
    actions = 1 + np.argmax(scores, axis=1)
    return {agent: int(actions[i]) for i, agent in enumerate(env.possible_agents) if live[i]}


# --------------------------------------------------------------------------- defense


def defense_heuristic(env: MujocoParallelEnv, lead_cap: float = 1.5, gain: float = 2.0) -> dict:
    """Assignment pursuit with a base guard for defense_v0.

    Each active intruder gets one defender by a minimum-cost assignment (scipy's
    linear_sum_assignment) on the distance to its led position: the intruder's position
    plus its velocity times the defender's time to reach it (capped at `lead_cap` s). With
    fewer defenders than intruders, the intruders nearest the base are covered first.
    Pursuers aim at the led position; spare defenders hold evenly spaced posts on a ring
    around the base (matched to posts by assignment too), slowing down as they arrive.
    The force command tracks the desired velocity: v_des / v_max + gain (v_des - v) / v_max,
    scaled into the unit disc.
    """
    from scipy.optimize import linear_sum_assignment

    cfg = env.config
    vmax = cfg.max_speed
    positions, velocities = env.positions, env.velocities
    n = len(positions)
    targets = np.empty((n, 2))
    pursuing = np.zeros(n, dtype=bool)
    active = np.flatnonzero(env.active)
    if len(active):
        threat = np.linalg.norm(env.intruder_positions[active], axis=1)
        active = active[np.argsort(threat)[:n]]  # the most urgent first when short of defenders
        q, qv = env.intruder_positions[active], env.intruder_velocities[active]
        reach = np.linalg.norm(q[None] - positions[:, None], axis=2) / vmax  # (n, a) seconds
        aim = q[None] + qv[None] * np.minimum(reach, lead_cap)[..., None]
        rows, cols = linear_sum_assignment(np.linalg.norm(aim - positions[:, None], axis=2))
        targets[rows] = aim[rows, cols]
        pursuing[rows] = True
    spare = np.flatnonzero(~pursuing)
    if len(spare):
        radius = min(max(cfg.base_radius + 1.5, 3.0), cfg.ring_radius)
        angles = 2.0 * np.pi * np.arange(len(spare)) / len(spare)
        posts = radius * np.stack([np.cos(angles), np.sin(angles)], axis=1)
        rows, cols = linear_sum_assignment(np.linalg.norm(posts[None] - positions[spare, None], axis=2))
        targets[spare[rows]] = posts[cols]
    to_target = targets - positions
    distance = np.linalg.norm(to_target, axis=1, keepdims=True)
    speed = np.where(pursuing[:, None], vmax, vmax * np.minimum(distance, 1.0))  # posts: slow down within 1 m
    desired = to_target / np.maximum(distance, 1e-9) * speed
    command = (desired + gain * (desired - velocities)) / vmax
    command /= np.maximum(np.linalg.norm(command, axis=1, keepdims=True), 1.0)
    live = env.live
    return {agent: command[i].astype(np.float32) for i, agent in enumerate(env.possible_agents) if live[i]}


# --------------------------------------------------------------------------- collection


class _CollectionPlan:
    """What the collection heuristic remembers between steps: each robot's claimed resource
    (-1 none), for a heavy one its side (+1 / -1) of the pair, and a stuck detector."""

    def __init__(self, n: int, positions: np.ndarray):
        self.claim = np.full(n, -1, dtype=np.int64)
        self.side = np.zeros(n)
        self.anchor = positions.copy()  # where each robot was when it last made progress
        self.still = np.zeros(n, dtype=np.int64)  # steps since then
        self.escape = np.zeros(n, dtype=np.int64)  # steps of backing off left


_collection_plans: "weakref.WeakKeyDictionary[MujocoParallelEnv, _CollectionPlan]" = weakref.WeakKeyDictionary()


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


def _turn_or_forward(error: np.ndarray, tolerance: np.ndarray) -> np.ndarray:
    """Discrete actions from heading errors: turn in place until within tolerance, then forward."""
    from iso_mj.envs.collection import FORWARD, LEFT, RIGHT

    return np.where(np.abs(error) > tolerance, np.where(error > 0, LEFT, RIGHT), FORWARD)


def _claim_resources(env, plan: _CollectionPlan) -> None:
    """Greedy nearest assignment of free robots: one per light resource, two per heavy one
    (a heavy resource that already has one robot goes first, so nobody waits long)."""
    n, R = env.n_agents, env.config.n_resources
    plan.claim[env.grip >= 0] = env.grip[env.grip >= 0]
    plan.claim[(plan.claim >= 0) & env.delivered[np.maximum(plan.claim, 0)]] = -1
    free = np.flatnonzero(plan.claim < 0)
    if not len(free):
        return
    need = np.where(env.heavy, 2, 1) - np.bincount(plan.claim[plan.claim >= 0], minlength=R)
    need[env.delivered] = 0
    rel = env.resource_positions[None, :, :] - env.positions[free][:, None, :]
    cost = np.hypot(rel[..., 0], rel[..., 1]) - 3.0 * (env.heavy & (need == 1))
    while len(free) and (need > 0).any():
        cost[:, need <= 0] = np.inf
        k, r = np.unravel_index(np.argmin(cost), cost.shape)
        if not np.isfinite(cost[k, r]):
            break
        i = free[k]
        plan.claim[i] = r
        if env.heavy[r]:
            partner = np.flatnonzero((plan.claim == r) & (np.arange(n) != i))
            if len(partner):
                plan.side[i] = -plan.side[partner[0]]
            else:
                u = env.depot - env.resource_positions[r]
                perp = np.array([-u[1], u[0]])
                plan.side[i] = 1.0 if (env.positions[i] - env.resource_positions[r]) @ perp >= 0 else -1.0
        need[r] -= 1
        free = np.delete(free, k)
        cost = np.delete(cost, k, axis=0)


def _avoiding(env, plan: _CollectionPlan, travel: np.ndarray, targets: np.ndarray, influence: float = 0.7) -> np.ndarray:
    """Directions (n, 2) to `targets` bent away from other robots and resources, for the
    robots in `travel` (the rest are ignored): a robot ignores the robots that share its
    claim and the resource it claims or carries."""
    from iso_mj.envs.collection import ROBOT_RADIUS

    pos, res = env.positions, env.resource_positions
    to_target = targets - pos
    desired = to_target / np.maximum(np.hypot(to_target[:, 0:1], to_target[:, 1:2]), 1e-6)
    claim = plan.claim

    def push(away: np.ndarray, gap: np.ndarray) -> np.ndarray:
        strength = np.clip((influence - gap) / influence, 0.0, None) ** 2
        unit = away / np.maximum(np.hypot(away[..., 0:1], away[..., 1:2]), 1e-6)
        tangent = np.stack([-unit[..., 1], unit[..., 0]], axis=-1)
        return ((2.0 * unit + tangent) * strength[..., None]).sum(axis=1)

    away = pos[:, None, :] - pos[None, :, :]
    gap = np.hypot(away[..., 0], away[..., 1]) - 2.0 * ROBOT_RADIUS
    gap[(claim[:, None] == claim[None, :]) & (claim[:, None] >= 0)] = np.inf
    np.fill_diagonal(gap, np.inf)
    desired += push(away, gap)
    away = pos[:, None, :] - res[None, :, :]
    gap = np.hypot(away[..., 0], away[..., 1]) - env.resource_radii[None, :] - ROBOT_RADIUS
    gap[:, env.delivered] = np.inf
    mine = claim >= 0
    gap[np.flatnonzero(mine), claim[mine]] = np.inf
    desired += push(away, gap)
    return desired


def collection_heuristic(env: MujocoParallelEnv) -> dict:
    """Collect-and-deliver for collection_v0.

    Robots claim the nearest unclaimed resource (light ones alone, heavy ones in pairs),
    drive round it to a standby point behind it (on the far side from the depot; the two
    robots of a heavy resource side by side), face it, drive in until the gripper pad
    touches, grip, and drive to the depot (a robot gripping a heavy resource waits for its
    partner). The env releases a resource when it is delivered. Travel bends away from
    other robots and resources; a robot that makes no progress for a while backs off.
    """
    from iso_mj.envs.collection import BACKWARD, GRIP, LEFT, STOP

    n = env.n_agents
    plan = _collection_plans.get(env)
    if plan is None or env.step_count == 0:
        plan = _collection_plans[env] = _CollectionPlan(n, env.positions)
    _claim_resources(env, plan)
    touching = env.pad_contacts()
    headings = env.headings
    counts = np.bincount(env.grip[env.grip >= 0], minlength=env.config.n_resources)
    actions = np.full(n, STOP, dtype=np.int64)
    travel = np.zeros(n, dtype=bool)  # steered with avoidance towards targets[i]
    aim = np.zeros(n, dtype=bool)  # turned to face targets[i] exactly (docking)
    targets = env.positions.copy()
    tolerance = np.full(n, 0.3)
    for i in range(n):
        r, pos, heading = plan.claim[i], env.positions[i], headings[i]
        if r < 0:
            continue
        centre = env.resource_positions[r]
        if env.grip[i] == r:
            if env.heavy[r] and counts[r] < 2:
                continue  # wait for the partner
            if env.heavy[r]:
                # Both robots of the pair steer by the resource's bearing to the depot: their
                # headings are equal (welded), so they take the same action.
                aim[i], targets[i], tolerance[i] = True, pos + (env.depot - centre), 0.3
            else:
                travel[i], targets[i], tolerance[i] = True, env.depot + (pos - centre), 0.25
            continue
        radius = env.resource_radii[r]
        u = env.depot - centre
        u /= max(np.hypot(u[0], u[1]), 1e-6)
        perp = np.array([-u[1], u[0]])
        offset = 0.26 * plan.side[i] if env.heavy[r] else 0.0
        surface = np.sqrt(radius**2 - offset**2)
        facing = np.cos(heading) * u[0] + np.sin(heading) * u[1]
        if touching[i, r] and facing > 0.85:
            actions[i] = GRIP
            continue
        rel = pos - centre - perp * offset
        along, across = rel @ u, rel @ perp
        if along < -surface - 0.2 and abs(across) < 0.12 and facing > 0.9:
            # In the corridor behind the resource, facing it: drive in to the pad contact.
            aim[i], targets[i], tolerance[i] = True, centre + perp * offset - u * surface, 0.15
            continue
        standby = centre + perp * offset - u * (surface + 0.7)
        if touching[i, r] or (along > -surface - 0.2 and np.hypot(along, across) < radius + 0.45):
            actions[i] = BACKWARD  # too close on the wrong side: back off first
            continue
        if along > -surface - 0.3:
            # On the depot side or beside it: go round on this robot's side first.
            side = np.sign(across) if abs(across) > 1e-3 else 1.0
            travel[i], targets[i] = True, centre + perp * side * (radius + 0.9) - u * (surface + 0.6)
        elif np.hypot(*(standby - pos)) > 0.2:
            travel[i], targets[i] = True, standby
        else:
            aim[i], targets[i], tolerance[i] = True, pos + u, 0.12
    if travel.any() or aim.any():
        direction = targets - env.positions
        if travel.any():
            direction = np.where(travel[:, None], _avoiding(env, plan, travel, targets), direction)
        error = _wrap(np.arctan2(direction[:, 1], direction[:, 0]) - headings)
        moving = travel | aim
        actions[moving] = _turn_or_forward(error, tolerance)[moving]
    # Stuck detector: a robot trying to move that has not got 0.3 m from where it was
    # 25 steps ago backs off for a few steps.
    trying = (actions != STOP) & (actions != GRIP) & ~((env.grip >= 0) & env.heavy[np.maximum(env.grip, 0)])
    moved = np.hypot(*(env.positions - plan.anchor).T) > 0.3
    plan.anchor[moved | ~trying] = env.positions[moved | ~trying]
    plan.still = np.where(moved | ~trying, 0, plan.still + 1)
    stuck = plan.still > 25
    plan.escape[stuck] = 8
    plan.still[stuck] = 0
    escaping = plan.escape > 0
    actions[escaping] = np.where(plan.escape[escaping] > 3, BACKWARD, LEFT)
    plan.escape[escaping] -= 1
    live = env.live
    return {agent: int(actions[i]) for i, agent in enumerate(env.possible_agents) if live[i]}


HEURISTICS: dict[str, Policy] = {
    "navigation": navigation_heuristic,
    "collection": collection_heuristic,
    "defense": defense_heuristic,
}


def heuristic_for(world: str) -> Policy:
    """The scripted policy of a world, by its name."""
    if world not in HEURISTICS:
        raise ValueError(f"no heuristic policy for world {world!r}; available: {', '.join(sorted(HEURISTICS))}")
    return HEURISTICS[world]
