"""Statistics and tables over seeds: means with honest intervals, Markdown, JSON and plots.

Three seeds are the usual budget here, so the interval is Student's t on the seeds
(scipy.stats.t), not a bootstrap: a percentile bootstrap over three values is far too
narrow. ``mean_ci`` is the one place every report takes its interval from.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from scipy import stats

__all__ = ["MeanCI", "mean_ci", "markdown_table"]


class MeanCI(tuple):
    """(mean, low, high, n); low/high are None under two values."""

    __slots__ = ()

    def __new__(cls, mean: float | None, low: float | None, high: float | None, n: int):
        return super().__new__(cls, (mean, low, high, n))

    mean = property(lambda self: self[0])
    low = property(lambda self: self[1])
    high = property(lambda self: self[2])
    n = property(lambda self: self[3])

    @property
    def half_width(self) -> float | None:
        return None if self.low is None else (self.high - self.low) / 2

    def to_dict(self) -> dict:
        return {"mean": self.mean, "ci95": None if self.low is None else [self.low, self.high], "n": self.n}

    def __str__(self) -> str:
        if self.mean is None:
            return "n/a"
        if self.low is None:
            return f"{self.mean:.3f}"
        return f"{self.mean:.3f} ± {self.half_width:.3f}"


def mean_ci(values: Sequence[float | None], confidence: float = 0.95) -> MeanCI:
    """Mean and the t interval of the mean over `values` (None and non-finite values left out)."""
    x = np.array([float(v) for v in values if v is not None and math.isfinite(float(v))])
    if len(x) == 0:
        return MeanCI(None, None, None, 0)
    m = float(x.mean())
    if len(x) < 2:
        return MeanCI(m, None, None, 1)
    sem = float(x.std(ddof=1)) / math.sqrt(len(x))
    if sem == 0.0:
        return MeanCI(m, m, m, len(x))
    low, high = stats.t.interval(confidence, len(x) - 1, loc=m, scale=sem)
    return MeanCI(m, float(low), float(high), len(x))


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """A GitHub Markdown table; numbers and MeanCI values printed as they read best."""

    def cell(v: object) -> str:
        if v is None:
            return "n/a"
        if isinstance(v, float):
            return f"{v:.3f}"
        return str(v)

    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"
