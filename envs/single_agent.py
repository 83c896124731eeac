"""Gymnasium single-robot view of the crowd env (``gymnasium.make("crowdgrid/CrowdNav-v0")``).

A thin shell over :class:`crowdgrid.envs.env.CrowdNavParallelEnv` (a B = 1 shell over the batched core):
same observation (Dict or flat, ``obs_mode``), action ``Box(-v_pref, v_pref, (2,), float32)`` (see
``bounded_actions``) norm-rescaled to
v_pref, reward, termination/truncation and info keys (``cost``, ``cost_current``, ``cost_predicted``,
``event``, ``min_distance``, at episode end ``episode``). The ParallelEnv docstring is the spec page.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np

from crowdgrid.envs.config import CrowdConfig
from crowdgrid.envs.env import ROBOT, CrowdNavParallelEnv

__all__ = ["CrowdNavEnv"]


class CrowdNavEnv(gymnasium.Env):
    """Single-robot ``gymnasium.Env`` of the crowd task (keywords as ``crowd_nav_v0.parallel_env``)."""

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 4}

    def __init__(self, config: CrowdConfig | None = None, *, render_mode: str | None = None, **kwargs: Any):
        self._env = CrowdNavParallelEnv(config, render_mode=render_mode, **kwargs)
        if self._env.config.num_human_agents:
            raise ValueError("CrowdNavEnv is single-agent: num_human_agents must be 0")
        self.config = self._env.config
        self.render_mode = render_mode
        self.observation_space = self._env.observation_space(ROBOT)
        self.action_space = self._env.action_space(ROBOT)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[Any, dict]:
        super().reset(seed=seed)
        obs, infos = self._env.reset(seed=seed, options=options)
        return obs[ROBOT], infos[ROBOT]

    def step(self, action: np.ndarray) -> tuple[Any, float, bool, bool, dict]:
        if not self._env.agents:
            raise ValueError("step() called after the episode ended; call reset()")
        obs, rewards, terms, truncs, infos = self._env.step({ROBOT: action})
        return obs[ROBOT], rewards[ROBOT], terms[ROBOT], truncs[ROBOT], infos[ROBOT]

    def world_view(self):
        """Ground-truth snapshot (see :meth:`CrowdNavParallelEnv.world_view`)."""
        return self._env.world_view()

    def state(self) -> np.ndarray:
        """Global state array (see :meth:`CrowdNavParallelEnv.state`)."""
        return self._env.state()

    @property
    def parallel_env(self) -> CrowdNavParallelEnv:
        """The wrapped PettingZoo env."""
        return self._env

    def render(self) -> np.ndarray | None:
        return self._env.render()

    def close(self) -> None:
        self._env.close()
