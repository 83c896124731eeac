"""API compliance over every grid-world ID of the registry (PettingZoo, Gymnasium, VectorEnv, pickle).

Expected warnings (listed, everything else is an error): PettingZoo's api_test suggests Box/Discrete
observation spaces and numpy observations -- ours is the PettingZoo action-mask dict convention.
"""

from __future__ import annotations

import pickle
import subprocess
import sys
import types

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import (
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    render_test,
    seed_test,
)

from crowdgrid.envs.registry import ENV_SPECS
from crowdgrid.gridworld import construction_site_v0

GRID_IDS = [i for i, s in ENV_SPECS.items() if s.family == "gridworld"]

pytestmark = [
    pytest.mark.filterwarnings("error"),
    pytest.mark.filterwarnings("ignore:Observation space for each agent probably should be:UserWarning"),
    pytest.mark.filterwarnings("ignore:Observation is not a NumPy array:UserWarning"),
]

# The robot starts 6+ steps from the object: max_cycles_test's random actions cannot connect in 4 steps.
FAR_SITE = """
##########
#R.......#
#........#
#........#
#........#
#........#
#........#
#.....B..#
#........#
##########
"""


def kwargs_of(env_id: str) -> dict:
    return dict(ENV_SPECS[env_id].kwargs)


def test_registry_lists_the_three_grid_ids():
    assert sorted(GRID_IDS) == sorted(
        [
            "crowdgrid/ConstructionSite-v0",
            "crowdgrid/ConstructionSiteObstacle-v0",
            "crowdgrid/ConstructionSiteTransport-v0",
        ]
    )


@pytest.mark.parametrize("env_id", GRID_IDS)
def test_parallel_api(env_id):
    parallel_api_test(construction_site_v0.parallel_env(**kwargs_of(env_id)), num_cycles=300)


@pytest.mark.parametrize("env_id", GRID_IDS)
def test_aec_api(env_id):
    api_test(construction_site_v0.env(**kwargs_of(env_id)), num_cycles=300)


@pytest.mark.parametrize("env_id", GRID_IDS)
def test_seeds(env_id):
    parallel_seed_test(lambda: construction_site_v0.parallel_env(**kwargs_of(env_id)), num_cycles=200)
    seed_test(lambda: construction_site_v0.env(**kwargs_of(env_id)), num_cycles=200)


@pytest.mark.parametrize("env_id", GRID_IDS)
def test_max_cycles(env_id):
    kwargs = dict(kwargs_of(env_id), layout=FAR_SITE)
    shim = types.SimpleNamespace(
        parallel_env=lambda **kw: construction_site_v0.parallel_env(**kwargs, **kw),
        env=lambda **kw: construction_site_v0.env(**kwargs, **kw),
    )
    max_cycles_test(shim)


@pytest.mark.parametrize("env_id", GRID_IDS)
def test_render(env_id, capsys):
    render_test(
        lambda render_mode=None: construction_site_v0.env(**kwargs_of(env_id), render_mode=render_mode)
    )
    assert "#" in capsys.readouterr().out  # "human" mode printed the ASCII map


@pytest.mark.parametrize("env_id", GRID_IDS)
def test_gymnasium_check_env(env_id):
    env = gymnasium.make(env_id)
    check_env(env.unwrapped, skip_render_check=False)
    obs, info = env.reset(seed=3)
    assert set(obs) == {"observation", "action_mask"} and obs["action_mask"].dtype == np.int8
    assert isinstance(info["cost"], float)


@pytest.mark.parametrize("env_id", GRID_IDS)
def test_vector_env_spaces_and_infos(env_id):
    env = gymnasium.make_vec(env_id, num_envs=5, vectorization_mode="vector_entry_point")
    assert env.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.NEXT_STEP
    obs, infos = env.reset(seed=7)
    assert obs["observation"].shape == (5, 10, 10, 7) and obs["action_mask"].shape == (5, 5)
    assert env.single_observation_space["observation"].shape == (10, 10, 7)
    assert env.observation_space.contains(obs)
    ended = 0
    for _ in range(120):
        mask = obs["action_mask"]
        actions = np.array([np.flatnonzero(m)[0] if m.any() else 4 for m in mask])
        obs, rewards, term, trunc, infos = env.step(actions)
        assert infos["cost"].shape == (5,) and infos["cost"].dtype == np.float32
        if (term | trunc).any():
            done = term | trunc
            np.testing.assert_array_equal(infos["_episode"], done)
            assert set(infos["episode"]) == {
                "success",
                "steps",
                "collisions",
                "masked_moves",
                "illegal",
                "return",
            }
            assert (infos["episode"]["steps"][done] >= 1).all()
            ended += int(done.sum())
    assert ended > 0


def test_exposed_agents_pass_the_parallel_api():
    env = construction_site_v0.parallel_env(obstacle=True, p_h=0.3, expose_human=True, expose_obstacle=True)
    assert env.possible_agents == ["robot_0", "human_0", "obstacle_0"]
    parallel_api_test(env, num_cycles=200)


@pytest.mark.parametrize("env_id", GRID_IDS)
def test_pickle_round_trip_continues_identically(env_id):
    env = construction_site_v0.parallel_env(**kwargs_of(env_id))
    env.reset(seed=11)
    for _ in range(3):
        env.step({"robot_0": 1})
    clone = pickle.loads(pickle.dumps(env))
    for _ in range(10):
        if not env.agents:
            break
        a = env.step({"robot_0": 3})
        b = clone.step({"robot_0": 3})
        np.testing.assert_array_equal(a[0]["robot_0"]["observation"], b[0]["robot_0"]["observation"])
        assert a[1] == b[1]


def test_pettingzoo_make_and_other_codebase_gymnasium_make():
    code = (
        "import gymnasium, sys;"
        "env = gymnasium.make('crowdgrid.envs:crowdgrid/ConstructionSite-v0');"
        "obs, info = env.reset(seed=0);"
        "assert obs['observation'].shape == (10, 10, 7);"
        "env = gymnasium.make('crowdgrid.gridworld:crowdgrid/ConstructionSiteTransport-v0');"
        "assert 'ray' not in sys.modules and 'torch' not in sys.modules;"
        "print('ok')"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


def test_flat_observation_and_connected_flags():
    env = construction_site_v0.parallel_env(flat_observation=True, connected_flags=True)
    obs, _ = env.reset(seed=0)
    assert obs["robot_0"]["observation"].shape == (10 * 10 * 9,)
    assert env.observation_space("robot_0")["observation"].shape == (900,)
    grid = construction_site_v0.parallel_env(connected_flags=True).reset(seed=0)[0]["robot_0"]["observation"]
    np.testing.assert_array_equal(obs["robot_0"]["observation"], grid.reshape(-1))
    venv = gymnasium.make_vec(
        "crowdgrid/ConstructionSite-v0",
        num_envs=2,
        vectorization_mode="vector_entry_point",
        flat_observation=True,
    )
    vobs, _ = venv.reset(seed=0)
    assert vobs["observation"].shape == (2, 700) and venv.observation_space.contains(vobs)
    genv = gymnasium.make("crowdgrid/ConstructionSite-v0", flat_observation=True)
    check_env(genv.unwrapped)


def test_egocentric_crop_is_centred_on_the_robot_and_walls_outside():
    env = construction_site_v0.parallel_env(egocentric=2)
    obs, _ = env.reset(seed=3)
    crop = obs["robot_0"]["observation"]
    assert crop.shape == (5, 5, 7) and env.observation_space("robot_0").contains(obs["robot_0"])
    assert crop[2, 2, 2] == 1.0  # robot channel at the centre
    full = env.state()
    x, y = env.grid_state.robot[0]
    for j in range(5):
        for i in range(5):
            gx, gy = x - 2 + i, y - 2 + j
            if 0 <= gx < 10 and 0 <= gy < 10:
                np.testing.assert_array_equal(crop[j, i], full[gy, gx])
            else:
                np.testing.assert_array_equal(crop[j, i], [0, 1, 0, 0, 0, 0, 0])
    venv = gymnasium.make_vec(
        "crowdgrid/ConstructionSiteObstacle-v0",
        num_envs=3,
        vectorization_mode="vector_entry_point",
        egocentric=1,
    )
    vobs, _ = venv.reset(seed=0)
    vobs, *_ = venv.step(np.array([4, 4, 4]))
    assert vobs["observation"].shape == (3, 3, 3, 7) and (vobs["observation"][:, 1, 1, 2] == 1).all()
    parallel_api_test(construction_site_v0.parallel_env(egocentric=3, flat_observation=True), num_cycles=50)


def test_config_round_trips_and_deepcopy_gives_look_ahead():
    import copy

    from crowdgrid.gridworld.config import GridConfig

    config = GridConfig(obstacle=True, p_h=0.3, waypoints=[[8, 2], [3, 8]], task="transport")
    assert GridConfig(**config.to_dict()) == config
    assert pickle.loads(pickle.dumps(config)) == config
    env = construction_site_v0.parallel_env(**config.to_dict())
    env.reset(seed=9)
    twin = copy.deepcopy(env)
    for a in (1, 3, 0, 2, 4):
        if not env.agents:
            break
        ra = env.step({"robot_0": a})
        rb = twin.step({"robot_0": a})
        np.testing.assert_array_equal(ra[0]["robot_0"]["observation"], rb[0]["robot_0"]["observation"])
    assert env.grid_state.ints is not twin.grid_state.ints
