"""Composing a world from MJCF pieces, compiling it once, and stepping it.

MJCF is data: robots live in `agents/*.xml`, the arena in `assets/arena.xml`. This
module only attaches named copies with `dm_control.mjcf`, compiles the result to a
`mujoco.MjModel` once per env, and caches every id and index array the envs need, so
that the per-step work is a handful of numpy operations and one `mj_step(nstep=k)`.

Contact bits (contype/conaffinity) used by every piece:
    1  robot bodies        2  walls and obstacles        4  floor, wheels and free objects
"""

from __future__ import annotations

import os

# iso-mj never renders through dm_control (replays go through Rerun); without this,
# importing dm_control probes GLFW and warns on every headless machine.
os.environ.setdefault("MUJOCO_GL", "disable")

from dataclasses import dataclass, field  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from dm_control import mjcf  # noqa: E402

from iso_mj.resources import agent_xml, asset_path

# What the other side of a robot's contact is; envs read these from World.geom_kind.
KIND_NONE = 0  # floor and anything a robot may touch without it counting
KIND_ROBOT = 1
KIND_STATIC = 2  # walls and obstacles
KIND_RESOURCE = 3
KIND_INTRUDER = 4
KIND_DEPOT = 5

ROBOT_PREFIX = "robot"

class PhysicsError(RuntimeError):
    """A step went wrong in MuJoCo: non-finite state, a MuJoCo warning, or a robot outside the walls.

    Like dm_control's ``PhysicsError``: raised by ``World.step`` (once per env step, after all
    substeps), never swallowed. ``world`` and ``step`` are filled in by the env that stepped
    (``MujocoParallelEnv.step``), ``warning`` names the MuJoCo warning (``mjWARN_BADQACC``)
    or the check that failed (``non-finite state``, ``robot outside the arena``).
    """

    def __init__(self, warning: str, detail: str, world: str | None = None, step: int | None = None):
        self.warning, self.detail, self.world, self.step = warning, detail, world, step
        super().__init__(str(self))

    def at(self, world: str, step: int) -> "PhysicsError":
        """The same error, located: which world, at which env step."""
        return PhysicsError(self.warning, self.detail, world, step)

    def __str__(self) -> str:
        where = f"{self.world or 'world'}: physics failed at env step {self.step}" if self.step is not None else \
            f"{self.world or 'world'}: physics failed"
        return (f"{where}: {self.warning} ({self.detail}); the episode cannot go on. The config asks for more "
                "than MuJoCo can resolve: use a smaller timestep, forces or speeds, or masses closer to the robots'")


# --------------------------------------------------------------------------- building


def make_arena(size: float, timestep: float) -> mjcf.RootElement:
    """The shared arena (floor + four walls) resized to a `size` x `size` square."""
    arena = mjcf.from_path(str(asset_path("arena.xml")))
    arena.option.timestep = timestep
    half = size / 2.0
    arena.find("geom", "floor").size = [half, half, 0.1]
    thickness = 0.1
    for name, pos, extent in (
        ("wall_north", (0.0, half + thickness, 0.5), (half, thickness, 0.5)),
        ("wall_south", (0.0, -half - thickness, 0.5), (half, thickness, 0.5)),
        ("wall_east", (half + thickness, 0.0, 0.5), (thickness, half + 2 * thickness, 0.5)),
        ("wall_west", (-half - thickness, 0.0, 0.5), (thickness, half + 2 * thickness, 0.5)),
    ):
        wall = arena.find("geom", name)
        wall.pos, wall.size = pos, extent
    return arena


def attach_robots(arena: mjcf.RootElement, robot_file: str, n: int, rgba: list[float] | None = None) -> list[str]:
    """Attach `n` named copies (`robot_0`, `robot_1`, ...) of `agents/<robot_file>` at the origin.

    Robots are placed by their joints at reset, so every attachment frame sits at the
    origin and a point mass's slide-joint qpos is its world position.
    """
    names = []
    for i in range(n):
        robot = mjcf.from_path(str(agent_xml(robot_file)))
        robot.model = f"{ROBOT_PREFIX}_{i}"
        if rgba is not None:
            for geom in robot.find_all("geom"):
                if geom.name in ("shell", "chassis"):
                    geom.rgba = rgba
        arena.worldbody.attach(robot)
        names.append(robot.model)
    return names


def add_mocap_markers(
    arena: mjcf.RootElement,
    prefix: str,
    sizes: list[float],
    *,
    geom_type: str = "cylinder",
    height: float = 0.5,
    rgba: tuple[float, float, float, float] = (0.45, 0.35, 0.3, 1.0),
    collides: bool = True,
    mesh: str | None = None,
) -> list[str]:
    """Add mocap bodies `<prefix>_<i>` each with one geom, moved at reset through `data.mocap_pos`.

    Colliding markers are obstacles (contact bit 2); the others are visual only (targets,
    zones), with contype = conaffinity = 0 so they cost the collision pass nothing.
    `mesh` names a file in `assets/meshes/` (e.g. "zone_ring.stl", unit radius) used for
    visual markers instead of a primitive, scaled to each marker's size.
    """
    names = []
    for i, size in enumerate(sizes):
        name = f"{prefix}_{i}"
        body = arena.worldbody.add("body", name=name, mocap="true", pos=[0.0, 0.0, height / 2.0])
        bits = (2, 1) if collides else (0, 0)
        common = dict(name=name, rgba=list(rgba), contype=bits[0], conaffinity=bits[1], group=1 if collides else 2)
        if mesh is not None:
            body.add("geom", type="mesh", mesh=mesh_asset(arena, mesh, scale=size), **common)
        else:
            geom_size = [size, height / 2.0] if geom_type == "cylinder" else [size]
            body.add("geom", type=geom_type, size=geom_size, **common)
        names.append(name)
    return names


def mesh_asset(arena: mjcf.RootElement, file: str, scale: float = 1.0) -> str:
    """The name of a mesh asset for `assets/meshes/<file>` at `scale`, added once per scale."""
    name = f"{file.rsplit('.', 1)[0]}_{scale:g}".replace(".", "_")
    if arena.find("mesh", name) is None:
        arena.asset.add("mesh", name=name, file=str(asset_path(f"meshes/{file}")), scale=[scale, scale, 1.0])
    return name


# --------------------------------------------------------------------------- the compiled world


@dataclass
class ContactPairs:
    """Contacts of one instant that involve a robot, one row per robot side.

    `robot[k]` touches geom `other_geom[k]`, whose kind is `other_kind[k]` (a KIND_* code)
    and, when that geom is another robot's, `other_robot[k]` is that robot (else -1).
    """

    robot: np.ndarray
    other_geom: np.ndarray
    other_kind: np.ndarray
    other_robot: np.ndarray

    def robot_robot(self) -> np.ndarray:
        """Unordered robot pairs in contact, shape (k, 2), each pair once with i < j."""
        mask = self.other_robot > self.robot
        return np.stack([self.robot[mask], self.other_robot[mask]], axis=1)


@dataclass
class World:
    """A compiled MuJoCo world: model, data, and the ids cached at build."""

    model: mujoco.MjModel
    data: mujoco.MjData
    frame_skip: int
    robot_names: list[str]
    geom_owner: np.ndarray  # (ngeom,) robot index owning the geom, or -1
    geom_kind: np.ndarray  # (ngeom,) KIND_* of the geom
    robot_body_ids: np.ndarray  # (n,) the body called <robot>/body
    mocap_ids: dict[str, np.ndarray] = field(default_factory=dict)  # prefix -> (k,) mocap indices
    # |x|, |y| a robot's centre may reach: the walls' outer face (inf for an arena without walls).
    robot_bound: float = np.inf

    def __post_init__(self) -> None:
        self._warnings = self.data.warning.number  # a live view of MuJoCo's warning counters
        # The robots' (x, y) as a live strided view of data.xpos when their body ids are evenly
        # spaced (they are: robots are attached in order), else None to index each time.
        ids = self.robot_body_ids
        self._robot_xy: np.ndarray | None = None
        step = int(ids[1] - ids[0]) if len(ids) > 1 else 1
        if len(ids) and step > 0 and np.array_equal(ids, ids[0] + step * np.arange(len(ids))):
            self._robot_xy = self.data.xpos[int(ids[0]) : int(ids[-1]) + 1 : step, :2]

    @property
    def n_robots(self) -> int:
        return len(self.robot_names)

    def step(self, ctrl: np.ndarray) -> None:
        """Write all actuator commands as one array, advance `frame_skip` physics steps, then
        check them (`check_physics`): PhysicsError if they went wrong."""
        self.data.ctrl[:] = ctrl
        mujoco.mj_step(self.model, self.data, nstep=self.frame_skip)
        self.check_physics()

    def check_physics(self) -> None:
        """PhysicsError if a MuJoCo warning was raised since the last reset (mjWARN_BADQACC:
        MuJoCo silently reset the state; mjWARN_CONTACTFULL: contacts were dropped; ...), the
        state is not finite, or a robot's centre is beyond the walls' outer face.

        Once per env step, not per substep (MuJoCo's warning counters persist until a reset,
        so nothing is missed): MuJoCo's own mj_checkPos / mj_checkVel on the final state (a
        NaN, inf or huge value sets mjWARN_BADQPOS / BADQVEL, as it does at every substep),
        one read of the warning counters and one bound on the robots' positions;
        a few us in all (measured in tools-free micro-timings on this 2-core machine)."""
        mujoco.mj_checkPos(self.model, self.data)
        mujoco.mj_checkVel(self.model, self.data)
        if any(self._warnings.tolist()):
            code = int(np.flatnonzero(self._warnings)[0])
            name = mujoco.mjtWarning(code).name
            info = int(self.data.warning[code].lastinfo)
            raise PhysicsError(name, f"at DOF {info}" if name.startswith("mjWARN_BADQ") else f"MuJoCo's info {info}")
        if self.robot_bound < np.inf and len(self.robot_body_ids):
            xy = self._robot_xy if self._robot_xy is not None else self.data.xpos[self.robot_body_ids, :2]
            # Builtin min/max over one .tolist() (~1 us at n = 10) rather than two numpy
            # reductions (~3 us each in call overhead alone).
            flat = xy.ravel().tolist()
            if max(flat) > self.robot_bound or -min(flat) > self.robot_bound:
                xy = self.data.xpos[self.robot_body_ids, :2]
                i = int(np.argmax(np.abs(xy).max(axis=1)))
                raise PhysicsError(
                    "robot outside the arena",
                    f"{self.robot_names[i]} at ({xy[i, 0]:.2f}, {xy[i, 1]:.2f}) m, beyond the walls at "
                    f"+-{self.robot_bound:.2f} m",
                )

    def contacts(self) -> ContactPairs:
        """The current robot contacts, read from `data.contact` with numpy."""
        if self.data.ncon == 0:
            empty = np.empty(0, dtype=np.int64)
            return ContactPairs(empty, empty, empty, empty)
        geoms = self.data.contact.geom  # (ncon, 2)
        owners = self.geom_owner[geoms]
        # Both orientations, then keep the rows whose first side is a robot.
        first_owner = np.concatenate([owners[:, 0], owners[:, 1]])
        other = np.concatenate([geoms[:, 1], geoms[:, 0]])
        keep = first_owner >= 0
        other = other[keep]
        return ContactPairs(
            robot=first_owner[keep],
            other_geom=other,
            other_kind=self.geom_kind[other],
            other_robot=self.geom_owner[other],
        )

    def touching(self, counted: np.ndarray) -> np.ndarray:
        """(n_robots, ngeom) bool: robot i touches geom g now, for geoms with `counted[g]`.

        The hot path of every contact-based reward: empty contact lists (the common case
        for point masses, which never touch the floor) cost one attribute read.
        """
        out = np.zeros((len(self.robot_names), self.model.ngeom), dtype=bool)
        if self.data.ncon:
            geoms = self.data.contact.geom
            owners = self.geom_owner[geoms]
            for a, b in ((0, 1), (1, 0)):
                hit = (owners[:, a] >= 0) & counted[geoms[:, b]]
                out[owners[hit, a], geoms[hit, b]] = True
        return out

    def ids(self, objtype: str, names: list[str]) -> np.ndarray:
        """Ids of named objects (`"body"`, `"geom"`, `"joint"`, `"actuator"`, `"site"`), resolved once."""
        lookup = getattr(self.model, objtype)
        return np.array([lookup(name).id for name in names], dtype=np.int64)

    def joint_qpos_adr(self, names: list[str]) -> np.ndarray:
        """qpos addresses of named joints."""
        return np.array([self.model.joint(name).qposadr[0] for name in names], dtype=np.int64)

    def joint_dof_adr(self, names: list[str]) -> np.ndarray:
        """qvel addresses of named joints."""
        return np.array([self.model.joint(name).dofadr[0] for name in names], dtype=np.int64)


class ContactOnsets:
    """Which robot-geom contacts began since the previous env step.

    A collision is the onset of a contact: robots pressed together stay in contact for
    many steps and must be penalised once. `counted[g]` selects the geoms that count.
    """

    def __init__(self, world: World, counted: np.ndarray):
        self.world = world
        self.counted = counted
        self.touching = np.zeros((world.n_robots, world.model.ngeom), dtype=bool)

    def reset(self) -> None:
        self.touching[:] = False

    def update(self) -> np.ndarray | None:
        """(n_robots, ngeom) bool of contacts new this step, or None when there are none."""
        if self.world.data.ncon == 0:  # the common case: nothing touches, nothing to do
            if self.touching.any():
                self.touching[:] = False
            return None
        now = self.world.touching(self.counted)
        new = now & ~self.touching
        self.touching = now
        return new if new.any() else None


def compile_world(
    arena: mjcf.RootElement,
    robot_names: list[str],
    frame_skip: int,
    kinds: dict[str, int] | None = None,
    mocap_prefixes: tuple[str, ...] = (),
) -> World:
    """Compile the composed MJCF once and cache geom ownership and kinds.

    `kinds` maps a geom-name prefix to a KIND_* code (walls and `obstacle_*` are
    KIND_STATIC by default); geoms of robot `robot_i` are owned by robot i.
    """
    model = mujoco.MjModel.from_xml_string(arena.to_xml_string(), arena.get_assets())
    data = mujoco.MjData(model)
    kinds = {"wall_": KIND_STATIC, "obstacle_": KIND_STATIC, **(kinds or {})}
    owner = np.full(model.ngeom, -1, dtype=np.int64)
    kind = np.full(model.ngeom, KIND_NONE, dtype=np.int64)
    robot_index = {name: i for i, name in enumerate(robot_names)}
    for g in range(model.ngeom):
        name = model.geom(g).name
        prefix, _, _ = name.partition("/")
        if prefix in robot_index:
            owner[g] = robot_index[prefix]
            kind[g] = KIND_ROBOT
            continue
        for start, code in kinds.items():
            if name.startswith(start):
                kind[g] = code
    try:
        east = model.geom("wall_east").id
        bound = float(model.geom_pos[east, 0] + model.geom_size[east, 0])  # the walls' outer face
    except KeyError:
        bound = np.inf
    world = World(
        model=model,
        data=data,
        frame_skip=frame_skip,
        robot_names=list(robot_names),
        geom_owner=owner,
        geom_kind=kind,
        robot_body_ids=np.array([model.body(f"{r}/body").id for r in robot_names], dtype=np.int64),
        robot_bound=bound,
    )
    for prefix in mocap_prefixes:
        bodies = [model.body(b).id for b in range(model.nbody) if model.body(b).name.startswith(f"{prefix}_")]
        world.mocap_ids[prefix] = model.body_mocapid[np.array(bodies, dtype=np.int64)] if bodies else np.empty(0, np.int64)
    return world
