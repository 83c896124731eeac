"""Reactive "dynamic window"-like planner (the ``dwa`` planner).

Reference: Trautman, Ma, Murray and Krause, *Robot Navigation in Dense Human Crowds: the Case for
Cooperation*, ICRA 2013, §V-B.4 ("Reactive Navigation", after Fox, Burgard and Thrun's dynamic window
approach, IEEE RAM 1997).

The robot only moves forward along the unit vector u to its goal. Each step it considers the constant-speed
profiles v ∈ {0, Δv, …, v_pref} (Δv = ``speed_step`` = 0.1 m/s; the seed's slow robot used 0–0.3 m/s in
steps of 0.05), predicts every visible human ``stop_time`` = 0.5 s ahead (the robot's stopping time) with
constant velocity, checks ‖p_r + v u τ − p̂_h(τ)‖ ≥ r_r + r_h + ``margin`` (0.1 m) at τ = 0.05, 0.10, …, 0.5 s,
and drives the fastest profile that passes every check, or stops if none does. A speed that would overshoot
the goal within one step is capped at ‖g − p_r‖/Δt (the profile is still checked at its grid speed).

Deviation: the humans may be predicted by their GP mean or CV; this planner uses CV (the world view's
velocity, which equals the last step's displacement over Δt).
"""

from __future__ import annotations

import numpy as np

from crowdgrid.agents.protocols import WorldView

__all__ = ["ReactivePlanner"]


class ReactivePlanner:
    """The reactive planner of the module docstring.

    Args:
        speed_step: Δv of the speed grid [m/s].
        stop_time: prediction and check horizon [s].
        check_step: spacing of the check times [s].
        margin: extra clearance over r_r + r_h [m].
    """

    name = "dwa"

    def __init__(
        self,
        *,
        speed_step: float = 0.1,
        stop_time: float = 0.5,
        check_step: float = 0.05,
        margin: float = 0.1,
    ) -> None:
        if not speed_step > 0.0:
            raise ValueError(f"speed_step must be > 0, got {speed_step}")
        if not (stop_time > 0.0 and 0.0 < check_step <= stop_time):
            raise ValueError(f"need 0 < check_step <= stop_time, got {check_step}, {stop_time}")
        self.speed_step = float(speed_step)
        self.stop_time = float(stop_time)
        self.check_step = float(check_step)
        self.margin = float(margin)

    def reset(self, seed: int | None = None) -> None:
        """Stateless; nothing to forget."""

    def speeds(self, v_pref: float) -> np.ndarray:
        """The speed grid {0, Δv, …, v_pref} [m/s] (v_pref is always included)."""
        grid = np.arange(0.0, v_pref + 1e-9, self.speed_step)
        return grid if grid.size and np.isclose(grid[-1], v_pref) else np.append(grid, v_pref)

    def safe_profiles(self, world: WorldView) -> tuple[np.ndarray, np.ndarray]:
        """(speeds (S,), safe (S,) bool) along the goal direction."""
        rp = np.asarray(world.robot_position, dtype=np.float64)
        to_goal = np.asarray(world.robot_goal, dtype=np.float64) - rp
        dist = float(np.hypot(*to_goal))
        u = to_goal / dist if dist > 0.0 else np.zeros(2)
        speeds = self.speeds(float(world.robot_v_pref))
        visible = np.asarray(world.human_visible, dtype=bool).reshape(-1)
        hp = np.asarray(world.human_position, dtype=np.float64).reshape(-1, 2)[visible]
        hv = np.asarray(world.human_velocity, dtype=np.float64).reshape(-1, 2)[visible]
        hr = np.asarray(world.human_radius, dtype=np.float64).reshape(-1)[visible]
        if hp.shape[0] == 0:
            return speeds, np.ones(speeds.shape, dtype=bool)
        count = int(round(self.stop_time / self.check_step))
        taus = self.check_step * np.arange(1, count + 1)  # (T,)
        robot = rp + speeds[:, None, None] * taus[None, :, None] * u  # (S, T, 2)
        humans = hp[None, :, :] + taus[:, None, None] * hv[None, :, :]  # (T, n, 2)
        gap = np.linalg.norm(robot[:, :, None, :] - humans[None], axis=-1)  # (S, T, n)
        clearance = float(world.robot_radius) + hr + self.margin
        return speeds, np.all(gap >= clearance, axis=(1, 2))

    def act(self, observation: dict[str, np.ndarray], world: WorldView) -> np.ndarray:
        """Velocity command (2,) [m/s]: the fastest safe profile, or 0."""
        speeds, safe = self.safe_profiles(world)
        moving = safe & (speeds > 0.0)
        if not np.any(moving):
            return np.zeros(2)
        rp = np.asarray(world.robot_position, dtype=np.float64)
        to_goal = np.asarray(world.robot_goal, dtype=np.float64) - rp
        dist = float(np.hypot(*to_goal))
        speed = min(float(speeds[moving].max()), dist / float(world.dt))
        return to_goal / dist * speed if dist > 0.0 else np.zeros(2)
