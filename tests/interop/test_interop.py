"""The envs plug into other codebases: Stable-Baselines3, SuperSuit, stock RLlib modules, ``__version__``.

The crowd env's default action space is bounded (``Box(-v_pref, v_pref)``, ``bounded_actions``) and the
grid env has a plain-Box observation option (``box_observation``, mask in infos), for libraries that need
finite bounds or cannot take Dict observations.
"""

from __future__ import annotations

import importlib.metadata

import numpy as np
import pytest

import crowdgrid
from crowdgrid.envs import crowd_nav_v0
from crowdgrid.envs.single_agent import CrowdNavEnv
from crowdgrid.gridworld import construction_site_v0
from crowdgrid.gridworld.single_agent import ConstructionSiteEnv


def test_version_matches_the_distribution():
    assert crowdgrid.__version__ == importlib.metadata.version("crowdgrid")


def test_crowd_action_space_is_bounded_by_v_pref_and_clipping_is_unchanged():
    bounded = crowd_nav_v0.parallel_env(robot_v_pref=1.5)
    legacy = crowd_nav_v0.parallel_env(robot_v_pref=1.5, bounded_actions=False)
    space = bounded.action_space("robot_0")
    assert np.all(space.low == -1.5) and np.all(space.high == 1.5) and space.is_bounded()
    assert not legacy.action_space("robot_0").is_bounded()
    # same dynamics: identical episodes for the same actions, also out-of-box ones (norm-clipped by the env)
    rng = np.random.default_rng(0)
    actions = rng.normal(0, 3, size=(60, 2)).astype(np.float32)
    traces = []
    for env in (bounded, legacy):
        obs, _ = env.reset(seed=3)
        trace = [obs["robot_0"]["robot_node"].copy()]
        for a in actions:
            if not env.agents:
                break
            obs, rew, *_ = env.step({"robot_0": a})
            trace.append((obs["robot_0"]["robot_node"].copy(), rew["robot_0"]))
        traces.append(trace)
    assert len(traces[0]) == len(traces[1])
    for x, y in zip(traces[0][1:], traces[1][1:]):
        assert np.array_equal(x[0], y[0]) and x[1] == y[1]


def test_grid_box_observation_puts_the_mask_in_infos():
    env = construction_site_v0.parallel_env(box_observation=True, flat_observation=True)
    obs, infos = env.reset(seed=0)
    assert env.observation_space("robot_0").shape == obs["robot_0"].shape and obs["robot_0"].ndim == 1
    ref = construction_site_v0.parallel_env(flat_observation=True)
    robs, rinfos = ref.reset(seed=0)
    assert np.array_equal(obs["robot_0"], robs["robot_0"]["observation"])
    assert np.array_equal(infos["robot_0"]["action_mask"], robs["robot_0"]["action_mask"])
    obs, _, _, _, infos = env.step({"robot_0": 4})
    robs, _, _, _, rinfos = ref.step({"robot_0": 4})
    assert np.array_equal(obs["robot_0"], robs["robot_0"]["observation"])
    assert np.array_equal(infos["robot_0"]["action_mask"], rinfos["robot_0"]["action_mask"])


sb3 = pytest.importorskip("stable_baselines3")


@pytest.mark.parametrize(
    "make",
    [
        lambda: CrowdNavEnv(obs_mode="flat", num_humans=5, max_steps=50),
        lambda: ConstructionSiteEnv(box_observation=True, flat_observation=True),
    ],
    ids=["crowd", "grid"],
)
def test_stable_baselines3_ppo_trains_2k_steps(make):
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_checker import check_env

    torch.set_num_threads(1)
    env = make()
    check_env(env, warn=True)
    model = PPO("MlpPolicy", env, n_steps=512, batch_size=128, n_epochs=2, seed=0, device="cpu", verbose=0)
    model.learn(total_timesteps=2048)
    assert model.num_timesteps >= 2048
    obs, _ = env.reset(seed=1)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(action)


def test_supersuit_wrappers_on_both_envs():
    ss = pytest.importorskip("supersuit")
    grid = construction_site_v0.parallel_env(box_observation=True)
    grid = ss.dtype_v0(grid, np.float32)
    grid = ss.flatten_v0(grid)
    grid = ss.frame_stack_v1(grid, 2)
    obs, _ = grid.reset(seed=0)
    assert obs["robot_0"].ndim == 1 and obs["robot_0"].shape == grid.observation_space("robot_0").shape
    obs, *_ = grid.step({"robot_0": 4})
    assert np.all(np.isfinite(obs["robot_0"]))
    crowd = crowd_nav_v0.parallel_env(obs_mode="flat", num_humans=4)
    crowd = ss.clip_actions_v0(ss.frame_stack_v1(ss.dtype_v0(crowd, np.float32), 2))  # flat obs is unbounded
    obs, _ = crowd.reset(seed=0)
    obs, *_ = crowd.step({"robot_0": np.array([5.0, 0.0], np.float32)})  # clipped to the bounded box
    assert np.all(np.isfinite(obs["robot_0"]))
    vec = ss.pettingzoo_env_to_vec_env_v1(construction_site_v0.parallel_env(box_observation=True))
    vec = ss.concat_vec_envs_v1(vec, 2, num_cpus=0, base_class="gymnasium")
    obs, _ = vec.reset(seed=0)
    assert obs.shape[0] == 2
