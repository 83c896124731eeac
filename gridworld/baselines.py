"""Scripted robots for the construction site, acting from the observation dict alone.

* :class:`ShortestPathRobot`: BFS (over cells free of walls, the object, the human and the obstacle, as
  seen now) to the nearest free cell next to the object, then ``connect``; among equally short moves it
  prefers cells not next to the human or the obstacle (they may step there: a collision). The scripted
  comparison of the RLlib demo.
* :class:`RandomMaskedRobot`: uniform over the legal actions of the mask.

Both: ``reset(seed=None)`` and ``act(observation: dict) -> int``.
"""

from __future__ import annotations

import numpy as np

from crowdgrid.agents.astar_human import DX, DY, bfs_field

__all__ = ["RandomMaskedRobot", "ShortestPathRobot"]

_WALL, _ROBOT, _HUMAN, _OBSTACLE, _OBJECT = 1, 2, 3, 4, 5


def _cell(grid: np.ndarray, channel: int) -> tuple[int, int] | None:
    ys, xs = np.nonzero(grid[:, :, channel] > 0.5)
    return (int(xs[0]), int(ys[0])) if len(xs) else None


class ShortestPathRobot:
    """Go to the nearest free cell next to the object along a shortest path, then connect.

    If its last legal move did not happen (a collision: the human or obstacle wanted the same cell), it
    takes its second-best move once, which breaks the deadlock with a deterministic (``p_h = 0``) human.
    """

    def __init__(self) -> None:
        self._last: tuple[tuple[int, int], int] | None = None

    def reset(self, seed: int | None = None) -> None:
        """Forget the last move (call at every episode start)."""
        self._last = None

    def act(self, observation: dict) -> int:
        grid = np.asarray(observation["observation"])
        mask = np.asarray(observation["action_mask"])
        if grid.ndim != 3 or grid.shape[2] < 6:
            raise ValueError(
                f"ShortestPathRobot needs the global (H, W, L) grid observation, got shape {grid.shape} "
                "(egocentric / flat_observation are not supported)"
            )
        if mask[4]:
            self._last = None
            return 4
        legal = [a for a in range(4) if mask[a]]
        if not legal:
            return 4  # nothing is legal: an illegal action is unavoidable
        robot, obj = _cell(grid, _ROBOT), _cell(grid, _OBJECT)
        if robot is None or obj is None:
            return legal[0]
        passable = ((grid[:, :, _WALL] < 0.5) & (grid[:, :, _OBJECT] < 0.5)).astype(np.uint8)
        others = [c for c in (_cell(grid, _HUMAN), _cell(grid, _OBSTACLE)) if c is not None]
        for x, y in others:
            passable[y, x] = 0
        passable[robot[1], robot[0]] = 1
        sources = np.array([(obj[0] + DX[a], obj[1] + DY[a]) for a in range(4)], dtype=np.int64)
        field = np.empty(passable.shape, dtype=np.int16)
        bfs_field(passable, sources, field)

        def score(a: int) -> tuple[int, int, int]:
            x, y = robot[0] + DX[a], robot[1] + DY[a]
            near = sum(abs(x - ox) + abs(y - oy) <= 1 for ox, oy in others)
            return (int(field[y, x]), near, a)

        ranked = sorted(legal, key=score)
        choice = ranked[0]
        if self._last is not None and self._last == (robot, choice) and len(ranked) > 1:
            choice = ranked[1]  # the same move from the same cell failed last step
        self._last = (robot, choice)
        return choice


class RandomMaskedRobot:
    """Uniformly random legal action (``connect`` if nothing is legal)."""

    def __init__(self, seed: int | None = None) -> None:
        self._rng = np.random.default_rng(seed)

    def reset(self, seed: int | None = None) -> None:
        if seed is not None:
            self._rng = np.random.default_rng(seed)

    def act(self, observation: dict) -> int:
        legal = np.flatnonzero(np.asarray(observation["action_mask"]))
        if legal.size == 0:
            return 4
        return int(legal[self._rng.integers(legal.size)])
