"""Use crowdgrid envs from another codebase: Gymnasium, PettingZoo and RLlib registrations by ID.

.venv/bin/python examples/register_elsewhere.py
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pettingzoo

ENV_ID = "crowdgrid/ConstructionSite-v0"


def main() -> None:
    # 1. Gymnasium: the "module:ID" form imports crowdgrid.gridworld, which registers every ID.
    env = gym.make(f"crowdgrid.gridworld:{ENV_ID}")
    obs, info = env.reset(seed=0)
    action = int(np.flatnonzero(obs["action_mask"])[0])  # a legal action
    obs, reward, terminated, truncated, info = env.step(action)
    print("gymnasium:", env.spec.id, "cost", info["cost"])

    # 2. Batched VectorEnv over the numba core.
    vec = gym.make_vec(ENV_ID, num_envs=8, vectorization_mode="vector_entry_point")
    obs, infos = vec.reset(seed=0)
    print("vector:", type(vec.unwrapped).__name__, obs["observation"].shape)

    # 3. PettingZoo registry (parallel and AEC).
    par = pettingzoo.make("parallel", ENV_ID)
    par.reset(seed=0)
    print("pettingzoo:", par.possible_agents)

    # 4. RLlib: register every ID with ray.tune.register_env (imports Ray only here), then build PPO.
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    from crowdgrid.policies.modules import MaskedGridModule
    from crowdgrid.policies.registration import register_rllib

    register_rllib()
    config = (
        PPOConfig()
        .environment(ENV_ID, env_config={"p_h": 0.3})
        .env_runners(
            num_env_runners=0, num_envs_per_env_runner=8, gym_env_vectorize_mode="vector_entry_point"
        )
        .rl_module(rl_module_spec=RLModuleSpec(module_class=MaskedGridModule, model_config={"hidden": [64]}))
        .training(train_batch_size_per_learner=512, minibatch_size=256, num_epochs=1)
    )
    import ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    algo = config.build_algo()
    result = algo.train()
    print("rllib: return", result["env_runners"].get("episode_return_mean"))
    algo.stop()
    ray.shutdown()


if __name__ == "__main__":
    main()
