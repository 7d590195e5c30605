"""Rule-based intention labels for the navigation and collection worlds.

Paper section 3.2.4 and Table 1. Pure numpy: no torch, no MuJoCo, no env
imports; the labellers read arrays and return intent indices.

Two APIs per world, which must agree on the same data (tests check it):

* batch: ``label_navigation(traj)`` / ``label_collection(traj)`` take whole
  trajectories shaped ``(T, n, ...)`` and return ``(T, n)`` int64 labels;
* online: ``NavigationLabeller`` / ``CollectionLabeller`` are called once per
  env step with ``(n, ...)`` arrays and return ``(n,)`` labels. They are
  vectorised over agents and keep only ring buffers of a few steps, since they
  run inside ``env.step``.

A label is an index into the world's intent tuple (``NAVIGATION_INTENTS``,
``COLLECTION_INTENTS``); ``NO_LABEL`` (-1) marks a robot that is not alive.

Navigation precedence (several rules can fire at once):

    Wait > Avoid > Replan > Navigate > fallback

Wait, Avoid and Navigate are mutually exclusive by construction (Wait needs a
stationary robot, Avoid and Navigate a moving one with cos <= / > 0.8), so the
order only decides Replan against Avoid (a sharp turn beside another robot is
taken as avoiding it: the neighbour explains the turn) and Replan against
Navigate (a robot that just turned back toward its goal has replanned, the
turn is the news). When no rule fires (a robot stationary for 1 to 3 steps,
or one moving off the shortest path with nobody within d_safe, e.g. around an
obstacle) the label is Navigate, the task's default intent: the robot is taken
to be still pursuing its goal. (Carrying the previous label instead was tried
and rejected: it stretches Wait and Replan, which name short events, over
steps where the robot no longer shows them.)

Collection precedence:

    Cooperate > Transport > Collect > Explore
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from iso_mj.intent.kernels import collection_labels_kernel, navigation_labels_kernel

NO_LABEL = -1
"""Label of a robot that is not alive at that step."""

NAVIGATION_INTENTS: tuple[str, ...] = ("Navigate", "Avoid", "Wait", "Replan")
NAVIGATE, AVOID, WAIT, REPLAN = range(4)  # kernels.navigation_labels_kernel writes these numbers

COLLECTION_INTENTS: tuple[str, ...] = ("Collect", "Transport", "Cooperate", "Explore")
COLLECT, TRANSPORT, COOPERATE, EXPLORE = range(4)  # kernels.collection_labels_kernel writes these numbers

# Below this a norm is treated as zero (direction undefined).
_TINY = 1e-9


# ---------------------------------------------------------------------------
# Parameters
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class NavigationParams:
    """Thresholds of the navigation rules; defaults are the paper's (3.2.4)."""

    cos_target: float = 0.8
    """Navigate when cos(velocity, goal - position) exceeds this; at or below it
    a moving robot deviates from the shortest path."""
    d_safe: float = 2.0
    """Avoid needs another alive robot closer than this (m)."""
    stop_speed: float = 0.1
    """Speed below this is stationary (m/s); above it the robot has a heading."""
    wait_steps: int = 3
    """Wait when stationary for more than this many consecutive steps."""
    replan_angle_deg: float = 90.0
    """Replan when the heading turns by more than this (degrees) ..."""
    horizon: int = 5
    """... within a span of this many steps (H = 5): the current heading is
    compared with the headings of the previous H - 1 steps."""

    def __post_init__(self) -> None:
        if self.horizon < 2:
            raise ValueError(f"horizon must be >= 2, got {self.horizon}")
        if self.wait_steps < 0:
            raise ValueError(f"wait_steps must be >= 0, got {self.wait_steps}")
        if not 0.0 < self.replan_angle_deg < 180.0:
            raise ValueError(f"replan_angle_deg must be in (0, 180), got {self.replan_angle_deg}")
        if self.d_safe <= 0 or self.stop_speed < 0:
            raise ValueError("d_safe must be > 0 and stop_speed >= 0")

    @property
    def cos_replan(self) -> float:
        """Cosine below which two headings differ by more than replan_angle_deg."""
        return float(np.cos(np.deg2rad(self.replan_angle_deg)))


@dataclass(frozen=True)
class CollectionParams:
    """Thresholds of the collection rules (Table 1: rules + proximity)."""

    cos_target: float = 0.8
    """A robot heads to a resource when cos(direction, resource - position)
    exceeds this (same threshold as navigation)."""
    d_coop: float = 3.0
    """Cooperate needs another robot with the same target closer than this (m)."""
    reach: float = 0.6
    """A robot this close to an undelivered resource is at it (gripping or
    about to): it targets that resource whatever its direction (m)."""
    move_speed: float = 0.1
    """Above this speed the direction is the velocity; below it the body
    heading (a wheeled robot turning in place still faces somewhere)."""

    def __post_init__(self) -> None:
        if self.d_coop <= 0 or self.reach < 0 or self.move_speed < 0:
            raise ValueError("d_coop must be > 0, reach and move_speed >= 0")


# ---------------------------------------------------------------------------
# Trajectories (batch inputs)
# ---------------------------------------------------------------------------


def _as_alive(alive: np.ndarray | None, shape: tuple[int, ...]) -> np.ndarray:
    if alive is None:
        return np.ones(shape, dtype=bool)
    alive = np.asarray(alive, dtype=bool)
    if alive.shape != shape:
        raise ValueError(f"alive has shape {alive.shape}, expected {shape}")
    return alive


@dataclass(frozen=True)
class NavigationTrajectory:
    """Whole navigation trajectories of n robots over T steps.

    pos, vel: (T, n, 2) positions (m) and velocities (m/s) in the plane.
    goal: (T, n, 2), or (n, 2) for goals fixed over the episode.
    alive: (T, n) bool, or None for all alive.
    """

    pos: np.ndarray
    vel: np.ndarray
    goal: np.ndarray
    alive: np.ndarray | None = None

    def __post_init__(self) -> None:
        pos = np.asarray(self.pos, dtype=float)
        if pos.ndim != 3 or pos.shape[-1] != 2:
            raise ValueError(f"pos must be (T, n, 2), got {pos.shape}")
        vel = np.asarray(self.vel, dtype=float)
        if vel.shape != pos.shape:
            raise ValueError(f"vel has shape {vel.shape}, expected {pos.shape}")
        goal = np.broadcast_to(np.asarray(self.goal, dtype=float), pos.shape)
        object.__setattr__(self, "pos", pos)
        object.__setattr__(self, "vel", vel)
        object.__setattr__(self, "goal", goal)
        object.__setattr__(self, "alive", _as_alive(self.alive, pos.shape[:2]))

    @property
    def n_steps(self) -> int:
        return self.pos.shape[0]

    @property
    def n_agents(self) -> int:
        return self.pos.shape[1]


@dataclass(frozen=True)
class CollectionTrajectory:
    """Whole collection trajectories of n robots and R resources over T steps.

    pos, vel: (T, n, 2) robot positions and velocities.
    heading: (T, n) body yaw (rad), or None (then a slow robot has no direction).
    grip: (T, n) int, index of the resource each robot grips, -1 for none.
    res_pos: (T, R, 2) resource positions (they move while carried), or (R, 2).
    delivered: (T, R) bool, resource already delivered.
    depot: (2,) depot position (used by the auto-check of Transport).
    alive: (T, n) bool, or None for all alive.
    """

    pos: np.ndarray
    vel: np.ndarray
    heading: np.ndarray | None
    grip: np.ndarray
    res_pos: np.ndarray
    delivered: np.ndarray
    depot: np.ndarray = field(default_factory=lambda: np.zeros(2))
    alive: np.ndarray | None = None

    def __post_init__(self) -> None:
        pos = np.asarray(self.pos, dtype=float)
        if pos.ndim != 3 or pos.shape[-1] != 2:
            raise ValueError(f"pos must be (T, n, 2), got {pos.shape}")
        T, n = pos.shape[:2]
        vel = np.asarray(self.vel, dtype=float)
        if vel.shape != pos.shape:
            raise ValueError(f"vel has shape {vel.shape}, expected {pos.shape}")
        heading = None if self.heading is None else np.asarray(self.heading, dtype=float)
        if heading is not None and heading.shape != (T, n):
            raise ValueError(f"heading has shape {heading.shape}, expected {(T, n)}")
        grip = np.asarray(self.grip, dtype=np.int64)
        if grip.shape != (T, n):
            raise ValueError(f"grip has shape {grip.shape}, expected {(T, n)}")
        delivered = np.asarray(self.delivered, dtype=bool)
        if delivered.ndim != 2 or delivered.shape[0] != T:
            raise ValueError(f"delivered must be (T, R), got {delivered.shape}")
        R = delivered.shape[1]
        res_pos = np.broadcast_to(np.asarray(self.res_pos, dtype=float), (T, R, 2))
        if grip.max(initial=-1) >= R:
            raise ValueError("grip holds a resource index >= R")
        object.__setattr__(self, "pos", pos)
        object.__setattr__(self, "vel", vel)
        object.__setattr__(self, "heading", heading)
        object.__setattr__(self, "grip", grip)
        object.__setattr__(self, "res_pos", res_pos)
        object.__setattr__(self, "delivered", delivered)
        object.__setattr__(self, "depot", np.asarray(self.depot, dtype=float).reshape(2))
        object.__setattr__(self, "alive", _as_alive(self.alive, (T, n)))

    @property
    def n_steps(self) -> int:
        return self.pos.shape[0]

    @property
    def n_agents(self) -> int:
        return self.pos.shape[1]


# ---------------------------------------------------------------------------
# Navigation: batch
# ---------------------------------------------------------------------------


def _run_length(flag: np.ndarray) -> np.ndarray:
    """Length of the run of True ending at each step, along axis 0 ((T, n) -> (T, n))."""
    c = np.cumsum(flag, axis=0)
    # Cumulative count at the last False step (0 before any): what to subtract.
    last_false = np.maximum.accumulate(np.where(flag, 0, c), axis=0)
    return c - last_false


def navigation_rule_masks(
    traj: NavigationTrajectory, params: NavigationParams = NavigationParams()
) -> dict[str, np.ndarray]:
    """Which rule fires where, before precedence: intent name -> (T, n) bool.

    Exposed so that tests and ``labels stats`` can see overlaps between rules.
    """
    p = params
    alive = traj.alive
    speed = np.linalg.norm(traj.vel, axis=-1)
    moving = alive & (speed >= p.stop_speed)
    unit = traj.vel / np.maximum(speed, _TINY)[..., None]
    to_goal = traj.goal - traj.pos
    cos = np.einsum("tnd,tnd->tn", unit, to_goal) / np.maximum(
        np.linalg.norm(to_goal, axis=-1), _TINY
    )

    # Wait: the run of stationary (alive, not moving) steps is longer than wait_steps.
    wait = _run_length(alive & ~moving) > p.wait_steps

    navigate = moving & (cos > p.cos_target)

    # Avoid: moving off the shortest path with another alive robot within d_safe.
    diff = traj.pos[:, :, None, :] - traj.pos[:, None, :, :]
    d2 = np.einsum("tijd,tijd->tij", diff, diff)
    n = traj.n_agents
    d2[:, np.arange(n), np.arange(n)] = np.inf
    near = ((d2 < p.d_safe**2) & alive[:, None, :]).any(axis=2)
    avoid = moving & (cos <= p.cos_target) & near

    # Replan: current heading vs each of the previous H - 1; the older heading
    # only counts if the robot was moving then and has been alive since (the
    # online labeller forgets its history when a robot dies).
    alive_run = _run_length(alive)
    replan = np.zeros_like(moving)
    for k in range(1, min(p.horizon, traj.n_steps)):
        dots = np.einsum("tnd,tnd->tn", unit[k:], unit[:-k])
        turned = (dots < p.cos_replan) & moving[k:] & moving[:-k] & (alive_run[k:] > k)
        replan[k:] |= turned
    return {"Navigate": navigate, "Avoid": avoid, "Wait": wait, "Replan": replan}


def label_navigation(
    traj: NavigationTrajectory, params: NavigationParams = NavigationParams()
) -> np.ndarray:
    """Batch navigation labels, (T, n) int64 indices into NAVIGATION_INTENTS.

    Precedence Wait > Avoid > Replan > Navigate; when no rule fires, Navigate
    (module docstring).
    """
    m = navigation_rule_masks(traj, params)
    # Navigate is also the fallback, so start from it and let the rules with
    # higher priority overwrite, lowest first.
    label = np.full((traj.n_steps, traj.n_agents), NAVIGATE, dtype=np.int64)
    label[m["Replan"]] = REPLAN
    label[m["Avoid"]] = AVOID
    label[m["Wait"]] = WAIT
    label[~traj.alive] = NO_LABEL
    return label


# ---------------------------------------------------------------------------
# Navigation: online
# ---------------------------------------------------------------------------


class NavigationLabeller:
    """Online navigation labeller: one ``step`` per env step, all agents at once.

    Keeps a ring buffer of the last H - 1 unit headings and a stationary-step
    counter per robot. Equal to ``label_navigation`` on the same data. The step is
    one compiled loop over robots (``kernels.navigation_labels_kernel``), since it
    runs inside ``env.step``: a few microseconds instead of a few dozen numpy calls.
    """

    def __init__(self, n_agents: int, params: NavigationParams = NavigationParams()) -> None:
        if n_agents < 1:
            raise ValueError(f"n_agents must be >= 1, got {n_agents}")
        self.n_agents = n_agents
        self.params = params
        self._head = np.zeros((params.horizon - 1, n_agents, 2))
        self._head_ok = np.zeros((params.horizon - 1, n_agents), dtype=bool)
        self._still = np.zeros(n_agents, dtype=np.int64)
        self._ptr = 0
        self._all_alive = np.ones(n_agents, dtype=bool)
        self._constants = (params.stop_speed, params.cos_target, params.cos_replan, params.d_safe,
                           params.wait_steps, _TINY)

    def reset(self) -> None:
        """Forget all history (call at env.reset)."""
        self._head_ok[:] = False
        self._still[:] = 0
        self._ptr = 0

    def step(
        self,
        pos: np.ndarray,
        vel: np.ndarray,
        goal: np.ndarray,
        alive: np.ndarray | None = None,
    ) -> np.ndarray:
        """Labels of this step.

        pos, vel, goal: (n, 2); alive: (n,) bool or None (all alive).
        Returns (n,) int64 indices into NAVIGATION_INTENTS, NO_LABEL if dead.
        """
        n = self.n_agents
        arrays = [np.asarray(a, dtype=np.float64) for a in (pos, vel, goal)]
        for a in arrays:
            if a.shape != (n, 2):
                raise ValueError(f"expected an ({n}, 2) array, got shape {a.shape}")
        alive = self._all_alive if alive is None else np.asarray(alive, dtype=bool)
        label = np.empty(n, dtype=np.int64)
        self._ptr = navigation_labels_kernel(
            *arrays, alive, self._head, self._head_ok, self._still, self._ptr, *self._constants, label
        )
        return label


# ---------------------------------------------------------------------------
# Collection
# ---------------------------------------------------------------------------


def _collection_core(
    pos: np.ndarray,
    vel: np.ndarray,
    heading: np.ndarray | None,
    grip: np.ndarray,
    res_pos: np.ndarray,
    delivered: np.ndarray,
    alive: np.ndarray,
    p: CollectionParams,
) -> tuple[np.ndarray, np.ndarray]:
    """Labels and targets for any leading shape L: pos (*L, n, 2) ... -> (*L, n).

    Stateless, so one compiled loop (``kernels.collection_labels_kernel``, over the L
    instants flattened) serves both the batch and online APIs. A robot's direction is its
    unit velocity when faster than move_speed, else its body heading (none without one);
    its target is the resource it carries, else the nearest undelivered one it heads to or
    is within reach of.
    """
    lead, n = grip.shape[:-1], grip.shape[-1]
    R = delivered.shape[-1]
    flat = int(np.prod(lead, dtype=np.int64))

    def rows(a: np.ndarray, tail: tuple[int, ...], dtype) -> np.ndarray:
        return np.ascontiguousarray(np.broadcast_to(np.asarray(a, dtype=dtype), (*lead, *tail))).reshape(flat, *tail)

    has_heading = heading is not None
    label = np.empty((flat, n), dtype=np.int64)
    target = np.empty((flat, n), dtype=np.int64)
    collection_labels_kernel(
        rows(pos, (n, 2), np.float64), rows(vel, (n, 2), np.float64),
        rows(heading, (n,), np.float64) if has_heading else np.zeros((flat, n)), has_heading,
        rows(grip, (n,), np.int64), rows(res_pos, (R, 2), np.float64), rows(delivered, (R,), bool),
        rows(alive, (n,), bool), p.move_speed, p.cos_target, p.reach, p.d_coop, _TINY, label, target,
    )
    return label.reshape(*lead, n), target.reshape(*lead, n)


def label_collection(
    traj: CollectionTrajectory, params: CollectionParams = CollectionParams()
) -> np.ndarray:
    """Batch collection labels, (T, n) int64 indices into COLLECTION_INTENTS.

    Rules, in precedence order:

    * Cooperate: another alive robot within d_coop has the same target (both
      carry resource r, or one carries r and the other heads to it, or both
      head to it);
    * Transport: carrying an undelivered resource (the direction is not
      required: a carrying robot turning to face the depot is transporting);
    * Collect: heading (cos > 0.8) to an undelivered resource, or within
      ``reach`` of one (gripping it). Undelivered resources carried by others
      count, so that a robot coming to help carry is Collect, then Cooperate;
    * Explore: otherwise.
    """
    label, _ = _collection_core(
        traj.pos, traj.vel, traj.heading, traj.grip, traj.res_pos, traj.delivered,
        traj.alive, params,
    )
    return label


def collection_targets(
    traj: CollectionTrajectory, params: CollectionParams = CollectionParams()
) -> np.ndarray:
    """Resource each robot carries or heads to, (T, n) int64, -1 for none."""
    _, target = _collection_core(
        traj.pos, traj.vel, traj.heading, traj.grip, traj.res_pos, traj.delivered,
        traj.alive, params,
    )
    return target


class CollectionLabeller:
    """Online collection labeller. Stateless rules; the class gives the envs the
    same reset/step shape as the other worlds. Equal to ``label_collection``."""

    def __init__(self, n_agents: int, params: CollectionParams = CollectionParams()) -> None:
        if n_agents < 1:
            raise ValueError(f"n_agents must be >= 1, got {n_agents}")
        self.n_agents = n_agents
        self.params = params
        self._all_alive = np.ones(n_agents, dtype=bool)
        self._no_heading = np.zeros((1, n_agents))
        self._label = np.empty((1, n_agents), dtype=np.int64)
        self._target = np.empty((1, n_agents), dtype=np.int64)

    def reset(self) -> None:
        """Nothing to forget; kept for a uniform labeller interface."""

    def step(
        self,
        pos: np.ndarray,
        vel: np.ndarray,
        heading: np.ndarray | None,
        grip: np.ndarray,
        res_pos: np.ndarray,
        delivered: np.ndarray,
        alive: np.ndarray | None = None,
    ) -> np.ndarray:
        """Labels of this step.

        pos, vel: (n, 2); heading: (n,) yaw or None; grip: (n,) int (-1 none);
        res_pos: (R, 2); delivered: (R,) bool; alive: (n,) bool or None.
        Returns (n,) int64 indices into COLLECTION_INTENTS, NO_LABEL if dead.
        """
        n, p = self.n_agents, self.params
        # The kernel straight on (1, ...) views: the generic reshaping of _collection_core
        # costs more than the rules themselves at one instant.
        res = np.asarray(res_pos, dtype=np.float64)
        collection_labels_kernel(
            np.asarray(pos, dtype=np.float64).reshape(1, n, 2), np.asarray(vel, dtype=np.float64).reshape(1, n, 2),
            self._no_heading if heading is None else np.asarray(heading, dtype=np.float64).reshape(1, n),
            heading is not None, np.asarray(grip, dtype=np.int64).reshape(1, n), res.reshape(1, -1, 2),
            np.asarray(delivered, dtype=bool).reshape(1, -1),
            (self._all_alive if alive is None else np.asarray(alive, dtype=bool)).reshape(1, n),
            p.move_speed, p.cos_target, p.reach, p.d_coop, _TINY, self._label, self._target,
        )
        return self._label[0].copy()
