"""Gaussian-process trajectory model of the IGP planners (Trautman et al., ICRA 2013, §III).

One GP per agent and per coordinate over time τ [s] (τ = 0 is now; history at τ ≤ 0), in coordinates
relative to the agent's current position, with the kernel

    k(τ, τ') = σ_m² (1 + √5 r/ℓ + 5r²/(3ℓ²)) e^{−√5 r/ℓ} + σ_l² τ τ'    (Matérn 5/2 + linear), r = |τ − τ'|

plus observation noise σ_n² on the training points. The posterior on test times τ_* is
m = Σ_*ᵀ(Σ + D)⁻¹z and C = K_** − Σ_*ᵀ(Σ + D)⁻¹Σ_* with D = diag(noise variances) (σ_n² for observed
positions; the robot's goal pseudo-observation has its own), by Cholesky with 10⁻⁶ jitter. IGP's kernel has
the noise both in the kernel (σ_n²·1{τ = τ'}) and as "+ σ_n²I"; it is added once, on the training points;
C is the covariance of the latent trajectory f (no noise at test times). Both coordinates share the
covariance, so a factorisation serves the x and y means together, and agents observed at the same times
(full histories) share one factorisation.

Hyperparameters (ℓ, σ_m, σ_l, σ_n) are fitted offline by maximising the marginal likelihood
(:func:`fit_hyperparameters`, scipy L-BFGS on log-parameters) on windows of simulated tracks;
``bench/fit_gp_hyperparameters.py`` produces :data:`HUMAN_GP` and :data:`ROBOT_GP` (its command and output
are in that script's docstring).
"""

from __future__ import annotations

import math
from dataclasses import astuple, dataclass

import numpy as np
from scipy.linalg import cho_factor, cho_solve
from scipy.optimize import minimize

__all__ = [
    "HUMAN_GP",
    "JITTER",
    "ROBOT_GP",
    "GPHyperparameters",
    "fit_hyperparameters",
    "gp_kernel",
    "gp_posterior",
    "gp_posterior_batch",
    "log_marginal_likelihood",
]

JITTER = 1e-6
"""Diagonal jitter [m²] added before every Cholesky factorisation."""


@dataclass(frozen=True, slots=True)
class GPHyperparameters:
    """Kernel hyperparameters of one agent class."""

    length: float = 1.0
    """Matérn 5/2 length scale ℓ [s]."""
    sigma_m: float = 0.3
    """Matérn 5/2 amplitude σ_m [m]."""
    sigma_l: float = 1.0
    """Linear-kernel amplitude σ_l [m/s] (the prior spread of the velocity)."""
    sigma_n: float = 0.02
    """Observation noise σ_n [m]."""

    def __post_init__(self) -> None:
        for name, value in zip(("length", "sigma_m", "sigma_l", "sigma_n"), astuple(self)):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"GPHyperparameters.{name} must be finite and > 0, got {value}")


# Fitted by `python bench/fit_gp_hyperparameters.py` (30 episodes of crowdgrid/CrowdNav-v0 with the ORCA
# robot, test seed 100; marginal likelihood, L-BFGS-B, σ_n bounded below by 0.01 m) on windows of 16
# positions (8 observed + 8 predicted, dt = 0.25 s): 5585 human and 289 robot training windows. Held out
# (last 20 % of episodes), the 8-step GP posterior mean has ADE / FDE 0.140 / 0.324 m for humans against
# constant velocity's 0.111 / 0.257 m (robot: 0.319 / 0.698 m against 0.287 / 0.636 m).
HUMAN_GP = GPHyperparameters(length=2.436, sigma_m=0.335, sigma_l=0.4866, sigma_n=0.01)
"""Hyperparameters of the humans' GP (ORCA humans of ``crowdgrid/CrowdNav-v0``)."""
ROBOT_GP = GPHyperparameters(length=2.35, sigma_m=0.4799, sigma_l=0.5232, sigma_n=0.01)
"""Hyperparameters of the robot's GP (tracks of the ORCA reference robot)."""


def gp_kernel(tau_a: np.ndarray, tau_b: np.ndarray, hp: GPHyperparameters) -> np.ndarray:
    """Matérn 5/2 + linear kernel matrix (len(a), len(b)) [m²], without the noise term."""
    tau_a = np.asarray(tau_a, dtype=np.float64).reshape(-1)
    tau_b = np.asarray(tau_b, dtype=np.float64).reshape(-1)
    s = math.sqrt(5.0) * np.abs(tau_a[:, None] - tau_b[None, :]) / hp.length
    matern = hp.sigma_m**2 * (1.0 + s + s * s / 3.0) * np.exp(-s)
    return matern + hp.sigma_l**2 * tau_a[:, None] * tau_b[None, :]


def gp_posterior(
    tau_obs: np.ndarray,
    z_obs: np.ndarray,
    tau_test: np.ndarray,
    hp: GPHyperparameters,
    noise_var: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Posterior mean and covariance of f at ``tau_test`` given observations at ``tau_obs``.

    Args:
        tau_obs: (n,) observation times [s].
        z_obs: (..., n, D) observed values [m] (any leading batch shape: agents sharing these times).
        tau_test: (K,) test times [s].
        hp: kernel hyperparameters.
        noise_var: (n,) observation noise variances [m²]; default σ_n² everywhere.

    Returns:
        mean (..., K, D) [m] and covariance (K, K) [m²] (shared by every coordinate and batch entry).
    """
    tau_obs = np.asarray(tau_obs, dtype=np.float64).reshape(-1)
    z_obs = np.asarray(z_obs, dtype=np.float64)
    if z_obs.shape[-2] != tau_obs.shape[0]:
        raise ValueError(f"z_obs has {z_obs.shape[-2]} observations, tau_obs {tau_obs.shape[0]}")
    noise = np.full(tau_obs.shape[0], hp.sigma_n**2) if noise_var is None else np.asarray(noise_var, float)
    k_oo = gp_kernel(tau_obs, tau_obs, hp) + np.diag(noise + JITTER)
    k_ot = gp_kernel(tau_obs, tau_test, hp)
    k_tt = gp_kernel(tau_test, tau_test, hp)
    factor = cho_factor(k_oo, lower=True)
    solved = cho_solve(factor, k_ot)  # (n, K) = (Σ + D)⁻¹ Σ_*
    mean = np.einsum("nk,...nd->...kd", solved, z_obs)
    cov = k_tt - k_ot.T @ solved
    return mean, 0.5 * (cov + cov.T)


def log_marginal_likelihood(
    tau: np.ndarray, windows: np.ndarray, hp: GPHyperparameters, noise_var: np.ndarray | None = None
) -> float:
    """Σ over windows and coordinates of log N(z; 0, K + D) [nats]; ``windows`` (W, n, D) at ``tau``."""
    tau = np.asarray(tau, dtype=np.float64).reshape(-1)
    z = np.asarray(windows, dtype=np.float64)
    noise = np.full(tau.shape[0], hp.sigma_n**2) if noise_var is None else np.asarray(noise_var, float)
    cov = gp_kernel(tau, tau, hp) + np.diag(noise + JITTER)
    factor = cho_factor(cov, lower=True)
    count = z.shape[0] * z.shape[2]
    flat = np.moveaxis(z, 1, 0).reshape(tau.shape[0], -1)  # (n, W·D)
    quad = float(np.sum(flat * cho_solve(factor, flat)))
    logdet = 2.0 * float(np.sum(np.log(np.diag(factor[0]))))
    return -0.5 * quad - 0.5 * count * logdet - 0.5 * count * tau.shape[0] * math.log(2.0 * math.pi)


def fit_hyperparameters(
    tau: np.ndarray,
    windows: np.ndarray,
    initial: GPHyperparameters = GPHyperparameters(),
    *,
    noise_floor: float = 1e-4,
) -> tuple[GPHyperparameters, float]:
    """Maximise :func:`log_marginal_likelihood` over log(ℓ, σ_m, σ_l, σ_n) with scipy's L-BFGS-B.

    Bounds: ℓ ∈ [0.05, 50] s, σ_m and σ_l ∈ [e⁻⁹, e²], σ_n ∈ [``noise_floor``, 1] m.

    Returns the fitted hyperparameters and the mean log-likelihood per window [nats].
    """
    windows = np.asarray(windows, dtype=np.float64)
    if windows.ndim != 3 or windows.shape[0] == 0:
        raise ValueError(f"windows must be a non-empty (W, n, D) array, got shape {windows.shape}")

    def loss(theta: np.ndarray) -> float:
        try:
            hp = GPHyperparameters(*np.exp(theta))
            return -log_marginal_likelihood(tau, windows, hp) / windows.shape[0]
        except (np.linalg.LinAlgError, ValueError):
            return 1e12

    start = np.log(np.array(astuple(initial)))
    start[3] = max(start[3], math.log(noise_floor))
    bounds = [(math.log(0.05), math.log(50.0)), (-9.0, 2.0), (-9.0, 2.0), (math.log(noise_floor), 0.0)]
    res = minimize(loss, start, method="L-BFGS-B", bounds=bounds)
    fitted = GPHyperparameters(*np.exp(res.x))
    return fitted, -float(res.fun)


def gp_posterior_batch(
    tau_obs: np.ndarray,
    z_obs: np.ndarray,
    noise_var: np.ndarray,
    tau_test: np.ndarray,
    hp: GPHyperparameters,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Posteriors of A agents at once (one batched LAPACK call), each with its own observation times.

    A missing observation is encoded by a huge noise variance (e.g. 10⁸ m²) and z = 0: it then has no
    influence on the posterior (below 10⁻⁷ m), so histories of any length share one array shape.

    Args:
        tau_obs: (A, n) observation times [s].
        z_obs: (A, n, D) observed values [m].
        noise_var: (A, n) noise variances [m²].
        tau_test: (K,) test times [s].
        hp: kernel hyperparameters.

    Returns:
        mean (A, K, D) [m], covariance (A, K, K) [m²] and log N(z; 0, K + D) summed over coordinates (A,).
    """
    tau_obs = np.asarray(tau_obs, dtype=np.float64)
    z_obs = np.asarray(z_obs, dtype=np.float64)
    tau_test = np.asarray(tau_test, dtype=np.float64).reshape(-1)
    n = tau_obs.shape[1]
    s_oo = math.sqrt(5.0) * np.abs(tau_obs[:, :, None] - tau_obs[:, None, :]) / hp.length
    k_oo = hp.sigma_m**2 * (1.0 + s_oo + s_oo * s_oo / 3.0) * np.exp(-s_oo)
    k_oo += hp.sigma_l**2 * tau_obs[:, :, None] * tau_obs[:, None, :]
    k_oo[:, np.arange(n), np.arange(n)] += np.asarray(noise_var, dtype=np.float64) + JITTER
    s_ot = math.sqrt(5.0) * np.abs(tau_obs[:, :, None] - tau_test[None, None, :]) / hp.length
    k_ot = hp.sigma_m**2 * (1.0 + s_ot + s_ot * s_ot / 3.0) * np.exp(-s_ot)
    k_ot += hp.sigma_l**2 * tau_obs[:, :, None] * tau_test[None, None, :]
    k_tt = gp_kernel(tau_test, tau_test, hp)
    chol = np.linalg.cholesky(k_oo)  # (A, n, n)
    v = np.linalg.solve(chol, k_ot)  # L⁻¹ Σ_*  (A, n, K)
    w = np.linalg.solve(chol, z_obs)  # L⁻¹ z    (A, n, D)
    mean = np.einsum("ank,and->akd", v, w)
    cov = k_tt[None] - np.einsum("ank,anj->akj", v, v)
    logdet = 2.0 * np.sum(np.log(np.diagonal(chol, axis1=1, axis2=2)), axis=1)
    dims = z_obs.shape[2]
    loglik = -0.5 * np.sum(w * w, axis=(1, 2)) - 0.5 * dims * logdet - 0.5 * dims * n * math.log(2 * math.pi)
    return mean, 0.5 * (cov + np.swapaxes(cov, 1, 2)), loglik
