"""Hand-computed reward, termination/truncation and event tests (GenSafeNav's reward).

Set-up: one human driven through the API (``num_human_agents=1``, action 0) so it stays where it is put;
the robot starts at the origin with its goal 5 m away on +x.
"""

from __future__ import annotations

import numpy as np
import pytest
from crowd_helpers import make_core

from crowdgrid.envs import sim


def _scene(human_xy=(0.0, 8.0), robot_xy=(0.0, 0.0), goal_xy=(5.0, 0.0), **fields):
    fields.setdefault("num_humans", 1)
    state, rngs, urng, _ = make_core(num_human_agents=1, goal_change_interval=0.0, **fields)
    state.position[0, 1] = robot_xy
    state.goal[0, 1] = goal_xy
    state.velocity[0] = 0.0
    state.potential[0] = np.linalg.norm(np.subtract(goal_xy, robot_xy))
    state.position[0, 0] = human_xy
    state.goal[0, 0] = (-9.0, -9.0)
    state.radius[0, 0] = 0.3
    sim.refresh(state, urng)
    return state, rngs, urng


def _step(state, rngs, urng, action):
    return sim.step(
        state, np.asarray(action, float)[None], rngs, human_actions=np.zeros((1, 1, 2)), uncertainty_rng=urng
    )


def test_progress_reward():
    state, rngs, urng = _scene()
    r = _step(state, rngs, urng, (1.0, 0.0))
    assert r.reward[0] == pytest.approx(2 * 0.25)
    assert state.potential[0] == pytest.approx(4.75)
    assert sim.EVENTS[r.event[0]] == "none" and not r.terminated[0] and not r.truncated[0]


def test_danger_freezes_potential_and_pays_later():
    # After the step the robot is at (0.25, 0); the human at (0.95, 0): edge gap 0.95 - 0.25 - 0.6 = 0.1 m.
    state, rngs, urng = _scene(human_xy=(0.95, 0.0))
    r = _step(state, rngs, urng, (1.0, 0.0))
    assert sim.EVENTS[r.event[0]] == "danger"
    assert r.reward[0] == 0.0
    assert state.potential[0] == pytest.approx(5.0)  # not updated
    assert r.min_distance[0] == pytest.approx(0.1)
    state.position[0, 0] = (0.0, 8.0)  # the human leaves; the withheld progress is paid now
    r = _step(state, rngs, urng, (1.0, 0.0))
    assert r.reward[0] == pytest.approx(2 * (5.0 - 4.5))


def test_crowdnavpp_danger_penalty():
    state, rngs, urng = _scene(human_xy=(0.95, 0.0), reward="crowdnavpp", predictor="none")
    r = _step(state, rngs, urng, (1.0, 0.0))
    assert r.reward[0] == pytest.approx((0.1 - 0.25) * 10 * 0.25)


def test_crowdnavpp_prediction_term():
    # Predictions (CV, human at rest) = its position; it is 0.5 m from the robot after the step (< 0.3 + 0.3),
    # so the k = 1 term -20/2^2 = -5 applies on top of the collision-free, danger row.
    state, rngs, urng = _scene(human_xy=(0.25, 0.5), reward="crowdnavpp", human_radius_min=0.1)
    state.radius[0, 0] = 0.1
    sim.refresh(state, urng)
    r = _step(state, rngs, urng, (1.0, 0.0))
    d_min = 0.5 - 0.3 - 0.1
    assert r.reward[0] == pytest.approx((d_min - 0.25) * 10 * 0.25 - 5.0)


def test_collision_terminates_with_penalty():
    state, rngs, urng = _scene(human_xy=(0.7, 0.0))
    r = _step(state, rngs, urng, (1.0, 0.0))
    assert r.reward[0] == -20.0 and r.terminated[0] and not r.truncated[0]
    assert sim.EVENTS[r.event[0]] == "collision"


def test_success():
    state, rngs, urng = _scene(robot_xy=(4.6, 0.0))
    r = _step(state, rngs, urng, (1.0, 0.0))  # ends at 4.85: 0.15 < r_r = 0.3
    assert r.reward[0] == 10.0 and r.terminated[0] and sim.EVENTS[r.event[0]] == "success"


def test_collision_wins_over_success():
    state, rngs, urng = _scene(robot_xy=(4.6, 0.0), human_xy=(5.1, 0.3))
    r = _step(state, rngs, urng, (1.0, 0.0))
    assert r.reward[0] == -20.0 and sim.EVENTS[r.event[0]] == "collision"


def test_truncation_not_termination_and_last_step_collision():
    state, rngs, urng = _scene(max_steps=2)
    _step(state, rngs, urng, (0.0, 0.0))
    r = _step(state, rngs, urng, (0.0, 0.0))
    assert r.truncated[0] and not r.terminated[0] and sim.EVENTS[r.event[0]] == "timeout"
    assert r.reward[0] == 0.0  # no timeout penalty
    state, rngs, urng = _scene(max_steps=2, human_xy=(0.0, 2.0))
    _step(state, rngs, urng, (0.0, 0.0))
    state.position[0, 0] = (0.0, 0.5)
    r = _step(state, rngs, urng, (0.0, 0.0))
    assert r.terminated[0] and not r.truncated[0] and sim.EVENTS[r.event[0]] == "collision"


def test_over_long_action_is_norm_rescaled():
    state, rngs, urng = _scene()
    _step(state, rngs, urng, (3.0, 4.0))
    np.testing.assert_allclose(state.robot_velocity[0], (0.6, 0.8))
    np.testing.assert_allclose(state.robot_position[0], (0.15, 0.2))


def test_cost_on_returned_state():
    # Human at rest 0.9 m to the side of the post-step robot: comfort circle r_r + r_h + 0.25 = 0.85 m is not
    # entered (cost_current 0); at 0.7 m it is entered by 0.15 m -> cost 10 * 0.25 * 0.15.
    state, rngs, urng = _scene(human_xy=(0.25, 0.9), uncertainty="none")
    r = _step(state, rngs, urng, (1.0, 0.0))
    assert r.cost_current[0] == pytest.approx(0.0)
    state, rngs, urng = _scene(human_xy=(0.25, 0.7), uncertainty="none")
    r = _step(state, rngs, urng, (1.0, 0.0))
    assert r.cost_current[0] == pytest.approx(10 * 0.25 * 0.15)
    assert r.cost[0] >= r.cost_current[0]
