"""The crowd state (envs/state.py): the uncertainty arrays are typed fields of the one state, and copies,
pickles and same-seed runs carry them."""

from __future__ import annotations

import copy
import dataclasses
import pickle

import numpy as np
import pytest

from crowdgrid.envs import crowd_nav_v0, sim
from crowdgrid.envs.config import CrowdConfig
from crowdgrid.envs.state import CrowdState, UncertaintyState

HISTORY = 5


def _uncertainty_arrays(u: UncertaintyState) -> dict[str, np.ndarray]:
    return {f.name: getattr(u, f.name) for f in dataclasses.fields(u)}


def _all_arrays(state: CrowdState) -> dict[str, np.ndarray]:
    """Every array of the state: its own fields and those of ``state.uncertainty``."""
    out = {f.name: getattr(state, f.name) for f in dataclasses.fields(state)}
    out = {name: value for name, value in out.items() if isinstance(value, np.ndarray)}
    out.update({f"uncertainty.{k}": v for k, v in _uncertainty_arrays(state.uncertainty).items()})
    return out


def _run(state: CrowdState, seed: int, steps: int) -> None:
    B = state.num_envs
    rngs = [np.random.default_rng([seed, b]) for b in range(B)]
    urng = np.random.default_rng([seed, 99])
    sim.reset(state, rngs, uncertainty_rng=urng)
    act = np.random.default_rng(seed)
    for _ in range(steps):
        sim.step(state, act.uniform(-1, 1, (B, 2)), rngs, reset_envs=state.done.copy(), uncertainty_rng=urng)


@pytest.mark.parametrize(
    ("fields", "K", "M"),
    [({}, 5, 3), ({"uncertainty": "aci"}, 5, 1), ({"predictor": "none"}, 0, 3), ({"predict_steps": 3}, 3, 3)],
)
def test_uncertainty_fields_are_arrays_of_the_documented_shapes(fields, K, M):
    cfg = CrowdConfig.preset("default", num_humans=6, **fields)
    B, N = 2, 6
    state = sim.make_state(cfg, B)
    u = state.uncertainty
    assert type(u) is UncertaintyState
    shapes = {
        "history": ((B, N, HISTORY, 2), np.float64),
        "history_mask": ((B, N, HISTORY), np.bool_),
        "past_predictions": ((B, N, K, K, 2), np.float64),
        "past_radius": ((B, N, K, K), np.float64),
        "past_valid": ((B, N, K), np.bool_),
        "delta": ((B, N, K, M), np.float64),
        "weights": ((B, N, K, M), np.float64),
        "index": ((B, N, K), np.int64),
        "predictions": ((B, N, K, 2), np.float64),
        "prediction_valid": ((B, N), np.bool_),
        "radius": ((B, N, K), np.float64),
        "scores": ((B, N, K), np.float64),
        "score_valid": ((B, N, K), np.bool_),
        "covered": ((B, N, K), np.bool_),
        "uniforms": ((B, N, K), np.float64),
    }
    arrays = _uncertainty_arrays(u)
    assert sorted(arrays) == sorted(shapes)
    for name, (shape, dtype) in shapes.items():
        a = arrays[name]
        assert isinstance(a, np.ndarray) and a.shape == shape and a.dtype == dtype, name
        assert a.flags.c_contiguous and a.flags.writeable, name
    assert (u.num_envs, u.num_humans, u.horizon, u.num_experts) == (B, N, K, M)
    with pytest.raises(dataclasses.FrozenInstanceError):
        u.radius = np.zeros((B, N, K))
    # the state's published outputs are the uncertainty arrays themselves, and stay so while stepping
    _run(state, seed=1, steps=12)
    assert state.predictions is u.predictions
    assert state.prediction_valid is u.prediction_valid
    assert state.conformal_radius is u.radius
    assert state.uncertainty is u
    if K:
        assert u.prediction_valid.any() and np.all((u.radius >= 0.0) & (u.radius <= 1.0))
        assert np.allclose(u.weights.sum(axis=-1), 1.0)


def test_same_seed_same_state_including_the_uncertainty_arrays():
    cfg = CrowdConfig.preset("default", num_humans=8)
    a, b = sim.make_state(cfg, 3), sim.make_state(cfg, 3)
    _run(a, seed=4, steps=60)
    _run(b, seed=4, steps=60)
    arrays_a, arrays_b = _all_arrays(a), _all_arrays(b)
    assert sorted(arrays_a) == sorted(arrays_b)
    for name in arrays_a:
        np.testing.assert_array_equal(arrays_a[name], arrays_b[name], err_msg=name)
    # the comparison has content: the estimators moved away from their initial radii and weights
    assert a.uncertainty.score_valid.any()
    assert not np.allclose(a.uncertainty.weights, 1.0 / 3)
    c = sim.make_state(cfg, 3)
    _run(c, seed=5, steps=60)
    assert not np.array_equal(c.uncertainty.delta, a.uncertainty.delta)


def test_two_parallel_envs_with_one_seed_give_identical_states():
    envs = [crowd_nav_v0.parallel_env(num_humans=8), crowd_nav_v0.parallel_env(num_humans=8)]
    for env in envs:
        env.reset(seed=21)
    act = np.random.default_rng(0)
    for _ in range(40):
        a = {"robot_0": act.uniform(-1, 1, 2).astype(np.float32)}
        for env in envs:
            if not env.agents:
                env.reset()
            env.step(a)
        first, second = (_all_arrays(env.core_state) for env in envs)
        for name in first:
            np.testing.assert_array_equal(first[name], second[name], err_msg=name)


@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_copies_carry_the_uncertainty_arrays(how):
    cfg = CrowdConfig.preset("default", num_humans=6)
    state = sim.make_state(cfg, 2)
    _run(state, seed=2, steps=15)
    clone = copy.deepcopy(state) if how == "deepcopy" else pickle.loads(pickle.dumps(state))
    original, copied = _all_arrays(state), _all_arrays(clone)
    for name in original:
        np.testing.assert_array_equal(copied[name], original[name], err_msg=name)
        assert copied[name] is not original[name], name
    # the copy keeps the output sharing
    assert clone.predictions is clone.uncertainty.predictions
    assert clone.conformal_radius is clone.uncertainty.radius
    assert clone.prediction_valid is clone.uncertainty.prediction_valid
    # stepping the original and the copy with equal generators gives equal states
    rngs = [np.random.default_rng([7, b]) for b in range(2)]
    rngs_clone = copy.deepcopy(rngs)
    urng, urng_clone = np.random.default_rng(8), np.random.default_rng(8)
    for _ in range(10):
        action = np.full((2, 2), 0.4)
        sim.step(state, action, rngs, reset_envs=state.done.copy(), uncertainty_rng=urng)
        sim.step(clone, action, rngs_clone, reset_envs=clone.done.copy(), uncertainty_rng=urng_clone)
    for name, value in _all_arrays(state).items():
        np.testing.assert_array_equal(_all_arrays(clone)[name], value, err_msg=name)
    # and the copy is independent of the original
    delta = state.uncertainty.delta.copy()
    clone.uncertainty.delta[...] += 1.0
    np.testing.assert_array_equal(state.uncertainty.delta, delta)
