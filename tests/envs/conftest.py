"""Test fixtures of the crowd env (``crowdgrid.envs``): kernel stand-ins and synthetic score streams.

The behaviour kernels (``crowdgrid.agents.orca`` / ``social_force``) are the agents engineer's. If one is not
importable yet, a *trivial stand-in* (preferred velocity clipped to v_max, no avoidance) is installed here, in
the tests' scaffolding only, so the env plumbing can be tested; the statistical crowd tests are skipped then.
"""

from __future__ import annotations

import importlib
import sys
import types

import numpy as np
import pytest


def _trivial_orca(position, velocity, radius, pref_velocity, max_speed, neighbor_dist, max_neighbors, compute,
                  perceived, yields, group, **kwargs):  # fmt: skip
    v = np.array(pref_velocity, dtype=np.float64)
    speed = np.linalg.norm(v, axis=-1)
    scale = np.where(speed > max_speed, max_speed / np.maximum(speed, 1e-300), 1.0)
    v *= scale[..., None]
    return np.where(np.asarray(compute)[..., None], v, velocity)


def _trivial_sf(position, velocity, radius, goal, v_pref, compute, perceived, *, dt=0.25, model="sf", **kw):
    d = goal - position
    n = np.linalg.norm(d, axis=-1, keepdims=True)
    v = np.where(n > 0, d / np.maximum(n, 1e-300), 0.0) * np.asarray(v_pref)[..., None]
    return np.where(np.asarray(compute)[..., None], v, velocity)


def _ensure(module: str, attr: str, fn) -> bool:
    try:
        getattr(importlib.import_module(module), attr)
        return True
    except (ImportError, AttributeError):
        stub = types.ModuleType(module)
        setattr(stub, attr, fn)
        stub.__doc__ = "test stand-in (tests/envs/conftest.py)"
        sys.modules[module] = stub
        return False


REAL_ORCA = _ensure("crowdgrid.agents.orca", "orca_step", _trivial_orca)
REAL_SF = _ensure("crowdgrid.agents.social_force", "social_force_step", _trivial_sf)

T_STREAM = 20_000  # length of the synthetic score streams (T = 2·10⁴, as the coverage tolerances assume)


@pytest.fixture
def gaussian_residuals() -> np.ndarray:
    """|N(0, 1)| residuals, T = 2·10⁴, fixed seed."""
    return np.abs(np.random.default_rng(12345).normal(size=T_STREAM))


@pytest.fixture
def shifted_residuals(gaussian_residuals: np.ndarray) -> np.ndarray:
    """The same residuals with the scale switching ×3 every 2,000 steps."""
    return gaussian_residuals * np.where((np.arange(T_STREAM) // 2000) % 2 == 0, 1.0, 3.0)
