"""Shipped crowd checkpoints: they load by name, are small, and evaluate deterministically on fixed seeds."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip("ray.rllib")
pytest.importorskip("torch")

from crowdgrid.policies.crowd_module import CrowdAttentionGRUModule  # noqa: E402
from crowdgrid.policies.evaluate import load_pretrained  # noqa: E402
from crowdgrid.policies.pretrained import available, info, resolve  # noqa: E402

pytestmark = pytest.mark.rllib

SHIPPED = ("ours-cv", "rl_aci-cv", "rl_no_aci-cv")


def test_shipped_names_resolve_and_are_small():
    assert set(SHIPPED) <= set(available())
    for name in SHIPPED:
        path = resolve(f"pretrained:{name}")
        size = sum(f.stat().st_size for f in path.iterdir() if f.is_file())
        assert size < 2_000_000, (name, size)
        meta = info(name)
        assert meta["preset"] == name.removesuffix("-cv")
        assert meta["timesteps"] > 0 and "examples/train_crowd.py" in meta["command"]
        assert f"--seed {meta['seed']} " in meta["command"]  # the recorded seed is the one trained with
    with pytest.raises(ValueError, match="available"):
        resolve("pretrained:no-such-policy")


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_checkpoint_evaluates_deterministically(name):
    from crowdgrid.policies.evaluate import evaluate_policy, load_policy

    label, policy = load_policy(f"pretrained:{name}", "crowdgrid/CrowdNav-v0")
    assert isinstance(policy.module, CrowdAttentionGRUModule)
    assert policy.module.use_radii == (name != "rl_no_aci-cv")  # RL w/o ACI: predictions only
    env_config = info(name)["env_config"]
    runs = []
    for _ in range(2):  # a fresh load each time: nothing may depend on leftover state
        pol = load_pretrained(name)
        res = evaluate_policy("crowdgrid/CrowdNav-v0", pol, seeds=(3,), episodes=2, env_config=env_config)
        runs.append([dataclasses.asdict(r) for r in res.records])
    assert runs[0] == runs[1]
    assert len(runs[0]) == 2 and all(r["outcome"] in ("success", "collision", "timeout") for r in runs[0])
    # The greedy action on one observation is a finite (2,) vector, identical across calls after reset.
    from crowdgrid.envs.single_agent import CrowdNavEnv

    env = CrowdNavEnv(**env_config)
    obs, _ = env.reset(seed=11)
    policy.reset(seed=0)
    a1 = policy.act(obs)
    policy.reset(seed=0)
    a2 = policy.act(obs)
    env.close()
    assert a1.shape == (2,) and np.all(np.isfinite(a1)) and np.array_equal(a1, a2)
