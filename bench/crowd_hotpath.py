"""Crowd-env hot path: wall-clock *and* CPU-time throughput, serial vs ``prange`` ORCA, per-part costs.

Companion of ``bench/crowd_throughput.py`` (which has the navground_learning comparison). On a shared,
loaded machine wall-clock figures mostly measure the other jobs, so every figure here is printed twice:
env-steps per wall-clock second and per CPU-second of this process (``time.process_time``, all threads).
The load average is printed before and after.

Modes (default scenario: 1 robot + 20 ORCA humans, CV predictor, DtACI, cost = training mode; the robot
heads to its goal and episodes auto-reset):

* ``pettingzoo``: ``crowd_nav_v0.parallel_env()``, one env;
* ``core B=...``: the batched core (``sim.make_state`` / ``sim.step`` with ``reset_envs``);
* ``core B=256 prange``: the same with the ``prange`` ORCA kernel (``StepPlan.orca_parallel``), side by
  side with the serial default, interleaved run by run so both see the same load;
* ``vector B=256``: ``CrowdNavVectorEnv``;
* ``sampler_block`` (used by ``bench/crowd_ab.py`` modes ``reset:<scenario>`` / ``respawn:<scenario>``):
  calls per second of one scenario sampler on one env;
* ``parts``: µs of CPU per call of each piece of one PettingZoo step (B = 1), and per env-step of the pieces
  of a B = 256 core step (``--parts-only`` prints just these).

Each figure is the median of ``--runs`` runs of ≥ ``--seconds`` each, after a warm-up.
Usage: ``.venv/bin/python bench/crowd_hotpath.py [--runs 5] [--seconds 1] [--batches 1 64 256]
[--parts-only]``
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from collections.abc import Callable

import numpy as np

ROBOT = "robot_0"


def measure_runs(block: Callable[[], int], runs: int, seconds: float) -> tuple[list[float], list[float]]:
    """Env-steps/s of ``runs`` runs, wall and per CPU-second; a run calls ``block()`` (-> env-steps it did)
    until ``seconds`` have passed."""
    wall, cpu = [], []
    for _ in range(runs):
        n, t0, c0 = 0, time.perf_counter(), time.process_time()
        while True:
            n += block()
            dt = time.perf_counter() - t0
            if dt >= seconds:
                break
        wall.append(n / dt)
        cpu.append(n / max(time.process_time() - c0, 1e-9))
    return wall, cpu


def measure(block: Callable[[], int], runs: int, seconds: float) -> tuple[float, float]:
    """Median (wall, CPU) env-steps/s over ``runs`` runs (:func:`measure_runs`)."""
    wall, cpu = measure_runs(block, runs, seconds)
    return statistics.median(wall), statistics.median(cpu)


def _to_goal(obs: dict[str, np.ndarray]) -> np.ndarray:
    """The goal offset g - p as the velocity command: the env norm-rescales commands longer than v_pref
    (documented behaviour), so this heads to the goal at v_pref and slows down within 1 m of it. One numpy
    op: normalising here cost ~9 % of the measured PettingZoo rate (navground's driver is a constant)."""
    node = obs["robot_node"][0]
    return node[3:5] - node[0:2]


def pettingzoo_block(**config) -> Callable[[], int]:
    from crowdgrid.envs import crowd_nav_v0

    env = crowd_nav_v0.parallel_env(**config)
    holder = {"obs": env.reset(seed=0)[0]}

    def block(k: int = 200) -> int:
        obs = holder["obs"]
        for _ in range(k):
            obs, _, term, trunc, _ = env.step({ROBOT: _to_goal(obs[ROBOT])})
            if term[ROBOT] or trunc[ROBOT]:
                obs, _ = env.reset()
        holder["obs"] = obs
        return k

    block(400)
    return block


def core_block(batch: int, prange: bool = False) -> Callable[[], int]:
    from crowdgrid.envs import sim
    from crowdgrid.envs.config import CrowdConfig

    cfg = CrowdConfig.preset("default")
    if hasattr(sim, "set_plan"):  # the ORCA kernel choice lives on the state's step plan
        state = sim.make_state(cfg, batch, orca_parallel=prange)
    else:  # checkouts with the module-level toggle (A/B runs against older revisions)
        state = sim.make_state(cfg, batch)
    rngs = [np.random.default_rng(i) for i in range(batch)]
    sim.reset(state, rngs)
    done = np.zeros(batch, bool)
    flag = {"prange": prange}

    def block(k: int = max(1, 2000 // batch)) -> int:
        nonlocal done
        old = getattr(sim, "ORCA_PRANGE", None)
        if old is not None:
            sim.ORCA_PRANGE = flag["prange"]
        try:
            for _ in range(k):
                d = state.robot_goal - state.robot_position
                actions = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
                res = sim.step(state, actions, rngs, reset_envs=done)
                done = res.terminated | res.truncated
        finally:
            if old is not None:
                sim.ORCA_PRANGE = old
        return k * batch

    block()
    return block


def vector_block(batch: int) -> Callable[[], int]:
    from crowdgrid.envs.vector import CrowdNavVectorEnv

    env = CrowdNavVectorEnv(batch)
    env.reset(seed=0)
    action = np.zeros((batch, 2), np.float32)
    action[:, 0] = 1.0

    def block(k: int = max(1, 2000 // batch)) -> int:
        for _ in range(k):
            env.step(action)
        return k * batch

    block()
    return block


def sampler_block(scenario: str, what: str) -> Callable[[], int]:
    """Calls of one scenario sampler on one env (``scenarios.reset_env``; ``respawn`` with every human at its
    goal so each one is re-created; ``attributes``: the attribute draws of one human, as the Python samplers
    make them; the unit is calls, not env-steps): the reset/respawn cost that the step benches dilute over
    whole episodes."""
    from crowdgrid.envs import scenarios, sim
    from crowdgrid.envs.config import CrowdConfig

    state = sim.make_state(CrowdConfig.preset(scenario), 1)
    rng = np.random.default_rng(0)
    scenarios.reset_env(state, 0, rng)
    N = state.num_humans
    if what == "reset":

        def call() -> None:
            scenarios.reset_env(state, 0, rng)

    elif what == "respawn":

        def call() -> None:
            state.goal[0, :N] = state.position[0, :N]
            scenarios.respawn(state, 0, rng)

    elif what == "attributes":
        humans = iter(range(10**9))

        def call() -> None:
            scenarios._draw_attributes(state, 0, next(humans) % N, rng)

    else:
        raise ValueError(f"what must be 'reset', 'respawn' or 'attributes', got {what!r}")

    def block(k: int = 50) -> int:
        for _ in range(k):
            call()
        return k

    block()
    return block


def parts(n: int = 3000) -> list[tuple[str, float]]:
    """CPU µs per call of the pieces of one B = 1 step, on a live mid-episode state."""
    from crowdgrid.envs import crowd_nav_v0, sim
    from crowdgrid.envs.observation import flat_observation

    env = crowd_nav_v0.parallel_env()
    env.reset(seed=0)
    for _ in range(5):
        env.step({ROBOT: np.array([0.1, 0.1], np.float32)})
    s = env.core_state
    urng = np.random.default_rng(0)
    plan = sim.plan_of(s) if hasattr(sim, "plan_of") else sim._plan(s.config)
    pipe, u = plan.uncertainty, s.uncertainty
    act = {ROBOT: np.array([0.1, 0.1], np.float32)}

    def env_step():
        if not env.agents:
            env.reset()
        env.step(act)

    pieces = [
        ("PettingZoo step (whole)", env_step),
        ("human velocities (prefs + ORCA)", lambda: sim._state_velocities(s)),
        ("uncertainty observe (CV + DtACI)", lambda: pipe.observe(u, s.human_position, s.visible, urng)),
        ("cost", lambda: sim._cost(s, plan)),
        ("observation (flat, float32)", lambda: flat_observation(s)),
        ("PettingZoo observation dict", env._observations),
    ]
    out = []
    for name, fn in pieces:
        fn()
        c0 = time.process_time()
        for _ in range(n):
            fn()
        out.append((name, (time.process_time() - c0) / n * 1e6))
    return out


def batched_parts(batch: int = 256, n: int = 30) -> list[tuple[str, float]]:
    """CPU µs per *env-step* of the pieces of one batched core step at B = ``batch`` (live mid-episode state):
    the CPU budget behind the batched target (200k env-steps/s on 2 cores = 10 CPU-µs per env-step)."""
    from crowdgrid.envs import sim
    from crowdgrid.envs.config import CrowdConfig
    from crowdgrid.envs.step_kernels import orca_velocities

    cfg = CrowdConfig.preset("default")
    state = sim.make_state(cfg, batch)
    rngs = [np.random.default_rng(i) for i in range(batch)]
    sim.reset(state, rngs)
    done = np.zeros(batch, bool)
    for _ in range(10):
        res = sim.step(state, np.full((batch, 2), 0.3), rngs, reset_envs=done)
        done = res.terminated | res.truncated
    plan = sim.plan_of(state)
    urng = np.random.default_rng(0)
    pipe, u = plan.uncertainty, state.uncertainty
    out = np.empty_like(state.position)

    def whole():
        nonlocal done
        r = sim.step(state, np.full((batch, 2), 0.3), rngs, reset_envs=done)
        done = r.terminated | r.truncated

    def orca():
        attrs = sim.agent_attributes(state)
        orca_velocities(state.position, state.velocity, attrs, plan.orca_args, plan.consts, out)

    pieces = [
        ("core step (whole, with auto-resets)", whole),
        ("ORCA (prefs + serial kernel)", orca),
        (
            "uncertainty observe (CV + DtACI)",
            lambda: pipe.observe(u, state.human_position, state.visible, urng),
        ),
    ]
    rows = []
    for name, fn in pieces:
        fn()
        c0 = time.process_time()
        for _ in range(n):
            fn()
        rows.append((name, (time.process_time() - c0) / n / batch * 1e6))
    # per call (not per env-step): the per-env pieces that run in Numba on an in-place PCG64 view
    from crowdgrid.envs import scenarios

    ten = np.zeros(batch, bool)
    ten[:10] = True
    mask = np.zeros((batch, cfg.num_humans), bool)
    mask[:12, 3] = True
    r = np.random.default_rng(0)
    calls = [
        ("[per call] scenarios.reset_env (1 env)", lambda: scenarios.reset_env(state, 1, r)),
        ("[per call] scenarios.change_goals (1 env)", lambda: scenarios.change_goals(state, 1, r)),
        (f"[per call] uncertainty reset (10 of {batch})", lambda: pipe.reset(u, r, ten)),
        (f"[per call] uncertainty respawn (12 of {batch})", lambda: pipe.respawn(u, mask)),
    ]
    for name, fn in calls:
        fn()
        c0 = time.process_time()
        for _ in range(n * 10):
            fn()
        rows.append((name, (time.process_time() - c0) / (n * 10) * 1e6))
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--runs", type=int, default=5)
    p.add_argument("--seconds", type=float, default=1.0)
    p.add_argument("--batches", type=int, nargs="+", default=[1, 64, 256])
    p.add_argument(
        "--parts-only", action="store_true", help="only the per-part CPU costs (B = 1 and B = 256)"
    )
    args = p.parse_args()
    if args.parts_only:
        print(f"load average {os.getloadavg()[0]:.1f}")
        print("CPU µs per call (B = 1):")
        for name, us in parts():
            print(f"  {name:40s}{us:8.2f}")
        print(f"CPU µs per env-step (B = {max(args.batches)}; [per call] rows per call):")
        for name, us in batched_parts(max(args.batches)):
            print(f"  {name:40s}{us:8.2f}")
        return
    import numba

    load0 = os.getloadavg()
    rows: list[tuple[str, float, float]] = []
    rows.append(("pettingzoo", *measure(pettingzoo_block(), args.runs, args.seconds)))
    for b in args.batches:
        rows.append((f"core B={b}", *measure(core_block(b), args.runs, args.seconds)))
    big = max(args.batches)
    serial, par = core_block(big), core_block(big, prange=True)
    ser_r: list[tuple[float, float]] = []
    par_r: list[tuple[float, float]] = []
    for _ in range(args.runs):  # interleaved so both see the same load
        ser_r.append(measure(serial, 1, args.seconds))
        par_r.append(measure(par, 1, args.seconds))
    med = statistics.median
    rows.append((f"core B={big} serial (interleaved)", med(r[0] for r in ser_r), med(r[1] for r in ser_r)))
    rows.append((f"core B={big} prange (interleaved)", med(r[0] for r in par_r), med(r[1] for r in par_r)))
    rows.append((f"vector B={big}", *measure(vector_block(big), args.runs, args.seconds)))
    load1 = os.getloadavg()

    print(f"machine: {platform.machine()}, {os.cpu_count()} CPUs, numba threads {numba.get_num_threads()}, "
          f"threading layer {numba.threading_layer()}")  # fmt: skip
    print(f"load average before {load0[0]:.1f} / after {load1[0]:.1f}; median of {args.runs} runs")
    print(f"{'mode':36s}{'wall env-steps/s':>18s}{'per CPU-second':>16s}")
    for name, w, c in rows:
        print(f"{name:36s}{w:>18,.0f}{c:>16,.0f}")
    pz_w, pz_c = rows[0][1], rows[0][2]
    b_w, b_c = rows[len(args.batches)][1], rows[len(args.batches)][2]
    print(f"targets: PettingZoo >= 20,000 -> {pz_w / 20000:.2f}x wall, {pz_c / 20000:.2f}x CPU; "
          f"batched B={big} >= 200,000 -> {b_w / 200000:.2f}x wall, {b_c / 200000:.2f}x CPU")  # fmt: skip
    print("\nCPU µs per call (B = 1):")
    for name, us in parts():
        print(f"  {name:40s}{us:8.2f}")
    print(f"CPU µs per env-step (B = {big}):")
    for name, us in batched_parts(big):
        print(f"  {name:40s}{us:8.2f}")


if __name__ == "__main__":
    main()
