"""Random-move probabilities p_h / p_o, measured over many moves (tolerance stated per test)."""

from __future__ import annotations

import numpy as np
import pytest

from crowdgrid.envs.stats import proportion_ci
from crowdgrid.gridworld.config import GridConfig
from crowdgrid.gridworld.sim import GridCore
from crowdgrid.gridworld.state import HUMAN_DECISIONS, HUMAN_RANDOM, OBSTACLE_DECISIONS, OBSTACLE_RANDOM


def count_moves(config: GridConfig, decisions_col: int, random_col: int, min_moves: int) -> tuple[int, int]:
    core = GridCore(config, 256)
    rng = np.random.default_rng(2024)
    for i in range(core.num_envs):
        core.seed(i, rng)
    core.actions[:, 0] = 4  # the robot tries to connect (mostly masked): it stays put
    decisions = randoms = 0
    while decisions < min_moves:
        core.reset()
        for _ in range(config.max_steps):
            core.step_core(autoreset=False)
        decisions += int(core.state.ints[:, decisions_col].sum())
        randoms += int(core.state.ints[:, random_col].sum())
    return randoms, decisions


@pytest.mark.parametrize("p_h", [0.3, 0.0, 1.0])
def test_fraction_of_random_human_moves_is_p_h(p_h):
    randoms, n = count_moves(GridConfig(p_h=p_h), HUMAN_DECISIONS, HUMAN_RANDOM, 20_000)
    estimate = proportion_ci(randoms, n)
    # acceptance: within 0.02 of p_h on >= 5,000 moves; with n >= 20,000 the binomial s.d. is <= 0.0033
    # (0.02 = 6 s.d.)
    assert abs(estimate.mean - p_h) <= 0.02, estimate
    if p_h == 0.3:
        assert estimate.low <= 0.3 + 0.01 and estimate.high >= 0.3 - 0.01


def test_fraction_of_random_obstacle_moves_is_p_o():
    config = GridConfig(obstacle=True, p_o=0.3)
    randoms, n = count_moves(config, OBSTACLE_DECISIONS, OBSTACLE_RANDOM, 20_000)
    assert abs(randoms / n - 0.3) <= 0.02, proportion_ci(randoms, n)


def test_random_human_moves_are_uniform_over_five_choices():
    """With p_h = 1 from a cell with four free neighbours, each of left/right/up/down/stay has 1/5."""
    layout = """
#########
#.......#
#.......#
#...H...#
#.......#
#.......#
#B.....G#
#R......#
#########
"""
    core = GridCore(GridConfig(layout=layout, p_h=1.0, max_steps=1), 4096)
    rng = np.random.default_rng(7)
    for i in range(core.num_envs):
        core.seed(i, rng)
    core.reset()
    core.actions[:, 0] = 4
    core.step_core(autoreset=False)
    moved = core.state.human - np.array([4, 3])
    counts = [
        int(((moved[:, 0] == dx) & (moved[:, 1] == dy)).sum())
        for dx, dy in [(-1, 0), (1, 0), (0, -1), (0, 1), (0, 0)]
    ]
    assert sum(counts) == 4096
    for c in counts:  # expected 819.2 each, s.d. 25.6: +-4 s.d.
        assert abs(c - 4096 / 5) <= 4 * np.sqrt(4096 * 0.2 * 0.8), counts
