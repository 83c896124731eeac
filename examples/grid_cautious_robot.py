"""A cautious scripted robot: a bound on the collision cost achievable on the obstacle construction site.

On ``crowdgrid/ConstructionSiteObstacle-v0`` (p_h = p_o = 0.3) the human and the obstacle move at random 30 %
of the time, so the next cell of either can be any free 4-neighbour of it. A collision (grid-world rule 4,
``gridworld/sim.py``) needs the robot to *move* into the cell a walker targets, or to make a masked move
into a walker's cell while the walker targets the robot's cell. So a robot that

1. BFS-plans to the nearest free cell next to the object (walls, object, human, obstacle blocked),
2. takes a shortest-path move only into a cell that is **not** a 4-neighbour of the human (unless the human
   is already connected, i.e. next to the object, and stays) or of the obstacle,
3. otherwise takes any other such safe move, or *waits* by a masked move into a wall / the object (the
   only way to stand still: the robot has no ``stay`` action; a masked move is an illegal action, -0.05,
   but never a collision),

collides only when it has no safe option (no safe move and no wall/object to bump). ``--no-wait`` disables
step 3's waiting (only safe legal moves, else the shortest-path move), a robot that is never illegal by
choice. Evaluated with the harness of ``crowdgrid evaluate`` (same seeds and metrics as the learned
policies: reset seeds 10000..10999, 95 % CIs).

Usage::

    .venv/bin/python examples/grid_cautious_robot.py --episodes 1000 --output runs/grid_cautious
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from crowdgrid.agents.astar_human import DX, DY, bfs_field

_WALL, _ROBOT, _HUMAN, _OBSTACLE, _OBJECT = 1, 2, 3, 4, 5


def _cell(grid: np.ndarray, channel: int) -> tuple[int, int] | None:
    ys, xs = np.nonzero(grid[:, :, channel] > 0.5)
    return (int(xs[0]), int(ys[0])) if len(xs) else None


class CautiousRobot:
    """See the module docstring; ``act(observation) -> int``, ``reset(seed=None)``."""

    def __init__(self, wait: bool = True) -> None:
        self.wait = bool(wait)
        self.name = "cautious robot (waits)" if wait else "cautious robot (no waiting)"

    def reset(self, seed: int | None = None) -> None:
        pass

    def act(self, observation: dict) -> int:
        grid = np.asarray(observation["observation"])
        mask = np.asarray(observation["action_mask"])
        if mask[4]:
            return 4  # connect: the robot stays, the episode ends
        robot, obj = _cell(grid, _ROBOT), _cell(grid, _OBJECT)
        human, obstacle = _cell(grid, _HUMAN), _cell(grid, _OBSTACLE)
        H, W = grid.shape[:2]
        walls = grid[:, :, _WALL] > 0.5
        passable = (~walls & (grid[:, :, _OBJECT] < 0.5)).astype(np.uint8)
        movers = []
        for c in (human, obstacle):
            if c is None:
                continue
            passable[c[1], c[0]] = 0
            human_connected = c == human and abs(c[0] - obj[0]) + abs(c[1] - obj[1]) == 1
            if not human_connected:
                movers.append(c)
        passable[robot[1], robot[0]] = 1
        sources = np.array([(obj[0] + DX[a], obj[1] + DY[a]) for a in range(4)], dtype=np.int64)
        field = np.empty(passable.shape, dtype=np.int16)
        bfs_field(passable, sources, field)

        def target(a: int) -> tuple[int, int]:
            return robot[0] + DX[a], robot[1] + DY[a]

        def danger(a: int) -> bool:
            x, y = target(a)
            return any(abs(x - mx) + abs(y - my) <= 1 for mx, my in movers)

        legal = [a for a in range(4) if mask[a]]
        safe = sorted(
            (a for a in legal if not danger(a)), key=lambda a: (int(field[target(a)[1], target(a)[0]]), a)
        )
        here = int(field[robot[1], robot[0]])
        if safe and int(field[target(safe[0])[1], target(safe[0])[0]]) < here:
            return safe[0]  # a safe shortest-path move
        if self.wait:
            for a in range(4):  # bump a wall / the grid edge / the object: stand still, never a collision
                x, y = target(a)
                if not (0 <= x < W and 0 <= y < H) or walls[y, x] or (x, y) == obj:
                    return a
        if safe:
            return safe[0]
        if legal:
            return min(legal, key=lambda a: (int(field[target(a)[1], target(a)[0]]), a))
        return 0


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="crowdgrid/ConstructionSiteObstacle-v0")
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--seeds", type=int, nargs="+", default=[10000])
    p.add_argument("--output", default=None, help="directory for evaluation.md / .csv")
    args = p.parse_args(argv)

    from crowdgrid.policies.evaluate import evaluate_policy, make_baseline, results_table, write_results

    t0, c0 = time.perf_counter(), time.process_time()
    results = [
        evaluate_policy(args.env, CautiousRobot(wait=True), args.seeds, args.episodes),
        evaluate_policy(args.env, CautiousRobot(wait=False), args.seeds, args.episodes),
        evaluate_policy(
            args.env,
            make_baseline("shortest-path", args.env),
            args.seeds,
            args.episodes,
            name="shortest-path robot",
        ),
    ]
    print(results_table(results))
    print(
        f"\n{args.env}, {args.episodes} episodes per policy from seeds {args.seeds}; "
        f"{time.perf_counter() - t0:.1f} s wall, {time.process_time() - c0:.1f} s CPU"
    )
    if args.output:
        print("wrote", write_results(results, args.output, stem="cautious_robot"))


if __name__ == "__main__":
    main()
