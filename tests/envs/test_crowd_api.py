"""PettingZoo and Gymnasium compliance over every crowd ID in the registry (``pettingzoo.test`` and the
Gymnasium env checker)."""

from __future__ import annotations

import functools
import pickle
import re
import warnings
from types import SimpleNamespace

import gymnasium
import numpy as np
import pettingzoo
import pytest
from crowd_helpers import CROWD_IDS
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import (
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    render_test,
    seed_test,
)
from pettingzoo.utils.conversions import parallel_to_aec

import crowdgrid.envs  # noqa: F401  (registers the IDs)
from crowdgrid.envs import crowd_nav_v0
from crowdgrid.envs.registry import ENV_SPECS

# Warnings the stock checkers emit on a correct env of this kind (Dict observation, unbounded Boxes).
ALLOWED_WARNINGS = (
    r"Observation is not a NumPy array",
    r"Observation space for each agent probably should be gymnasium.spaces.box or gymnasium.spaces.discrete",
    r"Agent's minimum action space value is -infinity",
    r"Agent's maximum action space value is infinity",
    r"A Box action space minimum value is -infinity",
    r"A Box action space maximum value is infinity",
    r"we recommend using a symmetric and normalized space",
    r"A Box observation space minimum value is -infinity",
    r"A Box observation space maximum value is infinity",
)


def _check_warnings(record) -> None:
    unexpected = [
        str(w.message) for w in record if not any(re.search(p, str(w.message)) for p in ALLOWED_WARNINGS)
    ]
    assert not unexpected, f"unexpected warnings: {unexpected}"


def _kwargs(env_id: str) -> dict:
    return dict(ENV_SPECS[env_id].kwargs)


def test_registry_lists_every_scenario():
    crowd = sorted(i for i, s in ENV_SPECS.items() if s.family == "crowd")
    assert crowd == sorted(CROWD_IDS)
    assert {ENV_SPECS[i].kwargs["scenario"] for i in crowd} == {
        "default", "rushing", "social_force", "groups", "square", "dense"
    }  # fmt: skip


@pytest.mark.parametrize("env_id", CROWD_IDS)
def test_parallel_and_aec_api(env_id):
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        parallel_api_test(pettingzoo.make("parallel", env_id), num_cycles=150)
        api_test(parallel_to_aec(crowd_nav_v0.parallel_env(**_kwargs(env_id))), num_cycles=60)
    _check_warnings(record)


@pytest.mark.parametrize("env_id", CROWD_IDS)
def test_seed_tests(env_id):
    kw = _kwargs(env_id)
    parallel_seed_test(lambda: crowd_nav_v0.parallel_env(**kw), num_cycles=120)
    seed_test(lambda: crowd_nav_v0.env(**kw), num_cycles=40)


def test_max_cycles():
    # max_cycles_test resets unseeded and samples unbounded random actions, so with humans a collision in
    # the first 4 steps can end the episode early (seen once). Without humans the robot can neither collide
    # nor reach its goal (>= 8 m away at <= 1 m/s) within 4 steps, so the check is about truncation only.
    mod = SimpleNamespace(
        parallel_env=functools.partial(crowd_nav_v0.parallel_env, num_humans=0),
        env=functools.partial(crowd_nav_v0.env, num_humans=0),
    )
    max_cycles_test(mod)


@pytest.mark.parametrize("env_id", ["crowdgrid/CrowdNav-v0", "crowdgrid/CrowdNavDense-v0"])
def test_render(env_id):
    kw = _kwargs(env_id)

    def env_fn(render_mode=None):
        return parallel_to_aec(crowd_nav_v0.parallel_env(render_mode=render_mode, **kw))

    render_test(env_fn)
    frame = crowd_nav_v0.parallel_env(render_mode="rgb_array", **kw)
    frame.reset(seed=0)
    img = frame.render()
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3 and img.std() > 0


@pytest.mark.parametrize("env_id", CROWD_IDS)
def test_gymnasium_check_env(env_id):
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        env = gymnasium.make(env_id)
        check_env(env.unwrapped, skip_render_check=True)
        flat = gymnasium.make(env_id, obs_mode="flat")
        check_env(flat.unwrapped, skip_render_check=True)
    _check_warnings(record)


def test_module_prefixed_make():
    env = gymnasium.make("crowdgrid.envs:crowdgrid/CrowdNav-v0")
    obs, info = env.reset(seed=3)
    assert set(obs) == {
        "robot_node", "temporal_edges", "spatial_edges", "conformity_scores", "visible_masks",
        "detected_human_num",
    }  # fmt: skip
    assert info["cost"] == 0.0


def test_pickle_round_trip():
    env = crowd_nav_v0.parallel_env()
    env.reset(seed=5)
    env.step({"robot_0": np.array([0.3, 0.1], np.float32)})
    clone = pickle.loads(pickle.dumps(env))
    a = {"robot_0": np.array([0.5, -0.2], np.float32)}
    o1, r1, *_ = env.step(a)
    o2, r2, *_ = clone.step(a)
    assert r1 == r2
    for k in o1["robot_0"]:
        np.testing.assert_array_equal(o1["robot_0"][k], o2["robot_0"][k])


def test_vector_env_via_make_vec():
    env = gymnasium.make_vec("crowdgrid/CrowdNav-v0", num_envs=3, vectorization_mode="vector_entry_point")
    obs, infos = env.reset(seed=0)
    assert obs["spatial_edges"].shape == (3, 20, 12)
    assert env.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.NEXT_STEP
    obs, rew, term, trunc, infos = env.step(np.zeros((3, 2), np.float32))
    assert infos["cost"].shape == (3,) and rew.shape == (3,)
    assert env.observation_space.contains(obs)
