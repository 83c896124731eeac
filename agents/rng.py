"""Random draws inside Numba kernels, shared by both envs: numpy's PCG64 stepped in place, and SplitMix64.

Every stochastic part of crowdgrid draws from a generator seeded in ``reset`` (Gymnasium's
``seeding.np_random``). Two kinds of kernel draw without a Python ``np.random.Generator`` in hand:

* **PCG64, in place** (the crowd scenario samplers). Passing a ``Generator`` into Numba costs ~7.5 µs per
  call (Numba boxes its bit generator through ctypes), more than a sampler itself. :func:`numba_rng` gives
  the samplers instead a (4,) uint64 view of the generator's own PCG64 state [state_lo, state_hi, inc_lo,
  inc_hi]; :func:`random` / :func:`uniform` step it (XSL-RR, numpy's multiplier) and return the same doubles
  as ``Generator.random`` / ``uniform``, so the Generator's stream continues exactly where a sampler left it.
  The view reads numpy's ``pcg64_state`` struct through ``bit_generator.ctypes.state_address``; it is checked
  against the public ``bit_generator.state`` before use, and any other bit generator (or layout) falls back
  to passing the Generator itself (the same overloads then call its methods).
* **SplitMix64** (the grid world, Steele, Lea and Flood, OOPSLA 2014): one uint64 stream state per env
  (``GridState.rng``), seeded by one ``Generator.integers`` draw; :func:`splitmix_random` and
  :func:`splitmix_randint` advance it.
"""

from __future__ import annotations

import ctypes

import numpy as np
from numba import njit, types
from numba.extending import overload

__all__ = ["numba_rng", "random", "splitmix_randint", "splitmix_random", "uniform"]

_PCG_MULT_HI = np.uint64(2549297995355413924)
_PCG_MULT_LO = np.uint64(4865540595714422341)


@njit(cache=True)
def _mulhi64(a, b):  # pragma: no cover
    """High 64 bits of the 128-bit product a·b (uint64)."""
    m32 = np.uint64(0xFFFFFFFF)
    s32 = np.uint64(32)
    a_lo, a_hi = a & m32, a >> s32
    b_lo, b_hi = b & m32, b >> s32
    p0, p1, p2, p3 = a_lo * b_lo, a_lo * b_hi, a_hi * b_lo, a_hi * b_hi
    mid = (p0 >> s32) + (p1 & m32) + (p2 & m32)
    return p3 + (p1 >> s32) + (p2 >> s32) + (mid >> s32)


@njit(cache=True)
def _pcg64_next_double(rs):  # pragma: no cover
    """numpy's ``PCG64`` next_double on the state view ``rs``: s ← s·M + inc (mod 2^128), XSL-RR output."""
    s_lo, s_hi = rs[0], rs[1]
    lo = s_lo * _PCG_MULT_LO
    hi = _mulhi64(s_lo, _PCG_MULT_LO) + s_lo * _PCG_MULT_HI + s_hi * _PCG_MULT_LO
    new_lo = lo + rs[2]
    new_hi = hi + rs[3] + (np.uint64(1) if new_lo < lo else np.uint64(0))
    rs[0] = new_lo
    rs[1] = new_hi
    v = new_hi ^ new_lo
    rot = new_hi >> np.uint64(58)
    out = (v >> rot) | (v << ((np.uint64(64) - rot) & np.uint64(63)))
    return np.float64(out >> np.uint64(11)) * (1.0 / 9007199254740992.0)


def random(g):  # pragma: no cover - replaced by the overload inside Numba
    """Inside Numba: the next double in [0, 1) of ``g`` (a :func:`numba_rng` view or a Generator)."""
    raise NotImplementedError("crowdgrid.agents.rng.random runs inside Numba kernels only")


def uniform(g, lo, hi):  # pragma: no cover - replaced by the overload inside Numba
    """Inside Numba: ``lo + (hi - lo)·random(g)``, as ``Generator.uniform``."""
    raise NotImplementedError("crowdgrid.agents.rng.uniform runs inside Numba kernels only")


@overload(random)
def _random_impl(g):
    if isinstance(g, types.Array):
        return lambda g: _pcg64_next_double(g)
    return lambda g: g.random()


@overload(uniform)
def _uniform_impl(g, lo, hi):
    if isinstance(g, types.Array):  # numba's Generator.uniform: lo + (hi - lo)·next_double
        return lambda g, lo, hi: lo + (hi - lo) * _pcg64_next_double(g)
    return lambda g, lo, hi: g.uniform(lo, hi)


_RNG_VIEWS: dict[int, tuple[np.random.Generator, object]] = {}


def numba_rng(rng: np.random.Generator):
    """What the Numba samplers take for ``rng``: the PCG64 state view (cached; it keeps ``rng`` alive so the
    id is never reused), or ``rng`` itself for other bit generators or an unexpected memory layout."""
    entry = _RNG_VIEWS.get(id(rng))
    if entry is not None and entry[0] is rng:
        return entry[1]
    view = rng
    bg = getattr(rng, "bit_generator", None)
    if type(bg) is np.random.PCG64:
        try:
            ptr = ctypes.c_void_p.from_address(bg.ctypes.state_address).value  # pcg64_state.pcg_state
            cand = np.ctypeslib.as_array((ctypes.c_uint64 * 4).from_address(ptr))
            st = bg.state["state"]
            if (
                int(cand[0]) | (int(cand[1]) << 64) == st["state"]
                and int(cand[2]) | (int(cand[3]) << 64) == (st["inc"])
            ):
                view = cand
        except (AttributeError, TypeError, ValueError, KeyError):  # pragma: no cover
            view = rng
    if len(_RNG_VIEWS) > 4096:
        _RNG_VIEWS.clear()
    _RNG_VIEWS[id(rng)] = (rng, view)
    return view


@njit(cache=True)
def splitmix_random(rng: np.ndarray, b: int) -> float:  # pragma: no cover
    """Next uniform [0, 1) of env ``b``'s SplitMix64 stream ``rng[b]`` (uint64, advanced in place)."""
    s = rng[b] + np.uint64(0x9E3779B97F4A7C15)
    rng[b] = s
    z = (s ^ (s >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    z = z ^ (z >> np.uint64(31))
    return np.float64(z >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@njit(cache=True)
def splitmix_randint(rng: np.ndarray, b: int, n: int) -> int:  # pragma: no cover
    """A uniform integer in [0, n) from env ``b``'s SplitMix64 stream."""
    k = int(splitmix_random(rng, b) * n)
    return k if k < n else n - 1
