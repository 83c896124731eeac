"""Soak: many steps of each env (PettingZoo and vector) with the RSS sampled; memory stays flat and no
observation is NaN. CI runs a short version; the ``slow`` one (``CROWDGRID_LONG_TESTS=1``) runs 10^6 steps
of each.

``python tests/reliability/test_soak.py 1000000`` prints the figures of the long run.
"""

from __future__ import annotations

import gc
import os
import sys

import numpy as np
import pytest

from crowdgrid.envs import crowd_nav_v0
from crowdgrid.envs.vector import CrowdNavVectorEnv
from crowdgrid.gridworld import construction_site_v0
from crowdgrid.gridworld.vector import ConstructionSiteVectorEnv

LONG = pytest.mark.skipif(
    os.environ.get("CROWDGRID_LONG_TESTS") != "1",
    reason="long soak / kill / fuzz variant: set CROWDGRID_LONG_TESTS=1 (the suite runs the short one)",
)


def rss_mb() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def _finite(obs) -> bool:
    leaves = obs.values() if isinstance(obs, dict) else [obs]
    return all(bool(np.isfinite(np.asarray(v)).all()) for v in leaves)


def soak(kind: str, steps: int, samples: int = 20) -> dict[str, float]:
    """Step env ``kind`` for ``steps`` env steps with random (masked) actions; RSS after warm-up vs end."""
    rng = np.random.default_rng(0)
    if kind in ("grid", "grid-vector"):
        if kind == "grid":
            env = construction_site_v0.parallel_env(obstacle=True, p_h=0.2, p_o=0.2)
        else:
            env = ConstructionSiteVectorEnv(16, obstacle=True, p_h=0.2, p_o=0.2)
    elif kind == "crowd":
        env = crowd_nav_v0.parallel_env()
    else:
        env = CrowdNavVectorEnv(16)
    vector = kind.endswith("vector")
    per_call = env.num_envs if vector else 1
    calls = max(1, steps // per_call)
    obs, infos = env.reset(seed=0)
    trace = []
    every = max(1, calls // samples)
    nan_steps = 0
    no_legal = 0  # robot steps with an all-zero mask (boxed in by walls, human and obstacle; no "stay")
    for i in range(calls):
        if vector:
            if kind == "grid-vector":
                masks = infos["action_mask"]
                legal = [np.flatnonzero(m) for m in masks]  # a boxed-in robot has no legal action
                no_legal += sum(k.size == 0 for k in legal)
                a = np.array([rng.choice(k) if k.size else 4 for k in legal], dtype=np.int64)
            else:
                a = rng.uniform(-1, 1, (env.num_envs, 2)).astype(np.float32)
            obs, _, _, _, infos = env.step(a)
            nan_steps += not _finite(obs)
        else:
            if not env.agents:
                obs, infos = env.reset()
            if kind == "grid":
                legal = np.flatnonzero(infos["robot_0"]["action_mask"])
                no_legal += legal.size == 0  # boxed in: any action is an illegal move, the robot stays
                a = int(rng.choice(legal)) if legal.size else 4
            else:
                a = rng.uniform(-1, 1, 2).astype(np.float32)
            obs, _, _, _, infos = env.step({"robot_0": a})
            if env.agents:
                nan_steps += not _finite(obs["robot_0"])
        if i % every == 0:
            gc.collect()
            trace.append(rss_mb())
    gc.collect()
    trace.append(rss_mb())
    warm = trace[min(2, len(trace) - 1)]  # after allocator / JIT warm-up
    return {
        "steps": calls * per_call,
        "rss_warm_mb": warm,
        "rss_end_mb": trace[-1],
        "growth": (trace[-1] - warm) / warm,
        "nan_steps": nan_steps,
        "no_legal_steps": int(no_legal),
    }


KINDS = ["grid", "grid-vector", "crowd", "crowd-vector"]


@pytest.mark.parametrize("kind", KINDS)
def test_short_soak_is_flat_and_finite(kind):
    res = soak(kind, 4_000 if kind.startswith("crowd") else 20_000)
    assert res["nan_steps"] == 0
    assert res["growth"] < 0.05, res


@pytest.mark.slow
@LONG
@pytest.mark.parametrize("kind", KINDS)
def test_million_step_soak(kind):
    res = soak(kind, 1_000_000)
    assert res["nan_steps"] == 0
    assert res["growth"] < 0.05, res


if __name__ == "__main__":
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 100_000
    for k in sys.argv[2:] or KINDS:
        print(k, soak(k, n), flush=True)
