"""Scenario samplers (circle and square crossing, dense, groups, rushing): spawn rules, respawn, goal
changes, Numba ports vs Python."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from crowd_helpers import make_core

from crowdgrid.envs import scenarios as sc
from crowdgrid.envs import sim


def _pairwise(a, b):
    return np.linalg.norm(a[:, None] - b[None], axis=-1)


@pytest.mark.parametrize("seed", range(5))
def test_circle_spawn_rule(seed):
    state, *_ = make_core(1, seed=seed)
    p, g, r = state.position[0], state.goal[0], state.radius[0]
    rob = p[-1]
    assert np.all(np.abs(rob) <= 6) and np.linalg.norm(rob - g[-1]) >= 8
    for h in range(20):
        others = [j for j in range(21) if j != h]
        # each human's start keeps r_h + r_j + 0.25 from the agents placed before it (robot first)
        before = [j for j in others if j < h or j == 20]
        md = r[h] + r[before] + 0.25
        assert np.all(np.linalg.norm(p[before] - p[h], axis=1) >= md - 1e-12)
        assert np.all(np.linalg.norm(g[before] - p[h], axis=1) >= md - 1e-12)
        np.testing.assert_allclose(g[h], -p[h])
        assert 6 * np.sqrt(2) - 1.5 < np.linalg.norm(p[h]) < 6 * np.sqrt(2) + 1.5
    assert np.all((r[:20] >= 0.3) & (r[:20] <= 0.5))
    assert np.all((state.v_pref[0, :20] >= 0.5) & (state.v_pref[0, :20] <= 1.5))
    assert np.all((state.neighbor_dist[0, :20] >= 5) & (state.neighbor_dist[0, :20] <= 10))
    assert len(set(state.neighbor_dist[0, :20].tolist())) == 20  # per-human draw (quirk 3 fixed)


def test_faithful_start_noise_is_positive():
    shifts = []
    for seed in range(10):
        state, *_ = make_core(1, seed=seed, faithful=True)
        p = state.human_position[0]
        shifts.append(p - 6 * np.sqrt(2) * p / np.linalg.norm(p, axis=1, keepdims=True))
    s = np.concatenate(shifts)
    assert s.mean(axis=0).min() > 0.5  # U(0, 2)^2 noise: mean shift ≈ (1, 1)


def test_square_spawn():
    state, *_ = make_core(1, seed=3, scenario="square")
    p, g = state.human_position[0], state.human_goal[0]
    assert np.all(np.abs(p) <= 5) and np.all(np.abs(g) <= 5)
    assert np.all(np.sign(p[:, 0]) != np.sign(g[:, 0]))


@pytest.mark.parametrize("density", [0.2, 0.5, 1.0])
def test_dense_spawn(density):
    state, *_ = make_core(1, seed=1, scenario="dense", density=density)
    N = round(64 * density)
    assert state.num_humans == N
    p, r = state.human_position[0], state.human_radius[0]
    assert np.all(np.abs(p) <= 4 - 0.3 + 1e-12)
    d = _pairwise(p, p) - r[:, None] - r[None]
    np.fill_diagonal(d, np.inf)
    assert d.min() >= 0.05 - 1e-12
    np.testing.assert_allclose(state.robot_position[0], (-3, 0))
    np.testing.assert_allclose(state.robot_goal[0], (3, 0))
    for end in (state.robot_position[0], state.robot_goal[0]):
        assert np.all(np.linalg.norm(p - end, axis=1) >= r + 0.3 + 0.25 - 1e-12)


def test_dense_humans_get_new_waypoints_without_teleport():
    state, rngs, urng, _ = make_core(1, seed=2, scenario="dense", density=0.3)
    state.goal[0, 0] = state.position[0, 0]
    before = state.position[0, 0].copy()
    res = sim.step(state, np.zeros((1, 2)), rngs, uncertainty_rng=urng)
    assert not res.respawned.any()
    assert np.linalg.norm(state.position[0, 0] - before) < 0.5  # moved by ≤ v·dt, not teleported
    assert not np.allclose(state.goal[0, 0], state.position[0, 0])


def test_rushing_slots_survive_respawn():
    state, rngs, urng, _ = make_core(1, seed=4, scenario="rushing")
    assert state.rushing[0, :4].all() and not state.rushing[0, 4:].any()
    assert np.all(state.v_pref[0, :4] == 2.0) and np.all(state.max_speed[0, :4] == 2.0)
    state.goal[0, :6] = state.position[0, :6]
    res = sim.step(state, np.zeros((1, 2)), rngs, uncertainty_rng=urng)
    assert res.respawned[0, :6].all()
    assert np.all(state.v_pref[0, :4] == 2.0) and np.all(state.v_pref[0, 4:6] <= 1.5)


def test_groups_spawn_in_formation():
    state, *_ = make_core(1, seed=5, scenario="groups")
    g = state.group[0, :-1]
    assert g.min() == 0 and (g >= 0).all()
    for gid in range(g.max() + 1):
        m = np.flatnonzero(g == gid)
        assert 2 <= len(m) <= 4 and np.all(np.diff(m) == 1)  # contiguous slots
        goal = state.goal[0, m]
        assert np.allclose(goal, goal[0])  # shared goal
        c = state.position[0, m].mean(axis=0)
        np.testing.assert_allclose(goal[0], -c, atol=1e-9)
        r = state.radius[0, m]
        gaps = np.linalg.norm(np.diff(state.position[0, m], axis=0), axis=1) - r[:-1] - r[1:]
        np.testing.assert_allclose(gaps, 0.1, atol=1e-9)
        assert np.allclose(state.max_speed[0, m], 1.3 * min(1.0, state.v_pref[0, m].min()))


def _reference_circle_start(state, b, h, rng, placed):
    """Plain numpy statement of the circle-crossing spawn rule: the Numba port's reference."""
    cfg = state.config
    others = np.flatnonzero(placed & (np.arange(placed.size) != h))
    md = state.radius[b, h] + state.radius[b, others] + cfg.spawn_clearance
    lo = 0.0 if cfg.faithful else -1.0
    ok = False
    for _ in range(2000):
        theta = rng.uniform(0.0, 2.0 * np.pi)
        start = cfg.circle_radius * np.array([np.cos(theta), np.sin(theta)]) + rng.uniform(lo, lo + 2.0, 2)
        d_pos = np.linalg.norm(state.position[b, others] - start, axis=1)
        d_goal = np.linalg.norm(state.goal[b, others] - start, axis=1)
        if np.all(d_pos >= md) and np.all(d_goal >= md):
            ok = True
            break
    state.position[b, h] = start
    state.goal[b, h] = -start
    return ok


def _reference_attributes(state, b, h, rng):
    """Plain numpy statement of the attribute draws of a new human: the reference of ``sc._new_human``."""
    cfg = state.config
    state.radius[b, h] = rng.uniform(cfg.human_radius_min, cfg.human_radius_max)
    state.v_pref[b, h] = rng.uniform(cfg.human_v_pref_min, cfg.human_v_pref_max)
    state.neighbor_dist[b, h] = rng.uniform(cfg.neighbor_dist_min, cfg.neighbor_dist_max)
    if state.rushing[b, h]:
        state.v_pref[b, h] = cfg.rushing_speed
    state.max_speed[b, h] = state.v_pref[b, h]
    state.velocity[b, h] = 0.0


def _python_circle_respawn(state, b, h, rng):
    _reference_attributes(state, b, h, rng)
    _reference_circle_start(state, b, h, rng, np.ones(state.num_humans + 1, bool))


def test_numba_circle_samplers_match_the_python_reference():
    state, *_ = make_core(1, seed=0)
    state.goal[0, [2, 5]] = state.position[0, [2, 5]]
    a, b = copy.deepcopy(state), copy.deepcopy(state)
    r1, r2 = np.random.default_rng(7), np.random.default_rng(7)
    mask = sc.respawn(a, 0, r1)
    for h in (2, 5):
        _python_circle_respawn(b, 0, h, r2)
    assert mask.nonzero()[0].tolist() == [2, 5]
    for f in ("position", "goal", "radius", "v_pref", "neighbor_dist", "max_speed", "velocity"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    assert r1.random() == r2.random()  # same number of draws
    a, b = copy.deepcopy(state), copy.deepcopy(state)
    r1, r2 = np.random.default_rng(9), np.random.default_rng(9)
    sc.change_goals(a, 0, r1)
    cfg, placed = b.config, np.ones(21, bool)
    for h in range(20):
        if r2.random() >= cfg.goal_change_prob:
            continue
        others = sc._others(b, 0, np.array([h]), placed)
        md = b.radius[0, h] + b.radius[0, others] + cfg.spawn_clearance
        pts = np.concatenate([b.position[0, others], b.goal[0, others]])
        for _ in range(2000):
            goal = sc._goal_change_point(cfg, float(b.v_pref[0, h]), r2)
            if sc._clear(goal, pts, np.concatenate([md, md])):
                break
        b.goal[0, h] = goal
    np.testing.assert_array_equal(a.goal, b.goal)
    assert r1.random() == r2.random()


@pytest.mark.parametrize("bit_generator", [np.random.PCG64, np.random.Philox])
def test_python_samplers_draw_attributes_as_the_reference(bit_generator):
    # The square/dense/groups samplers (Python) draw attributes through the Numba ``_new_human``: on the
    # in-place PCG64 view, or with the Generator itself for any other bit generator. Both must consume the
    # stream exactly as the plain numpy draws do.
    state, *_ = make_core(1, seed=0, scenario="rushing")
    a, b = copy.deepcopy(state), copy.deepcopy(state)
    r1, r2 = np.random.Generator(bit_generator(5)), np.random.Generator(bit_generator(5))
    for h in (0, 1, 7):  # 0 and 1 are rushing slots
        sc._draw_attributes(a, 0, h, r1)
        _reference_attributes(b, 0, h, r2)
    for f in ("radius", "v_pref", "neighbor_dist", "max_speed", "velocity"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    assert a.v_pref[0, 0] == a.config.rushing_speed != a.v_pref[0, 7]
    assert r1.random() == r2.random()  # same number of draws


def test_goal_changes_every_5_seconds():
    state, rngs, urng, _ = make_core(1, seed=6)
    goals = [state.human_goal[0].copy()]
    for _ in range(40):
        res = sim.step(state, np.zeros((1, 2)), rngs, uncertainty_rng=urng)
        changed = np.any(state.human_goal[0] != goals[-1], axis=1) & ~res.respawned[0]
        n = int(state.step_count[0])
        assert not changed.any() or n % 20 == 0, n
        if n in (20, 40):
            assert 3 <= changed.sum() <= 17  # each human w.p. 0.5
        goals.append(state.human_goal[0].copy())


def test_numba_circle_reset_matches_the_python_reference():
    state, *_ = make_core(1, seed=0, scenario="rushing")
    a, b = copy.deepcopy(state), copy.deepcopy(state)
    r1, r2 = np.random.default_rng(3), np.random.default_rng(3)
    sc.reset_env(a, 0, r1)
    # Python reference: robot first, then each human placed against the robot and the humans before it
    b.position[0] = 0.0
    b.goal[0] = 0.0
    sc._reset_robot(b, 0, r2)
    placed = np.zeros(21, bool)
    placed[20] = True
    for h in range(20):
        _reference_attributes(b, 0, h, r2)
        assert _reference_circle_start(b, 0, h, r2, placed)
        placed[h] = True
    for f in ("position", "goal", "radius", "v_pref", "neighbor_dist", "max_speed", "velocity"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    assert r1.random() == r2.random()


def test_groups_reset_redraws_a_partition_that_does_not_fit():
    # Rarely (2 of 20,000 consecutive resets of one generator) a partition of the 20 humans leaves no room
    # on the circle for its last group; rather than raise ValueError mid-training, the reset redraws the
    # partition and the humans. Seed 4's generator hits such a reset at index 2949 (found by search).
    from gymnasium.utils import seeding

    from crowdgrid.envs.env import make_config

    cfg = make_config(None, scenario="groups")
    state = sim.make_state(cfg, 1)
    rng = seeding.np_random(4)[0]
    calls = []
    partition = sc.partition_groups
    for _ in range(2950):
        calls.clear()
        sc.partition_groups = lambda n, r: calls.append(1) or partition(n, r)
        try:
            sc.reset_env(state, 0, rng)
        finally:
            sc.partition_groups = partition
    assert len(calls) == 2  # the last reset needed a second partition
    N = cfg.num_humans
    assert (state.group[0, :N] >= 0).all() and np.isfinite(state.position).all()
    pos = state.position[0, : N + 1]
    gap = np.linalg.norm(pos[:, None] - pos[None], axis=-1) - state.radius[0, :, None] - state.radius[0, None]
    assert (gap[~np.eye(N + 1, dtype=bool)] > 0).all()  # nobody overlaps after the redraw


def test_injected_samplers_replace_the_scenario_rules():
    """``samplers=`` swaps a rule without touching the module: a reset that fixes the robot goal and a goal
    change that records its calls and changes nothing; the respawn stays the default."""
    from crowdgrid.envs import crowd_nav_v0
    from crowdgrid.envs.plan import Samplers

    calls = []

    def reset_env(state, b, rng):
        sc.reset_env(state, b, rng)
        state.goal[b, -1] = (1.5, -2.5)

    def change_goals(state, b, rng):
        calls.append((b, int(state.step_count[b])))

    samplers = Samplers(reset_env=reset_env, change_goals=change_goals)
    env = crowd_nav_v0.parallel_env(samplers=samplers, goal_change_interval=0.5)  # every 2 steps
    env.reset(seed=3)
    np.testing.assert_allclose(env.world_view().robot_goal, (1.5, -2.5), atol=1e-12)
    for _ in range(4):
        env.step({"robot_0": np.zeros(2)})
    assert calls == [(0, 2), (0, 4)]
    with pytest.raises(ValueError, match="samplers"):
        crowd_nav_v0.parallel_env(samplers=(reset_env,))
