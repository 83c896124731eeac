"""Batched crowd env behind ``gymnasium.vector.VectorEnv``: B envs stepped by one call of the core.

``gymnasium.make_vec("crowdgrid/CrowdNav-v0", num_envs=B, vectorization_mode="vector_entry_point")`` or
``CrowdNavVectorEnv(B, **config)``. NEXT_STEP auto-reset: the call after an env's terminal/truncated step
resets that env and returns its reset observation (reward 0, not terminated/truncated; its action is
ignored). ``reset(seed=s)`` seeds sub-env i with ``s + i`` (so it reproduces a single env reset with
``seed=s+i``); the conformal sampling of the whole batch draws from one extra generator seeded from ``s``.

Infos (dict of (B,) arrays, built by :mod:`crowdgrid.envs.infos` like the PettingZoo env's): ``"cost"``,
``"cost_current"``, ``"cost_predicted"``, ``"event"`` and ``"min_distance"`` every step; on the steps that
end an episode ``"episode"``, the episode records (outcome, success, collision, timeout, steps, time,
path_length, return, cost), with Gymnasium's ``"_episode"`` mask marking the sub-envs that ended.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from crowdgrid.envs import sim
from crowdgrid.envs.config import CrowdConfig
from crowdgrid.envs.env import action_space, make_config
from crowdgrid.envs.infos import episode_infos, step_infos, zero_infos
from crowdgrid.envs.observation import dict_space, flat_observation, flat_space, unflatten_obs
from crowdgrid.envs.plan import Samplers
from crowdgrid.envs.state import obstacle_polygons, world_view

__all__ = ["CrowdNavVectorEnv"]


class CrowdNavVectorEnv(VectorEnv):
    """``num_envs`` crowd envs in one batched core (keywords as ``crowd_nav_v0.parallel_env``)."""

    metadata = {"render_modes": ["rgb_array"], "autoreset_mode": AutoresetMode.NEXT_STEP, "render_fps": 4}

    def __init__(
        self,
        num_envs: int,
        config: CrowdConfig | None = None,
        *,
        render_mode: str | None = None,
        samplers: Samplers | None = None,
        **kwargs: Any,
    ):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an int >= 1, got {num_envs!r}")
        self.config = make_config(config, **kwargs)
        if self.config.num_human_agents:
            raise ValueError("CrowdNavVectorEnv drives only the robot: num_human_agents must be 0")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be 'rgb_array' or None, got {render_mode!r}")
        self.render_mode = render_mode
        self.num_envs = int(num_envs)
        cfg = self.config
        self.single_observation_space = flat_space(cfg) if cfg.obs_mode == "flat" else dict_space(cfg)
        self.single_action_space = action_space(cfg, cfg.robot_v_pref)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._state = sim.make_state(cfg, self.num_envs, samplers=samplers)
        self._rngs: list[np.random.Generator] | None = None
        self._uncertainty_rng: np.random.Generator | None = None
        self._autoreset = np.zeros(self.num_envs, bool)

    @property
    def core_state(self):
        """The underlying :class:`crowdgrid.envs.state.CrowdState`."""
        return self._state

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None) -> tuple[Any, dict]:
        B = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * B
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(B)]
        else:
            seeds = list(seed)
            if len(seeds) != B:
                raise ValueError(f"seed list must have {B} entries, got {len(seeds)}")
        if seed is not None or self._rngs is None:
            pairs = [seeding.np_random(s) for s in seeds]
            self._rngs = [g for g, _ in pairs]
            base = seeds[0] if seeds[0] is not None else pairs[0][1]
            self._np_random, self._np_random_seed = seeding.np_random(base)
            self._uncertainty_rng = np.random.default_rng([int(base), 2])
        sim.reset(self._state, self._rngs, uncertainty_rng=self._uncertainty_rng)
        self._autoreset[:] = False
        infos = zero_infos(self.num_envs)
        return self._obs(), infos

    def step(self, actions: np.ndarray) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray, dict]:
        if self._rngs is None:
            raise ValueError("call reset() before step()")
        B = self.num_envs
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (B, 2):
            raise ValueError(f"actions must have shape {(B, 2)}, got {a.shape}")
        flat = np.empty((B, self.config.flat_size), np.float32)
        res = sim.step(
            self._state,
            a,
            self._rngs,
            reset_envs=self._autoreset,
            uncertainty_rng=self._uncertainty_rng,
            obs_out=flat,
        )
        done = res.terminated | res.truncated
        infos: dict[str, Any] = step_infos(res)
        if done.any():
            infos["episode"] = episode_infos(self._state, res)
            infos["_episode"] = done.copy()
        self._autoreset = done.copy()
        obs = self._obs(flat)
        return obs, res.reward.astype(np.float64), res.terminated.copy(), res.truncated.copy(), infos

    def _obs(self, flat: np.ndarray | None = None) -> Any:
        if flat is None:
            flat = flat_observation(self._state)
        if self.config.obs_mode == "flat":
            return flat
        return unflatten_obs(flat, self.config)

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            return None
        from crowdgrid.envs.viewer import render_frame

        view = world_view(self._state, 0, obstacle_polygons(self.config))
        return render_frame(view, sensor_range=self.config.sensor_range)
