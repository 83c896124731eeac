"""Safety cost: intrusion into the humans' current and predicted uncertainty areas (GenSafeNav eqs. 7–10).

For each visible human h:

* a circle at p_h of radius R_{h,0} = r_r + r_h + comfort (0.25 m);
* circles at p̂_{h,j}, j = 1..K′ (K′ = 2), of radius R_{h,j} = r_r + r_h + r_{h,j} (valid predictions only),
  with r_{h,j} the conformal radius.

d_t = max(0, max_{h,j}(R_{h,j} − ‖p_r − c_{h,j}‖)) [m] (a maximum, not a sum) and c_t = factor·dt·d_t
(10·0.25 = 2.5·d_t, dimensionless). ``binary=True`` gives c_t = 1{d_t > 0}. The components are the same
formula restricted to j = 0 (``cost_current``) and j ≥ 1 (``cost_predicted``); ``cost`` is their maximum.

The caller evaluates it on the state returned by the step (the terminal state at episode end), never on an
auto-reset state (the reference computed the terminal transition's cost on the auto-reset state).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["intrusion_cost", "intrusion_depth", "intrusion_kernel"]


@njit(cache=True)
def intrusion_kernel(robot_position, robot_radius, human_position, human_radius, visible, predictions, radius,
                     prediction_valid, comfort, out_current, out_predicted):  # fmt: skip
    """The one cost kernel: deepest intrusion [m] of each env's robot into the current comfort circles
    (``out_current``) and the predicted conformal circles (``out_predicted``), both (B,); unchecked inputs
    (:func:`intrusion_cost` validates and scales)."""
    B, N = visible.shape
    Kp = predictions.shape[2]
    for b in range(B):
        rx = robot_position[b, 0]
        ry = robot_position[b, 1]
        dc = 0.0
        dp = 0.0
        for h in range(N):
            if not visible[b, h]:
                continue
            base = robot_radius[b] + human_radius[b, h]
            dx = rx - human_position[b, h, 0]
            dy = ry - human_position[b, h, 1]
            depth = base + comfort - np.sqrt(dx * dx + dy * dy)
            if depth > dc:
                dc = depth
            if not prediction_valid[b, h]:
                continue
            for k in range(Kp):
                dx = rx - predictions[b, h, k, 0]
                dy = ry - predictions[b, h, k, 1]
                depth = base + radius[b, h, k] - np.sqrt(dx * dx + dy * dy)
                if depth > dp:
                    dp = depth
        out_current[b] = dc
        out_predicted[b] = dp


def _f64(x, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """C-contiguous float64 view/copy, broadcast to ``shape`` if given (no copy on the fast path)."""
    if not (isinstance(x, np.ndarray) and x.dtype == np.float64 and x.flags.c_contiguous):
        x = np.ascontiguousarray(x, dtype=np.float64)
    if shape is not None and x.shape != shape:
        x = np.ascontiguousarray(np.broadcast_to(x, shape))
    return x


def _bool(x, shape: tuple[int, ...]) -> np.ndarray:
    if not (isinstance(x, np.ndarray) and x.dtype == np.bool_ and x.flags.c_contiguous):
        x = np.ascontiguousarray(x, dtype=np.bool_)
    if x.shape != shape:
        x = np.ascontiguousarray(np.broadcast_to(x, shape))
    return x


def intrusion_depth(
    robot_position: np.ndarray,
    robot_radius: np.ndarray,
    human_position: np.ndarray,
    human_radius: np.ndarray,
    visible: np.ndarray,
    predictions: np.ndarray,
    radius: np.ndarray,
    prediction_valid: np.ndarray,
    *,
    comfort: float = 0.25,
) -> tuple[np.ndarray, np.ndarray]:
    """Intrusion depths [m] (B,) into the current-position circles and into the predicted circles."""
    robot_position = _f64(robot_position)
    if robot_position.ndim != 2 or robot_position.shape[1] != 2:
        raise ValueError(f"robot_position must have shape (B, 2), got {robot_position.shape}")
    B = robot_position.shape[0]
    human_position = _f64(human_position)
    if human_position.ndim != 3 or human_position.shape[0] != B or human_position.shape[2] != 2:
        raise ValueError(f"human_position must have shape (B={B}, N, 2), got {human_position.shape}")
    N = human_position.shape[1]
    predictions = _f64(predictions)
    if predictions.ndim != 4 or predictions.shape[:2] != (B, N) or predictions.shape[3] != 2:
        raise ValueError(f"predictions must have shape (B={B}, N={N}, K', 2), got {predictions.shape}")
    Kp = predictions.shape[2]
    robot_radius = _f64(robot_radius, (B,))
    human_radius = _f64(human_radius, (B, N))
    radius = _f64(radius, (B, N, Kp))
    visible = _bool(visible, (B, N))
    prediction_valid = _bool(prediction_valid, (B, N))
    if not comfort >= 0:
        raise ValueError(f"comfort must be >= 0 [m], got {comfort}")
    current = np.empty(B)
    predicted = np.empty(B)
    intrusion_kernel(robot_position, robot_radius, human_position, human_radius, visible, predictions, radius,
               prediction_valid, float(comfort), current, predicted)  # fmt: skip
    return current, predicted


def intrusion_cost(
    robot_position: np.ndarray,
    robot_radius: np.ndarray,
    human_position: np.ndarray,
    human_radius: np.ndarray,
    visible: np.ndarray,
    predictions: np.ndarray,
    radius: np.ndarray,
    prediction_valid: np.ndarray,
    *,
    comfort: float = 0.25,
    factor: float = 10.0,
    dt: float = 0.25,
    binary: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-env safety cost and its parts.

    Args:
        robot_position: (B, 2) [m]. robot_radius: (B,) [m]. human_position: (B, N, 2) [m].
        human_radius: (B, N) [m]. visible: (B, N) bool (absent/invisible humans contribute nothing).
        predictions: (B, N, K′, 2) [m], the first K′ = ``cost_predicted_steps`` predictions (K′ may be 0).
        radius: (B, N, K′) [m] conformal radii. prediction_valid: (B, N) bool.
        comfort: buffer around the current position [m]. factor: [(m·s)⁻¹]. dt: [s].
        binary: indicator cost 1{d > 0} instead of factor·dt·d.

    Returns:
        ``(cost, cost_current, cost_predicted)``, each (B,) float64; cost = max of the two parts.
    """
    if not factor >= 0:
        raise ValueError(f"factor must be >= 0, got {factor}")
    if not dt > 0:
        raise ValueError(f"dt must be > 0 [s], got {dt}")
    current, predicted = intrusion_depth(robot_position, robot_radius, human_position, human_radius, visible,
                                         predictions, radius, prediction_valid, comfort=comfort)  # fmt: skip
    if binary:
        cost_current = (current > 0).astype(np.float64)
        cost_predicted = (predicted > 0).astype(np.float64)
    else:
        cost_current = factor * dt * current
        cost_predicted = factor * dt * predicted
    return np.maximum(cost_current, cost_predicted), cost_current, cost_predicted
