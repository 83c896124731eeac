"""Throughput of the construction-site grid world vs Minigrid, measured side by side (not a test).

Prints env-steps/s of
* the PettingZoo parallel env (B = 1 shell), random masked actions, obstacle on, p_h = p_o = 0.3;
* the same env's ``step`` alone (actions drawn outside the timed region are not possible, as they depend on
  the mask, so the loop figure includes the sampler; the step-only figure subtracts nothing: it is timed);
* the batched core (rules only, autoreset) at B = 1, 256, 4096, and the VectorEnv (rules + observations +
  masks) at the same sizes;
* Minigrid ``MiniGrid-Empty-8x8-v0`` with random actions (``action_space.sample()``-free, an integer draw);
and the ratios. Usage: ``python bench/gridworld_throughput.py [--seconds 2]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from crowdgrid.gridworld import construction_site_v0
from crowdgrid.gridworld.config import GridConfig
from crowdgrid.gridworld.sim import GridCore
from crowdgrid.gridworld.vector import ConstructionSiteVectorEnv

CONFIG = dict(obstacle=True, p_h=0.3, p_o=0.3)


def bench_pettingzoo(seconds: float) -> tuple[float, float]:
    env = construction_site_v0.parallel_env(**CONFIG)
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    for _ in range(1000):  # warm-up (Numba cache load)
        obs, _, term, trunc, _ = env.step({"robot_0": 4})
        if term["robot_0"] or trunc["robot_0"]:
            obs, _ = env.reset()
    n, step_time = 0, 0.0
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        for _ in range(1000):
            legal = np.flatnonzero(obs["robot_0"]["action_mask"])
            a = int(legal[int(rng.random() * legal.size)]) if legal.size else 4
            t0 = time.perf_counter()
            obs, _, term, trunc, _ = env.step({"robot_0": a})
            if term["robot_0"] or trunc["robot_0"]:
                obs, _ = env.reset()
            step_time += time.perf_counter() - t0
            n += 1
    total = time.perf_counter() - start
    return n / total, n / step_time


def bench_core(num_envs: int, seconds: float, observe: bool) -> float:
    if observe:
        env = ConstructionSiteVectorEnv(num_envs, **CONFIG)
        env.reset(seed=0)
    else:
        core = GridCore(GridConfig(**CONFIG), num_envs)
        for i in range(num_envs):
            core.seed(i, np.random.default_rng(i))
        core.reset()
    actions = np.random.default_rng(1).integers(0, 5, size=(64, num_envs))
    steps = 0
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        for k in range(16):
            if observe:
                env.step(actions[(steps + k) % 64])
            else:
                core.actions[:, 0] = actions[(steps + k) % 64]
                core.step_core(autoreset=True)
        steps += 16
    return steps * num_envs / (time.perf_counter() - start)


def bench_minigrid(seconds: float, unwrapped: bool = False) -> float:
    import gymnasium
    import minigrid  # noqa: F401  (registers the MiniGrid ids)

    env = gymnasium.make("MiniGrid-Empty-8x8-v0")
    if unwrapped:
        env = env.unwrapped
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    n = 0
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        for _ in range(500):
            _, _, term, trunc, _ = env.step(int(rng.integers(3)))
            if term or trunc:
                env.reset()
            n += 1
    return n / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="time per measurement [s]")
    args = parser.parse_args()
    sec = args.seconds
    rows = []
    mg = bench_minigrid(sec)
    mg_raw = bench_minigrid(sec, unwrapped=True)
    pz_loop, pz_step = bench_pettingzoo(sec)
    rows.append(("Minigrid MiniGrid-Empty-8x8-v0 (gymnasium.make, random)", mg))
    rows.append(("Minigrid MiniGrid-Empty-8x8-v0 (.unwrapped, no wrappers)", mg_raw))
    rows.append(("PettingZoo parallel env, loop incl. masked sampler", pz_loop))
    rows.append(("PettingZoo parallel env, env.step + reset only", pz_step))
    for b in (1, 256, 4096):
        rows.append((f"batched core (rules, autoreset), B = {b}", bench_core(b, sec, observe=False)))
    for b in (1, 256, 4096):
        rows.append((f"VectorEnv (rules + obs + masks), B = {b}", bench_core(b, sec, observe=True)))
    print(f"{'configuration':60s} {'env-steps/s':>14s} {'x Minigrid':>11s} {'x unwrapped':>12s}")
    for name, value in rows:
        print(f"{name:60s} {value:14,.0f} {value / mg:11.1f} {value / mg_raw:12.1f}")
    print(
        "(obstacle on, p_h = p_o = 0.3; targets: PettingZoo >= 50,000/s and >= 5x Minigrid; "
        "core >= 2,000,000/s at B = 4096)"
    )


if __name__ == "__main__":
    main()
