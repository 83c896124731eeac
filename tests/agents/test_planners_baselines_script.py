"""examples/crowd_baselines.py: PL+jump bookkeeping, the ±4-point parity check, a tiny end-to-end run."""

from __future__ import annotations

import numpy as np
import pytest

from crowdgrid.agents.protocols import WorldView


@pytest.fixture(scope="module")
def baselines(load_example):
    return load_example("crowd_baselines")


class _Constant:
    def __init__(self, command):
        self.command = np.asarray(command, dtype=float)

    def reset(self, seed=None):
        pass

    def act(self, observation, world):
        return self.command


def _world(position):
    return WorldView(
        robot_position=np.asarray(position, dtype=float),
        robot_velocity=np.zeros(2),
        robot_radius=0.3,
        robot_goal=np.zeros(2),
        robot_v_pref=1.0,
        human_position=np.zeros((0, 2)),
        human_velocity=np.zeros((0, 2)),
        human_radius=np.zeros(0),
        human_visible=np.zeros(0, bool),
        dt=0.25,
    )


def test_path_tracker_jumps_from_final_position_to_next_start(baselines):
    tracker = baselines.PathTracker(_Constant([1.0, 0.0]))
    # episode 1 starts at (0, 0), last seen at (2, 0): final position (2.25, 0)
    tracker.reset(seed=0)
    tracker.act({}, _world([0.0, 0.0]))
    tracker.act({}, _world([2.0, 0.0]))
    # episode 2 starts at (2.25, 3), one step: final (2.5, 3)
    tracker.reset(seed=1)
    tracker.act({}, _world([2.25, 3.0]))
    np.testing.assert_allclose(tracker.starts, [[0.0, 0.0], [2.25, 3.0]])
    np.testing.assert_allclose(tracker.ends, [[2.25, 0.0], [2.5, 3.0]])
    # episode 1 -> start of 2: 3 m; the last episode wraps to the first start: |(2.5, 3)|
    np.testing.assert_allclose(tracker.jumps(), [3.0, np.hypot(2.5, 3.0)])


def test_parity_row_uses_four_points_on_sr_cr_tr(baselines):
    from crowdgrid.envs.evaluation import EvaluationResult
    from crowdgrid.envs.metrics import EpisodeRecord

    def record(outcome):
        return EpisodeRecord(outcome, 10, 0.25, 50.0, 1.0, 0, (), False, float("nan"), outcome == "collision")

    # paper in-dist. ORCA: 67.84 / 27.52 / 4.64; 68 / 28 / 4 of 100 episodes is within 4 points
    records = [record("success")] * 68 + [record("collision")] * 28 + [record("timeout")] * 4
    res = EvaluationResult("crowdgrid/CrowdNav-v0", "ORCA", tuple(records), (0,) * 100)
    row = baselines.parity_row("default", "orca", res)
    assert row["within ±4"] == "yes" and row["ΔSR"] == "+0.16" and row["ΔTR"] == "-0.64"
    records = [record("success")] * 80 + [record("collision")] * 16 + [record("timeout")] * 4
    res = EvaluationResult("crowdgrid/CrowdNav-v0", "ORCA", tuple(records), (0,) * 100)
    assert baselines.parity_row("default", "orca", res)["within ±4"] == "no"


def test_tiny_run_writes_pl_jump_and_parity(baselines, tmp_path):
    results = baselines.main(
        ["--episodes", "2", "--seeds", "0", "--settings", "default", "--reference", "--out", str(tmp_path)]
    )
    assert len(results) == 2 and all(len(r.records) == 2 for r in results)
    text = (tmp_path / "baselines_reference.md").read_text()
    assert "PL+jump" in text and "within ±4" in text and "ORCA (ours, reference planner)" in text
    csv = (tmp_path / "baselines_reference.csv").read_text().splitlines()
    assert csv[0].endswith("PL+jump,episodes,faithful,reference") and len(csv) == 3
