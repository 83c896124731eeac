"""Reading the crowd env's robot observation next to its :class:`~crowdgrid.agents.protocols.WorldView`.

The observation (``crowdgrid.envs.observation``) lists the visible humans sorted by distance, relative to the
robot, with the predictor's positions ``p̂_{h,k}`` and the conformal radii ``r_{h,k}`` but without human
ids or radii; the world view has ids (slots), radii and velocities but no predictions. Planners that need
both (MPC with the DtACI radii, LB-SGD with ``use_conformal=True``) match observation rows to world slots by
the current relative position (float32 in the observation, hence a tolerance).
"""

from __future__ import annotations

import numpy as np

from crowdgrid.agents.protocols import WorldView

__all__ = ["MATCH_TOLERANCE", "match_rows", "observed_predictions", "observed_radii"]

MATCH_TOLERANCE = 1e-3
"""Largest distance [m] between an observation row's position and a world human's to call them the same."""


def _rows(observation: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(R, 2) current relative positions, (R, K, 2) relative predictions, (R, K) radii of the filled rows."""
    edges = np.asarray(observation["spatial_edges"], dtype=np.float64)
    edges = edges.reshape(edges.shape[-2], edges.shape[-1])
    mask = np.asarray(observation["visible_masks"], dtype=np.float64).reshape(-1) > 0.5
    scores = np.asarray(observation["conformity_scores"], dtype=np.float64)
    scores = scores.reshape(edges.shape[0], -1)
    k = edges.shape[1] // 2 - 1
    edges, scores = edges[mask], scores[mask]
    return edges[:, :2], edges[:, 2:].reshape(-1, k, 2), scores[:, :k]


def match_rows(observation: dict[str, np.ndarray], world: WorldView, idx: np.ndarray) -> np.ndarray:
    """Observation row of each world slot in ``idx`` (−1 where the human is not in the observation)."""
    current, _, _ = _rows(observation)
    rel = np.asarray(world.human_position, dtype=np.float64).reshape(-1, 2)[np.asarray(idx, dtype=np.int64)]
    rel = rel - np.asarray(world.robot_position, dtype=np.float64)
    if current.shape[0] == 0 or rel.shape[0] == 0:
        return np.full(rel.shape[0], -1, dtype=np.int64)
    d = np.linalg.norm(rel[:, None, :] - current[None, :, :], axis=-1)
    best = np.argmin(d, axis=1)
    return np.where(d[np.arange(rel.shape[0]), best] <= MATCH_TOLERANCE, best, -1).astype(np.int64)


def observed_radii(observation: dict[str, np.ndarray], world: WorldView, idx: np.ndarray) -> np.ndarray:
    """(len(idx), K) conformal radii r_{h,k} [m] of world slots ``idx`` (0 if not in the observation)."""
    _, _, radii = _rows(observation)
    rows = match_rows(observation, world, idx)
    out = np.zeros((rows.shape[0], radii.shape[1]))
    out[rows >= 0] = radii[rows[rows >= 0]]
    return out


def observed_predictions(
    observation: dict[str, np.ndarray], world: WorldView, idx: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(len(idx), K, 2) world-frame predictions [m] and (len(idx),) bool: found in the observation.

    A human not in the observation gets the constant-velocity extrapolation of its world-view velocity.
    """
    _, predictions, _ = _rows(observation)
    rows = match_rows(observation, world, idx)
    idx = np.asarray(idx, dtype=np.int64)
    k = predictions.shape[1]
    hp = np.asarray(world.human_position, dtype=np.float64).reshape(-1, 2)[idx]
    hv = np.asarray(world.human_velocity, dtype=np.float64).reshape(-1, 2)[idx]
    steps = float(world.dt) * np.arange(1, k + 1)
    out = hp[:, None, :] + steps[None, :, None] * hv[:, None, :]
    found = rows >= 0
    out[found] = predictions[rows[found]] + np.asarray(world.robot_position, dtype=np.float64)
    return out, found
