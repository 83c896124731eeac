"""Shared evaluation statistics: means with 95 % confidence intervals and metric tables.

Used by the crowd metrics (:mod:`crowdgrid.envs.metrics`), the grid-world metrics and the evaluation harness
in ``crowdgrid.policies``, so every table in the project reports intervals the same way.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["Estimate", "error_bars", "format_table", "mean_ci", "proportion_ci"]

_Z95 = 1.959963984540054


@dataclass(frozen=True, slots=True)
class Estimate:
    """A mean with a symmetric-or-not 95 % interval ``[low, high]`` and its sample count."""

    mean: float
    low: float
    high: float
    n: int

    @property
    def half_width(self) -> float:
        """Half the interval width (the ``±`` figure printed in tables)."""
        return 0.5 * (self.high - self.low)

    def format(self, digits: int = 2, scale: float = 1.0) -> str:
        """``"mean ± half"`` (``"n/a"`` when there are no samples)."""
        if self.n == 0 or not math.isfinite(self.mean):
            return "n/a"
        return f"{self.mean * scale:.{digits}f} ± {self.half_width * scale:.{digits}f}"


def error_bars(estimates: Sequence[Estimate]) -> list[list[float]]:
    """Matplotlib ``yerr`` for ``estimates``: ``[lower lengths, upper lengths]``, each ``mean − low`` /
    ``high − mean`` clipped at 0 (a Wilson bound at 0 % or 100 %, or a zero-width interval, can sit a
    rounding error inside its mean) and 0 where the mean or the bound is undefined."""

    def gap(a: float, b: float) -> float:
        d = a - b
        return d if math.isfinite(d) and d > 0 else 0.0

    return [[gap(e.mean, e.low) for e in estimates], [gap(e.high, e.mean) for e in estimates]]


def mean_ci(values: Sequence[float] | np.ndarray) -> Estimate:
    """Mean with a 95 % Student-t interval (normal for n > 30). NaN entries are dropped; n = 0 gives NaN."""
    x = np.asarray(values, dtype=np.float64).ravel()
    x = x[np.isfinite(x)]
    n = x.size
    if n == 0:
        return Estimate(math.nan, math.nan, math.nan, 0)
    m = float(x.mean())
    if n == 1:
        return Estimate(m, m, m, 1)
    from scipy import stats

    t = float(stats.t.ppf(0.975, n - 1)) if n <= 30 else _Z95
    h = t * float(x.std(ddof=1)) / math.sqrt(n)
    return Estimate(m, m - h, m + h, n)


def proportion_ci(successes: int | float, n: int) -> Estimate:
    """Share ``successes / n`` with the 95 % Wilson score interval (well-behaved at 0 % and 100 %)."""
    if n <= 0:
        return Estimate(math.nan, math.nan, math.nan, 0)
    p = float(successes) / n
    z2 = _Z95**2
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = _Z95 * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    return Estimate(p, max(0.0, centre - half), min(1.0, centre + half), n)


def format_table(rows: Sequence[Mapping[str, object]], fmt: str = "markdown") -> str:
    """Render ``rows`` (dicts sharing keys; the first row fixes the column order) as markdown or CSV.

    :class:`Estimate` cells print as ``mean ± half`` in markdown and as three columns
    (``name``, ``name_low``, ``name_high``) in CSV.
    """
    if fmt not in ("markdown", "csv"):
        raise ValueError(f"fmt must be 'markdown' or 'csv', got {fmt!r}")
    if not rows:
        return ""
    columns = list(rows[0].keys())
    if fmt == "csv":
        out = io.StringIO()
        header: list[str] = []
        for c in columns:
            header += [c, f"{c}_low", f"{c}_high"] if isinstance(rows[0][c], Estimate) else [c]
        writer = csv.writer(out)
        writer.writerow(header)
        for r in rows:
            line: list[object] = []
            for c in columns:
                v = r.get(c, "")
                line += [v.mean, v.low, v.high] if isinstance(v, Estimate) else [v]
            writer.writerow(line)
        return out.getvalue()

    def cell(v: object) -> str:
        if isinstance(v, Estimate):
            return v.format()
        if isinstance(v, float):
            return f"{v:.2f}"
        return str(v)

    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(cell(r.get(c, "")) for c in columns) + " |" for r in rows]
    return "\n".join(lines) + "\n"
