"""One tiny training iteration of every registered preset through the real learner classes.

Each preset keeps everything it sets (lr and entropy schedules, the Lagrangian settings, the env view, the
module class) and only shrinks the sizes: 2 sub-envs, a 64-step (grid) or 16-step (crowd) batch, a small
module, 1 epoch. The algorithm is the one the preset is meant for (grid: ``ppo-lag`` when it has Lagrangian
settings; crowd: :data:`~crowdgrid.policies.crowd_presets.CROWD_ALGOS`), plus the schedule preset under
PPO-Lagrangian, whose cost critic has its own optimizer. So no preset can break unseen in ``make demo`` or
``crowdgrid train``.

The modules are built through RLlib's keyword constructor only: the deprecated ``RLModule(config=...)``
fallback of ``RLModuleSpec.build`` (taken when a module's constructor raises ``AttributeError``) raises here.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from crowdgrid.policies.presets import Preset, get_preset, preset_names

pytestmark = pytest.mark.rllib

GRID = "crowdgrid/ConstructionSite-v0"
OBSTACLE = "crowdgrid/ConstructionSiteObstacle-v0"
CROWD = "crowdgrid/CrowdNav-v0"

CROWD_SIZES = {
    "embed_dim": 8,
    "num_heads": 2,
    "human_hiddens": [8],
    "robot_hiddens": [8],
    "gru_hidden": 8,
    "head_hiddens": [8],
    "cost_embed_dim": 4,
    "cost_hiddens": [4],
}


def intended_algo(preset: Preset) -> str:
    if preset.family == "crowd":
        from crowdgrid.policies.crowd_presets import CROWD_ALGOS

        return CROWD_ALGOS[preset.name]
    return "ppo-lag" if preset.lagrange else "ppo"


def env_for(preset: Preset, algo: str) -> str:
    if preset.family == "crowd":
        return CROWD
    return OBSTACLE if algo == "ppo-lag" else GRID


def tiny(preset: Preset) -> Preset:
    """``preset`` with tiny sizes and everything else (schedules, Lagrangian, env view, module) kept."""
    if preset.family == "crowd":
        fragment, minibatches = 8, 1  # one fragment per sub-env and iteration, as the crowd presets
        model = {**preset.model_config, **CROWD_SIZES, "max_seq_len": fragment + 1}
        env_config = {**preset.env_config, "num_humans": 3, "max_steps": 12}
    else:
        fragment, minibatches = 32, 2
        model = {**preset.model_config, "hidden": (8,)}
        if "conv_filters" in model:
            model["conv_filters"] = (4,)
        env_config = dict(preset.env_config)
    batch = 2 * fragment
    return preset.replace(
        env_config=env_config,
        model_config=model,
        num_env_runners=0,
        num_envs_per_env_runner=2,
        train_batch_size=batch,
        minibatch_size=batch // minibatches,
        num_epochs=1,
        checkpoint_every=0,
    )


def schedule_value(value: float | list[list[float]], step: float) -> float:
    """RLlib's piecewise-linear schedule (last value held) at env step ``step``."""
    if isinstance(value, (int, float)):
        return float(value)
    steps, values = zip(*value)
    return float(np.interp(step, steps, values))


CASES = [(name, intended_algo(get_preset(name))) for name in preset_names()]
CASES.append(("grid-v3", "ppo-lag"))  # lr + entropy schedules with PPO-Lag's two optimizers


def test_every_registered_preset_has_a_case():
    names = {name for name, _ in CASES}
    assert names == set(preset_names())
    assert {"grid-v3", "ours", "rl_no_aci", "grid-lag-v3", "tiny"} <= names
    assert any(isinstance(get_preset(n).lr, list) for n in names)  # the schedule path is covered
    assert any(isinstance(get_preset(n).entropy_coeff, list) for n in names)


@pytest.mark.parametrize(("name", "algo"), CASES, ids=[f"{n}-{a}" for n, a in CASES])
def test_one_tiny_iteration(ray_session, monkeypatch, name, algo):
    import torch
    from ray.rllib.core import DEFAULT_MODULE_ID
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    from crowdgrid.policies.fast_learner import FastPPOTorchLearner
    from crowdgrid.policies.ppo_lag import PPOLagLearner
    from crowdgrid.policies.train import build_config, flatten_result

    def no_deprecated_path(self):
        raise AssertionError(f"{self.module_class} was built through the deprecated RLModule(config=...)")

    monkeypatch.setattr(RLModuleSpec, "get_rl_module_config", no_deprecated_path)
    preset = tiny(get_preset(name))
    algorithm = build_config(env_for(preset, algo), algo, preset, seed=0).build_algo()
    try:
        learner = algorithm.learner_group._learner
        assert type(learner) is (PPOLagLearner if algo == "ppo-lag" else FastPPOTorchLearner)
        module = learner.module[DEFAULT_MODULE_ID]
        before = {k: v.detach().clone() for k, v in module.state_dict().items()}
        result = algorithm.train()
        row = flatten_result(result)
        optimizers = {
            opt_name: learner.get_optimizer(DEFAULT_MODULE_ID, opt_name)
            for opt_name in ("default_optimizer", "cost_critic")
            if f"{DEFAULT_MODULE_ID}_{opt_name}" in learner._named_optimizers
        }
        after = module.state_dict()
    finally:
        algorithm.stop()

    steps = row["timesteps"]
    assert steps >= preset.train_batch_size
    for key in ("policy_loss", "vf_loss", "entropy"):
        assert math.isfinite(row[key]), (key, row)
    if algo == "ppo-lag":
        assert math.isfinite(row["cvf_loss"]) and math.isfinite(row["lambda"])
    assert any(not torch.equal(before[k], after[k]) for k in before), "no parameter moved"

    # The scheduled values after the update: RLlib sets them from the lifetime env steps.
    metrics = result["learners"][DEFAULT_MODULE_ID]
    expected_entropy = schedule_value(preset.entropy_coeff, steps)
    assert metrics["curr_entropy_coeff"] == pytest.approx(expected_entropy, rel=1e-5, abs=1e-12)
    expected_lr = schedule_value(preset.lr, steps)
    lr = optimizers["default_optimizer"].param_groups[0]["lr"]
    assert type(lr) is float and lr == pytest.approx(expected_lr, rel=1e-5)
    if algo == "ppo-lag" and "cost_critic" in optimizers:
        cost_lr = optimizers["cost_critic"].param_groups[0]["lr"]
        own = (preset.lagrange or {}).get("cost_lr")
        assert type(cost_lr) is float
        assert cost_lr == pytest.approx(0.5 * expected_lr if own is None else own, rel=1e-5)
    else:
        assert algo == "ppo", "PPO-Lag modules here all have a separate cost critic"
