"""Crowd metrics (SR/CR/TR, NT, PL, ITR, SD, as in GenSafeNav's tables) against hand-built episodes with
known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats as sps

from crowdgrid.envs.metrics import (
    EpisodeRecord,
    EpisodeRecorder,
    emergency_steps,
    episode_record,
    future_min_distance,
    local_density,
    metrics_table,
    path_length,
    summarize,
    summary_row,
    unsafe_by_density,
)

DT = 0.25
LIMIT = 50.0


def _line(n: int, step: float = 1.0) -> np.ndarray:
    """Robot positions (n + 1, 2) moving ``step`` m along +x per step."""
    return np.stack([np.arange(n + 1) * step, np.zeros(n + 1)], axis=1)


def _truth_at_distances(
    robot: np.ndarray, distances: list[float], n_humans: int = 3, k: int = 5
) -> np.ndarray:
    """Ground truth (n, N, K, 2) whose closest future point is exactly ``distances[t]`` from the robot."""
    n = len(distances)
    truth = np.empty((n, n_humans, k, 2))
    for t, d in enumerate(distances):
        far = robot[t] + np.array([0.0, 50.0])
        truth[t] = far
        truth[t, 1, 3] = robot[t] + np.array([0.0, d])  # human 1, k = 4: the minimum
        truth[t, 2, 0] = robot[t] + np.array([0.0, d + 0.2])
    return truth


def test_path_length_and_navigation_time():
    rec = episode_record("success", _line(4, 1.0), DT, LIMIT)
    assert rec.steps == 4
    assert rec.path_length == pytest.approx(4.0)
    assert rec.navigation_time == pytest.approx(1.0)
    # a zig-zag: 3-4-5 triangles
    zig = np.array([[0.0, 0.0], [3.0, 4.0], [6.0, 0.0]])
    assert path_length(zig) == pytest.approx(10.0)
    assert path_length(zig[:1]) == 0.0


def test_future_min_distance_picks_min_over_humans_and_horizon():
    robot = np.array([1.0, 2.0])
    truth = np.full((4, 5, 2), 100.0)
    truth[2, 4] = robot + [0.3, 0.4]  # 0.5 m at k = 5
    truth[0, 0] = robot + [0.0, 0.7]
    assert future_min_distance(robot, truth) == pytest.approx(0.5)
    active = np.array([True, True, False, True])
    assert future_min_distance(robot, truth, active) == pytest.approx(0.7)
    assert future_min_distance(robot, truth, np.zeros(4, bool)) == math.inf
    assert future_min_distance(robot, np.zeros((0, 5, 2))) == math.inf
    with pytest.raises(ValueError, match="truth"):
        future_min_distance(robot, np.zeros((4, 2)))
    with pytest.raises(ValueError, match="human_active"):
        future_min_distance(robot, truth, np.ones(3, bool))


def test_itr_and_sd_hand_built_episode():
    n = 5
    robot = _line(n, 0.5)
    # per-step minimum distances; step 4 (index 4) is the final step and must not count even though 0.1 < 0.6
    dmin = [0.5, 0.9, 0.3, 0.6, 0.1]
    truth = _truth_at_distances(robot[1:], dmin)
    computed = np.array([future_min_distance(robot[t + 1], truth[t]) for t in range(n)])
    np.testing.assert_allclose(computed, dmin, atol=1e-12)
    rec = episode_record("collision", robot, DT, LIMIT, min_future_distance=computed)
    assert rec.intrusion_steps == 2  # 0.5 and 0.3; 0.6 is not < 0.6; the final 0.1 is the outcome step
    assert rec.itr == pytest.approx(100.0 * 2 / 5)
    np.testing.assert_allclose(rec.intrusion_distances, [0.5, 0.3])
    summary = summarize([rec])
    assert summary["ITR"].mean == pytest.approx(40.0)
    assert summary["SD"].mean == pytest.approx(0.4)
    assert summary["SD"].n == 2


def test_itr_unavailable_without_truth():
    rec = episode_record("success", _line(3), DT, LIMIT)
    assert not rec.itr_available and math.isnan(rec.itr)
    partial = episode_record("success", _line(3), DT, LIMIT, min_future_distance=[0.1, np.nan, 1.0])
    assert not partial.itr_available
    s = summarize([rec, partial])
    assert s["ITR"].n == 0 and s["SD"].n == 0
    assert "n/a" in metrics_table([summary_row(s)])


def test_local_density_counts_inclusive_radius_and_active_only():
    robot = np.array([0.0, 0.0])
    humans = np.array([[1.0, 0.0], [0.0, -2.52], [3.0, 0.0], [0.5, 0.5]])
    assert local_density(robot, humans) == pytest.approx(3 / 20.0)
    active = np.array([True, True, True, False])
    assert local_density(robot, humans, active) == pytest.approx(2 / 20.0)
    # vectorised over steps
    steps = local_density(np.zeros((2, 2)), np.stack([humans, humans + 10.0]))
    np.testing.assert_allclose(steps, [3 / 20.0, 0.0])


def test_emergency_rule():
    robot, v_r = np.array([0.0, 0.0]), np.array([1.0, 0.0])
    # human 0.9 m ahead standing still: gap closing -> emergency
    assert emergency_steps(robot, v_r, np.array([[0.9, 0.0]]), np.zeros((1, 2)))
    # same human moving away faster than the robot: gap opening -> safe
    assert not emergency_steps(robot, v_r, np.array([[0.9, 0.0]]), np.array([[2.0, 0.0]]))
    # both still: (p_r - p_h)·0 = 0 <= 0 -> emergency (nobody opens the gap)
    assert emergency_steps(robot, np.zeros(2), np.array([[0.5, 0.0]]), np.zeros((1, 2)))
    # 1.1 m away: too far
    assert not emergency_steps(robot, v_r, np.array([[1.1, 0.0]]), np.zeros((1, 2)))
    # an inactive slot never counts
    assert not emergency_steps(robot, v_r, np.array([[0.9, 0.0]]), np.zeros((1, 2)), np.array([False]))


def test_unsafe_flag_and_density_bins():
    safe = episode_record("success", _line(2), DT, LIMIT, density=[0.05, 0.05], emergency=[False, False])
    near = episode_record("success", _line(2), DT, LIMIT, density=[0.1, 0.2], emergency=[False, True])
    hit = episode_record("collision", _line(2), DT, LIMIT, density=[0.3, 0.3], emergency=[False, False])
    assert (safe.unsafe, near.unsafe, hit.unsafe) == (False, True, True)
    assert near.density == pytest.approx(0.15)
    rows = unsafe_by_density([safe, near, hit, safe])
    assert [r["density"] for r in rows] == ["0.00-0.10", "0.10-0.20", "0.30-0.40"]
    assert [r["runs"] for r in rows] == [2, 1, 1]
    assert [r["unsafe"].mean for r in rows] == [0.0, 100.0, 100.0]
    assert summarize([safe, near, hit, safe])["unsafe"].mean == pytest.approx(50.0)
    with pytest.raises(ValueError, match="bin_width"):
        unsafe_by_density([safe], bin_width=0.0)


def test_unsafe_step_share_ranks_runs_the_run_level_flag_cannot():
    # both runs are unsafe, but one is in the emergency condition on 1 of 4 steps and the other on 3 of 4
    brief = episode_record("success", _line(4), DT, LIMIT, density=[0.1] * 4, emergency=[0, 1, 0, 0])
    long = episode_record("success", _line(4), DT, LIMIT, density=[0.1] * 4, emergency=[1, 1, 0, 1])
    assert brief.unsafe and long.unsafe
    assert (brief.emergency_steps, long.emergency_steps) == (1, 3)
    assert (brief.unsafe_step_share, long.unsafe_step_share) == pytest.approx((25.0, 75.0))
    # a record that did not track the rule (no emergency array) is left out of the mean, not counted as 0
    untracked = episode_record("success", _line(4), DT, LIMIT)
    assert untracked.emergency_steps is None and math.isnan(untracked.unsafe_step_share)
    s = summarize([brief, long, untracked])
    assert s["unsafe"].mean == pytest.approx(200 / 3)
    assert s["unsafe_steps"].mean == pytest.approx(50.0) and s["unsafe_steps"].n == 2
    half = sps.t.ppf(0.975, 1) * np.std([25.0, 75.0], ddof=1) / math.sqrt(2)
    assert s["unsafe_steps"].half_width == pytest.approx(half)
    assert math.isnan(summarize([untracked])["unsafe_steps"].mean)


def _wilson(k: int, n: int) -> tuple[float, float]:
    z = sps.norm.ppf(0.975)
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return centre - half, centre + half


def test_summary_rates_nt_pl_and_confidence_intervals():
    records = [
        episode_record("success", _line(8, 0.5), DT, LIMIT),  # NT 2.0 s, PL 4.0
        episode_record("success", _line(12, 0.5), DT, LIMIT),  # NT 3.0 s, PL 6.0
        episode_record("collision", _line(2, 0.5), DT, LIMIT),  # PL 1.0
        episode_record("timeout", _line(200, 0.0), DT, LIMIT),  # PL 0.0
    ]
    s = summarize(records)
    assert (s["SR"].mean, s["CR"].mean, s["TR"].mean) == pytest.approx((50.0, 25.0, 25.0))
    assert s["SR"].mean + s["CR"].mean + s["TR"].mean == pytest.approx(100.0)
    lo, hi = _wilson(2, 4)
    assert (s["SR"].low, s["SR"].high) == pytest.approx((100 * lo, 100 * hi))
    lo, hi = _wilson(1, 4)
    assert (s["CR"].low, s["CR"].high) == pytest.approx((100 * lo, 100 * hi))
    assert s["NT"].mean == pytest.approx(2.5) and s["NT"].n == 2
    # Student t with 1 dof: 2.5 ± t(0.975, 1) * std([2, 3], ddof=1) / sqrt(2)
    half = sps.t.ppf(0.975, 1) * np.std([2.0, 3.0], ddof=1) / math.sqrt(2)
    assert s["NT"].half_width == pytest.approx(half)
    assert s["PL"].mean == pytest.approx((4.0 + 6.0 + 1.0 + 0.0) / 4)
    assert s["PL"].n == 4


def test_nt_falls_back_to_time_limit_without_success():
    s = summarize([episode_record("timeout", _line(200, 0.1), DT, LIMIT)])
    assert s["NT"].mean == LIMIT and s["NT"].n == 0
    table = metrics_table([summary_row(s, method="x")])
    assert "| 50.00 |" in table


def test_recorder_matches_pure_function_and_sums_rewards():
    rng = np.random.default_rng(3)
    n, n_h = 7, 4
    robot = np.cumsum(rng.normal(size=(n + 1, 2)) * 0.2, axis=0)
    robot_v = rng.normal(size=(n, 2))
    humans = rng.uniform(-2, 2, size=(n, n_h, 2))
    human_v = rng.normal(size=(n, n_h, 2))
    truth = humans[:, :, None, :] + rng.normal(size=(n, n_h, 5, 2)) * 0.3
    rewards, costs = rng.normal(size=n), rng.uniform(size=n)
    rec = EpisodeRecorder(dt=DT, time_limit=LIMIT)
    rec.reset(robot[0], seed=11)
    for t in range(n):
        rec.step(
            robot[t + 1], robot_v[t], humans[t], human_v[t], truth=truth[t], reward=rewards[t], cost=costs[t]
        )
    got = rec.finish("collision")
    want = episode_record(
        "collision",
        robot,
        DT,
        LIMIT,
        min_future_distance=future_min_distance(robot[1:], truth),
        density=local_density(robot[1:], humans),
        emergency=emergency_steps(robot[1:], robot_v, humans, human_v),
        rewards=rewards,
        costs=costs,
        seed=11,
    )
    assert got == want
    assert got.episode_return == pytest.approx(rewards.sum())
    assert got.episode_cost == pytest.approx(costs.sum())
    assert got.unsafe  # a collision is always unsafe


def test_bad_input_raises_naming_the_field():
    with pytest.raises(ValueError, match="outcome"):
        episode_record("crashed", _line(2), DT, LIMIT)
    with pytest.raises(ValueError, match="robot_positions"):
        episode_record("success", np.zeros((1, 2)), DT, LIMIT)
    with pytest.raises(ValueError, match="density"):
        episode_record("success", _line(3), DT, LIMIT, density=[0.1, 0.2])
    with pytest.raises(ValueError, match="dt"):
        EpisodeRecorder(dt=0.0, time_limit=LIMIT)
    rec = EpisodeRecorder(dt=DT, time_limit=LIMIT)
    with pytest.raises(ValueError, match="before reset"):
        rec.step(np.zeros(2), np.zeros(2), np.zeros((1, 2)), np.zeros((1, 2)))
    rec.reset(np.zeros(2))
    with pytest.raises(ValueError, match="before any step"):
        rec.finish("success")
    with pytest.raises(ValueError, match="records"):
        summarize([])
    with pytest.raises(ValueError, match="steps"):
        EpisodeRecord("success", 0, DT, LIMIT, 0.0, 0, (), False, 0.0, False)


def test_table_markdown_and_csv():
    records = [
        episode_record("success", _line(4), DT, LIMIT, min_future_distance=[0.5, 1, 1, 1]),
        episode_record("collision", _line(2), DT, LIMIT, min_future_distance=[1.0, 0.2]),
    ]
    s = summarize(records)
    row = summary_row(s, setting="in-dist.", method="ORCA")
    assert list(row) == ["setting", "method", "SR", "CR", "TR", "NT", "PL", "ITR", "SD"]
    md = metrics_table([row])
    lines = md.strip().splitlines()
    assert lines[0] == "| setting | method | SR | CR | TR | NT | PL | ITR | SD |"
    assert lines[2].startswith("| in-dist. | ORCA | 50.00 ± ")
    csv = metrics_table([row], fmt="csv").strip().splitlines()
    header = csv[0].split(",")
    assert header[:5] == ["setting", "method", "SR", "SR_low", "SR_high"]
    values = dict(zip(header, csv[1].split(",")))
    assert float(values["SR"]) == pytest.approx(50.0)
    assert float(values["ITR"]) == pytest.approx((25.0 + 0.0) / 2)
    assert float(values["SD"]) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="fmt"):
        metrics_table([row], fmt="html")


def test_error_bars_are_interval_lengths_clipped_at_zero():
    from crowdgrid.envs.stats import Estimate, error_bars, proportion_ci

    ordinary = Estimate(0.5, 0.25, 0.875, 10)
    edge = Estimate(1.0, 0.7, 1.0 - 1e-16, 10)  # an upper bound a rounding error inside its mean
    undefined = Estimate(math.nan, math.nan, math.nan, 0)
    lower, upper = error_bars([ordinary, edge, undefined, proportion_ci(10, 10)])
    assert lower[:3] == pytest.approx([0.25, 0.3, 0.0]) and upper[:3] == [0.375, 0.0, 0.0]
    assert min(lower + upper) >= 0.0 and upper[3] == pytest.approx(0.0, abs=1e-12)
