"""Safety-Gymnasium-style 6-tuple views of crowdgrid envs.

crowdgrid's envs keep the standard 5-tuple and put the safety cost in ``info["cost"]`` (Safety-Gymnasium's
``calculate_cost`` convention, as its converter does). These thin wrappers return the cost as its own slot:

* :class:`SafetyGymnasiumWrapper` — ``gymnasium.Env``: ``step(a) -> (obs, reward, cost, terminated,
  truncated, info)``, as ``safety_gymnasium`` envs do;
* :class:`SafetyParallelWrapper` — PettingZoo ``ParallelEnv``: ``step(actions) -> (obs, rewards, costs,
  terminations, truncations, infos)``, dicts keyed by agent (Safety-Gymnasium's multi-agent form).

``binary=True`` turns the cost into the indicator 1{cost > 0}. No dependency on Safety-Gymnasium (it pins old
gymnasium/mujoco versions).
"""

from __future__ import annotations

from typing import Any

import gymnasium

__all__ = ["SafetyGymnasiumWrapper", "SafetyParallelWrapper", "cost_of"]


def cost_of(info: dict[str, Any], binary: bool = False) -> float:
    """The step cost in ``info`` (0 when absent), optionally as an indicator."""
    c = float(info.get("cost", 0.0))
    return float(c > 0.0) if binary else c


class SafetyGymnasiumWrapper(gymnasium.Wrapper):
    """Single-agent 6-tuple: ``(obs, reward, cost, terminated, truncated, info)``."""

    def __init__(self, env: gymnasium.Env, binary: bool = False) -> None:
        super().__init__(env)
        self.binary = bool(binary)

    def step(self, action):  # type: ignore[override]
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, cost_of(info, self.binary), terminated, truncated, info


class SafetyParallelWrapper:
    """PettingZoo ParallelEnv 6-tuple: ``(obs, rewards, costs, terminations, truncations, infos)``.

    Other attributes (``agents``, spaces, ``render``, ``world_view`` ...) are forwarded to the wrapped env.
    """

    def __init__(self, env: Any, binary: bool = False) -> None:
        self.env = env
        self.binary = bool(binary)

    def __getattr__(self, name: str) -> Any:
        if name in ("env", "binary"):
            raise AttributeError(name)
        return getattr(self.env, name)

    def reset(self, seed: int | None = None, options: dict | None = None):
        return self.env.reset(seed=seed, options=options)

    def step(self, actions: dict):
        obs, rewards, terminations, truncations, infos = self.env.step(actions)
        costs = {agent: cost_of(info, self.binary) for agent, info in infos.items()}
        return obs, rewards, costs, terminations, truncations, infos

    def close(self) -> None:
        self.env.close()
