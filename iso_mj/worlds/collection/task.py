"""collection_v1: wheeled robots grip resources and bring them to a depot.

| | |
|---|---|
| Id | `collection_v1` (`make_env("collection", ...)`; presets `make_env("collection-easy")`, `make_env("collection-hard")`, see Presets). v1 (from v0): resources stand on sphere feet, the hitch slides vertically, heavy resources 8.5 kg (a force margin either way); separate grip and release actions that keep the wheels driving; two more observation bits; cooperation paid per metre of new progress; named reward terms; optional potential-based shaping |
| Agents | `robot_0` ... `robot_{n-1}`, n >= 1 (the paper uses 6, 8, 10, 12) |
| Arena | `arena_size` square (15 m), four walls, a depot disc (`depot_radius` 2 m, visual mocap marker `depot_0`) at `depot_position` |
| Robots | `agents/diff_drive.xml`: 4.5 kg box chassis on a free joint, two motor-driven wheels (r = 0.08 m) with floor friction, two frictionless casters, a front `gripper` pad; top speed about 1.5 m/s |
| Resources | `n_resources` (10) free cylinders `resource_<r>` placed at random each reset; the first `n_heavy` (3) are heavy: `heavy_radius` 0.5 m, `heavy_mass` 8.5 kg, the others `light_radius` 0.2 m, `light_mass` 1 kg. Each stands on four sphere feet (`resource_<r>_foot_<k>`, radius 2 cm, at 0.7 of its radius), the only geoms that touch the floor, with sliding friction `resource_friction` (0.5); the cylinder clears the floor by 5 mm (a sphere-plane contact is one stable point, where a cylinder on a plane rocks between one and three contacts under a push and slips in the gaps) |
| Actions | `Discrete(7)`: 0 stop, 1 forward, 2 backward (both wheels at `drive_torque`), 3 turn left, 4 turn right (wheels at -/+ `turn_torque`), 5 grip, 6 release. Grip and release leave the wheels on the robot's last motion command (stop at reset), so a grip with nothing in reach, or a release with nothing held, is a no-op that does not stop the robot. `step()` takes one for each robot in `agents`; one for a robot that has left play is ignored, as in PettingZoo's own parallel envs (`iso_mj.envs.base`) |
| Gripping | one `connect` equality `grip_<i>_<r>` per (robot, resource) pair, inactive in the MJCF: a ball-joint hitch at the robot's axle midpoint (`HITCH`, the point its chassis pitches and turns about), on a `robot_<i>/hitch` body that slides vertically on a soft spring (50 N/m, +-3 cm), so the hitch pulls and steers but neither lifts the load nor unloads the wheels (a rigid vertical link between robots and a resource, each on its own floor contacts, makes them chatter and the wheels slip). Grip (action 5 while holding nothing) switches on the hitch of a resource that the robot's `gripper` pad touches (a MuJoCo contact; the pad has a 3 cm detection margin that exerts no force), anchored at the resource point that lies at the hitch with both at rest on the floor where they are (the robot's position and yaw with the rest height and tilt measured once from the physics at build, the hitch slide at rest, the resource upright); while gripping, the pad folds away (collides with nothing) and the robot turns freely under the hitch, the resource trailing (or, pushed, leading) at a fixed distance; grip while holding is a no-op, and so, with `hands_limit` (off by default), is a grip onto a resource that already has the hands it needs (a light one 1, a heavy one 2); release (action 6) switches the hitch off and the pad back on |
| Heavy | the load is sized by forces, with a margin either way: one robot's wheels stall at 2 x `drive_torque` / 0.08 m = 30 N (their floor traction, 1.2 x about 44 N, is higher, so the motors are the limit), a heavy resource's static friction is `resource_friction` x `heavy_mass` x g = 42 N (1.4 x one robot), two robots stall at 60 N (1.4 x the friction). Alone a robot creeps it by millimetres (MuJoCo's soft friction); two robots hitched to it tow it at about 0.25 m/s, each steering itself by turning under its hitch (tests/test_collection.py checks the margins and the distances; alone 0.6 cm against 76 cm together in 3 s on MuJoCo 4.1.0, 0.6 against 64 cm on MuJoCo 3.3.0) |
| Physics | timestep 0.01 s, `frame_skip` 10, so one env step is 0.1 s |
| Observation | `Box(-2, 2, (13 + 5K + 4M (+ 5) (+ 2M),))`, float32, clipped, in blocks: own position / (size/2) (2), heading cos, sin (2), velocity / 1.5 m/s (2), yaw rate / 3 rad/s (1), holding flag (1), held resource is heavy (1), holding a heavy resource alone (1: nobody else holds it, so it will not move), grip would take hold now (1: holding nothing and the pad touches an undelivered resource, one that still takes a hand with `hands_limit`), depot position relative to the robot in the robot frame / size (2); for the K = `n_resources_observed` nearest undelivered resources, nearest first: relative positions in the robot frame / size (2K), heavy flags (K), robots other than this one gripping it / 2 (K), present flags (K); for the M = `n_neighbours` nearest robots: relative positions in the robot frame / size (2M), their gripping flags (M), present flags (M); with `observe_motion` (off by default), the wheels' current motion command, one-hot over stop, forward, backward, left, right (5; grip and release keep it, so it is part of the robot's state); with `observe_neighbour_velocity` (off by default), the M nearest robots' velocities in the robot frame / 1.5 m/s (2M; a pair towing a heavy resource must pull the same way). Missing entries are zeros. |
| State | `Box(-2, 2, (7n + 5R + 2,))`: robot positions / (size/2) (2n), heading cos, sin (2n), velocities / 1.5 (2n), gripping flags (n); resource positions / (size/2) (2R), heavy flags (R), delivered flags (R), number of robots gripping it / 2 (R); depot position / (size/2) (2) |
| Rewards | per robot and step, the sum of six named terms (`REWARD_TERMS`): **step** `reward_step` (-0.01); **delivery** `reward_delivery` (+5) to each robot gripping a resource at the step its centre enters the depot disc (with `split_among_holders`, divided equally among them) (a resource pushed in with nobody gripping it pays `reward_delivery / n` to every robot in play instead); **coop** `reward_coop` (1 per metre) x the new progress of a heavy resource that this robot and another within `d_coop` (3 m) both hold: how much closer to the depot's edge it got than it has ever been this episode (a record kept whether or not anyone holds it), so holding still, or going back and forth, pays nothing and each metre of its way pays once; **contact** `reward_contact` (0: off; a cost <= 0) each step a robot touches another robot (any MuJoCo contact between their geoms), unless both hold the same resource: a congestion cost for robots in each other's way; **approach** and **carry**: optional potential-based shaping, off by default (`reward_approach`, `reward_carry`, per metre), the step's change of `shaping_potentials()`: with K resources delivered (by anyone), g the arena diagonal and d the farthest a resource can lie beyond the depot's edge, approach = `reward_approach` x (K g + g when holding, else g - the gap from the robot to the reach (radius + 0.28 m pad) of the nearest undelivered resource), carry = `reward_carry` x (K d + d - the held resource's distance beyond the depot edge when holding, else 0). Both are continuous in the motion and only jump on grips, releases and deliveries; a grip (gap ~ 0 to holding) and every delivery never lower them, so the right action is never punished; a release gives back what the grip gave (nothing to farm). Each term is `shaping_discount` x the new potential - the last one (Ng et al.'s F = γΦ' - Φ; the default 1 is the plain change, as navigation's `reward_progress`; set it to the learner's γ, 0.99, so that the optimal policy is unchanged: with 1, a discounting learner values a grip's jump more than the release that gives it back later), so the episode's return discounted by `shaping_discount` telescopes to the potentials' change: in effect (g `reward_approach` + d `reward_carry`) more per delivery, to every robot. With `split_among_holders` (off by default), a held resource's carry potential is divided equally among its holders, the approach potential aims at the nearest resource that still needs a hand (a light one nobody holds, a heavy one held by fewer than two; a robot is at the top, g, when none does) and a hold is worth g x min(1, hands needed / holders), so piling onto a resource that has its hands lowers the team's potential (and the joiner's own, unless the nearest free resource is more than g/2 away) and letting go raises it. With `carry_needs_hands` (off by default), the carry potential counts only while the resource has the hands it needs (a heavy one 2): a robot gripping a heavy resource alone, which cannot move it, gains no carry potential and loses none by letting go, and both gain when the second one hitches (without it, holding a heavy resource alone keeps a towed one's potential, and letting go costs it). With `shaping_own_deliveries` (off by default), K counts the resources this robot held as they entered the depot, not the team's: without it every delivery raises every robot's potentials by g `reward_approach` + d `reward_carry` (about 10 a robot in collection-easy at 0.5, twice the delivery term), so most of a robot's shaping return is paid for the team's deliveries, a team reward that dilutes each robot's credit for its own. Under the option, a delivery by others can still lower a robot's approach potential, by at most g `reward_approach`, when the delivered resource was the one it aimed at (without `split_among_holders` a held resource is still a target; with it, only one pushed in with nobody holding it): nothing it did, and still potential-based. With shaping on, `reward_approach` = `reward_carry` = 0.5 pays about 0.05 per step of driving straight at a resource or towing one home |
| Delivery | a delivered resource is released (its hitches switched off) and parked at rest at a storage spot outside the east wall; no body is deleted |
| Termination | none per robot; the episode ends for everyone on success |
| Truncation | after `max_steps` (600) env steps |
| Success | every resource delivered |
| Infos | per robot: `position`, `velocity` (2,), `heading` (yaw, rad), `grip` (index of the gripped resource, -1 for none), `nearest_distance` (to the nearest other robot, inf when alone), `reward/<term>` (this step's reward by term, one flat number each, so TorchRL's wrapper can stack infos: `reward/step`, `reward/delivery`, `reward/coop`, `reward/contact`, `reward/approach`, `reward/carry`; they sum to the reward; `env.reward_terms` has the team's sums of the last step); shared arrays: `resource_positions` (R, 2), `delivered` (R,), `heavy` (R,), `depot` (2,). `env.episode_stats` has `return_<term>` (the team's return of each term) beside `return`, `delivered` and `coop_steps` (robot-steps paid by coop) |
| Presets | a difficulty ladder from the config (`n_resources`, `n_heavy`, `arena_size`, `max_steps`): `scenarios/collection-easy.yaml` (4 light resources, 10 m arena, 400 steps), the default `scenarios/collection.yaml`, `scenarios/collection-hard.yaml` (12 resources, 5 heavy, 18 m, 800 steps); a preset lists only what it changes from the default; `make_env("collection-easy", ...)`, `iso-mj env collection-easy`, `--scenario collection-easy` |
| Mirror | `mirror_map()`: the arena, the depot (on the x axis, as by default) and the robots are their own mirror image across the x axis, so reflecting the world negates the y of every (x, y) pair in the observation (world and robot frame), the heading's sin and the yaw rate, and swaps the left and right actions (and, with `observe_motion`, their motion columns). MAPPO's `mirror_symmetric` builds from it an actor that acts on a mirrored observation as the mirror image of how it acts on the original |
| Available actions | `action_availability()`: GRIP is a no-op unless the robot holds nothing and its pad touches a resource that takes a hand (observation flag "grip would take hold"), RELEASE unless it holds one (flag "holding"); both then keep the wheels' last command, so either duplicates that command. The world pairs each with its flag column so that a learner can mask them (MAPPO's `mask_unavailable`, the MAPPO code's `available_actions`). Under `hands_limit`, two robots gripping the last hand of one resource in the same step both see the flag; the first (in index order) takes it |
| Intents | Collect, Transport, Cooperate, Explore; with `intent_labels`, `infos[agent]["intent"]` is the online rule label (`iso_mj.intent.rules.CollectionLabeller`, an index into `env.intents`) |

Bump the version when rewards, observations or dynamics change: results depend on it.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import mujoco
import numpy as np

from iso_mj.config import CollectionConfig
from iso_mj.envs.base import MujocoParallelEnv, StepOutcome
from iso_mj.intent.rules import COLLECTION_INTENTS, CollectionLabeller, CollectionParams
from iso_mj.sim import World, sample_separated
from iso_mj.worlds.collection.physics import PAD_REACH, ROBOT_RADIUS, CollectionPhysics
from iso_mj.worlds.layout import Block, ObservationLayout, pairwise_offsets, self_distances
from iso_mj.worlds.rewards import NamedRewards

STOP, FORWARD, BACKWARD, LEFT, RIGHT, GRIP, RELEASE = range(7)
N_ACTIONS = 7
N_MOTIONS = 5  # the wheel commands: stop, forward, backward, left, right
REWARD_TERMS = ("step", "delivery", "coop", "contact", "approach", "carry")  # infos["reward/<term>"], episode_stats["return_<term>"]
MAX_SPEED = 1.5  # m/s, for scaling observations
MAX_YAW_RATE = 3.0  # rad/s
OBS_CLIP = 2.0


def observation_layout(cfg: CollectionConfig) -> ObservationLayout:
    """The collection observation's column blocks (the spec table's order) and scales."""
    K, M = cfg.n_resources_observed, cfg.n_neighbours
    k = min(K, cfg.n_resources)  # resource slots that can be filled
    m = min(M, cfg.n_agents - 1)  # neighbours actually present
    size = cfg.arena_size
    # The optional blocks come last, so v1's columns stay put.
    optional = [Block("motion", N_MOTIONS)] if cfg.observe_motion else []
    if cfg.observe_neighbour_velocity:
        optional.append(Block("nb_vel", 2 * M, 1.0 / MAX_SPEED, filled=2 * m))
    return ObservationLayout([
        Block("position", 2, 2.0 / size),
        Block("heading", 2),
        Block("velocity", 2, 1.0 / MAX_SPEED),
        Block("yaw_rate", 1, 1.0 / MAX_YAW_RATE),
        Block("flags", 4),  # holding, held is heavy, holding heavy alone, grip would take hold
        Block("depot", 2, 1.0 / size),
        Block("res_pos", 2 * K, 1.0 / size, filled=2 * k),
        Block("res_heavy", K, filled=k),
        Block("res_others", K, 0.5, filled=k),
        Block("res_present", K, filled=k),
        Block("nb_pos", 2 * M, 1.0 / size, filled=2 * m),
        Block("nb_grip", M, filled=m),
        Block("nb_present", M, filled=m),
        *optional,
    ])


class CollectionEnv(NamedRewards, MujocoParallelEnv[CollectionConfig]):
    """See the module docstring for the spec."""

    world_name = "collection"
    version = 1
    intents = COLLECTION_INTENTS  # ("Collect", "Transport", "Cooperate", "Explore")
    reward_term_names = REWARD_TERMS

    # ------------------------------------------------------------------ build

    def _build_world(self) -> World:
        cfg = self.config
        n, R = cfg.n_agents, cfg.n_resources
        self.physics = physics = CollectionPhysics(cfg)
        self.heavy, self.resource_radii = physics.heavy, physics.resource_radii
        # The wheel torques of each action, one (2,) row per action.
        drive, turn = cfg.drive_torque, cfg.turn_torque
        self._wheel_table = np.array(
            [[0.0, 0.0], [drive, drive], [-drive, -drive], [-turn, turn], [turn, -turn]]
        )
        self.depot = physics.depot
        self._layout = observation_layout(cfg)
        self._k = min(cfg.n_resources_observed, R)
        self._m = min(cfg.n_neighbours, n - 1)
        half = cfg.arena_size / 2.0
        corners = np.array([[sx * half, sy * half] for sx in (-1, 1) for sy in (-1, 1)])
        self._carry_span = float(np.max(np.hypot(*(corners - self.depot).T)) - cfg.depot_radius)  # d_max
        self._approach_span = float(np.sqrt(2.0) * cfg.arena_size)  # g_max
        self._self_distance = self_distances(n)
        self._rows = np.arange(n)[:, None]
        self._labeller = CollectionLabeller(n, CollectionParams(d_coop=cfg.d_coop))
        return physics.world

    def _make_action_space(self) -> gymnasium.spaces.Discrete:
        return gymnasium.spaces.Discrete(N_ACTIONS)

    def mirror_map(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """The world's left-right symmetry (see Mirror in the spec table): (obs index, obs sign,
        action index) such that reflecting the world across the x axis turns an observation o
        into o[obs index] * obs sign and an action a into action index[a]; None when the depot
        is off the x axis (the arena is then not its own mirror image)."""
        if self.config.depot_position[1] != 0.0:
            return None
        L = self._layout
        index = np.arange(L.dim)
        sign = np.ones(L.dim, dtype=np.float32)
        # y and sin: every (x, y) pair in the world or robot frame, the heading, the yaw rate
        for block in ("position", "heading", "velocity", "depot", "res_pos", "nb_pos", "nb_vel"):
            if block in L.full:  # nb_vel only with observe_neighbour_velocity
                cols = L.full[block]
                sign[cols.start + 1:cols.stop:2] = -1.0
        sign[L["yaw_rate"]] = -1.0
        actions = np.arange(N_ACTIONS)
        actions[[LEFT, RIGHT]] = RIGHT, LEFT
        if "motion" in L.full:  # the wheels' command (observe_motion): left and right swap too
            motion = L["motion"].start
            index[[motion + LEFT, motion + RIGHT]] = motion + RIGHT, motion + LEFT
        return index, sign, actions

    def action_availability(self) -> tuple[np.ndarray, np.ndarray]:
        """(actions, observation columns): each action is a no-op unless its column is 1 (see
        Available actions in the spec table): GRIP needs the flag "grip would take hold now",
        RELEASE the flag "holding"."""
        flags = self._layout["flags"].start  # holding, held is heavy, holding heavy alone, grip would take hold
        return np.array([GRIP, RELEASE]), np.array([flags + 3, flags])

    def _make_observation_space(self) -> gymnasium.spaces.Box:
        return gymnasium.spaces.Box(-OBS_CLIP, OBS_CLIP, (self._layout.dim,), dtype=np.float32)

    def _make_state_space(self) -> gymnasium.spaces.Box:
        dim = 7 * self.config.n_agents + 5 * self.config.n_resources + 2
        return gymnasium.spaces.Box(-OBS_CLIP, OBS_CLIP, (dim,), dtype=np.float32)

    # ------------------------------------------------------------------ episode

    def _initialize_episode(self, rng: np.random.Generator) -> None:
        cfg = self.config
        n, R, half = cfg.n_agents, cfg.n_resources, cfg.arena_size / 2.0
        margin = 1.1  # keeps resources off the walls: a robot needs room to get behind one
        depot = (self.depot[None], np.array([cfg.depot_radius]))
        resources = sample_separated(
            rng, R, half - margin, radius=self.resource_radii, spacing=0.8, avoid=depot, what="resources"
        )
        starts = sample_separated(
            rng, n, half - 0.3, radius=ROBOT_RADIUS, spacing=0.3,
            avoid=(resources, self.resource_radii), what="robots",
        )
        yaws = rng.uniform(-np.pi, np.pi, n)
        self._place(starts, yaws, resources)
        self._labeller.reset()

    def set_layout(self, starts: np.ndarray, yaws: np.ndarray, resources: np.ndarray) -> None:
        """Place robots (positions, yaws) and resources by hand, at rest, nothing gripped or
        delivered; for scripted scenarios and tests. Call after reset()."""
        n, R = self._n, self.config.n_resources
        self._place(
            np.asarray(starts, float).reshape(n, 2),
            np.asarray(yaws, float).reshape(n),
            np.asarray(resources, float).reshape(R, 2),
        )
        mujoco.mj_forward(self.model, self.data)

    def _place(self, starts: np.ndarray, yaws: np.ndarray, resources: np.ndarray) -> None:
        n, R = self._n, self.config.n_resources
        self.physics.place(starts, yaws, resources)
        self.grip = np.full(n, -1, dtype=np.int64)
        self.delivered = np.zeros(R, dtype=bool)
        self._own_deliveries = np.zeros(n)  # per robot: resources it held as they were delivered
        self._motion = np.full(n, STOP, dtype=np.int64)  # each robot's last wheel command
        self._refresh()
        self._best_depot_gap = self._depot_gap().copy()  # each resource's record (coop pays beyond it)
        self._potentials = self.shaping_potentials()
        self._reset_reward_terms()

    # ------------------------------------------------------------------ step hooks

    def _actions_to_ctrl(self, actions: np.ndarray, live: np.ndarray) -> np.ndarray:
        acts = actions.astype(np.int64)
        acts[~live] = STOP
        moving = acts < GRIP
        self._motion[moving] = acts[moving]  # grip and release keep the wheels' last command
        releasing = np.flatnonzero((acts == RELEASE) & (self.grip >= 0))
        if len(releasing):
            self._release(releasing)
        gripping = np.flatnonzero((acts == GRIP) & (self.grip < 0))
        if len(gripping) and self.data.ncon:
            touching = self.pad_contacts() & ~self.delivered
            room = self.hands_free()  # hands each resource still takes (counted down as robots grip)
            for i in gripping:
                candidates = np.flatnonzero(touching[i] & (room > 0))
                if len(candidates):
                    r = int(candidates[0])
                    self._hitch(int(i), r)
                    room[r] -= 1
        self._ctrl[:] = self._wheel_table[self._motion].ravel()
        return self._ctrl

    def _release(self, robots: np.ndarray) -> None:
        """Switch off the hitches of `robots` (each holds a resource) and fold their pads back."""
        self.physics.unhitch(robots, self.grip[robots])
        self.grip[robots] = -1

    def pad_contacts(self) -> np.ndarray:
        """(n, R) bool: robot i's gripper pad touches resource r (a MuJoCo contact now)."""
        return self.physics.pad_contacts()

    def _hitch(self, i: int, r: int) -> None:
        """Robot i takes hold of resource r (see CollectionPhysics.hitch)."""
        cos, sin = self.cos_sin[i]
        self.physics.hitch(i, r, cos, sin)
        self.grip[i] = r

    def _after_physics(self) -> StepOutcome:
        cfg, n = self.config, self._n
        self._refresh()
        terms = {term: np.zeros(n) for term in REWARD_TERMS}
        terms["step"][:] = cfg.reward_step
        events = {"delivered": 0.0, "coop_steps": 0.0}
        arrived = self._res_depot_distance < cfg.depot_radius
        arrived &= ~self.delivered
        # Cooperation: new progress of a heavy resource that two robots within d_coop hold,
        # measured against the closest it has ever been (so each metre pays once).
        gap = self._depot_gap()
        gap[arrived] = 0.0  # it made it: the rest of the way counts
        new = np.maximum(self._best_depot_gap - gap, 0.0)
        self._best_depot_gap = np.minimum(self._best_depot_gap, gap)
        gripping = self.grip >= 0
        if gripping.sum() >= 2:
            g = self.grip
            partner = (g[:, None] == g[None, :]) & gripping[:, None] & gripping[None, :] & (self._dist < cfg.d_coop)
            coop = partner.any(axis=1) & self.heavy[g] & gripping
            if coop.any():
                terms["coop"] = cfg.reward_coop * coop * new[g]
                events["coop_steps"] = float((coop & (new[g] > 0)).sum())
        if cfg.reward_contact and self.data.ncon:
            # Congestion: touching a robot that does not share one's load (co-holders of a
            # heavy resource work side by side).
            touching = self.physics.robot_contacts()
            touching &= ~((self.grip[:, None] == self.grip[None, :]) & gripping[:, None])
            terms["contact"] = cfg.reward_contact * touching.any(axis=1)
        if arrived.any():
            self._deliver(np.flatnonzero(arrived), terms["delivery"], events)
        potentials = self.shaping_potentials()
        discounted = cfg.shaping_discount * potentials  # F = gamma Phi' - Phi (gamma = 1: the plain change)
        terms["approach"] = discounted[0] - self._potentials[0]
        terms["carry"] = discounted[1] - self._potentials[1]
        self._potentials = potentials
        rewards = (terms["step"] + terms["delivery"] + terms["coop"] + terms["contact"]
                   + terms["approach"] + terms["carry"])
        self._record_reward_terms(terms, events)
        return StepOutcome(
            rewards=rewards, terminated=np.zeros(n, dtype=bool), success=bool(self.delivered.all()),
            events=events,
        )

    def _depot_gap(self) -> np.ndarray:
        """(R,) each resource centre's distance beyond the depot's edge (0 inside)."""
        return np.maximum(self._res_depot_distance - self.config.depot_radius, 0.0)

    def shaping_potentials(self) -> np.ndarray:
        """(2, n) the shaping potentials (approach, carry) of each robot, already scaled by
        `reward_approach` and `reward_carry`: a ladder that only climbs on the right actions.

        With K resources delivered so far (by anyone; with `shaping_own_deliveries`, by this
        robot: held by it as they entered the depot), g = arena diagonal, d = the farthest
        a resource can be from the depot's edge:
            approach = reward_approach * (K g + (g if holding else g - gap to the nearest
                       undelivered resource's reach, g when none is left))
            carry    = reward_carry * (K d + (d - held resource's distance beyond the depot
                       edge if holding else 0))
        With `split_among_holders`, the carry part is divided by the resource's holders; the
        approach gap is to the nearest resource that still needs a hand (a light one nobody
        holds, a heavy one held by fewer than two; 0 when none does), and a hold is worth
        g x min(1, hands needed / holders), so joining a resource that has its hands lowers
        the team's potential and letting go of it raises it. With `carry_needs_hands`, the carry
        part counts only while the resource has the hands it needs (a heavy one 2).
        With `shaping_own_deliveries`, a delivery raises only its holders' K, so a robot's
        shaping is paid for its own progress, not for the team's (another's delivery of the
        resource it aimed at can then lower its approach potential, by at most g).
        Gripping (gap ~ 0 -> holding) and every delivery never lower either; only a release
        takes back what the grip gave. The shaping reward is `shaping_discount` x the new
        potential - the last one."""
        cfg, n = self.config, self._n
        out = np.zeros((2, n))
        if not (cfg.reward_approach or cfg.reward_carry):
            return out
        # K: the team's deliveries, or (shaping_own_deliveries) each robot's own
        K = self._own_deliveries if cfg.shaping_own_deliveries else float(self.delivered.sum())
        holding = self.grip >= 0
        holders = self.holders()
        held = np.maximum(self.grip, 0)  # each robot's resource (0 for none: masked by `holding`)
        if cfg.reward_approach:
            g = self._approach_span
            split = cfg.split_among_holders
            need = self.hands_needed()
            targets = ~self.delivered & (holders < need) if split else ~self.delivered
            targets = np.flatnonzero(targets)
            if len(targets):
                rel = self.resource_positions[targets][None, :, :] - self.positions[:, None, :]
                reach = np.hypot(rel[..., 0], rel[..., 1]) - self.resource_radii[targets][None, :] - PAD_REACH
                gap = np.clip(reach.min(axis=1), 0.0, g)
            else:  # split: nothing needs a hand, so nobody is short of one
                gap = np.full(n, 0.0 if split else g)
            # split: a hold beyond the hands a resource needs is worth only its share
            hold = g * np.minimum(1.0, need[held] / np.maximum(holders[held], 1)) if split else g
            out[0] = cfg.reward_approach * (K * g + np.where(holding, hold, g - gap))
        if cfg.reward_carry:
            d = self._carry_span
            carried = d - np.minimum(self._depot_gap()[held], d)
            if cfg.split_among_holders:  # a resource's potential is the same however many hold it
                carried = carried / np.maximum(holders[held], 1)
            if cfg.carry_needs_hands:  # a heavy one held alone cannot move: holding it is worth nothing yet
                carried = np.where(holders[held] >= self.hands_needed()[held], carried, 0.0)
            out[1] = cfg.reward_carry * (K * d + np.where(holding, carried, 0.0))
        return out

    def holders(self) -> np.ndarray:
        """(R,) int: how many robots grip each resource now."""
        held = self.grip[self.grip >= 0]
        return np.bincount(held, minlength=self.config.n_resources)

    def hands_needed(self) -> np.ndarray:
        """(R,) int: the robots a resource needs to move: 2 for a heavy one, else 1."""
        return np.where(self.heavy, 2, 1)

    def hands_free(self) -> np.ndarray:
        """(R,) int: how many more robots may grip each resource: what it still needs with
        `hands_limit`, else unlimited (a large number)."""
        if not self.config.hands_limit:
            return np.full(self.config.n_resources, self._n)
        return self.hands_needed() - self.holders()

    def _deliver(self, arrived: np.ndarray, delivery: np.ndarray, events: dict[str, float]) -> None:
        """Pay for (into `delivery`, per robot), release and park the resources that just
        entered the depot."""
        cfg = self.config
        live = self._live
        for r in arrived:
            holders = np.flatnonzero(self.grip == r)
            if len(holders):
                self._own_deliveries[holders] += 1.0
                delivery[holders] += cfg.reward_delivery / (len(holders) if cfg.split_among_holders else 1)
                self._release(holders)
            else:
                delivery[live] += cfg.reward_delivery / self._n
        self.delivered[arrived] = True
        events["delivered"] = float(len(arrived))
        self.physics.park(arrived)
        self._refresh()

    def _refresh(self) -> None:
        """Read robot and resource poses once per step; everything else uses these."""
        physics = self.physics
        robots = physics.robot_qpos()
        vel = physics.robot_qvel()
        self.positions = robots[:, 0:2].copy()
        self.velocities = vel[:, 0:2].copy()
        self.yaw_rates = vel[:, 5].copy()
        w, x, y, z = robots[:, 3], robots[:, 4], robots[:, 5], robots[:, 6]
        cos, sin = 1.0 - 2.0 * (y * y + z * z), 2.0 * (w * z + x * y)
        norm = np.hypot(cos, sin)
        self.cos_sin = np.stack([cos / norm, sin / norm], axis=1)
        self.resource_positions = physics.resource_qpos()[:, 0:2].copy()
        to_depot = self.resource_positions - self.depot
        self._res_depot_distance = np.hypot(to_depot[:, 0], to_depot[:, 1])
        self._rel, self._dist = pairwise_offsets(self.positions, self._self_distance)  # [i, j] = p_j - p_i

    @property
    def motion_commands(self) -> np.ndarray:
        """(n,) each robot's wheel command now (STOP ... RIGHT): its last motion action, which
        grip and release keep."""
        return self._motion.copy()

    @property
    def headings(self) -> np.ndarray:
        """(n,) yaw of each robot (rad)."""
        return np.arctan2(self.cos_sin[:, 1], self.cos_sin[:, 0])

    def _to_robot_frame(self, rel: np.ndarray) -> np.ndarray:
        """(n, k, 2) world-frame offsets -> the same offsets in each robot's frame."""
        c, s = self.cos_sin[:, 0:1], self.cos_sin[:, 1:2]
        x, y = rel[..., 0], rel[..., 1]
        return np.stack([c * x + s * y, c * y - s * x], axis=-1)

    def _observations(self) -> np.ndarray:
        n, L = self._n, self._layout
        obs = np.zeros((n, L.dim), dtype=np.float32)
        gripping = self.grip >= 0
        obs[:, 0:2] = self.positions
        obs[:, 2:4] = self.cos_sin
        obs[:, 4:6] = self.velocities
        obs[:, 6] = self.yaw_rates
        obs[:, 7] = gripping
        held_heavy = gripping & self.heavy[self.grip]
        obs[:, 8] = held_heavy
        holders = self.holders()
        obs[:, 9] = held_heavy & (holders[self.grip] == 1)  # holding a heavy resource alone: it will not move
        takes = ~self.delivered & (self.hands_free() > 0)
        obs[:, 10] = ~gripping & (self.pad_contacts() & takes).any(axis=1)  # GRIP would take hold now
        # One rotation for the depot and every resource offset together.
        targets = np.concatenate([self.depot[None], self.resource_positions])
        rel = self._to_robot_frame(targets[None, :, :] - self.positions[:, None, :])
        obs[:, 11:13] = rel[:, 0]
        if self._k:
            res_rel = rel[:, 1:]
            distance = np.hypot(res_rel[..., 0], res_rel[..., 1])
            distance[:, self.delivered] = np.inf
            nearest = np.argsort(distance, axis=1)[:, : self._k]
            present = ~self.delivered[nearest]
            others = holders[nearest] - (self.grip[:, None] == nearest)
            obs[:, L["res_pos"]] = (res_rel[self._rows, nearest] * present[..., None]).reshape(n, -1)
            obs[:, L["res_heavy"]] = self.heavy[nearest] & present
            obs[:, L["res_others"]] = others * present
            obs[:, L["res_present"]] = present
        if self._m:
            nearest = np.argsort(self._dist, axis=1)[:, : self._m]
            obs[:, L["nb_pos"]] = self._to_robot_frame(self._rel[self._rows, nearest]).reshape(n, -1)
            obs[:, L["nb_grip"]] = gripping[nearest]
            obs[:, L["nb_present"]] = 1.0
            if self.config.observe_neighbour_velocity:
                obs[:, L["nb_vel"]] = self._to_robot_frame(self.velocities[nearest]).reshape(n, -1)
        if self.config.observe_motion:
            obs[:, L["motion"]] = self._motion[:, None] == np.arange(N_MOTIONS)
        obs *= L.scale  # one multiply normalises every column (see the spec table)
        np.minimum(obs, OBS_CLIP, out=obs)
        np.maximum(obs, -OBS_CLIP, out=obs)
        return obs

    def _infos(self) -> list[dict[str, Any]]:
        nearest = self._dist.min(axis=1) if self._n > 1 else np.full(1, np.inf)
        headings = self.headings.tolist()
        grips = self.grip.tolist()
        near = nearest.tolist()
        keys = [f"reward/{term}" for term in self._terms]
        # One robot's terms per tuple (zip over the terms' lists), not one dict lookup per term and robot.
        term_rows = zip(*(values.tolist() for values in self._terms.values()))
        shared = {
            "resource_positions": self.resource_positions,
            "delivered": self.delivered.copy(),
            "heavy": self.heavy,
            "depot": self.depot,
        }
        return [
            {
                "position": position,
                "velocity": velocity,
                "heading": heading,
                "grip": grip,
                "nearest_distance": near_i,
                **dict(zip(keys, row)),
                **shared,
            }
            for position, velocity, heading, grip, near_i, row in zip(
                self.positions, self.velocities, headings, grips, near, term_rows
            )
        ]

    def _label_intents(self) -> np.ndarray:
        # The paper's rules with proximity (iso_mj.intent.rules): Collect, Transport,
        # Cooperate, Explore.
        return self._labeller.step(
            self.positions, self.velocities, self.headings, self.grip, self.resource_positions,
            self.delivered, self._live,
        )

    def state(self) -> np.ndarray:
        half = self.config.arena_size / 2.0
        counts = self.holders()
        parts = [
            (self.positions / half).ravel(),
            self.cos_sin.ravel(),
            (self.velocities / MAX_SPEED).ravel(),
            (self.grip >= 0).astype(np.float64),
            (self.resource_positions / half).ravel(),
            self.heavy.astype(np.float64),
            self.delivered.astype(np.float64),
            counts / 2.0,
            self.depot / half,
        ]
        return np.clip(np.concatenate(parts), -OBS_CLIP, OBS_CLIP).astype(np.float32)

