"""ACI, DtACI, the quantile tracker and score-space DtACI on synthetic streams (Gibbs & Candès 2021, 2024)."""

from __future__ import annotations

import numpy as np
import pytest

from crowdgrid.envs.conformal import (
    ACI,
    DtACI,
    QuantileTracker,
    ScoreSpaceDtACI,
    SplitConformal,
    dtaci_eta,
    pinball_loss,
    window_quantile,
)

ALPHA = 0.1
T_STREAM = 20_000  # stream length (T = 2·10⁴, as the coverage tolerances assume)


def shifted_scale(T: int = T_STREAM, period: int = 2000, factor: float = 3.0) -> np.ndarray:
    """Scale 1, ×factor, 1, ... switching every ``period`` steps."""
    return np.where((np.arange(T) // period) % 2 == 0, 1.0, factor)


def _prefix_gap(errs: np.ndarray, alpha: float) -> np.ndarray:
    T = np.arange(1, errs.size + 1)
    return np.abs(np.cumsum(errs) / T - alpha), T


class _AdaptiveAdversary:
    """Makes the set miss (a score just above the threshold) whenever ACI does not output the full set."""

    def scores(self, aci: ACI, T: int) -> np.ndarray:
        errs = np.empty(T, dtype=np.int64)
        for t in range(T):
            q = aci.threshold()
            errs[t] = aci.update(q + 1.0 if np.isfinite(q) else 0.0)
        return errs


def test_window_quantile_and_pinball():
    w = np.array([5.0, 1.0, 3.0, 2.0, 4.0])
    assert window_quantile(w, 0.5) == 3.0  # ceil(2.5) = 3rd smallest
    assert window_quantile(w, 1.0) == 5.0
    assert window_quantile(w, 1.1) == np.inf
    assert window_quantile(np.array([]), 0.5) == np.inf
    # l(beta, theta) = alpha (beta - theta) - min(0, beta - theta)
    assert pinball_loss(0.3, 0.1, 0.1) == pytest.approx(0.02)
    assert pinball_loss(0.1, 0.3, 0.1) == pytest.approx(-0.02 + 0.2)
    assert dtaci_eta(0.1, 8, 500) == pytest.approx(2.76, abs=0.005)


@pytest.mark.parametrize("stream", ["iid", "shifted", "alternating", "adaptive"])
def test_aci_deterministic_bound_every_prefix(stream, gaussian_residuals, shifted_residuals):
    """|(1/T)Σ err − α| ≤ (max(α_1, 1−α_1) + γ)/(γT) at every prefix T ≤ 2·10⁴, exactly."""
    gamma = 0.005
    aci = ACI(alpha=ALPHA, gamma=gamma)
    if stream == "iid":
        errs, _ = aci.run(gaussian_residuals)
    elif stream == "shifted":
        errs, _ = aci.run(shifted_residuals)
    elif stream == "alternating":  # blocks of tiny / huge scores: the window is always stale
        errs, _ = aci.run(np.where((np.arange(T_STREAM) // 250) % 2 == 0, 1e-6, 1e6) * gaussian_residuals)
    else:
        errs = _AdaptiveAdversary().scores(aci, T_STREAM)
    gap, T = _prefix_gap(errs, ALPHA)
    bound = (max(ALPHA, 1 - ALPHA) + gamma) / (gamma * T)
    assert np.all(gap <= bound + 1e-12), float(np.max(gap - bound))
    if stream == "adaptive":  # the adversary drives alpha_t out of [0, 1]; the bound must still hold
        assert -gamma <= aci.alpha_t <= gamma
        assert errs.mean() < ALPHA + 0.01


def test_aci_coverage_iid_and_shift_vs_split(gaussian_residuals, shifted_residuals):
    """γ = 0.005: |miscoverage − α| ≤ 0.01 i.i.d., ≤ 0.02 under ×3 scale switches; split CP misses > 0.05."""
    errs, _ = ACI(alpha=ALPHA, gamma=0.005).run(gaussian_residuals)
    assert abs(errs.mean() - ALPHA) <= 0.01
    errs, _ = ACI(alpha=ALPHA, gamma=0.005).run(shifted_residuals)
    assert abs(errs[2000:].mean() - ALPHA) <= 0.02  # after a burn-in of 2,000 steps
    split = SplitConformal().fit(shifted_residuals[:2000], ALPHA)
    split_miss = float(np.mean(~split.covers(shifted_residuals[2000:])))
    assert abs(split_miss - ALPHA) > 0.05, split_miss


def test_aci_momentum_runs_and_covers(shifted_residuals):
    errs, _ = ACI(alpha=ALPHA, gamma=0.005, momentum=0.95).run(shifted_residuals)
    assert abs(errs[2000:].mean() - ALPHA) <= 0.02


@pytest.mark.parametrize("seed", range(5))
def test_dtaci_level_space_coverage(seed, gaussian_residuals):
    """Level-space DtACI, T = 2·10⁴: within ±0.01 (i.i.d.) and ±0.02 (scale ×3 every 2,000 steps, after a
    2,000-step burn-in) of α; weights sum to 1 and every p^i ≥ σ/k."""
    rng = np.random.default_rng(seed)
    iid = np.abs(rng.normal(size=T_STREAM))
    d = DtACI(alpha=ALPHA)
    errs, _ = d.run(iid, rng)
    assert abs(errs.mean() - ALPHA) <= 0.01, errs.mean()
    d = DtACI(alpha=ALPHA, mode="mean")
    errs, _ = d.run(np.abs(rng.normal(size=T_STREAM)) * shifted_scale(), rng)
    assert abs(errs[2000:].mean() - ALPHA) <= 0.02, errs[2000:].mean()
    assert d.weights.sum() == pytest.approx(1.0)
    assert np.all(d.probabilities >= d.sigma / d.gammas.size - 1e-15)


def test_quantile_tracker_bound_every_prefix():
    """Scores in [0, B], q_1 ∈ [0, B]: |(1/T)Σ err − α| ≤ (B + η)/(ηT) exactly, also for adversarial input."""
    rng = np.random.default_rng(3)
    B, eta = 2.0, 0.05
    streams = [
        rng.uniform(0, B, T_STREAM),
        np.where((np.arange(T_STREAM) // 500) % 2 == 0, 0.0, B),
        B * (rng.random(T_STREAM) < 0.5),
    ]
    for scores in streams:
        errs, qs = QuantileTracker(alpha=ALPHA, eta=eta, q1=0.5).run(scores)
        gap, T = _prefix_gap(errs, ALPHA)
        assert np.all(gap <= (B + eta) / (eta * T) + 1e-12)
    errs, _ = QuantileTracker(alpha=ALPHA, eta=eta, proportional=True, integrator=True).run(streams[0])
    assert abs(errs[2000:].mean() - ALPHA) <= 0.02


def _exp_stream(rng, T, R):
    scale = 0.1 * shifted_scale(T, 2000, 3.0)
    return rng.exponential(1.0, size=(T, R)) * scale[:, None]


def _score_space_miscoverage(loss: str, mode: str, seed: int = 1, T: int = T_STREAM, R: int = 10) -> float:
    rng = np.random.default_rng(seed)
    est = ScoreSpaceDtACI((R, 1), alpha=ALPHA, loss=loss, mode=mode)
    est.reset(rng)
    stream = _exp_stream(rng, T, R)
    miss = 0
    valid = np.ones((R, 1), bool)
    for t in range(T):
        s = stream[t][:, None]
        r = est.radius()
        assert np.all((r >= 0) & (r <= 1))
        miss += int((s > r).sum())
        est.update(s, valid, rng)
    return miss / (T * R)


def test_score_space_dtaci_corrected_vs_seed_loss():
    """Exponential errors with ×3 scale shifts, 10 streams × 2·10⁴: corrected loss 0.10 ± 0.01, the seed's
    loss > 0.10 (typically ≈ 0.101–0.102 vs ≈ 0.108–0.112)."""
    corrected = _score_space_miscoverage("corrected", "sample")
    seed = _score_space_miscoverage("seed", "sample")
    assert abs(corrected - ALPHA) <= 0.01, corrected
    assert seed > 0.10, seed
    assert seed > corrected
    mean_mode = _score_space_miscoverage("corrected", "mean", T=10_000)
    assert abs(mean_mode - ALPHA) <= 0.015, mean_mode


def test_score_space_expert_bound_and_validity():
    """Each expert is a quantile tracker: (B + γ)/(γT) bound at every prefix; no update where invalid."""
    rng = np.random.default_rng(7)
    Bmax = 1.5
    est = ScoreSpaceDtACI((3,), alpha=ALPHA, init=0.2)
    est.reset(rng)
    T = 5000
    scores = rng.uniform(0, Bmax, size=(T, 3))
    scores[:, 2] = np.where((np.arange(T) // 100) % 2 == 0, 0.0, Bmax)
    errs = np.zeros((T, 3, est.num_experts))
    valid = np.ones(3, bool)
    valid_mask = rng.random((T, 3)) < 0.7
    frozen = est.delta[1].copy()
    for t in range(T):
        errs[t] = scores[t][:, None] > est.delta
        v = valid_mask[t] & valid
        before = est.delta.copy(), est.weights.copy(), est.index.copy()
        est.update(scores[t], v, rng)
        assert np.array_equal(est.delta[~v], before[0][~v])
        assert np.array_equal(est.weights[~v], before[1][~v])
        assert np.array_equal(est.index[~v], before[2][~v])
        errs[t][~v] = np.nan
    for h in range(3):
        for m, g in enumerate(est.gammas):
            e = errs[:, h, m]
            e = e[~np.isnan(e)]
            gap, Tn = _prefix_gap(e, ALPHA)
            assert np.all(gap <= (Bmax + g) / (g * Tn) + 1e-12)
    assert frozen.shape == (est.num_experts,)
    np.testing.assert_allclose(est.weights.sum(-1), 1.0)


def test_score_space_reset_restores_initial_radius():
    rng = np.random.default_rng(0)
    est = ScoreSpaceDtACI((2, 4, 5))
    est.reset(rng)
    np.testing.assert_allclose(est.radius(), np.broadcast_to(0.1 * np.arange(1, 6), (2, 4, 5)))
    for _ in range(50):
        est.update(rng.exponential(2.0, size=(2, 4, 5)), np.ones((2, 4, 5), bool), rng)
    assert np.all(est.radius() <= 1.0) and np.all(est.radius() >= 0.0)
    assert np.any(est.delta > 1.0)  # the clip is on the output only
    mask = np.zeros((2, 4), bool)
    mask[1, 2] = True
    est.reset(rng, mask[..., None])
    np.testing.assert_allclose(est.radius()[1, 2], 0.1 * np.arange(1, 6))
    assert not np.allclose(est.radius()[0], 0.1 * np.arange(1, 6))


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="alpha"):
        ACI(alpha=1.5)
    with pytest.raises(ValueError, match="loss"):
        ScoreSpaceDtACI((2,), loss="wrong")
    with pytest.raises(ValueError, match="mode"):
        DtACI(mode="median")
    with pytest.raises(ValueError, match="gammas"):
        DtACI(gammas=(0.1, -0.2))
