"""Predictors and the UncertaintyPipeline on hand-made tracks (constant-velocity prediction, GenSafeNav's
score-space DtACI with one estimator per (human, step)).

Each test pairs a pipeline (settings, no per-env state) with the UncertaintyState it allocates."""

from __future__ import annotations

import numpy as np
import pytest

from crowdgrid.envs.conformal import ScoreSpaceDtACI
from crowdgrid.envs.prediction import ConstantVelocity, make_predictor
from crowdgrid.envs.uncertainty import UncertaintyPipeline

DT = 0.25


def test_cv_exact_on_hand_track():
    # p(t) = (1, 2) + t·(0.4, -0.8) m/s, observed at t-4..t
    times = np.arange(-4, 1) * DT
    hist = (np.array([1.0, 2.0]) + times[:, None] * np.array([0.4, -0.8]))[None]
    pred = ConstantVelocity(DT, 5).predict(hist, np.ones((1, 5), bool))
    expected = np.array([1.0, 2.0]) + (np.arange(1, 6) * DT)[:, None] * np.array([0.4, -0.8])
    np.testing.assert_allclose(pred[0], expected, atol=1e-12)
    # t-1 unobserved -> v = 0: all predictions at the current position
    mask = np.array([[True, True, True, False, True]])
    np.testing.assert_allclose(ConstantVelocity(DT, 5).predict(hist, mask)[0], np.repeat(hist[:, -1], 5, 0))
    with pytest.raises(ValueError, match="hist"):
        ConstantVelocity().predict(np.zeros((3, 4, 2)), np.ones((3, 4), bool))
    with pytest.raises(ValueError, match="predictor"):
        make_predictor("gst")


def _pipeline(num_envs, num_humans, **settings):
    """A pipeline and the arrays of ``num_envs`` envs with ``num_humans`` human slots."""
    pipe = UncertaintyPipeline(**settings)
    return pipe, pipe.allocate(num_envs, num_humans)


def _walk(pipe, u, rng, steps, velocity, start=None, visible=None):
    B, N = u.num_envs, u.num_humans
    pos = np.zeros((B, N, 2)) if start is None else start.copy()
    vis = np.ones((B, N), bool) if visible is None else visible
    for _ in range(steps):
        pos = pos + velocity * DT
        pipe.observe(u, pos, vis, rng)
    return pos


def test_pipeline_cv_matches_predictor_and_resets_on_respawn():
    rng = np.random.default_rng(0)
    pipe, u = _pipeline(2, 3)
    pipe.reset(u, rng)
    v = np.array([0.5, -0.25])
    pos = _walk(pipe, u, rng, 7, v)
    np.testing.assert_allclose(u.predictions, pos[:, :, None, :] + (np.arange(1, 6) * DT)[:, None] * v)
    assert u.prediction_valid.all()
    assert u.score_valid.all()  # every k = 1..5 has a k-step-old prediction
    # CV is exact on a straight walk once it has seen two positions (the first prediction had v = 0)
    np.testing.assert_allclose(u.scores, 0.0, atol=1e-12)
    respawn = np.zeros((2, 3), bool)
    respawn[1, 2] = True
    pipe.respawn(u, respawn)
    pos[1, 2] = (7.0, 7.0)  # teleported: its old predictions must not be scored
    pos = pos + v * DT
    pos[1, 2] = (7.0, 7.0)
    pipe.observe(u, pos, np.ones((2, 3), bool), rng)
    assert not u.score_valid[1, 2].any() and u.score_valid[0].all()
    np.testing.assert_allclose(u.predictions[1, 2], np.full((5, 2), 7.0))  # v = 0 after a respawn
    np.testing.assert_allclose(u.radius[1, 2], 0.1 * np.arange(1, 6))  # fresh estimators
    # k-step validity: after the respawn, step k becomes scorable exactly k steps later
    for k in range(1, 6):
        pos[1, 2] += v * DT
        pipe.observe(u, pos, np.ones((2, 3), bool), rng)
        assert u.score_valid[1, 2].tolist() == [j < k for j in range(5)]


def test_no_update_without_valid_prediction():
    """A human invisible at t-k or at t is not scored; its estimators are untouched."""
    rng = np.random.default_rng(1)
    pipe, u = _pipeline(1, 2)
    pipe.reset(u, rng)
    vis = np.array([[True, False]])
    pos = rng.normal(size=(1, 2, 2))
    for _ in range(10):
        pos = pos + rng.normal(0, 0.3, size=pos.shape)
        pipe.observe(u, pos, vis, rng)
    assert not u.score_valid[0, 1].any() and u.score_valid[0, 0].all()
    np.testing.assert_allclose(u.delta[0, 1], np.repeat(0.1 * np.arange(1, 6)[:, None], 3, 1))
    assert not u.prediction_valid[0, 1] and np.all(u.radius[0, 1] == 0.0)
    assert not np.allclose(u.delta[0, 0], np.repeat(0.1 * np.arange(1, 6)[:, None], 3, 1))
    # visibility t-4..t = (seen, unseen, unseen, seen, seen), unseen at t-5: exactly k = 1 and k = 4 score
    vis_seq = [True, False, False, True, True]
    for v_now in vis_seq:
        pos = pos + 0.1
        pipe.observe(u, pos, np.array([[True, v_now]]), rng)
    assert u.score_valid[0, 1].tolist() == [True, False, False, True, False]


def test_env_reset_clears_only_that_env():
    rng = np.random.default_rng(2)
    pipe, u = _pipeline(3, 4)
    pipe.reset(u, rng)
    pos = np.zeros((3, 4, 2))
    for _ in range(20):
        pos = pos + rng.normal(0, 0.2, size=pos.shape)
        pipe.observe(u, pos, np.ones((3, 4), bool), rng)
    before = u.delta.copy()
    pipe.reset(u, rng, np.array([False, True, False]))
    init = np.broadcast_to(0.1 * np.arange(1, 6)[:, None], (4, 5, 3))
    np.testing.assert_allclose(u.delta[1], init)
    np.testing.assert_array_equal(u.delta[[0, 2]], before[[0, 2]])
    assert not u.history_mask[1].any() and u.history_mask[0].all()
    pipe.observe(u, pos, np.ones((3, 4), bool), rng)
    assert not u.score_valid[1].any() and u.score_valid[0].all()
    with pytest.raises(ValueError, match="envs"):
        pipe.reset(u, rng, np.ones(2, bool))


@pytest.mark.parametrize("mode", ["sample", "mean"])
@pytest.mark.parametrize("loss", ["corrected", "seed"])
def test_numba_pipeline_equals_numpy_estimator(mode, loss):
    """The fused Numba update equals :class:`ScoreSpaceDtACI` fed the same scores and uniforms."""
    B, N, K = 2, 3, 5
    pipe, u = _pipeline(B, N, mode=mode, aci_loss=loss)
    pipe.reset(u, np.random.default_rng(9))
    ref = ScoreSpaceDtACI((B, N, K), loss=loss, mode=mode)
    ref.index[...] = u.index
    rng = np.random.default_rng(3)
    pos = np.zeros((B, N, 2))
    for t in range(60):
        pos = pos + rng.normal(0, 0.3, size=pos.shape)
        vis = rng.random((B, N)) < 0.8
        draw = np.random.default_rng(100 + t)
        uniforms = np.random.default_rng(100 + t).random((B, N, K))
        pipe.observe(u, pos, vis, draw)
        ref.update(u.scores, u.score_valid, uniforms=uniforms)
        np.testing.assert_allclose(u.delta, ref.delta, atol=1e-12)
        np.testing.assert_allclose(u.weights, ref.weights, atol=1e-12)
        if mode == "sample":
            np.testing.assert_array_equal(u.index, ref.index)
        np.testing.assert_allclose(u.radius, np.where(vis[..., None], ref.radius(), 0.0), atol=1e-12)


def test_options_none_truth_aci_and_bad_input():
    rng = np.random.default_rng(4)
    none, u_none = _pipeline(1, 2, predictor="none")
    none.reset(u_none, rng)
    none.observe(u_none, np.zeros((1, 2, 2)), np.ones((1, 2), bool), rng)
    assert u_none.predictions.shape == (1, 2, 0, 2) and u_none.radius.shape == (1, 2, 0)
    flat, u_flat = _pipeline(1, 2, uncertainty="none")
    flat.reset(u_flat, rng)
    _walk(flat, u_flat, rng, 8, np.array([1.0, 0.0]) + rng.normal(0, 0.1, size=(1, 2, 2)))
    assert np.all(u_flat.radius == 0.0) and u_flat.prediction_valid.all()
    truth, u_truth = _pipeline(1, 2, predictor="truth")
    truth.reset(u_truth, rng)
    fut = rng.normal(size=(1, 2, 5, 2))
    truth.observe(u_truth, np.zeros((1, 2, 2)), np.ones((1, 2), bool), rng, truth=fut)
    np.testing.assert_array_equal(u_truth.predictions, fut)
    with pytest.raises(ValueError, match="truth"):
        truth.observe(u_truth, np.zeros((1, 2, 2)), np.ones((1, 2), bool), rng)
    aci, u_aci = _pipeline(1, 2, uncertainty="aci")
    assert u_aci.delta.shape[-1] == 1
    with pytest.raises(ValueError, match="positions"):
        aci.observe(u_aci, np.zeros((2, 2, 2)), np.ones((1, 2), bool), rng)
    with pytest.raises(ValueError, match="uncertainty"):
        UncertaintyPipeline(uncertainty="bayes")
    with pytest.raises(ValueError, match="respawn"):
        aci.respawn(u_aci, np.ones((1, 3), bool))
    # overlapping humans and zero velocity: finite outputs
    same, u_same = _pipeline(1, 3)
    same.reset(u_same, rng)
    for _ in range(7):
        same.observe(u_same, np.zeros((1, 3, 2)), np.ones((1, 3), bool), rng)
    assert np.all(np.isfinite(u_same.predictions)) and np.all(np.isfinite(u_same.radius))


def test_one_pipeline_serves_several_states():
    """The pipeline holds no per-env state: interleaving two states gives each the results it gets alone."""
    pipe = UncertaintyPipeline()
    alone, first, second = (pipe.allocate(2, 3) for _ in range(3))
    rngs = [np.random.default_rng(6) for _ in range(3)]
    for u, rng in zip((alone, first, second), rngs):
        pipe.reset(u, rng)
    walk = np.random.default_rng(7)
    pos = np.zeros((2, 3, 2))
    for _ in range(12):
        pos = pos + walk.normal(0, 0.3, size=pos.shape)
        pipe.observe(alone, pos, np.ones((2, 3), bool), rngs[0])
        pipe.observe(first, pos, np.ones((2, 3), bool), rngs[1])
        pipe.observe(second, -pos, np.ones((2, 3), bool), rngs[2])  # other inputs in between
    for name in ("delta", "weights", "index", "predictions", "radius", "scores"):
        np.testing.assert_array_equal(getattr(first, name), getattr(alone, name), err_msg=name)
    assert not np.array_equal(second.predictions, alone.predictions)


def test_state_of_another_pipeline_or_size_is_refused():
    rng = np.random.default_rng(5)
    dtaci, aci, short = (
        UncertaintyPipeline(),
        UncertaintyPipeline(uncertainty="aci"),
        UncertaintyPipeline(horizon=3),
    )
    u = dtaci.allocate(1, 2)
    with pytest.raises(ValueError, match="experts"):
        aci.observe(u, np.zeros((1, 2, 2)), np.ones((1, 2), bool), rng)
    with pytest.raises(ValueError, match="K=5"):
        short.reset(u, rng)
    with pytest.raises(ValueError, match="UncertaintyState"):
        dtaci.reset(object(), rng)
    with pytest.raises(ValueError, match="num_envs"):
        dtaci.allocate(0, 2)
    with pytest.raises(ValueError, match="num_humans"):
        dtaci.allocate(1, -1)
