"""Whole-file writes: a file appears complete under its name or not at all (no torn file after a kill).

The package's writers of run records, metric tables, plots and episode GIFs/videos go through
:func:`atomic_path`: the writer fills a hidden temp file beside the target, which is renamed onto the target
(``os.replace``, atomic within one file system) only when the writer returns, and removed when it raises.
The temp name keeps the target's suffix, so writers that pick the format from it (``matplotlib`` ``savefig``,
``imageio``) write the right one. It lives in ``envs``, which the grid world and ``crowdgrid.policies``
import as well.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = ["atomic_path", "write_text_atomic"]


def _temp_path(path: Path) -> Path:
    """The hidden temp file :func:`atomic_path` writes before the rename: ``.<stem>.tmp<suffix>`` beside
    ``path``."""
    return path.with_name(f".{path.stem}.tmp{path.suffix}")


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temp path in ``path``'s folder for a writer to fill; on a clean exit it replaces ``path``, on
    an exception it is removed (``path`` is left as it was) and the exception propagates.

    ::

        with atomic_path(out / "curves.png") as tmp:
            fig.savefig(tmp)
    """
    path = Path(path)
    tmp = _temp_path(path)
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_text_atomic(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` whole (:func:`atomic_path`)."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)
