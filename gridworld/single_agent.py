"""Single-robot Gymnasium view of the construction site (``gymnasium.make("crowdgrid/ConstructionSite-v0")``).

A B = 1 shell over :class:`~crowdgrid.gridworld.sim.GridCore` with the same spaces, rules and infos as
``robot_0`` in :mod:`crowdgrid.gridworld.env` (whose docstring is the full description). The human and the
obstacle are scripted (``expose_human`` / ``expose_obstacle`` are rejected here).

Observation ``Dict({"observation": Box(0, 1, (H, W, L), float32), "action_mask": Box(0, 1, (5,), int8)})``,
action ``Discrete(5)``; ``info`` has ``cost`` (float), ``action_mask``, ``collision``, ``masked_move`` and,
at the episode end, ``episode`` = dict(success, steps, collisions, masked_moves, illegal, return).
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from crowdgrid.gridworld.config import GridConfig
from crowdgrid.gridworld.env import to_action
from crowdgrid.gridworld.sim import GridCore
from crowdgrid.gridworld.state import STEP_COLLISION, STEP_MASKED, TERMINATED, TRUNCATED

__all__ = ["ConstructionSiteEnv"]


class ConstructionSiteEnv(gymnasium.Env):
    """The construction site for one learned robot (see module docstring)."""

    metadata = {"render_modes": ["human", "ansi", "rgb_array"], "render_fps": 4}

    def __init__(self, **config: Any) -> None:
        self.config = GridConfig.from_kwargs(**config)
        if self.config.expose_human or self.config.expose_obstacle:
            raise ValueError("expose_human / expose_obstacle need the PettingZoo env (construction_site_v0)")
        self.render_mode = self.config.render_mode
        self._core = GridCore(self.config, 1)
        grid = spaces.Box(0.0, 1.0, self._core.obs_shape, np.float32)
        self._box = self.config.box_observation
        self.observation_space = (
            grid
            if self._box
            else spaces.Dict({"observation": grid, "action_mask": spaces.Box(0, 1, (5,), np.int8)})
        )
        self.action_space = spaces.Discrete(5)
        self._seeded = False
        self._done = True

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None or not self._seeded:
            self._core.seed(0, self.np_random)
            self._seeded = True
        self._core.reset()
        self._done = False
        obs = self._obs()
        info = {
            "cost": 0.0,
            "action_mask": self._core.masks[0, 0].copy(),
            "collision": False,
            "masked_move": False,
        }
        if self.render_mode == "human":
            self.render()
        return obs, info

    def step(self, action: Any):
        if self._done:
            raise ValueError("step() called on a finished episode; call reset() first")
        core = self._core
        a = to_action("robot_0", action)
        if self.config.strict_masks and not core.masks[0, 0, a]:
            raise ValueError(f"action {a} of robot_0 is masked (strict_masks=True); mask {core.masks[0, 0]}")
        core.actions[0, 0] = a
        core.step(autoreset=False)
        ints = core.state.ints[0]
        terminated, truncated = bool(ints[TERMINATED]), bool(ints[TRUNCATED])
        obs = self._obs()
        info = {
            "cost": float(core.cost[0]),
            "action_mask": core.masks[0, 0].copy(),
            "collision": bool(ints[STEP_COLLISION]),
            "masked_move": bool(ints[STEP_MASKED]),
        }
        if terminated or truncated:
            info["episode"] = core.episode_metrics(0)
            self._done = True
        if self.render_mode == "human":
            self.render()
        return obs, float(core.reward[0]), terminated, truncated, info

    def _obs(self) -> Any:
        core = self._core
        if self._box:
            return core.view[0].reshape(core.obs_shape).copy()
        return {
            "observation": core.view[0].reshape(core.obs_shape).copy(),
            "action_mask": core.masks[0, 0].copy(),
        }

    @property
    def grid_state(self):
        """The core's :class:`~crowdgrid.gridworld.state.GridState` (B = 1)."""
        return self._core.state

    def render(self):
        from crowdgrid.gridworld.viewer import render_mode_frame

        return render_mode_frame(self._core.state, self.render_mode)
