"""Scripted robot baselines for the crowd env: the ORCA and social-force rows of the seed paper's tables.

Both implement :class:`crowdgrid.agents.protocols.RobotPlanner` and act on the privileged
:class:`~crowdgrid.agents.protocols.WorldView` (ground-truth positions and velocities), seeing only the
humans flagged ``human_visible`` (inside the sensor range), as CrowdNav's ``orca`` and ``social_force``
robot policies do (``crowd.md`` §6.5):

* :class:`ORCARobot` — ORCA (van den Berg et al., ISRR 2009; :mod:`crowdgrid.agents.orca`) with the robot as
  the only computed agent: inflated radius r̂ = r + 0.01 + 0.15 = 0.46 m for r = 0.3 m, v_max = v_pref,
  reciprocity c = 0.5 (the robot assumes the humans share the avoidance, as RVO2 does, even though
  ``robot_visible=False`` humans ignore it), τ = τ_o = 5 s, neighbour distance 10 m and at most 10
  neighbours (CrowdNav's ``ORCA`` policy defaults), preferred velocity unit(g − p)·min(‖g − p‖, v_pref).
* :class:`SocialForceRobot` — the CrowdNav social force (model ``"sf"``, A = 2, B = 1, KI = 1;
  :mod:`crowdgrid.agents.social_force`) with the robot as the only computed agent.

Later baselines (IGP, DWA-like, LB-SGD, MPC) implement the same protocol and register a name with
:func:`register_planner`, so :func:`make_planner` (and the evaluation helper) can build them by name.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from crowdgrid.agents.orca import orca_step
from crowdgrid.agents.protocols import RobotPlanner, WorldView
from crowdgrid.agents.social_force import social_force_step

__all__ = ["ORCARobot", "SocialForceRobot", "make_planner", "planner_names", "register_planner"]


def _visible(world: WorldView) -> np.ndarray:
    visible = np.asarray(world.human_visible, dtype=bool).reshape(-1)
    if visible.shape[0] != np.asarray(world.human_position).reshape(-1, 2).shape[0]:
        raise ValueError("world.human_visible must have one entry per human")
    return np.flatnonzero(visible)


def _stack_robot_and_humans(world: WorldView) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(1, 1 + H, 2) positions, velocities and (1, 1 + H) radii: robot first, then the visible humans."""
    idx = _visible(world)
    hp = np.asarray(world.human_position, dtype=np.float64).reshape(-1, 2)[idx]
    hv = np.asarray(world.human_velocity, dtype=np.float64).reshape(-1, 2)[idx]
    hr = np.asarray(world.human_radius, dtype=np.float64).reshape(-1)[idx]
    position = np.concatenate([np.asarray(world.robot_position, dtype=np.float64).reshape(1, 2), hp])[None]
    velocity = np.concatenate([np.asarray(world.robot_velocity, dtype=np.float64).reshape(1, 2), hv])[None]
    radius = np.concatenate([[float(world.robot_radius)], hr])[None]
    return position, velocity, radius


def _check_world(world: WorldView) -> None:
    for name in ("robot_position", "robot_velocity", "robot_goal"):
        value = np.asarray(getattr(world, name), dtype=np.float64)
        if value.shape != (2,) or not np.all(np.isfinite(value)):
            raise ValueError(f"world.{name} must be a finite (2,) array, got {value!r}")
    if not (np.isfinite(world.robot_v_pref) and world.robot_v_pref >= 0.0):
        raise ValueError(f"world.robot_v_pref must be finite and >= 0, got {world.robot_v_pref}")
    if not (np.isfinite(world.dt) and world.dt > 0.0):
        raise ValueError(f"world.dt must be > 0, got {world.dt}")


class ORCARobot:
    """ORCA robot baseline (the paper's "ORCA" row).

    Args:
        safety_space: s [m] in r̂ = r + 0.01 + s (robot and humans).
        neighbor_dist: D [m].
        max_neighbors: M.
        time_horizon: τ [s].
        time_horizon_obst: τ_o [s].
        collaboration: c ∈ (0, 1] (0.5: reciprocal).
    """

    def __init__(
        self,
        *,
        safety_space: float = 0.15,
        neighbor_dist: float = 10.0,
        max_neighbors: int = 10,
        time_horizon: float = 5.0,
        time_horizon_obst: float = 5.0,
        collaboration: float = 0.5,
    ) -> None:
        if max_neighbors < 0:
            raise ValueError(f"max_neighbors must be >= 0, got {max_neighbors}")
        if not neighbor_dist >= 0.0:
            raise ValueError(f"neighbor_dist must be >= 0, got {neighbor_dist}")
        self.safety_space = float(safety_space)
        self.neighbor_dist = float(neighbor_dist)
        self.max_neighbors = int(max_neighbors)
        self.time_horizon = float(time_horizon)
        self.time_horizon_obst = float(time_horizon_obst)
        self.collaboration = float(collaboration)

    def reset(self, seed: int | None = None) -> None:
        """Stateless; nothing to forget."""

    def act(self, observation: dict[str, np.ndarray], world: WorldView) -> np.ndarray:
        """Velocity command (2,) [m/s], ‖·‖ ≤ v_pref."""
        _check_world(world)
        position, velocity, radius = _stack_robot_and_humans(world)
        n = position.shape[1]
        to_goal = np.asarray(world.robot_goal, dtype=np.float64) - position[0, 0]
        dist = float(np.hypot(*to_goal))
        v_pref = float(world.robot_v_pref)
        pref = np.zeros((1, n, 2))
        if dist > 0.0:
            pref[0, 0] = to_goal / dist * min(dist, v_pref)
        max_speed = np.full((1, n), v_pref)
        compute = np.zeros((1, n), dtype=bool)
        compute[0, 0] = True
        out = orca_step(
            position,
            velocity,
            radius,
            pref,
            max_speed,
            np.full((1, n), self.neighbor_dist),
            np.full((1, n), self.max_neighbors, dtype=np.int64),
            compute,
            np.ones((1, n), dtype=bool),
            np.ones((1, n), dtype=bool),
            np.full((1, n), -1, dtype=np.int64),
            time_horizon=self.time_horizon,
            time_horizon_obst=self.time_horizon_obst,
            dt=float(world.dt),
            safety_space=self.safety_space,
            collaboration=self.collaboration,
        )
        return _clip(out[0, 0], v_pref)


class SocialForceRobot:
    """Social-force robot baseline (the paper's "SF" row): CrowdNav's SF with A = 2, B = 1, KI = 1.

    Args:
        A: interaction strength [m/s²].
        B: interaction range [m].
        KI: inverse relaxation time [1/s].
    """

    def __init__(self, *, A: float = 2.0, B: float = 1.0, KI: float = 1.0) -> None:
        self.A = float(A)
        self.B = float(B)
        self.KI = float(KI)

    def reset(self, seed: int | None = None) -> None:
        """Stateless; nothing to forget."""

    def act(self, observation: dict[str, np.ndarray], world: WorldView) -> np.ndarray:
        """Velocity command (2,) [m/s], ‖·‖ ≤ v_pref."""
        _check_world(world)
        position, velocity, radius = _stack_robot_and_humans(world)
        n = position.shape[1]
        goal = position.copy()
        goal[0, 0] = np.asarray(world.robot_goal, dtype=np.float64)
        v_pref = np.zeros((1, n))
        v_pref[0, 0] = float(world.robot_v_pref)
        compute = np.zeros((1, n), dtype=bool)
        compute[0, 0] = True
        out = social_force_step(
            position,
            velocity,
            radius,
            goal,
            v_pref,
            compute,
            np.ones((1, n), dtype=bool),
            dt=float(world.dt),
            model="sf",
            A=self.A,
            B=self.B,
            KI=self.KI,
        )
        return _clip(out[0, 0], float(world.robot_v_pref))


def _clip(command: np.ndarray, v_pref: float) -> np.ndarray:
    """Norm-clip to v_pref (removes float rounding above the cap); float64 (2,)."""
    command = np.asarray(command, dtype=np.float64).copy()
    speed = float(np.hypot(*command))
    if speed > v_pref > 0.0:
        command *= v_pref / speed
    elif v_pref == 0.0:
        command[:] = 0.0
    return command


_PLANNERS: dict[str, Callable[..., RobotPlanner]] = {"orca": ORCARobot, "sf": SocialForceRobot}


def register_planner(name: str, factory: Callable[..., RobotPlanner]) -> None:
    """Make ``factory(**kwargs)`` available as ``make_planner(name, **kwargs)``.

    Raises:
        ValueError: if ``name`` is already taken.
    """
    if name in _PLANNERS:
        raise ValueError(f"planner {name!r} is already registered")
    _PLANNERS[name] = factory


def planner_names() -> list[str]:
    """The registered planner names, sorted."""
    return sorted(_PLANNERS)


def make_planner(name: str, **kwargs) -> RobotPlanner:
    """Build a scripted robot planner by name (``"orca"``, ``"sf"``, or a registered one).

    Raises:
        ValueError: for an unknown name (the message lists the known ones).
    """
    try:
        factory = _PLANNERS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown planner {name!r}; known: {planner_names()}") from None
    return factory(**kwargs)
