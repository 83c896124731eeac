"""Split conformal with the Beta (PAC) correction (training-conditional, as in CPNAV)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from crowdgrid.envs.conformal import SplitConformal, beta_adjusted_alpha


def test_worked_examples():
    alpha_hat, v, k = beta_adjusted_alpha(500, 0.3, 0.01)
    assert alpha_hat == pytest.approx(0.2515, abs=1e-4)
    assert (v, k) == (126, 375)
    # P(coverage >= 0.7) = P(Beta(k, n+1-k) >= 0.7) = 0.9923 (n = 500, alpha = 0.3, delta = 0.01)
    assert stats.beta.sf(0.7, k, 501 - k) == pytest.approx(0.9923, abs=1e-4)
    # equivalent test: BinomCDF(k-1; n, 1-alpha) >= 1-delta, and v is the largest such
    assert stats.binom.cdf(k - 1, 500, 0.7) >= 0.99
    assert stats.binom.cdf(k - 2, 500, 0.7) < 0.99
    assert beta_adjusted_alpha(1000, 0.1, 0.01)[0] == pytest.approx(0.0789, abs=1e-4)
    assert beta_adjusted_alpha(100, 0.1, 0.01)[0] == pytest.approx(0.0396, abs=1e-4)
    assert beta_adjusted_alpha(5, 0.1, 0.01) == (0.0, 0, 6)  # too few scores: infinite threshold


def test_pac_guarantee_over_calibration_draws():
    """R = 5,000 draws of n = 500 U(0,1) scores: the exact conditional coverage F(q̂) = q̂ is ≥ 0.7 in at least
    0.99 − 3·√(0.99·0.01/R) ≈ 0.986 of the draws (α = 0.3, δ = 0.01)."""
    R, n, alpha, delta = 5000, 500, 0.3, 0.01
    rng = np.random.default_rng(2024)
    scores = rng.random((R, n))
    q = np.array([SplitConformal().fit(s, alpha, delta).threshold for s in scores])
    frac = float(np.mean(q >= 1 - alpha))
    assert frac >= (1 - delta) - 3 * math.sqrt((1 - delta) * delta / R), frac
    # the marginal version is not training-conditional: about half of its draws fall below 1 - alpha
    qm = np.array([SplitConformal().fit(s, alpha).threshold for s in scores[:1000]])
    assert 0.3 < np.mean(qm >= 1 - alpha) < 0.8


def test_marginal_coverage_bounds():
    """Marginal: E[F(q̂)] ∈ [1−α, 1−α + 1/(n+1)] up to Monte-Carlo error (3 SE)."""
    R, n, alpha = 4000, 99, 0.1
    rng = np.random.default_rng(5)
    q = np.sort(rng.random((R, n)), axis=1)
    k = math.ceil((n + 1) * (1 - alpha))
    sc = SplitConformal().fit(q[0], alpha)
    assert sc.k == k and sc.threshold == q[0, k - 1]
    cov = q[:, k - 1]  # exact conditional coverage of each draw
    se = cov.std(ddof=1) / math.sqrt(R)
    assert 1 - alpha - 3 * se <= cov.mean() <= 1 - alpha + 1 / (n + 1) + 3 * se


def test_predict_set_and_edge_cases():
    sc = SplitConformal().fit(np.array([0.1, 0.2, 0.3, 0.4]), 0.1)  # k = ceil(5 * 0.9) = 5 > n
    assert sc.threshold == math.inf and sc.predict_set(np.array([0.0, 1.0])).all()
    sc = SplitConformal().fit(np.linspace(0.0, 0.5, 99), 0.1)
    assert sc.threshold == pytest.approx(0.5 * 89 / 98)  # E_(90), k = ceil(100 * 0.9)
    mask = sc.predict_set(np.array([[0.9, 0.6, 0.5]]))
    assert mask.tolist() == [[True, True, False]]  # s >= 1 - q̂ = 0.546
    assert sc.covers(np.array([0.45, 0.46])).tolist() == [True, False]
    with pytest.raises(ValueError, match="scores"):
        SplitConformal().fit(np.array([]), 0.1)
    with pytest.raises(ValueError, match="delta"):
        beta_adjusted_alpha(100, 0.1, 1.5)
