"""Crowd episodes with a non-PCG64 bit generator (the samplers' Generator path) are deterministic."""

from __future__ import annotations

import numpy as np

from crowdgrid.envs import sim
from crowdgrid.envs.config import CrowdConfig


def test_mt19937_episodes_are_deterministic():
    def run():
        cfg = CrowdConfig()
        state = sim.make_state(cfg, 2)
        rngs = [np.random.Generator(np.random.MT19937(s)) for s in (3, 4)]
        sim.reset(state, rngs)
        done = np.zeros(2, bool)
        trace = []
        for _ in range(120):
            res = sim.step(state, np.full((2, 2), 0.5), rngs, reset_envs=done)
            done = res.terminated | res.truncated
            trace.append(state.position.copy())
        return np.stack(trace)

    np.testing.assert_array_equal(run(), run())
