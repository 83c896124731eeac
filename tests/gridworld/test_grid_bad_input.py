"""Bad input raises ValueError naming the field, agent or value."""

from __future__ import annotations

import numpy as np
import pytest

from crowdgrid.gridworld import construction_site_v0
from crowdgrid.gridworld.single_agent import ConstructionSiteEnv
from crowdgrid.gridworld.vector import ConstructionSiteVectorEnv


@pytest.fixture(scope="module")
def env():
    e = construction_site_v0.parallel_env()
    e.reset(seed=0)
    return e


@pytest.mark.parametrize("action", [5, -1, 2.5, "left", None, True, np.array([1, 2]), np.float32(1.0)])
def test_bad_actions_name_the_agent_and_value(env, action):
    env.reset(seed=0)
    with pytest.raises(ValueError, match="robot_0") as err:
        env.step({"robot_0": action})
    assert repr(action)[:3] in str(err.value) or str(action)[:3] in str(err.value)


def test_numpy_and_size_one_array_actions_are_accepted(env):
    env.reset(seed=0)
    env.step({"robot_0": np.int64(1)})
    env.step({"robot_0": np.array([1], dtype=np.int32)})


def test_unknown_agent_is_named(env):
    env.reset(seed=0)
    with pytest.raises(ValueError, match="human_9"):
        env.step({"robot_0": 1, "human_9": 0})
    with pytest.raises(ValueError, match="human_0"):  # not exposed by default
        env.step({"robot_0": 1, "human_0": 0})
    with pytest.raises(ValueError, match="nobody"):
        env.observation_space("nobody")
    with pytest.raises(ValueError, match="nobody"):
        env.action_space("nobody")


def test_missing_robot_action_and_non_dict(env):
    env.reset(seed=0)
    with pytest.raises(ValueError, match="robot_0"):
        env.step({})
    with pytest.raises(ValueError, match="dict"):
        env.step([1])


@pytest.mark.parametrize(
    ("config", "needle"),
    [
        (dict(p_h=1.5), "p_h"),
        (dict(p_h=-0.1), "p_h"),
        (dict(p_o=2.0), "p_o"),
        (dict(p_o=float("nan")), "p_o"),
        (dict(p_h="0.3"), "p_h"),
        (dict(obstacle=True, waypoints=((0, 0), (5, 2))), "waypoints"),
        (dict(obstacle=True, waypoints=((20, 3),)), "waypoints"),
        (dict(obstacle=True, waypoints=((1.5, 2),)), "waypoints"),
        (dict(obstacle=True, waypoints=()), "waypoints"),
        # waypoints are checked without the obstacle too
        (dict(waypoints=((0, 0),)), "waypoints: \\(0, 0\\) is a wall cell"),
        (dict(waypoints=((20, 3),)), "waypoints: \\(20, 3\\) is outside"),
        (dict(waypoints=((1.5, 2),)), "waypoints"),
        (dict(width=2), "too small"),
        (dict(width=3, height=3), "too small"),
        (dict(width=4, height=4, obstacle=True, waypoints=((1, 1),)), "too small"),
        (dict(max_steps=0), "max_steps"),
        (dict(expose_obstacle=True), "expose_obstacle"),
        (dict(max_steps=2.5), "max_steps"),
        (dict(task="carry"), "task"),
        (dict(render_mode="pygame"), "render_mode"),
        (dict(speed=3), "speed"),
        (dict(max_cycles=5, max_steps=6), "max_cycles"),
        (dict(layout="#####\n#R.#\n#####"), "row 1"),
        (dict(layout="#####\n#RX.#\n#####"), "'X'"),
        (dict(layout="######\n#RR..#\n######"), "robot"),
    ],
)
def test_bad_config_names_the_field(config, needle):
    with pytest.raises(ValueError, match=needle):
        construction_site_v0.parallel_env(**config)


def test_waypoints_without_the_obstacle_are_checked_but_the_default_route_is_not():
    env = construction_site_v0.parallel_env(waypoints=[(2, 2), (3, 3)])  # valid, unused without the obstacle
    env.reset(seed=0)
    assert env.possible_agents == ["robot_0"]
    small = construction_site_v0.parallel_env(width=5, height=5)  # default route lies outside: not checked
    small.reset(seed=0)
    with pytest.raises(ValueError, match="waypoints"):
        construction_site_v0.parallel_env(width=5, height=5, waypoints=[(2, 2), (8, 2)])


def test_unreachable_object_is_rejected(sites):
    with pytest.raises(ValueError, match=r"object at \(5, 2\) is unreachable"):
        construction_site_v0.parallel_env(layout=sites["unreachable"])


def test_single_agent_and_vector_bad_actions():
    env = ConstructionSiteEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="robot_0"):
        env.step(7)
    venv = ConstructionSiteVectorEnv(3)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.array([1, 2]))
    with pytest.raises(ValueError, match=r"sub-env\(s\) \[1\]"):
        venv.step(np.array([1, 9, 2]))
    with pytest.raises(ValueError, match="int array"):
        venv.step(np.array([1.0, 2.0, 3.0]))
    with pytest.raises(ValueError, match="num_envs"):
        ConstructionSiteVectorEnv(0)
    with pytest.raises(ValueError, match="expose_human"):
        ConstructionSiteEnv(expose_human=True)


def test_vector_strict_masks_names_sub_envs():
    venv = ConstructionSiteVectorEnv(4, strict_masks=True)
    obs, _ = venv.reset(seed=1)
    bad = np.array([np.flatnonzero(m == 0)[0] for m in obs["action_mask"]])  # every sub-env has a masked one
    with pytest.raises(ValueError, match="strict_masks"):
        venv.step(bad)


def test_step_after_episode_end_raises():
    env = construction_site_v0.parallel_env(max_steps=1)
    env.reset(seed=0)
    env.step({"robot_0": 4})
    with pytest.raises(ValueError, match="reset"):
        env.step({"robot_0": 4})
