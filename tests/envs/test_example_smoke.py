"""CI smoke run of ``examples/coverage_under_shift.py`` (tiny sizes): it runs and writes the PNG."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "examples" / "coverage_under_shift.py"


def test_coverage_under_shift_example_writes_png(tmp_path):
    pytest.importorskip("matplotlib")
    out = tmp_path / "coverage.png"
    cmd = [sys.executable, str(SCRIPT), "--steps", "12", "--num-envs", "2", "--stream-length", "3000",
           "--period", "1000", "--window", "200", "--out", str(out)]  # fmt: skip
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert out.exists() and out.stat().st_size > 10_000
    assert "crowd rushing: k=5" in res.stdout
