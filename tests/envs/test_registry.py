"""The registry is the one table of IDs, cheap to import, and usable from another codebase."""

from __future__ import annotations

import subprocess
import sys

import pytest

from crowdgrid.envs.registry import ENV_SPECS, get_spec


def test_import_pulls_no_ray_or_torch() -> None:
    code = (
        "import sys, crowdgrid.envs, crowdgrid.gridworld, gymnasium;"
        "assert 'ray' not in sys.modules and 'torch' not in sys.modules, sorted(sys.modules);"
        "ids = [k for k in gymnasium.registry if k.startswith('crowdgrid/')];"
        "print(len(ids))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert int(out.stdout.strip()) == len(ENV_SPECS)


def test_unknown_id_names_it() -> None:
    with pytest.raises(ValueError, match="crowdgrid/Nope-v0"):
        get_spec("crowdgrid/Nope-v0")


def test_ids_are_versioned() -> None:
    for env_id in ENV_SPECS:
        assert env_id.startswith("crowdgrid/") and env_id.rsplit("-v", 1)[1].isdigit()
