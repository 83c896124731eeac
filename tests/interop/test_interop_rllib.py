"""A stock RLlib PPO with its default RLModule (no crowdgrid module, connector or setting) trains one
iteration on the flat options of both envs: the grid's ``box_observation`` + ``flat_observation`` and
the crowd's ``obs_mode="flat"`` with its bounded action space."""

from __future__ import annotations

import math

import pytest

pytestmark = pytest.mark.rllib
pytest.importorskip("ray.rllib")
pytest.importorskip("torch")


@pytest.fixture(scope="module")
def ray_here():
    import ray

    started = not ray.is_initialized()
    if started:
        ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    yield ray
    if started:
        ray.shutdown()


@pytest.mark.parametrize(
    "env_id, env_config",
    [
        ("crowdgrid/ConstructionSite-v0", {"box_observation": True, "flat_observation": True}),
        ("crowdgrid/CrowdNav-v0", {"obs_mode": "flat", "num_humans": 4, "max_steps": 40}),
    ],
    ids=["grid", "crowd"],
)
def test_stock_ppo_trains_one_iteration(ray_here, env_id, env_config):
    from ray.rllib.algorithms.ppo import PPOConfig

    from crowdgrid.policies.registration import register_rllib

    register_rllib()
    config = (
        PPOConfig()
        .environment(env_id, env_config=env_config)
        .env_runners(num_env_runners=0, num_envs_per_env_runner=1)
        .training(train_batch_size_per_learner=128, minibatch_size=64, num_epochs=1)
        .debugging(seed=0)
    )
    algo = config.build_algo()
    try:
        result = algo.train()
    finally:
        algo.stop()
    assert result["training_iteration"] == 1
    assert result["num_env_steps_sampled_lifetime"] >= 128
    learner = result["learners"]["default_policy"]
    assert math.isfinite(float(learner["total_loss"]))
