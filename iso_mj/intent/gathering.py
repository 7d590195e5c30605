"""Data-gathering policy mixes: labelled data sets in which every intention occurs.

A clean heuristic rarely waits, yields or turns back, and a noisy one (each action
random with some probability) turns back often but almost never stands still for
more than three steps: navigation data from ``noisy:0.3`` is Navigate 60%, Avoid 6%,
Wait 0%, Replan 34%, against the paper's Table 2 (42 / 28 / 18 / 12).  A *mix* lays
scripted behaviours over a base policy, robot by robot, each a short episode of its
own that the world's labelling rules (``iso_mj.intent.rules``, ``iso_mj.intent.dtw``)
name as one intention:

navigation (``NavigationMix``; rules: Navigate, Avoid, Wait, Replan)
    wait     stand still (action 0) for ``wait_steps`` steps: Wait from the fourth
             still step on (the rule's "stationary for more than 3 steps");
    yield    with another robot in play within ``yield_radius``: step sideways, across
             the goal direction and away from that robot, for ``yield_steps``: moving
             off the shortest path beside a robot is Avoid;
    seek     head for the nearest robot in play until within ``yield_radius``, then
             yield: the worlds are large (20 m, 4 robots), so encounters, and Avoid,
             are rare unless robots go and meet;
    detour   turn back (the move most opposed to the current velocity) or sideways for
             ``detour_steps``, then resume: both turns are Replan (> 90 degrees within
             5 steps);
    go       the base policy's action (Navigate while it heads for the goal).

defense (``DefenseMix``; DTW nearest-centroid labels: Intercept, Patrol, Support, Retreat, Hold)
    hold     go to a post ``hold_radius`` from the base and stay there at rest (Hold);
    support  trail ``support_gap`` behind the team-mate that is nearer to this defender's
             nearest intruder and chases it (the labeller's support flag: Support);
    retreat  full force away from the nearest intruder (Retreat; off by default: the
             heuristic's chases already give Retreat windows at about 20%);
    go       the heuristic's force command (Intercept, Patrol).
    The labels come from the fitted centroids (``assets/labellers/defense_v0.npz``), of
    which two are Support: a window with the support flag set but other distances than
    theirs is named otherwise, which is why Support stays below 10% (about 6%).

Each step a robot in ``go`` starts one of the behaviours with the probabilities of the
mix; a started behaviour runs its drawn number of steps.  The base policy is the
world's heuristic (``mix``) or a trained checkpoint (``mix:PATH``): then the base
actions come from the checkpoint on the rollout's observation arrays, and the
behaviours are computed from the same arrays (own velocity, goal offset, neighbour
offsets of the observation layout), so a mix over a checkpoint is a batch policy of
``iso_mj.rollout``. The mixes here work on plain arrays; a world binds its mix to its env
in its folder (``iso_mj/worlds/<world>/mix.py``, the spec's ``mix``), and ``iso-mj``'s
``mix[:PATH]`` policy reaches it through the registry (``iso_mj.experiment.policies``).

Randomness: one ``np.random.Generator`` per world and episode, drawn at the episode's
first step from the first robot's action space (seeded by the rollout layer), so a
seeded episode is reproducible whatever ran before it.

The probabilities are ours, tuned so that every intention has a share of at least 10%
(``tools/gain_accuracy.sh`` records the label distribution beside Table 2).
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from iso_mj.rollout import BatchPolicy

__all__ = ["CheckpointMix", "DefenseMix", "DefenseMixParams", "NavigationMix", "NavigationMixParams", "ScriptedMix"]

# Modes of a robot in a mix (navigation).
GO, WAIT, YIELD, SEEK, DETOUR = range(5)
MODE_NAMES = ("go", "wait", "yield", "seek", "detour")


def _episode_rng(env) -> np.random.Generator:
    """A generator for one episode, seeded from the first robot's (seeded) action space."""
    space = env.action_space(env.possible_agents[0])
    return np.random.default_rng(int(space.np_random.integers(2**63 - 1)))


def _best_move(direction: np.ndarray, moves: np.ndarray) -> np.ndarray:
    """Index (n,) of the discrete move (rows 1.. of `moves`) best aligned with each direction."""
    return 1 + np.argmax(direction @ moves[1:].T, axis=1)


# --------------------------------------------------------------------------- navigation


@dataclass(frozen=True)
class NavigationMixParams:
    """Probabilities (per step, for a robot in ``go``) and durations (steps, low..high inclusive)."""

    p_wait: float = 0.05
    wait_steps: tuple[int, int] = (8, 20)
    p_yield: float = 0.2
    """Chance per step of yielding while another robot in play is within yield_radius."""
    yield_radius: float = 1.9
    yield_steps: tuple[int, int] = (4, 10)
    yield_keep: float = 1.2
    """While yielding, a robot steps round the other one, about this far from it (m)."""
    p_seek: float = 0.035
    seek_steps: tuple[int, int] = (10, 40)
    p_detour: float = 0.07
    detour_steps: tuple[int, int] = (3, 8)
    epsilon: float = 0.0
    """Each action replaced by a uniform one with this probability."""


class _NavState:
    def __init__(self, n: int, rng: np.random.Generator):
        self.rng = rng
        self.mode = np.full(n, GO, dtype=np.int64)
        self.left = np.zeros(n, dtype=np.int64)
        self.move = np.zeros(n, dtype=np.int64)
        self.side = np.ones(n)


class NavigationMix:
    """The navigation mix of the module docstring, on plain arrays.

    ``actions(state, base, vel, to_goal, rel, live)``: base (n,) actions of the base
    policy; vel, to_goal (n, 2); rel (n, n, 2) positions of the others relative to each
    robot (rel[i, j] = p_j - p_i); live (n,) bool.  Returns (n,) actions.
    `moves`: the world's (A, 2) velocity direction of each discrete action (0 = stay).
    """

    def __init__(self, params: NavigationMixParams = NavigationMixParams(), *, moves: np.ndarray):
        self.params = params
        self.moves = np.asarray(moves, dtype=np.float64)

    def new_state(self, n: int, rng: np.random.Generator) -> _NavState:
        return _NavState(n, rng)

    def env_actions(self, st: _NavState, base: dict, env) -> dict:
        """`actions` on the env's arrays (positions, velocities, goals): the base policy's
        action dict in, the mixed one out."""
        agents, live = env.possible_agents, env.live
        b = np.zeros(len(agents), dtype=np.int64)
        for i, a in enumerate(agents):
            if a in base:
                b[i] = int(base[a])
        rel = env.positions[None, :, :] - env.positions[:, None, :]
        act = self.actions(st, b, env.velocities, env.goals - env.positions, rel, live)
        return {a: int(act[i]) for i, a in enumerate(agents) if live[i]}

    def actions(self, st: _NavState, base: np.ndarray, vel: np.ndarray, to_goal: np.ndarray,
                rel: np.ndarray, live: np.ndarray) -> np.ndarray:
        p, rng, moves = self.params, st.rng, self.moves
        n = len(base)
        dist = np.hypot(rel[..., 0], rel[..., 1])
        others = live[None, :] & ~np.eye(n, dtype=bool)
        dist = np.where(others, dist, np.inf)
        nearest = np.argmin(dist, axis=1)
        near_d = dist[np.arange(n), nearest]
        near = near_d < p.yield_radius
        u = rng.random((n, 4))
        out = base.astype(np.int64).copy()

        def start(i: int, mode: int, span: tuple[int, int]) -> None:
            st.mode[i], st.left[i] = mode, int(rng.integers(span[0], span[1] + 1))

        for i in np.flatnonzero(live):
            if st.mode[i] == SEEK and near[i]:
                st.left[i] = 0  # met someone: yield to it
            if st.left[i] <= 0:
                st.mode[i] = GO
            if st.mode[i] == GO:
                if near[i] and u[i, 0] < p.p_yield:
                    start(i, YIELD, p.yield_steps)
                    st.side[i] = rng.choice([-1.0, 1.0])
                elif u[i, 1] < p.p_wait:
                    start(i, WAIT, p.wait_steps)
                elif u[i, 2] < p.p_seek and np.isfinite(near_d[i]):
                    start(i, SEEK, p.seek_steps)
                elif u[i, 3] < p.p_detour:
                    start(i, DETOUR, p.detour_steps)
                    speed = np.hypot(*vel[i])
                    heading = vel[i] / speed if speed > 0.1 else to_goal[i] / max(np.hypot(*to_goal[i]), 1e-9)
                    if rng.random() < 0.5:
                        st.move[i] = _best_move(-heading[None], moves)[0]  # back
                    else:
                        side = np.array([-heading[1], heading[0]]) * rng.choice([-1.0, 1.0])
                        st.move[i] = _best_move(side[None], moves)[0]  # sideways
            mode = st.mode[i]
            if mode == WAIT:
                out[i] = 0
            elif mode == YIELD:
                # Step round the other robot (its tangent), held at about yield_keep from it.
                r = rel[i, nearest[i]]
                d = max(float(np.hypot(*r)), 1e-9)
                radial = r / d
                tangent = np.array([-radial[1], radial[0]]) * st.side[i]
                out[i] = _best_move((tangent + (d - p.yield_keep) * radial)[None], moves)[0]
            elif mode == DETOUR:
                out[i] = st.move[i]
            elif mode == SEEK:
                out[i] = _best_move(rel[i, nearest[i]][None], moves)[0]
            if mode != GO:
                st.left[i] -= 1
            if p.epsilon and rng.random() < p.epsilon:
                out[i] = int(rng.integers(len(moves)))
        return out


# --------------------------------------------------------------------------- defense

HOLD, SUPPORT, RETREAT = 5, 6, 7


@dataclass(frozen=True)
class DefenseMixParams:
    """Per-step chances (for a defender in ``go``) and durations of the defense behaviours.

    Durations are at least the labeller's 20-step window, so that a window sees one
    behaviour: hold (a post ``hold_radius`` from the base, at rest: Hold), support (trail
    ``support_gap`` behind the team-mate nearest to this defender's nearest intruder, on
    the line from the intruder: the Support flag), retreat (full force away from the
    nearest intruder: Retreat)."""

    p_hold: float = 0.06
    hold_steps: tuple[int, int] = (30, 80)
    hold_radius: float = 2.5
    p_support: float = 0.3
    support_steps: tuple[int, int] = (30, 70)
    support_gap: float = 1.0
    support_reach: float = 6.0
    """Support starts only with such a team-mate within this distance (m)."""
    p_retreat: float = 0.0
    retreat_steps: tuple[int, int] = (15, 30)
    gain: float = 2.0
    """Velocity tracking gain of the commands (as the heuristic's)."""


class DefenseMix:
    """The defense mix on the env's arrays: ``actions(state, base, env)`` with base (n, 2)."""

    def __init__(self, params: DefenseMixParams = DefenseMixParams()):
        self.params = params

    def new_state(self, n: int, rng: np.random.Generator) -> _NavState:
        return _NavState(n, rng)

    def env_actions(self, st: _NavState, base: dict, env) -> dict:
        """`actions` with the base policy's action dict in and the mixed one out."""
        agents, live = env.possible_agents, env.live
        b = np.zeros((len(agents), 2))
        for i, a in enumerate(agents):
            if a in base:
                b[i] = base[a]
        act = self.actions(st, b, env)
        return {a: act[i] for i, a in enumerate(agents) if live[i]}

    def _lead(self, i: int, pos: np.ndarray, q: np.ndarray, reach: float | None = None) -> int:
        """The team-mate nearest to defender i's nearest intruder, if it is nearer to it
        than i and within `reach` (default support_reach) of i; else -1."""
        reach = self.params.support_reach if reach is None else reach
        k = np.argmin(np.hypot(*(q - pos[i]).T))
        d_to_q = np.hypot(*(q[k] - pos).T)
        mine = d_to_q[i]
        d_to_q[i] = np.inf
        j = int(np.argmin(d_to_q))
        if not np.isfinite(d_to_q[j]) or (reach is not np.inf and (d_to_q[j] >= mine or np.hypot(*(pos[j] - pos[i])) > reach)):
            return -1
        return j

    def actions(self, st: _NavState, base: np.ndarray, env) -> np.ndarray:
        p, rng = self.params, st.rng
        pos, vel, vmax = env.positions, env.velocities, env.config.max_speed
        n = len(pos)
        out = base.astype(np.float64).copy()
        active = np.flatnonzero(env.active)
        q = env.intruder_positions[active] if len(active) else np.zeros((0, 2))
        u = rng.random((n, 3))

        def start(i: int, mode: int, span: tuple[int, int]) -> None:
            st.mode[i], st.left[i] = mode, int(rng.integers(span[0], span[1] + 1))
            angle = np.arctan2(pos[i, 1], pos[i, 0]) + rng.normal(0, 0.5)
            st.side[i] = angle  # hold: the post's angle

        def track(i: int, desired: np.ndarray) -> np.ndarray:
            c = (desired + p.gain * (desired - vel[i])) / vmax
            return c / max(np.hypot(*c), 1.0)

        for i in np.flatnonzero(env.live):
            if st.left[i] <= 0:
                st.mode[i] = GO
            if st.mode[i] == GO:
                if u[i, 0] < p.p_hold:
                    start(i, HOLD, p.hold_steps)
                elif u[i, 1] < p.p_support and len(q) and self._lead(i, pos, q) >= 0:
                    start(i, SUPPORT, p.support_steps)
                elif u[i, 2] < p.p_retreat and len(q):
                    start(i, RETREAT, p.retreat_steps)
            mode = st.mode[i]
            if mode != GO and mode != HOLD and not len(q):
                mode = st.mode[i] = GO  # nobody left to support against or flee from
            if mode == HOLD:
                post = p.hold_radius * np.array([np.cos(st.side[i]), np.sin(st.side[i])])
                to = post - pos[i]
                out[i] = track(i, to / max(np.hypot(*to), 1e-9) * vmax * min(np.hypot(*to), 1.0))
            elif mode == SUPPORT:
                j = self._lead(i, pos, q, reach=np.inf)
                k = np.argmin(np.hypot(*(q - pos[i]).T))
                away = pos[j] - q[k]
                spot = pos[j] + away / max(np.hypot(*away), 1e-9) * p.support_gap
                to = spot - pos[i]
                out[i] = track(i, vel[j] + to * 2.0)
            elif mode == RETREAT:
                k = np.argmin(np.hypot(*(q - pos[i]).T))
                away = pos[i] - q[k]
                out[i] = away / max(np.hypot(*away), 1e-9)
            if mode != GO:
                st.left[i] -= 1
        return out.astype(np.float32)


# --------------------------------------------------------------------------- policies


class ScriptedMix:
    """A mix laid over a scripted base policy, as a scripted policy ``policy(env) -> dict``;
    the mix's ``env_actions(state, base_actions, env)`` reads what it needs from the env."""

    def __init__(self, mix: Any, base: Callable[[Any], dict]):
        self.mix, self.base = mix, base
        self._states: "weakref.WeakKeyDictionary[Any, Any]" = weakref.WeakKeyDictionary()

    def __call__(self, env) -> dict:
        state = self._states.get(env)
        if state is None or env.step_count == 0:
            state = self._states[env] = self.mix.new_state(env.n_agents, _episode_rng(env))
        return self.mix.env_actions(state, self.base(env), env)


class CheckpointMix(BatchPolicy):
    """A mix over a trained checkpoint, as a batch policy of ``iso_mj.rollout``: the
    checkpoint acts on the (K, N, d) observations, and the behaviours are computed from
    the same arrays: ``features(o)`` turns one world's (n, d) observations into the mix's
    (vel, to_goal, rel) (the world's binding knows its observation layout). Each new
    episode of a world draws its generator from one generator seeded with `seed`, in the
    order the episodes start."""

    def __init__(self, mix: Any, inner, features: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]],
                 seed: int = 0):
        self.mix, self.inner, self.features = mix, inner, features
        self.rng = np.random.default_rng(seed)
        self.states: list = []
        self.intent_probs = None

    def start(self, num_worlds: int) -> None:
        self.inner.start(num_worlds)
        self.states = [None] * num_worlds

    def reset(self, rows: np.ndarray) -> None:
        self.inner.reset(rows)
        for k in np.flatnonzero(rows):
            self.states[k] = None

    def act(self, obs: np.ndarray, masks: np.ndarray, state: np.ndarray | None = None) -> np.ndarray:
        if len(self.states) != len(obs):
            self.start(len(obs))
        actions = np.asarray(self.inner.act(obs, masks, state)).astype(np.int64).copy()
        self.intent_probs = getattr(self.inner, "intent_probs", None)
        for k in range(len(obs)):
            n = obs.shape[1]
            if self.states[k] is None:
                self.states[k] = self.mix.new_state(n, np.random.default_rng(int(self.rng.integers(2**63 - 1))))
            vel, to_goal, rel = self.features(obs[k].reshape(n, -1))
            actions[k] = self.mix.actions(self.states[k], actions[k], vel, to_goal, rel, masks[k].astype(bool))
        return actions

