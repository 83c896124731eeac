"""The per-config constants of the crowd step, resolved once per state: :class:`StepPlan`.

:func:`crowdgrid.envs.sim.make_state` builds the plan with :func:`build_plan` and stores it on the state
(``state.plan``), so a step reads plain attributes instead of config properties, and no module-level cache
keyed by a config is needed. The plan is a frozen dataclass of scalars, numpy arrays, the scenario samplers
and the uncertainty pipeline (``plan.uncertainty``, an
:class:`~crowdgrid.envs.uncertainty.UncertaintyPipeline`: settings and constants, no per-env state; the
arrays it updates are ``state.uncertainty``). It is picklable with the default samplers and copied by
``deepcopy`` with the state. Its scalars also travel as one :data:`STEP_CONSTS` record (``plan.consts``), the
``consts`` argument of the Numba kernels in
:mod:`crowdgrid.envs.step_kernels`.

The scenario samplers (:class:`Samplers`: reset placement, goal changes, respawns) are an argument too, so a
study can swap one rule (``parallel_env(samplers=Samplers(respawn=my_rule))``) without patching a module.

Two choices of how the step runs (not what it computes: every combination gives bit-identical results) are
arguments of :func:`build_plan`:

* ``fused`` (default True): run the step's common case in the fused Numba kernels (steps 2–5 in one call
  when no human is API-driven; step 7 and the flat observation in one call when no env resets or respawns);
  False takes the call-by-call path (the readable reference the parity tests compare against).
* ``orca_parallel`` (default False): use the ``prange`` ORCA kernel (``agents.orca.orca_step_kernel``,
  parallel from ``agents.orca.PARALLEL_MIN_BATCH`` envs on) instead of the serial one. Off by default:
  RLlib env runners are separate processes, so threads inside each env oversubscribe the cores; on an idle
  multi-core machine the parallel kernel can pay off for large batches.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from crowdgrid.agents.orca import orca_params, prepare_obstacles
from crowdgrid.envs import scenarios
from crowdgrid.envs.config import CrowdConfig
from crowdgrid.envs.scenarios import obstacle_arrays
from crowdgrid.envs.uncertainty import UncertaintyPipeline

__all__ = ["STEP_CONSTS", "Samplers", "StepPlan", "build_plan", "uncertainty_pipeline"]


class Samplers(NamedTuple):
    """The scenario samplers a step calls, each ``(state, b, rng)`` on env ``b`` with that env's generator:
    ``reset_env`` places everyone for a new episode, ``change_goals`` draws the periodic goal changes, and
    ``respawn`` re-creates the humans that arrived, returning the (N,) bool mask of those re-created.
    Defaults: :mod:`crowdgrid.envs.scenarios`. Pass others to ``sim.make_state`` or the envs'
    ``samplers=`` to test a different scenario rule without editing the package."""

    reset_env: Callable[[Any, int, Any], None] = scenarios.reset_env
    change_goals: Callable[[Any, int, Any], None] = scenarios.change_goals
    respawn: Callable[[Any, int, Any], Any] = scenarios.respawn


STEP_CONSTS = np.dtype(
    [
        ("cap", np.float64),  # preferred-speed cap [m/s] (<= 0: none)
        ("rushing_speed", np.float64),  # [m/s]
        ("dt", np.float64),  # [s]
        ("max_steps", np.int64),
        ("danger_distance", np.float64),  # [m]
        ("potential_factor", np.float64),
        ("collision_penalty", np.float64),
        ("success_reward", np.float64),
        ("crowdnavpp", np.bool_),  # reward == "crowdnavpp"
        ("discomfort", np.float64),
        ("period", np.int64),  # goal-change period [steps]
        ("groups", np.bool_),
        ("sensor_range", np.float64),  # [m]
        ("cost_steps", np.int64),  # predicted steps in the cost
        ("cost_comfort", np.float64),  # [m]
        ("cost_scale", np.float64),  # cost factor · dt
        ("n_obs", np.int64),  # N_o, humans in the observation
        ("pad", np.float64),  # observation padding value
    ]
)
"""Record of the step's scalar constants, the ``consts`` argument of the :mod:`crowdgrid.envs.step_kernels`
kernels (one array argument instead of eighteen scalars: Numba unboxes an array as cheaply as a scalar)."""


@dataclass(slots=True, frozen=True)
class StepPlan:
    """Per-config constants of :func:`crowdgrid.envs.sim.step` (see the module docstring)."""

    fused: bool  # use the fused Numba kernels where they apply
    orca_parallel: bool  # prange ORCA kernel instead of the serial one
    orca: bool  # ORCA without groups: preferred velocities + the kernel called directly
    orca_args: tuple | None  # (params, geometry, links, tree) of the raw ORCA kernel; None without ORCA
    steps_fused: bool  # steps 2-5 in one Numba call (ORCA, no groups, no API-driven humans, serial kernel)
    cv_fast: bool  # the uncertainty pipeline's unchecked CV path (predictor "cv", K >= 1)
    tail_fused: bool  # step 7 (+ the flat observation) in one Numba call when no env resets or respawns
    cap: float  # preferred-speed cap [m/s] (<= 0: none)
    rushing_speed: float  # [m/s]
    sensor_range: float  # [m]
    dt: float  # [s]
    max_steps: int
    danger_distance: float  # [m]
    potential_factor: float
    collision_penalty: float
    success_reward: float
    crowdnavpp: bool  # reward == "crowdnavpp"
    discomfort: float
    period: int  # goal-change period [steps]
    groups: bool
    need_truth: bool  # the ground-truth rollout is needed (metrics or the "truth" predictor)
    num_human_agents: int
    obs_steps: int  # K, predicted steps in the observation
    cost_steps: int  # predicted steps in the cost
    cost_comfort: float  # [m]
    cost_scale: float  # cost factor · dt
    obstacle_edges: np.ndarray  # (E, 4) [m] static obstacle edges (scenarios.obstacle_arrays)
    obstacle_starts: np.ndarray  # (P + 1,) int64 polygon edge ranges
    n_obs: int  # N_o, humans in the observation
    pad: float  # observation padding value
    no_obs: np.ndarray  # (0, flat_size) float32: "no observation requested" for the fused tail kernel
    consts: np.ndarray  # (1,) STEP_CONSTS: the scalars above, for the kernels
    samplers: Samplers  # the scenario samplers the step calls
    uncertainty: UncertaintyPipeline  # predictor + conformal settings; its arrays are state.uncertainty

    @property
    def obstacles(self) -> tuple[np.ndarray, np.ndarray]:
        """(``obstacle_edges``, ``obstacle_starts``), the kernels' obstacle argument."""
        return self.obstacle_edges, self.obstacle_starts


def _orca_args(config: CrowdConfig) -> tuple:
    params = orca_params(
        config.time_horizon,
        config.time_horizon_obst,
        config.dt,
        config.safety_space,
        config.group_safety_space,
        config.collaboration,
    )
    polygons = [np.asarray(p, dtype=np.float64) for p in config.obstacles] or None
    return (params, *prepare_obstacles(polygons).arrays())


def build_plan(
    config: CrowdConfig, *, fused: bool = True, orca_parallel: bool = False, samplers: Samplers | None = None
) -> StepPlan:
    """The :class:`StepPlan` of ``config`` (see the module docstring for ``fused`` and ``orca_parallel``;
    ``samplers``: :class:`Samplers`, default the scenario module's)."""
    if samplers is not None and not isinstance(samplers, Samplers):
        raise ValueError(f"samplers must be a crowdgrid.envs.plan.Samplers, got {type(samplers).__name__}")
    cap = config.human_pref_speed_cap
    is_orca = config.human_model == "orca"
    orca = is_orca and not config.groups
    cv_fast = config.predictor == "cv" and config.obs_steps > 0
    need_truth = bool(config.metrics or config.predictor == "truth")
    edges, starts = obstacle_arrays(config)
    values = dict(
        fused=bool(fused),
        orca_parallel=bool(orca_parallel),
        orca=orca,
        orca_args=_orca_args(config) if is_orca else None,
        steps_fused=bool(fused) and orca and not orca_parallel and config.num_human_agents == 0,
        cv_fast=cv_fast,
        tail_fused=bool(fused) and cv_fast and not need_truth and config.reward != "crowdnavpp",
        cap=-1.0 if cap is None else float(cap),
        rushing_speed=float(config.rushing_speed),
        sensor_range=float(config.sensor_range),
        dt=float(config.dt),
        max_steps=int(config.max_steps),
        danger_distance=float(config.danger_distance),
        potential_factor=float(config.potential_factor),
        collision_penalty=float(config.collision_penalty),
        success_reward=float(config.success_reward),
        crowdnavpp=config.reward == "crowdnavpp",
        discomfort=float(config.discomfort_factor),
        period=int(config.goal_change_period),
        groups=bool(config.groups),
        need_truth=need_truth,
        num_human_agents=int(config.num_human_agents),
        obs_steps=int(config.obs_steps),
        cost_steps=min(config.cost_predicted_steps, config.obs_steps),
        cost_comfort=float(config.cost_comfort),
        cost_scale=float(config.cost_factor) * float(config.dt),
        n_obs=int(config.max_observed_humans),
        pad=float(config.padding_value),
    )
    consts = np.zeros(1, STEP_CONSTS)
    for name in STEP_CONSTS.names:
        consts[name] = values[name]
    return StepPlan(
        **values,
        obstacle_edges=edges,
        obstacle_starts=starts,
        no_obs=np.empty((0, config.flat_size), np.float32),
        consts=consts,
        samplers=Samplers() if samplers is None else samplers,
        uncertainty=uncertainty_pipeline(config),
    )


def uncertainty_pipeline(config: CrowdConfig) -> UncertaintyPipeline:
    """The :class:`~crowdgrid.envs.uncertainty.UncertaintyPipeline` of ``config`` (predictor, uncertainty,
    ``aci_*`` settings, K = ``predict_steps``)."""
    return UncertaintyPipeline(
        predictor=config.predictor,
        uncertainty=config.uncertainty,
        dt=config.dt,
        horizon=config.predict_steps,
        alpha=config.aci_alpha,
        aci_loss=config.aci_loss,
        mode=config.aci_mode,
    )
