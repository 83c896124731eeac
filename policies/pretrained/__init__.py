"""Shipped robot-module checkpoints of the crowd presets, addressed as ``pretrained:<name>``.

Each entry is a directory here holding one RLlib ``RLModule`` checkpoint (``class_and_ctor_args.pkl``,
``module_state.pkl``, ``metadata.json``; tens of kB) plus ``info.json``: the preset, algorithm, seed, env
steps trained, the env configuration the policy expects (e.g. the predictor) and the exact command that
produced it. ``crowdgrid evaluate pretrained:ours-cv crowdgrid/CrowdNav-v0`` goes through
:func:`resolve` (wired into :func:`crowdgrid.policies.evaluate.load_policy` and the CLI).

This module is the catalogue only (paths and metadata, no torch); the loader is
:func:`crowdgrid.policies.evaluate.load_pretrained`::

    from crowdgrid.policies.evaluate import load_pretrained
    policy = load_pretrained("ours-cv")          # a greedy ModulePolicy
    action = policy.act(observation)             # observation: the crowd env's Dict obs
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

__all__ = ["PREFIX", "available", "info", "is_pretrained", "resolve", "ship"]

PREFIX = "pretrained:"
_ROOT = Path(__file__).resolve().parent


def available() -> list[str]:
    """Names of the shipped checkpoints (directories here with a module checkpoint)."""
    return sorted(p.name for p in _ROOT.iterdir() if p.is_dir() and (p / "module_state.pkl").exists())


def is_pretrained(name: str) -> bool:
    """Whether ``name`` uses the ``pretrained:`` prefix."""
    return str(name).startswith(PREFIX)


def resolve(name: str) -> Path:
    """The checkpoint directory of ``pretrained:<name>`` (or bare ``<name>``); ``ValueError`` if unknown."""
    key = name[len(PREFIX) :] if is_pretrained(name) else name
    path = _ROOT / key
    if not key or "/" in key or not (path / "module_state.pkl").exists():
        raise ValueError(f"unknown pretrained policy {name!r}; available: {', '.join(available()) or 'none'}")
    return path


def info(name: str) -> dict[str, Any]:
    """The checkpoint's ``info.json`` (preset, algo, seed, steps, env_config, command)."""
    path = resolve(name) / "info.json"
    return json.loads(path.read_text()) if path.exists() else {}


def ship(module_dir: str | Path, name: str, meta: dict[str, Any], root: str | Path | None = None) -> Path:
    """Copy an RLModule checkpoint directory to ``<root>/<name>/`` (default: here) with ``info.json``.

    ``meta`` should hold ``preset``, ``algo``, ``seed``, ``timesteps``, ``env_config`` and ``command``.
    Only the module's own files are copied; ``ValueError`` if ``module_dir`` is not a module checkpoint.
    """
    import shutil

    src = Path(module_dir)
    files = ("class_and_ctor_args.pkl", "module_state.pkl", "metadata.json")
    if not all((src / f).exists() for f in files[:2]):
        raise ValueError(f"{str(module_dir)!r} is not an RLModule checkpoint directory")
    dst = Path(root or _ROOT) / name
    dst.mkdir(parents=True, exist_ok=True)
    for f in files:
        if (src / f).exists():
            shutil.copy2(src / f, dst / f)
    (dst / "info.json").write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
    return dst
