"""The scripted collection policy: claim, grip, tow home (heavy resources in pairs)."""

from __future__ import annotations

import weakref

import numpy as np

from iso_mj.envs.base import MujocoParallelEnv
from iso_mj.worlds.collection.task import BACKWARD, FORWARD, GRIP, LEFT, PAD_REACH, RELEASE, RIGHT, ROBOT_RADIUS, STOP


class _CollectionPlan:
    """What the collection heuristic remembers between steps: each robot's claimed resource
    (-1 none), for a heavy one its side (+1 / -1) of the pair, and a stuck detector."""

    def __init__(self, n: int, positions: np.ndarray):
        self.claim = np.full(n, -1, dtype=np.int64)
        self.side = np.zeros(n)
        self.anchor = positions.copy()  # where each robot was when it last made progress
        self.still = np.zeros(n, dtype=np.int64)  # steps of trying to drive since then
        self.escape = np.zeros(n, dtype=np.int64)  # steps of backing off left
        self.escape_dir = np.ones(n)  # the drive direction that got stuck (+1 / -1)
        self.heading_anchor = np.zeros(n)  # heading when a robot last turned by 0.2 rad
        self.turn_still = np.zeros(n, dtype=np.int64)  # steps of trying to turn since then
        self.tow_best: dict[int, float] = {}  # heavy resource -> its best depot distance while towed
        self.tow_still: dict[int, int] = {}  # heavy resource -> steps towed since it last got 0.3 m closer


_collection_plans: "weakref.WeakKeyDictionary[MujocoParallelEnv, _CollectionPlan]" = weakref.WeakKeyDictionary()

PAIR_OFFSET = 0.26  # the two robots of a heavy pair sit this far either side of its axis


_RING = np.stack([np.cos(np.arange(16) * np.pi / 8), np.sin(np.arange(16) * np.pi / 8)], axis=1)


def _wrap(angle):
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


def _claim_resources(env, plan: _CollectionPlan) -> None:
    """Greedy nearest assignment of free robots: one per light resource, two per heavy one
    (a heavy resource that already has one robot goes first, so nobody waits long). The
    robots of a pair take opposite sides of the resource's axis to the depot."""
    n, R = env.n_agents, env.config.n_resources
    plan.claim[env.grip >= 0] = env.grip[env.grip >= 0]
    done = (plan.claim >= 0) & env.delivered[np.maximum(plan.claim, 0)]
    plan.claim[done] = -1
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


def _avoiding(env, plan: _CollectionPlan, targets: np.ndarray, ignore_claim: np.ndarray, influence: float = 0.7):
    """Directions (n, 2) to `targets` bent away from other robots and resources. A robot
    ignores its pair partner, and the resource it carries or (where `ignore_claim`) claims.
    Robots that carry nothing also keep clear of carrying robots (right of way)."""
    pos, res = env.positions, env.resource_positions
    to_target = targets - pos
    desired = to_target / np.maximum(np.hypot(to_target[:, 0:1], to_target[:, 1:2]), 1e-6)
    claim = plan.claim

    def push(away: np.ndarray, gap: np.ndarray, reach: np.ndarray | float) -> np.ndarray:
        strength = np.clip((reach - gap) / reach, 0.0, None) ** 2
        unit = away / np.maximum(np.hypot(away[..., 0:1], away[..., 1:2]), 1e-6)
        tangent = np.stack([-unit[..., 1], unit[..., 0]], axis=-1)
        return ((2.0 * unit + tangent) * strength[..., None]).sum(axis=1)

    carrying = env.grip >= 0
    away = pos[:, None, :] - pos[None, :, :]
    gap = np.hypot(away[..., 0], away[..., 1]) - 2.0 * ROBOT_RADIUS
    gap[(claim[:, None] == claim[None, :]) & (claim[:, None] >= 0)] = np.inf
    np.fill_diagonal(gap, np.inf)
    reach = np.where(~carrying[:, None] & carrying[None, :], 2.0 * influence, influence)
    desired += push(away, gap, reach)
    away = pos[:, None, :] - res[None, :, :]
    gap = np.hypot(away[..., 0], away[..., 1]) - env.resource_radii[None, :] - ROBOT_RADIUS
    gap[:, env.delivered] = np.inf
    mine = (carrying | ignore_claim) & (claim >= 0)
    gap[np.flatnonzero(mine), claim[mine]] = np.inf
    desired += push(away, gap, influence)
    return desired


def collection_heuristic(env: MujocoParallelEnv) -> dict:
    """Collect-and-deliver for collection_v1.

    Robots claim the nearest unclaimed resource (light ones alone, heavy ones in pairs).
    A light resource: drive at it, grip when the pad touches, then tow it tail first to
    the depot (the grip is a hitch at the axle: the robot turns under it, the load trails).
    A heavy resource: both robots of the pair dock side by side on its depot side, facing
    it (a standby point, then straight in), grip, the first one holding until the second
    has hitched, then both tow it tail first, each turning under its own hitch to keep its
    tail on the depot. The env releases a resource as soon as its centre is in the depot.
    Travel bends away from robots and resources, and robots that carry nothing give
    carrying ones a wide berth; a robot that drives without getting anywhere backs off.
    """
    n = env.n_agents
    plan = _collection_plans.get(env)
    if plan is None or env.step_count == 0:
        plan = _collection_plans[env] = _CollectionPlan(n, env.positions)
    _claim_resources(env, plan)
    touching = env.pad_contacts()
    pos, headings, grip, heavy = env.positions, env.headings, env.grip, env.heavy
    counts = np.bincount(grip[grip >= 0], minlength=env.config.n_resources)
    actions = np.full(n, STOP, dtype=np.int64)
    travel = np.zeros(n, dtype=bool)  # steered with avoidance towards targets[i]
    aim = np.zeros(n, dtype=bool)  # turned to face targets[i] exactly (docking)
    ignore_claim = np.zeros(n, dtype=bool)
    reverse = np.zeros(n, dtype=bool)  # drive backwards (the tail faces the target)
    targets = pos.copy()
    tolerance = np.full(n, 0.3)
    for i in range(n):
        r, heading = plan.claim[i], headings[i]
        if r < 0:
            # Nothing to do: clear the depot, where the others bring their loads.
            out = pos[i] - env.depot
            spread = np.hypot(out[0], out[1])
            if spread < env.config.depot_radius + 1.5:
                # Leave by the point of a ring around the depot that is near, but away from
                # the loads coming in (leaving straight out can block a pair towing in).
                ring = env.depot + (env.config.depot_radius + 2.0) * _RING
                score = -0.5 * np.hypot(*(ring - pos[i]).T)
                loads = env.resource_positions[np.unique(grip[grip >= 0])]
                if len(loads):
                    score += np.minimum(np.hypot(*(ring[:, None] - loads[None]).transpose(2, 0, 1)).min(axis=1), 3.0)
                travel[i], targets[i] = True, ring[np.argmax(score)]
            continue
        centre, radius = env.resource_positions[r], env.resource_radii[r]
        to_depot = env.depot - centre
        u = to_depot / max(np.hypot(to_depot[0], to_depot[1]), 1e-6)
        if grip[i] == r:
            # Hitched: tow it tail first (a towed load trails stably; a pushed one swings
            # round the hitch), turning in place under the hitch to keep the tail on the depot.
            if heavy[r] and counts[r] < 2:
                continue  # hold on until the partner hitches too
            if heavy[r]:
                distance = float(np.hypot(to_depot[0], to_depot[1]))
                if distance < plan.tow_best.get(r, np.inf) - 0.3:
                    plan.tow_best[r], plan.tow_still[r] = distance, 0
                plan.tow_still[r] = plan.tow_still.get(r, 0) + 1
                if plan.tow_still[r] > 120:  # both ends (about 60 steps each): let go and dock again
                    actions[i] = RELEASE
                    if plan.tow_still[r] > 121:
                        plan.tow_best.pop(r), plan.tow_still.pop(r)
                    continue
            targets[i], reverse[i] = env.depot + (pos[i] - centre), True
            if heavy[r]:
                # Both robots of a pair pull the same way, along the resource's line to the
                # depot (aiming each at its own offset point makes them splay apart and stall
                # near the depot, where those points' directions diverge).
                targets[i] = pos[i] + u
                aim[i], tolerance[i] = True, 0.25  # no avoidance: the partner is alongside
            else:
                travel[i], tolerance[i] = True, 0.3
            continue
        if not heavy[r]:
            # Light: straight at it (its own resource does not repel), grip on touch.
            if touching[i, r]:
                actions[i] = GRIP
                continue
            travel[i], targets[i], ignore_claim[i] = True, centre, True
            tolerance[i] = 0.3 if np.hypot(*(centre - pos[i])) > radius + 0.8 else 0.2
            continue
        # Heavy: dock on the depot side, facing the resource, on this robot's side of the
        # axis to the depot (the hitch lets each robot turn on its own afterwards).
        back = -u
        perp = np.array([-u[1], u[0]])
        offset = PAIR_OFFSET * plan.side[i]
        surface = np.sqrt(radius**2 - offset**2)
        dock = centre + perp * offset + u * (surface + PAD_REACH)
        lane_dir = u
        facing = np.cos(heading) * back[0] + np.sin(heading) * back[1]
        if touching[i, r] and facing > 0.8:
            actions[i] = GRIP
            continue
        rel = pos[i] - dock
        lane_perp = np.array([-lane_dir[1], lane_dir[0]])
        along, across = rel @ lane_dir, rel @ lane_perp
        if -0.1 < along < 0.9 and abs(across) < 0.1 and facing > 0.97:
            # In the lane in front of its dock, facing it: drive straight in to the pad
            # contact (the second robot of a pair keeps the first one's heading exactly).
            goal = dock + back * 0.5
            aim[i], targets[i], tolerance[i] = True, goal, 0.04
            continue
        standby = dock + lane_dir * 0.6
        near_resource = np.hypot(*(pos[i] - centre)) < radius + PAD_REACH + 0.15
        if touching[i, r] or (near_resource and along < 0.15):
            actions[i] = BACKWARD  # too close, not lined up: back off first
            continue
        if np.hypot(*(standby - pos[i])) > 0.15:
            travel[i], targets[i] = True, standby
            tolerance[i] = 0.3 if np.hypot(*(standby - pos[i])) > 0.8 else 0.2
        else:
            aim[i], targets[i], tolerance[i] = True, pos[i] + back, 0.05
    if travel.any() or aim.any():
        direction = targets - pos
        if travel.any():
            direction = np.where(travel[:, None], _avoiding(env, plan, targets, ignore_claim), direction)
        direction = np.where(reverse[:, None], -direction, direction)
        error = _wrap(np.arctan2(direction[:, 1], direction[:, 0]) - headings)
        drive = np.where(reverse, BACKWARD, FORWARD)
        chosen = np.where(np.abs(error) > tolerance, np.where(error > 0, LEFT, RIGHT), drive)
        moving = travel | aim
        actions[moving] = chosen[moving]
    _unstick(env, plan, actions)
    live = env.live
    return {agent: int(actions[i]) for i, agent in enumerate(env.possible_agents) if live[i]}


def _unstick(env, plan: _CollectionPlan, actions: np.ndarray) -> None:
    """Stuck detector: a robot driving (not towing a heavy resource) that has not got 0.3 m
    from where it was `patience` steps ago, or turning in place (two robots side by side
    can jam each other's turn) that has not turned 0.2 rad in 20 steps, backs off the
    other way and turns a little."""
    grip = env.grip
    in_pair = (grip >= 0) & env.heavy[np.maximum(grip, 0)]
    driving = ((actions == FORWARD) | (actions == BACKWARD)) & ~in_pair
    moved = np.hypot(*(env.positions - plan.anchor).T) > 0.3
    idle = ~driving & (plan.escape == 0)
    reset = moved | idle
    plan.anchor[reset] = env.positions[reset]
    plan.still = np.where(reset, 0, plan.still + driving)
    turning = ((actions == LEFT) | (actions == RIGHT)) & (grip < 0) & (plan.escape == 0)
    turned = np.abs(_wrap(env.headings - plan.heading_anchor)) > 0.2
    plan.heading_anchor = np.where(turned | ~turning, env.headings, plan.heading_anchor)
    plan.turn_still = np.where(turned | ~turning, 0, plan.turn_still + 1)
    patience = np.where(grip >= 0, 40, 25)
    jammed = plan.turn_still > 20
    plan.turn_still[jammed] = 0
    stuck = ((plan.still > patience) | jammed) & (plan.escape == 0)
    plan.escape[stuck] = 10
    plan.escape_dir[stuck] = np.where(actions[stuck] == BACKWARD, -1.0, 1.0)  # a jammed turn backs off
    plan.still[stuck] = 0
    escaping = plan.escape > 0
    back = np.where(plan.escape_dir > 0, BACKWARD, FORWARD)
    turn = np.where(np.arange(len(actions)) % 2 == 0, LEFT, RIGHT)
    actions[escaping] = np.where(plan.escape[escaping] > 4, back[escaping], turn[escaping])
    plan.escape[escaping] -= 1
