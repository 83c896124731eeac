"""RLlib registration from the one registry, the env each env_config selects, and the two wrapper fixes."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from crowdgrid.envs.registry import ENV_SPECS

GRID = "crowdgrid/ConstructionSite-v0"


def test_register_rllib_registers_every_id():
    from ray.tune.registry import ENV_CREATOR, _global_registry

    from crowdgrid.policies.registration import register_rllib

    ids = register_rllib()
    assert ids == list(ENV_SPECS)
    assert all(_global_registry.contains(ENV_CREATOR, i) for i in ids)
    with pytest.raises(ValueError, match="unknown env id"):
        register_rllib(["crowdgrid/Nope-v0"])


def test_make_env_paths_for_the_grid_world():
    from crowdgrid.policies.registration import make_env
    from crowdgrid.policies.wrappers import CrowdgridParallelEnv

    single = make_env(GRID, {"p_h": 0.0})
    assert isinstance(single, gym.Env)
    vec = make_env(GRID, {"num_envs": 3})
    assert isinstance(vec, gym.vector.VectorEnv) and vec.num_envs == 3
    assert vec.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    obs, infos = vec.reset(seed=0)
    assert obs["action_mask"].dtype == np.int8 and infos["cost"].shape == (3,)
    multi = make_env(GRID, {"multi_agent": True, "expose_human": True})
    assert isinstance(multi, CrowdgridParallelEnv)
    assert set(multi.possible_agents) == {"robot_0", "human_0"}
    with pytest.raises(ValueError, match="num_envs"):
        make_env(GRID, {"num_envs": 0})


def test_wrappers_render_without_arguments_and_keep_reset_infos():
    from pettingzoo.utils.conversions import parallel_to_aec

    from crowdgrid.gridworld import construction_site_v0
    from crowdgrid.policies.wrappers import CrowdgridAECEnv, CrowdgridParallelEnv

    par = CrowdgridParallelEnv(construction_site_v0.parallel_env(render_mode="rgb_array"))
    par.reset(seed=0)
    frame = par.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3
    aec = CrowdgridAECEnv(parallel_to_aec(construction_site_v0.parallel_env(render_mode="rgb_array")))
    obs, infos = aec.reset(seed=0)
    assert set(infos) == set(obs) and "cost" in infos["robot_0"]
    assert aec.render().dtype == np.uint8
