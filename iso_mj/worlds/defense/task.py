"""defense_v0: point-mass defenders intercept scripted intruders before they reach the base.

| | |
|---|---|
| Id | `defense_v0` (`make_env("defense", ...)`) |
| Agents | `robot_0` ... `robot_{n-1}` (defenders), n >= 1 (the paper uses 8, 10, 12, 15) |
| Arena | `arena_size` square (25 m), four walls; the base zone (radius `base_radius`, 1.5 m) and the area-control ring (`ring_radius`, 6 m) at the centre, both visual markers only (mocap bodies `base_0`, `ring_0` without contacts) |
| Defenders | `agents/point_mass_force.xml`: sphere r = 0.25 m, 1 kg, two slide joints, a force (motor) actuator per axis of `max_force` (10 N) per unit command, linear joint damping `max_force / max_speed` (time constant 0.25 s). They start at rest, uniform within `spawn_radius` (5 m) of the base centre, outside the base |
| Intruders | `n_intruders` (5) bodies `intruder_0` ... from `agents/intruder.xml` (the same point mass, `intruder_force` 6 N, top speed `intruder_speed` 1.5 m/s), spawned at rest 0.5 m inside the walls, uniform along the edge, 1 m apart. Scripted, vectorised over intruders, one force command per env step: unit(to base) + w (away + side), normalised to full force, w = `dodge_gain` * max(0, 1 - d / `dodge_radius`), d the distance to the nearest defender, `away` the unit vector from it, `side` its perpendicular on the base's side (an intruder slides around a defender rather than backing off). Their actuators are in the same ctrl array as the defenders' |
| Actions | `Box(-1, 1, (2,), float32)` per defender: a force command, one thruster per axis, force = `max_force` * action along x and along y (N). A unit-length command settles at `max_speed` (2.5 m/s) in its direction; (1, 1) at sqrt(2) times that. `step()` takes one for each robot in `agents`; one for a robot that has left play is ignored, as in PettingZoo's own parallel envs (`iso_mj.envs.base`) |
| Physics | timestep 0.01 s, `frame_skip` 10: one env step is 0.1 s |
| Interception | a MuJoCo contact between a defender geom and an intruder geom, read from `data.contact` after the step (intruder geoms have margin = gap = `capture_margin`, 5 cm: the contact is listed from 5 cm, forces start at touch). The intruder is then out of play: parked at rest on its own spot of a row far outside the walls (x = 10 size + j, y = 10 size, 1 m apart), where it touches nothing, with a zero command; no body is removed and nothing recompiles |
| Observation | `Box(-2, 2, (8 + 5 (K + M),))`, float32, clipped, in blocks: own position / (size/2) (2), own velocity / max_speed (2); the base as a body at rest: (base - position) / (size/2) (2), -velocity / max_speed (2); K = `n_intruders_observed` (>= 1) slots for the nearest intruders in play (nearest first), then M = `n_neighbours` slots for the nearest other defenders (nearest first), 4 values each: relative position / size (2), relative velocity / (max_speed + intruder_speed) for intruders or / (2 max_speed) for defenders (2); then the K + M present flags (1 for a filled slot). Empty slots are zeros. The dimension does not depend on n |
| State | `Box(-2, 2, (8n + 4m,))` (the paper's R^(8n+4m)), clipped: per defender position / (size/2) (2), velocity / max_speed (2), last force command (2), distance to base / (size/2) (1), distance to the nearest intruder in play / size (1, 2 when none); per intruder position / (size/2) (2), velocity / intruder_speed (2): a parked intruder reads (2, 2, 0, 0) |
| Rewards | per defender, each step: area control, `reward_area` (+0.01) while no intruder in play is inside the ring, else `reward_ring` (-0.05) per intruder in play inside it; `reward_interception` (+8) per intruder it touches at that intruder's interception; `reward_support` (+3) per intercepted intruder it is within `support_radius` (3 m) of, or touches, when two or more defenders are (the one touching included); `reward_breach` (-10) to all on a breach |
| Termination | a breach (an intruder in play with its centre within `base_radius` of the base centre) fails the episode: it ends for everyone. Defenders never leave play on their own |
| Truncation | after `max_steps` (300) env steps |
| Success | every intruder intercepted with no breach (the episode ends then) |
| Infos | per defender: `position`, `velocity` (2,), `base_distance`, `nearest_intruder` (relative position (2,), zeros when none), `nearest_intruder_velocity` (relative, (2,)), `nearest_intruder_distance` (inf when none), `nearest_distance` (to the nearest other defender, inf when alone), `interceptions` (intruders it touched at their interception this step), `intruders_left` |
| Intents | Intercept, Patrol, Support, Retreat, Hold: labelled from Tw = 20 step windows (DTW + Ward clustering, `iso_mj.intent.dtw`) over `positions`, `velocities`, `intruder_positions`, `active`; applied online (nearest centroid of the fitted labeller `assets/labellers/defense_v0.npz`) into `infos[agent]["intent"]` |
| Events | `interceptions`, `joint_interceptions` (two or more defenders engaged), `breaches`, per episode |
| Reward terms | `reward_term_names` = area (area control: `reward_area`, or `reward_ring` per intruder in the ring), interception, support, breach: `env.reward_terms` has the team's sum of each for the last step (they add up to the team's reward), `env.reward_terms_per_robot()` the (n,) arrays, `env.episode_stats` the team's `return_<term>` |

Bump the version when rewards, observations or dynamics change: results depend on it.

Inside, planar positions and velocities are complex numbers x + iy read as views of
qpos and qvel: a 2-D vector operation is one numpy call and a norm is `abs`. Every step
reads one (N, 2) array of (position, velocity) for the N = n + m + 1 bodies (defenders,
intruders, and the base as a body at rest at the origin), one (n, N) matrix of relative
positions and distances from each defender, and one compiled pick of the bodies each
defender observes (kernels.py: itself, the base, its nearest intruders in play and other
defenders; ties to the lower index) that serves the observations, the infos and the state.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import mujoco
import numpy as np

from iso_mj.config import DefenseConfig
from iso_mj.envs.base import MujocoParallelEnv, StepOutcome
from iso_mj.intent.dtw import DEFENSE_INTENTS, DefenseClusterLabeller, DefenseOnlineLabeller
from iso_mj.resources import asset_path
from iso_mj.sim import PlacementError, World, sample_separated
from iso_mj.worlds.kernels import observed_bodies
from iso_mj.worlds.defense.physics import BODY_RADIUS, DefensePhysics
from iso_mj.worlds.layout import Block
from iso_mj.worlds.layout import ObservationLayout as Columns
from iso_mj.worlds.rewards import NamedRewards

OBS_CLIP = 2.0
LABELLER_FILE = "labellers/defense_v0.npz"


class ObservationLayout:
    """The defense observation's column blocks (the spec table's order) and their scales,
    and which of its slots can be filled (the bodies in them: kernels.observed_bodies)."""

    def __init__(self, cfg: DefenseConfig):
        K, M = cfg.n_intruders_observed, cfg.n_neighbours
        n, m = cfg.n_agents, cfg.n_intruders
        k_i, k_d = min(K, m), min(M, n - 1)  # slots that can ever be filled
        S = K + M
        self.slots = S
        half, size, vmax = cfg.arena_size / 2.0, cfg.arena_size, cfg.max_speed
        intruder_v, defender_v = 1.0 / (vmax + cfg.intruder_speed), 1.0 / (2.0 * vmax)
        columns = Columns(
            [
                Block("position", 2, 1.0 / half),
                Block("velocity", 2, 1.0 / vmax),
                Block("base_position", 2, 1.0 / half),
                Block("base_velocity", 2, 1.0 / vmax),
                Block("slots", 4 * S, np.tile([1.0 / size] * 2 + [intruder_v] * 2, K).tolist()
                      + np.tile([1.0 / size] * 2 + [defender_v] * 2, M).tolist()),
                Block("flags", S),
            ]
        )
        self.dim, self.scale = columns.dim, columns.scale
        self.slot_block, self.flag_block = columns["slots"], columns["flags"]
        self.filled = np.concatenate([np.arange(k_i), K + np.arange(k_d)]).astype(np.int64)
        self.all_filled = len(self.filled) == S
        self.flag_columns = self.flag_block if self.all_filled else self.flag_block.start + self.filled
        # flags[left]: present flags of the filled slots while `left` intruders are in play
        # (the order puts those first, so intruder slot j is filled iff j < left).
        flags = np.ones((m + 1, k_i + k_d))
        flags[:, :k_i] = np.arange(k_i)[None, :] < np.arange(m + 1)[:, None]
        self.flags = flags


class DefenseEnv(NamedRewards, MujocoParallelEnv[DefenseConfig]):
    """See the module docstring for the spec."""

    world_name = "defense"
    version = 0
    intents = DEFENSE_INTENTS
    reward_term_names = ("area", "interception", "support", "breach")

    # ------------------------------------------------------------------ build

    def _build_world(self) -> World:
        cfg = self.config
        n, m = cfg.n_agents, cfg.n_intruders
        self.physics = physics = DefensePhysics(cfg)
        self.intruder_names = physics.intruder_names
        self._qpos_z, self._qvel_z = physics.qpos_z, physics.qvel_z
        # The DTW + Ward labeller fitted by tools/fit_defense_labeller.py, applied online to
        # each defender's last Tw steps by nearest centroid.
        self._labeller = (
            DefenseOnlineLabeller(DefenseClusterLabeller.load(asset_path(LABELLER_FILE)), n) if cfg.intent_labels else None
        )

        size = cfg.arena_size
        self.parking = (10.0 * size + np.arange(m, dtype=np.float64)) + 1j * (10.0 * size)
        self._layout = ObservationLayout(cfg)
        self._bodies = n + m + 1  # the base is the last body
        self._arange_n = np.arange(n)
        self._intruders = slice(n, n + m)  # their columns among the bodies
        # The bodies each defender observes, picked at every refresh (kernels.observed_bodies):
        # itself, the base, its nearest intruders and other defenders (the observation slots),
        # and the base, nearest intruder and nearest defender that infos and state read.
        self._k_intruders = min(cfg.n_intruders_observed, m)
        self._k_defenders = min(cfg.n_neighbours, n - 1)
        self._order_columns = np.zeros((n, 2 + self._k_intruders + self._k_defenders), dtype=np.int64)
        self._info_order = np.zeros((n, 3), dtype=np.int64)
        self._state_scale = np.concatenate([
            np.tile(np.array([1 / (size / 2)] * 2 + [1 / cfg.max_speed] * 2 + [1.0] * 2 + [1 / (size / 2), 1 / size]), n),
            np.tile(np.array([1 / (size / 2)] * 2 + [1 / cfg.intruder_speed] * 2), m),
        ])
        self._no_hits = np.zeros(n, dtype=np.int64)
        self._never = np.zeros(n, dtype=bool)
        # The config values of the per-step path as plain floats, read once.
        self._dodge = (cfg.dodge_gain, cfg.dodge_radius)
        self._zones = (cfg.ring_radius, cfg.base_radius)
        self._area_rewards = np.full(n, cfg.reward_area)
        self._zeros = np.zeros(n)  # a term that pays nothing this step (never written to)
        return physics.world

    def _make_action_space(self) -> gymnasium.spaces.Box:
        return gymnasium.spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)

    def _make_observation_space(self) -> gymnasium.spaces.Box:
        return gymnasium.spaces.Box(-OBS_CLIP, OBS_CLIP, (self._layout.dim,), dtype=np.float32)

    def _make_state_space(self) -> gymnasium.spaces.Box:
        dim = 8 * self.config.n_agents + 4 * self.config.n_intruders
        return gymnasium.spaces.Box(-OBS_CLIP, OBS_CLIP, (dim,), dtype=np.float32)

    # ------------------------------------------------------------------ episode

    def _initialize_episode(self, rng: np.random.Generator) -> None:
        cfg = self.config
        half = cfg.arena_size / 2.0
        starts = sample_separated(
            rng, cfg.n_agents, half - 0.3, radius=BODY_RADIUS, spacing=0.5,
            avoid=(np.zeros((1, 2)), np.array([cfg.base_radius])), within=cfg.spawn_radius, what="defenders",
        )
        intruders = _edge_points(rng, cfg.n_intruders, half - 0.5, spacing=1.0)
        self._place(starts, intruders)

    def set_layout(self, defenders: np.ndarray, intruders: np.ndarray | None = None) -> None:
        """Place defenders and intruders by hand, at rest; for scripted scenarios and tests.

        Call after reset(). `intruders` is (k, 2) with k <= n_intruders: intruders k and later
        are parked (out of play) from the start.
        """
        cfg = self.config
        defenders = np.asarray(defenders, float).reshape(self._n, 2)
        intruders = np.empty((0, 2)) if intruders is None else np.asarray(intruders, float).reshape(-1, 2)
        if len(intruders) > cfg.n_intruders:
            raise ValueError(f"set_layout: {len(intruders)} intruders given, the world has {cfg.n_intruders}")
        if len(intruders) and np.hypot(intruders[:, 0], intruders[:, 1]).min() <= cfg.base_radius:
            raise ValueError(f"set_layout: an intruder starts inside the base (radius {cfg.base_radius} m)")
        self._place(defenders, intruders)
        mujoco.mj_forward(self.model, self.data)

    def _place(self, defenders: np.ndarray, intruders: np.ndarray) -> None:
        n, m, k = self._n, self.config.n_intruders, len(intruders)
        z = self._qpos_z
        z[:n] = defenders[:, 0] + 1j * defenders[:, 1]
        z[n : n + k] = intruders[:, 0] + 1j * intruders[:, 1]
        z[n + k :] = self.parking[k:]
        self.data.qvel[:] = 0.0
        self.active = np.arange(m) < k
        self._left = k
        # Added to every row of the distance matrix and to the base distances: inf on the
        # intruders out of play, so that every nearest-body search and zone test skips them.
        self._mask = np.concatenate([np.zeros(n), np.where(self.active, 0.0, np.inf), [0.0]])
        # Views of the ctrl array the base hands to MuJoCo: defender and intruder commands.
        self._ctrl[:] = 0.0
        self._ctrl_xy = self._ctrl[: 2 * n].reshape(n, 2)
        self._ctrl_z = self._ctrl[2 * n :].view(np.complex128)
        self._hits = self._no_hits
        self._reset_reward_terms()
        if self._labeller is not None:
            self._labeller.reset()
        self._refresh()

    # ------------------------------------------------------------------ step hooks

    def _actions_to_ctrl(self, actions: np.ndarray, live: np.ndarray) -> np.ndarray:
        self._ctrl_xy[:] = actions  # one thruster per axis; out-of-play rows are zeros (the base)
        self._intruder_commands()
        return self._ctrl

    def _intruder_commands(self) -> None:
        """Write the scripted intruders' force commands (the spec table's rule) into ctrl."""
        gain, radius = self._dodge
        q = self._z[self._intruders]
        to_base = self._base_distance[self._intruders]  # inf out of play: a zero command
        to_defenders = self._dist[:, self._intruders]  # (n, m), inf out of play
        if gain == 0.0 or not to_defenders.min() < radius:  # the common case: nobody near
            np.divide(q, -to_base, out=self._ctrl_z)  # the unit vector to the base
            return
        gap = to_defenders.min(axis=0)
        away = self._rel[to_defenders.argmin(axis=0), self._intruders.start + np.arange(len(q))]  # q - nearest
        weight = (gain / radius) * np.maximum(radius - gap, 0.0) / np.maximum(gap, 1e-9)
        # (1 +- 1j) * away: away plus its perpendicular on the side facing the base.
        turn = np.where((away * np.conj(q)).imag >= 0.0, 1.0 + 1.0j, 1.0 - 1.0j)
        desired = q / -to_base + weight * turn * away
        desired /= np.maximum(np.abs(desired), 1e-9)
        self._ctrl_z[:] = desired

    def _after_physics(self) -> StepOutcome:
        self._refresh()
        rewards = self._area_rewards.copy()
        z = self._zeros
        terms = {"area": self._area_rewards, "interception": z, "support": z, "breach": z}
        events = {"interceptions": 0.0, "joint_interceptions": 0.0, "breaches": 0.0}
        self._hits = self._no_hits
        touch = self.physics.touching()  # (n, m), None without any intruder contact
        if touch is not None:
            touch &= self.active
            caught = np.flatnonzero(touch.any(axis=0))
            if len(caught):
                self._intercept(caught, touch[:, caught], rewards, terms, events)
        ring, base = self._zones
        threat = self._base_distance[self._intruders]  # inf out of play
        in_ring = np.count_nonzero(threat < ring)
        breach = False
        if in_ring:  # only then can an intruder be in the base
            cfg = self.config
            rewards += cfg.reward_ring * in_ring - cfg.reward_area
            terms["area"] = np.full(self._n, cfg.reward_ring * in_ring)
            breaches = np.count_nonzero(threat < base)
            if breaches:
                breach = True
                rewards += cfg.reward_breach
                terms["breach"] = np.full(self._n, cfg.reward_breach)
                events["breaches"] = float(breaches)
        self._record_reward_terms(terms, events)
        success = not breach and self._left == 0
        return StepOutcome(rewards=rewards, terminated=self._never, success=success, failure=breach, events=events)

    def _intercept(
        self, caught: np.ndarray, touch: np.ndarray, rewards: np.ndarray, terms: dict[str, np.ndarray], events: dict
    ) -> None:
        """Pay for (into `rewards` and `terms`) and park the intruders `caught` (indices),
        touched by the defenders in `touch` (n, c)."""
        cfg, n = self.config, self._n
        engaged = touch | (self._dist[:, n + caught] <= cfg.support_radius)
        joint = engaged.sum(axis=0) >= 2
        self._hits = touch.sum(axis=1)
        terms["interception"] = cfg.reward_interception * self._hits
        terms["support"] = cfg.reward_support * (engaged & joint).sum(axis=1)
        rewards += terms["interception"] + terms["support"]
        events["interceptions"] = float(len(caught))
        events["joint_interceptions"] = float(joint.sum())
        # Out of play: parked at rest far outside the walls; it drops out of every search.
        self.active[caught] = False
        self._left = int(self.active.sum())
        self._mask[n + caught] = np.inf
        self._qpos_z[n + caught] = self.parking[caught]
        self._qvel_z[n + caught] = 0.0
        self._refresh()

    def _refresh(self) -> None:
        """Read positions and velocities once per step; everything else uses these."""
        n = self._n
        zv = np.zeros((self._bodies, 2), dtype=np.complex128)  # [k] = (position, velocity); the base stays 0
        zv[:-1, 0] = self._qpos_z
        zv[:-1, 1] = self._qvel_z
        z = zv[:, 0]
        rel = z - z[:n, None]  # [i, k] = z_k - p_i
        dist = np.abs(rel)
        dist += self._mask
        base = np.abs(z)
        base += self._mask
        self._zv, self._z, self._rel, self._dist, self._base_distance = zv, z, rel, dist, base
        observed_bodies(dist, n, self._k_intruders, self._k_defenders, self._order_columns, self._info_order)
        self._seen_cache = None

    def _seen(self) -> np.ndarray:
        """(n, 2 + s, 2) complex (position, velocity): each defender's own, then relative to it
        the base's and the observed bodies' (zeros for empty slots); computed once per step."""
        if self._seen_cache is None:
            L = self._layout
            seen = self._zv[self._order_columns]
            seen[:, 1:] -= seen[:, :1]
            seen[:, 2:] *= L.flags[self._left][:, None]
            self._seen_cache = seen
        return self._seen_cache

    def _observations(self) -> np.ndarray:
        # Few, whole-block numpy operations: at this size the cost is per call, not per element.
        n, L = self._n, self._layout
        seen = self._seen().view(np.float64).reshape(n, -1)
        if L.all_filled:
            obs = np.empty((n, L.dim), dtype=np.float32)
            obs[:, : L.slot_block.stop] = seen
        else:
            obs = np.zeros((n, L.dim), dtype=np.float32)
            obs[:, 0:8] = seen[:, 0:8]
            obs[:, L.slot_block].reshape(n, L.slots, 4)[:, L.filled] = seen[:, 8:].reshape(n, -1, 4)
        obs[:, L.flag_columns] = L.flags[self._left]
        obs *= L.scale  # one multiply normalises every column (see the spec table)
        np.minimum(obs, OBS_CLIP, out=obs)
        np.maximum(obs, -OBS_CLIP, out=obs)
        return obs

    def _distances(self) -> np.ndarray:
        """(n, 3): each defender's distance to the base, to its nearest intruder in play (inf
        when none) and to its nearest other defender (inf when alone)."""
        out = self._dist[self._arange_n[:, None], self._info_order]
        if self._n == 1:
            out[:, 2] = np.inf
        return out

    def _infos(self) -> list[dict[str, Any]]:
        n = self._n
        # Rows four at a time: position, velocity, relative position and velocity of the nearest intruder.
        rows = iter(self._seen()[:, [0, 2]].view(np.float64).reshape(4 * n, 2))
        left = self._left
        return [
            {
                "position": position,
                "velocity": velocity,
                "base_distance": base,
                "nearest_intruder": rel,
                "nearest_intruder_velocity": rel_velocity,
                "nearest_intruder_distance": gap,
                "nearest_distance": other,
                "interceptions": hits,
                "intruders_left": left,
            }
            for position, velocity, rel, rel_velocity, (base, gap, other), hits in zip(
                rows, rows, rows, rows, self._distances().tolist(), self._hits.tolist()
            )
        ]

    def state(self) -> np.ndarray:
        n = self._n
        defenders = np.empty((n, 8))
        defenders[:, 0:4] = self._zv[:n].view(np.float64)
        defenders[:, 4:6] = self._ctrl_xy
        defenders[:, 6:8] = self._distances()[:, 0:2]
        intruders = self._zv[self._intruders].view(np.float64)
        out = np.concatenate([defenders.ravel(), intruders.ravel()]) * self._state_scale
        np.minimum(out, OBS_CLIP, out=out)
        np.maximum(out, -OBS_CLIP, out=out)
        return out.astype(np.float32)

    def _label_intents(self) -> np.ndarray:
        return self._labeller.step(self.positions, self.velocities, self.intruder_positions, self.active, self._live)

    # ------------------------------------------------------------------ views for policies and tests

    @property
    def positions(self) -> np.ndarray:
        """(n, 2) defender positions (read at this step)."""
        return self._zv[: self._n].view(np.float64)[:, 0:2]

    @property
    def velocities(self) -> np.ndarray:
        """(n, 2) defender velocities."""
        return self._zv[: self._n].view(np.float64)[:, 2:4]

    @property
    def intruder_positions(self) -> np.ndarray:
        """(m, 2) intruder positions (parked ones far outside the arena)."""
        return self._zv[self._intruders].view(np.float64)[:, 0:2]

    @property
    def intruder_velocities(self) -> np.ndarray:
        """(m, 2) intruder velocities."""
        return self._zv[self._intruders].view(np.float64)[:, 2:4]


def _edge_points(rng: np.random.Generator, count: int, half: float, spacing: float, tries: int = 200) -> np.ndarray:
    """`count` points uniform along the square of half-side `half`, `spacing` apart."""
    points = np.empty((count, 2))
    for j in range(count):
        side = rng.integers(4, size=tries)
        along = rng.uniform(-half, half, size=tries)
        across = np.where(side % 2 == 0, half, -half)
        candidates = np.where((side < 2)[:, None], np.stack([along, across], 1), np.stack([across, along], 1))
        if j:
            ok = (np.linalg.norm(candidates[:, None] - points[None, :j], axis=2) >= spacing).all(axis=1)
            candidates = candidates[ok]
        if not len(candidates):
            raise PlacementError(f"cannot place {count} intruders {spacing:g} m apart on the arena edge; use fewer intruders")
        points[j] = candidates[0]
    return points

