"""The physics of collection: MJCF composition, cached ids and named accessors.

Robots are attached first, then resources, so their qpos / qvel / ctrl are contiguous
robot-major blocks (checked at build). The task (task.py) moves and reads the simulation
only through this class (poses, pad contacts, hitches, parking), in the manner of
dm_control's `Physics` subclasses.
"""

from __future__ import annotations

import mujoco
import numpy as np
from dm_control import mjcf

from iso_mj.config import CollectionConfig
from iso_mj.resources import agent_xml
from iso_mj.sim import KIND_RESOURCE, add_mocap_markers, compile_world, make_arena
from iso_mj.sim.world import ROBOT_PREFIX
from iso_mj.worlds.layout import strided_block

ROBOT_RADIUS = 0.3  # the chassis footprint (0.22 x 0.215 half extents) with some room
PAD_REACH = 0.28  # robot centre to the front of its gripper pad (agents/diff_drive.xml)
CHASSIS_OFFSET = np.array([0.0, 0.0, 0.1])  # `body` inside the free attachment frame
HITCH = np.array([0.0, 0.0, -0.02])  # the grip's ball joint in the chassis frame: the axle midpoint
GRIP_MARGIN = 0.03  # the gripper pad reports contacts this far out, without force
RESOURCE_HALF_HEIGHT = 0.15
FOOT_RADIUS = 0.02  # the spheres a resource stands on (the floor touches only these)
FOOT_LIFT = 0.005  # the cylinder's bottom clears the floor by this much at rest
FOOT_AT = 0.7  # feet sit at this fraction of the resource radius, four of them
RESOURCE_REST_Z = RESOURCE_HALF_HEIGHT + FOOT_LIFT  # body centre height at rest
QPOS_PER_ROBOT, QVEL_PER_ROBOT = 10, 9  # free joint + two wheel hinges + the hitch slide
HITCH_SPRING = 50.0  # N/m: the hitch slide's spring (a soft vertical coupling)
HITCH_TRAVEL = 0.03  # m: the hitch slide's range either side of rest
QPOS_PER_RESOURCE, QVEL_PER_RESOURCE = 7, 6


def attach_wheeled_robots(arena: mjcf.RootElement, n: int) -> list[str]:
    """Attach `n` copies of `agents/diff_drive.xml` as `robot_<i>`, each on a free joint.

    dm_control only allows a free joint at the top level of the composed model, so the
    joint sits on the attachment frame (body and joint both named `robot_<i>/`).
    """
    names = []
    for i in range(n):
        robot = mjcf.from_path(str(agent_xml("diff_drive.xml")))
        robot.model = f"{ROBOT_PREFIX}_{i}"
        arena.worldbody.attach(robot).add("freejoint")
        names.append(robot.model)
    return names


class CollectionPhysics:
    """The compiled collection world: n wheeled robots with a hitch each, `n_resources`
    free cylinders on sphere feet (the first `n_heavy` heavy), one inactive `connect`
    equality `grip_<i>_<r>` per (robot, resource) pair, and the depot marker."""

    def __init__(self, cfg: CollectionConfig):
        n, R = cfg.n_agents, cfg.n_resources
        self.n, self.n_resources = n, R
        arena = make_arena(cfg.arena_size, cfg.timestep)
        names = attach_wheeled_robots(arena, n)
        self.heavy = np.arange(R) < cfg.n_heavy
        self.resource_radii = np.where(self.heavy, cfg.heavy_radius, cfg.light_radius)
        masses = np.where(self.heavy, cfg.heavy_mass, cfg.light_mass)
        robot_bodies = []
        for name in names:
            chassis = arena.find("body", f"{name}/body")
            hitch = chassis.add("body", name="hitch", pos=HITCH.tolist())
            hitch.add(
                "joint", name="hitch", type="slide", axis=[0, 0, 1], stiffness=HITCH_SPRING, damping=1.0,
                limited="true", range=[-HITCH_TRAVEL, HITCH_TRAVEL],
            )
            hitch.add("inertial", pos=[0, 0, 0], mass=0.02, diaginertia=[1e-5, 1e-5, 1e-5])
            robot_bodies.append(hitch)
        for name in names:
            pad = arena.find("geom", f"{name}/gripper")
            pad.margin, pad.gap = GRIP_MARGIN, GRIP_MARGIN  # detect early, push only on touch
        resource_bodies = []
        for r in range(R):
            body = arena.worldbody.add("body", name=f"resource_{r}", pos=[0.0, 0.0, RESOURCE_REST_Z])
            body.add("freejoint", name=f"resource_{r}")
            # Contact bits 4 (floor, wheels) and 1 (robots, walls, each other); priority so
            # the resource's friction, not the floor's, sets the sliding resistance.
            body.add(
                "geom", name=f"resource_{r}", type="cylinder",
                size=[self.resource_radii[r], RESOURCE_HALF_HEIGHT], mass=masses[r],
                friction=[cfg.resource_friction, 0.005, 0.0001], contype=5, conaffinity=5, priority=1,
                rgba=[0.85, 0.2, 0.2, 1.0] if self.heavy[r] else [0.95, 0.8, 0.2, 1.0],
            )
            foot_r = FOOT_AT * self.resource_radii[r]
            for k, angle in enumerate(np.arange(4) * np.pi / 2 + np.pi / 4):
                body.add(
                    "geom", name=f"resource_{r}_foot_{k}", type="sphere", size=[FOOT_RADIUS], mass=0.0,
                    pos=[foot_r * np.cos(angle), foot_r * np.sin(angle), FOOT_RADIUS - RESOURCE_REST_Z],
                    friction=[cfg.resource_friction, 0.005, 0.0001], contype=4, conaffinity=4, priority=1,
                    rgba=[0.3, 0.3, 0.3, 1.0],
                )
            resource_bodies.append(body)
        for i, robot_body in enumerate(robot_bodies):
            for r, resource_body in enumerate(resource_bodies):
                arena.equality.add(
                    "connect", name=f"grip_{i}_{r}", body1=robot_body, body2=resource_body,
                    anchor=[0.0, 0.0, 0.0], active="false", solref=[0.02, 1.0],
                )
        add_mocap_markers(
            arena, "depot", [cfg.depot_radius], height=0.02, rgba=(0.2, 0.8, 0.3, 0.4), collides=False
        )
        world = compile_world(
            arena, names, cfg.frame_skip, kinds={"resource_": KIND_RESOURCE}, mocap_prefixes=("depot",)
        )
        model = world.model
        model.opt.timestep = cfg.timestep
        self.world, self.model, self.data = world, model, world.data

        # Ids and index arrays, resolved once. Robots are attached first, then resources, so
        # their qpos/qvel/ctrl are contiguous robot-major blocks (checked here).
        robot_q = world.joint_qpos_adr([f"{r}/" for r in names])
        robot_v = world.joint_dof_adr([f"{r}/" for r in names])
        res_q = world.joint_qpos_adr([f"resource_{r}" for r in range(R)])
        res_v = world.joint_dof_adr([f"resource_{r}" for r in range(R)])
        self._robot_q = strided_block(robot_q, QPOS_PER_ROBOT, "robot qpos", start=0)
        self._robot_v = strided_block(robot_v, QVEL_PER_ROBOT, "robot qvel", start=0)
        self._res_q = strided_block(res_q, QPOS_PER_RESOURCE, "resource qpos", start=QPOS_PER_ROBOT * n)
        self._res_v = strided_block(res_v, QVEL_PER_RESOURCE, "resource qvel", start=QVEL_PER_ROBOT * n)
        wheels = world.ids("actuator", [f"{r}/{side}" for r in names for side in ("wheel_left", "wheel_right")])
        if not np.array_equal(wheels, np.arange(2 * n)) or model.nu != 2 * n:
            raise RuntimeError("wheel actuators are not robot-major in ctrl")
        self.eq_ids = np.array(
            [[model.equality(f"grip_{i}_{r}").id for r in range(R)] for i in range(n)], dtype=np.int64
        )
        self._chassis_ids = world.ids("body", [f"{r}/body" for r in names])
        self._resource_body_ids = world.ids("body", [f"resource_{r}" for r in range(R)])
        # Which robot's gripper pad, which resource, each geom is (-1 for neither).
        self._pad_owner = np.full(model.ngeom, -1, dtype=np.int64)
        self._pad_geoms = world.ids("geom", [f"{r}/gripper" for r in names])
        self._pad_owner[self._pad_geoms] = np.arange(n)
        self._pad_collision = (int(model.geom_contype[self._pad_geoms[0]]), int(model.geom_conaffinity[self._pad_geoms[0]]))
        self._resource_of_geom = np.full(model.ngeom, -1, dtype=np.int64)
        self._resource_of_geom[world.ids("geom", [f"resource_{r}" for r in range(R)])] = np.arange(R)
        half = cfg.arena_size / 2.0
        spacing = 2.0 * max(cfg.heavy_radius, cfg.light_radius) + 0.3
        self.storage = np.stack(
            [np.full(R, half + 1.0 + spacing / 2 + spacing * (np.arange(R) // 8)),
             -half + spacing * (np.arange(R) % 8) + spacing / 2],
            axis=1,
        )
        self.depot = np.asarray(cfg.depot_position, dtype=np.float64)
        self._measure_rest_pose(model, n, R)

    # ------------------------------------------------------------------ accessors

    def robot_qpos(self) -> np.ndarray:
        """(n, 10) view of each robot's qpos: free joint (x, y, z, quaternion), wheels, hitch."""
        return self.data.qpos[self._robot_q].reshape(self.n, QPOS_PER_ROBOT)

    def robot_qvel(self) -> np.ndarray:
        """(n, 9) view of each robot's qvel: free joint (linear, angular), wheels, hitch."""
        return self.data.qvel[self._robot_v].reshape(self.n, QVEL_PER_ROBOT)

    def resource_qpos(self) -> np.ndarray:
        """(R, 7) view of each resource's free joint qpos (x, y, z, quaternion)."""
        return self.data.qpos[self._res_q].reshape(-1, QPOS_PER_RESOURCE)

    def place(self, starts: np.ndarray, yaws: np.ndarray, resources: np.ndarray) -> None:
        """Robots at `starts` (n, 2) with `yaws` (n,), resources upright at `resources`
        (R, 2), everything at rest, no hitch on, every pad out, the depot marker placed."""
        n, R = self.n, self.n_resources
        data = self.data
        data.qvel[:] = 0.0
        robots = self.robot_qpos()
        robots[:] = 0.0
        robots[:, 0:2] = starts
        robots[:, 3] = np.cos(yaws / 2.0)
        robots[:, 6] = np.sin(yaws / 2.0)
        res = data.qpos[self._res_q].reshape(R, QPOS_PER_RESOURCE)
        res[:] = 0.0
        res[:, 0:2] = resources
        res[:, 2] = RESOURCE_REST_Z
        res[:, 3] = 1.0
        data.eq_active[:] = 0
        self.set_pads(np.arange(n), gripping=False)
        data.mocap_pos[self.world.mocap_ids["depot"], :2] = self.depot

    def park(self, resources: np.ndarray) -> None:
        """Move `resources` (indices) to their storage spots outside the east wall, at rest."""
        res_q = self.resource_qpos()
        res_q[resources] = [0.0, 0.0, RESOURCE_REST_Z, 1.0, 0.0, 0.0, 0.0]
        res_q[resources, 0:2] = self.storage[resources]
        self.data.qvel[self._res_v].reshape(-1, QVEL_PER_RESOURCE)[resources] = 0.0

    def unhitch(self, robots: np.ndarray, resources: np.ndarray) -> None:
        """Switch off the hitches (robots[k], resources[k]) and fold those robots' pads back."""
        self.data.eq_active[self.eq_ids[robots, resources]] = 0
        self.set_pads(robots, gripping=False)

    def pad_contacts(self) -> np.ndarray:
        """(n, R) bool: robot i's gripper pad touches resource r (a MuJoCo contact now)."""
        out = np.zeros((self.n, self.n_resources), dtype=bool)
        if self.data.ncon:
            geoms = self.data.contact.geom
            for a, b in ((0, 1), (1, 0)):
                pad, res = self._pad_owner[geoms[:, a]], self._resource_of_geom[geoms[:, b]]
                hit = (pad >= 0) & (res >= 0)
                out[pad[hit], res[hit]] = True
        return out

    def robot_contacts(self) -> np.ndarray:
        """(n, n) bool, symmetric: robots i and j touch now (a MuJoCo contact between any of
        their geoms: chassis, wheels, pads)."""
        out = np.zeros((self.n, self.n), dtype=bool)
        pairs = self.world.contacts().robot_robot()  # the world's one reader of robot contacts
        out[pairs[:, 0], pairs[:, 1]] = True
        out[pairs[:, 1], pairs[:, 0]] = True
        return out

    def hitch(self, i: int, r: int, cos: float, sin: float) -> None:
        """Switch on the hitch (robot i, resource r): a ball joint at the robot's `HITCH`
        point, matched to the point of the resource that lies there with the robot at rest
        on the floor where it is now (its position and yaw (cos, sin), the rest height and tilt
        measured once at build) and the resource upright where it is. Only the point is
        held: the robot turns freely about it and the resource swings about it."""
        robot = self.robot_qpos()[i]
        res = self.resource_qpos()[r]
        yaw = np.arctan2(sin, cos)
        q1 = np.empty(4)
        mujoco.mju_mulQuat(q1, np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]), self._rest_tilt)
        point = np.empty(3)
        mujoco.mju_rotVecQuat(point, CHASSIS_OFFSET + HITCH, q1)
        point += (robot[0], robot[1], self._rest_height)
        w, z = res[3], res[6]
        res_yaw = 2.0 * np.arctan2(z, w)  # an upright resource: its yaw only
        local = np.empty(3)
        mujoco.mju_rotVecQuat(
            local, point - (res[0], res[1], RESOURCE_REST_Z),
            np.array([np.cos(res_yaw / 2), 0.0, 0.0, -np.sin(res_yaw / 2)]),
        )
        eq = self.eq_ids[i, r]
        # Connect data: the anchor in body1's frame (3), the same point in body2's frame (3).
        self.model.eq_data[eq, 0:3] = 0.0  # the hitch body's origin
        self.model.eq_data[eq, 3:6] = local
        self.data.eq_active[eq] = 1
        self.set_pads(np.array([i]), gripping=True)

    def set_pads(self, robots: np.ndarray, gripping: bool) -> None:
        """A gripping robot's pad folds away (collides with nothing) so that the robot turns
        freely under its hitch; it is back when the robot lets go."""
        pads = self._pad_geoms[robots]
        contype, conaffinity = (0, 0) if gripping else self._pad_collision
        self.model.geom_contype[pads] = contype
        self.model.geom_conaffinity[pads] = conaffinity

    def _measure_rest_pose(self, model: mujoco.MjModel, n: int, R: int) -> None:
        """The height and tilt (quaternion, yaw removed) of a robot at rest on the floor,
        from the physics: robot 0 settles alone on a scratch MjData (the others and the
        resources are held high above the arena, out of contact)."""
        data = mujoco.MjData(model)
        robots = data.qpos[self._robot_q].reshape(n, QPOS_PER_ROBOT)
        robots[:, 0] = 2.0 * np.arange(n)
        robots[:, 2] = 10.0
        robots[0, 2] = 0.0
        robots[:, 3] = 1.0
        res = data.qpos[self._res_q].reshape(R, QPOS_PER_RESOURCE)
        res[:, 0] = 2.0 * np.arange(R)
        res[:, 2] = 20.0
        res[:, 3] = 1.0
        mujoco.mj_step(model, data, nstep=60)
        quat = robots[0, 3:7] / np.linalg.norm(robots[0, 3:7])
        w, x, y, z = quat
        yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        unyaw = np.array([np.cos(yaw / 2), 0.0, 0.0, -np.sin(yaw / 2)])
        self._rest_tilt = np.empty(4)
        mujoco.mju_mulQuat(self._rest_tilt, unyaw, quat)
        self._rest_height = float(robots[0, 2])
