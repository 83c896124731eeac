"""Batched crowd env behind ``gymnasium.vector.VectorEnv``: B envs stepped by one call of the core.

``gymnasium.make_vec("crowdgrid/CrowdNav-v0", num_envs=B, vectorization_mode="vector_entry_point")`` or
``CrowdNavVectorEnv(B, **config)``. NEXT_STEP auto-reset: the call after an env's terminal/truncated step
resets that env and returns its reset observation (reward 0, not terminated/truncated; its action is
ignored). ``reset(seed=s)`` seeds sub-env i with ``s + i`` (so it reproduces a single env reset with
``seed=s+i``); the conformal sampling of the whole batch draws from one extra generator seeded from ``s``.

Infos (dict of arrays): ``"cost"``, ``"cost_current"``, ``"cost_predicted"`` (B,) float every step,
``"event"`` (B,) str; on the steps that end an episode the episode metrics ``"success"``, ``"collision"``,
``"timeout"``, ``"steps"``, ``"path_length"``, ``"return"``, ``"episode_cost"`` with Gymnasium's ``_key``
boolean masks.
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
from crowdgrid.envs.observation import dict_space, flat_observation, flat_space, unflatten_obs

__all__ = ["CrowdNavVectorEnv"]

_EVENT_NAMES = np.array(sim.EVENTS, dtype=object)
_EPISODE_KEYS = ("success", "collision", "timeout", "steps", "path_length", "return", "episode_cost")


class CrowdNavVectorEnv(VectorEnv):
    """``num_envs`` crowd envs in one batched core (keywords as ``crowd_nav_v0.parallel_env``)."""

    metadata = {"render_modes": ["rgb_array"], "autoreset_mode": AutoresetMode.NEXT_STEP, "render_fps": 4}

    def __init__(
        self,
        num_envs: int,
        config: CrowdConfig | None = None,
        *,
        render_mode: str | None = None,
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
        self._state = sim.make_state(cfg, self.num_envs)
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
        res = sim.reset(self._state, self._rngs, uncertainty_rng=self._uncertainty_rng)
        self._autoreset[:] = False
        B = self.num_envs
        infos = {
            "cost": np.zeros(B),
            "cost_current": np.zeros(B),
            "cost_predicted": np.zeros(B),
            "event": np.full(B, "none", dtype=object),
        }
        del res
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
        s = self._state
        done = res.terminated | res.truncated
        infos: dict[str, Any] = {
            "cost": res.cost,
            "cost_current": res.cost_current,
            "cost_predicted": res.cost_predicted,
            "event": _EVENT_NAMES[res.event],
        }
        if done.any():
            values = {
                "success": res.event == sim.EVENT_SUCCESS,
                "collision": res.event == sim.EVENT_COLLISION,
                "timeout": res.event == sim.EVENT_TIMEOUT,
                "steps": s.step_count.copy(),
                "path_length": s.path_length.copy(),
                "return": s.episode_return.copy(),
                "episode_cost": s.episode_cost.copy(),
            }
            for key in _EPISODE_KEYS:
                v = values[key]
                infos[key] = np.where(done, v, np.zeros_like(v))
                infos[f"_{key}"] = done.copy()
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

        s = self._state
        from crowdgrid.agents.protocols import WorldView

        view = WorldView(
            s.robot_position[0].copy(), s.robot_velocity[0].copy(), float(s.robot_radius[0]),
            s.robot_goal[0].copy(), float(s.robot_v_pref[0]), s.human_position[0].copy(),
            s.human_velocity[0].copy(), s.human_radius[0].copy(), s.visible[0].copy(), float(self.config.dt),
            tuple(np.array(p, dtype=np.float64) for p in self.config.obstacles),
        )  # fmt: skip
        return render_frame(view, sensor_range=self.config.sensor_range)
