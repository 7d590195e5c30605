"""Atomic file writes: what every checkpoint, data set, labeller and metrics file uses.

A file is written to a temporary name in the same folder, flushed to disk, then renamed
over the target with `os.replace`, so a crash or a kill leaves the old file or the new
one, never half of one, and no temporary file behind (a kill -9 cannot run the clean-up:
`remove_stale_temporaries` removes what such a kill left).

Files streamed over a long time by another library (Rerun replays, videos) are written to
`partial_path(path)` instead, a name one can read while it grows, and moved over `path` by
`finish_partial` only when complete; `check_output_file` checks the target first, so a bad
path fails before anything is written.
"""

from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Iterator


@contextmanager
def atomic_write(path: str | os.PathLike[str], mode: str = "wb") -> Iterator[IO]:
    """`with atomic_write(path) as f: ...` writes `path` whole or not at all.

    The folder must exist (callers check it, to give their own clear error). The file gets
    the usual permissions (0666 less the umask), not mkstemp's 0600.
    """
    if mode not in ("wb", "w"):
        raise ValueError(f"atomic_write mode must be 'wb' or 'w', got {mode!r}")
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def remove_stale_temporaries(folder: str | os.PathLike[str]) -> list[Path]:
    """Remove the temporaries (`.<name>.<random>.tmp`) that a killed `atomic_write` left in
    `folder`; the removed paths. Call it only while no writer can be alive there (a run
    folder does it under its lock, `iso_mj.experiment.run_folder`)."""
    removed = []
    for stale in Path(folder).glob(".*.tmp"):
        if stale.is_file():
            stale.unlink(missing_ok=True)
            removed.append(stale)
    return removed


def check_output_file(path: str | os.PathLike[str], suffixes: tuple[str, ...], what: str) -> Path:
    """The path of a `what` file (ending in one of `suffixes`) to write, checked before anything
    is written: ValueError or PermissionError naming it and what is wrong."""
    out = Path(path).expanduser()
    if out.suffix not in suffixes:
        raise ValueError(f"{what} path {str(out)!r} must end in {' or '.join(suffixes)}")
    parent = out.parent
    if not parent.exists():
        raise ValueError(f"cannot write {what} {str(out)!r}: folder {str(parent)!r} does not exist")
    if not parent.is_dir():
        raise ValueError(f"cannot write {what} {str(out)!r}: {str(parent)!r} is not a folder")
    if out.is_dir():
        raise ValueError(f"cannot write {what} {str(out)!r}: it is a folder")
    if out.exists():
        if not os.access(out, os.W_OK):
            raise PermissionError(f"cannot write {what} {str(out)!r}: no write permission on the file")
        return out
    try:  # os.access says yes to root everywhere; a real probe also catches read-only file systems
        with tempfile.NamedTemporaryFile(dir=parent, prefix=".iso-mj-probe-", suffix=".tmp"):
            pass
    except OSError as error:
        raise PermissionError(
            f"cannot write {what} {str(out)!r}: no write permission in folder {str(parent)!r} ({error.strerror})"
        ) from None
    return out


def partial_path(path: str | os.PathLike[str]) -> Path:
    """Where a streamed file of `path` is written until it is complete (`<name>.partial<suffix>`)."""
    path = Path(path)
    return path.with_name(f"{path.stem}.partial{path.suffix}")


def finish_partial(partial: Path, path: Path) -> None:
    """Move a complete streamed file over its target, flushed to disk first."""
    with open(partial, "rb+") as f:
        os.fsync(f.fileno())
    os.replace(partial, path)
