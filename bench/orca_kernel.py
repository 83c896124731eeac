"""Crowd-kernel throughput: our Numba ORCA / social force against RVO2 (``pyrvo``), side by side.

World-steps/s for a circle-crossing world of N = 20 agents (radius U(0.3, 0.5) m, v_pref U(0.5, 1.5) m/s,
neighbour distance U(5, 10) m, preferred speed capped at 1 m/s; an agent that reaches its goal turns back,
so the crowd keeps crossing). Every mode recomputes the preferred velocities each step and integrates
p ← p + v·dt, so all do the same work. Modes:

* ``numba loop``: the serial kernel called from a Numba loop (pure kernel cost, no Python);
* ``raw kernel``: ``orca_step_kernel`` called once per step from Python (no input checks);
* ``orca_step``: the public, validating wrapper called once per step from Python, with the preferred
  velocities computed in NumPy (what a Python env step does);
* ``pyrvo do_step``: RVO2 (C++, float32) via pybind11, prefs set per agent from Python, then ``do_step``;
* ``B=256``: 256 worlds per call, serial kernel and ``prange`` kernel (what ``orca_step`` uses from
  ``PARALLEL_MIN_BATCH`` envs on), in env-steps/s (worlds × steps / s). Each timed run starts from fresh
  worlds, so the batched figures (fewer steps per run) cover more of the early, sparser phase.

Each figure is the median of 5 warm runs. Run: ``.venv/bin/python bench/orca_kernel.py [--steps 2000]``.
Single-env modes use one core; set ``NUMBA_NUM_THREADS`` to choose the threads of the batched mode.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numba as nb
import numpy as np

from crowdgrid.agents.orca import (
    _NO_OBSTACLES,
    orca_kernel_parallel,
    orca_kernel_serial,
    orca_params,
    orca_step,
)
from crowdgrid.agents.social_force import _NO_EXTRA, _sf_crowdnav, social_force_step

DT = 0.25
CAP = 1.0


def world(rng: np.random.Generator, B: int, n: int):
    theta = rng.uniform(0, 2 * np.pi, (B, n))
    position = 6 * np.sqrt(2) * np.stack([np.cos(theta), np.sin(theta)], -1) + rng.uniform(-1, 1, (B, n, 2))
    return dict(
        position=position,
        goal=-position,
        velocity=np.zeros((B, n, 2)),
        radius=rng.uniform(0.3, 0.5, (B, n)),
        max_speed=rng.uniform(0.5, 1.5, (B, n)),
        neighbor_dist=rng.uniform(5, 10, (B, n)),
        max_neighbors=np.full((B, n), n - 1, dtype=np.int64),
        mask=np.ones((B, n), dtype=bool),
        group=np.full((B, n), -1, dtype=np.int64),
    )


@nb.njit(cache=True)
def _pref(position, goal, radius, pref):
    """Preferred velocities (capped at 1 m/s); agents at their goal turn back (goal ← −goal)."""
    for b in range(position.shape[0]):
        for i in range(position.shape[1]):
            dx = goal[b, i, 0] - position[b, i, 0]
            dy = goal[b, i, 1] - position[b, i, 1]
            d = np.sqrt(dx * dx + dy * dy)
            if d < radius[b, i]:
                goal[b, i, 0] = -goal[b, i, 0]
                goal[b, i, 1] = -goal[b, i, 1]
                dx = goal[b, i, 0] - position[b, i, 0]
                dy = goal[b, i, 1] - position[b, i, 1]
                d = np.sqrt(dx * dx + dy * dy)
            s = min(d, CAP) / d if d > 0.0 else 0.0
            pref[b, i, 0] = dx * s
            pref[b, i, 1] = dy * s


@nb.njit(cache=True)
def _integrate(position, velocity, new_velocity):
    for b in range(position.shape[0]):
        for i in range(position.shape[1]):
            velocity[b, i, 0] = new_velocity[b, i, 0]
            velocity[b, i, 1] = new_velocity[b, i, 1]
            position[b, i, 0] += DT * new_velocity[b, i, 0]
            position[b, i, 1] += DT * new_velocity[b, i, 1]


@nb.njit  # not cached: Numba's cache would not notice changes to the kernels it calls
def _orca_loop(
    steps,
    position,
    velocity,
    goal,
    radius,
    max_speed,
    neighbor_dist,
    max_neighbors,
    mask,
    group,
    params,
    geometry,
    links,
    tree,
):
    pref = np.empty_like(position)
    out = np.empty_like(position)
    for _ in range(steps):
        _pref(position, goal, radius, pref)
        orca_kernel_serial(
            position,
            velocity,
            radius,
            pref,
            max_speed,
            neighbor_dist,
            max_neighbors,
            mask,
            mask,
            mask,
            group,
            params,
            geometry,
            links,
            tree,
            out,
        )
        _integrate(position, velocity, out)


@nb.njit  # not cached: Numba's cache would not notice changes to the kernels it calls
def _sf_loop(steps, position, velocity, goal, radius, v_pref, mask, extra):
    out = np.empty_like(position)
    for _ in range(steps):
        _sf_crowdnav(position, velocity, radius, goal, v_pref, mask, mask, DT, 2.0, 1.0, 1.0, extra, out)
        _integrate(position, velocity, out)


def _turn_back(w):
    d = np.linalg.norm(w["goal"] - w["position"], axis=-1)
    w["goal"][d < w["radius"]] *= -1.0


def timed(fn, steps: int, runs: int = 5, scale: float = 1.0) -> tuple[float, float]:
    """Median steps/s over ``runs`` warm runs (after a warm-up call), by wall clock and by process CPU time.

    On a shared machine the wall-clock rate drops with other users' load; the CPU-time rate (steps per
    second of CPU this process got) estimates the one-core rate of an idle machine for single-threaded modes.
    For multi-threaded modes CPU time sums over threads, so only the wall-clock figure is meaningful.
    """
    fn(min(steps, 20))
    wall, cpu = [], []
    for _ in range(runs):
        t, c = time.perf_counter(), time.process_time()
        fn(steps)
        wall.append(scale * steps / (time.perf_counter() - t))
        cpu.append(scale * steps / max(time.process_time() - c, 1e-9))
    return float(np.median(wall)), float(np.median(cpu))


def bench_orca(steps: int, n: int, B: int = 1, parallel: bool = False):
    geometry, links, tree = _NO_OBSTACLES.arrays()
    params = orca_params(dt=DT)
    results = {}

    def numba_loop(k):
        w = world(np.random.default_rng(0), B, n)
        _orca_loop(
            k,
            w["position"],
            w["velocity"],
            w["goal"],
            w["radius"],
            w["max_speed"],
            w["neighbor_dist"],
            w["max_neighbors"],
            w["mask"],
            w["group"],
            params,
            geometry,
            links,
            tree,
        )

    def raw_kernel(k):
        w = world(np.random.default_rng(0), B, n)
        pref = np.empty_like(w["position"])
        out = np.empty_like(w["position"])
        kernel = orca_kernel_parallel if parallel else orca_kernel_serial
        for _ in range(k):
            _pref(w["position"], w["goal"], w["radius"], pref)
            kernel(
                w["position"],
                w["velocity"],
                w["radius"],
                pref,
                w["max_speed"],
                w["neighbor_dist"],
                w["max_neighbors"],
                w["mask"],
                w["mask"],
                w["mask"],
                w["group"],
                params,
                geometry,
                links,
                tree,
                out,
            )
            _integrate(w["position"], w["velocity"], out)

    def wrapper(k):
        w = world(np.random.default_rng(0), B, n)
        for _ in range(k):
            _turn_back(w)
            to_goal = w["goal"] - w["position"]
            d = np.linalg.norm(to_goal, axis=-1, keepdims=True)
            pref = to_goal / np.maximum(d, 1e-12) * np.minimum(d, CAP)
            v = orca_step(
                w["position"],
                w["velocity"],
                w["radius"],
                pref,
                w["max_speed"],
                w["neighbor_dist"],
                w["max_neighbors"],
                w["mask"],
                w["mask"],
                w["mask"],
                w["group"],
                dt=DT,
            )
            w["velocity"] = v
            w["position"] = w["position"] + DT * v

    if B == 1:
        results["numba loop"] = timed(numba_loop, steps)
        results["raw kernel"] = timed(raw_kernel, steps)
        results["orca_step"] = timed(wrapper, steps)
    else:
        results[f"{'prange' if parallel else 'serial'} kernel B={B}"] = timed(raw_kernel, steps, scale=B)
        if parallel:
            results[f"orca_step B={B}"] = timed(wrapper, steps, scale=B)
    return results


def bench_pyrvo(steps: int, n: int):
    try:
        import pyrvo
    except ImportError:
        return {}
    r_hat = None

    def run(k, set_prefs=True):
        nonlocal r_hat
        w = world(np.random.default_rng(0), 1, n)
        sim = pyrvo.RVOSimulator()
        sim.set_time_step(DT)
        for i in range(n):
            sim.add_agent(
                tuple(w["position"][0, i]),
                float(w["neighbor_dist"][0, i]),
                n - 1,
                5.0,
                5.0,
                float(w["radius"][0, i] + 0.16),
                float(w["max_speed"][0, i]),
                (0.0, 0.0),
            )
        goal = w["goal"][0]
        radius = w["radius"][0]
        for _ in range(k):
            if set_prefs:
                pos = np.array([sim.get_agent_position(i).to_tuple() for i in range(n)])
                d = np.linalg.norm(goal - pos, axis=1)
                goal[d < radius] *= -1.0
                to_goal = goal - pos
                d = np.linalg.norm(to_goal, axis=1, keepdims=True)
                pref = to_goal / np.maximum(d, 1e-12) * np.minimum(d, CAP)
                for i in range(n):
                    sim.set_agent_pref_velocity(i, (float(pref[i, 0]), float(pref[i, 1])))
            sim.do_step()

    def run_fixed(k):
        run(k, set_prefs=False)

    return {"pyrvo do_step (+prefs)": timed(run, steps), "pyrvo do_step only": timed(run_fixed, steps)}


def bench_sf(steps: int, n: int):
    def numba_loop(k):
        w = world(np.random.default_rng(0), 1, n)
        _sf_loop(
            k, w["position"], w["velocity"], w["goal"], w["radius"], w["max_speed"], w["mask"], _NO_EXTRA
        )

    def wrapper(k):
        w = world(np.random.default_rng(0), 1, n)
        for _ in range(k):
            v = social_force_step(
                w["position"],
                w["velocity"],
                w["radius"],
                w["goal"],
                w["max_speed"],
                w["mask"],
                w["mask"],
                dt=DT,
            )
            w["velocity"] = v
            w["position"] = w["position"] + DT * v

    return {"SF numba loop": timed(numba_loop, steps), "SF social_force_step": timed(wrapper, steps)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000, help="world steps per timed run")
    parser.add_argument("--agents", type=int, default=20)
    parser.add_argument("--batch", type=int, default=256)
    args = parser.parse_args()
    n = args.agents
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
        f"numba threads {nb.get_num_threads()}, load avg {os.getloadavg()[0]:.1f}"
    )
    print(f"{n} agents, {args.steps} steps per run, median of 5 warm runs\n")
    rows = {}
    rows.update(bench_orca(args.steps, n))
    rows.update(bench_pyrvo(args.steps, n))
    rows.update(bench_sf(args.steps, n))
    batch_steps = max(args.steps // 20, 20)
    rows.update(bench_orca(batch_steps, n, B=args.batch, parallel=False))
    rows.update(bench_orca(batch_steps, n, B=args.batch, parallel=True))
    width = max(len(k) for k in rows)
    print(f"{'mode':<{width}}  {'wall clock':>12}  {'per CPU-s':>12}")
    for name, (wall, cpu) in rows.items():
        unit = "env-steps/s" if "B=" in name else "world-steps/s"
        cpu_text = "(threads)" if "B=" in name else f"{cpu:,.0f}"
        print(f"{name:<{width}}  {wall:>12,.0f}  {cpu_text:>12}  {unit}")
    print()

    def ratio(a, b):
        return f"{rows[a][0] / rows[b][0]:.2f}x wall, {rows[a][1] / rows[b][1]:.2f}x CPU"

    if "pyrvo do_step (+prefs)" in rows:
        for mode in ("numba loop", "raw kernel", "orca_step"):
            print(f"{mode} / pyrvo do_step (+prefs): {ratio(mode, 'pyrvo do_step (+prefs)')}")
        print(f"numba loop / pyrvo do_step only: {ratio('numba loop', 'pyrvo do_step only')}")
    print(f"SF / ORCA slowdown (numba loops): {ratio('numba loop', 'SF numba loop')} (target: <= 2)")


if __name__ == "__main__":
    main()
