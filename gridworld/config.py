"""Configuration of the construction-site grid world (the CONCERT collaborative-transport grid world).

One frozen dataclass describes a run; it is validated in ``__post_init__`` and round-trips through
:func:`dataclasses.asdict`. Bad values raise ``ValueError`` naming the field.
"""

from __future__ import annotations

import math
import numbers
import warnings
from dataclasses import asdict, dataclass, fields
from typing import Any

from crowdgrid.envs.config import apply_max_cycles

__all__ = ["DEFAULT_WAYPOINTS", "MAX_SIZE", "GridConfig", "RENDER_MODES", "TASKS"]

DEFAULT_WAYPOINTS: tuple[tuple[int, int], ...] = ((8, 2), (5, 2), (7, 4), (2, 5), (3, 8))
"""The seed's obstacle patrol, ``(x, y)`` cells, visited in order and looped."""

TASKS = ("connect", "transport")
MAX_SIZE = 512
"""Largest grid side [cells] (distance fields are int16; memory is O(H * W) per cached object cell)."""
RENDER_MODES = ("human", "ansi", "rgb_array")


def _no_effect(name: str, value: Any, why: str) -> None:
    warnings.warn(f"GridConfig.{name}={value!r} has no effect: {why}", UserWarning, stacklevel=4)


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_real(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


@dataclass(frozen=True, slots=True)
class GridConfig:
    """Every knob of the construction site. Defaults are the seed's base setting (10 x 10, 40 steps)."""

    width: int = 10
    """Grid width [cells] including the wall border (one cell = 0.5 m). Ignored when ``layout`` is given
    (the layout fixes the size); giving both with different sizes is an error."""
    height: int = 10
    """Grid height [cells] including the wall border."""
    max_steps: int = 40
    """Time limit [steps]; the episode is truncated after this many steps (``max_cycles`` is an alias)."""
    p_h: float = 0.0
    """Probability that the human's move is uniformly random over {left, right, up, down, stay} instead of
    its next A* step, in [0, 1]."""
    p_o: float = 0.0
    """Probability that the obstacle's move is random instead of its next patrol step, in [0, 1]."""
    obstacle: bool = False
    """Whether the waypoint-patrolling obstacle is on the site (a ``O`` in ``layout`` also turns it on)."""
    waypoints: tuple[tuple[int, int], ...] = DEFAULT_WAYPOINTS
    """Obstacle patrol ``(x, y)`` cells, visited in order then looped; the obstacle starts on the first
    (or on the layout's ``O``). Checked against the site (inside, not a wall, reachable) even without the
    obstacle, except the default route, which a smaller or custom site need not contain."""
    layout: str | None = None
    """ASCII map (``#`` wall, ``.`` free, ``R`` robot, ``H`` human, ``O`` obstacle, ``B`` object, ``G``
    goal); items not drawn are placed at random. ``None``: an empty ``width x height`` site with a wall
    border."""
    task: str = "connect"
    """``"connect"`` (success = robot connected to the object) or ``"transport"`` (then the human guides the
    human-object-robot compound to the goal; success = object on the goal)."""
    strict_masks: bool = False
    """If true a masked (but in-range) action raises ``ValueError`` instead of counting as illegal."""
    render_mode: str | None = None
    """``None``, ``"human"`` (prints the ANSI map), ``"ansi"`` (returns it) or ``"rgb_array"``."""
    reward_step: float = -0.01
    """Reward added on every robot action."""
    reward_illegal: float = -0.05
    """Reward added (on top of ``reward_step``) for an illegal action: a collision or a masked move."""
    reward_connect: float = 1.0
    """Reward for the robot's successful connect."""
    reward_goal: float = 1.0
    """Transport task only: reward on the step the object reaches the goal (ours)."""
    expose_human: bool = False
    """Expose the human as PettingZoo agent ``human_0`` (actions 0-3 move, 4 = stay/connect)."""
    expose_obstacle: bool = False
    """Expose the obstacle as PettingZoo agent ``obstacle_0`` (actions 0-3 move, 4 = stay)."""
    connected_flags: bool = False
    """Append two constant observation channels: robot connected, human connected (ours)."""
    egocentric: int = 0
    """Radius r [cells] of an egocentric ``(2r + 1, 2r + 1, L)`` crop centred on the robot (cells outside the
    grid read as wall); 0 = the global grid (ours)."""
    flat_observation: bool = False
    """Give ``observation`` flattened to ``(H * W * L,)`` (row-major over y, x, channel) instead of
    ``(H, W, L)``, for MLP policies."""
    box_observation: bool = False
    """Observation space a plain ``Box`` (the grid, as ``flat_observation`` / ``egocentric`` shape it)
    instead of the ``{"observation", "action_mask"}`` Dict; the mask is then only in
    ``infos[agent]["action_mask"]``. For stock RLlib modules, Stable-Baselines3 and SuperSuit (ours)."""

    def __post_init__(self) -> None:
        for name in ("width", "height", "max_steps", "egocentric"):
            value = getattr(self, name)
            if not _is_int(value):
                raise ValueError(f"{name} must be an int, got {value!r}")
        if self.width < 3 or self.height < 3:
            raise ValueError(
                f"grid too small: width={self.width}, height={self.height} (need at least 3 x 3 including "
                "the wall border, and enough free cells for every item)"
            )
        if self.width > MAX_SIZE or self.height > MAX_SIZE:
            raise ValueError(
                f"width and height must be in [3, {MAX_SIZE}] cells, got {self.width} x {self.height}"
            )
        size = self.layout_size
        if size is not None and max(size) > MAX_SIZE:
            raise ValueError(
                f"layout must be at most {MAX_SIZE} x {MAX_SIZE} cells, got {size[0]} x {size[1]}"
            )
        side = max(size) if size is not None else max(self.width, self.height)
        if not 0 <= self.egocentric <= side:
            raise ValueError(
                f"egocentric must be in [0, {side}] cells (0 = global grid; at most the grid size), "
                f"got {self.egocentric}"
            )
        if not 1 <= self.max_steps <= 10**7:
            raise ValueError(f"max_steps must be in [1, 10^7], got {self.max_steps}")
        for name in ("p_h", "p_o", "reward_step", "reward_illegal", "reward_connect", "reward_goal"):
            value = getattr(self, name)
            if not _is_real(value) or not math.isfinite(value):
                raise ValueError(f"{name} must be a finite number, got {value!r}")
        for name in ("p_h", "p_o"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {value!r}")
        for name in (
            "obstacle",
            "strict_masks",
            "expose_human",
            "expose_obstacle",
            "connected_flags",
            "flat_observation",
            "box_observation",
        ):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")
        if self.expose_obstacle and not self.obstacle_on:
            raise ValueError("expose_obstacle=True needs the obstacle: set obstacle=True (or draw an 'O')")
        if self.task not in TASKS:
            raise ValueError(f"task must be one of {TASKS}, got {self.task!r}")
        if self.render_mode is not None and self.render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be None or one of {RENDER_MODES}, got {self.render_mode!r}")
        if self.layout is not None and not isinstance(self.layout, str):
            raise ValueError(f"layout must be an ASCII string or None, got {type(self.layout).__name__}")
        try:
            waypoints = tuple((int(x), int(y)) for x, y in self.waypoints)
            ok = all(
                isinstance(v, numbers.Integral) and not isinstance(v, bool) for w in self.waypoints for v in w
            )
        except (TypeError, ValueError):
            ok = False
        if not ok or len(waypoints) == 0:
            raise ValueError(
                f"waypoints must be a non-empty sequence of (x, y) int cells, got {self.waypoints!r}"
            )
        object.__setattr__(self, "waypoints", waypoints)
        if not self.obstacle_on:
            if self.p_o != 0.0:
                _no_effect("p_o", self.p_o, "the obstacle is off (obstacle=False and no 'O' in the layout)")
            if self.waypoints != DEFAULT_WAYPOINTS:
                _no_effect("waypoints", self.waypoints, "the obstacle is off, so they are not checked either")
        if self.task == "connect" and self.reward_goal != 1.0:
            _no_effect("reward_goal", self.reward_goal, "it is only paid in the transport task")

    @classmethod
    def from_kwargs(cls, **config: Any) -> GridConfig:
        """Build from keyword arguments; ``max_cycles`` is accepted as an alias of ``max_steps``."""
        config = apply_max_cycles(config)
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(config) - known)
        if unknown:
            raise ValueError(f"unknown grid-world config field(s) {unknown}; known: {sorted(known)}")
        return cls(**config)

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (YAML-friendly: waypoints become lists)."""
        out = asdict(self)
        out["waypoints"] = [list(w) for w in self.waypoints]
        return out

    @property
    def layout_size(self) -> tuple[int, int] | None:
        """``(width, height)`` of ``layout`` (rows as :func:`~crowdgrid.gridworld.layouts.parse_layout`
        reads them), None without a layout."""
        if not isinstance(self.layout, str):
            return None
        rows = [line.strip() for line in self.layout.strip("\n").splitlines() if line.strip()]
        return (max((len(r) for r in rows), default=0), len(rows))

    @property
    def obstacle_on(self) -> bool:
        """Whether the obstacle is simulated (flag or an ``O`` drawn in the layout)."""
        return self.obstacle or (self.layout is not None and "O" in self.layout)
