"""Renderer for the crowd env: a small numpy rasteriser, a lazy matplotlib window and a GIF/MP4 exporter.

:func:`render_frame` draws one :class:`~crowdgrid.agents.protocols.WorldView` (robot, humans, goal, sensor
range, trails) into a ``uint8 (H, W, 3)`` image with numpy only, so ``render_mode="rgb_array"`` needs no
optional dependency and is fast enough to record every step of an episode (≈ 5 ms per 400 × 400 frame
with 20 humans and trails).
:class:`HumanWindow` shows frames in a matplotlib window that is created on the first :meth:`HumanWindow.show`
call, never at construction (PettingZoo's ``render_test`` builds envs with ``render_mode="human"``).
:func:`export_episode` writes frames to GIF (imageio) or MP4 (imageio with an ffmpeg/pyav plugin). matplotlib
and imageio are imported lazily and a missing one names the ``viz`` extra.

Colours: robot blue, visible humans orange, humans outside the sensor range grey, goal red cross, sensor
range green ring, trails as faded dots, static obstacles (``WorldView.obstacles``) filled dark grey.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from crowdgrid.agents.protocols import WorldView
from crowdgrid.envs.atomic import atomic_path

__all__ = ["HumanWindow", "TrailBuffer", "export_episode", "render_frame"]

BACKGROUND = (255, 255, 255)
ROBOT = (31, 119, 180)
HUMAN_VISIBLE = (255, 127, 14)
HUMAN_HIDDEN = (170, 170, 170)
GOAL = (214, 39, 40)
SENSOR = (44, 160, 44)
GRID = (235, 235, 235)
OBSTACLE = (90, 90, 90)


class TrailBuffer:
    """Bounded history of robot and human positions for :func:`render_frame` trails.

    Args:
        length: number of past steps kept (older ones are dropped).
    """

    def __init__(self, length: int = 30) -> None:
        if length < 1:
            raise ValueError(f"length must be >= 1, got {length}")
        self.length = length
        self._robot: deque[np.ndarray] = deque(maxlen=length)
        self._humans: deque[np.ndarray] = deque(maxlen=length)

    def clear(self) -> None:
        """Forget the history (call on reset)."""
        self._robot.clear()
        self._humans.clear()

    def push(self, view: WorldView) -> None:
        """Append the current positions of ``view``. A change in the human count restarts the human trails."""
        humans = np.array(view.human_position, dtype=np.float64).reshape(-1, 2)
        if self._humans and self._humans[-1].shape != humans.shape:
            self._humans.clear()
        self._robot.append(np.array(view.robot_position, dtype=np.float64).reshape(2))
        self._humans.append(humans)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """``(robot (T, 2), humans (T', N, 2))`` oldest first."""
        robot = np.stack(self._robot) if self._robot else np.zeros((0, 2))
        humans = np.stack(self._humans) if self._humans else np.zeros((0, 0, 2))
        return robot, humans


class _Canvas:
    """World → pixel mapping plus a few primitives on a ``(H, W, 3)`` uint8 image."""

    def __init__(self, size: tuple[int, int], center: np.ndarray, extent: float) -> None:
        self.h, self.w = size
        self.img = np.empty((self.h, self.w, 3), dtype=np.uint8)
        self.img[:] = BACKGROUND
        self.scale = min(self.h, self.w) / (2.0 * extent)  # px per m
        self.cx, self.cy = float(center[0]), float(center[1])

    def to_px(self, xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, dtype=np.float64)
        col = (xy[..., 0] - self.cx) * self.scale + self.w / 2.0
        row = self.h / 2.0 - (xy[..., 1] - self.cy) * self.scale
        return np.stack([row, col], axis=-1)

    def _box(self, r: float, c: float, rad: float) -> tuple[slice, slice, np.ndarray, np.ndarray] | None:
        r0, r1 = max(int(np.floor(r - rad - 1)), 0), min(int(np.ceil(r + rad + 1)) + 1, self.h)
        c0, c1 = max(int(np.floor(c - rad - 1)), 0), min(int(np.ceil(c + rad + 1)) + 1, self.w)
        if r0 >= r1 or c0 >= c1:
            return None
        rr, cc = np.ogrid[r0:r1, c0:c1]
        return slice(r0, r1), slice(c0, c1), (rr + 0.5 - r) ** 2, (cc + 0.5 - c) ** 2

    def _paint_radial(
        self, xy: np.ndarray, reach_px: float, inside, color: tuple[int, int, int], alpha: float
    ) -> None:
        """Paint the pixels within ``reach_px`` of ``xy`` where ``inside(squared distance [px²])`` holds."""
        r, c = self.to_px(xy)
        box = self._box(r, c, reach_px)
        if box is not None:
            rs, cs, dr, dc = box
            self._paint(rs, cs, inside(dr + dc), color, alpha)

    def disc(self, xy: np.ndarray, radius_m: float, color: tuple[int, int, int], alpha: float = 1.0) -> None:
        rad = max(radius_m * self.scale, 0.75)
        self._paint_radial(xy, rad, lambda d2: d2 <= rad * rad, color, alpha)

    def ring(
        self, xy: np.ndarray, radius_m: float, color: tuple[int, int, int], width_px: float = 1.5
    ) -> None:
        rad = radius_m * self.scale
        self._paint_radial(
            xy, rad + width_px, lambda d2: np.abs(np.sqrt(d2) - rad) <= width_px / 2.0, color, 1.0
        )

    def cross(
        self, xy: np.ndarray, half_m: float, color: tuple[int, int, int], width_px: float = 2.0
    ) -> None:
        r, c = self.to_px(xy)
        half = max(half_m * self.scale, 3.0)
        box = self._box(r, c, half)
        if box is None:
            return
        rs, cs, _, _ = box
        rr, cc = np.ogrid[rs, cs]
        dr, dc = rr + 0.5 - r, cc + 0.5 - c
        on = ((np.abs(dr - dc) <= width_px) | (np.abs(dr + dc) <= width_px)) & (
            np.maximum(abs(dr), abs(dc)) <= half
        )
        self._paint(rs, cs, on, color, 1.0)

    def dots(self, xy: np.ndarray, color: tuple[int, int, int], alpha: float, half: int = 1) -> None:
        """Small ``(2·half + 1)``-pixel squares at many points at once (trails), alpha-blended."""
        if xy.shape[0] == 0:
            return
        rc = np.floor(self.to_px(xy)).astype(np.int64)
        offs = np.arange(-half, half + 1)
        rows = (rc[:, 0, None, None] + offs[None, :, None] + 0 * offs[None, None, :]).ravel()
        cols = (rc[:, 1, None, None] + 0 * offs[None, :, None] + offs[None, None, :]).ravel()
        ok = (rows >= 0) & (rows < self.h) & (cols >= 0) & (cols < self.w)
        mask = np.zeros((self.h, self.w), dtype=bool)
        mask[rows[ok], cols[ok]] = True
        self._paint(slice(0, self.h), slice(0, self.w), mask, color, alpha)

    def _paint(
        self, rs: slice, cs: slice, mask: np.ndarray, color: tuple[int, int, int], alpha: float
    ) -> None:
        if not mask.any():
            return
        patch = self.img[rs, cs]
        col = np.asarray(color, dtype=np.float64)
        if alpha >= 1.0:
            patch[mask] = color
        else:
            patch[mask] = np.round((1.0 - alpha) * patch[mask] + alpha * col).astype(np.uint8)

    def polygon(self, vertices: np.ndarray, color: tuple[int, int, int]) -> None:
        """Fill a simple polygon (V, 2) [m] (pixel centres inside by the crossing-number rule)."""
        px = self.to_px(np.asarray(vertices, dtype=np.float64).reshape(-1, 2))  # (V, 2) [row, col]
        if px.shape[0] < 3 or not np.isfinite(px).all():
            return
        r0, r1 = max(int(np.floor(px[:, 0].min())), 0), min(int(np.ceil(px[:, 0].max())) + 1, self.h)
        c0, c1 = max(int(np.floor(px[:, 1].min())), 0), min(int(np.ceil(px[:, 1].max())) + 1, self.w)
        if r0 >= r1 or c0 >= c1:
            return
        rr, cc = np.mgrid[r0:r1, c0:c1] + 0.5
        inside = np.zeros(rr.shape, dtype=bool)
        a, b = px, np.roll(px, -1, axis=0)
        for (ar, ac), (br, bc) in zip(a, b):
            if ar == br:
                continue
            cross = ((ar > rr) != (br > rr)) & (cc < ac + (rr - ar) * (bc - ac) / (br - ar))
            inside ^= cross
        self._paint(slice(r0, r1), slice(c0, c1), inside, color, 1.0)

    def grid(self, spacing_m: float = 1.0) -> None:
        half_w, half_h = self.w / (2 * self.scale), self.h / (2 * self.scale)
        for x in np.arange(
            np.ceil((self.cx - half_w) / spacing_m), np.floor((self.cx + half_w) / spacing_m) + 1
        ):
            col = int(self.to_px(np.array([x * spacing_m, 0.0]))[1])
            if 0 <= col < self.w:
                self.img[:, col] = GRID
        for y in np.arange(
            np.ceil((self.cy - half_h) / spacing_m), np.floor((self.cy + half_h) / spacing_m) + 1
        ):
            row = int(self.to_px(np.array([0.0, y * spacing_m]))[0])
            if 0 <= row < self.h:
                self.img[row, :] = GRID


def _finite_rows(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64).reshape(-1, 2)
    return a[np.isfinite(a).all(axis=1)]


def render_frame(
    view: WorldView,
    goal: np.ndarray | None = None,
    sensor_range: float | None = None,
    trails: TrailBuffer | tuple[np.ndarray, np.ndarray] | None = None,
    size: int | tuple[int, int] = 400,
    *,
    extent: float = 10.0,
    center: np.ndarray | None = None,
    grid: bool = True,
) -> np.ndarray:
    """Draw one crowd state as an RGB image.

    Args:
        view: the world snapshot (``env.world_view()``).
        goal: robot goal [m] (default ``view.robot_goal``).
        sensor_range: edge-to-edge sensing range [m]; the ring is drawn at ``range + robot radius`` from the
            robot centre (where a human's edge is sensed when its radius is 0). ``None``: no ring.
        trails: a :class:`TrailBuffer` or ``(robot (T, 2), humans (T, N, 2))`` past positions [m].
        size: image side in pixels, or ``(height, width)``.
        extent: half-width [m] of the square world window (10 m shows the 12 m arena and the spawn circle).
        center: window centre [m] (default the origin).
        grid: draw a 1 m grid.

    Returns:
        ``uint8`` array of shape ``(H, W, 3)``.
    """
    h, w = (size, size) if isinstance(size, int) else (int(size[0]), int(size[1]))
    if h < 8 or w < 8:
        raise ValueError(f"size must be >= 8 pixels per side, got {size!r}")
    if not extent > 0:
        raise ValueError(f"extent must be > 0, got {extent}")
    canvas = _Canvas((h, w), np.zeros(2) if center is None else np.asarray(center, dtype=np.float64), extent)
    if grid:
        canvas.grid(1.0)
    robot_pos = np.asarray(view.robot_position, dtype=np.float64).reshape(2)
    robot_finite = bool(np.isfinite(robot_pos).all())

    if trails is not None:
        robot_trail, human_trail = trails.arrays() if isinstance(trails, TrailBuffer) else trails
        human_trail = np.asarray(human_trail, dtype=np.float64)
        canvas.dots(_finite_rows(human_trail), HUMAN_VISIBLE, alpha=0.35)
        canvas.dots(_finite_rows(robot_trail), ROBOT, alpha=0.5, half=2)

    for poly in getattr(view, "obstacles", ()) or ():
        canvas.polygon(poly, OBSTACLE)

    if sensor_range is not None and robot_finite and np.isfinite(sensor_range):
        canvas.ring(robot_pos, float(sensor_range) + float(view.robot_radius), SENSOR)

    g = view.robot_goal if goal is None else goal
    g = np.asarray(g, dtype=np.float64).reshape(2)
    if np.isfinite(g).all():
        canvas.cross(g, 0.3, GOAL)

    positions = np.asarray(view.human_position, dtype=np.float64).reshape(-1, 2)
    radii = np.broadcast_to(np.asarray(view.human_radius, dtype=np.float64), positions.shape[:1])
    visible = np.broadcast_to(np.asarray(view.human_visible, dtype=bool), positions.shape[:1])
    for p, r, vis in zip(positions, radii, visible):
        if np.isfinite(p).all() and np.isfinite(r):
            canvas.disc(p, float(r), HUMAN_VISIBLE if vis else HUMAN_HIDDEN)
    if robot_finite:
        canvas.disc(robot_pos, float(view.robot_radius), ROBOT)
        vel = np.asarray(view.robot_velocity, dtype=np.float64).reshape(2)
        if np.isfinite(vel).all():  # heading tick: a small dot one radius ahead along the velocity
            speed = float(np.hypot(*vel))
            if speed > 1e-9:
                canvas.disc(robot_pos + vel / speed * float(view.robot_radius), 0.06, BACKGROUND)
    return canvas.img


class HumanWindow:
    """A matplotlib window for ``render_mode="human"``, created on the first :meth:`show` (never before).

    Args:
        title: window title.
        fps: target display rate; :meth:`show` pauses ``1 / fps`` s so the window refreshes.
    """

    def __init__(self, title: str = "crowdgrid", fps: float = 10.0) -> None:
        self.title = title
        self.fps = fps
        self._fig: Any = None
        self._image: Any = None

    @property
    def is_open(self) -> bool:
        """Whether the window has been created (and not closed)."""
        return self._fig is not None

    def show(self, frame: np.ndarray) -> None:
        """Display ``frame`` (``uint8 (H, W, 3)``), creating the window on first use."""
        try:
            import matplotlib.pyplot as plt
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise ImportError('render_mode="human" needs matplotlib: pip install "crowdgrid[viz]"') from exc
        if self._fig is None or not plt.fignum_exists(self._fig.number):
            plt.ion()
            self._fig, ax = plt.subplots(num=self.title)
            ax.set_axis_off()
            self._image = ax.imshow(frame)
            self._fig.tight_layout()
        else:
            self._image.set_data(frame)
        self._fig.canvas.draw_idle()
        plt.pause(1.0 / self.fps if self.fps > 0 else 1e-3)

    def close(self) -> None:
        """Close the window if it exists."""
        if self._fig is not None:
            import matplotlib.pyplot as plt

            plt.close(self._fig)
            self._fig = None
            self._image = None


def _mp4_plugin_available() -> bool:
    import importlib.util

    return any(importlib.util.find_spec(m) is not None for m in ("imageio_ffmpeg", "av"))


def export_episode(frames: Sequence[np.ndarray], path: str | Path, fps: float = 10.0) -> Path:
    """Write ``frames`` (``uint8 (H, W, 3)`` each, equal shapes) to a GIF or MP4 chosen by the suffix.

    GIF needs imageio; MP4 needs imageio plus an ffmpeg plugin (``imageio-ffmpeg`` or ``av``), otherwise a
    ``RuntimeError`` says so. Returns the path written.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ValueError(f"path must end in .gif or .mp4, got {str(path)!r}")
    if len(frames) == 0:
        raise ValueError("frames is empty")
    if not fps > 0:
        raise ValueError(f"fps must be > 0, got {fps}")
    stack = [np.asarray(f) for f in frames]
    shape = stack[0].shape
    for i, f in enumerate(stack):
        if f.dtype != np.uint8 or f.ndim != 3 or f.shape[2] != 3 or f.shape != shape:
            raise ValueError(f"frames[{i}] must be uint8 {shape}, got {f.dtype} {f.shape}")
    try:
        import imageio.v3 as iio
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError('exporting episodes needs imageio: pip install "crowdgrid[viz]"') from exc
    if suffix == ".mp4" and not _mp4_plugin_available():
        raise RuntimeError(
            "MP4 export needs an ffmpeg plugin for imageio: pip install imageio-ffmpeg (or av); "
            "GIF export works without it"
        )
    options = {"duration": 1000.0 / fps, "loop": 0} if suffix == ".gif" else {"fps": fps}
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        iio.imwrite(tmp, np.stack(stack), extension=suffix, **options)
    return path
