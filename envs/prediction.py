"""Trajectory predictors for the crowd env: constant velocity, ground truth, none and the learned model.

Every predictor maps the observed world-frame history of N humans to K future positions at steps of ``dt``:

``predict(hist: float[N, 5, 2], mask: bool[N, 5]) -> float[N, K, 2]``

``hist[:, -1]`` is the position at t, ``hist[:, 0]`` the one at t − 4; ``mask`` says which of them were
observed. Rows whose current position is unobserved (``mask[:, -1]`` False) get a prediction that the caller
must treat as invalid (they repeat the last stored position).

* :class:`ConstantVelocity` (CV): v_h(t) = (p_h(t) − p_h(t−1))/Δt, the last observed step's velocity
  (0 if p_h(t−1) was not observed), and p̂_{h,k}(t) = p_h(t) + kΔt·v_h(t).
* :class:`GroundTruth`: a placeholder; the env rolls its human model forward and passes the future positions
  to :meth:`crowdgrid.envs.uncertainty.UncertaintyPipeline.observe` (``truth=``). For evaluation/ablation.
* ``"learned"``: :class:`crowdgrid.envs.learned_predictor.LearnedPredictor` (numpy inference of shipped
  weights; no torch at run time).

:func:`make_predictor` builds one by name.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

__all__ = [
    "HISTORY_LENGTH",
    "PREDICTOR_NAMES",
    "ConstantVelocity",
    "GroundTruth",
    "Predictor",
    "check_dt_horizon",
    "make_predictor",
]

HISTORY_LENGTH = 5
"""Observed positions per human fed to a predictor (t − 4 … t)."""

PREDICTOR_NAMES = ("cv", "learned", "truth", "none")


@runtime_checkable
class Predictor(Protocol):
    """A trajectory predictor: ``horizon`` future positions at steps of ``dt`` [s] from a 5-step history."""

    horizon: int
    dt: float

    def predict(self, hist: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """``hist`` (N, 5, 2) [m] world frame, ``mask`` (N, 5) bool → predictions (N, horizon, 2) [m]."""
        ...


def _check_history(hist: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    hist = np.asarray(hist, dtype=np.float64)
    mask = np.asarray(mask, dtype=bool)
    if hist.ndim < 2 or hist.shape[-2:] != (HISTORY_LENGTH, 2):
        raise ValueError(f"hist must have shape (..., {HISTORY_LENGTH}, 2), got {hist.shape}")
    if mask.shape != hist.shape[:-1]:
        raise ValueError(f"mask must have shape {hist.shape[:-1]}, got {mask.shape}")
    return hist, mask


def check_dt_horizon(dt: float, horizon: int) -> None:
    """``ValueError`` unless the time step ``dt`` > 0 [s] and the horizon ``horizon`` >= 1 [steps]."""
    if not dt > 0:
        raise ValueError(f"dt must be > 0 [s], got {dt}")
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1, got {horizon}")


class ConstantVelocity:
    """Constant-velocity extrapolation from the last observed step (CrowdNav++/GenSafeNav's CV baseline).

    Accepts any leading batch shape: ``hist`` (..., 5, 2), ``mask`` (..., 5) → (..., K, 2).
    """

    def __init__(self, dt: float = 0.25, horizon: int = 5) -> None:
        check_dt_horizon(dt, horizon)
        self.dt = float(dt)
        self.horizon = int(horizon)
        self._steps = np.arange(1, self.horizon + 1, dtype=np.float64)

    def predict(self, hist: np.ndarray, mask: np.ndarray) -> np.ndarray:
        hist, mask = _check_history(hist, mask)
        current = hist[..., -1, :]
        both = mask[..., -1] & mask[..., -2]
        displacement = np.where(both[..., None], current - hist[..., -2, :], 0.0)  # = v·Δt
        return current[..., None, :] + self._steps[:, None] * displacement[..., None, :]


class GroundTruth:
    """Marker predictor for ``predictor="truth"``: future positions come from the env's own rollout.

    The pipeline copies the ``truth`` argument of ``observe``; calling :meth:`predict` is an error.
    """

    def __init__(self, dt: float = 0.25, horizon: int = 5) -> None:
        self.dt = float(dt)
        self.horizon = int(horizon)

    def predict(self, hist: np.ndarray, mask: np.ndarray) -> np.ndarray:
        raise ValueError(
            "predictor='truth' needs the ground-truth rollout: pass truth=(B, N, K, 2) to "
            "UncertaintyPipeline.observe"
        )


def make_predictor(name: str, *, dt: float = 0.25, horizon: int = 5) -> Predictor | None:
    """Predictor by name: ``"cv"``, ``"learned"``, ``"truth"`` or ``"none"`` (returns None)."""
    if name == "cv":
        return ConstantVelocity(dt=dt, horizon=horizon)
    if name == "truth":
        return GroundTruth(dt=dt, horizon=horizon)
    if name == "learned":
        from crowdgrid.envs.learned_predictor import LearnedPredictor

        return LearnedPredictor(dt=dt, horizon=horizon)
    if name == "none":
        return None
    raise ValueError(f"predictor must be one of {PREDICTOR_NAMES}, got {name!r}")
