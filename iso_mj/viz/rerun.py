"""Replays in Rerun (.rrd files), recorded off-screen: the only module that imports rerun.

A `ReplayRecorder` is a subscriber. A runner or the CLI hands it what happened
(`on_reset`, `on_step`, `log_intents`, `log_attention`, `log_metrics`); learners never
import it. It writes through a file sink only: no viewer, no display, no socket (the
SDK's usage analytics live in the viewer, which is never started here). Only
`iso-mj replay` starts a viewer, through `viewer_command`: bound to 127.0.0.1 and with
Rerun's analytics switched off (a private analytics config that says so), so nothing
listens beyond this machine and no usage event is recorded or sent.

Entity paths (Rerun's hierarchy; metric names map onto it directly):

    world                          ViewCoordinates RIGHT_HAND_Z_UP (metres, MuJoCo's axes)
    world/static/<geom>            Mesh3D of each geom fixed to the world (floor, walls), in world frame
    world/bodies/<body>            Transform3D per env step of each moving body (robots, mocap
                                   obstacles and targets, resources, intruders), from xpos / xquat
    world/bodies/<body>/<geom>     Mesh3D of the body's geoms, in the body's frame (static)
    world/trails                   LineStrips3D: each robot's last `trail_length` positions
    world/targets, world/<extra>   Points3D of env attributes (goals, resources, ...) when they change
    world/events/<event>           Points3D where an event happened (collisions, targets_reached, ...)
    world/intent                   AnnotationContext: the world's intent names and colours
    world/intent/true              Points3D above each robot, class id = true intent
    world/intent/predicted         Points3D, class id = arg-max of the predicted distribution
    world/attention                LineStrips3D, edges j -> i with weight above a threshold
    events                         TextLog of the events, one line each
    camera/overview                EncodedImage (JPEG) per env step of `env.render()`, the arena
                                   from above, when the recorder is made with camera=True
    reward/team, reward/robot_<i>, reward/<term>   Scalars per env step
    intent/prob/robot_<i>/<Name>, intent/step_accuracy   Scalars
    <any metric name>              Scalars from `log_metrics` (eval/tsr, agea/weight/agent_3, ...)

Timelines: `step` (env steps since the recording began, over all its episodes) and
`episode` (the episode's index). The state after a reset is logged at the step count
so far, so it shares its `step` with the last frame of the episode before it.

`TrainingLog` is the runner's subscriber for training scalars (eval/tsr, eval/acr,
intent/accuracy, agea/...) on an `env_steps` timeline, in an .rrd of their own.

Per-step data is buffered in numpy and sent as columns (`send_columns`) every
`flush_every` steps (or `flush_seconds`), at each episode's end and on close, then
flushed to the file. The file is written atomically: the recording goes to
`partial_path(path)` (`<name>.partial.rrd` beside it) and is renamed over `path` only when
it closes cleanly, so an existing replay is never replaced by half of a new one. A
recording killed mid-way (or ended by an error) leaves `path` as it was and what it had
flushed (`flushed_steps`) readable in the partial file, which the next recording of the
same path replaces.
"""

from __future__ import annotations

import os
import shutil
import sys
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import mujoco
import numpy as np
import rerun as rr
import trimesh

from iso_mj.atomic import check_output_file, finish_partial, partial_path
from iso_mj.experiment.evaluation import reset_episode
from iso_mj.worlds import WORLDS, WorldSpec
from iso_mj.worlds.rewards import RETURN_PREFIX
from iso_mj.worlds.spec import info_value

# Intent class colours (RGB), in the order of a world's intent names.
INTENT_COLOURS = (
    (66, 133, 244), (234, 67, 53), (251, 188, 5), (52, 168, 83), (171, 71, 188), (0, 172, 193),
)
TRAIL_LENGTH = 30
_EPISODE_STAT_TOTALS = ("return", "success", "failure")
_PLANE_HALF_EXTENT = 50.0  # a MuJoCo plane of size 0 is infinite; draw it this large


def check_output_path(path: str | os.PathLike) -> Path:
    """The .rrd path to write, checked before anything is written: ValueError or OSError naming it."""
    return check_output_file(path, (".rrd",), "replay")


# --------------------------------------------------------------------------- scene from the compiled model


def _rgba(model: mujoco.MjModel, g: int) -> np.ndarray:
    """The geom's colour as MuJoCo shows it: the material's (times its texture's mean) or the geom's."""
    mat = int(model.geom_matid[g])
    if mat < 0:
        return np.asarray(model.geom_rgba[g], dtype=float)
    rgba = np.asarray(model.mat_rgba[mat], dtype=float).copy()
    tex = next((int(t) for t in np.atleast_1d(model.mat_texid[mat]) if t >= 0), -1)
    if tex >= 0:
        adr, w, h, c = model.tex_adr[tex], model.tex_width[tex], model.tex_height[tex], model.tex_nchannel[tex]
        pixels = np.asarray(model.tex_data[adr : adr + w * h * c], dtype=float).reshape(-1, c)
        rgba[: min(3, c)] *= pixels[:, :3].mean(axis=0) / 255.0
    return rgba


def geom_mesh(model: mujoco.MjModel, g: int) -> trimesh.Trimesh | None:
    """A trimesh of geom `g` in its own frame (metres), or None for kinds not drawn (hfield, sdf)."""
    kind, size = int(model.geom_type[g]), np.asarray(model.geom_size[g], dtype=float)
    G = mujoco.mjtGeom
    if kind == G.mjGEOM_PLANE:
        hx = size[0] if size[0] > 0 else _PLANE_HALF_EXTENT
        hy = size[1] if size[1] > 0 else _PLANE_HALF_EXTENT
        vertices = np.array([[-hx, -hy, 0.0], [hx, -hy, 0.0], [hx, hy, 0.0], [-hx, hy, 0.0]])
        return trimesh.Trimesh(vertices, np.array([[0, 1, 2], [0, 2, 3]]), process=False)
    if kind == G.mjGEOM_SPHERE:
        return trimesh.creation.icosphere(subdivisions=2, radius=size[0])
    if kind == G.mjGEOM_ELLIPSOID:
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        mesh.apply_scale(size[:3])
        return mesh
    if kind == G.mjGEOM_CAPSULE:
        return trimesh.creation.capsule(height=2.0 * size[1], radius=size[0], count=[16, 16])
    if kind == G.mjGEOM_CYLINDER:
        return trimesh.creation.cylinder(radius=size[0], height=2.0 * size[1], sections=24)
    if kind == G.mjGEOM_BOX:
        return trimesh.creation.box(extents=2.0 * size[:3])
    if kind == G.mjGEOM_MESH:
        m = int(model.geom_dataid[g])
        v0, nv = model.mesh_vertadr[m], model.mesh_vertnum[m]
        f0, nf = model.mesh_faceadr[m], model.mesh_facenum[m]
        return trimesh.Trimesh(model.mesh_vert[v0 : v0 + nv].copy(), model.mesh_face[f0 : f0 + nf].copy(), process=False)
    return None


def _pose_matrix(pos: np.ndarray, quat_wxyz: np.ndarray) -> np.ndarray:
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat_wxyz, dtype=float))
    out = np.eye(4)
    out[:3, :3] = mat.reshape(3, 3)
    out[:3, 3] = pos
    return out


def _mesh3d(mesh: trimesh.Trimesh, rgba: np.ndarray) -> rr.Mesh3D:
    return rr.Mesh3D(
        vertex_positions=np.asarray(mesh.vertices, dtype=np.float32),
        triangle_indices=np.asarray(mesh.faces, dtype=np.uint32),
        vertex_normals=np.asarray(mesh.vertex_normals, dtype=np.float32),
        albedo_factor=np.clip(rgba, 0.0, 1.0),
    )


def _part(name: str) -> str:
    return rr.escape_entity_path_part(name)


def body_entity_paths(names: Sequence[str]) -> list[str]:
    """`world/bodies/<name>` for each body, MJCF prefixes (`robot_0/body`) kept as levels.

    Rerun composes transforms down the hierarchy, so a body's path must never lie under
    another body's: such a name is escaped into one level instead.
    """
    split = ["world/bodies/" + "/".join(_part(p) for p in name.split("/") if p) for name in names]
    taken = set(split)
    out = []
    for name, path in zip(names, split):
        parts = path.split("/")
        ancestors = {"/".join(parts[:k]) for k in range(3, len(parts))}
        out.append(f"world/bodies/{_part(name)}" if ancestors & taken else path)
    return out


class SceneLayout:
    """Which bodies move, their entity paths, and each geom's entity; read once from the model."""

    def __init__(self, model: mujoco.MjModel, robot_names: Sequence[str], robot_body_ids: np.ndarray):
        body_names = [model.body(b).name or f"body_{b}" for b in range(model.nbody)]
        has_geoms = np.bincount(model.geom_bodyid, minlength=model.nbody) > 0
        # A body moves unless it is welded to the world; mocap bodies are their own weld roots.
        moves = (np.asarray(model.body_weldid) != 0) | (np.asarray(model.body_mocapid) >= 0)
        moves[0] = False
        self.body_ids = np.flatnonzero(moves & has_geoms)
        self.body_names = [body_names[b] for b in self.body_ids]
        self.body_paths = body_entity_paths(self.body_names)
        path_of_body = dict(zip(self.body_ids.tolist(), self.body_paths))
        self.robot_names = list(robot_names)
        self.robot_body_ids = np.asarray(robot_body_ids, dtype=np.int64)
        taken = set(self.body_paths)
        self.static_geoms: list[tuple[int, str]] = []
        self.body_geoms: list[tuple[int, str]] = []
        for g in range(model.ngeom):
            name = model.geom(g).name or f"geom_{g}"
            b = int(model.geom_bodyid[g])
            if b in path_of_body:
                prefix = body_names[b].rsplit("/", 1)[0] + "/" if "/" in body_names[b] else ""
                path = f"{path_of_body[b]}/{_part(name.removeprefix(prefix))}"
                if any(p == path or p.startswith(path + "/") for p in taken):
                    path = f"{path_of_body[b]}/geom_{g}"
                self.body_geoms.append((g, path))
            elif not moves[model.body_weldid[b]]:
                self.static_geoms.append((g, f"world/static/{_part(name)}"))


# --------------------------------------------------------------------------- the recorder


class ReplayRecorder:
    """Writes one .rrd replay of an env; see the module docstring for what goes where.

        with ReplayRecorder("replay.rrd", env) as rec:
            obs, infos = env.reset(seed=0)
            rec.on_reset(env, infos)
            while env.agents:
                obs, rewards, term, trunc, infos = env.step(policy(env))
                rec.on_step(env, rewards, infos)

    The path is checked before anything is written (ValueError / PermissionError naming it).
    """

    def __init__(
        self,
        path: str | os.PathLike,
        env: Any,
        *,
        application_id: str = "iso-mj",
        recording_id: str | None = None,
        flush_every: int = 200,
        flush_seconds: float = 1.0,
        trail_length: int = TRAIL_LENGTH,
        intent_names: Sequence[str] | None = None,
        camera: bool = False,
        jpeg_quality: int = 75,
    ):
        self.path = check_output_path(path)
        if flush_every < 1:
            raise ValueError(f"flush_every must be >= 1, got {flush_every}")
        if camera and getattr(env, "render_mode", None) != "rgb_array":
            raise ValueError("a camera stream needs an env that renders: make it with render_mode='rgb_array' "
                             f"(this one has render_mode={getattr(env, 'render_mode', None)!r})")
        if not 1 <= jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality must be in [1, 100], got {jpeg_quality}")
        self.camera, self.jpeg_quality = camera, jpeg_quality
        if trail_length < 2:
            raise ValueError(f"trail_length must be >= 2, got {trail_length}")
        self.env = env
        self.flush_every, self.flush_seconds, self.trail_length = flush_every, flush_seconds, trail_length
        self.scene = SceneLayout(env.model, env.world.robot_names, env.world.robot_body_ids)
        self.n = len(self.scene.robot_names)
        self.intent_names = tuple(intent_names if intent_names is not None else getattr(env, "intents", ()))
        self.step = 0  # env steps recorded so far (the `step` timeline)
        self.episode = -1  # index of the current episode (the `episode` timeline)
        self.flushed_steps = 0  # steps whose data has reached the file
        self._episode_step = 0
        self._last_stats: dict[str, float] = {}
        self._last_points: dict[str, np.ndarray] = {}
        self._point_sources: list[tuple[str, str]] = []  # (entity name, env attribute), found at reset
        self._robot_index = {name: i for i, name in enumerate(self.scene.robot_names)}
        self._prev_infos: Mapping[str, Mapping[str, Any]] = {}
        self._last_pose: tuple[np.ndarray, np.ndarray, int] | None = None
        self._trail: list[np.ndarray] = []  # robot positions of this episode (the tail after a flush)
        self._annotated = False
        self._closed = False
        self._clear_buffers()
        self._last_flush = time.monotonic()

        self.rec = rr.RecordingStream(application_id, recording_id=recording_id)
        if not self.rec.is_enabled():
            raise RuntimeError(
                "Rerun logging is switched off (RERUN=off in the environment), so no replay would be "
                f"written to {str(self.path)!r}; unset RERUN or set RERUN=on"
            )
        self.rec.set_log_tick_enabled(False)
        self.rec.set_log_time_enabled(False)
        self.partial = partial_path(self.path)  # renamed to self.path by a clean close()
        self.rec.save(str(self.partial))
        self.rec.send_recording_name(f"{getattr(env, 'name', 'env')} n={self.n}")
        self._log_scene()
        self.rec.flush()

    # ------------------------------------------------------------------ context manager

    def __enter__(self) -> "ReplayRecorder":
        return self

    def __exit__(self, exc_type: type | None, *exc: object) -> None:
        self.close(complete=exc_type is None)

    def close(self, complete: bool = True) -> None:
        """Send what is buffered, flush, finish the file (its footer) and, when `complete`,
        rename it over `path`; otherwise (an error ended the recording) keep `path` as it was
        and the recording in `partial`. Idempotent."""
        if self._closed:
            return
        self.flush()
        self.rec.disconnect()
        self._closed = True
        if complete:
            finish_partial(self.partial, self.path)

    # ------------------------------------------------------------------ scene (static)

    def _log_scene(self) -> None:
        rec, model, scene = self.rec, self.env.model, self.scene
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)  # the fixed geoms' world poses (they never move)
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for g, path in scene.static_geoms:
            mesh = geom_mesh(model, g)
            if mesh is None:
                continue
            pose = np.eye(4)
            pose[:3, :3] = data.geom_xmat[g].reshape(3, 3)
            pose[:3, 3] = data.geom_xpos[g]
            mesh.apply_transform(pose)
            rec.log(path, _mesh3d(mesh, _rgba(model, g)), static=True)
        for g, path in scene.body_geoms:
            mesh = geom_mesh(model, g)
            if mesh is None:
                continue
            mesh.apply_transform(_pose_matrix(model.geom_pos[g], model.geom_quat[g]))
            rec.log(path, _mesh3d(mesh, _rgba(model, g)), static=True)
        rec.log(
            "world/trails",
            rr.LineStrips3D.from_fields(labels=scene.robot_names, colors=_robot_colours(self.n), radii=0.03),
            static=True,
        )
        if self.intent_names:
            self._log_annotation()

    def _log_annotation(self) -> None:
        if self._annotated:
            return
        classes = [
            rr.ClassDescription(info=rr.AnnotationInfo(id=k, label=name, color=INTENT_COLOURS[k % len(INTENT_COLOURS)]))
            for k, name in enumerate(self.intent_names)
        ]
        self.rec.log("world/intent", rr.AnnotationContext(classes), static=True)
        self.rec.log("world/intent/true", rr.Points3D.from_fields(radii=0.12), static=True)
        self.rec.log("world/intent/predicted", rr.Points3D.from_fields(radii=0.18), static=True)
        self._annotated = True

    # ------------------------------------------------------------------ per step

    def _clear_buffers(self) -> None:
        self._steps: list[int] = []
        self._episodes: list[int] = []
        self._pos: list[np.ndarray] = []
        self._quat: list[np.ndarray] = []
        self._trail_index: list[int] = []
        self._reward_rows: list[tuple[int, int, np.ndarray, dict[str, float]]] = []
        self._event_text: list[tuple[int, int, str]] = []
        self._event_points: dict[str, list[tuple[int, int, np.ndarray]]] = {}
        self._point_rows: dict[str, list[tuple[int, int, np.ndarray]]] = {}
        self._intent_rows: list[tuple[int, int, np.ndarray, Any, Any, Any]] = []
        self._attention_rows: list[tuple[int, int, np.ndarray, np.ndarray]] = []
        self._metric_rows: dict[tuple[str, str], list[tuple[int, float]]] = {}
        self._camera_rows: list[tuple[int, int, bytes]] = []

    def on_reset(self, env: Any | None = None, infos: Mapping[str, Any] | None = None) -> None:
        """A new episode began (call after env.reset): log its starting state at the current step."""
        env = env or self.env
        if self._steps:
            self.flush()
        self.episode += 1
        self._episode_step = 0
        self._trail = []
        self._last_stats = dict(getattr(env, "episode_stats", {}) or {})
        self._prev_infos = infos or {}
        spec = world_spec(env)
        self._point_sources = [
            (name, attribute)
            for name, attribute in (spec.viz_points.items() if spec is not None else ())
            if _is_points(getattr(env, attribute, None))
        ]
        self._frame(env)

    def on_step(
        self,
        env: Any | None = None,
        rewards: Mapping[str, float] | None = None,
        infos: Mapping[str, Mapping[str, Any]] | None = None,
        extras: Mapping[str, Any] | None = None,
    ) -> None:
        """One env step happened (call after env.step with its rewards and infos).

        `extras` may hold `intent_true` (n,), `intent_probs` (n, C), `attention` (n, n) and
        `attention_threshold`, passed on to `log_intents` / `log_attention`.
        """
        env = env or self.env
        if self.episode < 0 or getattr(env, "step_count", self._episode_step + 1) <= self._episode_step:
            self.on_reset(env)  # the caller did not say that a new episode began
        self.step += 1
        self._episode_step = getattr(env, "step_count", self._episode_step + 1)
        self._frame(env)
        if rewards is not None:
            self._rewards(env, rewards, infos or {})
        self._events(env, infos or {})
        if extras:
            if extras.get("intent_true") is not None or extras.get("intent_probs") is not None:
                self.log_intents(extras.get("intent_true"), extras.get("intent_probs"))
            if extras.get("attention") is not None:
                self.log_attention(extras["attention"], threshold=extras.get("attention_threshold", 0.1))
        if (
            len(self._steps) >= self.flush_every
            or not getattr(env, "agents", True)
            or time.monotonic() - self._last_flush > self.flush_seconds
        ):
            self.flush()

    def _frame(self, env: Any) -> None:
        """Buffer every moving body's pose and the robots' trail point at the current step."""
        data, ids = env.data, self.scene.body_ids
        self._steps.append(self.step)
        self._episodes.append(self.episode)
        self._pos.append(data.xpos[ids].copy())
        self._quat.append(data.xquat[ids].copy())
        self._trail.append(data.xpos[self.scene.robot_body_ids].copy())
        self._trail_index.append(len(self._trail) - 1)
        if self.camera:
            self._camera_rows.append((self.step, self.episode, _jpeg(env.render(), self.jpeg_quality)))
        for name, attribute in self._point_sources:
            value = getattr(env, attribute, None)
            if value is None:
                continue
            last = self._last_points.get(name)
            if last is None or np.shape(value) != last.shape or not np.array_equal(last, value):
                self._last_points[name] = np.array(value, dtype=np.float64)
                self._point_rows.setdefault(name, []).append((self.step, self.episode, _as_points(value)))

    def _rewards(self, env: Any, rewards: Mapping[str, float], infos: Mapping[str, Mapping[str, Any]]) -> None:
        per_robot = np.full(self.n, np.nan)
        if len(rewards) == self.n:
            per_robot[:] = list(rewards.values()) if list(rewards) == self.scene.robot_names else [
                rewards[a] for a in self.scene.robot_names
            ]
        else:
            index = self._robot_index
            for agent, value in rewards.items():
                per_robot[index[agent]] = value
        self._reward_rows.append((self.step, self.episode, per_robot, reward_terms(env, infos)))

    def _events(self, env: Any, infos: Mapping[str, Mapping[str, Any]]) -> None:
        """Events of this step: increments of the env's episode counters (collisions, grips, ...),
        with the robots they concern where the infos say (the world spec's event_info_keys).
        The terms' returns (`return_<term>`) are reward, not events: logged as reward/<term>."""
        prev, self._prev_infos = self._prev_infos, infos
        stats = getattr(env, "episode_stats", None)
        if not stats:
            return
        last, self._last_stats = self._last_stats, dict(stats)
        spec = world_spec(env)
        keys = spec.event_info_keys if spec is not None else {}
        for name, value in stats.items():
            delta = value - last.get(name, 0.0)
            if delta <= 0 or name in _EPISODE_STAT_TOTALS or name.startswith(RETURN_PREFIX):
                continue
            key = keys.get(name)
            robots = _event_robots(key, infos, prev) if key else []
            who = f" ({', '.join(robots)})" if robots else ""
            self._event_text.append((self.step, self.episode, f"{name} +{delta:g}{who}"))
            if robots:
                rows = [self._robot_index[r] for r in robots]
                positions = env.data.xpos[self.scene.robot_body_ids[rows]].astype(np.float32)
                self._event_points.setdefault(name, []).append((self.step, self.episode, positions))

    # ------------------------------------------------------------------ intentions, attention, metrics

    def log_intents(
        self,
        true_labels: np.ndarray | Sequence[int] | None,
        probs: np.ndarray | None = None,
        intent_names: Sequence[str] | None = None,
    ) -> None:
        """Each robot's true intent (n,) and predicted distribution (n, C) at the current step.

        Labels < 0 (robot out of play) are left out. The arg-max of `probs` is the predicted
        class; class names and colours come from an AnnotationContext logged once (static).
        """
        if intent_names is not None and tuple(intent_names) != self.intent_names:
            if self._annotated:
                raise ValueError(f"intent names {tuple(intent_names)} differ from those logged: {self.intent_names}")
            self.intent_names = tuple(intent_names)
        if not self.intent_names:
            raise ValueError("log_intents needs the world's intent names (env.intents or intent_names=...)")
        self._log_annotation()
        C = len(self.intent_names)
        true = None
        if true_labels is not None:
            true = np.asarray(true_labels, dtype=np.int64).reshape(-1)
            if true.shape != (self.n,) or (true >= C).any():
                raise ValueError(f"true intent labels must be {self.n} ints < {C} ({self.intent_names}), got {true.tolist()}")
        p = pred = None
        if probs is not None:
            p = np.asarray(probs, dtype=np.float64)
            if p.shape != (self.n, C):
                raise ValueError(f"intent probabilities must have shape ({self.n}, {C}), got {p.shape}")
            pred = p.argmax(axis=1)
            if true is not None:
                pred = np.where(true >= 0, pred, -1)
        positions = self.env.data.xpos[self.scene.robot_body_ids].astype(np.float32)
        self._intent_rows.append((self.step, self.episode, positions, true, p, pred))

    def log_attention(self, weights: np.ndarray, positions: np.ndarray | None = None, threshold: float = 0.1) -> None:
        """Attention edges j -> i with weights[i, j] > threshold as line strips (radius and label by weight)."""
        w = np.asarray(weights, dtype=np.float64)
        if w.shape != (self.n, self.n):
            raise ValueError(f"attention weights must have shape ({self.n}, {self.n}), got {w.shape}")
        p = _as_points(self.env.data.xpos[self.scene.robot_body_ids] if positions is None else positions)
        keep = w > threshold
        np.fill_diagonal(keep, False)
        i, j = np.nonzero(keep)
        strips = np.stack([p[j], p[i]], axis=1) + np.float32([0.0, 0.0, 0.3])
        self._attention_rows.append((self.step, self.episode, strips, w[i, j]))

    def log_metrics(self, metrics: Mapping[str, float], step: int | None = None, timeline: str = "step") -> None:
        """Scalars under hierarchical names (`eval/tsr`, `agea/weight/agent_3`) at `step` on `timeline`
        (the recorder's env step by default); sent at the next flush."""
        at = self.step if step is None else int(step)
        for name, value in metrics.items():
            self._metric_rows.setdefault((timeline, name.strip("/")), []).append((at, float(value)))

    # ------------------------------------------------------------------ sending

    def flush(self) -> None:
        """Send everything buffered as columns and wait until it is in the file."""
        if self._closed:
            return
        self._send_frames()
        self._send_rewards()
        self._send_events()
        for name, rows in self._point_rows.items():
            self._send_point_rows(f"world/{_part(name)}", rows)
        self._send_intents()
        self._send_attention()
        self._send_metrics()
        self._send_camera()
        self.rec.flush()
        self.flushed_steps = self.step
        self._last_flush = time.monotonic()
        self._clear_buffers()
        self._trail = self._trail[-self.trail_length :]

    @staticmethod
    def _times(steps: Sequence[int] | np.ndarray, episodes: Sequence[int] | np.ndarray) -> list[rr.TimeColumn]:
        return [rr.TimeColumn("step", sequence=np.asarray(steps)), rr.TimeColumn("episode", sequence=np.asarray(episodes))]

    def _send_frames(self) -> None:
        if not self._steps:
            return
        rec = self.rec
        steps, episodes = np.asarray(self._steps), np.asarray(self._episodes)
        pos, quat = np.stack(self._pos), np.stack(self._quat)  # (K, B, 3), (K, B, 4) wxyz
        # A body's row is sent only when it moved, and at each episode's first frame
        # (mocap obstacles and targets move at resets only).
        if self._last_pose is None:
            prev_pos, prev_quat, prev_episode = pos[0], quat[0], -1
        else:
            prev_pos, prev_quat, prev_episode = self._last_pose
        moved = np.empty(pos.shape[:2], dtype=bool)
        moved[0] = (np.abs(pos[0] - prev_pos).max(axis=1) > 1e-9) | (np.abs(quat[0] - prev_quat).max(axis=1) > 1e-9)
        moved[1:] = (np.abs(np.diff(pos, axis=0)).max(axis=2) > 1e-9) | (np.abs(np.diff(quat, axis=0)).max(axis=2) > 1e-9)
        moved |= (episodes != np.r_[prev_episode, episodes[:-1]])[:, None]
        self._last_pose = (pos[-1].copy(), quat[-1].copy(), int(episodes[-1]))
        xyzw = quat[..., [1, 2, 3, 0]]
        everything = self._times(steps, episodes)
        for b, path in enumerate(self.scene.body_paths):
            rows = moved[:, b]
            if not rows.any():
                continue
            times = everything if rows.all() else self._times(steps[rows], episodes[rows])
            rec.send_columns(
                path, indexes=times, columns=rr.Transform3D.columns(translation=pos[rows, b], quaternion=xyzw[rows, b])
            )
        # Trails: each frame's last L robot positions (repeating the first at an episode's start).
        hist = np.stack(self._trail)  # (T, n, 3); on_reset flushes first, so one episode only
        last = np.asarray(self._trail_index)
        idx = np.maximum(last[:, None] + np.arange(-self.trail_length + 1, 1)[None, :], 0)
        strips = hist[idx].transpose(0, 2, 1, 3).reshape(-1, self.trail_length, 3).astype(np.float32)
        rec.send_columns(
            "world/trails", indexes=everything,
            columns=rr.LineStrips3D.columns(strips=strips).partition(np.full(len(steps), self.n)),
        )

    def _send_rewards(self) -> None:
        rows = self._reward_rows
        if not rows:
            return
        rec = self.rec
        steps = np.array([r[0] for r in rows])
        episodes = np.array([r[1] for r in rows])
        per_robot = np.stack([r[2] for r in rows])  # (K, n), nan when out of play
        times = self._times(steps, episodes)
        rec.send_columns("reward/team", indexes=times, columns=rr.Scalars.columns(scalars=np.nansum(per_robot, axis=1)))
        for i, name in enumerate(self.scene.robot_names):
            live = ~np.isnan(per_robot[:, i])
            if live.any():
                at = times if live.all() else self._times(steps[live], episodes[live])
                rec.send_columns(f"reward/{_part(name)}", indexes=at, columns=rr.Scalars.columns(scalars=per_robot[live, i]))
        for term in sorted({t for r in rows for t in r[3]}):
            have = np.array([term in r[3] for r in rows])
            values = np.array([r[3][term] for r in rows if term in r[3]])
            at = times if have.all() else self._times(steps[have], episodes[have])
            rec.send_columns(f"reward/{_part(term)}", indexes=at, columns=rr.Scalars.columns(scalars=values))

    def _send_events(self) -> None:
        if self._event_text:
            steps, episodes, text = zip(*self._event_text)
            self.rec.send_columns("events", indexes=self._times(steps, episodes), columns=rr.TextLog.columns(text=list(text)))
        for name, rows in self._event_points.items():
            self._send_point_rows(f"world/events/{_part(name)}", rows)

    def _send_point_rows(self, path: str, rows: list[tuple[int, int, np.ndarray]]) -> None:
        steps, episodes, points = zip(*rows)
        self.rec.send_columns(
            path, indexes=self._times(steps, episodes),
            columns=rr.Points3D.columns(positions=np.concatenate(points)).partition([len(p) for p in points]),
        )

    def _send_intents(self) -> None:
        rows = self._intent_rows
        if not rows:
            return
        rec = self.rec
        steps = np.array([r[0] for r in rows])
        episodes = np.array([r[1] for r in rows])
        for which, column, height in (("true", 3, 0.75), ("predicted", 5, 1.05)):
            have = [r for r in rows if r[column] is not None]
            if not have:
                continue
            keep = [r[column] >= 0 for r in have]
            positions = np.concatenate([r[2][k] for r, k in zip(have, keep)]) + np.float32([0.0, 0.0, height])
            ids = np.concatenate([r[column][k] for r, k in zip(have, keep)]).astype(np.uint16)
            rec.send_columns(
                f"world/intent/{which}",
                indexes=self._times([r[0] for r in have], [r[1] for r in have]),
                columns=rr.Points3D.columns(positions=positions, class_ids=ids).partition([int(k.sum()) for k in keep]),
            )
        with_probs = [k for k, r in enumerate(rows) if r[4] is not None]
        if with_probs:
            probs = np.stack([rows[k][4] for k in with_probs])  # (K, n, C)
            times = self._times(steps[with_probs], episodes[with_probs])
            for i, robot in enumerate(self.scene.robot_names):
                for c, intent in enumerate(self.intent_names):
                    rec.send_columns(
                        f"intent/prob/{_part(robot)}/{_part(intent)}", indexes=times,
                        columns=rr.Scalars.columns(scalars=probs[:, i, c]),
                    )
        both = [k for k, r in enumerate(rows) if r[3] is not None and r[5] is not None]
        accuracy = []
        for k in both:
            true, pred = rows[k][3], rows[k][5]
            live = true >= 0
            accuracy.append(float((true[live] == pred[live]).mean()) if live.any() else np.nan)
        if both:
            rec.send_columns(
                "intent/step_accuracy", indexes=self._times(steps[both], episodes[both]),
                columns=rr.Scalars.columns(scalars=np.array(accuracy)),
            )

    def _send_attention(self) -> None:
        rows = self._attention_rows
        if not rows:
            return
        steps, episodes, strips, weights = zip(*rows)
        w = np.concatenate(weights)
        self.rec.send_columns(
            "world/attention", indexes=self._times(steps, episodes),
            columns=rr.LineStrips3D.columns(
                strips=np.concatenate(strips).astype(np.float32).reshape(-1, 2, 3),
                radii=(0.01 + 0.08 * np.clip(w, 0.0, 1.0)).astype(np.float32),
                labels=[f"{x:.2f}" for x in w],
            ).partition([len(s) for s in strips]),
        )

    def _send_camera(self) -> None:
        if not self._camera_rows:
            return
        steps, episodes, blobs = zip(*self._camera_rows)
        self.rec.send_columns(
            "camera/overview", indexes=self._times(steps, episodes),
            columns=rr.EncodedImage.columns(blob=list(blobs), media_type=["image/jpeg"] * len(blobs)),
        )

    def _send_metrics(self) -> None:
        for (timeline, name), rows in self._metric_rows.items():
            at, values = zip(*rows)
            self.rec.send_columns(
                name, indexes=[rr.TimeColumn(timeline, sequence=np.asarray(at))],
                columns=rr.Scalars.columns(scalars=np.asarray(values)),
            )


# --------------------------------------------------------------------------- world hooks


def world_spec(env: Any) -> WorldSpec | None:
    """The registry's spec of the world `env` (or the env a wrapper wraps) runs, or None
    for an env no registered world owns."""
    inner = getattr(env, "unwrapped", env)
    spec = WORLDS.get(getattr(inner, "world_name", ""))
    return spec if spec is not None and isinstance(inner, spec.env_class) else None


def reward_terms(env: Any, infos: Mapping[str, Mapping[str, Any]] | None = None) -> dict[str, float]:
    """This step's team reward by the world's own named terms (`env.reward_terms`, see
    iso_mj.worlds.rewards): they add up to the team's reward. {} for an env without them."""
    terms = getattr(env, "reward_terms", None)
    if isinstance(terms, Mapping):
        return {str(k): float(v) for k, v in terms.items()}
    return {}


def _event_robots(key: str, infos: Mapping[str, Mapping[str, Any]], prev: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """The robots an event is about: info[key] > 0 for counts, a flag that turned on since the
    previous step for booleans (a dotted key reads into nested dicts: `iso_mj.worlds.spec.info_value`)."""
    robots = []
    for agent, info in infos.items():
        value = info_value(info, key)
        if value is None:
            continue
        if isinstance(value, (bool, np.bool_)):
            if value and not info_value(prev.get(agent, {}), key):
                robots.append(agent)
        elif np.ndim(value) == 0 and value > 0:
            robots.append(agent)
    return robots


def _is_points(value: Any) -> bool:
    """Whether an env attribute is positions: numbers shaped (2,), (3,), (k, 2) or (k, 3)."""
    if value is None:
        return False
    try:
        shape = np.shape(value)
        numeric = np.asarray(value).dtype.kind in "fiu"
    except (ValueError, TypeError):
        return False
    return numeric and 1 <= len(shape) <= 2 and shape[-1] in (2, 3)


def _as_points(value: Any) -> np.ndarray:
    """(k, 2) or (k, 3) positions (or a single one) as float32 (k, 3); 2-D ones at floor height."""
    p = np.atleast_2d(np.asarray(value, dtype=np.float64))
    if p.shape[1] == 2:
        p = np.concatenate([p, np.full((len(p), 1), 0.05)], axis=1)
    return p[:, :3].astype(np.float32)


def _jpeg(frame: np.ndarray, quality: int) -> bytes:
    """An (H, W, 3) uint8 frame as JPEG bytes (about 20 kB at 480 x 480, against 690 kB raw)."""
    import io

    from PIL import Image

    out = io.BytesIO()
    Image.fromarray(frame).save(out, format="JPEG", quality=quality)
    return out.getvalue()


def _robot_colours(n: int) -> np.ndarray:
    hues = np.linspace(0.0, 1.0, n, endpoint=False)
    rgb = np.stack([np.abs(((hues * 6 + k) % 6) - 3) - 1 for k in (0, 4, 2)], axis=1)
    return (40 + 200 * np.clip(rgb, 0, 1)).astype(np.uint8)


# --------------------------------------------------------------------------- episodes, labels, viewing


def true_intents(env: Any, infos: Mapping[str, Mapping[str, Any]], labeller: Any = None) -> np.ndarray | None:
    """(n,) true intent labels of this step, -1 for robots out of play: the env's
    `infos[agent]["intent"]` where it reports them, else `labeller(env)`, else None."""
    if infos and all("intent" in info for info in infos.values()):
        labels = np.full(len(env.possible_agents), -1, dtype=np.int64)
        for i, agent in enumerate(env.possible_agents):
            if agent in infos:
                labels[i] = int(infos[agent]["intent"])
        return labels
    return None if labeller is None else labeller(env, infos)


def record_episodes(
    recorder: ReplayRecorder,
    env: Any,
    policy: Any,
    episodes: int,
    seed: int,
    *,
    intents: bool = True,
    on_episode: Callable[[int, dict], None] | None = None,
    subscribers: Sequence[Any] = (),
) -> list[dict]:
    """Run `episodes` episodes (seeds seed, seed + 1, ..., as `run_episodes`) into `recorder`,
    through the rollout layer (one world, here, since the recorder reads the env itself).

    `policy`: a scripted ``policy(env) -> dict`` or a batch policy (a trained checkpoint).
    With `intents`, each step's true intent labels go in too (the env's infos, or the world's
    online labeller of its spec's label binding), and the predicted distributions of a policy that has them
    (a checkpoint's `intent_probs`, or a scripted policy's `last_intent_probs`). Returns each
    episode's `env.episode_stats`. `subscribers`: more rollout subscribers fed by the same
    episodes (a `iso_mj.viz.video.VideoFrames`, for a video beside the replay).
    """
    from iso_mj.rollout import Subscriber, is_batch_policy, run_episodes

    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    spec = world_spec(env)
    make_labeller = spec.labels.online if (spec is not None and spec.labels is not None) else None
    labeller = make_labeller(env) if (intents and make_labeller) else None
    batch = is_batch_policy(policy)
    out: list[dict] = []

    class Recording(Subscriber):
        def on_reset(self, rollout, world, infos) -> None:
            recorder.on_reset(env, infos)

        def on_step(self, rollout, step) -> None:
            rewards, infos = step.raw[0]
            extras = {}
            if intents and recorder.intent_names:
                extras["intent_true"] = true_intents(env, infos, labeller)
                probs = getattr(policy, "intent_probs", None) if batch else getattr(policy, "last_intent_probs", None)
                extras["intent_probs"] = probs[0] if (batch and probs is not None) else probs
            recorder.on_step(env, rewards, infos, extras)

        def on_episode(self, rollout, world, record) -> None:
            out.append(dict(record["stats"]))
            if on_episode is not None:
                on_episode(record["episode"], record["stats"])

    run_episodes(env, policy, episodes, seed, subscribers=[Recording(), *subscribers], keep_infos=True)
    recorder.flush()
    return out


VIEWER_BIND = "127.0.0.1"  # the viewer's gRPC server listens on this machine only


def viewer_command(path: str | os.PathLike) -> list[str] | None:
    """The command that opens `path` in the Rerun viewer, bound to localhost, or None where no
    viewer can run here (no `rerun` binary, or no display on Linux). Run it with
    `viewer_env()`, which switches Rerun's analytics off."""
    binary = shutil.which("rerun") or shutil.which("rerun", path=str(Path(sys.executable).parent))
    if binary is None:
        return None
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return None
    return [binary, "--bind", VIEWER_BIND, str(path)]


def viewer_env(home: str | os.PathLike | None = None) -> dict[str, str]:
    """The environment for the viewer: this one, with Rerun's config and data folders
    (XDG_CONFIG_HOME, XDG_DATA_HOME) moved to a private folder whose analytics config says
    `analytics_enabled: false` (what `rerun analytics disable` writes; Rerun has no
    environment variable for it). The user's own Rerun settings are left untouched.
    `home` defaults to ~/.cache/iso-mj/rerun."""
    import json
    import uuid

    root = Path(home) if home is not None else Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "iso-mj" / "rerun"
    config_dir, data_dir = root / "config", root / "data"
    config = config_dir / "rerun" / "analytics.json"
    config.parent.mkdir(parents=True, exist_ok=True)
    wanted = {"analytics_enabled": False, "analytics_id": uuid.uuid4().hex, "metadata": {},
              "config_file_path": str(config), "data_dir_path": str(data_dir / "rerun" / "analytics")}
    try:
        current = json.loads(config.read_text())
    except (OSError, ValueError):
        current = None
    if not (isinstance(current, dict) and current.get("analytics_enabled") is False and current.get("analytics_id")):
        from iso_mj.atomic import atomic_write

        with atomic_write(config, "w") as f:
            json.dump(wanted, f)
    return {**os.environ, "XDG_CONFIG_HOME": str(config_dir), "XDG_DATA_HOME": str(data_dir)}


def read_replay(path: str | os.PathLike) -> dict[str, list]:
    """The chunks of an .rrd file by entity path, read with Rerun's own reader (`rerun.chunk.RrdReader`;
    works on files without a footer, such as one whose recording was killed)."""
    from rerun.chunk import RrdReader

    out: dict[str, list] = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        out.setdefault(chunk.entity_path, []).append(chunk)
    return out


# --------------------------------------------------------------------------- training scalars


# Eval record keys of the runner -> metric names (others with a "/" pass as they are).
EVAL_NAMES = {"tsr": "eval/tsr", "acr": "eval/acr", "intent_accuracy": "intent/accuracy", "mean_length": "eval/mean_length"}


class TrainingLog:
    """A runner subscriber (the runner's Callback hooks, duck-typed) writing training scalars to
    an .rrd: each evaluation's TSR, ACR, intention accuracy and the learner's metrics
    (`agea/weight/agent_3`, `agea/phi`, ...) on an `env_steps` timeline. Learners never see it."""

    def __init__(self, path: str | os.PathLike, *, application_id: str = "iso-mj", every_s: float = 5.0):
        self.path = check_output_path(path)
        self.rec = rr.RecordingStream(application_id)
        if not self.rec.is_enabled():
            raise RuntimeError(f"Rerun logging is switched off (RERUN=off), so {str(self.path)!r} would stay empty")
        self.rec.set_log_tick_enabled(False)
        self.rec.set_log_time_enabled(False)
        self.partial = partial_path(self.path)  # renamed to self.path by close(), as ReplayRecorder
        self.rec.save(str(self.partial))
        self.every_s, self._last = every_s, 0.0
        self._closed = False

    def log_metrics(self, metrics: Mapping[str, Any], step: int, timeline: str = "env_steps") -> None:
        self.rec.set_time(timeline, sequence=int(step))
        for name, value in metrics.items():
            if isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool) and np.isfinite(value):
                self.rec.log(name.strip("/"), rr.Scalars(float(value)))

    @staticmethod
    def _names(record: Mapping[str, Any]) -> dict[str, Any]:
        out = {EVAL_NAMES[k]: v for k, v in record.items() if k in EVAL_NAMES}
        out.update({k: v for k, v in record.items() if "/" in k})
        return out

    def on_start(self, info: dict) -> None: ...

    def on_episode(self, record: dict) -> None: ...

    def on_train_step(self, info: dict) -> None:
        now = time.monotonic()
        if now - self._last >= self.every_s and info.get("metrics"):
            self._last = now
            metrics = {k if "/" in k else f"train/{k}": v for k, v in info["metrics"].items()}
            self.log_metrics({**metrics, "train/steps_per_s": info.get("steps_per_s")}, info["env_steps"])

    def on_eval(self, record: dict) -> None:
        self.log_metrics(self._names(record), record["env_steps"])
        self.rec.flush()

    def on_end(self, summary: dict) -> None:
        self.close()

    def close(self) -> None:
        if not self._closed:
            self.rec.flush()
            self.rec.disconnect()
            self._closed = True
            finish_partial(self.partial, self.path)
