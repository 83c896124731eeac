"""Safety cost against hand-built states with known intrusion depths (GenSafeNav, Yao et al., CoRL 2025,
Eqs. 7–10)."""

from __future__ import annotations

import numpy as np
import pytest

from crowdgrid.envs.cost import intrusion_cost


def _state(human_xy, pred_xy=None, radii=None, visible=None, valid=None):
    """One env, robot r = 0.3 at the origin, humans r = 0.3; predictions (N, K', 2)."""
    hp = np.asarray(human_xy, float)[None]
    N = hp.shape[1]
    pr = np.zeros((1, N, 0, 2)) if pred_xy is None else np.asarray(pred_xy, float)[None]
    rad = np.zeros(pr.shape[:3]) if radii is None else np.asarray(radii, float)[None]
    vis = np.ones((1, N), bool) if visible is None else np.asarray(visible, bool)[None]
    val = np.ones((1, N), bool) if valid is None else np.asarray(valid, bool)[None]
    return np.zeros((1, 2)), np.array([0.3]), hp, np.full((1, N), 0.3), vis, pr, rad, val


def test_current_circle_exact_depth():
    # R_0 = 0.3 + 0.3 + 0.25 = 0.85; human at 0.7 m -> depth 0.15, cost 2.5 * 0.15
    cost, cur, pred = intrusion_cost(*_state([[0.7, 0.0]]))
    assert cost[0] == pytest.approx(2.5 * 0.15) and cur[0] == pytest.approx(2.5 * 0.15) and pred[0] == 0.0


def test_predicted_circle_uses_conformal_radius_and_max_not_sum():
    # human far (2 m: no current intrusion); prediction k=1 at 0.8 with r=0.4 -> R = 1.0, depth 0.2;
    # k=2 at 0.9 with r=0.6 -> R = 1.2, depth 0.3 -> the max is 0.3
    s = _state([[2.0, 0.0]], pred_xy=[[[0.8, 0.0], [0.0, 0.9]]], radii=[[0.4, 0.6]])
    cost, cur, pred = intrusion_cost(*s)
    assert cur[0] == 0.0 and pred[0] == pytest.approx(2.5 * 0.3) and cost[0] == pytest.approx(2.5 * 0.3)
    # two humans intruding 0.15 and 0.05: cost is the max (0.15), not the sum
    cost, _, _ = intrusion_cost(*_state([[0.7, 0.0], [0.0, -0.8]]))
    assert cost[0] == pytest.approx(2.5 * 0.15)
    # invalid prediction or invisible human contributes nothing
    s = _state([[2.0, 0.0]], pred_xy=[[[0.8, 0.0], [0.0, 0.9]]], radii=[[0.4, 0.6]], valid=[False])
    assert intrusion_cost(*s)[0][0] == 0.0
    assert intrusion_cost(*_state([[0.7, 0.0]], visible=[False]))[0][0] == 0.0


def test_zero_when_nobody_is_near_and_binary_mode():
    s = _state([[3.0, 0.0], [0.0, -4.0]], pred_xy=[[[2.5, 0.0], [2.0, 0.0]], [[0.0, -3.0], [0.0, -2.5]]],
               radii=[[0.5, 1.0], [0.2, 0.4]])  # fmt: skip
    assert [c[0] for c in intrusion_cost(*s)] == [0.0, 0.0, 0.0]
    cost, cur, pred = intrusion_cost(*_state([[0.7, 0.0]]), binary=True)
    assert (cost[0], cur[0], pred[0]) == (1.0, 1.0, 0.0)
    # custom factor, dt, comfort
    cost, _, _ = intrusion_cost(*_state([[0.7, 0.0]]), factor=4.0, dt=0.1, comfort=0.35)
    assert cost[0] == pytest.approx(4.0 * 0.1 * 0.25)


def test_batched_overlap_and_no_humans():
    # B = 2: env 0 overlapping centres (depth = R_0 = 0.85), env 1 no human visible
    hp = np.zeros((2, 1, 2))
    args = (np.zeros((2, 2)), np.full(2, 0.3), hp, np.full((2, 1), 0.3), np.array([[True], [False]]),
            np.zeros((2, 1, 2, 2)), np.zeros((2, 1, 2)), np.array([[True], [False]]))  # fmt: skip
    cost, cur, pred = intrusion_cost(*args)
    np.testing.assert_allclose(cur, [2.5 * 0.85, 0.0])
    np.testing.assert_allclose(pred, [2.5 * 0.6, 0.0])
    assert np.all(np.isfinite(cost))
    empty = intrusion_cost(np.zeros((1, 2)), np.array([0.3]), np.zeros((1, 0, 2)), np.zeros((1, 0)),
                           np.zeros((1, 0), bool), np.zeros((1, 0, 2, 2)), np.zeros((1, 0, 2)),
                           np.zeros((1, 0), bool))  # fmt: skip
    assert empty[0][0] == 0.0
    with pytest.raises(ValueError, match="predictions"):
        intrusion_cost(*args[:5], np.zeros((2, 1, 2)), *args[6:])
