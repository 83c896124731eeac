"""Batched construction sites behind ``gymnasium.vector.VectorEnv`` (vectorised training).

``ConstructionSiteVectorEnv(num_envs, **config)`` steps B sites in one Numba call of the same core as the
PettingZoo env (:mod:`crowdgrid.gridworld.sim`), so sub-env ``i`` reset with seed ``s + i`` plays exactly the
episode of ``construction_site_v0.parallel_env`` reset with seed ``s + i`` (tested).

* ``metadata["autoreset_mode"] = AutoresetMode.NEXT_STEP``: the step after an episode ends resets that
  sub-env (reward 0, not terminated/truncated, the reset observation).
* Observation: dict of batched arrays ``observation`` (B, H, W, L) float32, ``action_mask`` (B, 5) int8;
  action: (B,) ints in 0..4 (``MultiDiscrete``).
* infos: ``cost`` (B,) float32, ``action_mask`` (B, 5), ``collision`` / ``masked_move`` (B,) bool every
  step; on a step where some episode ends also ``episode``, the episode records of the PettingZoo env's
  ``info["episode"]`` (``success``, ``steps``, ``collisions``, ``masked_moves``, ``illegal``, ``return``)
  as (B,) arrays, with Gymnasium's ``_episode`` mask marking the ended sub-envs.
* ``reset(seed=int)``: sub-env ``i`` gets seed ``seed + i``; a list gives one seed per sub-env;
  ``options={"reset_mask": (B,) bool}`` resets only those sub-envs.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from crowdgrid.gridworld.config import GridConfig
from crowdgrid.gridworld.sim import GridCore
from crowdgrid.gridworld.state import (
    STEP_COLLISION,
    STEP_MASKED,
    TERMINATED,
    TRUNCATED,
)

__all__ = ["ConstructionSiteVectorEnv"]


class ConstructionSiteVectorEnv(VectorEnv):
    """B construction sites for one learned robot each (see module docstring)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": ["rgb_array", "ansi"]}

    def __init__(self, num_envs: int, **config: Any) -> None:
        self.config = GridConfig.from_kwargs(**config)
        if self.config.expose_human or self.config.expose_obstacle:
            raise ValueError("expose_human / expose_obstacle need the PettingZoo env (construction_site_v0)")
        if self.config.render_mode not in (None, "rgb_array", "ansi"):
            raise ValueError(f"render_mode {self.config.render_mode!r} is not supported by the vector env")
        self.render_mode = self.config.render_mode
        self._core = GridCore(self.config, num_envs)
        self.num_envs = num_envs
        grid = spaces.Box(0.0, 1.0, self._core.obs_shape, np.float32)
        self._box = self.config.box_observation
        self.single_observation_space = (
            grid
            if self._box
            else spaces.Dict({"observation": grid, "action_mask": spaces.Box(0, 1, (5,), np.int8)})
        )
        self.single_action_space = spaces.Discrete(5)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._seeded = False
        self._arange = np.arange(num_envs)

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        core = self._core
        n = self.num_envs
        mask = np.ones(n, dtype=np.bool_)
        if options and "reset_mask" in options:
            mask = np.asarray(options["reset_mask"], dtype=np.bool_)
            if mask.shape != (n,):
                raise ValueError(f"options['reset_mask'] must have shape ({n},), got {mask.shape}")
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"seed list must have {n} entries, got {len(seeds)}")
        for i in range(n):
            if mask[i] and (seeds[i] is not None or not self._seeded):
                generator, _ = seeding.np_random(seeds[i])
                core.seed(i, generator)
        self._seeded = True
        core.reset(mask)
        obs = self._obs()
        infos = {
            "cost": np.zeros(n, dtype=np.float32),
            "action_mask": core.masks[:, 0].copy(),
            "collision": np.zeros(n, dtype=np.bool_),
            "masked_move": np.zeros(n, dtype=np.bool_),
        }
        return obs, infos

    def step(self, actions: Any):
        core = self._core
        a = np.asarray(actions)
        if a.shape != (self.num_envs,) or not (np.issubdtype(a.dtype, np.integer) and a.dtype != np.bool_):
            raise ValueError(
                f"actions must be an int array of shape ({self.num_envs},), got {a.dtype} {a.shape}"
            )
        if a.min() < 0 or a.max() > 4:
            bad = np.flatnonzero((a < 0) | (a > 4))
            raise ValueError(f"actions must be in 0..4; sub-env(s) {bad.tolist()} got {a[bad].tolist()}")
        ints = core.state.ints
        if self.config.strict_masks:
            live = (ints[:, TERMINATED] == 0) & (ints[:, TRUNCATED] == 0)
            bad = np.flatnonzero(live & (core.masks[self._arange, 0, a] == 0))
            if bad.size:
                raise ValueError(f"masked actions (strict_masks=True) in sub-env(s) {bad.tolist()}")
        core.actions[:, 0] = a
        core.step(autoreset=True)
        terminated = ints[:, TERMINATED].astype(np.bool_)
        truncated = ints[:, TRUNCATED].astype(np.bool_)
        obs = self._obs()
        infos: dict[str, Any] = {
            "cost": core.cost.copy(),
            "action_mask": core.masks[:, 0].copy(),
            "collision": ints[:, STEP_COLLISION].astype(np.bool_),
            "masked_move": ints[:, STEP_MASKED].astype(np.bool_),
        }
        done = terminated | truncated
        if done.any():
            infos["episode"] = core.episode_records()
            infos["_episode"] = done.copy()
        return obs, core.reward.copy(), terminated, truncated, infos

    def _obs(self) -> Any:
        core = self._core
        if self._box:
            return core.view.reshape((self.num_envs, *core.obs_shape)).copy()
        return {
            "observation": core.view.reshape((self.num_envs, *core.obs_shape)).copy(),
            "action_mask": core.masks[:, 0].copy(),
        }

    @property
    def grid_state(self):
        """The core's :class:`~crowdgrid.gridworld.state.GridState` (B sites)."""
        return self._core.state

    def render(self):
        if self.render_mode is None:
            return None
        from crowdgrid.gridworld.viewer import render_ansi, render_rgb

        fn = render_rgb if self.render_mode == "rgb_array" else render_ansi
        return tuple(fn(self._core.state, i) for i in range(self.num_envs))

    def close_extras(self, **kwargs: Any) -> None:
        pass
