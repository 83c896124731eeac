"""The kernels' random draws: in-place PCG64 reproduces numpy's Generator stream; SplitMix64 its reference."""

from __future__ import annotations

import numpy as np
from numba import njit

from crowdgrid.agents import rng


@njit(cache=True)
def _draw(g, n):
    out = np.empty(n)
    for i in range(n):
        out[i] = rng.uniform(g, -2.0, 3.0) if i % 2 else rng.random(g)
    return out


def test_pcg64_view_matches_numpy_stream_and_leaves_the_generator_consistent():
    a, b = np.random.default_rng(2024), np.random.default_rng(2024)
    a.integers(0, 7, dtype=np.int32)  # leaves a buffered 32-bit half in the bit generator
    b.integers(0, 7, dtype=np.int32)
    view = rng.numba_rng(a)
    assert isinstance(view, np.ndarray) and view.dtype == np.uint64
    got = _draw(view, 20_001)
    want = np.array([b.uniform(-2.0, 3.0) if i % 2 else b.random() for i in range(20_001)])
    np.testing.assert_array_equal(got, want)
    # the Generator continues exactly where the Numba draws stopped (the buffered 32-bit half included)
    assert a.integers(0, 7, dtype=np.int32) == b.integers(0, 7, dtype=np.int32)
    np.testing.assert_array_equal(a.random(5), b.random(5))
    assert rng.numba_rng(a) is view  # cached per generator


def test_other_bit_generators_use_the_generator_path():
    g = np.random.Generator(np.random.MT19937(5))
    assert rng.numba_rng(g) is g
    h = np.random.Generator(np.random.MT19937(5))
    np.testing.assert_array_equal(
        _draw(g, 101), np.array([h.uniform(-2.0, 3.0) if i % 2 else h.random() for i in range(101)])
    )


def _splitmix_reference(seed: int, n: int) -> list[float]:
    """SplitMix64 (Steele, Lea and Flood, OOPSLA 2014) in Python integers, top 53 bits as a double."""
    mask, s, out = (1 << 64) - 1, seed, []
    for _ in range(n):
        s = (s + 0x9E3779B97F4A7C15) & mask
        z = ((s ^ (s >> 30)) * 0xBF58476D1CE4E5B9) & mask
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & mask
        z ^= z >> 31
        out.append((z >> 11) / 2.0**53)
    return out


def test_splitmix_matches_its_reference_per_env_stream():
    state = np.array([0, 12345, 2**64 - 1], dtype=np.uint64)
    for b, seed in enumerate((0, 12345, 2**64 - 1)):
        got = [rng.splitmix_random(state, b) for _ in range(50)]
        assert got == _splitmix_reference(seed, 50)
    assert int(state[1]) == (12345 + 50 * 0x9E3779B97F4A7C15) % 2**64  # each draw adds the golden gamma


def test_splitmix_randint_stays_in_range():
    state = np.array([7], dtype=np.uint64)
    draws = [rng.splitmix_randint(state, 0, 5) for _ in range(2000)]
    assert set(draws) == {0, 1, 2, 3, 4}
