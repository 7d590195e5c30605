"""Pieces every world's physics and task share: index blocks, observation layouts, and the
per-step pairwise offsets between robots.

- `contiguous_block(adr, what)`: MuJoCo addresses that form one run, as a slice, so that a
  step reads one slice of qpos / qvel instead of a fancy index (the MJCF attaches bodies in
  order; an error names what broke the order).
- `ObservationLayout`: an observation's column blocks in the spec table's order, each with
  its width, how many of its columns can ever be filled, and its scale, so that one
  multiply normalises every column.
- `pairwise_offsets(positions)`: rel[i, j] = p_j - p_i and the distances, inf on the
  diagonal (a robot is never its own neighbour).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def contiguous_block(adr: np.ndarray, what: str, start: int | None = None) -> slice:
    """The addresses `adr` (any shape, read row-major) as one slice; RuntimeError naming
    `what` unless they are consecutive (and begin at `start`, when given)."""
    flat = np.asarray(adr).ravel()
    first = int(flat[0]) if start is None else start
    if not np.array_equal(flat, np.arange(first, first + len(flat))):
        raise RuntimeError(f"{what} is not one contiguous block; attach robots before anything else with joints")
    return slice(first, first + len(flat))


def strided_block(starts: np.ndarray, stride: int, what: str, start: int) -> slice:
    """The slice of `len(starts)` consecutive records of `stride` entries each, from `start`
    (one free joint and its hinges per robot, say); RuntimeError naming `what` otherwise."""
    return contiguous_block(np.asarray(starts)[:, None] + np.arange(stride), what, start)


@dataclass(frozen=True)
class Block:
    """One block of observation columns: `width` columns, the first `filled` of which can
    ever hold a value (slots beyond the robots or objects that exist stay zero), each
    column multiplied by `scale` (a number, or one per column)."""

    name: str
    width: int
    scale: float | np.ndarray = 1.0
    filled: int | None = None


class ObservationLayout:
    """Column blocks of an observation (the spec table's order) and their scales.

    `layout[name]` is the slice of a block's fillable columns, `layout.dim` the width and
    `layout.scale` the (dim,) float32 scale of every column."""

    def __init__(self, blocks: list[Block]):
        self.blocks: dict[str, slice] = {}
        self.full: dict[str, slice] = {}
        scale = []
        at = 0
        for block in blocks:
            if block.name in self.blocks:
                raise ValueError(f"observation block {block.name!r} appears twice")
            filled = block.width if block.filled is None else block.filled
            self.full[block.name] = slice(at, at + block.width)
            self.blocks[block.name] = slice(at, at + filled)
            scale.append(np.broadcast_to(np.asarray(block.scale, dtype=np.float32), (block.width,)))
            at += block.width
        self.dim = at
        self.scale = np.concatenate(scale).astype(np.float32) if scale else np.ones(0, dtype=np.float32)

    def __getitem__(self, name: str) -> slice:
        return self.blocks[name]


def pairwise_offsets(positions: np.ndarray, self_distance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rel, dist) of (n, 2) positions: rel[i, j] = p_j - p_i (n, n, 2) and |rel| (n, n) plus
    `self_distance` (an (n, n) matrix with inf on the diagonal, made once per world)."""
    rel = positions[None, :, :] - positions[:, None, :]
    dist = np.hypot(rel[..., 0], rel[..., 1])
    dist += self_distance
    return rel, dist


def self_distances(n: int) -> np.ndarray:
    """The (n, n) matrix that `pairwise_offsets` adds: inf on the diagonal, 0 elsewhere."""
    return np.diag(np.full(n, np.inf))
