"""The physics of defense: MJCF composition, cached ids and named accessors.

Defenders are attached first, then intruders, so every slide joint sits in one block:
qpos[0 : 2(n + m)] holds (x, y) of every body in order, and the same for qvel and ctrl.
The task (task.py) reads them through the complex views `qpos_z` and `qvel_z` (x + iy per
body) and the contact query `touching()`, never by hand.
"""

from __future__ import annotations

import numpy as np
from dm_control import mjcf

from iso_mj.config import DefenseConfig
from iso_mj.resources import agent_xml
from iso_mj.sim import KIND_INTRUDER, add_mocap_markers, attach_robots, compile_world, make_arena
from iso_mj.worlds.layout import contiguous_block

BODY_RADIUS = 0.25  # defenders and intruders alike
INTRUDER_PREFIX = "intruder"


class DefensePhysics:
    """The compiled defense world: n defenders (`agents/point_mass_force.xml`) and m scripted
    intruders (`agents/intruder.xml`), force-driven point masses, plus the base and ring
    markers (visual mocap bodies without contacts)."""

    def __init__(self, cfg: DefenseConfig):
        n, m = cfg.n_agents, cfg.n_intruders
        arena = make_arena(cfg.arena_size, cfg.timestep)
        names = attach_robots(arena, "point_mass_force.xml", n)
        self.intruder_names = _attach_intruders(arena, m, cfg.capture_margin)
        add_mocap_markers(arena, "base", [cfg.base_radius], height=0.02, rgba=(0.95, 0.8, 0.2, 0.6), collides=False)
        add_mocap_markers(arena, "ring", [cfg.ring_radius], height=0.01, rgba=(0.95, 0.8, 0.2, 0.12), collides=False)
        world = compile_world(arena, names, cfg.frame_skip, kinds={f"{INTRUDER_PREFIX}_": KIND_INTRUDER})
        model = world.model
        model.opt.timestep = cfg.timestep
        self.world, self.model, self.data = world, model, world.data

        bodies = names + self.intruder_names
        qpos = np.stack([world.joint_qpos_adr([f"{b}/slide_{a}" for b in bodies]) for a in "xy"], axis=1)
        dofs = np.stack([world.joint_dof_adr([f"{b}/slide_{a}" for b in bodies]) for a in "xy"], axis=1)
        acts = np.stack([world.ids("actuator", [f"{b}/drive_{a}" for b in bodies]) for a in "xy"], axis=1)
        qpos_slice = contiguous_block(qpos, "defense slide joints' qpos")
        qvel_slice = contiguous_block(dofs, "defense slide joints' qvel")
        contiguous_block(acts, "defense actuators", start=0)  # ctrl[0 : 2(n + m)] in body order
        # Persistent complex views of the MuJoCo buffers (they never move): [k] = x + iy of body k.
        self.qpos_z = world.data.qpos[qpos_slice].view(np.complex128)
        self.qvel_z = world.data.qvel[qvel_slice].view(np.complex128)
        self._intruder_geoms = world.ids("geom", [f"{b}/shell" for b in self.intruder_names])
        self._intruder_geom_mask = np.zeros(model.ngeom, dtype=bool)
        self._intruder_geom_mask[self._intruder_geoms] = True

        # Forces and damping from the config: speed at a unit command = force / damping.
        model.actuator_gear[acts[:n].ravel(), 0] = cfg.max_force
        model.dof_damping[dofs[:n].ravel()] = cfg.max_force / cfg.max_speed
        model.actuator_gear[acts[n:].ravel(), 0] = cfg.intruder_force
        model.dof_damping[dofs[n:].ravel()] = cfg.intruder_force / cfg.intruder_speed

    def touching(self) -> np.ndarray | None:
        """(n, m) bool: defender i's geom touches intruder j's (a MuJoCo contact now), or None
        when no contact involves an intruder (the common case, found without building it)."""
        data = self.data
        if not (data.ncon and self._intruder_geom_mask[data.contact.geom].any()):
            return None
        return self.world.touching(self._intruder_geom_mask)[:, self._intruder_geoms]


def _attach_intruders(arena: mjcf.RootElement, m: int, margin: float) -> list[str]:
    """Attach `m` named copies `intruder_<j>` of `agents/intruder.xml` at the origin."""
    names = []
    for j in range(m):
        body = mjcf.from_path(str(agent_xml("intruder.xml")))
        body.model = f"{INTRUDER_PREFIX}_{j}"
        shell = body.find("geom", "shell")
        shell.margin = shell.gap = margin  # listed as a contact from `margin` away, no force until touch
        arena.worldbody.attach(body)
        names.append(body.model)
    return names
