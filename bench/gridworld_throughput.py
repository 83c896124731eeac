"""Throughput of the construction-site grid world vs Minigrid, measured side by side (not a test).

Prints env-steps/s of
* Minigrid ``MiniGrid-Empty-8x8-v0`` with random actions (via ``gymnasium.make``, and ``.unwrapped``);
* the PettingZoo parallel env (the B = 1 shell), random masked actions, obstacle on, p_h = p_o = 0.3,
  once for the whole loop (incl. the masked-action sampler) and once for ``env.step`` + ``reset`` alone;
* the batched core (rules only, in-kernel autoreset) at B = 1, 256, 4096;
* the VectorEnv (rules + observations + masks + info arrays, copies returned) at the same sizes;
with the ratios to Minigrid. Each figure is given per wall-clock second and per CPU second of this
process (``time.process_time``): on a shared machine the CPU-second figure is the one that does not
depend on how many other jobs are running; the load average is printed with the table.

Usage: ``python bench/gridworld_throughput.py [--seconds 2] [--repeats 3]`` (best of the repeats).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from crowdgrid.gridworld import construction_site_v0
from crowdgrid.gridworld.config import GridConfig
from crowdgrid.gridworld.sim import GridCore
from crowdgrid.gridworld.vector import ConstructionSiteVectorEnv

CONFIG = dict(obstacle=True, p_h=0.3, p_o=0.3)


class Clock:
    """Wall and CPU time of a timed region (accumulating)."""

    def __init__(self) -> None:
        self.wall = 0.0
        self.cpu = 0.0

    def __enter__(self):
        self._w, self._c = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc) -> None:
        self.wall += time.perf_counter() - self._w
        self.cpu += time.process_time() - self._c


def bench_minigrid(seconds: float, unwrapped: bool) -> tuple[float, float]:
    import gymnasium
    import minigrid  # noqa: F401  (registers the MiniGrid ids)

    env = gymnasium.make("MiniGrid-Empty-8x8-v0")
    if unwrapped:
        env = env.unwrapped
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    n, clock = 0, Clock()
    while clock.wall < seconds:
        with clock:
            for _ in range(500):
                _, _, term, trunc, _ = env.step(int(rng.integers(3)))
                if term or trunc:
                    env.reset()
        n += 500
    return n / clock.wall, n / clock.cpu


def bench_pettingzoo(seconds: float) -> tuple[tuple[float, float], tuple[float, float]]:
    env = construction_site_v0.parallel_env(**CONFIG)
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    for _ in range(1000):  # warm-up (Numba cache load)
        obs, _, term, trunc, _ = env.step({"robot_0": 4})
        if term["robot_0"] or trunc["robot_0"]:
            obs, _ = env.reset()
    n, loop, step = 0, Clock(), Clock()
    while loop.wall < seconds:
        with loop:
            for _ in range(1000):
                legal = np.flatnonzero(obs["robot_0"]["action_mask"])
                a = int(legal[int(rng.random() * legal.size)]) if legal.size else 4
                with step:
                    obs, _, term, trunc, _ = env.step({"robot_0": a})
                    if term["robot_0"] or trunc["robot_0"]:
                        obs, _ = env.reset()
        n += 1000
    return (n / loop.wall, n / loop.cpu), (n / step.wall, n / step.cpu)


def bench_core(num_envs: int, seconds: float, observe: bool) -> tuple[float, float]:
    if observe:
        env = ConstructionSiteVectorEnv(num_envs, **CONFIG)
        env.reset(seed=0)
    else:
        core = GridCore(GridConfig(**CONFIG), num_envs)
        for i in range(num_envs):
            core.seed(i, np.random.default_rng(i))
        core.reset()
    actions = np.random.default_rng(1).integers(0, 5, size=(64, num_envs))
    steps, clock = 0, Clock()
    while clock.wall < seconds:
        with clock:
            for k in range(16):
                if observe:
                    env.step(actions[(steps + k) % 64])
                else:
                    core.actions[:, 0] = actions[(steps + k) % 64]
                    core.step_core(autoreset=True)
        steps += 16
    return steps * num_envs / clock.wall, steps * num_envs / clock.cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="time per measurement [s]")
    parser.add_argument("--repeats", type=int, default=3, help="repeats per measurement (best is shown)")
    args = parser.parse_args()
    sec = args.seconds

    def best(fn, *a):
        runs = [fn(*a) for _ in range(args.repeats)]
        return max(r[0] for r in runs), max(r[1] for r in runs)

    load_before = os.getloadavg()[0]
    rows = [
        ("Minigrid MiniGrid-Empty-8x8-v0 (gymnasium.make)", best(bench_minigrid, sec, False)),
        ("Minigrid MiniGrid-Empty-8x8-v0 (.unwrapped)", best(bench_minigrid, sec, True)),
    ]
    pz = [bench_pettingzoo(sec) for _ in range(args.repeats)]
    rows.append(
        (
            "PettingZoo parallel env, loop incl. masked sampler",
            tuple(max(p[0][i] for p in pz) for i in (0, 1)),
        )
    )
    rows.append(
        ("PettingZoo parallel env, env.step + reset only", tuple(max(p[1][i] for p in pz) for i in (0, 1)))
    )
    for b in (1, 256, 4096):
        rows.append((f"batched core (rules, autoreset), B = {b}", best(bench_core, b, sec, False)))
    for b in (1, 256, 4096):
        rows.append((f"VectorEnv (rules + obs + masks), B = {b}", best(bench_core, b, sec, True)))
    load_after = os.getloadavg()[0]
    mg_wall, mg_cpu = rows[0][1]
    print(
        f"{'configuration':54s} {'steps/s wall':>14s} {'steps/CPU-s':>14s} {'x MG wall':>10s} "
        f"{'x MG CPU':>9s}"
    )
    for name, (wall, cpu) in rows:
        print(f"{name:54s} {wall:14,.0f} {cpu:14,.0f} {wall / mg_wall:10.1f} {cpu / mg_cpu:9.1f}")
    print(
        f"obstacle on, p_h = p_o = 0.3; best of {args.repeats} x {sec:g} s; x MG = ratio to Minigrid via "
        f"gymnasium.make; load average {load_before:.1f} -> {load_after:.1f} on {os.cpu_count()} CPUs"
    )
    print("targets: PettingZoo >= 50,000 steps/s and >= 5x Minigrid; batched core >= 2,000,000 at B = 4096")


if __name__ == "__main__":
    main()
