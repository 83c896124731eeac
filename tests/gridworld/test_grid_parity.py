"""The batched core behind the VectorEnv plays exactly the PettingZoo env's episodes (same seeds)."""

from __future__ import annotations

import numpy as np
import pytest

from crowdgrid.gridworld import construction_site_v0
from crowdgrid.gridworld.single_agent import ConstructionSiteEnv
from crowdgrid.gridworld.vector import ConstructionSiteVectorEnv

CONFIGS = [
    {},
    dict(obstacle=True, p_h=0.3, p_o=0.3),
    dict(task="transport", p_h=0.3),
]


@pytest.mark.parametrize("config", CONFIGS)
def test_vector_env_matches_pettingzoo_env_step_for_step(config):
    B, seed, steps = 6, 100, 150
    venv = ConstructionSiteVectorEnv(B, **config)
    envs = [construction_site_v0.parallel_env(**config) for _ in range(B)]
    vobs, _ = venv.reset(seed=seed)
    obs = [e.reset(seed=seed + i)[0]["robot_0"] for i, e in enumerate(envs)]
    rng = np.random.default_rng(0)
    pending_reset = [False] * B
    episodes = 0
    for _ in range(steps):
        for i in range(B):
            np.testing.assert_array_equal(vobs["observation"][i], obs[i]["observation"])
            np.testing.assert_array_equal(vobs["action_mask"][i], obs[i]["action_mask"])
        actions = np.array(
            [rng.choice(np.flatnonzero(o["action_mask"])) if o["action_mask"].any() else 4 for o in obs]
        )
        actions[rng.random(B) < 0.1] = rng.integers(0, 5)  # some masked actions too
        vobs, vrew, vterm, vtrunc, vinfo = venv.step(actions)
        for i, env in enumerate(envs):
            if pending_reset[i]:  # NEXT_STEP autoreset: this vector step was the reset
                obs[i] = env.reset()[0]["robot_0"]  # seedless reset continues the env's own stream
                pending_reset[i] = False
                assert vrew[i] == 0.0 and not vterm[i] and not vtrunc[i]
                continue
            o, r, te, tr, inf = env.step({"robot_0": int(actions[i])})
            obs[i] = o["robot_0"]
            assert vrew[i] == r["robot_0"]
            assert vterm[i] == te["robot_0"] and vtrunc[i] == tr["robot_0"]
            assert vinfo["cost"][i] == inf["robot_0"]["cost"]
            if te["robot_0"] or tr["robot_0"]:
                ep = inf["robot_0"]["episode"]
                assert vinfo["_episode"][i]
                for key in ("success", "steps", "collisions", "masked_moves", "illegal", "return"):
                    assert vinfo["episode"][key][i] == ep[key]
                pending_reset[i] = True
                episodes += 1
    assert episodes >= B  # several autoresets were exercised


def test_single_agent_env_matches_pettingzoo_env():
    config = dict(obstacle=True, p_h=0.3, p_o=0.3)
    genv = ConstructionSiteEnv(**config)
    penv = construction_site_v0.parallel_env(**config)
    gobs, _ = genv.reset(seed=5)
    pobs = penv.reset(seed=5)[0]["robot_0"]
    rng = np.random.default_rng(1)
    for _ in range(200):
        np.testing.assert_array_equal(gobs["observation"], pobs["observation"])
        a = int(rng.integers(5))
        gobs, gr, gte, gtr, ginfo = genv.step(a)
        po, pr, pte, ptr, pinfo = penv.step({"robot_0": a})
        pobs = po["robot_0"]
        assert gr == pr["robot_0"] and gte == pte["robot_0"] and gtr == ptr["robot_0"]
        assert ginfo["cost"] == pinfo["robot_0"]["cost"]
        if gte or gtr:
            assert ginfo["episode"] == pinfo["robot_0"]["episode"]
            gobs, _ = genv.reset()
            pobs = penv.reset()[0]["robot_0"]


def test_same_seed_same_episode_different_seed_differs():
    a = construction_site_v0.parallel_env(obstacle=True, p_h=0.3, p_o=0.3)
    b = construction_site_v0.parallel_env(obstacle=True, p_h=0.3, p_o=0.3)
    oa, ob = a.reset(seed=42)[0], b.reset(seed=42)[0]
    np.testing.assert_array_equal(oa["robot_0"]["observation"], ob["robot_0"]["observation"])
    starts = {a.reset(seed=s)[0]["robot_0"]["observation"].tobytes() for s in range(20)}
    assert len(starts) > 15
