"""Invariants over random action sequences (hypothesis): no shared cells, nothing in a wall, masks and
observations match the state, rewards and costs take only their documented values."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from crowdgrid.gridworld import construction_site_v0
from crowdgrid.gridworld.masks import human_mask_bits, obstacle_mask_bits

CONFIGS = [
    {},
    dict(obstacle=True, p_h=0.3, p_o=0.3),
    dict(obstacle=True, p_h=1.0, p_o=1.0),
    dict(task="transport", p_h=0.3),
    dict(task="transport", obstacle=True, p_h=0.3, p_o=0.3),
    dict(obstacle=True, expose_human=True, expose_obstacle=True),
    dict(width=6, height=5, obstacle=True, waypoints=((1, 1), (4, 3)), p_o=0.5),
    dict(
        layout="......\n......\n......\n......", obstacle=True, waypoints=((0, 0), (5, 3)), p_h=0.3, p_o=0.3
    ),
    dict(layout="#########\n#...#...#\n#.#...#.#\n#...#...#\n#########", task="transport", p_h=0.5),
]
ALLOWED_REWARDS = (-0.01, -0.06, 0.99, 0.94)  # step, illegal, connect or goal, goal on a masked hold


def check_state(env, ref_mask, cells, obs) -> None:
    c = cells(env)
    walls = env.grid_state.site.walls
    movers = [c["robot"], c["human"], c["object"]] + ([c["obstacle"]] if "obstacle" in c else [])
    assert len(set(movers)) == len(movers), c
    for x, y in [*movers, c["goal"]]:
        assert 0 <= x < walls.shape[1] and 0 <= y < walls.shape[0] and walls[y, x] == 0, c
    np.testing.assert_array_equal(obs["robot_0"]["action_mask"], ref_mask(env))
    grid = obs["robot_0"]["observation"]
    assert np.isfinite(grid).all() and set(np.unique(grid)) <= {0.0, 1.0}
    for channel, name in ((2, "robot"), (3, "human"), (5, "object"), (6, "goal")):
        ys, xs = np.nonzero(grid[:, :, channel])
        assert list(zip(xs.tolist(), ys.tolist())) == [c[name]]
    assert (grid[:, :, 4].sum() == 1) == ("obstacle" in c)
    np.testing.assert_array_equal(grid[:, :, 1], walls)
    if "human_0" in obs:
        bits = human_mask_bits(env.grid_state.ints, 0, walls)
        np.testing.assert_array_equal(obs["human_0"]["action_mask"], [(bits >> a) & 1 for a in range(5)])
    if "obstacle_0" in obs:
        bits = obstacle_mask_bits(env.grid_state.ints, 0, walls)
        np.testing.assert_array_equal(obs["obstacle_0"]["action_mask"], [(bits >> a) & 1 for a in range(5)])


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    config_index=st.integers(0, len(CONFIGS) - 1),
    seed=st.integers(0, 2**31 - 1),
    actions=st.lists(
        st.tuples(st.integers(0, 4), st.integers(0, 4), st.integers(0, 4)), min_size=1, max_size=80
    ),
)
def test_invariants_hold_every_step(config_index, seed, actions, ref_mask, cells):
    env = construction_site_v0.parallel_env(**CONFIGS[config_index])
    obs, _ = env.reset(seed=seed)
    check_state(env, ref_mask, cells, obs)
    ret = 0.0
    for robot, human, obstacle in actions:
        if not env.agents:
            obs, _ = env.reset()
            ret = 0.0
            check_state(env, ref_mask, cells, obs)
            continue
        act = {"robot_0": robot, "human_0": human, "obstacle_0": obstacle}
        obs, rewards, terms, truncs, infos = env.step({a: act[a] for a in env.agents})
        info = infos["robot_0"]
        r = rewards["robot_0"]
        ret += r
        assert any(abs(r - v) < 1e-9 for v in ALLOWED_REWARDS), r
        assert info["cost"] == (1.0 if info["collision"] else 0.0)
        assert not (info["collision"] and info["masked_move"])
        if terms["robot_0"] or truncs["robot_0"]:
            ep = info["episode"]
            assert abs(ep["return"] - ret) < 1e-9
            assert ep["illegal"] == ep["collisions"] + ep["masked_moves"]
            assert ep["success"] == terms["robot_0"]
            if CONFIGS[config_index].get("task") == "transport" and ep["success"]:
                c = cells(env)
                assert c["object"] == c["goal"]
                continue  # the object is on the goal: the only state where two items share a cell
        check_state(env, ref_mask, cells, obs)
