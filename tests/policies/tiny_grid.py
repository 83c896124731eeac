"""A throwaway 5x5 masked grid for the RLlib unit tests (independent of the real grid world).

Robot and object on random distinct cells of a 5x5 grid; actions 0 left, 1 right, 2 up, 3 down, 4 connect.
Moves off the grid or onto the object are masked; ``connect`` is legal only next to the object and ends the
episode with +1. Every step costs -0.01; entering a hazard cell (the middle row, except where the object is)
gives ``info["cost"] = 1``. Truncated after ``max_steps``.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv

SIZE = 5
MOVES = ((-1, 0), (1, 0), (0, -1), (0, 1))  # (dx, dy) for left, right, up, down


def _spaces() -> tuple[gym.spaces.Dict, gym.spaces.Discrete]:
    obs = gym.spaces.Dict(
        {
            "observation": gym.spaces.Box(0.0, 1.0, (SIZE, SIZE, 3), np.float32),
            "action_mask": gym.spaces.Box(0, 1, (5,), np.int8),
        }
    )
    return obs, gym.spaces.Discrete(5)


class TinyGridEnv(gym.Env):
    metadata = {"render_modes": []}

    def __init__(self, max_steps: int = 20, hazard: bool = True) -> None:
        self.observation_space, self.action_space = _spaces()
        self.max_steps = max_steps
        self.hazard = hazard
        self.robot = np.zeros(2, np.int64)
        self.object = np.zeros(2, np.int64)
        self.t = 0
        self.costs = 0.0
        self.illegal = 0

    def _mask(self) -> np.ndarray:
        mask = np.zeros(5, np.int8)
        for a, (dx, dy) in enumerate(MOVES):
            x, y = self.robot[0] + dx, self.robot[1] + dy
            if 0 <= x < SIZE and 0 <= y < SIZE and not (x == self.object[0] and y == self.object[1]):
                mask[a] = 1
        mask[4] = int(np.abs(self.robot - self.object).sum() == 1)
        return mask

    def _obs(self) -> dict[str, np.ndarray]:
        grid = np.zeros((SIZE, SIZE, 3), np.float32)
        grid[self.robot[1], self.robot[0], 0] = 1
        grid[self.object[1], self.object[0], 1] = 1
        if self.hazard:
            grid[SIZE // 2, :, 2] = 1
        return {"observation": grid, "action_mask": self._mask()}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        cells = self.np_random.choice(SIZE * SIZE, size=2, replace=False)
        self.robot = np.array([cells[0] % SIZE, cells[0] // SIZE])
        self.object = np.array([cells[1] % SIZE, cells[1] // SIZE])
        self.t, self.costs, self.illegal = 0, 0.0, 0
        obs = self._obs()
        return obs, {"cost": 0.0, "action_mask": obs["action_mask"]}

    def step(self, action):
        action = int(action)
        mask = self._mask()
        self.t += 1
        reward, cost, terminated = -0.01, 0.0, False
        if not mask[action]:
            reward -= 0.05
            self.illegal += 1
        elif action == 4:
            reward += 1.0
            terminated = True
        else:
            self.robot = self.robot + np.array(MOVES[action])
            if self.hazard and self.robot[1] == SIZE // 2:
                cost = 1.0
        self.costs += cost
        truncated = not terminated and self.t >= self.max_steps
        obs = self._obs()
        info = {"cost": cost, "action_mask": obs["action_mask"]}
        if terminated or truncated:
            info["episode"] = {"success": float(terminated), "steps": self.t, "illegal": self.illegal}
        return obs, reward, terminated, truncated, info


class TinyGridVectorEnv(VectorEnv):
    """B TinyGridEnvs behind the VectorEnv API (NEXT_STEP autoreset, infos as a dict of arrays)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int, **kwargs) -> None:
        self.num_envs = num_envs
        self.envs = [TinyGridEnv(**kwargs) for _ in range(num_envs)]
        self.single_observation_space, self.single_action_space = _spaces()
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, num_envs)
        self._done = np.zeros(num_envs, bool)

    def _stack(self, obs_list):
        return {k: np.stack([o[k] for o in obs_list]) for k in obs_list[0]}

    def reset(self, *, seed=None, options=None):
        seeds = [None] * self.num_envs if seed is None else [seed + i for i in range(self.num_envs)]
        out = [e.reset(seed=s) for e, s in zip(self.envs, seeds)]
        self._done[:] = False
        return self._stack([o for o, _ in out]), {"cost": np.zeros(self.num_envs, np.float32)}

    def step(self, actions):
        obs, rew = [], np.zeros(self.num_envs)
        term, trunc = np.zeros(self.num_envs, bool), np.zeros(self.num_envs, bool)
        cost = np.zeros(self.num_envs, np.float32)
        success = np.zeros(self.num_envs)
        has_ep = np.zeros(self.num_envs, bool)
        for i, e in enumerate(self.envs):
            if self._done[i]:
                o, _ = e.reset()
            else:
                o, rew[i], term[i], trunc[i], info = e.step(actions[i])
                cost[i] = info["cost"]
                if "episode" in info:
                    success[i] = info["episode"]["success"]
                    has_ep[i] = True
            obs.append(o)
        self._done = term | trunc
        infos = {
            "cost": cost,
            "_cost": np.ones(self.num_envs, bool),
            "episode": {"success": success},
            "_episode": has_ep,
        }
        return self._stack(obs), rew, term, trunc, infos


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
