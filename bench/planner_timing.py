"""CPU time per decision of the seed baseline planners at 20 humans (budget: IGP ≤ 50 ms per call on one
core).

Replays ``--steps`` consecutive world views and observations of one ``crowdgrid/CrowdNav-v0`` episode
(20 humans, the ORCA robot driving, ``sensor_range=100`` so that all 20 humans are visible) and times each
planner's ``act`` on them with ``time.thread_time`` (CPU time of this thread: a loaded machine inflates it
less than wall time, though cache contention still does). GP planners get ``neighbor_dist=100`` so that
every human enters the interaction (the worst case); ``--env-neighbourhood`` keeps their 5 m default.
The first call, which loads or compiles the Numba kernels, is reported apart. Run with
``OMP_NUM_THREADS=1`` for a one-core figure.

Measured on the shared 2-core machine (load average 13–15, two training jobs at higher priority; CPU time,
so wall time was larger), ``--steps 30``::

    | planner | first call [ms] | median [ms] | mean [ms] | max [ms] | decisions/s (CPU) |
    | lbsgd | 2 | 0.4 | 0.5 | 1.7 | 1831 |
    | igp | 24 | 18.2 | 17.9 | 23.7 | 56 |
    | mgigp | 22 | 25.0 | 24.5 | 27.7 | 41 |
    | gp-noncoop | 38 | 66.3 | 62.6 | 93.7 | 16 |
    | dwa | 1 | 0.4 | 0.4 | 0.7 | 2425 |
    | mpc | 10 | 9.4 | 9.4 | 10.1 | 106 |

IGP and mgIGP meet the 50 ms budget with all 20 humans interacting; the non-cooperative planner
(N_r·N_h·n·K ≈ 8·10⁶ pair-step terms) does not in this worst case.

Usage::

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 nice -n 19 python bench/planner_timing.py
    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 nice -n 19 python bench/planner_timing.py --planners igp \
        --steps 10
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

from crowdgrid.agents.planners import make_planner
from crowdgrid.envs.evaluation import episode_seeds, make_crowd_env

PLANNERS = ("lbsgd", "igp", "mgigp", "gp-noncoop", "dwa", "mpc")
WIDE = {
    "igp": {"neighbor_dist": 100.0},
    "mgigp": {"neighbor_dist": 100.0},
    "gp-noncoop": {"neighbor_dist": 100.0},
}


def record(steps: int, warmup: int = 8) -> list[tuple[dict, object]]:
    """(observation, world) pairs of one episode after ``warmup`` steps."""
    env = make_crowd_env("crowdgrid/CrowdNav-v0", metrics=False, sensor_range=100.0)
    driver = make_planner("orca")
    seed = episode_seeds([7], 1)[0][1]
    obs, _ = env.reset(seed=seed)
    out = []
    for k in range(warmup + steps):
        world = env.world_view()
        if k >= warmup:
            out.append((obs["robot_0"], world))
        obs, _, term, trunc, _ = env.step({"robot_0": driver.act(obs["robot_0"], world)})
        if term["robot_0"] or trunc["robot_0"]:
            obs, _ = env.reset(seed=seed + 1)
    env.close()
    return out


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--planners", nargs="+", default=list(PLANNERS))
    p.add_argument("--steps", type=int, default=30)
    p.add_argument("--env-neighbourhood", action="store_true", help="GP planners use their 5 m default")
    args = p.parse_args(argv)
    warnings.simplefilter("ignore", RuntimeWarning)  # IGP's low-ESS warnings
    frames = record(args.steps)
    print(f"{len(frames)} decisions per planner, {frames[0][1].human_position.shape[0]} humans (all visible)")
    print("| planner | first call [ms] | median [ms] | mean [ms] | max [ms] | decisions/s (CPU) |")
    print("|---|---|---|---|---|---|")
    for name in args.planners:
        planner = make_planner(name, **({} if args.env_neighbourhood else WIDE.get(name, {})))
        planner.reset(seed=0)
        times = []
        for k, (obs, world) in enumerate(frames):
            start = time.thread_time()
            planner.act(obs, world)
            times.append(time.thread_time() - start)
            if k == 0:
                first = times.pop()
        ms = 1e3 * np.array(times)
        print(
            f"| {name} | {1e3 * first:.0f} | {np.median(ms):.1f} | {ms.mean():.1f} | {ms.max():.1f} | "
            f"{1e3 / ms.mean():.0f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
