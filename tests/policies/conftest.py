"""Fixtures of the RLlib tests: the tiny masked grid, configs/learners built without Ray, one Ray session.

The suite-wide ``tests/conftest.py`` has already pointed ``HOME`` / ``RAY_TMPDIR`` at a temp dir before any
Ray import. Unit tests build EnvRunners and Learners in-process (no ``ray.init``, so they take seconds);
only the smoke tests use the session-wide ``ray_session`` fixture.
"""

from __future__ import annotations

import os
import sys

import pytest

sys.path.insert(0, os.path.dirname(__file__))

pytest.importorskip("ray.rllib")
pytest.importorskip("torch")


@pytest.fixture(scope="session")
def ray_session():
    import ray

    if not ray.is_initialized():
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()
