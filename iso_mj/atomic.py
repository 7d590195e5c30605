"""Atomic file writes: what every checkpoint, data set, labeller and metrics file uses.

A file is written to a temporary name in the same folder, flushed to disk, then renamed
over the target with `os.replace`, so a crash or a kill leaves the old file or the new
one, never half of one, and no temporary file behind (a kill -9 cannot run the clean-up:
`remove_stale_temporaries` removes what such a kill left).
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
