"""PettingZoo ``ParallelEnv`` of the crowd-navigation task: a thin B = 1 shell over :mod:`crowdgrid.envs.sim`.

The class docstring below is the env's spec page.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from crowdgrid.agents.protocols import WorldView
from crowdgrid.envs import sim
from crowdgrid.envs.config import CrowdConfig, apply_max_cycles
from crowdgrid.envs.infos import episode_infos, row, step_infos, zero_infos
from crowdgrid.envs.observation import (
    _layout,
    dict_space,
    fill_observation,
    flat_observation,
    flat_space,
)
from crowdgrid.envs.plan import Samplers
from crowdgrid.envs.state import obstacle_polygons, world_view

__all__ = ["ROBOT", "CrowdNavParallelEnv", "make_config", "zero_info"]

ROBOT = "robot_0"
_STATE_COLUMNS = ("p_x", "p_y", "v_x", "v_y", "radius", "g_x", "g_y", "v_pref")


def make_config(config: CrowdConfig | None = None, **kwargs: Any) -> CrowdConfig:
    """``CrowdConfig`` from an optional base config plus keywords (``scenario=``, ``max_cycles=`` too)."""
    if config is not None and not isinstance(config, CrowdConfig):
        raise ValueError(f"config must be a CrowdConfig or None, got {type(config).__name__}")
    if config is None:
        scenario = kwargs.pop("scenario", "default")
        return CrowdConfig.preset(scenario, **kwargs)
    if "scenario" in kwargs and kwargs["scenario"] != config.scenario:
        raise ValueError("pass either config= or scenario=, not a different scenario for a given config")
    kwargs.pop("scenario", None)
    kwargs = apply_max_cycles(kwargs)
    return config.replace(**kwargs) if kwargs else config


def action_space(config: CrowdConfig, bound: float) -> spaces.Box:
    """The (2,) velocity space: ``Box(-bound, bound)`` with ``bounded_actions``, else ``Box(-inf, inf)``."""
    b = float(bound) if config.bounded_actions else np.inf
    return spaces.Box(-b, b, (2,), np.float32)


def zero_info() -> dict[str, Any]:
    """The robot's reset info: the per-step keys with zero values."""
    return row(zero_infos(1), 0)


class CrowdNavParallelEnv(ParallelEnv[str, Any, np.ndarray]):
    """Crowd navigation: one holonomic robot among simulated humans (``crowdgrid/CrowdNav-v0`` and presets).

    ## Description
    The CrowdNav++ / GenSafeNav setting (Liu et al., ICRA 2023; Yao et al., CoRL 2025): a robot of
    radius 0.3 m must reach its goal (start and goal in a 12 m × 12 m arena, ≥ 8 m apart) among 20 ORCA
    humans doing circle crossing (radius 6√2 m), with random goal changes every 5 s and respawns at arrival.
    Humans ignore the robot (``robot_visible=False``). dt = 0.25 s, 200 steps (50 s). Presets
    (``scenario=``): ``"default"``; ``"rushing"`` (4 of 20 humans at 2 m/s, uncapped, not yielding; our
    definition); ``"social_force"`` (CrowdNav social force A = 2, B = 1, KI = 1);
    ``"groups"`` (line-abreast groups of 2–4 with a shared goal; our definition); ``"square"`` (square
    crossing, W = 10 m); ``"dense"`` (round(64ρ) humans wandering in [−4, 4]², robot (−3, 0) → (3, 0),
    humans see the robot; ``density=ρ`` ≤ 1 p/m²). Optional static polygonal obstacles
    (``obstacles=``, ORCA humans only): humans avoid them with RVO2 obstacle lines, spawns and goals keep
    clear of them, and ``world_view().obstacles`` / the viewer show them; they are not in the observation.

    ## Agents
    ``possible_agents == ["robot_0"]``; with ``num_human_agents=k`` also ``human_0 … human_{k-1}`` (those
    humans follow their actions instead of the behaviour model; the rest stay scripted). ``agents`` is
    empty after a terminal or truncated step.

    ## Observation space
    ``Dict`` of float32 ``Box``es (``obs_mode="dict"``), N_o = 20 rows, K = 5 (0 with ``predictor="none"``):

    | key | shape | content (world frame; m, m/s) | bounds | padding |
    |---|---|---|---|---|
    | `robot_node` | (1, 7) | [p_x, p_y, r_r, g_x, g_y, v_pref, θ=π/2] | (-inf, inf) | — |
    | `temporal_edges` | (1, 2) | robot velocity [v_x, v_y] | ±v_pref | — |
    | `spatial_edges` | (N_o, 2(K+1)) | visible humans: p_h − p_r, p̂_{h,k} − p_r (k ≤ K) | ℝ | 15.0 |
    | `conformity_scores` | (N_o, K) | conformal radius r_{h,k} [m], row-aligned | [0, 1] | 0.0 |
    | `visible_masks` | (N_o,) | 1.0 for filled rows | [0, 1] | 0.0 |
    | `detected_human_num` | (1,) | number of visible humans (0 … N_o) | [0, N_o] | — |

    Rows of ``spatial_edges`` (and the row-aligned keys) are in ascending centre distance, ties by slot.

    ``obs_mode="flat"``: one ``Box`` of 10 + N_o(3K + 3) = 370 values, the keys above concatenated in this
    order, row-major (not Gymnasium's alphabetical flattening; see ``crowdgrid.envs.observation``). A human
    is visible iff its edge-to-edge distance to the robot is ≤ 5 m. Predictions are CV by default and radii
    are DtACI (α = 0.1) from ``crowdgrid.envs.uncertainty``. Human agents observe the same layout centred
    on themselves (others: the other humans and the robot; prediction slots repeat the current position,
    radii 0).

    ## Action space
    ``Box(-v_pref, v_pref, (2,), float32)`` (``bounded_actions=True``, the default, which libraries such as
    Stable-Baselines3 need; ``Box(-inf, inf)`` with ``bounded_actions=False``): holonomic velocity
    (v_x, v_y) [m/s], applied instantly. Commands longer than v_pref are norm-rescaled to v_pref (not clipped
    per axis), whatever the space says, so both spaces give the same dynamics. NaN/inf, a wrong shape or an
    unknown agent raise ``ValueError``.

    ## Action mask
    None (continuous actions).

    ## Rewards
    First matching row (GenSafeNav): collision −20 (with a human, or with a static obstacle: the robot's
    centre inside a polygon or within r_r of an edge); success (‖p_r − g‖ < r_r) +10; danger (min edge
    distance to a human < 0.25 m) 0 and the potential Φ is not updated; otherwise 2(Φ − d), Φ ← d (d goal
    distance, Φ = d₀ at reset). ``reward="crowdnavpp"``: danger pays (d_min − 0.25)·10·dt and every step
    adds CrowdNav++'s predicted-collision term. Human agents: 2 × progress towards their own goal (0 on a
    step where the goal changed), −20 when they overlap the robot or a human.

    ## Costs
    ``infos["robot_0"]["cost"]`` = 10·dt·d_t, d_t the deepest intrusion into the circles of radius
    r_r + r_h + 0.25 m around the visible humans' positions (``cost_current``) and r_r + r_h + r_{h,k} around
    their first 2 predictions (``cost_predicted``) (paper eqs. 7–10); computed on the returned state, terminal
    step included; 0 in reset infos. ``infos["robot_0"]["event"]`` ∈ {success, collision, timeout, danger,
    none}; ``min_distance`` is the min edge distance [m]. At episode end ``infos["robot_0"]["episode"]`` holds
    outcome, steps, time, path_length, return and cost; with ``metrics=True`` every info also has ``truth``
    ((N, 5, 2) ground-truth future human positions, rolled out with the human model) and
    ``future_min_distance`` (min_{h,k} ‖p_r − p^GT_{h,k}‖ [m], the ITR probe), and the episode end adds
    ``episode_record`` (:class:`crowdgrid.envs.metrics.EpisodeRecord`).

    ## Termination vs truncation
    terminated = collision ∨ success (collision wins); truncated = (n ≥ max_steps) ∧ ¬terminated, so
    truncations bootstrap. No timeout penalty. All tests use the post-step state.

    ## Arguments
    ``CrowdNavParallelEnv(config=None, *, render_mode=None, samplers=None, **fields)``: any
    :class:`CrowdConfig` field as a keyword, ``scenario=`` (preset name) and ``max_cycles=`` (alias of
    ``max_steps``). ``render_mode``: ``"rgb_array"`` (uint8 H×W×3) or ``"human"`` (a window opened on the
    first ``render()``). ``samplers``: a :class:`crowdgrid.envs.plan.Samplers` replacing the scenario's
    reset, goal-change or respawn rule (default: the scenario module's).

    ## Version history
    * v0: initial release. Later additions that leave every v0 episode unchanged: the ``obstacles`` option
      (off by default).
    """

    metadata = {
        "name": "crowd_nav_v0",
        "render_modes": ["human", "rgb_array"],
        "render_fps": 4,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        config: CrowdConfig | None = None,
        *,
        render_mode: str | None = None,
        samplers: Samplers | None = None,
        **kwargs: Any,
    ):
        self.config = make_config(config, **kwargs)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}"
            )
        self.render_mode = render_mode
        cfg = self.config
        self.human_agents = [f"human_{i}" for i in range(cfg.num_human_agents)]
        self.possible_agents = [ROBOT, *self.human_agents]
        self.agents: list[str] = []
        self._obs_space = flat_space(cfg) if cfg.obs_mode == "flat" else dict_space(cfg)
        self._flat_obs = cfg.obs_mode == "flat"
        self._flat_size = cfg.flat_size
        self._obs_layout = _layout(cfg.max_observed_humans, cfg.obs_steps)  # (key, start, stop, shape)
        # (key, slice, shape or None): 1-D leaves need no reshape of their slice
        self._obs_slices = tuple(
            (key, slice(a, b), None if len(shape) == 1 else shape) for key, a, b, shape in self._obs_layout
        )
        self._act_space = action_space(cfg, cfg.robot_v_pref)
        self.observation_spaces = dict.fromkeys(self.possible_agents, self._obs_space)
        self.action_spaces = dict.fromkeys(self.possible_agents, self._act_space)
        human_space = action_space(cfg, cfg.human_speed_bound)
        for agent in self.human_agents:
            self.action_spaces[agent] = human_space
        A = cfg.num_humans + 1
        self.state_space = spaces.Box(-np.inf, np.inf, (A, len(_STATE_COLUMNS)), np.float32)
        self._state = sim.make_state(cfg, 1, samplers=samplers)
        self.np_random: np.random.Generator | None = None
        self.np_random_seed: int | None = None
        self._uncertainty_rng: np.random.Generator | None = None
        self._last_result: sim.StepResult | None = None
        self._trails = None
        self._window = None
        self._obstacles: tuple[np.ndarray, ...] | None = None
        self._recorder = None
        self._human_goal_dist = np.zeros(cfg.num_human_agents)
        self._human_goals = np.zeros((cfg.num_human_agents, 2))

    # -- spaces ----------------------------------------------------------------------------------------
    def observation_space(self, agent: str) -> spaces.Space:
        return self.observation_spaces[self._check_agent(agent)]

    def action_space(self, agent: str) -> spaces.Space:
        return self.action_spaces[self._check_agent(agent)]

    def _check_agent(self, agent: str) -> str:
        if agent not in self.observation_spaces:
            raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}")
        return agent

    # -- API -------------------------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        if seed is not None or self.np_random is None:
            self.np_random, self.np_random_seed = seeding.np_random(seed)
            self._uncertainty_rng = np.random.default_rng([int(self.np_random_seed), 1])
        res = sim.reset(self._state, [self.np_random], uncertainty_rng=self._uncertainty_rng)
        self._last_result = res
        self.agents = list(self.possible_agents)
        if self.human_agents:
            self._human_goal_dist = self._goal_distances()
            self._human_goals = self._state.goal[0, : self.config.num_human_agents].copy()
        infos = {a: zero_info() for a in self.agents}
        if self.config.metrics:
            from crowdgrid.envs.metrics import EpisodeRecorder

            self._recorder = EpisodeRecorder(self.config.dt, self.config.max_steps * self.config.dt)
            self._recorder.reset(self._state.robot_position[0], seed=seed)
            infos[ROBOT]["truth"] = res.truth[0].copy()
            infos[ROBOT]["future_min_distance"] = float(res.future_min_distance[0])
        if self.render_mode is not None:
            self._trail_buffer().clear()
            self._trail_buffer().push(self.world_view())
        return self._observations(), infos

    def step(self, actions: dict[str, np.ndarray]) -> tuple[dict, dict, dict, dict, dict]:
        if not isinstance(actions, dict):
            raise ValueError(f"actions must be a dict agent -> (2,) array, got {type(actions).__name__}")
        for agent in actions:
            if agent not in self.observation_spaces:
                raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}")
        if not self.agents:
            if actions:
                raise ValueError("step() called after the episode ended; call reset()")
            return {}, {}, {}, {}, {}
        if ROBOT not in actions:
            raise ValueError(f"actions must contain {ROBOT!r}")
        human_actions = None
        if self.human_agents:
            missing = [a for a in self.human_agents if a not in actions]
            if missing:
                raise ValueError(f"actions missing for agents {missing}")
            human_actions = np.stack([_as_action(actions[a], a) for a in self.human_agents])[None]
        # validated (shape (2,), finite, "robot_0" named in errors) and norm-rescaled by sim.clip_actions
        action = np.asarray(actions[ROBOT], dtype=np.float64)
        if action.shape != (2,):
            raise ValueError(f"action of {ROBOT} must have shape (2,), got {action.shape}")
        flat = np.empty((1, self._flat_size), np.float32)
        res = sim.step(
            self._state,
            action,
            [self.np_random],
            human_actions=human_actions,
            uncertainty_rng=self._uncertainty_rng,
            obs_out=flat,
        )
        self._last_result = res
        s = self._state
        reward = float(res.reward[0])
        terminated = bool(res.terminated[0])
        truncated = bool(res.truncated[0])
        batched = step_infos(res)
        if terminated or truncated:
            batched["episode"] = episode_infos(s, res)
        info: dict[str, Any] = row(batched, 0)
        event = info["event"]
        if self._recorder is not None:
            truth = res.truth[0]
            info["truth"] = truth.copy()
            info["future_min_distance"] = float(res.future_min_distance[0])
            self._recorder.step(
                s.robot_position[0], s.robot_velocity[0], s.human_position[0], s.human_velocity[0],
                truth=truth, min_future_distance=info["future_min_distance"], reward=reward,
                cost=info["cost"],
            )  # fmt: skip
            if terminated or truncated:
                info["episode_record"] = self._recorder.finish(info["episode"]["outcome"])
        observations = self._observations(flat[0])
        rewards = {ROBOT: reward}
        infos = {ROBOT: info}
        if self.human_agents:
            rewards.update(self._human_rewards(res))
            for a in self.human_agents:
                infos[a] = {"cost": 0.0, "cost_current": 0.0, "cost_predicted": 0.0, "event": event}
        if self.human_agents:
            terminations = dict.fromkeys(self.agents, terminated)
            truncations = dict.fromkeys(self.agents, truncated)
        else:
            terminations = {ROBOT: terminated}
            truncations = {ROBOT: truncated}
        if terminated or truncated:
            self.agents = []
        if self.render_mode is not None:
            self._trail_buffer().push(self.world_view())
            if self.render_mode == "human":
                self.render()
        return observations, rewards, terminations, truncations, infos

    # -- observations ----------------------------------------------------------------------------------
    def _observations(self, flat: np.ndarray | None = None) -> dict[str, Any]:
        """Observations of the current state (``flat``: the robot's flat row if already computed)."""
        if flat is None:
            flat = flat_observation(self._state)[0]
        out = {ROBOT: self._format(flat)}
        for i, agent in enumerate(self.human_agents):
            out[agent] = self._format(self._human_flat(i))
        return out

    def _format(self, flat: np.ndarray) -> Any:
        if self._flat_obs:
            return flat
        # views of a fresh array: nothing aliases later steps
        return {
            key: flat[sl] if shape is None else flat[sl].reshape(shape) for key, sl, shape in self._obs_slices
        }

    def _human_flat(self, i: int) -> np.ndarray:
        """Observation of human ``i`` in the robot's layout: ego = human i, others = other humans + robot."""
        s, cfg = self._state, self.config
        N = s.num_humans
        perm = np.arange(N + 1)
        perm[i], perm[N] = N, i

        def take(x):
            return x[:, perm]

        position, velocity, goal = take(s.position), take(s.velocity), take(s.goal)
        radius, v_pref = take(s.radius), take(s.v_pref)
        visible = np.empty((1, N), bool)
        sim.visibility(position, radius, float(cfg.sensor_range), visible)
        K = cfg.obs_steps
        out = np.empty((1, cfg.flat_size))
        fill_observation(
            position, velocity, goal, radius, v_pref, visible, np.zeros((1, N, K, 2)), np.zeros((1, N), bool),
            np.zeros((1, N, K)), cfg.max_observed_humans, cfg.padding_value, out,
        )  # fmt: skip
        flat = out[0].astype(np.float32)
        v = cfg.robot_v_pref  # temporal_edges bounds are the robot's; a faster human is clipped into them
        flat[7:9] = np.clip(flat[7:9], -v, v)
        return flat

    def _goal_distances(self) -> np.ndarray:
        k = self.config.num_human_agents
        d = self._state.position[0, :k] - self._state.goal[0, :k]
        return np.sqrt((d**2).sum(-1))

    def _human_rewards(self, res: sim.StepResult) -> dict[str, float]:
        cfg, s = self.config, self._state
        k = cfg.num_human_agents
        d = self._goal_distances()
        progress = cfg.potential_factor * (self._human_goal_dist - d)
        goals = s.goal[0, :k].copy()
        progress[(goals != self._human_goals).any(axis=1) | res.respawned[0, :k]] = 0.0
        self._human_goal_dist, self._human_goals = d, goals
        pos, rad = s.position[0], s.radius[0]
        out = {}
        for i, agent in enumerate(self.human_agents):
            gap = np.sqrt(((pos - pos[i]) ** 2).sum(-1)) - rad - rad[i]
            gap[i] = np.inf
            out[agent] = float(cfg.collision_penalty if gap.min() < 0 else progress[i])
        return out

    # -- views -----------------------------------------------------------------------------------------
    def world_view(self) -> WorldView:
        """Ground-truth snapshot (copies) for scripted planners and the viewer."""
        if self._obstacles is None:
            self._obstacles = obstacle_polygons(self.config)
        return world_view(self._state, 0, self._obstacles)

    def state(self) -> np.ndarray:
        """Global state (N + 1, 8) float32, rows humans 0..N-1 then the robot, columns
        [p_x, p_y, v_x, v_y, radius, g_x, g_y, v_pref] (m, m/s)."""
        s = self._state
        cols = (
            s.position[0],
            s.velocity[0],
            s.radius[0][:, None],
            s.goal[0],
            s.v_pref[0][:, None],
        )
        return np.concatenate(cols, axis=1).astype(np.float32)

    @property
    def core_state(self):
        """The underlying :class:`crowdgrid.envs.state.CrowdState` (B = 1); read-only by convention."""
        return self._state

    # -- rendering -------------------------------------------------------------------------------------
    def _trail_buffer(self):
        if self._trails is None:
            from crowdgrid.envs.viewer import TrailBuffer

            self._trails = TrailBuffer(30)
        return self._trails

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            import gymnasium

            gymnasium.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        try:
            from crowdgrid.envs.viewer import HumanWindow, render_frame
        except ImportError as err:  # pragma: no cover
            raise ImportError("crowdgrid.envs.viewer is missing; rendering is unavailable") from err
        extent = 6.0 if self.config.layout == "dense" else 10.0
        frame = render_frame(
            self.world_view(),
            sensor_range=self.config.sensor_range,
            trails=self._trail_buffer(),
            extent=extent,
        )
        if self.render_mode == "rgb_array":
            return frame
        if self._window is None:
            self._window = HumanWindow("crowdgrid CrowdNav", fps=self.metadata["render_fps"])
        self._window.show(frame)
        return None

    def close(self) -> None:
        if self._window is not None:
            self._window.close()
            self._window = None


def _as_action(action: Any, agent: str) -> np.ndarray:
    a = np.asarray(action, dtype=np.float64)
    if a.shape != (2,):
        raise ValueError(f"action of {agent} must have shape (2,), got {a.shape}")
    if not (math.isfinite(a[0]) and math.isfinite(a[1])):
        raise ValueError(f"action of {agent} must be finite, got {a.tolist()}")
    return a
