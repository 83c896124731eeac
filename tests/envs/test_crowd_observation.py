"""Observation layout (CrowdNav++'s keys): sorting, padding, masks, CV predictions, flat vs dict,
docstring."""

from __future__ import annotations

import re

import numpy as np
import pytest
from crowd_helpers import make_core

from crowdgrid.envs import crowd_nav_v0, sim
from crowdgrid.envs.config import CrowdConfig
from crowdgrid.envs.env import CrowdNavParallelEnv
from crowdgrid.envs.observation import (
    OBS_KEYS,
    dict_space,
    flat_observation,
    flat_space,
    flatten_obs,
    obs_shapes,
    unflatten_obs,
)


def _scene(humans, **fields):
    """Robot at the origin (goal (5, 0)); humans (API-driven, so they stay put) at ``humans``."""
    n = len(humans)
    state, rngs, urng, _ = make_core(num_humans=n, num_human_agents=n, goal_change_interval=0.0, **fields)
    state.position[0, n] = (0.0, 0.0)
    state.goal[0, n] = (5.0, 0.0)
    state.velocity[0] = 0.0
    state.position[0, :n] = humans
    state.goal[0, :n] = (-20.0, -20.0)
    state.radius[0, :n] = 0.3
    sim.refresh(state, urng)
    return state, rngs, urng


def test_sorting_padding_and_masks():
    humans = [(3.0, 0.0), (0.0, -1.0), (9.0, 0.0), (0.0, 1.0), (-2.0, 0.0)]  # (9, 0) is out of range
    state, _, _ = _scene(humans, max_observed_humans=6)
    obs = unflatten_obs(flat_observation(state)[0], state.config)
    se = obs["spatial_edges"]
    # ascending centre distance, the tie at 1 m broken by slot (slot 1 before slot 3)
    np.testing.assert_allclose(se[:4, :2], [(0.0, -1.0), (0.0, 1.0), (-2.0, 0.0), (3.0, 0.0)])
    assert np.all(se[4:] == 15.0)
    np.testing.assert_array_equal(obs["visible_masks"], [1, 1, 1, 1, 0, 0])
    assert obs["detected_human_num"][0] == 4
    assert np.all(obs["conformity_scores"][4:] == 0.0)
    np.testing.assert_allclose(obs["robot_node"][0], [0, 0, 0.3, 5, 0, 1.0, np.pi / 2], rtol=1e-6)


def test_visibility_is_edge_to_edge():
    # centre distance 5.6 = 5 + 0.3 + 0.3: visible (≤); 5.61 is not
    state, _, _ = _scene([(5.6, 0.0), (0.0, 5.61)])
    assert state.visible[0].tolist() == [True, False]


def test_cv_predictions_and_rows_cap():
    state, rngs, urng = _scene([(2.0, 0.0), (0.0, 3.0)], max_observed_humans=1)
    v = np.array([[[0.4, 0.0], [0.0, -0.2]]])
    sim.step(state, np.zeros((1, 2)), rngs, human_actions=v, uncertainty_rng=urng)
    obs = unflatten_obs(flat_observation(state)[0], state.config)
    assert obs["spatial_edges"].shape == (1, 12)
    assert obs["detected_human_num"][0] == 1  # 2 visible, capped to N_o = 1 row
    p = np.array([2.1, 0.0])
    expect = np.concatenate([p] + [p + k * 0.25 * v[0, 0] for k in range(1, 6)])
    np.testing.assert_allclose(obs["spatial_edges"][0], expect, atol=1e-6)
    r = obs["conformity_scores"][0]
    assert np.all((r >= 0) & (r <= 1))


def test_predictor_none_has_no_prediction_slots():
    cfg = CrowdConfig(predictor="none")
    assert obs_shapes(cfg)["spatial_edges"] == (20, 2) and obs_shapes(cfg)["conformity_scores"] == (20, 0)
    assert cfg.flat_size == 10 + 20 * 3
    env = crowd_nav_v0.parallel_env(predictor="none")
    obs, _ = env.reset(seed=1)
    assert env.observation_space("robot_0").contains(obs["robot_0"])


def test_zero_visible_humans():
    state, _, _ = _scene([(20.0, 0.0)])
    flat = flat_observation(state)[0]
    obs = unflatten_obs(flat, state.config)
    assert obs["detected_human_num"][0] == 0 and not obs["visible_masks"].any()
    assert np.all(obs["spatial_edges"] == 15.0) and np.isfinite(flat).all()


def test_flat_and_dict_agree():
    e_dict = crowd_nav_v0.parallel_env()
    e_flat = crowd_nav_v0.parallel_env(obs_mode="flat")
    od, _ = e_dict.reset(seed=11)
    of, _ = e_flat.reset(seed=11)
    rng = np.random.default_rng(0)
    for _ in range(30):
        assert of["robot_0"].shape == (370,)
        np.testing.assert_array_equal(flatten_obs(od["robot_0"]), of["robot_0"])
        back = unflatten_obs(of["robot_0"])
        for k in OBS_KEYS:
            np.testing.assert_array_equal(back[k], od["robot_0"][k])
        a = {"robot_0": rng.uniform(-1, 1, 2).astype(np.float32)}
        od, _, term, trunc, _ = e_dict.step(a)
        of, *_ = e_flat.step(a)
        if term["robot_0"] or trunc["robot_0"]:
            od, _ = e_dict.reset()
            of, _ = e_flat.reset()
    assert flat_space(CrowdConfig()).shape == (370,)


def test_flat_layout_is_not_alphabetical():
    cfg = CrowdConfig()
    obs = {k: np.full(s, i, np.float32) for i, (k, s) in enumerate(obs_shapes(cfg).items())}
    flat = flatten_obs(obs)
    assert flat[:7].tolist() == [0] * 7 and flat[7:9].tolist() == [1, 1] and flat[-1] == 5


def _docstring_table():
    doc = CrowdNavParallelEnv.__doc__
    section = doc.split("## Observation space")[1].split("## Action space")[0]
    rows = {}
    for line in section.splitlines():
        m = re.match(r"\s*\| `(robot_node|temporal_edges|spatial_edges|conformity_scores|visible_masks|"
                     r"detected_human_num)` \| (\(.+?\)) \|", line)  # fmt: skip
        if m:
            rows[m.group(1)] = m.group(2)
    return section, rows


@pytest.mark.parametrize("predictor", ["cv", "none"])
def test_docstring_states_the_spaces(predictor):
    cfg = CrowdConfig(predictor=predictor)
    section, rows = _docstring_table()
    assert list(rows) == list(OBS_KEYS)  # same keys, same (flat) order
    space = dict_space(cfg)
    K, No = cfg.obs_steps, cfg.max_observed_humans
    for key, text in rows.items():
        shape = eval(text.replace("N_o", str(No)).replace("K", str(K)).replace("2(", "2*("))  # noqa: S307
        shape = shape if isinstance(shape, tuple) else (shape,)
        assert space[key].shape == shape, key
        assert space[key].dtype == np.float32
    assert "370" in section and "15.0" in section
    if K:
        assert space["conformity_scores"].low.min() == 0.0 and space["conformity_scores"].high.max() == 1.0
    assert space["detected_human_num"].high[0] == No
