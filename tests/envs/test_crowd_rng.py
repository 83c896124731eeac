"""The scenario samplers' in-place PCG64 draws (``scenarios.rng_arg``) reproduce numpy's Generator stream."""

from __future__ import annotations

import numpy as np
from numba import njit

from crowdgrid.envs import scenarios, sim
from crowdgrid.envs.config import CrowdConfig


@njit(cache=True)
def _draw(g, n):
    out = np.empty(n)
    for i in range(n):
        out[i] = scenarios._uniform(g, -2.0, 3.0) if i % 2 else scenarios._random(g)
    return out


def test_pcg64_view_matches_numpy_stream_and_leaves_the_generator_consistent():
    a, b = np.random.default_rng(2024), np.random.default_rng(2024)
    a.integers(0, 7, dtype=np.int32)  # leaves a buffered 32-bit half in the bit generator
    b.integers(0, 7, dtype=np.int32)
    view = scenarios.rng_arg(a)
    assert isinstance(view, np.ndarray) and view.dtype == np.uint64
    got = _draw(view, 20_001)
    want = np.array([b.uniform(-2.0, 3.0) if i % 2 else b.random() for i in range(20_001)])
    np.testing.assert_array_equal(got, want)
    # the Generator continues exactly where the Numba draws stopped (the buffered 32-bit half included)
    assert a.integers(0, 7, dtype=np.int32) == b.integers(0, 7, dtype=np.int32)
    np.testing.assert_array_equal(a.random(5), b.random(5))
    assert scenarios.rng_arg(a) is view  # cached per generator


def test_other_bit_generators_use_the_generator_path():
    g = np.random.Generator(np.random.MT19937(5))
    assert scenarios.rng_arg(g) is g
    h = np.random.Generator(np.random.MT19937(5))
    np.testing.assert_array_equal(
        _draw(g, 101), np.array([h.uniform(-2.0, 3.0) if i % 2 else h.random() for i in range(101)])
    )


def test_mt19937_episodes_are_deterministic():
    def run():
        cfg = CrowdConfig()
        state = sim.make_state(cfg, 2)
        rngs = [np.random.Generator(np.random.MT19937(s)) for s in (3, 4)]
        sim.reset(state, rngs)
        done = np.zeros(2, bool)
        trace = []
        for _ in range(120):
            res = sim.step(state, np.full((2, 2), 0.5), rngs, reset_envs=done)
            done = res.terminated | res.truncated
            trace.append(state.position.copy())
        return np.stack(trace)

    np.testing.assert_array_equal(run(), run())
