"""Social-force humans and static obstacles: the per-polygon repulsion and its effect in the crowd env."""

from __future__ import annotations

import math

import numpy as np
import pytest
from gymnasium.utils import seeding

import crowdgrid.agents.social_force as sf
from crowdgrid.agents.social_force import HM_R, HM_U0, obstacle_acceleration, social_force_step
from crowdgrid.envs import sim
from crowdgrid.envs.env import make_config
from crowdgrid.envs.scenarios import OBSTACLE_LAYOUTS, obstacle_arrays, obstacle_distance

SQUARE = (((-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)),)  # CCW, side 2 m around the origin


def _square_arrays():
    cfg = make_config(None, obstacles=SQUARE)
    return obstacle_arrays(cfg)


@pytest.mark.parametrize(
    "point, direction, distance",
    [
        ((0.0, 2.0), (0.0, 1.0), 1.0),  # above the top edge
        ((3.0, 0.0), (1.0, 0.0), 2.0),  # right of the right edge
        ((2.0, 2.0), (math.sqrt(0.5), math.sqrt(0.5)), math.sqrt(2.0)),  # off the vertex (1, 1)
        ((0.0, 0.5), (0.0, 1.0), -0.5),  # inside: pushed out through the nearest (top) edge
        ((0.0, 1.0), (0.0, 1.0), 0.0),  # on the boundary: the edge's outward normal
        ((-1.0, 0.2), (-1.0, 0.0), 0.0),
    ],
)
def test_obstacle_force_direction_and_magnitude(point, direction, distance):
    edges, starts = _square_arrays()
    pos = np.array([[point]])
    r = 0.3
    for model, want in (
        ("sf", 2.0 * math.exp((r - distance) / 1.0)),
        ("sf_hm", HM_U0 / HM_R * math.exp(-distance / HM_R)),
    ):
        f = obstacle_acceleration(pos, np.full((1, 1), r), np.ones((1, 1), bool), edges, starts, model=model)
        assert np.all(np.isfinite(f))
        np.testing.assert_allclose(f[0, 0], want * np.asarray(direction), rtol=1e-12, atol=1e-12)


def test_obstacle_force_skips_rows_and_sums_polygons():
    cfg = make_config(None, obstacles=OBSTACLE_LAYOUTS["pillars"])
    edges, starts = obstacle_arrays(cfg)
    pos = np.array([[[0.0, 0.0], [5.0, 5.0]]])
    compute = np.array([[True, False]])
    f = obstacle_acceleration(pos, np.full((1, 2), 0.3), compute, edges, starts)
    assert np.all(f[0, 1] == 0.0) and np.linalg.norm(f[0, 0]) > 0
    single = [
        obstacle_acceleration(pos[:, :1], np.full((1, 1), 0.3), np.ones((1, 1), bool), edges[a:b], [0, b - a])
        for a, b in zip(starts[:-1], starts[1:])
    ]
    np.testing.assert_allclose(f[0, 0], np.sum(single, axis=0)[0, 0], rtol=1e-12)
    with pytest.raises(ValueError, match="obstacle_starts"):
        obstacle_acceleration(pos, np.full((1, 2), 0.3), compute, edges, starts[:-1])


@pytest.mark.parametrize("model", ["sf", "sf_hm"])
def test_no_obstacles_leaves_the_step_unchanged(model):
    rng = np.random.default_rng(0)
    flags = np.ones((2, 6), bool)
    args = (rng.uniform(-4, 4, (2, 6, 2)), rng.uniform(-1, 1, (2, 6, 2)), np.full((2, 6), 0.3),
            rng.uniform(-4, 4, (2, 6, 2)), np.ones((2, 6)), flags, flags)  # fmt: skip
    plain = social_force_step(*args, model=model)
    empty = social_force_step(*args, model=model, obstacle_edges=np.zeros((0, 4)), obstacle_starts=[0])
    np.testing.assert_array_equal(plain, empty)
    edges, starts = _square_arrays()
    pushed = social_force_step(*args, model=model, obstacle_edges=edges, obstacle_starts=starts)
    assert not np.array_equal(plain, pushed) and np.all(np.isfinite(pushed))


def _overlap_rate(human_model: str, B: int = 8, steps: int = 300) -> float:
    """Share of human-steps whose disc overlaps a pillar (SF humans crossing the pillars layout)."""
    cfg = make_config(None, scenario="social_force", human_model=human_model,
                      obstacles=OBSTACLE_LAYOUTS["pillars"])  # fmt: skip
    state = sim.make_state(cfg, B)
    rngs = [seeding.np_random(i)[0] for i in range(B)]
    urng = np.random.default_rng(0)
    sim.reset(state, rngs, uncertainty_rng=urng)
    edges, starts = obstacle_arrays(cfg)
    done = np.zeros(B, bool)
    overlaps = total = 0
    for t in range(steps):
        res = sim.step(state, np.zeros((B, 2)), rngs, reset_envs=done, uncertainty_rng=urng)
        done = res.terminated | res.truncated
        assert np.isfinite(state.position).all() and np.isfinite(state.velocity).all()
        if t % 3:
            continue
        for b in range(B):
            for h in range(cfg.num_humans):
                d = obstacle_distance(state.position[b, h, 0], state.position[b, h, 1], edges, starts)
                overlaps += d < state.radius[b, h]
                total += 1
    return overlaps / total


@pytest.mark.parametrize("human_model", ["sf", "sf_hm"])
def test_sf_humans_mostly_keep_off_the_pillars(monkeypatch, human_model):
    # Social force is soft (no hard constraint as ORCA's obstacle lines): measured 0.25 % (sf) and 0.06 %
    # (sf_hm) of human-steps overlap a pillar with the repulsion, 5.2 % / 8.6 % without it (16 envs x 400
    # steps). Bounds: below 1 %, and at least 5x fewer than without the force.
    with_force = _overlap_rate(human_model)
    monkeypatch.setattr(sf, "obstacle_acceleration", lambda position, *a, **k: np.zeros(np.shape(position)))
    without = _overlap_rate(human_model)
    assert with_force < 0.01
    assert with_force * 5 < without
