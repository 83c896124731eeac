"""ORCA kernel invariants: edge cases, masks, groups, batching, input validation, a crowd statistic."""

from __future__ import annotations

import numpy as np
import pytest

from crowdgrid.agents.orca import orca_step, prepare_obstacles


def make(B, n, rng, *, spread=3.0):
    """Random batched inputs: positions, velocities, radii, preferred velocities and parameters."""
    return dict(
        position=rng.uniform(-spread, spread, (B, n, 2)),
        velocity=rng.uniform(-1, 1, (B, n, 2)),
        radius=rng.uniform(0.3, 0.5, (B, n)),
        pref_velocity=rng.uniform(-1, 1, (B, n, 2)),
        max_speed=rng.uniform(0.5, 1.5, (B, n)),
        neighbor_dist=rng.uniform(5, 10, (B, n)),
        max_neighbors=np.full((B, n), n - 1),
        compute=np.ones((B, n), dtype=bool),
        perceived=np.ones((B, n), dtype=bool),
        yields=np.ones((B, n), dtype=bool),
        group=np.full((B, n), -1),
    )


def step(kw, **extra):
    return orca_step(**kw, **extra)


def test_overlapping_coincident_zero_velocity_and_at_goal_are_finite():
    rng = np.random.default_rng(0)
    kw = make(1, 6, rng)
    kw["position"][0, 1] = kw["position"][0, 0]  # coincident centres ...
    kw["velocity"][0, 1] = kw["velocity"][0, 0]  # ... with equal velocities (RVO2 would produce NaN)
    kw["position"][0, 2] = kw["position"][0, 3] + 0.05  # deep overlap
    kw["velocity"][0, 4:] = 0.0  # zero velocities
    kw["pref_velocity"][0, 4:] = 0.0  # at their goal
    out = step(kw)
    assert np.all(np.isfinite(out))
    # the coincident pair is pushed apart symmetrically (opposite relative corrections)
    rel = (out[0, 0] - kw["velocity"][0, 0]) + (out[0, 1] - kw["velocity"][0, 1])
    assert np.linalg.norm(out[0, 0] - out[0, 1]) > 0.1
    assert np.all(np.isfinite(rel))


def test_everything_coincident_and_at_rest():
    n = 5
    kw = make(1, n, np.random.default_rng(1))
    kw["position"][:] = 0.0
    kw["velocity"][:] = 0.0
    kw["pref_velocity"][:] = 0.0
    out = step(kw)
    assert np.all(np.isfinite(out))


@pytest.mark.parametrize("seed", range(3))
def test_speeds_never_exceed_max_speed(seed):
    rng = np.random.default_rng(seed)
    kw = make(32, 12, rng, spread=2.0)  # dense: many LP3 solves
    kw["pref_velocity"] *= 3.0
    out = step(kw)
    speed = np.linalg.norm(out, axis=2)
    assert np.all(speed <= kw["max_speed"] + 1e-9)


def test_zero_max_speed_gives_zero_velocity():
    kw = make(1, 4, np.random.default_rng(2))
    kw["max_speed"][0, 0] = 0.0
    out = step(kw)
    assert np.linalg.norm(out[0, 0]) <= 1e-12


def test_compute_false_rows_are_returned_unchanged():
    rng = np.random.default_rng(3)
    kw = make(2, 8, rng)
    kw["compute"][:, ::2] = False
    out = step(kw)
    np.testing.assert_array_equal(out[:, ::2], kw["velocity"][:, ::2])
    assert not np.allclose(out[:, 1::2], kw["velocity"][:, 1::2])


def test_unperceived_agents_are_ignored_like_absent_ones():
    rng = np.random.default_rng(4)
    kw = make(1, 7, rng, spread=2.0)
    kw["perceived"][0, [2, 5]] = False
    out = step(kw)
    keep = [0, 1, 3, 4, 6]
    small = {k: (v[:, keep] if isinstance(v, np.ndarray) else v) for k, v in kw.items()}
    small["max_neighbors"] = np.full((1, len(keep)), 6)
    small["perceived"] = np.ones((1, len(keep)), dtype=bool)
    np.testing.assert_allclose(out[0, keep], step(small)[0], atol=1e-12)


def test_no_neighbour_free_agent_walks_at_clipped_pref_velocity():
    kw = make(1, 3, np.random.default_rng(5), spread=50.0)
    kw["neighbor_dist"][:] = 1.0
    out = step(kw)
    pref = kw["pref_velocity"][0]
    speed = np.linalg.norm(pref, axis=1, keepdims=True)
    expect = np.where(speed > kw["max_speed"][0][:, None], pref / speed * kw["max_speed"][0][:, None], pref)
    np.testing.assert_allclose(out[0], expect, atol=1e-12)


def test_non_yielding_agent_ignores_others():
    rng = np.random.default_rng(6)
    kw = make(1, 6, rng, spread=1.5)
    kw["yields"][0, 0] = False
    kw["max_speed"][0, 0] = 2.0
    kw["pref_velocity"][0, 0] = [1.5, 0.5]
    out = step(kw)
    np.testing.assert_allclose(out[0, 0], [1.5, 0.5], atol=1e-12)
    kw["yields"][0, 0] = True
    assert not np.allclose(step(kw)[0, 0], [1.5, 0.5])


def _pair(gap, group):
    """Two agents side by side, edge gap ``gap`` [m], walking in parallel at the same velocity."""
    kw = make(1, 2, np.random.default_rng(0))
    kw["radius"][:] = 0.3
    kw["position"][0] = [[0.0, 0.0], [0.0, 0.6 + gap]]
    kw["velocity"][0] = [[1.0, 0.0], [1.0, 0.0]]
    kw["pref_velocity"][0] = [[1.0, 0.0], [1.0, 0.0]]
    kw["max_speed"][:] = 1.2
    kw["group"][0] = group
    return kw


def test_group_pairs_use_the_group_safety_space():
    # edge gap 0.1 m: inside 2·(0.01 + 0.15) = 0.32 (strangers collide in ORCA terms) but outside
    # 2·(0.01 + 0.02) = 0.06 (group members do not)
    grouped = step(_pair(0.1, [3, 3]))
    strangers = step(_pair(0.1, [-1, -1]))
    other_groups = step(_pair(0.1, [1, 2]))
    np.testing.assert_allclose(grouped[0], [[1.0, 0.0], [1.0, 0.0]], atol=1e-12)
    assert np.linalg.norm(strangers[0] - [[1.0, 0.0], [1.0, 0.0]]) > 0.1
    np.testing.assert_allclose(other_groups, strangers)
    # the collision correction pushes the two apart (y velocities of opposite sign)
    assert strangers[0, 0, 1] < 0 < strangers[0, 1, 1]


def test_collaboration_coefficient_scales_the_share_of_avoidance():
    kw = make(1, 2, np.random.default_rng(0))
    kw["radius"][:] = 0.3
    kw["position"][0] = [[0.0, 0.0], [3.0, 0.3]]
    kw["velocity"][0] = [[1.0, 0.0], [-1.0, 0.0]]
    kw["pref_velocity"][0] = [[1.0, 0.0], [-1.0, 0.0]]
    kw["max_speed"][:] = 1.5
    dev = {}
    for c in (0.25, 0.5, 1.0):
        out = step(kw, collaboration=c)
        dev[c] = np.linalg.norm(out[0, 0] - kw["pref_velocity"][0, 0])
    assert 0 < dev[0.25] < dev[0.5] < dev[1.0]
    np.testing.assert_allclose(
        dev[1.0], 2 * dev[0.5], rtol=1e-9
    )  # feasible case: the line point moves by c·u


def test_max_neighbors_limits_to_the_nearest():
    kw = make(1, 4, np.random.default_rng(0))
    kw["radius"][:] = 0.3
    kw["position"][0] = [[0, 0], [1.0, 0], [0, 5.0], [0, -5.0]]
    kw["velocity"][0] = [[1.0, 0], [-1.0, 0], [0, -1.0], [0, 1.0]]
    kw["pref_velocity"][0] = kw["velocity"][0]
    kw["max_neighbors"][0, 0] = 1
    limited = step(kw)[0, 0]
    only_nearest = dict(kw)
    only_nearest["perceived"] = np.array([[True, True, False, False]])
    np.testing.assert_allclose(limited, step(only_nearest)[0, 0], atol=1e-12)


def test_batched_equals_single_env_calls_serial_and_parallel():
    rng = np.random.default_rng(7)
    B, n = 20, 9  # B ≥ 16 runs the prange kernel
    kw = make(B, n, rng, spread=2.5)
    kw["compute"][rng.random((B, n)) < 0.2] = False
    kw["perceived"][rng.random((B, n)) < 0.2] = False
    kw["yields"][rng.random((B, n)) < 0.2] = False
    kw["group"] = rng.integers(-1, 3, (B, n))
    obstacles = [np.array([(-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)])]
    batched = step(kw, obstacles=obstacles)
    # Exact by construction: the numba kernels are compiled without fastmath (no reassociation, no FMA
    # contraction, no SVML), and each env's arithmetic is the same whatever its batch position or thread.
    for b in range(B):
        single = step({k: v[b : b + 1] for k, v in kw.items()}, obstacles=obstacles)
        np.testing.assert_array_equal(batched[b], single[0])
    small = step({k: v[:3] for k, v in kw.items()}, obstacles=prepare_obstacles(obstacles))
    np.testing.assert_array_equal(small, batched[:3])


def test_same_input_same_output():
    kw = make(4, 10, np.random.default_rng(8))
    np.testing.assert_array_equal(step(kw), step(kw))


def test_static_wall_is_respected():
    """An agent driven straight at a wall stops in front of it (obstacle lines are hard constraints)."""
    wall = [np.array([(1.0, -5.0), (1.0, 5.0), (0.8, 5.0), (0.8, -5.0)])[::-1]]  # counter-clockwise
    p = np.array([[[-2.0, 0.0]]])
    v = np.zeros((1, 1, 2))
    r = np.array([[0.3]])
    one = np.ones((1, 1), dtype=bool)
    for _ in range(80):
        pref = np.array([[[1.0, 0.0]]])
        v = orca_step(p, v, r, pref, np.ones((1, 1)), np.full((1, 1), 5.0), np.zeros((1, 1), np.int64),
                      one, one, one, np.full((1, 1), -1), obstacles=wall)  # fmt: skip
        p = p + 0.25 * v
        assert p[0, 0, 0] + 0.3 < 0.8 + 1e-6
    assert p[0, 0, 0] > 0.8 - 0.3 - 0.2  # and it got close


def test_circle_crossing_humans_almost_never_collide():
    """Kernel-level crowd statistic: physical overlaps among 20 ORCA humans < 1e-4 per
    human-step over 200 circle-crossing episodes of 100 steps (env-free; the env test repeats it with
    respawns and goal changes)."""
    rng = np.random.default_rng(11)
    B, n, steps, dt = 200, 20, 100, 0.25
    theta = rng.uniform(0, 2 * np.pi, (B, n))
    start = 6 * np.sqrt(2) * np.stack([np.cos(theta), np.sin(theta)], -1) + rng.uniform(-1, 1, (B, n, 2))
    # redraw starts that overlap (as the env's spawn rule does); a few passes suffice
    radius = rng.uniform(0.3, 0.5, (B, n))
    for _ in range(50):
        d = np.linalg.norm(start[:, :, None] - start[:, None], axis=-1)
        clash = (d < radius[:, :, None] + radius[:, None] + 0.25) & ~np.eye(n, dtype=bool)
        bad = clash.any(-1) & (np.arange(n) > np.argmax(clash, -1))
        if not bad.any():
            break
        t2 = rng.uniform(0, 2 * np.pi, bad.sum())
        start[bad] = 6 * np.sqrt(2) * np.stack([np.cos(t2), np.sin(t2)], -1) + rng.uniform(
            -1, 1, (bad.sum(), 2)
        )
    goal = -start
    v_pref = rng.uniform(0.5, 1.5, (B, n))
    kw = make(B, n, rng)
    kw.update(radius=radius, max_speed=v_pref, neighbor_dist=rng.uniform(5, 10, (B, n)))
    p, v = start.copy(), np.zeros((B, n, 2))
    overlaps = 0
    iu = np.triu_indices(n, 1)
    for _ in range(steps):
        to_goal = goal - p
        dist = np.linalg.norm(to_goal, axis=-1, keepdims=True)
        kw["pref_velocity"] = np.where(
            dist < radius[..., None], 0.0, to_goal / np.maximum(dist, 1e-12) * np.minimum(dist, 1.0)
        )
        kw["position"], kw["velocity"] = p, v
        v = orca_step(**kw)
        p = p + dt * v
        d = np.linalg.norm(p[:, :, None] - p[:, None], axis=-1)[:, iu[0], iu[1]]
        overlaps += int((d < (radius[:, :, None] + radius[:, None])[:, iu[0], iu[1]]).sum())
    assert overlaps / (B * n * steps) < 1e-4


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("position", np.nan),
        ("velocity", np.inf),
        ("pref_velocity", np.nan),
        ("radius", -0.1),
        ("max_speed", -1.0),
        ("neighbor_dist", -1.0),
        ("max_neighbors", -1),
    ],
)
def test_bad_values_raise_naming_the_field(field, value):
    kw = make(1, 3, np.random.default_rng(0))
    kw[field] = kw[field].copy()
    kw[field].reshape(-1)[1] = value
    with pytest.raises(ValueError, match=field):
        step(kw)


def test_bad_values_on_inactive_rows_are_ignored():
    kw = make(1, 3, np.random.default_rng(0))
    kw["position"][0, 2] = np.nan
    kw["compute"][0, 2] = False
    kw["perceived"][0, 2] = False
    out = step(kw)
    assert np.all(np.isfinite(out[0, :2]))


@pytest.mark.parametrize("field", ["velocity", "radius", "group", "compute"])
def test_wrong_shapes_raise_naming_the_field(field):
    kw = make(1, 3, np.random.default_rng(0))
    kw[field] = kw[field][..., :2] if kw[field].ndim == 2 else kw[field][:, :2]
    with pytest.raises(ValueError, match=field):
        step(kw)


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("time_horizon", 0.0),
        ("dt", -0.25),
        ("safety_space", -0.1),
        ("collaboration", 0.0),
        ("collaboration", 1.5),
    ],
)
def test_bad_scalars_raise_naming_them(name, value):
    with pytest.raises(ValueError, match=name):
        step(make(1, 3, np.random.default_rng(0)), **{name: value})


def test_bad_obstacles_raise():
    kw = make(1, 3, np.random.default_rng(0))
    with pytest.raises(ValueError, match="obstacles"):
        step(kw, obstacles=[np.zeros((1, 2))])
    with pytest.raises(ValueError, match="obstacles"):
        step(kw, obstacles=[np.array([(0, 0), (0, 0), (1, 1)], dtype=float)])


@pytest.mark.parametrize(("B", "n"), [(0, 3), (2, 0), (1, 1)])
def test_empty_batches_and_lone_agents(B, n):
    kw = make(B, n, np.random.default_rng(0))
    out = step(kw)
    assert out.shape == (B, n, 2)
    if B and n:  # a lone agent walks at its preferred velocity, clipped to v_max
        pref, vmax = kw["pref_velocity"][0, 0], kw["max_speed"][0, 0]
        np.testing.assert_allclose(out[0, 0], pref * min(1.0, vmax / np.linalg.norm(pref)), atol=1e-12)
