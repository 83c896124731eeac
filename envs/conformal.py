"""Online and split conformal prediction: ACI, DtACI, score-space DtACI, quantile tracker, split CP.

References:

* ACI: Gibbs & Candès, *Adaptive Conformal Inference Under Distribution Shift*, NeurIPS 2021 (eq. 2).
* DtACI: Gibbs & Candès, *Conformal Inference for Online Prediction with Arbitrary Distribution Shifts*,
  JMLR 2024 (Algorithm 1).
* Score-space DtACI: Yao et al., *Towards Generalizable Safety in Crowd Navigation via Conformal Uncertainty
  Handling*, CoRL 2025 (GenSafeNav), one estimator per (human, prediction step) on error radii in metres.
* Quantile tracker / conformal PID: Angelopoulos, Candès & Tibshirani, *Conformal PID Control for Time
  Series Prediction*, NeurIPS 2023.
* Split conformal with the Beta (PAC, training-conditional) correction: Vovk 2012; CPNAV's usage.

Deviation from the seed code: the score-space expert loss is the (1 − α) pinball loss
``(1−α)·max(u, 0) + α·max(−u, 0)`` by default; ``loss="seed"`` restores GenSafeNav's level-space sign.

No maintained library implements these for raw score streams (MAPIE and TorchCP tie ACI to their own
estimators), hence this module. Everything random takes an explicit ``np.random.Generator``.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass

import numpy as np

__all__ = [
    "ACI",
    "DtACI",
    "QuantileTracker",
    "ScoreSpaceDtACI",
    "SplitConformal",
    "beta_adjusted_alpha",
    "dtaci_eta",
    "pinball_loss",
    "window_quantile",
]


def _check_alpha(alpha: float, name: str = "alpha") -> float:
    alpha = float(alpha)
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"{name} must be in (0, 1), got {alpha}")
    return alpha


def window_quantile(window: np.ndarray, p: float) -> float:
    """Q̂(p): the ⌈p·n⌉-th smallest of the n window scores (+inf if p > 1 or empty, -inf if p ≤ 0)."""
    n = window.size
    if n == 0 or p > 1.0:
        return math.inf
    k = math.ceil(p * n)
    if k <= 0:
        return -math.inf
    return float(np.partition(window, k - 1)[k - 1])


def pinball_loss(beta: np.ndarray | float, theta: np.ndarray | float, alpha: float) -> np.ndarray:
    """Level-space pinball loss ℓ(β, θ) = α(β − θ) − min(0, β − θ) (DtACI, Gibbs & Candès 2024)."""
    d = np.asarray(beta, dtype=np.float64) - np.asarray(theta, dtype=np.float64)
    return alpha * d - np.minimum(0.0, d)


def dtaci_eta(alpha: float, num_experts: int, interval: int = 500) -> float:
    """η = √(3/I)·√((ln(kI)+2)/((1−α)²α³ + α²(1−α)³)) (Gibbs & Candès 2024; 2.76 at α=0.1, k=8, I=500)."""
    a = _check_alpha(alpha)
    num = math.log(num_experts * interval) + 2.0
    den = (1 - a) ** 2 * a**3 + a**2 * (1 - a) ** 3
    return math.sqrt(3.0 / interval) * math.sqrt(num / den)


def _run_stream(scores: np.ndarray, current, update) -> tuple[np.ndarray, np.ndarray]:
    """Feed a score stream to an online estimator: returns (err_t, ``current()`` read before each update)."""
    scores = np.asarray(scores, dtype=np.float64).ravel()
    errs = np.empty(scores.size, dtype=np.int64)
    used = np.empty(scores.size)
    for t, s in enumerate(scores):
        used[t] = current()
        errs[t] = update(s)
    return errs, used


class _SortedWindow:
    """The last ``size`` scores, kept both in arrival order and sorted (O(log n) queries)."""

    __slots__ = ("fifo", "sorted")

    def __init__(self, size: int) -> None:
        self.fifo: deque[float] = deque(maxlen=size)
        self.sorted: list[float] = []

    def __len__(self) -> int:
        return len(self.sorted)

    def append(self, score: float) -> None:
        if len(self.fifo) == self.fifo.maxlen:
            del self.sorted[bisect.bisect_left(self.sorted, self.fifo[0])]
        self.fifo.append(score)
        bisect.insort(self.sorted, score)

    def quantile(self, p: float) -> float:
        """Q̂(p): the ⌈p·n⌉-th smallest score (+inf if p > 1 or empty, -inf if p ≤ 0)."""
        n = len(self.sorted)
        if n == 0 or p > 1.0:
            return math.inf
        k = math.ceil(p * n)
        return -math.inf if k <= 0 else self.sorted[k - 1]

    def fraction_at_least(self, score: float) -> float:
        """Fraction of window scores ≥ ``score`` (1 when empty)."""
        n = len(self.sorted)
        return 1.0 if n == 0 else (n - bisect.bisect_left(self.sorted, score)) / n


class ACI:
    """Adaptive conformal inference in level space (Gibbs & Candès 2021), one score stream.

    Q̂_t(p) is the ⌈p·n_W⌉-th smallest of the last ``window`` scores; the set is {S ≤ Q̂_t(1 − α_t)};
    err_t = 1{S_t > Q̂_t(1 − α_t)} (0 when α_t ≤ 0: full set; 1 when α_t ≥ 1: empty set; 0 while the window
    is empty); α_{t+1} = α_t + γ(α − err_t), unclipped. With ``momentum`` (e.g. 0.95) the update uses the
    normalised Σ_s w_s err_s, w_s ∝ momentum^{t−s}, in place of err_t.

    Guarantee (Gibbs & Candès 2021, any sequence): |(1/T)Σ err_t − α| ≤ (max(α_1, 1−α_1) + γ)/(γT).
    """

    def __init__(
        self, alpha: float = 0.1, gamma: float = 0.005, window: int = 1250, momentum: float | None = None
    ) -> None:
        self.alpha = _check_alpha(alpha)
        if not gamma > 0:
            raise ValueError(f"gamma must be > 0, got {gamma}")
        if window < 1:
            raise ValueError(f"window must be >= 1, got {window}")
        if momentum is not None and not 0.0 <= momentum < 1.0:
            raise ValueError(f"momentum must be in [0, 1), got {momentum}")
        self.gamma = float(gamma)
        self.window = int(window)
        self.momentum = momentum
        self.reset()

    def reset(self) -> None:
        """Forget the window; α_t ← α."""
        self.alpha_t = self.alpha
        self._scores = _SortedWindow(self.window)
        self._ema_num = 0.0
        self._ema_den = 0.0

    def threshold(self) -> float:
        """Current threshold Q̂_t(1 − α_t) (+inf: full set)."""
        if self.alpha_t <= 0.0:
            return math.inf
        if self.alpha_t >= 1.0:
            return -math.inf
        return self._scores.quantile(1.0 - self.alpha_t)

    def update(self, score: float) -> int:
        """Observe S_t: returns err_t, then updates α_t and the window."""
        if self.alpha_t <= 0.0:
            err = 0
        elif self.alpha_t >= 1.0:
            err = 1
        else:
            err = int(score > self.threshold())
        if self.momentum is None:
            signal = float(err)
        else:
            self._ema_num = self.momentum * self._ema_num + err
            self._ema_den = self.momentum * self._ema_den + 1.0
            signal = self._ema_num / self._ema_den
        self.alpha_t = self.alpha_t + self.gamma * (self.alpha - signal)
        self._scores.append(float(score))
        return err

    def run(self, scores: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Process a stream; returns (err_t, α_t used at t), both (T,)."""
        return _run_stream(scores, lambda: self.alpha_t, self.update)


class DtACI:
    """Dynamically-tuned ACI in level space (Gibbs & Candès 2024, Algorithm 1), one score stream.

    Experts i = 1..k with step sizes γ_i run ACI on the levels α^i with weights w^i. After S_t:
    β_t = fraction of window scores ≥ S_t (the largest covering level); ℓ^i = pinball(β_t, α^i);
    err^i = 1{α^i > β_t}; α^i ← α^i + γ_i(α − err^i); w̄^i = w^i e^{−ηℓ^i};
    w^i ← (1−σ) w̄^i/Σw̄ + σ/k. Output: α^{i*}, i* ~ p (``mode="sample"``) or Σ p^i α^i (``"mean"``).
    """

    def __init__(
        self,
        alpha: float = 0.1,
        gammas: np.ndarray | tuple[float, ...] | None = None,
        *,
        sigma: float = 1e-3,
        eta: float | None = None,
        window: int = 1250,
        mode: str = "sample",
    ) -> None:
        self.alpha = _check_alpha(alpha)
        g = 0.001 * 2.0 ** np.arange(8) if gammas is None else np.asarray(gammas, dtype=np.float64)
        if g.ndim != 1 or g.size < 1 or np.any(g <= 0):
            raise ValueError(f"gammas must be a non-empty 1-D array of positive step sizes, got {gammas}")
        if mode not in ("sample", "mean"):
            raise ValueError(f"mode must be 'sample' or 'mean', got {mode!r}")
        if not 0.0 <= sigma < 1.0:
            raise ValueError(f"sigma must be in [0, 1), got {sigma}")
        self.gammas = g
        self.sigma = float(sigma)
        self.eta = dtaci_eta(self.alpha, g.size) if eta is None else float(eta)
        self.window = int(window)
        self.mode = mode
        self.reset()

    def reset(self, rng: np.random.Generator | None = None) -> None:
        """Experts at α, uniform weights, empty window."""
        k = self.gammas.size
        self.expert_alphas = np.full(k, self.alpha)
        self.weights = np.full(k, 1.0 / k)
        self._scores = _SortedWindow(self.window)
        self.index = 0 if rng is None else int(rng.integers(k))

    @property
    def probabilities(self) -> np.ndarray:
        return self.weights / self.weights.sum()

    def output_alpha(self) -> float:
        """The level α_t used for the current set."""
        if self.mode == "mean":
            return float(self.probabilities @ self.expert_alphas)
        return float(self.expert_alphas[self.index])

    def threshold(self) -> float:
        a = self.output_alpha()
        if a <= 0.0:
            return math.inf
        if a >= 1.0:
            return -math.inf
        return self._scores.quantile(1.0 - a)

    def update(self, score: float, rng: np.random.Generator) -> int:
        """Observe S_t; returns the output's err_t, then updates experts, weights and the sampled expert."""
        a_out = self.output_alpha()
        if a_out <= 0.0:
            err = 0
        elif a_out >= 1.0:
            err = 1
        else:
            err = int(score > self._scores.quantile(1.0 - a_out))
        beta = self._scores.fraction_at_least(score)
        losses = pinball_loss(beta, self.expert_alphas, self.alpha)
        expert_err = (self.expert_alphas > beta).astype(np.float64)
        self.expert_alphas = self.expert_alphas + self.gammas * (self.alpha - expert_err)
        wbar = self.weights * np.exp(-self.eta * (losses - losses.min()))
        k = self.gammas.size
        self.weights = (1.0 - self.sigma) * wbar / wbar.sum() + self.sigma / k
        if self.mode == "sample":
            cdf = np.cumsum(self.weights)
            self.index = min(int(np.searchsorted(cdf, rng.random() * cdf[-1], side="right")), k - 1)
        self._scores.append(float(score))
        return err

    def run(self, scores: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Process a stream; returns (err_t, output α_t), both (T,)."""
        return _run_stream(scores, self.output_alpha, lambda s: self.update(s, rng))


class QuantileTracker:
    """Quantile tracker / conformal PID (Angelopoulos et al. 2023): q_{t+1} = q_t + η(err_t − α).

    err_t = 1{s_t > q_t}. ``proportional=True`` scales η by the largest of the last 100 scores; ``integrator``
    adds K_I·tan(x·ln t/(t·C_sat)) with x = Σ(err_i − α), the tan argument clipped to (−π/2, π/2).
    Bound (plain tracker, scores in [0, B], q_1 ∈ [0, B]): |(1/T)Σ err_t − α| ≤ (B + η)/(ηT).
    """

    def __init__(
        self,
        alpha: float = 0.1,
        eta: float = 0.05,
        q1: float = 0.0,
        *,
        proportional: bool = False,
        integrator: bool = False,
        c_sat: float = 50.0,
        k_i: float = 10.0,
    ) -> None:
        self.alpha = _check_alpha(alpha)
        if not eta > 0:
            raise ValueError(f"eta must be > 0, got {eta}")
        self.eta = float(eta)
        self.q1 = float(q1)
        self.proportional = proportional
        self.integrator = integrator
        self.c_sat = float(c_sat)
        self.k_i = float(k_i)
        self.reset()

    def reset(self) -> None:
        self.q_base = self.q1
        self.t = 0
        self.err_sum = 0.0
        self._recent: deque[float] = deque(maxlen=100)

    @property
    def q(self) -> float:
        """Current threshold q_t."""
        if not self.integrator or self.t == 0:
            return self.q_base
        t = self.t
        arg = self.err_sum * math.log(t) / (t * self.c_sat) if t > 1 else 0.0
        arg = min(max(arg, -math.pi / 2 + 1e-9), math.pi / 2 - 1e-9)
        return self.q_base + self.k_i * math.tan(arg)

    def update(self, score: float) -> int:
        err = int(score > self.q)
        self._recent.append(float(score))
        eta = self.eta * max(self._recent) if self.proportional else self.eta
        self.q_base += eta * (err - self.alpha)
        self.t += 1
        self.err_sum += err - self.alpha
        return err

    def run(self, scores: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Process a stream; returns (err_t, q_t used at t)."""
        return _run_stream(scores, lambda: self.q, self.update)


class ScoreSpaceDtACI:
    """GenSafeNav's DtACI on error radii, vectorised over an arbitrary estimator shape (e.g. (B, N, K)).

    Each estimator keeps M expert radii δ^(m) [m] with step sizes γ_m [m], weights and a sampled index j.
    Update with a score ε (only where ``valid``), u_m = ε − δ^(m):

    * ℓ_m = (1−α)·max(u_m, 0) + α·max(−u_m, 0) (``loss="corrected"``) or α·max(u_m, 0) + (1−α)·max(−u_m, 0)
      (``loss="seed"``, the reference's sign);
    * δ^(m) ← δ^(m) + γ_m(1{ε > δ^(m)} − α);
    * w̄ = w·e^{−ηℓ}, w ← (1−σ)w̄/Σw̄ + σ/M, then j ~ p.

    Output r = clip(δ^(j), 0, 1) (``mode="sample"``) or clip(Σ p^m δ^(m), 0, 1) (``"mean"``); the clip
    applies to the output only. Each expert is a quantile tracker, so
    |(1/T)Σ err^(m) − α| ≤ (B + γ_m)/(γ_m T) for scores in [0, B] and δ_1 ∈ [0, B].
    """

    def __init__(
        self,
        shape: tuple[int, ...],
        *,
        alpha: float = 0.1,
        gammas: tuple[float, ...] = (0.05, 0.1, 0.2),
        sigma: float = 1e-3,
        eta: float = 2.72,
        init: np.ndarray | float | None = None,
        loss: str = "corrected",
        mode: str = "sample",
        clip: tuple[float, float] = (0.0, 1.0),
    ) -> None:
        self.alpha = _check_alpha(alpha)
        if loss not in ("corrected", "seed"):
            raise ValueError(f"loss must be 'corrected' or 'seed', got {loss!r}")
        if mode not in ("sample", "mean"):
            raise ValueError(f"mode must be 'sample' or 'mean', got {mode!r}")
        g = np.asarray(gammas, dtype=np.float64)
        if g.ndim != 1 or g.size < 1 or np.any(g <= 0):
            raise ValueError(f"gammas must be positive step sizes [m], got {gammas}")
        self.shape = tuple(int(s) for s in shape)
        self.gammas = g
        self.sigma = float(sigma)
        self.eta = float(eta)
        self.loss = loss
        self.mode = mode
        self.clip = (float(clip[0]), float(clip[1]))
        if init is None:
            # 0.1·k m along the last axis (the prediction step k = 1..K), the seed's initial radius.
            init = 0.1 * np.arange(1, self.shape[-1] + 1, dtype=np.float64)
        self.init = np.broadcast_to(np.asarray(init, dtype=np.float64), self.shape).copy()
        m = g.size
        self.delta = np.repeat(self.init[..., None], m, axis=-1)  # (*shape, M) [m]
        self.weights = np.full((*self.shape, m), 1.0 / m)  # (*shape, M)
        self.index = np.zeros(self.shape, dtype=np.int64)  # (*shape,)

    @property
    def num_experts(self) -> int:
        return self.gammas.size

    def reset(self, rng: np.random.Generator, mask: np.ndarray | None = None) -> None:
        """Re-create the estimators where ``mask`` (broadcast to ``shape``) is True (None: all)."""
        m = self.num_experts
        draw = rng.integers(m, size=self.shape)
        if mask is None:
            sel = np.ones(self.shape, bool)
        else:
            sel = np.broadcast_to(np.asarray(mask, bool), self.shape)
        self.delta[sel] = self.init[sel][:, None]
        self.weights[sel] = 1.0 / m
        self.index[sel] = draw[sel]

    def radius(self) -> np.ndarray:
        """Output radius r [m], shape ``shape``."""
        if self.mode == "mean":
            p = self.weights / self.weights.sum(-1, keepdims=True)
            r = (p * self.delta).sum(-1)
        else:
            r = np.take_along_axis(self.delta, self.index[..., None], axis=-1)[..., 0]
        return np.clip(r, *self.clip)

    def update(
        self,
        scores: np.ndarray,
        valid: np.ndarray,
        rng: np.random.Generator | None = None,
        *,
        uniforms: np.ndarray | None = None,
    ) -> None:
        """Update where ``valid`` with the scores ε [m]; ``uniforms`` (``shape``) replaces the rng draws."""
        scores = np.broadcast_to(np.asarray(scores, dtype=np.float64), self.shape)
        valid = np.broadcast_to(np.asarray(valid, dtype=bool), self.shape)
        if uniforms is None:
            if rng is None:
                raise ValueError("update needs rng (or uniforms) to sample the expert index")
            uniforms = rng.random(self.shape)
        eps = np.where(valid, scores, 0.0)[..., None]
        u = eps - self.delta
        a = self.alpha
        if self.loss == "corrected":
            loss = (1 - a) * np.maximum(u, 0.0) + a * np.maximum(-u, 0.0)
        else:
            loss = a * np.maximum(u, 0.0) + (1 - a) * np.maximum(-u, 0.0)
        new_delta = self.delta + self.gammas * ((eps > self.delta).astype(np.float64) - a)
        wbar = self.weights * np.exp(-self.eta * loss)
        m = self.num_experts
        new_w = (1 - self.sigma) * wbar / wbar.sum(-1, keepdims=True) + self.sigma / m
        p = new_w / new_w.sum(-1, keepdims=True)
        new_index = np.minimum((np.cumsum(p, axis=-1) <= uniforms[..., None]).sum(-1), m - 1)
        v = valid[..., None]
        self.delta = np.where(v, new_delta, self.delta)
        self.weights = np.where(v, new_w, self.weights)
        self.index = np.where(valid, new_index, self.index)


def beta_adjusted_alpha(n: int, alpha: float, delta: float) -> tuple[float, int, int]:
    """Training-conditional (PAC) split-conformal level (Vovk 2012): returns (α̂, v, k).

    Largest v ∈ {1..n} with Beta⁻¹(δ; n+1−v, v) ≥ 1 − α; α̂ = v/(n+1) and k = n + 1 − v, i.e. threshold
    q̂ = E_(k). δ is the failure probability. If no v qualifies, returns (0.0, 0, n + 1) (q̂ = ∞).
    Example: n=500, α=0.3, δ=0.01 → (126/501 ≈ 0.2515, 126, 375).
    """
    from scipy import stats

    if n < 1:
        raise ValueError(f"n (number of calibration scores) must be >= 1, got {n}")
    alpha = _check_alpha(alpha)
    delta = _check_alpha(delta, "delta")
    v = np.arange(1, n + 1)
    ok = stats.beta.ppf(delta, n + 1 - v, v) >= 1.0 - alpha
    if not ok.any():
        return 0.0, 0, n + 1
    best = int(v[ok].max())
    return best / (n + 1), best, n + 1 - best


@dataclass(slots=True)
class SplitConformal:
    """Split conformal threshold on calibration scores E_i.

    ``fit(E, alpha)`` (marginal): q̂ = E_(⌈(n+1)(1−α)⌉), +inf if that exceeds n. ``fit(E, alpha, delta)``
    (training-conditional, CPNAV): q̂ = E_(n+1−v) with v from :func:`beta_adjusted_alpha`, so that with
    probability ≥ 1 − δ over the calibration draw P(E ≤ q̂ | calibration) ≥ 1 − α.
    """

    threshold: float = math.inf
    """q̂, the calibrated score threshold."""
    alpha_hat: float = 0.0
    """The level actually used (α for the marginal version, α̂ = v/(n+1) for the PAC one)."""
    k: int = 0
    """Order statistic index (1-based) of q̂."""

    def fit(self, scores: np.ndarray, alpha: float, delta: float | None = None) -> SplitConformal:
        e = np.sort(np.asarray(scores, dtype=np.float64).ravel())
        n = e.size
        if n == 0:
            raise ValueError("scores (calibration set) must be non-empty")
        alpha = _check_alpha(alpha)
        if delta is None:
            k = math.ceil((n + 1) * (1.0 - alpha))
            self.alpha_hat = alpha
        else:
            self.alpha_hat, _, k = beta_adjusted_alpha(n, alpha, delta)
        self.k = k
        self.threshold = float(e[k - 1]) if k <= n else math.inf
        return self

    def covers(self, scores: np.ndarray) -> np.ndarray:
        """Whether each test score is inside the set: E ≤ q̂."""
        return np.asarray(scores, dtype=np.float64) <= self.threshold

    def predict_set(self, scores: np.ndarray) -> np.ndarray:
        """Action set C(x) = {a : s(x)_a ≥ 1 − q̂} for action scores s (..., A) in [0, 1] → bool (..., A)."""
        return np.asarray(scores, dtype=np.float64) >= 1.0 - self.threshold
