"""CrowdConfig: presets, validation naming the field, round trip (the scenario settings and the presets)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from crowdgrid.envs import crowd_nav_v0
from crowdgrid.envs.config import SCENARIOS, CrowdConfig


def test_defaults_are_the_paper_setting():
    c = CrowdConfig()
    assert (c.num_humans, c.dt, c.max_steps, c.robot_radius, c.robot_v_pref, c.sensor_range) == (
        20, 0.25, 200, 0.3, 1.0, 5.0
    )  # fmt: skip
    assert c.human_model == "orca" and not c.robot_visible and c.human_pref_speed_cap == 1.0
    assert math.isclose(c.circle_radius, 6 * math.sqrt(2))
    assert (c.predictor, c.uncertainty, c.predict_steps, c.max_observed_humans) == ("cv", "dtaci", 5, 20)
    assert (c.cost_comfort, c.cost_factor, c.cost_predicted_steps) == (0.25, 10.0, 2)
    assert c.flat_size == 370 and c.goal_change_period == 20


def test_presets():
    assert CrowdConfig.preset("rushing").num_rushing == 4
    assert CrowdConfig.preset("social_force").human_model == "sf"
    assert CrowdConfig.preset("groups").groups
    assert CrowdConfig.preset("square").layout == "square"
    dense = CrowdConfig.preset("dense", density=0.8)
    assert dense.num_humans == round(64 * 0.8) and dense.robot_visible and dense.safety_space == 0.05
    assert dense.human_radius_min == dense.human_radius_max == 0.3
    assert set(SCENARIOS) == {"default", "rushing", "social_force", "groups", "square", "dense"}
    for s in SCENARIOS:
        assert CrowdConfig.preset(s).scenario == s


def test_every_field_is_documented_with_a_docstring():
    import inspect

    src = inspect.getsource(CrowdConfig)
    for f in dataclasses.fields(CrowdConfig):
        i = src.index(f"    {f.name}:")
        assert '"""' in src[i : src.index("\n", src.index("\n", i) + 1) + 1], f.name


def test_round_trip_and_frozen():
    c = CrowdConfig.preset("groups", num_humans=12)
    assert CrowdConfig(**c.to_dict()) == c
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.dt = 0.1  # type: ignore[misc]


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"robot_radius": -0.1}, "robot_radius"),
        ({"human_radius_min": -0.3}, "human_radius_min"),
        ({"num_humans": -1}, "num_humans"),
        ({"dt": 0.0}, "dt"),
        ({"dt": -0.25}, "dt"),
        ({"max_steps": 0}, "max_steps"),
        ({"human_model": "rvo"}, "human_model"),
        ({"collaboration": 0.0}, "collaboration"),
        ({"num_humans": 2.5}, "num_humans"),
        ({"sensor_range": float("nan")}, "sensor_range"),
        ({"human_radius_max": 0.1}, "human_radius_max"),
        ({"cost_predicted_steps": 6}, "cost_predicted_steps"),
        ({"arena_half_width": 1.0}, "robot_min_start_goal"),  # 8 m apart in a 2 m square
        ({"robot_min_start_goal": 12.5}, "robot_min_start_goal"),
        ({"num_humans": 42}, "num_humans"),  # too dense to place on the circle (the fuzz's case)
        ({"num_humans": 25, "circle_radius": 5.0}, "num_humans"),
    ],
)
def test_invalid_config_names_the_field(overrides, field):
    with pytest.raises(ValueError, match=rf"\b{field}\b"):
        CrowdConfig(**overrides)


def test_start_goal_distance_up_to_the_arena_side_resets():
    env = crowd_nav_v0.parallel_env(robot_min_start_goal=12.0)  # = 2 * arena_half_width: accepted
    obs, _ = env.reset(seed=0)
    start, goal = env.core_state.position[0, -1], env.core_state.goal[0, -1]
    assert float(np.hypot(*(start - goal))) >= 12.0 - 1e-9


def test_the_most_humans_the_circle_accepts_place_on_every_reset():
    with pytest.raises(ValueError, match="at most 34 "):
        CrowdConfig(num_humans=35)
    env = crowd_nav_v0.parallel_env(num_humans=34)
    for seed in range(100):  # each reset places all 34 or raises
        env.reset(seed=seed)


def test_density_too_high_names_density():
    with pytest.raises(ValueError, match="density"):
        CrowdConfig.preset("dense", density=1.5)
    with pytest.raises(ValueError, match="density"):
        CrowdConfig.preset("dense", density=-0.1)
    with pytest.raises(ValueError, match="density"):  # the area bound of the config
        CrowdConfig.preset("dense", density=1.0, human_radius_min=0.45, human_radius_max=0.45)
    # Within the area bound but beyond what rejection sampling places: rejected at reset, naming density.
    big = CrowdConfig.preset("dense", density=1.0, human_radius_min=0.37, human_radius_max=0.37)
    env = crowd_nav_v0.parallel_env(config=big)
    with pytest.raises(ValueError, match="density"):
        env.reset(seed=0)


def test_unknown_keyword_and_scenario():
    with pytest.raises(ValueError, match="unknown CrowdConfig field"):
        crowd_nav_v0.parallel_env(n_humans=3)
    with pytest.raises(ValueError, match="scenario"):
        crowd_nav_v0.parallel_env(scenario="crowded")


def test_max_cycles_alias():
    env = crowd_nav_v0.parallel_env(max_cycles=7)
    assert env.config.max_steps == 7
