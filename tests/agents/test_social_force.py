"""Social force: one step against the equations by hand, caps, edge cases, group terms, validation."""

from __future__ import annotations

import numpy as np
import pytest

from crowdgrid.agents.social_force import (
    moussaid_group_acceleration,
    social_force_group_step,
    social_force_step,
)

ONE = np.ones((1, 2), dtype=bool)


def two_agents():
    position = np.array([[[0.0, 0.0], [1.0, 0.0]]])
    velocity = np.array([[[0.2, 0.0], [0.0, 0.0]]])
    radius = np.array([[0.3, 0.4]])
    goal = np.array([[[4.0, 3.0], [1.0, 5.0]]])
    v_pref = np.array([[1.0, 0.5]])
    return position, velocity, radius, goal, v_pref


def test_crowdnav_sf_one_step_by_hand():
    out = social_force_step(*two_agents(), ONE, ONE, dt=0.25)
    push = 2.0 * np.exp((0.3 + 0.4 - 1.0) / 1.0)  # A exp((r_i + r_j − d) / B), d = 1
    # agent 0: v_des = 1.0·(0.8, 0.6); KI (v_des − v) = (0.6, 0.6); repulsion (−push, 0)
    expect0 = np.array([0.2 + 0.25 * (0.6 - push), 0.25 * 0.6])
    # agent 1: v_des = 0.5·(0, 1); KI (v_des − v) = (0, 0.5); repulsion (+push, 0)
    expect1 = np.array([0.25 * push, 0.25 * 0.5])
    np.testing.assert_allclose(out[0, 0], expect0, rtol=1e-12)
    np.testing.assert_allclose(out[0, 1], expect1, rtol=1e-12)


def test_crowdnav_sf_parameters_enter_as_in_the_equation():
    position, velocity, radius, goal, v_pref = two_agents()
    v_pref = np.array([[10.0, 10.0]])  # no rescaling
    out = social_force_step(position, velocity, radius, goal, v_pref, ONE, ONE, dt=0.1, A=3.0, B=0.5, KI=2.0)
    push = 3.0 * np.exp((0.7 - 1.0) / 0.5)
    expect0 = velocity[0, 0] + 0.1 * (2.0 * (10.0 * np.array([0.8, 0.6]) - velocity[0, 0]) + [-push, 0.0])
    np.testing.assert_allclose(out[0, 0], expect0, rtol=1e-12)


def test_crowdnav_sf_rescales_to_v_pref():
    position, velocity, radius, goal, v_pref = two_agents()
    position[0, 1] = [0.1, 0.0]  # deep overlap, strong interaction: above v_pref before the rescale
    out = social_force_step(position, velocity, radius, goal, v_pref, ONE, ONE, A=10.0)
    speed = np.linalg.norm(out[0], axis=1)
    np.testing.assert_allclose(speed, v_pref[0], rtol=1e-12)


def test_unperceived_agents_do_not_push_and_compute_false_is_unchanged():
    position, velocity, radius, goal, v_pref = two_agents()
    out = social_force_step(position, velocity, radius, goal, v_pref, np.array([[True, False]]),
                            np.array([[True, False]]))  # fmt: skip
    np.testing.assert_allclose(out[0, 0], velocity[0, 0] + 0.25 * np.array([0.6, 0.6]), rtol=1e-12)
    np.testing.assert_array_equal(out[0, 1], velocity[0, 1])


@pytest.mark.parametrize("model", ["sf", "sf_hm"])
def test_no_nan_for_coincident_agents_zero_velocity_and_at_goal(model):
    rng = np.random.default_rng(0)
    B, n = 3, 6
    position = rng.uniform(-1, 1, (B, n, 2))
    position[:, 1] = position[:, 0]
    velocity = np.zeros((B, n, 2))
    goal = rng.uniform(-3, 3, (B, n, 2))
    goal[:, 2] = position[:, 2]  # at the goal
    out = social_force_step(position, velocity, np.full((B, n), 0.3), goal, np.full((B, n), 1.2),
                            np.ones((B, n), bool), np.ones((B, n), bool), model=model)  # fmt: skip
    assert np.all(np.isfinite(out))
    assert np.linalg.norm(out[:, 0] - out[:, 1], axis=-1).min() > 0  # the coincident pair separates


@pytest.mark.parametrize(("model", "factor"), [("sf", 1.0), ("sf_hm", 1.3)])
def test_speed_cap(model, factor):
    rng = np.random.default_rng(1)
    B, n = 8, 10
    position = rng.uniform(-1.5, 1.5, (B, n, 2))
    velocity = rng.uniform(-3, 3, (B, n, 2))
    v_pref = rng.uniform(0.5, 1.5, (B, n))
    mask = np.ones((B, n), bool)
    out = social_force_step(
        position, velocity, np.full((B, n), 0.3), -position, v_pref, mask, mask, model=model
    )
    assert np.all(np.linalg.norm(out, axis=-1) <= factor * v_pref + 1e-12)


def _hm_potential(r_ab, e_b, speed_b, dt, v0=10.0, sigma=0.3):
    s = dt * speed_b
    b = 0.5 * np.sqrt((np.linalg.norm(r_ab) + np.linalg.norm(r_ab - s * e_b)) ** 2 - s**2)
    return v0 * np.exp(-b / sigma)


@pytest.mark.parametrize(("other", "weight"), [((0.8, 0.3), 1.0), ((-0.8, 0.3), 0.5)])
def test_helbing_molnar_one_step_against_numerical_gradient(other, weight):
    """F = (v0 e − v)/τ + w·(−∇V), with ∇V by central differences of HM95's eq. (4) potential."""
    dt = 0.25
    position = np.array([[[0.0, 0.0], list(other)]])
    velocity = np.array([[[0.3, 0.1], [0.0, 0.6]]])
    goal = np.array([[[5.0, 0.0], [other[0], 5.0]]])  # e_a = (1, 0); e_b = (0, 1)
    v_pref = np.array([[1.2, 0.9]])
    compute = np.array([[True, False]])
    out = social_force_step(position, velocity, np.full((1, 2), 0.3), goal, v_pref, compute, ONE, dt=dt,
                            model="sf_hm")  # fmt: skip
    r_ab = position[0, 0] - position[0, 1]
    e_b, speed_b = np.array([0.0, 1.0]), 0.6
    h = 1e-6
    grad = np.array(
        [
            (_hm_potential(r_ab + [h, 0], e_b, speed_b, dt) - _hm_potential(r_ab - [h, 0], e_b, speed_b, dt))
            / (2 * h),
            (_hm_potential(r_ab + [0, h], e_b, speed_b, dt) - _hm_potential(r_ab - [0, h], e_b, speed_b, dt))
            / (2 * h),
        ]
    )
    force = (1.2 * np.array([1.0, 0.0]) - velocity[0, 0]) / 0.5 + weight * (-grad)
    expect = velocity[0, 0] + dt * force
    if np.linalg.norm(expect) > 1.3 * 1.2:
        expect *= 1.3 * 1.2 / np.linalg.norm(expect)
    np.testing.assert_allclose(out[0, 0], expect, rtol=1e-6)


def test_moussaid_terms():
    # attraction: two members 3 m apart, at rest: β₂ towards the other (beyond (n − 1)/2 = 0.5 m)
    position = np.array([[[0.0, 0.0], [3.0, 0.0]]])
    acc = moussaid_group_acceleration(position, np.zeros((1, 2, 2)), np.array([[0, 0]]), ONE)
    np.testing.assert_allclose(acc[0], [[3.0, 0.0], [-3.0, 0.0]])
    # repulsion within 0.55 m (no attraction at 0.3 m), plus the gaze term: walking +x with the partner
    # straight behind (180°, i.e. π/2 outside the ±90° vision field) gives −β₁·(π/2)·v
    position = np.array([[[0.0, 0.0], [-0.3, 0.0]]])
    velocity = np.array([[[1.0, 0.0], [1.0, 0.0]]])
    acc = moussaid_group_acceleration(position, velocity, np.array([[5, 5]]), ONE)
    np.testing.assert_allclose(acc[0, 0], [1.0 - 4.0 * np.pi / 2, 0.0], atol=1e-12)
    # no group → no force
    acc = moussaid_group_acceleration(position, velocity, np.array([[-1, -1]]), ONE)
    np.testing.assert_array_equal(acc, 0.0)


def test_group_step_reduces_to_sf_without_groups_and_respects_cap():
    position, velocity, radius, goal, v_pref = two_agents()
    plain = social_force_step(position, velocity, radius, goal, v_pref, ONE, ONE)
    grouped = social_force_group_step(
        position, velocity, radius, goal, v_pref, ONE, ONE, np.array([[-1, -1]])
    )
    np.testing.assert_array_equal(plain, grouped)
    position[0, 1] = [4.0, 0.0]
    grouped = social_force_group_step(position, velocity, radius, goal, v_pref, ONE, ONE, np.array([[1, 1]]))
    plain = social_force_step(position, velocity, radius, goal, v_pref, ONE, ONE)
    assert grouped[0, 0, 0] > plain[0, 0, 0]  # pulled towards the partner at +x
    assert np.all(np.linalg.norm(grouped[0], axis=1) <= v_pref[0] + 1e-12)


def test_bad_input_raises_naming_the_field():
    position, velocity, radius, goal, v_pref = two_agents()
    with pytest.raises(ValueError, match="model"):
        social_force_step(position, velocity, radius, goal, v_pref, ONE, ONE, model="helbing")
    bad = position.copy()
    bad[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="position"):
        social_force_step(bad, velocity, radius, goal, v_pref, ONE, ONE)
    with pytest.raises(ValueError, match="goal"):
        social_force_step(position, velocity, radius, goal[:, :1], v_pref, ONE, ONE)
    with pytest.raises(ValueError, match="dt"):
        social_force_step(position, velocity, radius, goal, v_pref, ONE, ONE, dt=0.0)
    with pytest.raises(ValueError, match="B"):
        social_force_step(position, velocity, radius, goal, v_pref, ONE, ONE, B=0.0)
    with pytest.raises(ValueError, match="v_pref"):
        social_force_step(position, velocity, radius, goal, -v_pref, ONE, ONE)
