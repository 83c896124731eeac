"""Fixtures of the RLlib tests: the tiny masked grid, configs/learners built without Ray, one Ray session.

The suite-wide ``tests/conftest.py`` has already pointed ``HOME`` / ``RAY_TMPDIR`` at a temp dir before any
Ray import. Unit tests build EnvRunners and Learners in-process (no ``ray.init``, spec ``rllib.md`` §10);
only the smoke tests use the session-wide ``ray_session`` fixture.
"""

from __future__ import annotations

import os
import sys

import pytest

sys.path.insert(0, os.path.dirname(__file__))

pytest.importorskip("ray.rllib")
pytest.importorskip("torch")

from tiny_grid import TinyGridEnv, TinyGridVectorEnv  # noqa: E402

TINY_ENV = "crowdgrid-tests/TinyGrid"


def register_tiny() -> str:
    from ray.tune.registry import register_env

    def create(cfg):
        kwargs = {k: v for k, v in dict(cfg).items() if k in ("max_steps", "hazard")}
        if "num_envs" in cfg:
            return TinyGridVectorEnv(int(cfg["num_envs"]), **kwargs)
        return TinyGridEnv(**kwargs)

    register_env(TINY_ENV, create)
    return TINY_ENV


def tiny_config(algo: str = "ppo-lag", num_envs: int = 4, batch: int = 200, **lagrange):
    """A tiny PPO / PPO-Lag config on the tiny grid (VectorEnv path, 0 runners, small MLP)."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    from crowdgrid.policies.modules import MaskedGridModule
    from crowdgrid.policies.ppo_lag import EpisodeCostCallback, ppo_lag_config

    register_tiny()
    cfg = ppo_lag_config(**lagrange) if algo == "ppo-lag" else PPOConfig().callbacks(EpisodeCostCallback)
    return (
        cfg.environment(TINY_ENV, env_config={"max_steps": 8})
        .env_runners(
            num_env_runners=0, num_envs_per_env_runner=num_envs, gym_env_vectorize_mode="vector_entry_point"
        )
        .training(
            train_batch_size_per_learner=batch, minibatch_size=batch // 2, num_epochs=1, lr=1e-3, lambda_=0.95
        )
        .rl_module(rl_module_spec=RLModuleSpec(module_class=MaskedGridModule, model_config={"hidden": (16,)}))
        .learners(num_learners=0)
        .debugging(seed=0)
    )


@pytest.fixture(scope="session")
def ray_session():
    import ray

    if not ray.is_initialized():
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()
