"""Run directories of ``crowdgrid train``: atomic checkpoints, resume look-up, ``run.json`` and metrics.

A run directory holds ``run.json`` (what the run is: env ID, algorithm, preset name, seed, env overrides,
and one ``calls`` entry per ``crowdgrid train`` call on it), ``preset.yaml``, ``metrics.csv``, ``tb/`` and
``checkpoints/``. Each checkpoint is written into a hidden temp folder next to its final name; the
completeness marker :data:`MARKER` (iteration, timesteps and the size of every file) is written last, then
the folder is renamed into place, so a kill at any point leaves every earlier checkpoint whole. Resuming
picks the newest checkpoint whose marker matches its files. Only the last ``keep`` periodic checkpoints are
kept (and ``final``). Nothing here imports Ray or torch.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from crowdgrid.envs.atomic import atomic_path, write_text_atomic

__all__ = [
    "MARKER",
    "CheckpointInfo",
    "complete_checkpoints",
    "is_complete",
    "latest_checkpoint",
    "load_run",
    "prune_checkpoints",
    "resolve_resume",
    "restore_newest",
    "truncate_metrics",
    "write_checkpoint",
    "write_run",
]

MARKER = "crowdgrid_checkpoint.json"
"""Completeness marker of a checkpoint folder, written after every other file."""
RUN_FILE = "run.json"


@dataclass(frozen=True)
class CheckpointInfo:
    """A complete checkpoint."""

    path: Path
    iteration: int
    timesteps: float


def _file_sizes(folder: Path) -> dict[str, int]:
    out = {}
    for p in sorted(folder.rglob("*")):
        if p.is_file() and p.name != MARKER:
            out[p.relative_to(folder).as_posix()] = p.stat().st_size
    return out


def write_checkpoint(
    save: Callable[[str], Any], checkpoints: Path, name: str, iteration: int, timesteps: float
) -> Path:
    """``save(path)`` into ``checkpoints/.tmp-<name>``, add the marker, then rename to ``checkpoints/<name>``.

    An existing ``<name>`` (``final`` of an earlier call) is replaced: it is first renamed aside, so that a
    kill between the renames leaves it (complete, marked) under ``.old-<name>``, where the look-up finds it.
    """
    checkpoints.mkdir(parents=True, exist_ok=True)
    tmp = checkpoints / f".tmp-{name}"
    shutil.rmtree(tmp, ignore_errors=True)
    save(str(tmp.resolve()))
    marker = {"iteration": int(iteration), "timesteps": float(timesteps), "files": _file_sizes(tmp)}
    with (tmp / MARKER).open("w") as fh:
        json.dump(marker, fh)
        fh.flush()
        os.fsync(fh.fileno())
    final = checkpoints / name
    old = checkpoints / f".old-{name}"
    shutil.rmtree(old, ignore_errors=True)
    if final.exists():
        final.rename(old)
    tmp.rename(final)
    shutil.rmtree(old, ignore_errors=True)
    return final


def is_complete(folder: Path) -> CheckpointInfo | None:
    """The checkpoint's info if its marker is present and every listed file has its recorded size."""
    try:
        marker = json.loads((folder / MARKER).read_text())
        files = marker["files"]
        for rel, size in files.items():
            if (folder / rel).stat().st_size != size:
                return None
        if not files or "rllib_checkpoint.json" not in files:
            return None
        return CheckpointInfo(folder, int(marker["iteration"]), float(marker["timesteps"]))
    except (OSError, ValueError, KeyError, TypeError):
        return None


def complete_checkpoints(checkpoints: Path) -> list[CheckpointInfo]:
    """Complete checkpoints under ``checkpoints/`` (temp and set-aside folders included), oldest first."""
    if not checkpoints.is_dir():
        return []
    found = [info for p in checkpoints.iterdir() if p.is_dir() and (info := is_complete(p)) is not None]
    return sorted(found, key=lambda c: (c.iteration, c.path.name == "final"))


def latest_checkpoint(checkpoints: Path) -> CheckpointInfo | None:
    """The newest complete checkpoint, or None."""
    found = complete_checkpoints(checkpoints)
    return found[-1] if found else None


def prune_checkpoints(checkpoints: Path, keep: int) -> None:
    """Delete all but the newest ``keep`` periodic ``iter_*`` checkpoints (``final`` stays), and stale
    temp folders of incomplete writes."""
    periodic = sorted(p for p in checkpoints.glob("iter_*") if p.is_dir())
    for p in periodic[: max(0, len(periodic) - keep)]:
        shutil.rmtree(p, ignore_errors=True)
    for p in checkpoints.glob(".tmp-*"):
        shutil.rmtree(p, ignore_errors=True)


def restore_newest(
    restore: Callable[[str], Any], checkpoints: Path, first: CheckpointInfo | None = None
) -> CheckpointInfo | None:
    """``restore(path)`` the newest loadable complete checkpoint under ``checkpoints/`` (``first`` before
    the others, when given) and return it; None if there is none (the run restarts at iteration 0). One
    that fails to load is reported on stderr and the previous one is tried; ``RuntimeError`` if none loads.
    ``restore`` is e.g. ``algorithm.restore_from_path``."""
    candidates = [first] if first is not None else []
    candidates += [
        c for c in reversed(complete_checkpoints(checkpoints)) if first is None or c.path != first.path
    ]
    errors = []
    for info in candidates:
        try:
            restore(str(info.path.resolve()))
            return info
        except Exception as exc:  # a damaged checkpoint: fall back to the previous one
            errors.append(f"{info.path.name}: {type(exc).__name__}: {exc}")
            print(f"crowdgrid: warning: checkpoint {info.path} does not load ({type(exc).__name__}); "
                  "trying the previous one", file=sys.stderr, flush=True)  # fmt: skip
    if errors:
        raise RuntimeError("no checkpoint of the run loads: " + "; ".join(errors))
    return None


def resolve_resume(path: str | Path) -> tuple[Path, CheckpointInfo | None]:
    """``(run_dir, checkpoint)`` of ``--resume PATH``: a run directory (its newest complete checkpoint) or
    a checkpoint inside one (that one if complete, else the newest complete one). ``checkpoint`` is None
    when the run has none yet (it then restarts from iteration 0). ``ValueError`` if ``PATH`` is neither."""
    p = Path(path)
    if not p.exists():
        raise ValueError(f"--resume {str(path)!r} does not exist")
    if (p / RUN_FILE).is_file():
        return p, latest_checkpoint(p / "checkpoints")
    if p.parent.name == "checkpoints" and (p.parent.parent / RUN_FILE).is_file():
        run_dir = p.parent.parent
        info = is_complete(p)
        if info is None:
            info = latest_checkpoint(p.parent)
            if info is None:
                raise ValueError(
                    f"--resume: {p} is an incomplete checkpoint and {run_dir} has no complete one"
                )
        return run_dir, info
    raise ValueError(
        f"--resume {str(path)!r} is not a crowdgrid run directory (no run.json) or a checkpoint in one"
    )


def load_run(run_dir: Path) -> dict[str, Any]:
    """``run.json`` of a run directory (``ValueError`` if unreadable)."""
    try:
        data = json.loads((run_dir / RUN_FILE).read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"--resume: cannot read {run_dir / RUN_FILE}: {exc}") from None
    for key in ("env_id", "algo", "preset", "seed"):
        if key not in data:
            raise ValueError(f"--resume: {run_dir / RUN_FILE} has no {key!r}")
    data.setdefault("env_config", {})
    data.setdefault("calls", [])
    return data


def write_run(run_dir: Path, data: dict[str, Any]) -> None:
    """Write ``run.json`` whole (:func:`~crowdgrid.envs.atomic.write_text_atomic`)."""
    write_text_atomic(run_dir / RUN_FILE, json.dumps(data, indent=2))


def new_call(**fields: Any) -> dict[str, Any]:
    """One ``calls`` entry of ``run.json``."""
    return {"started": time.strftime("%Y-%m-%dT%H:%M:%S"), **fields}


def truncate_metrics(csv_path: Path, iteration: int, columns: list[str]) -> int:
    """Keep the rows of ``metrics.csv`` up to ``iteration`` (rows after it are redone by the resumed run;
    a torn last line is dropped); rewrite atomically with the header. Returns the rows kept."""
    rows: list[dict[str, str]] = []
    if csv_path.exists():
        with csv_path.open(newline="") as fh:
            for row in csv.DictReader(fh):
                try:
                    it = float(row.get("iteration") or "nan")
                except ValueError:
                    continue
                if it <= iteration and all(row.get(c) not in (None, "") for c in columns[:2]):
                    rows.append(row)
    seen: dict[float, dict[str, str]] = {}
    for row in rows:
        seen[float(row["iteration"])] = row
    kept = [seen[k] for k in sorted(seen)]
    with atomic_path(csv_path) as tmp, tmp.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=columns, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(kept)
    return len(kept)
