"""Predictors and the UncertaintyPipeline on hand-made tracks (spec §1, §2.3, crowd.md §3)."""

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


def _walk(pipe, rng, steps, velocity, start=None, visible=None):
    B, N = pipe.num_envs, pipe.num_humans
    pos = np.zeros((B, N, 2)) if start is None else start.copy()
    vis = np.ones((B, N), bool) if visible is None else visible
    for _ in range(steps):
        pos = pos + velocity * DT
        pipe.observe(pos, vis, rng)
    return pos


def test_pipeline_cv_matches_predictor_and_resets_on_respawn():
    rng = np.random.default_rng(0)
    pipe = UncertaintyPipeline(2, 3)
    pipe.reset(rng)
    v = np.array([0.5, -0.25])
    pos = _walk(pipe, rng, 7, v)
    np.testing.assert_allclose(pipe.predictions, pos[:, :, None, :] + (np.arange(1, 6) * DT)[:, None] * v)
    assert pipe.prediction_valid.all()
    assert pipe.score_valid.all()  # every k = 1..5 has a k-step-old prediction
    # CV is exact on a straight walk once it has seen two positions (the first prediction had v = 0)
    np.testing.assert_allclose(pipe.scores, 0.0, atol=1e-12)
    respawn = np.zeros((2, 3), bool)
    respawn[1, 2] = True
    pipe.respawn(respawn)
    pos[1, 2] = (7.0, 7.0)  # teleported: its old predictions must not be scored
    pos = pos + v * DT
    pos[1, 2] = (7.0, 7.0)
    pipe.observe(pos, np.ones((2, 3), bool), rng)
    assert not pipe.score_valid[1, 2].any() and pipe.score_valid[0].all()
    np.testing.assert_allclose(pipe.predictions[1, 2], np.full((5, 2), 7.0))  # v = 0 after a respawn
    np.testing.assert_allclose(pipe.radius[1, 2], 0.1 * np.arange(1, 6))  # fresh estimators
    # k-step validity: after the respawn, step k becomes scorable exactly k steps later
    for k in range(1, 6):
        pos[1, 2] += v * DT
        pipe.observe(pos, np.ones((2, 3), bool), rng)
        assert pipe.score_valid[1, 2].tolist() == [j < k for j in range(5)]


def test_no_update_without_valid_prediction():
    """A human invisible at t-k or at t is not scored; its estimators are untouched."""
    rng = np.random.default_rng(1)
    pipe = UncertaintyPipeline(1, 2)
    pipe.reset(rng)
    vis = np.array([[True, False]])
    pos = rng.normal(size=(1, 2, 2))
    for _ in range(10):
        pos = pos + rng.normal(0, 0.3, size=pos.shape)
        pipe.observe(pos, vis, rng)
    assert not pipe.score_valid[0, 1].any() and pipe.score_valid[0, 0].all()
    np.testing.assert_allclose(pipe.state.delta[0, 1], np.repeat(0.1 * np.arange(1, 6)[:, None], 3, 1))
    assert not pipe.prediction_valid[0, 1] and np.all(pipe.radius[0, 1] == 0.0)
    assert not np.allclose(pipe.state.delta[0, 0], np.repeat(0.1 * np.arange(1, 6)[:, None], 3, 1))
    # visibility t-4..t = (seen, unseen, unseen, seen, seen), unseen at t-5: exactly k = 1 and k = 4 score
    vis_seq = [True, False, False, True, True]
    for v_now in vis_seq:
        pos = pos + 0.1
        pipe.observe(pos, np.array([[True, v_now]]), rng)
    assert pipe.score_valid[0, 1].tolist() == [True, False, False, True, False]


def test_env_reset_clears_only_that_env():
    rng = np.random.default_rng(2)
    pipe = UncertaintyPipeline(3, 4)
    pipe.reset(rng)
    pos = np.zeros((3, 4, 2))
    for _ in range(20):
        pos = pos + rng.normal(0, 0.2, size=pos.shape)
        pipe.observe(pos, np.ones((3, 4), bool), rng)
    before = pipe.state.delta.copy()
    pipe.reset(rng, np.array([False, True, False]))
    init = np.broadcast_to(0.1 * np.arange(1, 6)[:, None], (4, 5, 3))
    np.testing.assert_allclose(pipe.state.delta[1], init)
    np.testing.assert_array_equal(pipe.state.delta[[0, 2]], before[[0, 2]])
    assert not pipe.state.history_mask[1].any() and pipe.state.history_mask[0].all()
    pipe.observe(pos, np.ones((3, 4), bool), rng)
    assert not pipe.score_valid[1].any() and pipe.score_valid[0].all()
    with pytest.raises(ValueError, match="envs"):
        pipe.reset(rng, np.ones(2, bool))


@pytest.mark.parametrize("mode", ["sample", "mean"])
@pytest.mark.parametrize("loss", ["corrected", "seed"])
def test_numba_pipeline_equals_numpy_estimator(mode, loss):
    """The fused Numba update equals :class:`ScoreSpaceDtACI` fed the same scores and uniforms."""
    B, N, K = 2, 3, 5
    pipe = UncertaintyPipeline(B, N, mode=mode, aci_loss=loss)
    pipe.reset(np.random.default_rng(9))
    ref = ScoreSpaceDtACI((B, N, K), loss=loss, mode=mode)
    ref.index[...] = pipe.state.index
    rng = np.random.default_rng(3)
    pos = np.zeros((B, N, 2))
    for t in range(60):
        pos = pos + rng.normal(0, 0.3, size=pos.shape)
        vis = rng.random((B, N)) < 0.8
        draw = np.random.default_rng(100 + t)
        uniforms = np.random.default_rng(100 + t).random((B, N, K))
        pipe.observe(pos, vis, draw)
        ref.update(pipe.scores, pipe.score_valid, uniforms=uniforms)
        np.testing.assert_allclose(pipe.state.delta, ref.delta, atol=1e-12)
        np.testing.assert_allclose(pipe.state.weights, ref.weights, atol=1e-12)
        if mode == "sample":
            np.testing.assert_array_equal(pipe.state.index, ref.index)
        np.testing.assert_allclose(pipe.radius, np.where(vis[..., None], ref.radius(), 0.0), atol=1e-12)


def test_options_none_truth_aci_and_bad_input():
    rng = np.random.default_rng(4)
    none = UncertaintyPipeline(1, 2, predictor="none")
    none.reset(rng)
    none.observe(np.zeros((1, 2, 2)), np.ones((1, 2), bool), rng)
    assert none.predictions.shape == (1, 2, 0, 2) and none.radius.shape == (1, 2, 0)
    flat = UncertaintyPipeline(1, 2, uncertainty="none")
    flat.reset(rng)
    _walk(flat, rng, 8, np.array([1.0, 0.0]) + rng.normal(0, 0.1, size=(1, 2, 2)))
    assert np.all(flat.radius == 0.0) and flat.prediction_valid.all()
    truth = UncertaintyPipeline(1, 2, predictor="truth")
    truth.reset(rng)
    fut = rng.normal(size=(1, 2, 5, 2))
    truth.observe(np.zeros((1, 2, 2)), np.ones((1, 2), bool), rng, truth=fut)
    np.testing.assert_array_equal(truth.predictions, fut)
    with pytest.raises(ValueError, match="truth"):
        truth.observe(np.zeros((1, 2, 2)), np.ones((1, 2), bool), rng)
    aci = UncertaintyPipeline(1, 2, uncertainty="aci")
    assert aci.state.delta.shape[-1] == 1
    with pytest.raises(ValueError, match="positions"):
        aci.observe(np.zeros((2, 2, 2)), np.ones((1, 2), bool), rng)
    with pytest.raises(ValueError, match="uncertainty"):
        UncertaintyPipeline(1, 2, uncertainty="bayes")
    with pytest.raises(ValueError, match="respawn"):
        aci.respawn(np.ones((1, 3), bool))
    # overlapping humans and zero velocity: finite outputs
    same = UncertaintyPipeline(1, 3)
    same.reset(rng)
    for _ in range(7):
        same.observe(np.zeros((1, 3, 2)), np.ones((1, 3), bool), rng)
    assert np.all(np.isfinite(same.predictions)) and np.all(np.isfinite(same.radius))
