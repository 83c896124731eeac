"""examples/crowd_seed_planners.py: a tiny run's table, and ``--robot-visible`` reaching the env."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def script():
    path = ROOT / "examples" / "crowd_seed_planners.py"
    spec = importlib.util.spec_from_file_location("crowd_seed_planners", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["crowd_seed_planners"] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def test_tiny_run_writes_the_table(script, tmp_path):
    script.main(["--planners", "dwa", "--episodes", "2", "--seeds", "0", "--settings", "default",
                 "--out", str(tmp_path)])  # fmt: skip
    lines = (tmp_path / "planners.md").read_text().splitlines()
    assert lines[0].startswith("| setting | method | episodes | SR | CR | TR |")
    assert len(lines) == 3 and lines[2].startswith("| in-dist. | dwa | 2 |")


def test_robot_visible_reaches_the_env_and_drops_the_paper_row(script, tmp_path, monkeypatch):
    seen = []
    real = script.evaluate

    def spy(env_id, policy, episodes, seeds, **kwargs):
        seen.append(kwargs.get("robot_visible", False))
        return real(env_id, policy, episodes, seeds, **kwargs)

    monkeypatch.setattr(script, "evaluate", spy)
    argv = ["--planners", "dwa", "mpc", "--episodes", "1", "--seeds", "0", "--settings", "default"]
    script.main([*argv, "--out", str(tmp_path / "hidden")])
    script.main([*argv, "--robot-visible", "--out", str(tmp_path / "visible")])
    assert seen == [False, False, True, True]
    hidden = (tmp_path / "hidden" / "planners.md").read_text()
    visible = (tmp_path / "visible" / "planners.md").read_text()
    assert "MPC (paper)" in hidden and "MPC (paper)" not in visible  # the paper hides the robot
    assert visible.count("in-dist., robot visible") == 2
