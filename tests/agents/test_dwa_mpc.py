"""Reactive planner: fastest safe profile, stop when none is safe; sampling MPC: head-on, batching."""

from __future__ import annotations

import numpy as np
from seed_worlds import observation, rollout, world

from crowdgrid.agents.dwa import ReactivePlanner
from crowdgrid.agents.mpc import SamplingMPC, extend_predictions


def test_dwa_drives_v_pref_in_an_empty_scene():
    v = ReactivePlanner().act({}, world(robot=(0.0, 0.0), goal=(0.0, 5.0)))
    assert np.allclose(v, [0.0, 1.0])


def test_dwa_picks_the_fastest_safe_profile():
    # static human 0.97 m ahead; clearance r_r + r_h + 0.1 = 0.7 m: safe iff 0.97 − 0.5 v ≥ 0.7, v ≤ 0.54
    w = world([[0.97, 0.0]], robot=(0.0, 0.0), goal=(10.0, 0.0))
    planner = ReactivePlanner()
    speeds, safe = planner.safe_profiles(w)
    assert np.array_equal(safe, speeds <= 0.54)
    assert np.allclose(planner.act({}, w), [0.5, 0.0])


def test_dwa_stops_when_no_profile_is_safe():
    w = world([[0.9, 0.0]], [[-1.0, 0.0]], robot=(0.0, 0.0), goal=(10.0, 0.0))  # closing in within 0.5 s
    speeds, safe = ReactivePlanner().safe_profiles(w)
    assert not safe[speeds > 0].any()
    assert np.array_equal(ReactivePlanner().act({}, w), [0.0, 0.0])
    ignored = w._replace(human_visible=np.array([False]))
    assert np.allclose(ReactivePlanner().act({}, ignored), [1.0, 0.0])


def test_extend_predictions_is_constant_velocity_with_growing_radii():
    pred = np.array([[[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]]])
    radii = np.array([[0.1, 0.2, 0.3]])
    p, r = extend_predictions(pred, radii, 5)
    assert np.allclose(p[0, 3:], [[4.0, 0.0], [5.0, 0.0]])
    assert np.allclose(r[0], [0.1, 0.2, 0.3, 0.4, 0.5])


def test_mpc_avoids_a_head_on_human():
    w = world([[1.0, 0.0]], [[-1.0, 0.0]], robot=(-3.0, 0.0), goal=(3.0, 0.0))
    path, _ = rollout(SamplingMPC(), w, 24, with_obs=True)
    human = w.human_position[0] + np.arange(len(path))[:, None] * w.dt * w.human_velocity[0]
    gap = np.hypot(*(path - human).T)
    assert gap.min() > 0.6  # r_r + r_h: no collision
    assert np.hypot(*(path[-1] - w.robot_goal)) < 1.0  # and it still gets near the goal


def test_mpc_rollout_cost_is_batched_and_penalises_intrusion():
    planner = SamplingMPC()
    w = world([[0.0, 0.0]], robot=(-1.0, 0.0), goal=(3.0, 0.0))
    centres, radii, bodies = planner.humans(observation(w), w)
    assert centres.shape == (1, 8, 2) and radii.shape == (1, 8)
    assert np.allclose(bodies, 0.6)
    through = np.tile([1.0, 0.0], (1, 8, 1))
    around = np.tile([0.6, 0.8], (1, 8, 1))
    costs = planner.rollout_cost(np.concatenate([through, around]), w, centres, radii, bodies)
    assert costs.shape == (2,) and costs[0] > costs[1]


def test_mpc_is_deterministic_on_a_fixed_seed():
    rng = np.random.default_rng(0)
    w = world(rng.uniform(-2, 2, (10, 2)), rng.uniform(-1, 1, (10, 2)))
    runs = [rollout(SamplingMPC(), w, 5, with_obs=True)[0] for _ in range(2)]
    assert np.array_equal(runs[0], runs[1])
