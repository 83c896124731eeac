"""Scripted robot baselines for the crowd env: the ORCA and social-force rows of the seed paper's tables.

Both implement :class:`crowdgrid.agents.protocols.RobotPlanner` and act on the privileged
:class:`~crowdgrid.agents.protocols.WorldView` (ground-truth positions and velocities), seeing only the
humans flagged ``human_visible`` (inside the sensor range), as CrowdNav's ``orca`` and ``social_force``
robot policies do:

* :class:`ORCARobot` — ORCA (van den Berg et al., ISRR 2009; :mod:`crowdgrid.agents.orca`) with the robot as
  the only computed agent: inflated radius r̂ = r + 0.01 + 0.15 = 0.46 m for r = 0.3 m, v_max = v_pref,
  reciprocity c = 0.5 (the robot assumes the humans share the avoidance, as RVO2 does, even though
  ``robot_visible=False`` humans ignore it), τ = τ_o = 5 s, neighbour distance 10 m and at most 10
  neighbours (CrowdNav's ``ORCA`` policy defaults), preferred velocity unit(g − p)·min(‖g − p‖, v_pref).
* :class:`SocialForceRobot` — the CrowdNav social force (model ``"sf"``, A = 2, B = 1, KI = 1;
  :mod:`crowdgrid.agents.social_force`) with the robot as the only computed agent.

Reference options (issue 3; measured effects in the README's crowd *Baselines* section and
``tools/crowd_baseline_hypotheses.py``): ``perception`` (:data:`PERCEPTIONS`: the visible humans by
default, CrowdNav++'s ``last_human_states`` memory — what the reference robots are handed in
``CrowdSimVarNum.step``: ``self.robot.act(self.last_human_states)`` — or everyone), and for ORCA
``max_neighbors=None`` (all), ``human_velocities`` and ``frozen_radii`` (CrowdNav's ``ORCA.predict`` keeps
one RVO2 simulator while the agent count is unchanged). :data:`REFERENCE_OPTIONS` collects the ones that
reproduce the reference robots. Seed paper: Yao et al., "Towards Generalizable Safety in Crowd Navigation
via Conformal Uncertainty Handling", CoRL 2025 (Tables I–II, rows ORCA and SF); reference code: Liu et al.,
CrowdNav++ (ICRA 2023), built on Chen et al., CrowdNav (ICRA 2019).

Later baselines (IGP, DWA-like, LB-SGD, MPC) implement the same protocol and register a name with
:func:`register_planner`, so :func:`make_planner` (and the evaluation helper) can build them by name.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from crowdgrid.agents.geometry import polygon_edges
from crowdgrid.agents.orca import orca_step
from crowdgrid.agents.protocols import RobotPlanner, WorldView
from crowdgrid.agents.social_force import social_force_step

__all__ = [
    "PERCEPTIONS",
    "REFERENCE_OPTIONS",
    "HumanMemory",
    "ORCARobot",
    "SocialForceRobot",
    "make_planner",
    "planner_names",
    "register_planner",
]


PERCEPTIONS = ("visible", "memory", "all")
"""Which humans a planner reacts to (``perception=``):

* ``"visible"`` — only the humans flagged ``human_visible`` now (inside the sensor range), with their
  true state;
* ``"memory"`` — every slot of CrowdNav++'s ``last_human_states``
  (``crowd_sim_var_num.update_last_human_states``, "Plan A"): a visible human with its true state; a
  human unseen since the episode began at the placeholder (15, 15) m with v = 0 and r = 0.3 m; a human
  seen before but not now at its last seen state, extrapolated at its last seen velocity
  (``p ← p + v·dt`` every step). The reference robot's ORCA / SF policies get this array
  (``robot.act(last_human_states)``; from our reading of the CrowdNav++ code, not verified offline);
* ``"all"`` — every human with its true state (no sensor range).
"""
REFERENCE_OPTIONS: dict[str, dict[str, object]] = {
    "orca": {"perception": "memory", "frozen_radii": True},
    "sf": {"perception": "memory"},
}
"""Planner options that reproduce the reference robots (CrowdNav++ / GenSafeNav ``ORCA`` and
``social_force`` on ``last_human_states``): ``make_planner(name, **REFERENCE_OPTIONS[name])``. Not the
defaults: the robots act on the visible humans, and frozen radii are a reference defect kept only to
compare with the paper's Tables I–II."""
PLACEHOLDER_POSITION = (15.0, 15.0)
"""CrowdNav++'s position [m] for a human not seen since reset (``update_last_human_states``, reset branch)."""
PLACEHOLDER_RADIUS = 0.3
"""CrowdNav++'s radius [m] for that placeholder."""


class HumanMemory:
    """CrowdNav++'s ``last_human_states`` (see :data:`PERCEPTIONS`, ``"memory"``) kept from world views.

    ``update(world)`` is called once per env step, on the post-step world; the first call after
    :meth:`reset` (or when the human count changes) is the env's reset branch.
    """

    def __init__(self) -> None:
        self.position: np.ndarray | None = None
        self.velocity: np.ndarray | None = None
        self.radius: np.ndarray | None = None

    def reset(self) -> None:
        """Forget everything (a new episode)."""
        self.position = self.velocity = self.radius = None

    def update(self, world: WorldView) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Remembered (N, 2) positions [m], (N, 2) velocities [m/s] and (N,) radii [m] of every slot."""
        hp = np.asarray(world.human_position, dtype=np.float64).reshape(-1, 2)
        hv = np.asarray(world.human_velocity, dtype=np.float64).reshape(-1, 2)
        hr = np.asarray(world.human_radius, dtype=np.float64).reshape(-1)
        visible = np.asarray(world.human_visible, dtype=bool).reshape(-1)
        n = hp.shape[0]
        if visible.shape[0] != n:
            raise ValueError("world.human_visible must have one entry per human")
        if self.position is None or self.position.shape[0] != n:
            self.position = np.tile(np.asarray(PLACEHOLDER_POSITION, dtype=np.float64), (n, 1))
            self.velocity = np.zeros((n, 2))
            self.radius = np.full(n, PLACEHOLDER_RADIUS)
        else:
            self.position = self.position + self.velocity * float(world.dt)
        self.position[visible] = hp[visible]
        self.velocity[visible] = hv[visible]
        self.radius[visible] = hr[visible]
        return self.position.copy(), self.velocity.copy(), self.radius.copy()


def _check_perception(perception: str) -> str:
    if perception not in PERCEPTIONS:
        raise ValueError(f"perception must be one of {PERCEPTIONS}, got {perception!r}")
    return perception


def _visible(world: WorldView) -> np.ndarray:
    visible = np.asarray(world.human_visible, dtype=bool).reshape(-1)
    if visible.shape[0] != np.asarray(world.human_position).reshape(-1, 2).shape[0]:
        raise ValueError("world.human_visible must have one entry per human")
    return np.flatnonzero(visible)


def _stack_robot_and_humans(
    world: WorldView, perception: str = "visible", memory: HumanMemory | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(1, 1 + H, 2) positions, velocities and (1, 1 + H) radii: robot first, then the perceived humans."""
    if perception == "memory":
        if memory is None:
            raise ValueError("perception='memory' needs a HumanMemory")
        hp, hv, hr = memory.update(world)
    else:
        if perception == "visible":
            idx = _visible(world)
        else:
            _visible(world)  # shape check
            idx = np.arange(np.asarray(world.human_position).reshape(-1, 2).shape[0])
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

    Static obstacles of the env (``WorldView.obstacles``, ``CrowdConfig.obstacles``) enter as RVO2 obstacle
    lines with horizon τ_o; the social-force robot ignores them.

    Args:
        safety_space: s [m] in r̂ = r + 0.01 + s (robot and humans).
        neighbor_dist: D [m].
        max_neighbors: M; ``None`` = every perceived human (CrowdNav++ sets M to the number of humans).
        time_horizon: τ [s].
        time_horizon_obst: τ_o [s].
        collaboration: c ∈ (0, 1] (0.5: reciprocal).
        perception: which humans it reacts to, see :data:`PERCEPTIONS`.
        human_velocities: use the humans' velocities (True, as CrowdNav's policy does) or treat them as
            standing still (False).
        frozen_radii: reuse the radii of the first call while the number of perceived humans stays the same,
            across episodes too (``reset`` keeps them). Hypothesis from our reading of CrowdNav /
            CrowdNav++'s ``ORCA.predict`` (not verified offline): it rebuilds its RVO2 simulator only when
            ``getNumAgents()`` changes and afterwards sets positions and velocities only; with
            ``perception="memory"`` (always N slots) the radii of the first step of the first episode are
            then used for the whole evaluation (placeholders: 0.3 m). Results depend on that first step.
    """

    def __init__(
        self,
        *,
        safety_space: float = 0.15,
        neighbor_dist: float = 10.0,
        max_neighbors: int | None = 10,
        time_horizon: float = 5.0,
        time_horizon_obst: float = 5.0,
        collaboration: float = 0.5,
        perception: str = "visible",
        human_velocities: bool = True,
        frozen_radii: bool = False,
    ) -> None:
        if max_neighbors is not None and max_neighbors < 0:
            raise ValueError(f"max_neighbors must be >= 0 or None, got {max_neighbors}")
        if not neighbor_dist >= 0.0:
            raise ValueError(f"neighbor_dist must be >= 0, got {neighbor_dist}")
        if not 0.0 < collaboration <= 1.0:
            raise ValueError(f"collaboration must be in (0, 1], got {collaboration}")
        self.safety_space = float(safety_space)
        self.neighbor_dist = float(neighbor_dist)
        self.max_neighbors = None if max_neighbors is None else int(max_neighbors)
        self.time_horizon = float(time_horizon)
        self.time_horizon_obst = float(time_horizon_obst)
        self.collaboration = float(collaboration)
        self.perception = _check_perception(perception)
        self.human_velocities = bool(human_velocities)
        self.frozen_radii = bool(frozen_radii)
        self._memory = HumanMemory()
        self._sim_radius: np.ndarray | None = None  # radii the "simulator" was built with (frozen_radii)

    def reset(self, seed: int | None = None) -> None:
        """Forget the remembered humans (``perception="memory"``); otherwise stateless."""
        self._memory.reset()

    def act(self, observation: dict[str, np.ndarray], world: WorldView) -> np.ndarray:
        """Velocity command (2,) [m/s], ‖·‖ ≤ v_pref."""
        _check_world(world)
        position, velocity, radius = _stack_robot_and_humans(world, self.perception, self._memory)
        if not self.human_velocities:
            velocity[0, 1:] = 0.0
        if self.frozen_radii:
            if self._sim_radius is None or self._sim_radius.shape != radius.shape:
                self._sim_radius = radius.copy()
            radius = self._sim_radius.copy()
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
        m = n - 1 if self.max_neighbors is None else self.max_neighbors
        out = orca_step(
            position,
            velocity,
            radius,
            pref,
            max_speed,
            np.full((1, n), self.neighbor_dist),
            np.full((1, n), m, dtype=np.int64),
            compute,
            np.ones((1, n), dtype=bool),
            np.ones((1, n), dtype=bool),
            np.full((1, n), -1, dtype=np.int64),
            time_horizon=self.time_horizon,
            time_horizon_obst=self.time_horizon_obst,
            dt=float(world.dt),
            safety_space=self.safety_space,
            collaboration=self.collaboration,
            obstacles=getattr(world, "obstacles", ()) or None,  # orca_step converts and caches the polygons
        )
        return _clip(out[0, 0], v_pref)


class SocialForceRobot:
    """Social-force robot baseline (the paper's "SF" row): CrowdNav's SF with A = 2, B = 1, KI = 1.

    Static obstacles of the env (``WorldView.obstacles``) repel it like the SF humans
    (:func:`crowdgrid.agents.social_force.obstacle_acceleration`, one term per polygon); without obstacles
    the command is the plain CrowdNav SF one.

    Args:
        A: interaction strength [m/s²].
        B: interaction range [m].
        KI: inverse relaxation time [1/s].
        perception: which humans it reacts to, see :data:`PERCEPTIONS`.
    """

    def __init__(
        self, *, A: float = 2.0, B: float = 1.0, KI: float = 1.0, perception: str = "visible"
    ) -> None:
        if not B > 0.0:
            raise ValueError(f"B must be > 0, got {B}")
        self.A = float(A)
        self.B = float(B)
        self.KI = float(KI)
        self.perception = _check_perception(perception)
        self._memory = HumanMemory()
        self._obstacles: tuple[object, np.ndarray, np.ndarray] | None = None

    def _obstacle_arrays(self, polygons) -> tuple[np.ndarray, np.ndarray] | tuple[None, None]:
        """(edges, starts) of ``world.obstacles`` (cached per tuple object), or (None, None) if none."""
        if not polygons:
            return None, None
        if self._obstacles is None or self._obstacles[0] is not polygons:
            self._obstacles = (polygons, *polygon_edges(polygons))
        return self._obstacles[1], self._obstacles[2]

    def reset(self, seed: int | None = None) -> None:
        """Forget the remembered humans (``perception="memory"``); otherwise stateless."""
        self._memory.reset()

    def act(self, observation: dict[str, np.ndarray], world: WorldView) -> np.ndarray:
        """Velocity command (2,) [m/s], ‖·‖ ≤ v_pref."""
        _check_world(world)
        position, velocity, radius = _stack_robot_and_humans(world, self.perception, self._memory)
        n = position.shape[1]
        goal = position.copy()
        goal[0, 0] = np.asarray(world.robot_goal, dtype=np.float64)
        v_pref = np.zeros((1, n))
        v_pref[0, 0] = float(world.robot_v_pref)
        compute = np.zeros((1, n), dtype=bool)
        compute[0, 0] = True
        edges, starts = self._obstacle_arrays(getattr(world, "obstacles", ()))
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
            obstacle_edges=edges,
            obstacle_starts=starts,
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


def _lazy(target: str) -> Callable[..., RobotPlanner]:
    """Factory for ``module:attr``, imported on first use (the seed baselines live in their own modules)."""

    def factory(**kwargs) -> RobotPlanner:
        import importlib

        module, attr = target.split(":")
        return getattr(importlib.import_module(module), attr)(**kwargs)

    factory.__name__ = target.split(":")[1]
    return factory


_PLANNERS: dict[str, Callable[..., RobotPlanner]] = {
    "orca": ORCARobot,
    "sf": SocialForceRobot,
    "lbsgd": _lazy("crowdgrid.agents.lbsgd:LBSGDController"),
    "igp": _lazy("crowdgrid.agents.igp:IGPPlanner"),
    "mgigp": _lazy("crowdgrid.agents.igp:MultiGoalIGPPlanner"),
    "gp-noncoop": _lazy("crowdgrid.agents.igp:NonCooperativeGPPlanner"),
    "dwa": _lazy("crowdgrid.agents.dwa:ReactivePlanner"),
    "mpc": _lazy("crowdgrid.agents.mpc:SamplingMPC"),
}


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
