"""Core invariants: determinism, batched = single, speed caps, edge cases, bad input, auto-reset."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from crowd_helpers import goal_seeking, make_core

from crowdgrid.envs import crowd_nav_v0, sim
from crowdgrid.envs.config import SCENARIOS, CrowdConfig
from crowdgrid.envs.observation import flat_observation
from crowdgrid.envs.vector import CrowdNavVectorEnv


def _rollout(env, seed, steps, action_seed=0):
    rng = np.random.default_rng(action_seed)
    obs, infos = env.reset(seed=seed)
    trace = [(obs, infos)]
    for _ in range(steps):
        if not env.agents:
            obs, infos = env.reset()
            trace.append((obs, infos))
            continue
        trace.append(env.step({"robot_0": rng.uniform(-1.2, 1.2, 2).astype(np.float32)}))
    return trace


def _equal(a, b):
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            _equal(a[k], b[k])
    elif isinstance(a, (tuple, list)):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            _equal(x, y)
    elif isinstance(a, np.ndarray):
        np.testing.assert_array_equal(a, b)
    else:
        assert a == b


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_same_seed_same_episode(scenario):
    t1 = _rollout(crowd_nav_v0.parallel_env(scenario=scenario), 7, 120)
    t2 = _rollout(crowd_nav_v0.parallel_env(scenario=scenario), 7, 120)
    _equal(t1, t2)
    t3 = _rollout(crowd_nav_v0.parallel_env(scenario=scenario), 8, 5)
    assert not np.array_equal(t1[0][0]["robot_0"]["spatial_edges"], t3[0][0]["robot_0"]["spatial_edges"])


@pytest.mark.parametrize("scenario", ["default", "groups", "rushing"])
def test_batched_core_matches_single_env_step_for_step(scenario):
    # aci_mode="mean" makes the conformal radii independent of the shared sampling generator, so every
    # output (observation, reward, cost, events, auto-resets) must agree exactly: the numba kernels are
    # compiled without fastmath, so a sub-env's arithmetic does not depend on its batch position (and a
    # tolerance would not help a chaotic 160-step rollout).
    B, steps = 3, 160
    fields = dict(scenario=scenario, aci_mode="mean", max_steps=60)
    batch, rngs_b, urng_b, _ = make_core(B, seed=20, **fields)
    singles = [make_core(1, seed=20 + i, **fields) for i in range(B)]
    act_rng = np.random.default_rng(1)
    done = np.zeros(B, bool)
    for _ in range(steps):
        a = act_rng.uniform(-1, 1, (B, 2)) + 0.6 * goal_seeking(batch)
        rb = sim.step(batch, a, rngs_b, reset_envs=done, uncertainty_rng=urng_b)
        fb = flat_observation(batch)
        for i, (st, rngs, urng, _) in enumerate(singles):
            rs = sim.step(st, a[i : i + 1], rngs, reset_envs=done[i : i + 1], uncertainty_rng=urng)
            np.testing.assert_array_equal(flat_observation(st)[0], fb[i])
            for f in ("reward", "terminated", "truncated", "event", "cost", "cost_current", "cost_predicted"):
                assert getattr(rs, f)[0] == getattr(rb, f)[i], f
            np.testing.assert_array_equal(st.position[0], batch.position[i])
        done = rb.terminated | rb.truncated
    assert batch.step_count.max() > 0


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_speeds_never_exceed_caps_and_stay_finite(scenario):
    state, rngs, urng, _ = make_core(4, seed=3, scenario=scenario, max_steps=80)
    cfg = state.config
    act = np.random.default_rng(0)
    done = np.zeros(4, bool)
    for _ in range(160):
        res = sim.step(state, act.normal(0, 2, (4, 2)), rngs, reset_envs=done, uncertainty_rng=urng)
        speed = np.linalg.norm(state.velocity, axis=-1)
        assert np.all(speed[:, -1] <= cfg.robot_v_pref + 1e-9)
        live = ~res.respawned
        human_cap = state.max_speed[:, :-1] if cfg.human_model == "orca" else state.v_pref[:, :-1]
        assert np.all(speed[:, :-1][live] <= human_cap[live] * (1 + 1e-6))  # LP rounding
        assert np.isfinite(state.position).all() and np.isfinite(state.velocity).all()
        assert np.isfinite(flat_observation(state)).all()
        assert np.isfinite(res.cost).all() and np.isfinite(res.reward).all()
        done = res.terminated | res.truncated


@pytest.mark.parametrize("model", ["orca", "sf"])
def test_no_nan_on_overlap_zero_velocity_and_at_goal(model):
    state, rngs, urng, _ = make_core(1, seed=4, human_model=model, num_humans=6, robot_visible=True)
    p = state.position[0]
    p[1] = p[0]  # two humans on the same spot
    p[2] = p[0] + 1e-9  # almost coincident
    state.position[0, -1] = state.goal[0, -1]  # the robot exactly at its goal
    p[3] = p[-1]  # a human on the robot
    state.goal[0, 4] = p[4]  # a human exactly at its goal
    state.velocity[0] = 0.0
    sim.refresh(state, urng)
    res = sim.step(state, np.zeros((1, 2)), rngs, uncertainty_rng=urng)
    assert np.isfinite(state.position).all() and np.isfinite(state.velocity).all()
    assert np.isfinite(flat_observation(state)).all() and np.isfinite(res.cost).all()
    assert sim.EVENTS[res.event[0]] == "collision"  # the human on the robot wins over the goal
    assert res.respawned[0, 4]  # the human at its goal got a new life


def test_bad_actions_raise():
    env = crowd_nav_v0.parallel_env()
    env.reset(seed=0)
    for bad in ([np.nan, 0.0], [0.0, np.inf], [1.0, 2.0, 3.0], [[1.0, 2.0]], 1.0):
        with pytest.raises(ValueError, match="robot_0"):
            env.step({"robot_0": np.array(bad, dtype=np.float64)})
    with pytest.raises(ValueError, match="human_3"):
        env.step({"robot_0": np.zeros(2), "human_3": np.zeros(2)})
    with pytest.raises(ValueError, match="robot_0"):
        env.step({})
    with pytest.raises(ValueError, match="agent"):
        env.observation_space("robot_1")
    obs, rew, term, trunc, info = env.step({"robot_0": np.array([30.0, 40.0])})  # still usable
    np.testing.assert_allclose(obs["robot_0"]["temporal_edges"][0], [0.6, 0.8], rtol=1e-6)


def test_vector_env_next_step_autoreset():
    env = CrowdNavVectorEnv(2, max_steps=3)
    obs, _ = env.reset(seed=5)
    for _ in range(3):
        obs, rew, term, trunc, info = env.step(np.zeros((2, 2)))
    assert trunc.all() and info["_episode"].all() and info["episode"]["steps"].tolist() == [3, 3]
    obs, rew, term, trunc, info = env.step(np.full((2, 2), np.nan))  # actions ignored on the reset step
    assert (rew == 0).all() and not term.any() and not trunc.any()
    assert env.core_state.step_count.tolist() == [0, 0]
    assert np.isfinite(obs["robot_node"]).all()
    ref = crowd_nav_v0.parallel_env(max_steps=3)
    o_ref, _ = ref.reset(seed=6)  # sub-env 1 of the vector env is seeded with 5 + 1
    env.reset(seed=5)
    np.testing.assert_array_equal(
        env._obs()["spatial_edges"][1][:, :2], o_ref["robot_0"]["spatial_edges"][:, :2]
    )


def test_vector_env_matches_single_env():
    vec = CrowdNavVectorEnv(1)
    single = crowd_nav_v0.parallel_env()
    ov, _ = vec.reset(seed=9)
    os_, _ = single.reset(seed=9)
    rng = np.random.default_rng(2)
    for _ in range(40):
        np.testing.assert_array_equal(ov["robot_node"][0], os_["robot_0"]["robot_node"])
        np.testing.assert_array_equal(ov["spatial_edges"][0][:, :2], os_["robot_0"]["spatial_edges"][:, :2])
        a = rng.uniform(-1, 1, 2)
        ov, rv, *_ = vec.step(a[None])
        os_, rs, term, trunc, _ = single.step({"robot_0": a})
        assert rv[0] == rs["robot_0"]
        if term["robot_0"] or trunc["robot_0"]:
            break


def test_truth_rollout_is_pure_and_matches_live_steps():
    state, rngs, urng, _ = make_core(1, seed=2, goal_change_interval=0.0)
    before = copy.deepcopy(state)
    truth = sim.rollout_truth(state, 5)
    np.testing.assert_array_equal(state.position, before.position)
    for k in range(5):  # no goal change, no respawn expected within 5 steps from reset (humans ~12 m away)
        sim.step(state, np.zeros((1, 2)), rngs, uncertainty_rng=urng)
        np.testing.assert_allclose(state.human_position[0], truth[0, :, k], atol=1e-12)


def test_metrics_probe_and_episode_record():
    env = crowd_nav_v0.parallel_env(metrics=True, max_steps=12)
    _, infos = env.reset(seed=1)
    assert infos["robot_0"]["truth"].shape == (20, 5, 2)
    while env.agents:
        _, _, _, _, infos = env.step({"robot_0": np.array([0.5, 0.5])})
    ep = infos["robot_0"]["episode"]
    rec = infos["robot_0"]["episode_record"]
    assert rec.steps == ep["steps"] <= 12 and rec.outcome == ep["outcome"]
    assert ep["outcome"] != "timeout" or ep["steps"] == 12
    assert rec.path_length == pytest.approx(ep["path_length"])


def test_human_agents_option():
    env = crowd_nav_v0.parallel_env(num_human_agents=2)
    obs, _ = env.reset(seed=0)
    assert env.agents == ["robot_0", "human_0", "human_1"]
    assert env.observation_space("human_1").contains(obs["human_1"])
    before = env.core_state.human_position[0, :2].copy()
    acts = {"robot_0": np.zeros(2), "human_0": np.array([0.5, 0.0]), "human_1": np.array([0.0, -9.0])}
    _, rew, *_ = env.step(acts)
    after = env.core_state.human_position[0, :2]
    np.testing.assert_allclose(after[0] - before[0], [0.125, 0.0])
    v1 = env.core_state.v_pref[0, 1]
    np.testing.assert_allclose(after[1] - before[1], [0.0, -0.25 * v1])  # norm-clipped to its v_pref
    assert set(rew) == set(env.possible_agents)
    with pytest.raises(ValueError, match="human_1"):
        env.step({"robot_0": np.zeros(2), "human_0": np.zeros(2)})


def test_state_and_world_view():
    env = crowd_nav_v0.parallel_env()
    env.reset(seed=0)
    s = env.state()
    assert s.shape == env.state_space.shape == (21, 8)
    view = env.world_view()
    np.testing.assert_allclose(s[-1, :2], view.robot_position, rtol=1e-6)
    np.testing.assert_allclose(s[:-1, 4], view.human_radius, rtol=1e-6)
    assert CrowdConfig().num_humans == view.human_position.shape[0]


def test_moussaid_groups():
    state, rngs, urng, _ = make_core(2, seed=1, scenario="groups", group_model="moussaid", human_model="sf")
    for _ in range(60):
        sim.step(state, np.zeros((2, 2)), rngs, uncertainty_rng=urng)
        speed = np.linalg.norm(state.human_velocity, axis=-1)
        assert np.isfinite(state.position).all()
        assert np.all(speed <= state.human_v_pref * (1 + 1e-9))
    with pytest.raises(ValueError, match="human_model"):
        CrowdConfig.preset("groups", group_model="moussaid")


@pytest.mark.parametrize(
    "fields", [{}, {"scenario": "rushing"}, {"aci_mode": "mean"}, {"uncertainty": "none"}]
)
def test_fused_step_tail_matches_call_by_call(monkeypatch, fields):
    # The common-case step (no reset/respawn) runs visibility, CV + DtACI, cost and the observation in one
    # Numba call; the call-by-call path must give bit-identical episodes, and the fused path must be taken.
    calls = []
    kernel = sim.sense_cost_fill
    monkeypatch.setattr(sim, "sense_cost_fill", lambda *a: calls.append(1) or kernel(*a))
    fused = _rollout(crowd_nav_v0.parallel_env(**fields), 11, 250)
    assert len(calls) > 150
    del calls[:]
    env = crowd_nav_v0.parallel_env(**fields)
    sim.set_plan(env.core_state, fused=False)
    plain = _rollout(env, 11, 250)
    assert not calls
    _equal(fused, plain)


@pytest.mark.parametrize("B", [1, 4])
def test_step_obs_out_is_the_flat_observation(B):
    # obs_out is filled inside the fused kernel on plain steps and after the step on reset/respawn steps
    state, rngs, urng, _ = make_core(B, seed=4, max_steps=40)
    act_rng = np.random.default_rng(0)
    done = np.zeros(B, bool)
    for _ in range(120):
        out = np.full((B, state.config.flat_size), np.nan, np.float32)
        res = sim.step(state, act_rng.uniform(-1, 1, (B, 2)), rngs, reset_envs=done, uncertainty_rng=urng,
                       obs_out=out)  # fmt: skip
        np.testing.assert_array_equal(out, flat_observation(state))
        done = res.terminated | res.truncated
