"""A training run's folder: one owner at a time, nothing lost, resumed only into the same run.

    folder = RunFolder.open(out, resume=False, force=False)   # lock, check, clean
    folder.write_json("config.json", cfg)
    folder.append_jsonl("metrics.jsonl", record)              # atomic: whole file or not at all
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
- Resume only what exists: ``open(resume=True)`` on a folder without a checkpoint is refused
  before anything is created.
- Resume into the same run only: ``iso_mj.experiment.resume.check_resume`` (it raises this
  module's RunFolderError naming the first field that differs).
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
from pathlib import Path
from typing import Any

from iso_mj.atomic import atomic_write, remove_stale_temporaries

__all__ = ["RUN_FILES", "RunFolder", "RunFolderError", "RunFolderInUse"]

RUN_FILES = ("checkpoint.pt", "metrics.jsonl", "summary.json")  # what makes a folder "a run"
LOCK_NAME = ".lock"


class RunFolderError(ValueError):
    """The run folder cannot be used as asked (in use, holds another run, not writable, or
    a resume that does not match the run it would continue); the message says what to do."""


class RunFolderInUse(RunFolderError):
    """Another live process holds the run folder's lock (a caller may wait for it)."""


class RunFolder:
    """An opened run folder: the lock is held until `release()` (or the process ends)."""

    def __init__(self, path: Path, lock_fd: int):
        self.path, self._lock_fd = path, lock_fd

    @classmethod
    def open(cls, out: str | os.PathLike, *, resume: bool = False, force: bool = False) -> "RunFolder":
        """Create the folder if needed, take its lock, check it fits `resume`/`force`, and
        remove stale temporaries; RunFolderError (one sentence) when it cannot be used."""
        path = Path(out)
        if resume and not (path / "checkpoint.pt").is_file():
            # Checked before anything is created, so a mistyped --out leaves no empty folder behind.
            raise RunFolderError(f"nothing to resume: no checkpoint at {path / 'checkpoint.pt'}; "
                                 "run without --resume to start the run, or check --out")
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
                raise RunFolderInUse(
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
            return  # the checkpoint's own checks (resume.load_for_resume) come next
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
