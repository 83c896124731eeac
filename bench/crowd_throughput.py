"""Crowd env throughput: env-steps/s with 20 ORCA humans, ours vs navground_learning side by side.

Measures (median of ``--runs`` warm runs, each ``--seconds`` long at least):

* ``pettingzoo``: ``crowdgrid.envs.crowd_nav_v0.parallel_env()`` (default scenario: 1 robot + 20 ORCA humans,
  CV predictor, DtACI, cost; training mode), a single env, robot heading to its goal, reset on episode end;
* ``pettingzoo+metrics``: the same with ``metrics=True`` (ground-truth rollouts for ITR; evaluation mode);
* ``pettingzoo+obstacles``: the same with the 4 static obstacles of ``OBSTACLE_LAYOUTS["pillars"]``;
* ``core B=...``: the batched core :mod:`crowdgrid.envs.sim` (``make_state`` / ``step`` with auto-reset) at
  B = 1, 64, 256 (env-steps = B × calls);
* ``vector B=256``: the ``gymnasium.vector.VectorEnv`` shell over the core, if it exists;
* ``navground_learning``: its PettingZoo env (``shared_parallel_env``) with 1 policy-driven holonomic robot
  (r = 0.3 m) + 20 ORCA agents (r = 0.4 m, 1 m/s, τ = 5 s, safety margin 0.15 m), dt = 0.25 s, 50 s limit,
  a 20-disc sensor of range 5 m, on navground's ``Cross`` scenario (12 m side; agents shuttle between
  waypoints through the centre, so the crowd keeps moving as ours does; this is the figure the ratio uses)
  and on ``Antipodal`` (radius 6√2 m, our circle; its humans stop at their antipodes). Skipped with a
  message when ``navground`` / ``navground_learning`` (``bench`` extra) are not installed.

It prints a table, the ratios against the targets (PettingZoo ≥ 20,000 steps/s and ≥ 4× navground_learning;
batched ≥ 200,000 env-steps/s at B = 256, on 2 cores) and the machine. Timings are wall-clock on whatever else
the machine is doing: rerun on an idle machine before quoting figures.

Usage: ``python bench/crowd_throughput.py [--runs 5] [--seconds 1.0] [--batches 1 64 256]``
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
from collections.abc import Callable

import numpy as np

# block builders shared with crowd_hotpath.py and crowd_ab.py (run as `python bench/...`: bench/ is on path)
from crowd_hotpath import core_block, measure_runs, pettingzoo_block, vector_block


def measure(step_block: Callable[[], int], runs: int, seconds: float) -> tuple[float, list[float], float]:
    """Median env-steps/s of ``runs`` runs; a run calls ``step_block`` (-> env-steps) for ≥ ``seconds``.

    Returns ``(median wall rate, wall rates, median rate per CPU-second of this process)``. On a shared,
    oversubscribed machine the CPU-time rate is the steadier figure (it still sums all threads' CPU time).
    """
    rates, cpu_rates = measure_runs(step_block, runs, seconds)
    return statistics.median(rates), rates, statistics.median(cpu_rates)


def bench_pettingzoo(runs: int, seconds: float, **config) -> tuple[float, list[float], float]:
    return measure(pettingzoo_block(**config), runs, seconds)  # warmed up: Numba compile / cache load


def bench_core(batch: int, runs: int, seconds: float) -> tuple[float, list[float], float]:

    return measure(core_block(batch, prange=False), runs, seconds)


def bench_vector(batch: int, runs: int, seconds: float) -> tuple[float, list[float], float] | None:
    try:
        block = vector_block(batch)
    except ImportError:
        return None
    return measure(block, runs, seconds)


_NG_GROUPS = """
groups:
  - number: 1
    radius: 0.3
    kinematics: {type: Omni, max_speed: 1.0, max_angular_speed: 1.0}
    behavior: {type: ORCA, optimal_speed: 1.0, horizon: 5.0, safety_margin: 0.15}
    state_estimation: {type: Bounded, range: 5.0}
  - number: 20
    radius: 0.4
    kinematics: {type: Omni, max_speed: 1.0, max_angular_speed: 1.0}
    behavior: {type: ORCA, optimal_speed: 1.0, horizon: 5.0, safety_margin: 0.15}
    state_estimation: {type: Bounded, range: 10.0}
"""
NAVGROUND_SCENARIOS = {
    # agents shuttle between the two pairs of opposite waypoints of a 12 m cross, so the crowd never settles
    # (closest to our circle crossing with goal changes and respawns)
    "cross": "type: Cross\nside: 12\nagent_margin: 0.1\ntarget_margin: 0.5\ntolerance: 0.5\n" + _NG_GROUPS,
    # antipodal circle of radius 6√2 m: the humans stop once at their antipode (crowd thins out)
    "antipodal": "type: Antipodal\nradius: 8.485\n" + _NG_GROUPS,
}
NAVGROUND_SENSOR = """
type: Discs
number: 20
range: 5.0
max_speed: 2.0
max_radius: 0.5
"""


def bench_navground(
    runs: int, seconds: float, scenario: str = "cross"
) -> tuple[float, list[float], float] | str:
    try:
        from navground import sim as ngsim
        from navground.learning import ControlActionConfig, DefaultObservationConfig
        from navground.learning.parallel_env import shared_parallel_env
    except ImportError as exc:
        return f"skipped: navground_learning not installed ({exc}); pip install navground navground_learning"
    env = shared_parallel_env(
        scenario=ngsim.load_scenario(NAVGROUND_SCENARIOS[scenario]),
        sensor=ngsim.load_state_estimation(NAVGROUND_SENSOR),
        indices=[0],
        action=ControlActionConfig(max_speed=1.0, max_angular_speed=1.0, fix_orientation=True),
        observation=DefaultObservationConfig(
            flat=False, include_target_direction=True, include_target_distance=True, include_velocity=True
        ),
        time_step=0.25,
        max_duration=50.0,
        terminate_if_idle=False,
    )
    env.reset(seed=0)
    agent = env.agents[0]
    action = np.zeros(env.action_space(agent).shape, np.float32)
    action[0] = 1.0

    def block(k: int = 200) -> int:
        for _ in range(k):
            _, _, term, trunc, _ = env.step({agent: action})
            if term[agent] or trunc[agent]:
                env.reset()
        return k

    block(100)
    return measure(block, runs, seconds)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description="crowd env throughput (env-steps/s)")
    p.add_argument("--runs", type=int, default=5)
    p.add_argument("--seconds", type=float, default=1.0)
    p.add_argument("--batches", type=int, nargs="+", default=[1, 64, 256])
    p.add_argument("--skip-navground", action="store_true")
    args = p.parse_args(argv)

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    affinity = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    threads = os.environ.get("NUMBA_NUM_THREADS", "default")
    print(f"machine: {cpu}; {affinity} usable cores; NUMBA_NUM_THREADS={threads}")
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    print(
        f"load average at start: {load[0]:.1f} {load[1]:.1f} {load[2]:.1f} (> cores: timings are contended)"
    )
    print(f"median of {args.runs} warm runs, each >= {args.seconds} s\n")

    results: dict[str, float] = {}
    cpu_results: dict[str, float] = {}

    def report(name: str, res) -> None:
        if isinstance(res, str) or res is None:
            print(f"{name:24s} {res or 'skipped: not available'}")
            return
        med, rates, cpu = res
        results[name] = med
        cpu_results[name] = cpu
        spread = f"[{min(rates):,.0f} – {max(rates):,.0f}]"
        print(f"{name:24s} {med:12,.0f} env-steps/s wall {spread:22s} {cpu:12,.0f} per CPU-s")

    report("pettingzoo (single)", bench_pettingzoo(args.runs, args.seconds))
    report("pettingzoo+metrics", bench_pettingzoo(args.runs, args.seconds, metrics=True))
    from crowdgrid.envs.scenarios import OBSTACLE_LAYOUTS

    pillars = OBSTACLE_LAYOUTS["pillars"]
    report("pettingzoo+obstacles", bench_pettingzoo(args.runs, args.seconds, obstacles=pillars))
    for b in args.batches:
        report(f"core B={b}", bench_core(b, args.runs, args.seconds))
    report(f"vector B={max(args.batches)}", bench_vector(max(args.batches), args.runs, args.seconds))
    if args.skip_navground:
        report("navground_learning", "skipped (--skip-navground)")
    else:
        report("navground_learning", bench_navground(args.runs, args.seconds, "cross"))
        report("navground_l. antipodal", bench_navground(args.runs, args.seconds, "antipodal"))

    print("\nratios and targets (targets are for 2 cores):")
    pz = results.get("pettingzoo (single)")
    ng = results.get("navground_learning")
    if pz is not None:
        ok = "met" if pz >= 20_000 else "MISSED"
        print(f"  pettingzoo single env: {pz:,.0f} steps/s (target >= 20,000: {ok})")
    if pz is not None and ng:
        r = pz / ng
        ok = "met" if r >= 4 else "MISSED"
        print(f"  pettingzoo / navground_learning = {r:.2f}x wall (target >= 4x: {ok})")
        rc = cpu_results["pettingzoo (single)"] / cpu_results["navground_learning"]
        print(f"  pettingzoo / navground_learning = {rc:.2f}x per CPU-second")
    big = results.get(f"core B={max(args.batches)}")
    if big is not None:
        ok = "met" if big >= 200_000 else "MISSED"
        print(f"  core B={max(args.batches)}: {big:,.0f} env-steps/s (target >= 200,000 at B = 256: {ok})")
    if hasattr(os, "getloadavg"):
        print(f"  load average at end: {os.getloadavg()[0]:.1f}")
    if pz is not None and "core B=1" in results:
        print(f"  pettingzoo / core B=1 = {pz / results['core B=1']:.2f} (adapter overhead)")


if __name__ == "__main__":
    main()
