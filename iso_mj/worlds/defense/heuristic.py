"""The scripted defense policy: assignment pursuit with a base guard."""

from __future__ import annotations

import numpy as np

from iso_mj.envs.base import MujocoParallelEnv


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
