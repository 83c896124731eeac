"""GP posterior against a dense solve; IGP interaction weights, ESS warning, selection rule; non-cooperative
scores; mgIGP goal components."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from seed_worlds import world

from crowdgrid.agents.gp import (
    GPHyperparameters,
    fit_hyperparameters,
    gp_kernel,
    gp_posterior,
    gp_posterior_batch,
)
from crowdgrid.agents.igp import (
    IGPPlanner,
    LowESSWarning,
    MultiGoalIGPPlanner,
    NonCooperativeGPPlanner,
    interaction_log_weights,
    noncooperative_scores,
)

HP = GPHyperparameters(length=1.3, sigma_m=0.4, sigma_l=0.8, sigma_n=0.05)


def _matern_linear(a, b, hp):
    """Kernel written out entry by entry (the reference for gp_kernel)."""
    out = np.empty((len(a), len(b)))
    for i, x in enumerate(a):
        for j, y in enumerate(b):
            r = abs(x - y)
            s = np.sqrt(5) * r / hp.length
            out[i, j] = (
                hp.sigma_m**2 * (1 + s + 5 * r**2 / (3 * hp.length**2)) * np.exp(-s) + hp.sigma_l**2 * x * y
            )
    return out


def test_posterior_mean_and_covariance_match_a_dense_solve():
    rng = np.random.default_rng(1)
    tau = -0.25 * np.arange(8)
    test = 0.25 * np.arange(1, 9)
    z = rng.normal(size=(8, 2))
    mean, cov = gp_posterior(tau, z, test, HP)
    k = _matern_linear(tau, tau, HP) + (HP.sigma_n**2 + 1e-6) * np.eye(8)
    ks = _matern_linear(tau, test, HP)
    inv = np.linalg.inv(k)
    assert np.allclose(gp_kernel(tau, test, HP), ks)
    assert np.allclose(mean, ks.T @ inv @ z, atol=1e-10)
    assert np.allclose(cov, _matern_linear(test, test, HP) - ks.T @ inv @ ks, atol=1e-10)
    assert np.all(np.linalg.eigvalsh(cov) > -1e-9)


def test_batched_posterior_with_missing_entries_equals_the_dense_posterior_of_the_rest():
    rng = np.random.default_rng(2)
    tau = -0.25 * np.arange(8)
    test = 0.25 * np.arange(1, 9)
    z = rng.normal(size=(3, 8, 2))
    valid = np.ones((3, 8), dtype=bool)
    valid[1, 5:] = False
    valid[2, 1:] = False
    noise = np.where(valid, HP.sigma_n**2, 1e8)
    mean, cov, loglik = gp_posterior_batch(
        np.tile(tau, (3, 1)), np.where(valid[..., None], z, 0.0), noise, test, HP
    )
    for a in range(3):
        m, c = gp_posterior(tau[valid[a]], z[a, valid[a]], test, HP)
        assert np.allclose(mean[a], m, atol=1e-6)
        assert np.allclose(cov[a], c, atol=1e-6)
    full = _matern_linear(tau, tau, HP) + (HP.sigma_n**2 + 1e-6) * np.eye(8)
    ref = sum(
        -0.5 * z[0, :, d] @ np.linalg.solve(full, z[0, :, d]) - 0.5 * np.linalg.slogdet(2 * np.pi * full)[1]
        for d in range(2)
    )
    assert np.isclose(loglik[0], ref)


def test_fit_recovers_the_generating_length_scale_roughly():
    rng = np.random.default_rng(3)
    tau = 0.25 * np.arange(16)
    truth = GPHyperparameters(length=1.5, sigma_m=0.5, sigma_l=0.7, sigma_n=0.05)
    cov = gp_kernel(tau, tau, truth) + truth.sigma_n**2 * np.eye(16)
    data = np.einsum("ij,wjd->wid", np.linalg.cholesky(cov), rng.normal(size=(400, 16, 2)))
    fitted, _ = fit_hyperparameters(tau, data)
    assert 1.0 < fitted.length < 2.2
    assert 0.5 < fitted.sigma_l / truth.sigma_l < 1.5


def test_interaction_weight_of_a_known_pair():
    samples = np.zeros((1, 2, 1, 2))
    samples[0, 1, 0] = [0.3, 0.4]  # d = 0.5 m
    alpha, h = 0.8, 0.5
    assert np.isclose(interaction_log_weights(samples, alpha, h)[0], np.log(1 - alpha * np.exp(-0.25 / 0.5)))
    unsquared = interaction_log_weights(samples, alpha, h, squared=False)[0]
    assert np.isclose(unsquared, np.log(1 - alpha * np.exp(-0.5 / 0.5)))
    three = np.zeros((1, 3, 2, 2))  # three agents, two steps: the sum over pairs a<b and steps
    three[0, 1, :, 0], three[0, 2, :, 1] = 0.4, 0.6
    d2 = np.array([0.16, 0.36, 0.52])
    expected = 2 * np.sum(np.log(1 - alpha * np.exp(-d2 / (2 * h * h))))
    assert np.isclose(interaction_log_weights(three, alpha, h)[0], expected)
    psi = np.exp(interaction_log_weights(np.random.default_rng(0).normal(size=(50, 4, 3, 2)), alpha, h))
    assert np.all((psi > 0) & (psi <= 1))
    assert np.all(interaction_log_weights(samples, 0.0, h) == 0.0)


def test_noncooperative_scores_match_the_formula():
    rng = np.random.default_rng(4)
    robot = rng.normal(size=(7, 3, 2))
    humans = rng.normal(size=(5, 2, 3, 2))
    alpha, h = 0.8, 0.5
    d2 = np.sum((robot[:, None, None] - humans[None]) ** 2, axis=-1)  # (7, 5, 2, 3)
    log_terms = np.log(1 - alpha * np.exp(-d2 / (2 * h * h))).sum(axis=(2, 3))
    expected = np.log(np.mean(np.exp(log_terms), axis=1))
    assert np.allclose(noncooperative_scores(robot, humans, alpha, h), expected)


HEAD_ON = world([[0.0, 0.0]], [[-1.0, 0.0]], robot=(-2.0, 0.0), goal=(3.0, 0.0))


def _warm(planner, w, steps=4):
    """Feed ``steps`` past world views (humans and robot moving at their velocities) before ``w``."""
    planner.reset(seed=0)
    for k in range(steps, 0, -1):
        past = w._replace(
            robot_position=w.robot_position - k * w.dt * np.array([1.0, 0.0]),
            human_position=w.human_position - k * w.dt * w.human_velocity,
        )
        planner.model.update(past)


def test_selection_rule_map_and_weighted_mean():
    planner = IGPPlanner(samples=200)
    _warm(planner, HEAD_ON)
    samples, w, chosen = planner.plan(HEAD_ON)
    logw = interaction_log_weights(samples, planner.alpha, planner.h)
    assert np.allclose(chosen, samples[np.argmax(logw), 0])
    assert np.isclose(w.sum(), 1.0) and np.argmax(w) == np.argmax(logw)
    mean_planner = IGPPlanner(samples=4000, alpha=0.0, select="weighted_mean")
    _warm(mean_planner, HEAD_ON)
    _, _, chosen = mean_planner.plan(HEAD_ON)
    _, mu, _, _ = mean_planner.model.posteriors(HEAD_ON)
    assert np.allclose(chosen, mu[0, 0], atol=0.03)  # α = 0: the robot's GP mean up to MC error


def test_head_on_map_plan_separates_robot_and_human_sideways():
    planner = IGPPlanner()
    _warm(planner, HEAD_ON)
    samples, w, _ = planner.plan(HEAD_ON)
    _, mu, _, _ = planner.model.posteriors(HEAD_ON)
    joint = samples[np.argmax(w)]  # (robot, human) x 8 steps
    gap_map = np.min(np.hypot(*(joint[0] - joint[1]).T))
    gap_mean = np.min(np.hypot(*(mu[0, 0] - mu[1, 0]).T))
    assert gap_mean < 0.3  # the GP means walk into each other ...
    assert gap_map > gap_mean + 0.3  # ... the MAP joint plan passes
    assert np.max(np.abs(joint[:, :, 1])) > 0.2  # by a lateral deviation


def test_ess_warning():
    planner = IGPPlanner(samples=100, ess_threshold=1e9)  # any ESS is below the threshold
    _warm(planner, HEAD_ON)
    with pytest.warns(LowESSWarning, match="effective sample size"):
        planner.plan(HEAD_ON)
    assert planner.low_ess_steps == 1
    quiet = IGPPlanner(samples=100, alpha=0.0)  # uniform weights: ESS = N
    _warm(quiet, HEAD_ON)
    with warnings.catch_warnings():
        warnings.simplefilter("error", LowESSWarning)
        quiet.plan(HEAD_ON)
    assert np.isclose(quiet.last_ess, 100.0)
    crowded = world(np.random.default_rng(5).uniform(-1.5, 1.5, (20, 2)), robot=(0.0, 0.0))
    collapsed = IGPPlanner(samples=200, alpha=0.99, h=0.8)
    with pytest.warns(LowESSWarning):
        collapsed.plan(crowded)
    assert collapsed.last_ess < 10


def test_mgigp_weights_the_antipode_goal_by_the_likelihood():
    planner = MultiGoalIGPPlanner(samples=50)
    walker = world([[4.0, 0.0]], [[-1.0, 0.0]], robot=(1.0, -1.0), goal=(1.0, 3.0))
    planner.model.update(walker)  # spawn at (4, 0): the antipode (-4, 0) lies ahead
    for _ in range(6):
        walker = walker._replace(human_position=walker.human_position + walker.dt * walker.human_velocity)
        planner.model.update(walker)
    _, mean, _, weights = planner.model.posteriors(walker)
    assert weights.shape == (2, 2) and np.allclose(weights.sum(axis=1), 1.0)
    assert weights[1, 1] > weights[1, 0]  # walking towards the antipode: the goal component wins
    turned = MultiGoalIGPPlanner(samples=50)
    away = world([[4.0, 0.0]], [[0.0, 1.0]], robot=(1.0, -1.0), goal=(1.0, 3.0))
    turned.model.update(away)
    for _ in range(6):
        away = away._replace(human_position=away.human_position + away.dt * away.human_velocity)
        turned.model.update(away)
    assert turned.model.posteriors(away)[3][1, 1] < weights[1, 1]


@pytest.mark.filterwarnings("ignore::crowdgrid.agents.igp.LowESSWarning")
@pytest.mark.parametrize("cls", [IGPPlanner, MultiGoalIGPPlanner, NonCooperativeGPPlanner])
def test_gp_planners_are_reproducible_and_bounded(cls):
    rng = np.random.default_rng(6)
    w = world(rng.uniform(-2, 2, (8, 2)), rng.uniform(-1, 1, (8, 2)), robot=(-3.0, 0.0))
    out = []
    for _ in range(2):
        planner = cls()
        planner.reset(seed=11)
        out.append(np.array([planner.act({}, w) for _ in range(3)]))
    assert np.array_equal(out[0], out[1])
    assert np.all(np.hypot(*out[0].T) <= 1.0 + 1e-12)


@pytest.mark.parametrize("cls", [IGPPlanner, MultiGoalIGPPlanner, NonCooperativeGPPlanner])
def test_gp_planners_in_an_empty_scene_head_for_the_goal(cls):
    planner = cls()
    v = planner.act({}, world(robot=(0.0, 0.0), goal=(5.0, 0.0)))
    assert v[0] > 0.5
