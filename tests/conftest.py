"""Suite-wide setup: keep Ray's side effects (``~/ray_results``, ``~/.ray``, logs) inside a temp dir.

``HOME`` and ``RAY_TMPDIR`` must be set before Ray is imported anywhere, so this runs at collection time.
Per-area fixtures (ASCII sites, crowd states, the shared ``ray_session``) live in the sub-folders'
``conftest.py`` files.
"""

from __future__ import annotations

import importlib.util
import os
import sys
import tempfile
from pathlib import Path

import pytest

_ROOT = Path(__file__).resolve().parents[1]

_SANDBOX = tempfile.mkdtemp(prefix="crowdgrid-tests-")
os.environ["HOME"] = _SANDBOX
os.environ.setdefault("RAY_TMPDIR", os.path.join(_SANDBOX, "ray"))
os.environ.setdefault("RAY_AUTH_MODE", "disabled")
os.environ.setdefault("TUNE_RESULT_DIR", os.path.join(_SANDBOX, "ray_results"))
os.makedirs(os.environ["RAY_TMPDIR"], exist_ok=True)


@pytest.fixture(scope="session")
def load_example():
    """``load_example("name")`` imports ``examples/name.py`` as module ``name`` (examples are no package)."""

    def load(name: str):
        spec = importlib.util.spec_from_file_location(name, _ROOT / "examples" / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module  # dataclasses look their module up there
        spec.loader.exec_module(module)
        return module

    return load
