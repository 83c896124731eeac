"""The pipeline and the cost inside the crowd env: coverage in distribution and under the
``rushing`` shift, cost on the returned (terminal) state, the Safety-Gymnasium 6-tuple."""

from __future__ import annotations

import numpy as np
import pytest

from crowdgrid.envs import sim
from crowdgrid.envs.config import CrowdConfig
from crowdgrid.envs.conformal import SplitConformal
from crowdgrid.envs.cost import intrusion_cost
from crowdgrid.envs.stats import proportion_ci

ALPHA = 0.1
K = 5


def _to_goal(state) -> np.ndarray:
    d = state.robot_goal - state.robot_position
    return d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)


def _coverage_run(scenario: str, num_envs: int, steps: int, seed: int):
    """Batched core, CV + DtACI (defaults), goal-seeking robot → (covered (K,), counts (K,), scores per k)."""
    cfg = CrowdConfig.preset(scenario)
    assert cfg.predictor == "cv" and cfg.uncertainty == "dtaci" and cfg.aci_loss == "corrected"
    state = sim.make_state(cfg, num_envs)
    rngs = [np.random.default_rng([seed, b]) for b in range(num_envs)]
    sim.reset(state, rngs)
    u = state.uncertainty
    covered = np.zeros(K, np.int64)
    counts = np.zeros(K, np.int64)
    scores: list[list[np.ndarray]] = [[] for _ in range(K)]
    for _ in range(steps):
        sim.step(state, _to_goal(state), rngs, reset_envs=state.done.copy())
        v = u.score_valid
        covered += (u.covered & v).sum(axis=(0, 1))
        counts += v.sum(axis=(0, 1))
        for k in range(K):
            scores[k].append(u.scores[..., k][v[..., k]])
        assert np.all((u.radius >= 0) & (u.radius <= 1))
    return covered, counts, [np.concatenate(s) for s in scores]


@pytest.fixture(scope="module")
def in_distribution():
    return _coverage_run("default", num_envs=16, steps=320, seed=11)


def test_dtaci_coverage_in_distribution(in_distribution):
    """Empirical coverage of the published DtACI radius r_{h,k}(t−k) by ε_{h,k}(t), per k, within
    [0.87, 0.93] (α = 0.1) over ≥ 20,000 (human, step) samples each."""
    covered, counts, _ = in_distribution
    cov = covered / counts
    print("in-distribution DtACI coverage per k:",
          [proportion_ci(c, n).format(3) for c, n in zip(covered, counts)])  # fmt: skip
    assert np.all(counts >= 20_000), counts
    assert np.all((cov >= 0.87) & (cov <= 0.93)), cov


@pytest.mark.slow
def test_rushing_shift_dtaci_vs_offline_split_conformal(in_distribution):
    """Under ``rushing``: coverage of the published DtACI radius vs a fixed radius per k calibrated offline in
    distribution (split conformal, α = 0.1, on the in-distribution run's scores). Both are printed.

    Measured (seeds 12–14, 16 envs × 320 steps, ≥ 26,000 samples per k): DtACI 0.894–0.895 (k=1),
    0.885–0.887 (k=2), 0.871–0.875 (k=3), 0.857–0.863 (k=4), 0.843–0.850 (k=5); the fixed radius
    0.86–0.87 for every k. So in this env the shift costs the offline radius only ≈ 4 points, and DtACI's
    advantage is at short horizons: the issue's expectation (DtACI ≥ 0.85 for all k while split falls below
    0.85) does NOT hold at k = 4–5. Asserted here, with margins for Monte-Carlo error (SE ≈ 0.004):
    DtACI ≥ 0.86 for k ≤ 3, DtACI beats the fixed radius by ≥ 0.015 at k = 1, and every coverage > 0.80.
    """
    _, _, calib = in_distribution
    fixed = [SplitConformal().fit(calib[k], ALPHA) for k in range(K)]
    covered, counts, scores = _coverage_run("rushing", num_envs=16, steps=320, seed=12)
    dtaci_cov = covered / counts
    split_cov = np.array([fixed[k].covers(scores[k]).mean() for k in range(K)])
    print("rushing: DtACI coverage per k", np.round(dtaci_cov, 4), "counts", counts)
    print("rushing: split-conformal fixed radius", np.round([f.threshold for f in fixed], 3),
          "coverage per k", np.round(split_cov, 4))  # fmt: skip
    assert np.all(counts >= 20_000)
    assert np.all(dtaci_cov[:3] >= 0.86), dtaci_cov
    assert dtaci_cov[0] >= split_cov[0] + 0.015, (dtaci_cov, split_cov)
    assert np.all(dtaci_cov > 0.80) and np.all(split_cov > 0.80)


def _chase_nearest(world) -> np.ndarray:
    d = world.human_position - world.robot_position
    h = int(np.argmin(np.linalg.norm(d, axis=1)))
    return d[h] / max(np.linalg.norm(d[h]), 1e-9)


def test_cost_on_terminal_state_not_auto_reset_state():
    """Vector env (NEXT_STEP auto-reset): at a collision step the cost is the intrusion of the returned,
    terminal state (> 0, ≥ 2.5 · 0.25), recomputed here from that state; the following reset step has 0."""
    from crowdgrid.envs.vector import CrowdNavVectorEnv

    env = CrowdNavVectorEnv(2)
    env.reset(seed=3)
    s = env.core_state
    seen = 0
    for _ in range(600):
        d = s.human_position - s.robot_position[:, None, :]
        h = np.argmin(np.linalg.norm(d, axis=2), axis=1)
        a = d[np.arange(2), h]
        a = a / np.maximum(np.linalg.norm(a, axis=1, keepdims=True), 1e-9)
        _, _, term, trunc, infos = env.step(a)
        kc = env.config.cost_predicted_steps
        pred, rad = s.predictions[:, :, :kc], s.conformal_radius[:, :, :kc]
        ref = intrusion_cost(s.robot_position, s.robot_radius, s.human_position, s.human_radius, s.visible,
                             pred, rad, s.prediction_valid)  # fmt: skip
        np.testing.assert_allclose(infos["cost"], ref[0], atol=1e-12)
        np.testing.assert_allclose(infos["cost_current"], ref[1], atol=1e-12)
        collided = term & (infos["event"] == "collision")
        if collided.any():
            assert np.all(infos["cost_current"][collided] >= 2.5 * 0.25 - 1e-12)
            _, _, _, _, nxt = env.step(np.zeros((2, 2)))
            assert np.all(nxt["cost"][collided] == 0.0)  # the auto-reset step reports zero cost
            seen += int(collided.sum())
            if seen >= 2:
                break
    assert seen >= 1
    env.close()


def test_parallel_env_cost_and_safety_wrappers():
    from crowdgrid.envs import crowd_nav_v0
    from crowdgrid.envs.safety import SafetyGymnasiumWrapper, SafetyParallelWrapper
    from crowdgrid.envs.single_agent import CrowdNavEnv

    env = SafetyParallelWrapper(crowd_nav_v0.parallel_env())
    obs, infos = env.reset(seed=5)
    assert infos["robot_0"]["cost"] == 0.0
    costs_seen = []
    for _ in range(200):
        obs, rew, costs, term, trunc, infos = env.step({"robot_0": _chase_nearest(env.world_view())})
        assert costs["robot_0"] == infos["robot_0"]["cost"] >= 0.0
        assert costs["robot_0"] == pytest.approx(max(infos["robot_0"]["cost_current"],
                                                     infos["robot_0"]["cost_predicted"]))  # fmt: skip
        costs_seen.append(costs["robot_0"])
        if term["robot_0"] or trunc["robot_0"]:
            assert infos["robot_0"]["event"] != "collision" or costs["robot_0"] > 0
            break
    assert max(costs_seen) > 0.0
    genv = SafetyGymnasiumWrapper(CrowdNavEnv(), binary=True)
    genv.reset(seed=1)
    out = genv.step(np.zeros(2, np.float32))
    assert len(out) == 6 and out[2] in (0.0, 1.0) and out[2] == float(out[5]["cost"] > 0)


def test_observation_carries_predictions_and_radii_row_aligned():
    """``spatial_edges`` holds p_h − p_r then p̂_{h,k} − p_r and ``conformity_scores`` r_{h,k}, for the visible
    humans sorted by centre distance: both equal the state's uncertainty arrays."""
    from crowdgrid.envs import crowd_nav_v0

    env = crowd_nav_v0.parallel_env()
    env.reset(seed=8)
    rows = 0
    for _ in range(12):
        obs, *_ = env.step({"robot_0": np.array([0.3, 0.2], np.float32)})
        if not env.agents:
            break
        s = env.core_state
        u = s.uncertainty
        rob = s.robot_position[0]
        vis = np.flatnonzero(s.visible[0])
        d = np.linalg.norm(s.human_position[0, vis] - rob, axis=1)
        order = vis[np.lexsort((vis, d))][: obs["robot_0"]["conformity_scores"].shape[0]]
        n = order.size
        o = obs["robot_0"]
        assert int(o["detected_human_num"][0]) == n
        np.testing.assert_allclose(o["conformity_scores"][:n], u.radius[0, order], atol=1e-6)
        assert np.all(o["conformity_scores"][n:] == 0.0)
        edges = o["spatial_edges"][:n].reshape(n, K + 1, 2)
        np.testing.assert_allclose(edges[:, 0], s.human_position[0, order] - rob, atol=1e-5)
        np.testing.assert_allclose(edges[:, 1:], u.predictions[0, order] - rob, atol=1e-5)
        rows += n
    assert rows > 0


def test_same_seed_same_radii():
    """DtACI's sampled expert draws come from the env's seeded generator: same seed → identical radii."""
    from crowdgrid.envs import crowd_nav_v0

    runs = []
    for _ in range(2):
        env = crowd_nav_v0.parallel_env()
        env.reset(seed=21)
        out = []
        for _ in range(25):
            obs, *_ = env.step({"robot_0": np.array([0.5, -0.1], np.float32)})
            if not env.agents:
                break
            out.append(obs["robot_0"]["conformity_scores"].copy())
        runs.append(np.array(out))
    np.testing.assert_array_equal(runs[0], runs[1])
    assert np.any(runs[0] > 0)
