"""LB-SGD controller: the slack-halving rule, the violated-constraint escape, goal reaching."""

from __future__ import annotations

import numpy as np
import pytest
from seed_worlds import rollout, world

from crowdgrid.agents.lbsgd import LBSGDController, lbsgd_iterations


@pytest.mark.parametrize("guard", [False, True])
def test_every_iteration_keeps_each_slack_at_least_half(guard):
    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(300):
        centres = rng.uniform(-3, 3, (rng.integers(1, 8), 2))
        d_safe = rng.uniform(0.6, 1.2, centres.shape[0])
        x0 = rng.uniform(-4, 4, 2)
        slack0 = np.hypot(*(x0 - centres).T) - d_safe
        if np.any(slack0 <= 0):
            continue
        _, path = lbsgd_iterations(x0, rng.uniform(-4, 4, 2), centres, d_safe, iterations=5, step_guard=guard)
        slacks = [np.hypot(*(p - centres).T) - d_safe for p in path]
        for old, new in zip(slacks[:-1], slacks[1:]):
            assert np.all(new >= 0.5 * old - 1e-12)
            checked += 1
        if guard:
            assert np.all(slacks[-1] >= 0.5 * slack0 - 1e-12)
    assert checked > 100


def test_controller_never_halves_the_min_slack_against_static_humans():
    w = world([[0.0, 0.05], [1.5, -1.0], [-1.0, 1.2]])
    planner = LBSGDController()
    centres, d_safe = planner.constraints({}, w)
    path, _ = rollout(planner, w, 60)
    slack = np.array([np.min(np.hypot(*(p - centres).T) - d_safe) for p in path])
    assert np.all(slack > 0)
    assert np.all(slack[1:] >= 0.5 * slack[:-1] - 1e-12)
    assert path[-1][0] > path[0][0] + 1.0  # it makes progress past the humans


def test_violated_constraint_moves_the_robot_out():
    w = world([[-2.4, 0.1]], robot=(-3.0, 0.0))  # d_safe = 0.85 m, centre distance 0.61 m
    planner = LBSGDController()
    v = planner.act({}, w)
    away = (w.robot_position - w.human_position[0]) / np.hypot(*(w.robot_position - w.human_position[0]))
    assert np.isclose(np.hypot(*v), w.robot_v_pref)
    assert np.allclose(v / np.hypot(*v), away)
    path, _ = rollout(planner, w, 3)
    gaps = np.hypot(*(path - w.human_position[0]).T)
    assert np.all(np.diff(gaps) > 0)  # gets out of the violated circle


def test_empty_scene_heads_to_goal_at_v_pref_and_stops_there():
    planner = LBSGDController()
    w = world()
    assert np.allclose(planner.act({}, w), [1.0, 0.0])
    path, _ = rollout(planner, w, 40)
    assert np.allclose(path[-1], w.robot_goal, atol=1e-6)


def test_use_conformal_adds_the_one_step_radius():
    from seed_worlds import observation

    w = world([[0.0, 0.5]])
    plain = LBSGDController().constraints({}, w)[1]
    wide = LBSGDController(use_conformal=True).constraints(observation(w, conformal=0.2), w)[1]
    assert np.allclose(wide - plain, 0.2, atol=1e-6)
