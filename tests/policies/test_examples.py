"""The RLlib examples run end to end at a tiny size (subprocesses, own Ray instance each)."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.rllib

ROOT = Path(__file__).resolve().parents[2]


def _run(script: str, *args: str, tmp_path: Path) -> str:
    ray_tmp = tempfile.mkdtemp(prefix="cg-ray-")  # short: Ray's socket paths must stay < 108 bytes
    env = {**os.environ, "RAY_TMPDIR": ray_tmp, "RAY_AUTH_MODE": "disabled"}
    proc = subprocess.run(
        [sys.executable, str(ROOT / "examples" / script), *args],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stdout


def test_train_gridworld_example_tiny(tmp_path):
    out = _run(
        "train_gridworld.py",
        *("--preset", "tiny", "--timesteps", "256", "--episodes", "3", "--output", str(tmp_path / "run")),
        tmp_path=tmp_path,
    )
    assert "| masked PPO |" in out and "| ShortestPathRobot |" in out


def test_ppo_lag_example_tiny(tmp_path):
    out = _run(
        "ppo_lag_gridworld.py",
        *("--preset", "tiny", "--timesteps", "256", "--episodes", "3", "--output", str(tmp_path / "lag")),
        tmp_path=tmp_path,
    )
    assert "PPO-Lag cost" in out and "| ppo-lag |" in out
    assert (tmp_path / "lag" / "cost_curves.png").exists()
