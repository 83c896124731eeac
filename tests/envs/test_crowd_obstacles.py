"""Static obstacles (``CrowdConfig.obstacles``): validation, avoidance, robot collisions, spawns, view."""

from __future__ import annotations

import numpy as np
import pytest
from crowd_helpers import goal_seeking, make_core, needs_orca

from crowdgrid.envs import crowd_nav_v0, sim
from crowdgrid.envs.config import CrowdConfig
from crowdgrid.envs.scenarios import OBSTACLE_LAYOUTS, obstacle_arrays, obstacle_distance

SQUARE = ((-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0))  # CCW, 2 m × 2 m at the origin
TRIANGLE = ((3.0, 2.0), (4.0, 2.0), (3.5, 3.5))


def _clearances(state, edges, starts):
    """(B, N) signed edge gap [m] between each human disc and the obstacles (< 0: penetration)."""
    B, N = state.num_envs, state.num_humans
    out = np.empty((B, N))
    for b in range(B):
        for h in range(N):
            p = state.position[b, h]
            out[b, h] = obstacle_distance(p[0], p[1], edges, starts) - state.radius[b, h]
    return out


@pytest.mark.parametrize(
    ("polygons", "needle"),
    [
        ([((0, 0), (1, 1))], "needs >= 3 vertices"),
        ([((0, 0), (1, float("nan")), (1, 0))], "non-finite"),
        ([((0, 0), (1, 0), (2, 0))], "zero area"),
        ([((0, 0), (0, 0), (1, 0), (0, 1))], "zero-length edge"),
        ([((0, 0), (2, 2), (2, 0), (0, 1))], "not a simple polygon"),
        ([((0, 0), (1, 0, 5), (0, 1))], "(x, y) vertices"),
        ("square", "tuple of polygons"),
        ([5], "(x, y) vertices"),
    ],
)
def test_invalid_polygons_raise_naming_the_field(polygons, needle):
    with pytest.raises(ValueError, match="CrowdConfig.obstacles") as err:
        CrowdConfig(obstacles=polygons)
    assert needle in str(err.value)


@pytest.mark.parametrize("human_model", ["sf", "sf_hm"])
def test_social_force_humans_run_with_obstacles(human_model):
    # SF humans feel the obstacles (agents.social_force.obstacle_acceleration; overlap rates are tested in
    # tests/agents/test_social_force_obstacles.py); the env runs and stays finite
    cfg = CrowdConfig.preset("social_force", obstacles=(SQUARE,), human_model=human_model)
    env = crowd_nav_v0.parallel_env(config=cfg)
    obs, _ = env.reset(seed=0)
    for _ in range(120):
        if not env.agents:
            obs, _ = env.reset()
        obs, *_ = env.step({"robot_0": np.array([0.4, 0.1])})
        assert all(np.isfinite(v).all() for v in obs["robot_0"].values())


def test_clockwise_input_is_stored_counter_clockwise_and_lists_are_accepted():
    cw = [list(v) for v in SQUARE[::-1]]
    cfg = CrowdConfig(obstacles=[cw, TRIANGLE])
    for poly in cfg.obstacles:
        v = np.array(poly)
        area2 = np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1])
        assert area2 > 0
    assert isinstance(cfg.obstacles, tuple) and isinstance(cfg.obstacles[0][0], tuple)
    assert cfg == CrowdConfig(obstacles=(SQUARE, TRIANGLE))  # same polygons, same config (hashable)
    assert hash(cfg) == hash(CrowdConfig(obstacles=(SQUARE, TRIANGLE)))


def test_signed_distance():
    cfg = CrowdConfig(obstacles=(SQUARE,))
    edges, starts = obstacle_arrays(cfg)
    assert obstacle_distance(0.0, 0.0, edges, starts) == pytest.approx(-1.0)  # inside: negative
    assert obstacle_distance(3.0, 0.0, edges, starts) == pytest.approx(2.0)
    assert obstacle_distance(2.0, 2.0, edges, starts) == pytest.approx(np.sqrt(2.0))  # nearest = vertex
    e0, s0 = obstacle_arrays(CrowdConfig())
    assert obstacle_distance(0.0, 0.0, e0, s0) == np.inf


@needs_orca
def test_humans_never_penetrate_obstacles():
    """32 envs × 600 steps (≈ 96 episodes of humans crossing the centre, where the obstacles stand): every
    human disc stays outside every obstacle at every step (ORCA obstacle lines are hard constraints; the
    inflated radius r + 0.16 m keeps a margin, so the bound 0 has slack)."""
    cfg = CrowdConfig(obstacles=OBSTACLE_LAYOUTS["pillars"])
    edges, starts = obstacle_arrays(cfg)
    B = 32
    state = sim.make_state(cfg, B)
    rngs = [np.random.default_rng(100 + i) for i in range(B)]
    sim.reset(state, rngs)
    worst = np.inf
    done = np.zeros(B, bool)
    crossing = 0
    for _ in range(600):
        d = state.robot_goal - state.robot_position
        act = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
        res = sim.step(state, act, rngs, reset_envs=done)
        done = res.terminated | res.truncated
        gaps = _clearances(state, edges, starts)
        worst = min(worst, float(gaps.min()))
        crossing += int((np.linalg.norm(state.human_position, axis=-1) < 3.0).sum())
    assert worst >= 0.0, f"a human penetrated an obstacle by {-worst:.3f} m"
    assert crossing > 5_000  # the crowd really walks through the obstacle area (not a vacuous pass)


def test_robot_driven_into_obstacle_collides():
    env = crowd_nav_v0.parallel_env(num_humans=0, obstacles=(SQUARE,), predictor="none")
    env.reset(seed=0)
    s = env.core_state
    s.position[0, -1] = (-1.6, 0.0)  # r_r = 0.3: contact once the centre is within 0.3 m of x = -1
    s.goal[0, -1] = (5.0, 0.0)
    sim.refresh(s, np.random.default_rng(0))
    _, rew, term, _, info = env.step({"robot_0": np.array([1.0, 0.0])})  # x = -1.35: 0.35 m away
    assert not term["robot_0"] and info["robot_0"]["event"] == "none"
    _, rew, term, _, info = env.step({"robot_0": np.array([1.0, 0.0])})  # x = -1.10: 0.10 m away
    assert term["robot_0"] and info["robot_0"]["event"] == "collision"
    assert rew["robot_0"] == CrowdConfig().collision_penalty
    assert info["robot_0"]["episode"]["collision"]


def test_robot_inside_an_obstacle_collides():
    big = ((-3.0, -0.5), (3.0, -0.5), (3.0, 0.5), (-3.0, 0.5))
    env = crowd_nav_v0.parallel_env(num_humans=0, obstacles=(big,), predictor="none")
    env.reset(seed=1)
    s = env.core_state
    s.position[0, -1] = (0.0, 0.0)  # deep inside: 0.5 m from every edge > r_r, still a collision
    sim.refresh(s, np.random.default_rng(0))
    _, _, term, _, info = env.step({"robot_0": np.zeros(2)})
    assert term["robot_0"] and info["robot_0"]["event"] == "collision"


@pytest.mark.parametrize("scenario", ["default", "groups", "square", "dense", "rushing"])
def test_spawns_and_goals_keep_clear_of_obstacles(scenario):
    """Starts, goals (also after goal changes and respawns) keep r + spawn_clearance from the obstacles."""
    if scenario == "dense":
        obstacles = (
            ((-1.0, 1.0), (1.0, 1.0), (0.0, 2.5)),
            ((1.0, -2.5), (2.0, -2.5), (2.0, -1.5), (1.0, -1.5)),
        )
    else:  # a wall across the spawn circle and the robot's arena, plus the centre pillars
        obstacles = (((5.5, -1.5), (11.0, -1.5), (11.0, 1.5), (5.5, 1.5)), *OBSTACLE_LAYOUTS["pillars"])
    cfg = CrowdConfig.preset(scenario, obstacles=obstacles)
    edges, starts = obstacle_arrays(cfg)
    B = 8
    state = sim.make_state(cfg, B)
    rngs = [np.random.default_rng(7 + i) for i in range(B)]
    sim.reset(state, rngs)
    margin = cfg.spawn_clearance - 1e-9

    def check_goals():
        for b in range(B):
            for a in range(state.num_humans + 1):
                g = state.goal[b, a]
                room = 0.0 if cfg.groups else state.radius[b, a]  # groups: the line's centre keeps its extent
                assert obstacle_distance(g[0], g[1], edges, starts) - room >= (0.0 if cfg.groups else margin)

    def check_fresh(mask):
        for b, a in zip(*np.nonzero(mask)):
            p = state.position[b, a]
            assert obstacle_distance(p[0], p[1], edges, starts) - state.radius[b, a] >= margin

    check_fresh(np.ones((B, state.num_humans + 1), bool))
    check_goals()
    done = np.zeros(B, bool)
    for _ in range(150):
        res = sim.step(state, np.zeros((B, 2)), rngs, reset_envs=done)
        fresh = np.zeros((B, state.num_humans + 1), bool)
        fresh[:, :-1] = res.respawned
        fresh[res.was_reset] = True
        check_fresh(fresh)
        check_goals()
        done = res.terminated | res.truncated


def test_world_view_and_render_show_obstacles():
    env = crowd_nav_v0.parallel_env(obstacles=(SQUARE, TRIANGLE), render_mode="rgb_array")
    env.reset(seed=0)
    view = env.world_view()
    assert len(view.obstacles) == 2
    np.testing.assert_array_equal(view.obstacles[0], np.array(env.config.obstacles[0]))
    frame = env.render()
    centre = frame[
        frame.shape[0] // 2 - 3 : frame.shape[0] // 2 + 3, frame.shape[1] // 2 - 3 : frame.shape[1] // 2 + 3
    ]
    plain = crowd_nav_v0.parallel_env(render_mode="rgb_array")
    plain.reset(seed=0)
    assert (centre.reshape(-1, 3) == (90, 90, 90)).all(axis=1).mean() > 0.5  # the square is painted
    assert crowd_nav_v0.parallel_env().reset(seed=0) is not None
    assert plain.world_view().obstacles == ()


def test_same_seed_same_episode_with_obstacles():
    def run():
        env = crowd_nav_v0.parallel_env(obstacles=OBSTACLE_LAYOUTS["pillars"])
        obs, _ = env.reset(seed=11)
        trace = [obs["robot_0"]["spatial_edges"].copy()]
        for _ in range(60):
            if not env.agents:
                break
            obs, _, _, _, _ = env.step({"robot_0": np.array([0.3, -0.2])})
            trace.append(obs["robot_0"]["spatial_edges"].copy())
        return np.stack(trace)

    np.testing.assert_array_equal(run(), run())


@needs_orca
def test_batched_core_matches_single_envs_with_obstacles():
    """B = 3 batch vs 3 single envs seeded alike, with obstacles and auto-resets: identical step for step
    (``aci_mode="mean"`` keeps the shared sampling generator out of the comparison)."""
    B = 3
    fields = dict(aci_mode="mean", max_steps=50, obstacles=OBSTACLE_LAYOUTS["pillars"])
    batch, rngs_b, urng_b, _ = make_core(B, seed=30, **fields)
    singles = [make_core(1, seed=30 + i, **fields) for i in range(B)]
    act_rng = np.random.default_rng(2)
    done = np.zeros(B, bool)
    events = set()
    for _ in range(150):
        a = act_rng.uniform(-1, 1, (B, 2)) + 0.6 * goal_seeking(batch)
        rb = sim.step(batch, a, rngs_b, reset_envs=done, uncertainty_rng=urng_b)
        for i, (st, rngs, urng, _) in enumerate(singles):
            rs = sim.step(st, a[i : i + 1], rngs, reset_envs=done[i : i + 1], uncertainty_rng=urng)
            np.testing.assert_array_equal(st.position[0], batch.position[i])
            for f in ("reward", "terminated", "truncated", "event", "cost"):
                assert getattr(rs, f)[0] == getattr(rb, f)[i], f
        events.update(sim.EVENTS[e] for e in rb.event)
        done = rb.terminated | rb.truncated
    assert "collision" in events  # episodes did end (and auto-reset) along the way
