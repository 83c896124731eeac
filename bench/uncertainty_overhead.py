"""Per-step overhead of prediction + conformal radii + cost on the batched crowd core.

Measures ``crowdgrid.envs.sim.step`` (the full env step minus the PettingZoo/Gymnasium shells) side by side:

* bare: ``predictor="none", uncertainty="none"`` (humans, robot, tests, reward, current-circle cost);
* CV + DtACI + cost (the training default);
* CV + ACI, truth + DtACI, learned + DtACI;

at B = 1 and B = 256, plus the pipeline and cost calls alone. Prints the median of 5 warm runs of
``--steps`` steps each (variants interleaved round by round), env-steps/s and the ratio to the bare step
(target: ≤ 1.5× for CV + DtACI + cost). The learned variant at B > 16 runs ``steps/20`` steps per round.

Usage: ``python bench/uncertainty_overhead.py [--steps 400] [--batch 1 256]``
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from crowdgrid.envs import sim
from crowdgrid.envs.config import CrowdConfig
from crowdgrid.envs.cost import intrusion_cost
from crowdgrid.envs.stats import format_table
from crowdgrid.envs.uncertainty import UncertaintyPipeline

VARIANTS = {
    "bare (none/none)": {"predictor": "none", "uncertainty": "none"},
    "cv + dtaci + cost": {"predictor": "cv", "uncertainty": "dtaci"},
    "cv + aci + cost": {"predictor": "cv", "uncertainty": "aci"},
    "truth + dtaci + cost": {"predictor": "truth", "uncertainty": "dtaci"},
    "learned + dtaci + cost": {"predictor": "learned", "uncertainty": "dtaci"},
}


def _policy(state) -> np.ndarray:
    d = state.robot_goal - state.robot_position
    return d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)


def make_runner(cfg: CrowdConfig, B: int):
    """A warmed-up batched core and a function running ``n`` steps of it (returns seconds per step)."""
    state = sim.make_state(cfg, B)
    rngs = [np.random.default_rng(i) for i in range(B)]
    sim.reset(state, rngs)
    for _ in range(10):  # warm-up (Numba compile, caches)
        sim.step(state, _policy(state), rngs, reset_envs=state.done.copy())

    def run(n: int) -> float:
        t0 = time.perf_counter()
        for _ in range(n):
            sim.step(state, _policy(state), rngs, reset_envs=state.done.copy())
        return (time.perf_counter() - t0) / n

    return run


def time_variants(B: int, steps: int, variants: dict, repeats: int = 5) -> dict[str, float]:
    """Median seconds per batched step of each variant; the variants are interleaved round by round so that
    load drift on a shared machine hits them alike."""
    runners = {name: make_runner(CrowdConfig.preset("default", **kw), B) for name, kw in variants.items()}
    times: dict[str, list[float]] = {name: [] for name in variants}
    for _ in range(repeats):
        for name, run in runners.items():
            n = max(5, steps // 20) if variants[name]["predictor"] == "learned" and B > 16 else steps
            times[name].append(run(n))
    return {name: float(np.median(t)) for name, t in times.items()}


def time_components(B: int, N: int, steps: int, repeats: int = 5) -> tuple[float, float]:
    """Median seconds per call of ``UncertaintyPipeline.observe`` (CV + DtACI) and of ``intrusion_cost``."""
    rng = np.random.default_rng(0)
    pipe = UncertaintyPipeline()
    u = pipe.allocate(B, N)
    pipe.reset(u, rng)
    pos = rng.uniform(-6, 6, (B, N, 2))
    vel = rng.normal(0, 0.2, (B, N, 2))
    vis = rng.random((B, N)) < 0.7
    args = (np.zeros((B, 2)), np.full(B, 0.3), pos, np.full((B, N), 0.4), vis)
    for _ in range(10):
        pipe.observe(u, pos, vis, rng)
        intrusion_cost(*args, u.predictions[:, :, :2], u.radius[:, :, :2], u.prediction_valid)
    obs_runs, cost_runs = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            pos += vel
            pipe.observe(u, pos, vis, rng)
        obs_runs.append((time.perf_counter() - t0) / steps)
        t0 = time.perf_counter()
        for _ in range(steps):
            intrusion_cost(*args, u.predictions[:, :, :2], u.radius[:, :, :2], u.prediction_valid)
        cost_runs.append((time.perf_counter() - t0) / steps)
    return float(np.median(obs_runs)), float(np.median(cost_runs))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=400, help="steps per timed run (B=256 uses steps/8)")
    ap.add_argument("--batch", type=int, nargs="+", default=[1, 256])
    ap.add_argument("--skip-learned", action="store_true")
    args = ap.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}")
    rows = []
    for B in args.batch:
        steps = max(20, args.steps // 8) if B > 16 else args.steps
        variants = {
            n: kw for n, kw in VARIANTS.items() if not (args.skip_learned and kw["predictor"] == "learned")
        }
        med = time_variants(B, steps, variants)
        bare = med["bare (none/none)"]
        obs, cost = time_components(B, 20, steps)
        med["pipeline.observe (cv+dtaci) alone"] = obs
        med["intrusion_cost alone"] = cost
        for name, sec in med.items():
            rows.append({"B": B, "variant": name, "us/step": f"{sec * 1e6:.1f}",
                         "env-steps/s": f"{B / sec:,.0f}", "x bare": f"{sec / bare:.2f}"})  # fmt: skip
    print(format_table(rows))


if __name__ == "__main__":
    main()
