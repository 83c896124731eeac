"""Fixtures for the prediction / conformal / cost tests: synthetic score streams."""

from __future__ import annotations

import numpy as np
import pytest

T_STREAM = 20_000  # length of the synthetic score streams (spec §7: T = 2·10⁴)


@pytest.fixture
def gaussian_residuals() -> np.ndarray:
    """|N(0, 1)| residuals, T = 2·10⁴, fixed seed."""
    return np.abs(np.random.default_rng(12345).normal(size=T_STREAM))


@pytest.fixture
def shifted_residuals(gaussian_residuals: np.ndarray) -> np.ndarray:
    """The same residuals with the scale switching ×3 every 2,000 steps."""
    return gaussian_residuals * np.where((np.arange(T_STREAM) // 2000) % 2 == 0, 1.0, 3.0)
