"""Calibrated action sets (``crowdgrid.gridworld.calibration``): oracle actions on hand-built sites, the
coverage guarantee of the Beta-corrected split-conformal threshold, and backtracking out of a dead end.

Budget: the held-out coverage fixture draws 1000 states of the obstacle site; the whole file took 60-90 s
on the loaded 2-core development machine (a fraction of that on a free core).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from crowdgrid.envs.conformal import beta_adjusted_alpha
from crowdgrid.gridworld import calibration as cal
from crowdgrid.gridworld.single_agent import ConstructionSiteEnv

LEFT, RIGHT, UP, DOWN, CONNECT = range(5)

# The robot (1, 2) must go round the wall to reach the object (5, 2); the human (3, 1) walks down towards
# the object's free neighbours, so its next cell is (3, 2) or (4, 1).
DETOUR_SITE = """
#######
#..H..#
#R.#.B#
#.....#
#######
"""

# Robot in the open; the deterministic human (1, 1) steps right into (2, 1), the cell above the robot.
NEXT_CELL_SITE = """
######
#H...#
#.R..#
#...B#
######
"""


def _env(layout: str, **kw) -> ConstructionSiteEnv:
    env = ConstructionSiteEnv(layout=layout, **kw)
    env.reset(seed=0)
    return env


def test_oracle_is_connect_when_legal_and_shortest_moves_otherwise():
    env = _env("#####\n#RB.#\n#H..#\n#####")
    assert cal.oracle_actions(env) == [CONNECT]
    env = _env(DETOUR_SITE)
    # The human's A* step from (3, 1) is (4, 1), towards the object's neighbour (5, 1). BFS from the
    # object's free neighbours (4, 2), (5, 1), (5, 3) with (4, 1) blocked: right (2, 2) and down (1, 3)
    # are 4 moves away along the bottom row; up (1, 1) leads into the top row, cut off at (4, 1).
    assert cal.next_cells(env) == ((4, 1), None)
    assert cal.oracle_actions(env) == [RIGHT, DOWN]


def test_oracle_avoids_the_humans_next_cell():
    env = _env(NEXT_CELL_SITE)
    # the human heads for the object's neighbours (3, 3) / (4, 2); its first A* step (ties broken in
    # action order left, right, up, down) is right, into (2, 1): the robot's up move would collide
    assert cal.next_cells(env) == ((2, 1), None)
    # right (3, 2) and down (2, 3) are 1 move from a neighbour of the object, left (1, 2) is 2
    assert cal.oracle_actions(env) == [RIGHT, DOWN]


class _TableScorer:
    """Scores by the robot's cell (read from the global observation), for hand-built tests."""

    def __init__(self, table: dict[tuple[int, int], list[float]]) -> None:
        self.table = table

    def scores(self, observation: dict) -> np.ndarray:
        grid = observation["observation"]
        ys, xs = np.nonzero(grid[:, :, 2] > 0.5)
        return np.asarray(self.table[(int(xs[0]), int(ys[0]))], dtype=float)


# A dead end to the right of the start (cells (2, 1), (3, 1)); the object is reached by going down. The
# human stands next to the object, so it stays put.
DEAD_END_SITE = """
######
#R..##
#.####
#.BH.#
######
"""


def test_backtracking_out_of_a_hand_built_dead_end():
    """The scorer lures the robot right into the corridor (2, 1)-(3, 1); at its end every action scores
    below the cut, so the calibrated policy backtracks to the parent cells and then takes the untried
    action down, and connects. The greedy policy bumps the dead end's wall until the time limit."""
    lure = [0.1, 0.8, 0.05, 0.05, 0.0]
    table = {
        (1, 1): [0.0, 0.6, 0.0, 0.4, 0.0],  # right first (tried), down second
        (2, 1): lure,
        (3, 1): [0.0, 0.04, 0.02, 0.02, 0.0],  # the dead end: nothing clears 1 - q̂ = 0.3
        (1, 2): [0.0, 0.0, 0.1, 0.9, 0.0],
        (1, 3): [0.0, 0.0, 0.0, 0.0, 1.0],  # next to the object: connect
    }
    scorer = _TableScorer(table)
    env = ConstructionSiteEnv(layout=DEAD_END_SITE, max_steps=20)
    policy = cal.CalibratedPolicy(scorer, threshold=0.7)
    obs, _ = env.reset(seed=0)
    path = []
    done = False
    while not done:
        ints = env.grid_state.ints[0]
        here = (int(ints[cal.RX]), int(ints[cal.RY]))
        path.append(here)
        obs, _, terminated, truncated, info = env.step(policy.act(obs, here))
        done = terminated or truncated
    assert info["episode"]["success"]
    assert path == [(1, 1), (2, 1), (3, 1), (2, 1), (1, 1), (1, 2), (1, 3)]
    assert policy.backtracks == 2 and info["episode"]["illegal"] == 0
    greedy = cal.play(lambda: ConstructionSiteEnv(layout=DEAD_END_SITE, max_steps=20), scorer, [0])[0]
    assert greedy["success"] == 0.0 and greedy["illegal"] > 0


def test_set_and_fallback_rules():
    scorer = _TableScorer({})
    policy = cal.CalibratedPolicy(scorer, threshold=0.5)
    mask = np.array([1, 1, 0, 1, 0], np.int8)
    assert policy.action_set(np.array([0.5, 0.3, 0.9, 0.6, 0.0]), mask) == [3, 0]
    assert cal.CalibratedPolicy(scorer, 1.0).action_set(np.zeros(5), mask) == [0, 1, 3]
    with pytest.raises(ValueError, match="threshold"):
        cal.CalibratedPolicy(scorer, math.nan)
    with pytest.raises(ValueError, match="temperature"):
        cal.HeuristicScorer(0.0)


@pytest.fixture(scope="module")
def obstacle_states():
    """1000 held-out-style states of the obstacle site (p_h = p_o = 0.3), heuristic scores."""

    def make():
        return ConstructionSiteEnv(obstacle=True, p_h=0.3, p_o=0.3)

    scorer = cal.HeuristicScorer(1.0)
    calib = cal.collect_states(make, scorer, 500, range(0, 10_000), rng=np.random.default_rng(0))
    test = cal.collect_states(make, scorer, 500, range(50_000, 60_000), rng=np.random.default_rng(1))
    return calib, test


@pytest.mark.parametrize("alpha", [0.05, 0.1, 0.2])
def test_coverage_on_fresh_held_out_states(obstacle_states, alpha):
    """n = 500 calibration states (δ = 0.01), 500 fresh states from other episodes: coverage ≥ 1 − α up to
    3 binomial standard errors of the 500-state estimate (the guarantee itself fails with prob. ≤ δ)."""
    calib, test = obstacle_states
    q = cal.calibrate(calib.nonconformity, alpha, delta=0.01)
    tol = 3 * math.sqrt(alpha * (1 - alpha) / len(test.nonconformity))
    measured = cal.coverage(q.threshold, test)
    assert measured >= 1 - alpha - tol, (alpha, q.threshold, measured)
    assert q.alpha_hat < alpha  # the Beta correction is stricter than the marginal level


def _failure_rate(
    pool: np.ndarray, n: int, alpha: float, delta: float | None, draws: int, seed: int
) -> float:
    """Share of ``draws`` calibration sets of size n (resampled from ``pool``) whose threshold covers less
    than 1 − α of the pool (the pool is the distribution, so coverage is exact)."""
    rng = np.random.default_rng(seed)
    pool_sorted = np.sort(pool)
    fails = 0
    for _ in range(draws):
        q = cal.calibrate(rng.choice(pool, n, replace=True), alpha, delta).threshold
        covered = np.searchsorted(pool_sorted, q, side="right") / pool.size
        fails += covered < 1 - alpha
    return fails / draws


def test_coverage_guarantee_holds_over_repeated_calibration_draws(obstacle_states):
    """CPNAV's claim: P(coverage < 1 − α) ≤ δ over the calibration draw. 1000 draws of n = 100 from the
    grid-world score pool and from a continuous Beta(2, 5) law, δ = 0.1: the failure rate stays below
    δ + 3 standard errors (0.028). Without the Beta correction (the marginal k) it is far above δ."""
    alpha, delta, n, draws = 0.1, 0.1, 100, 1000
    tol = 3 * math.sqrt(delta * (1 - delta) / draws)
    pool = np.concatenate([s.nonconformity for s in obstacle_states])
    assert _failure_rate(pool, n, alpha, delta, draws, seed=2) <= delta + tol
    rng = np.random.default_rng(3)
    law = stats.beta(2, 5)
    fails = marginal_fails = 0
    for _ in range(draws):
        e = law.rvs(n, random_state=rng)
        fails += law.cdf(cal.calibrate(e, alpha, delta).threshold) < 1 - alpha
        marginal_fails += law.cdf(cal.calibrate(e, alpha, None).threshold) < 1 - alpha
    assert fails / draws <= delta + tol
    assert marginal_fails / draws > 0.25  # the test can fail: the uncorrected level misses often
    assert beta_adjusted_alpha(n, alpha, delta)[0] < alpha


def test_calibrated_policy_on_the_real_env_connects():
    """Integration: the calibrated tree search over the heuristic scorer on the obstacle site."""

    def make():
        return ConstructionSiteEnv(obstacle=True, p_h=0.3, p_o=0.3)

    scorer = cal.HeuristicScorer(1.0)
    calib = cal.collect_states(make, scorer, 100, range(0, 2000), rng=np.random.default_rng(0))
    q = cal.calibrate(calib.nonconformity, 0.1, 0.01).threshold
    res = cal.compare(make, scorer, q, range(70_000, 70_050), budgets=(20,))
    assert len(res) == 3 and "greedy (no calibration)" in res and "tree search, uncalibrated" in res
    for row in res.values():
        assert row["episodes"] == 50 and row["success"].mean >= 0.8
        assert 0.0 <= row["spl"].mean <= 1.0 and row["success<=20"].mean <= row["success"].mean


def test_example_script_runs_at_a_tiny_size(capsys, monkeypatch):
    import importlib.util
    import sys
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "examples" / "grid_calibrated_sets.py"
    spec = importlib.util.spec_from_file_location("grid_calibrated_sets", path)
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, spec.name, module)  # dataclasses look their module up there
    spec.loader.exec_module(module)
    module.main(module.Args(p_h=(0.3,), alphas=(0.1,), sizes=(30,), held_out=30, episodes=5))
    out = capsys.readouterr().out
    assert "| 30 | 0.1 |" in out and "tree search, calibrated" in out
