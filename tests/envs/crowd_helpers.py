"""Helpers shared by the crowd-env tests (the kernel stand-ins live in ``conftest.py``)."""

from __future__ import annotations

import sys

import numpy as np
import pytest


def _real(module: str) -> bool:
    mod = sys.modules.get(module)
    return mod is not None and "stand-in" not in (mod.__doc__ or "")


REAL_ORCA = _real("crowdgrid.agents.orca")
REAL_SF = _real("crowdgrid.agents.social_force")

needs_orca = pytest.mark.skipif(not REAL_ORCA, reason="crowdgrid.agents.orca not available yet")

CROWD_IDS = [
    "crowdgrid/CrowdNav-v0",
    "crowdgrid/CrowdNavRushing-v0",
    "crowdgrid/CrowdNavSF-v0",
    "crowdgrid/CrowdNavGroups-v0",
    "crowdgrid/CrowdNavSquare-v0",
    "crowdgrid/CrowdNavDense-v0",
]


def make_core(num_envs: int = 1, seed: int = 0, **fields):
    """A reset batched core: (state, rngs, uncertainty rng, reset result)."""
    from crowdgrid.envs import sim
    from crowdgrid.envs.config import CrowdConfig

    scenario = fields.pop("scenario", "default")
    cfg = CrowdConfig.preset(scenario, **fields)
    state = sim.make_state(cfg, num_envs)
    rngs = [np.random.default_rng(seed + i) for i in range(num_envs)]
    urng = np.random.default_rng(10_000 + seed)
    res = sim.reset(state, rngs, uncertainty_rng=urng)
    return state, rngs, urng, res


def goal_seeking(state) -> np.ndarray:
    """(B, 2) actions straight at the goal at full speed (norm-clipped by the env)."""
    return 2.0 * (state.robot_goal - state.robot_position)
