"""A training run's folder: one owner at a time, nothing lost, resumed only into the same run.

    folder = RunFolder.open(out, resume=False, force=False)   # lock, check, clean
    folder.write_json("config.json", cfg)
    folder.append_jsonl("metrics.jsonl", record)              # atomic: whole file or not at all
    check_resume(saved_cfg, current_cfg, where)               # RunFolderError naming the field
    folder.release()                                          # also released when the process dies

The rules, each for a way a run used to lose data:

- One owner. ``open`` takes an exclusive ``flock`` on ``<out>/.lock`` (non-blocking) and
  writes its pid there; a second trainer on the same folder is refused with the holder's
  pid. The kernel drops the lock when the process exits, however it exits (kill -9
  included), so a stale lock file never blocks anyone.
- No silent overwrite. A folder that already holds a run (``checkpoint.pt``,
  ``metrics.jsonl``, ``summary.json``) is refused unless the caller resumes it or passes
  ``force`` (which removes those files first, so old and new results never mix).
- Atomic files. Every file goes through ``iso_mj.atomic.atomic_write`` (temporary file +
  rename): JSON files are written whole; the append-only ``metrics.jsonl`` is appended by
  rewriting it with the new line and renaming (it holds one line per evaluation: small).
- No temporary left behind. A kill during a checkpoint write leaves ``.checkpoint.pt.*.tmp``;
  ``open`` removes every such stale temporary of ``atomic_write`` in the folder (safe: it
  holds the lock, so no writer of this run is alive).
- Resume into the same run only. ``check_resume`` compares the env (its id and full
  config), the learner and its config, the run settings that shape the result and the
  versions (iso-mj, the checkpoint format, MuJoCo, torch, numpy), and names the first field
  that differs.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
from pathlib import Path
from typing import Any

from iso_mj.atomic import atomic_write, remove_stale_temporaries

__all__ = ["RUN_FILES", "RunFolder", "RunFolderError", "check_resume", "env_fingerprint", "versions"]

RUN_FILES = ("checkpoint.pt", "metrics.jsonl", "summary.json")  # what makes a folder "a run"
LOCK_NAME = ".lock"
# The run settings a resumed run must share with the run it continues (the others, such as
# `steps`, may change: resuming with more steps is how a run is extended).
RESUME_RUN_KEYS = ("seed", "num_envs", "eval_every", "eval_episodes", "max_episode_steps")


class RunFolderError(ValueError):
    """The run folder cannot be used as asked (in use, holds another run, not writable, or
    a resume that does not match the run it would continue); the message says what to do."""


def versions() -> dict[str, str]:
    """The versions a run's results depend on."""
    import mujoco
    import numpy
    import torch

    import iso_mj
    from iso_mj.experiment.checkpoints import VERSION

    found = {"iso_mj": iso_mj.__version__, "checkpoint_format": VERSION, "mujoco": mujoco.__version__,
             "torch": torch.__version__, "numpy": numpy.__version__}
    return {k: str(v) for k, v in found.items()}  # plain str (torch's is a str subclass YAML cannot dump)


def env_fingerprint(env: Any) -> dict[str, Any]:
    """The env's id (``navigation_v0``) and full config as JSON values, looked up through wrappers."""
    inner = env
    for _ in range(8):  # wrappers keep the env they wrap in `.env`
        if getattr(inner, "config", None) is not None or getattr(inner, "env", None) is None:
            break
        inner = inner.env
    config = getattr(inner, "config", None)
    dump = config.model_dump(mode="json") if hasattr(config, "model_dump") else None
    return {"name": str(getattr(inner, "name", type(inner).__name__)), "config": dump}


def _differences(saved: Any, current: Any, prefix: str) -> list[str]:
    """Dotted names of the leaves that differ (a missing key differs too), in order."""
    if isinstance(saved, dict) and isinstance(current, dict):
        out = []
        for key in list(saved) + [k for k in current if k not in saved]:
            out += _differences(saved.get(key, "<missing>"), current.get(key, "<missing>"), f"{prefix}.{key}")
        return out
    return [] if saved == current else [prefix]


def _leaf(tree: Any, dotted: str) -> Any:
    for part in dotted.split(".")[1:]:
        tree = tree.get(part, "<missing>") if isinstance(tree, dict) else "<missing>"
    return tree


def check_resume(saved: dict, current: dict, where: str | os.PathLike) -> None:
    """RunFolderError naming the first field in which the checkpoint's resolved config `saved`
    and this run's `current` differ: env, learner, learner_config, spec, versions, and the
    run settings in RESUME_RUN_KEYS."""
    parts = [("env", saved.get("env"), current.get("env")), ("versions", saved.get("versions"), current.get("versions")),
             ("learner", saved.get("learner"), current.get("learner")),
             ("learner_config", saved.get("learner_config"), current.get("learner_config")),
             ("spec", saved.get("spec"), current.get("spec"))]
    run_saved, run_now = saved.get("run") or {}, current.get("run") or {}
    parts.append(("run", {k: run_saved.get(k) for k in RESUME_RUN_KEYS}, {k: run_now.get(k) for k in RESUME_RUN_KEYS}))
    for name, theirs, mine in parts:
        diff = _differences({name: theirs}, {name: mine}, "")
        if diff:
            field = diff[0].lstrip(".")
            was, now = _leaf({name: theirs}, "." + field), _leaf({name: mine}, "." + field)
            raise RunFolderError(
                f"cannot resume {where}: {field} was {was!r} in that run, now {now!r}; resume with the same "
                "settings (and versions), or start a new run in another --out"
            )


class RunFolder:
    """An opened run folder: the lock is held until `release()` (or the process ends)."""

    def __init__(self, path: Path, lock_fd: int):
        self.path, self._lock_fd = path, lock_fd

    @classmethod
    def open(cls, out: str | os.PathLike, *, resume: bool = False, force: bool = False) -> "RunFolder":
        """Create the folder if needed, take its lock, check it fits `resume`/`force`, and
        remove stale temporaries; RunFolderError (one sentence) when it cannot be used."""
        path = Path(out)
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise RunFolderError(f"cannot create run folder {path}: {error.strerror}; choose another --out") from None
        if not path.is_dir():
            raise RunFolderError(f"run folder {path} is not a folder; choose another --out")
        try:
            fd = os.open(path / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as error:
            raise RunFolderError(f"cannot write in run folder {path}: {error.strerror}; choose another --out") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as error:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            if error.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise RunFolderError(
                    f"run folder {path} is in use by another iso-mj process (pid {holder}); wait for it to finish, "
                    "stop it, or choose another --out"
                ) from None
            raise
        folder = cls(path, fd)
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
            folder._check(resume, force)
            remove_stale_temporaries(path)
        except BaseException:
            folder.release()
            raise
        return folder

    def _check(self, resume: bool, force: bool) -> None:
        # An empty metrics.jsonl (a run killed before its first evaluation) holds nothing to lose.
        present = [name for name in RUN_FILES if (self.path / name).exists() and (self.path / name).stat().st_size]
        if resume:
            return  # the checkpoint's own checks (load_checkpoint, check_resume) come next
        if present and not force:
            raise RunFolderError(
                f"run folder {self.path} already holds a run ({', '.join(present)}); pass --resume to continue it, "
                "--force to replace it, or choose another --out"
            )
        elif present:
            for name in present:
                (self.path / name).unlink()

    def release(self) -> None:
        """Drop the lock (idempotent); the lock file stays, empty, for the next owner."""
        if self._lock_fd is not None:
            try:
                os.ftruncate(self._lock_fd, 0)
            finally:
                fcntl.flock(self._lock_fd, fcntl.LOCK_UN)
                os.close(self._lock_fd)
                self._lock_fd = None

    def __enter__(self) -> "RunFolder":
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()

    # ------------------------------------------------------------------ files

    def write_text(self, name: str, text: str) -> Path:
        """`name` in the folder written whole or not at all."""
        target = self.path / name
        with atomic_write(target, "w") as f:
            f.write(text)
        return target

    def write_json(self, name: str, value: Any) -> Path:
        return self.write_text(name, json.dumps(value, indent=2) + "\n")

    def read_jsonl(self, name: str) -> list[str]:
        """The complete lines of `name` (a torn last line, if any, is not one)."""
        target = self.path / name
        if not target.exists():
            return []
        text = target.read_text()
        lines = text.splitlines()
        if lines and not text.endswith("\n"):
            lines = lines[:-1]
        return lines

    def write_jsonl(self, name: str, lines: list[str]) -> Path:
        """Replace `name` by these lines (e.g. the first k on a resume), atomically."""
        return self.write_text(name, "".join(line + "\n" for line in lines))

    def append_jsonl(self, name: str, record: Any) -> Path:
        """Append one JSON line to `name`, atomically (the file with the new line, renamed over it)."""
        return self.write_jsonl(name, self.read_jsonl(name) + [json.dumps(record)])
