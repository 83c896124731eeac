"""Hypothesis fuzz over every config field of both envs: a ``ValueError`` naming the field, or a valid env
that steps 100 times with finite observations.

CI runs a few dozen examples per env; the ``slow`` variants (``CROWDGRID_LONG_TESTS=1``) run many more.
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import fields

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from crowdgrid.envs import crowd_nav_v0  # noqa: E402
from crowdgrid.envs.config import CrowdConfig  # noqa: E402
from crowdgrid.gridworld import construction_site_v0  # noqa: E402
from crowdgrid.gridworld.config import GridConfig  # noqa: E402

LONG = pytest.mark.skipif(
    os.environ.get("CROWDGRID_LONG_TESTS") != "1",
    reason="long soak / kill / fuzz variant: set CROWDGRID_LONG_TESTS=1 (the suite runs the short one)",
)

ODD = st.sampled_from(
    [None, "abc", True, False, math.nan, math.inf, -math.inf, -1, 0, 1, 10**9, 1e-9, [1, 2]]
)


def _value(default):
    """Values around a field's default, across its type, and odd ones."""
    if isinstance(default, bool):
        return st.one_of(st.booleans(), ODD)
    if isinstance(default, int):
        return st.one_of(st.integers(-3, max(4, 3 * default)), st.integers(-(10**6), 10**6), ODD)
    if isinstance(default, float):
        scale = abs(default) or 1.0
        return st.one_of(
            st.floats(-3 * scale, 3 * scale, allow_nan=False),
            st.floats(allow_nan=True, allow_infinity=True),
            ODD,
        )
    if isinstance(default, str):
        return st.one_of(st.text(max_size=8), ODD)
    return ODD


def _overrides(config_cls, skip):
    names = [f for f in fields(config_cls) if f.name not in skip]
    return st.lists(
        st.sampled_from(names).flatmap(lambda f: st.tuples(st.just(f.name), _value(f.default))),
        min_size=1,
        max_size=2,
    ).map(dict)


CROWD_CHOICES = {  # string fields: sample their allowed values too, so valid combinations are explored
    "scenario": ["default", "rushing", "groups", "square", "dense", "social_force", "bogus"],
    "layout": ["circle", "square", "dense", "bogus"],
    "human_model": ["orca", "sf", "sf_hm", "bogus"],
    "obs_mode": ["dict", "flat"],
    "predictor": ["cv", "truth", "none"],
    "uncertainty": ["dtaci", "aci", "none"],
}


def _crowd_overrides():
    base = _overrides(CrowdConfig, skip={"obstacles", *CROWD_CHOICES})
    choice = st.sampled_from(sorted(CROWD_CHOICES)).flatmap(
        lambda k: st.tuples(st.just(k), st.sampled_from(CROWD_CHOICES[k]))
    )
    return st.tuples(base, st.lists(choice, max_size=1).map(dict)).map(lambda t: {**t[1], **t[0]})


def _names_a_field(message: str, config_cls) -> bool:
    return any(f.name in message for f in fields(config_cls)) or "max_cycles" in message


def _finite(obs) -> bool:
    leaves = obs.values() if isinstance(obs, dict) else [obs]
    return all(np.all(np.isfinite(np.asarray(v, dtype=np.float64))) for v in leaves)


def check_crowd(overrides: dict) -> None:
    try:
        env = crowd_nav_v0.parallel_env(num_humans=overrides.pop("num_humans", 5), **overrides)
    except ValueError as exc:
        assert _names_a_field(str(exc), CrowdConfig), str(exc)
        return
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    for _ in range(100):
        if not env.agents:
            obs, _ = env.reset()
        assert _finite(obs["robot_0"])
        actions = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}
        obs, rewards, *_ = env.step(actions)
        assert all(math.isfinite(r) for r in rewards.values())


def check_grid(overrides: dict) -> None:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "has no effect" warnings are expected here
            env = construction_site_v0.parallel_env(**overrides)
    except ValueError as exc:
        assert _names_a_field(str(exc), GridConfig) or "grid" in str(exc) or "layout" in str(exc), str(exc)
        return
    rng = np.random.default_rng(0)
    obs, infos = env.reset(seed=0)
    for _ in range(100):
        if not env.agents:
            obs, infos = env.reset()
        actions = {}
        for a in env.agents:
            o = obs[a]
            assert _finite(o["observation"] if isinstance(o, dict) else o)
            legal = np.flatnonzero(infos[a]["action_mask"])  # empty when the robot is boxed in
            actions[a] = int(rng.choice(legal)) if legal.size else 4
        obs, rewards, _, _, infos = env.step(actions)
        assert all(math.isfinite(r) for r in rewards.values())


GRID_SKIP = {"layout", "render_mode", "width", "height"}
FAST = settings(max_examples=40, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
SLOW = settings(max_examples=600, deadline=None, suppress_health_check=list(HealthCheck))


@FAST
@given(_crowd_overrides())
def test_crowd_config_fuzz(overrides):
    check_crowd(overrides)


@FAST
@given(
    _overrides(GridConfig, GRID_SKIP)
    | st.fixed_dictionaries({"width": st.integers(-2, 40), "height": st.integers(-2, 40)})
)
def test_grid_config_fuzz(overrides):
    check_grid(overrides)


@pytest.mark.slow
@LONG
@SLOW
@given(_crowd_overrides())
def test_crowd_config_fuzz_long(overrides):
    check_crowd(overrides)


@pytest.mark.slow
@LONG
@SLOW
@given(_overrides(GridConfig, GRID_SKIP - {"width", "height"}))
def test_grid_config_fuzz_long(overrides):
    check_grid(overrides)
