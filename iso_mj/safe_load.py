"""Loading torch files without running code: the one ``torch.load`` of every iso-mj reader.

``torch.load(weights_only=True)`` unpickles only tensors and plain values (dicts, lists,
tuples, str, int, float, bool, None); a file that asks for anything else, such as a crafted
``__reduce__`` that would call a function, is refused before any of it runs. This wrapper
turns torch's long multi-line refusal (which suggests loading the file unsafely) into one
sentence that names the file and the object it asked for.
"""

from __future__ import annotations

import os
import pickle
import re
import warnings
from typing import Any

__all__ = ["safe_torch_load"]


def safe_torch_load(path: str | os.PathLike, what: str = "checkpoint", error: type[Exception] = ValueError) -> Any:
    """The content of the torch file `path`, or `error` (a message naming `what` and `path`)."""
    import torch

    try:
        with warnings.catch_warnings():  # e.g. "Detected pickle protocol 4": noise on a refused file
            warnings.simplefilter("ignore")
            return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        if "weights only" not in str(exc).lower():  # not a refusal: a broken file
            raise error(f"{what} {path} is corrupt or unreadable (UnpicklingError: {str(exc).splitlines()[0]})") from None
        found = re.search(r"Unsupported global: GLOBAL ([\w.]+)", str(exc))
        if found is None:  # an opcode the weights-only unpickler does not read: garbage, or another pickler
            opcode = re.search(r"Unsupported operand (\d+)", str(exc))
            raise error(
                f"{what} {path} is corrupt or not a file iso-mj wrote (a weights-only load refuses its pickle"
                f"{f' opcode {opcode.group(1)}' if opcode else ''}); nothing in it was run"
            ) from None
        raise error(
            f"refusing to load {what} {path}: it asks the unpickler for {found.group(1)}, not only tensors and plain "
            "values, and could run code; nothing in it was run. Load only files written by iso-mj"
        ) from None
    except Exception as exc:  # truncated zip, garbage, not a torch file: all "corrupt"
        first = str(exc).splitlines()[0] if str(exc) else ""
        raise error(f"{what} {path} is corrupt or unreadable ({type(exc).__name__}: {first})") from None
