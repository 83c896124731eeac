"""Small protocols shared by the behaviour models, the scripted robot planners and the evaluation harness."""

from __future__ import annotations

from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np

__all__ = ["RobotPlanner", "WorldView"]


class WorldView(NamedTuple):
    """Read-only ground-truth snapshot of one crowd env, for scripted planners (privileged information).

    The crowd env returns it from ``world_view()`` after ``reset``/``step``. Arrays are copies.
    """

    robot_position: np.ndarray  # (2,) [m]
    robot_velocity: np.ndarray  # (2,) [m/s]
    robot_radius: float  # [m]
    robot_goal: np.ndarray  # (2,) [m]
    robot_v_pref: float  # [m/s]
    human_position: np.ndarray  # (N, 2) [m]
    human_velocity: np.ndarray  # (N, 2) [m/s]
    human_radius: np.ndarray  # (N,) [m]
    human_visible: np.ndarray  # (N,) bool, inside the robot's sensor range (and active)
    dt: float  # [s]
    obstacles: tuple[np.ndarray, ...] = ()  # static CCW polygons, each (V, 2) [m] (CrowdConfig.obstacles)


@runtime_checkable
class RobotPlanner(Protocol):
    """A scripted robot policy for the crowd env (ORCA, social force, DWA-like, IGP, LB-SGD, MPC, ...).

    ``act`` returns the holonomic velocity command ``(v_x, v_y)`` [m/s]; the env norm-clips it to v_pref.
    Planners may read the observation dict, the privileged :class:`WorldView`, or both.
    """

    def reset(self, seed: int | None = None) -> None:
        """Forget any per-episode state (history, RNG)."""
        ...

    def act(self, observation: dict[str, np.ndarray], world: WorldView) -> np.ndarray:
        """Velocity command (2,) [m/s] for the current step."""
        ...
