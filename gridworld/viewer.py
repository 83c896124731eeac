"""Drawing a construction site: ANSI text and RGB arrays; GIF writer (imageio, the ``viz`` extra).

The viewer only reads a :class:`~crowdgrid.gridworld.state.GridState` (env 0 unless ``index`` is given).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from crowdgrid.envs.atomic import atomic_path
from crowdgrid.gridworld.state import BX, BY, GX, GY, HX, HY, OX, OY, RX, RY, GridState

__all__ = ["COLORS", "render_ansi", "render_rgb", "save_gif"]

COLORS = {
    "free": (235, 235, 230),
    "wall": (60, 60, 60),
    "goal": (120, 200, 120),
    "object": (170, 110, 40),
    "robot": (40, 90, 220),
    "human": (230, 150, 40),
    "obstacle": (200, 40, 40),
}


def _items(state: GridState, index: int) -> list[tuple[str, int, int]]:
    row = state.ints[index]
    items = [("goal", row[GX], row[GY]), ("object", row[BX], row[BY])]
    if row[OX] >= 0:
        items.append(("obstacle", row[OX], row[OY]))
    items += [("human", row[HX], row[HY]), ("robot", row[RX], row[RY])]
    return [(n, int(x), int(y)) for n, x, y in items]


def render_ansi(state: GridState, index: int = 0) -> str:
    """ASCII map in the layout alphabet (``# . R H O B G``; a walker on the goal shows the walker)."""
    walls = state.site.walls
    chars = np.where(walls == 1, "#", ".").astype("<U1")
    letters = {"goal": "G", "object": "B", "obstacle": "O", "human": "H", "robot": "R"}
    for name, x, y in _items(state, index):
        chars[y, x] = letters[name]
    return "\n".join("".join(r) for r in chars)


def render_rgb(state: GridState, index: int = 0, cell: int = 24) -> np.ndarray:
    """RGB image (H * cell, W * cell, 3) uint8 of env ``index``."""
    walls = state.site.walls
    H, W = walls.shape
    img = np.empty((H, W, 3), dtype=np.uint8)
    img[:] = COLORS["free"]
    img[walls == 1] = COLORS["wall"]
    img = np.repeat(np.repeat(img, cell, axis=0), cell, axis=1)
    yy, xx = np.mgrid[0:cell, 0:cell]
    c = (cell - 1) / 2.0
    disc = (xx - c) ** 2 + (yy - c) ** 2 <= (0.38 * cell) ** 2
    square = (np.abs(xx - c) <= 0.35 * cell) & (np.abs(yy - c) <= 0.35 * cell)
    for name, x, y in _items(state, index):
        tile = img[y * cell : (y + 1) * cell, x * cell : (x + 1) * cell]
        if name == "goal":
            tile[:] = COLORS["goal"]
        elif name == "object":
            tile[square] = COLORS["object"]
        else:
            tile[disc] = COLORS[name]
    img[::cell, :] = (img[::cell, :] * 0.85).astype(np.uint8)
    img[:, ::cell] = (img[:, ::cell] * 0.85).astype(np.uint8)
    return img


def render_mode_frame(state: GridState, render_mode: str | None, index: int = 0):
    """What ``render()`` returns for ``render_mode``: RGB frame, ANSI text, or ``None`` (``"human"`` prints).

    The one render dispatch shared by the PettingZoo, single-agent and vector shells.
    """
    if render_mode is None:
        return None
    if render_mode == "rgb_array":
        return render_rgb(state, index)
    text = render_ansi(state, index)
    if render_mode == "human":
        print(text)
        return None
    return text


def save_gif(frames: Sequence[np.ndarray], path: str | Path, fps: float = 4.0) -> Path:
    """Write RGB frames to an animated GIF (needs ``imageio``: ``pip install "crowdgrid[viz]"``)."""
    try:
        import imageio.v2 as imageio
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ImportError('save_gif needs imageio: pip install "crowdgrid[viz]"') from exc
    if len(frames) == 0:
        raise ValueError("frames is empty: nothing to write")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        imageio.mimsave(tmp, [np.asarray(f, dtype=np.uint8) for f in frames], duration=1.0 / fps, loop=0)
    return path
