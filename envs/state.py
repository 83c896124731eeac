"""The one state of the crowd env: B copies of the world, stacked on a leading axis.

Agents share one set of arrays: slots ``0 .. N-1`` are the humans and slot ``N`` (the last) is the robot, so
the behaviour kernels (:mod:`crowdgrid.agents.orca`) take the arrays without copying. The ``human_*`` and
``robot_*`` properties are views of those slices.

The predictor and conformal estimators keep their memory in :class:`UncertaintyState` (``state.uncertainty``),
plain numpy arrays over (env, human slot, prediction step, expert) that the functions of
:mod:`crowdgrid.envs.uncertainty` update in place. Its published outputs are the state's ``predictions``,
``prediction_valid`` and ``conformal_radius``: the same array objects as ``uncertainty.predictions``,
``uncertainty.prediction_valid`` and ``uncertainty.radius``, bound once by :func:`allocate_state` (never
rebind them). ``copy.deepcopy(state)`` and pickling give an independent copy that keeps this sharing.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from crowdgrid.agents.protocols import WorldView
from crowdgrid.envs.config import CrowdConfig

__all__ = ["CrowdState", "UncertaintyState", "allocate_state", "obstacle_polygons", "world_view"]


_HUMANS = np.s_[:, :-1]
_ROBOT = np.s_[:, -1]


def _view(field: str, index: tuple, doc: str) -> property:
    """A read-only property: the view ``getattr(state, field)[index]`` (the human or the robot slots)."""
    return property(lambda self: getattr(self, field)[index], doc=doc)


@dataclass(slots=True, frozen=True, eq=False)
class UncertaintyState:
    """Memory of the predictor and the per-(env, human, k) conformal estimators.

    Shapes use B envs, N human slots, K prediction steps (0 with ``predictor="none"``) and M conformal
    experts (1 with ``uncertainty="aci"``, else 3); float64 unless noted. The fields cannot be rebound
    (frozen), so every array keeps its shape and identity; the functions of
    :class:`crowdgrid.envs.uncertainty.UncertaintyPipeline` write them in place.
    """

    history: np.ndarray  # (B, N, 5, 2) [m] world positions at t-4..t
    history_mask: np.ndarray  # (B, N, 5) bool, observed
    past_predictions: np.ndarray  # (B, N, K, K, 2) [m]; [:, :, a] = prediction made a+1 steps ago
    past_radius: np.ndarray  # (B, N, K, K) [m]; radii published with those predictions
    past_valid: np.ndarray  # (B, N, K) bool; prediction made a+1 steps ago exists and is still scorable
    delta: np.ndarray  # (B, N, K, M) [m] expert radii (unclipped)
    weights: np.ndarray  # (B, N, K, M) expert weights (sum 1)
    index: np.ndarray  # (B, N, K) int64 sampled expert j
    predictions: np.ndarray  # (B, N, K, 2) [m] current predictions p̂_{h,k}(t), world frame
    prediction_valid: np.ndarray  # (B, N) bool, the human is visible and has a prediction
    radius: np.ndarray  # (B, N, K) [m] current conformal radii r_{h,k}(t) in [0, 1] (0 where invalid)
    scores: np.ndarray  # (B, N, K) [m] last realised errors ε_{h,k}(t)
    score_valid: np.ndarray  # (B, N, K) bool, ``scores`` holds a realised error
    covered: np.ndarray  # (B, N, K) bool, ε ≤ the radius published with that prediction at t-k
    uniforms: np.ndarray  # (B, N, K) this step's expert-sampling draws u ~ U[0, 1) (0 when none is sampled)

    @property
    def num_envs(self) -> int:
        """B."""
        return self.radius.shape[0]

    @property
    def num_humans(self) -> int:
        """N."""
        return self.radius.shape[1]

    @property
    def horizon(self) -> int:
        """K."""
        return self.radius.shape[2]

    @property
    def num_experts(self) -> int:
        """M."""
        return self.delta.shape[3]

    def arrays(self) -> tuple:
        """The first 14 arrays above (all but ``uniforms``) in field order: the ``memory`` argument of the
        pipeline's Numba kernels."""
        return (
            self.history,
            self.history_mask,
            self.past_predictions,
            self.past_radius,
            self.past_valid,
            self.delta,
            self.weights,
            self.index,
            self.predictions,
            self.prediction_valid,
            self.radius,
            self.scores,
            self.score_valid,
            self.covered,
        )


class UncertaintyAllocator(Protocol):
    """What :func:`allocate_state` needs of the uncertainty pipeline
    (:class:`crowdgrid.envs.uncertainty.UncertaintyPipeline`)."""

    def allocate(self, num_envs: int, num_humans: int) -> UncertaintyState:
        """A fresh :class:`UncertaintyState` of ``num_envs`` envs with ``num_humans`` human slots."""
        ...


@dataclass(slots=True, eq=False)
class CrowdState:
    """World state of B crowd envs (float64, SI units). Shapes use B envs, N humans, A = N + 1 agents."""

    config: CrowdConfig
    """The configuration every env in the batch runs."""
    position: np.ndarray  # (B, A, 2) [m]; slot N is the robot
    velocity: np.ndarray  # (B, A, 2) [m/s] velocity of the last step
    goal: np.ndarray  # (B, A, 2) [m] current goal (a group's members share the group goal)
    radius: np.ndarray  # (B, A) [m] physical radius
    v_pref: np.ndarray  # (B, A) [m/s] preferred speed
    max_speed: np.ndarray  # (B, A) [m/s] ORCA v_max (own v_pref; 1.3 s_g in groups; 2 for rushers)
    neighbor_dist: np.ndarray  # (B, A) [m] ORCA neighbour distance D_i
    rushing: np.ndarray  # (B, A) bool, rushing humans (do not yield)
    group: np.ndarray  # (B, A) int64 group id (-1 = none)
    formation_offset: np.ndarray  # (B, A) [m] signed lateral slot of a group member (0 outside groups)
    compute: np.ndarray  # (B, A) bool, velocity computed by the human model (False: robot, API-driven humans)
    perceived: np.ndarray  # (B, A) bool, neighbour candidate for the humans (robot: robot_visible)
    max_neighbors: np.ndarray  # (B, A) int64 ORCA M_i (N: everybody else)
    step_count: np.ndarray  # (B,) int64 steps n since reset
    potential: np.ndarray  # (B,) [m] Φ, the goal distance at the last non-danger step
    path_length: np.ndarray  # (B,) [m] robot path length Σ‖Δp_r‖
    episode_return: np.ndarray  # (B,) undiscounted return
    episode_cost: np.ndarray  # (B,) undiscounted cost
    intrusion_steps: np.ndarray  # (B,) int64 ITR intrusion steps (metrics=True)
    intrusion_dist_sum: np.ndarray  # (B,) [m] Σ of the intrusion minimum distances (metrics=True)
    done: np.ndarray  # (B,) bool, episode over (terminated or truncated), awaiting reset
    visible: np.ndarray  # (B, N) bool, inside the robot's sensor range
    predictions: np.ndarray  # (B, N, K, 2) [m] world-frame predictions p̂_{h,k} (uncertainty.predictions)
    prediction_valid: np.ndarray  # (B, N) bool (uncertainty.prediction_valid)
    conformal_radius: np.ndarray  # (B, N, K) [m] conformal radii r_{h,k} (uncertainty.radius)
    uncertainty: UncertaintyState
    """Predictor history and conformal estimator state; ``predictions``, ``prediction_valid`` and
    ``conformal_radius`` above are its ``predictions``, ``prediction_valid`` and ``radius`` arrays."""
    plan: Any = None
    """``crowdgrid.envs.plan.StepPlan``: the config's constants for the step (set by ``sim.make_state``)."""

    @property
    def num_envs(self) -> int:
        """B."""
        return self.position.shape[0]

    @property
    def num_humans(self) -> int:
        """N."""
        return self.position.shape[1] - 1

    human_position = _view("position", _HUMANS, "(B, N, 2) [m] view.")
    human_velocity = _view("velocity", _HUMANS, "(B, N, 2) [m/s] view.")
    human_goal = _view("goal", _HUMANS, "(B, N, 2) [m] view.")
    human_radius = _view("radius", _HUMANS, "(B, N) [m] view.")
    human_v_pref = _view("v_pref", _HUMANS, "(B, N) [m/s] view.")
    robot_position = _view("position", _ROBOT, "(B, 2) [m] view.")
    robot_velocity = _view("velocity", _ROBOT, "(B, 2) [m/s] view.")
    robot_goal = _view("goal", _ROBOT, "(B, 2) [m] view.")
    robot_radius = _view("radius", _ROBOT, "(B,) [m] view.")
    robot_v_pref = _view("v_pref", _ROBOT, "(B,) [m/s] view.")

    @property
    def time(self) -> np.ndarray:
        """(B,) [s] simulated time n·dt."""
        return self.step_count * self.config.dt


def allocate_state(config: CrowdConfig, num_envs: int, pipeline: UncertaintyAllocator) -> CrowdState:
    """Zero-filled state of ``num_envs`` envs (call :func:`crowdgrid.envs.sim.reset` before stepping).

    ``pipeline``: the config's uncertainty pipeline (``state.plan.uncertainty``); its ``allocate`` gives
    ``state.uncertainty``, whose output arrays become ``predictions``, ``prediction_valid`` and
    ``conformal_radius``.
    """
    if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
        raise ValueError(f"num_envs must be an int >= 1, got {num_envs!r}")
    B, N, K = int(num_envs), config.num_humans, config.obs_steps
    A = N + 1
    f = np.float64
    uncertainty = pipeline.allocate(B, N)
    if uncertainty.radius.shape != (B, N, K):
        shape = uncertainty.radius.shape
        raise ValueError(f"the uncertainty pipeline allocated radii of shape {shape}, expected {(B, N, K)}")
    return CrowdState(
        config=config,
        position=np.zeros((B, A, 2), f),
        velocity=np.zeros((B, A, 2), f),
        goal=np.zeros((B, A, 2), f),
        radius=np.zeros((B, A), f),
        v_pref=np.zeros((B, A), f),
        max_speed=np.zeros((B, A), f),
        neighbor_dist=np.zeros((B, A), f),
        rushing=np.zeros((B, A), bool),
        group=np.full((B, A), -1, np.int64),
        formation_offset=np.zeros((B, A), f),
        compute=np.concatenate([np.ones((B, N), bool), np.zeros((B, 1), bool)], axis=1),
        perceived=np.concatenate([np.ones((B, N), bool), np.full((B, 1), config.robot_visible)], axis=1),
        max_neighbors=np.full((B, A), N, np.int64),
        step_count=np.zeros(B, np.int64),
        potential=np.zeros(B, f),
        path_length=np.zeros(B, f),
        episode_return=np.zeros(B, f),
        episode_cost=np.zeros(B, f),
        intrusion_steps=np.zeros(B, np.int64),
        intrusion_dist_sum=np.zeros(B, f),
        done=np.zeros(B, bool),
        visible=np.zeros((B, N), bool),
        predictions=uncertainty.predictions,
        prediction_valid=uncertainty.prediction_valid,
        conformal_radius=uncertainty.radius,
        uncertainty=uncertainty,
    )


def obstacle_polygons(config: CrowdConfig) -> tuple[np.ndarray, ...]:
    """``config.obstacles`` as read-only (V, 2) float64 arrays [m] (CCW), for :class:`WorldView`."""
    polygons = []
    for polygon in config.obstacles:
        a = np.array(polygon, dtype=np.float64)
        a.flags.writeable = False
        polygons.append(a)
    return tuple(polygons)


def world_view(state: CrowdState, b: int = 0, obstacles: tuple[np.ndarray, ...] | None = None) -> WorldView:
    """Ground-truth snapshot of env ``b`` (array copies) for scripted planners and the viewer.

    ``obstacles``: the config's polygons from :func:`obstacle_polygons` (pass them to reuse one tuple; built
    here when None).
    """
    s = state
    return WorldView(
        robot_position=s.position[b, -1].copy(),
        robot_velocity=s.velocity[b, -1].copy(),
        robot_radius=float(s.radius[b, -1]),
        robot_goal=s.goal[b, -1].copy(),
        robot_v_pref=float(s.v_pref[b, -1]),
        human_position=s.position[b, :-1].copy(),
        human_velocity=s.velocity[b, :-1].copy(),
        human_radius=s.radius[b, :-1].copy(),
        human_visible=s.visible[b].copy(),
        dt=float(s.config.dt),
        obstacles=obstacle_polygons(s.config) if obstacles is None else obstacles,
    )
