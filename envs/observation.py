"""Robot observation of the crowd env: CrowdNav++ keys, flat layout, spaces.

Dict observation (float32 ``Box`` leaves; N_o = ``max_observed_humans`` = 20, K = ``predict_steps`` = 5, or 0
with ``predictor="none"``):

=====================  =============  =========================================================  =========
key                    shape          content (world frame, metres, m/s)                         padding
=====================  =============  =========================================================  =========
``robot_node``         (1, 7)         [p_x, p_y, r_r, g_x, g_y, v_pref, θ = π/2]                  —
``temporal_edges``     (1, 2)         robot velocity [v_x, v_y] (bounds ±v_pref)                  —
``spatial_edges``      (N_o, 2(K+1))  per visible human: p_h − p_r, then p̂_{h,k} − p_r, k=1..K;    15.0
                                      rows sorted by ascending centre distance, ties by slot
``conformity_scores``  (N_o, K)       conformal radius r_{h,k} ∈ [0, 1] m, row-aligned            0.0
``visible_masks``      (N_o,)         1.0 for filled rows                                         0.0
``detected_human_num`` (1,)           number of visible humans (≤ N_o)                            —
=====================  =============  =========================================================  =========

The flat form (``obs_mode="flat"``) concatenates the keys in exactly this order, each row-major:
10 + N_o (3K + 3) = 370 values. It is not Gymnasium's alphabetical Dict flattening; use
:func:`flatten_obs` / :func:`unflatten_obs`. A visible human whose prediction is invalid (the pipeline has
none yet) repeats its current relative position in the prediction slots with radius 0.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from gymnasium import spaces
from numba import njit

from crowdgrid.envs.config import CrowdConfig
from crowdgrid.envs.state import CrowdState

__all__ = [
    "OBS_KEYS",
    "dict_space",
    "fill_observation",
    "flat_observation",
    "flat_space",
    "flatten_obs",
    "obs_shapes",
    "unflatten_obs",
]

OBS_KEYS: tuple[str, ...] = (
    "robot_node",
    "temporal_edges",
    "spatial_edges",
    "conformity_scores",
    "visible_masks",
    "detected_human_num",
)
"""Keys of the Dict observation, in flat-layout order."""


def obs_shapes(config: CrowdConfig) -> dict[str, tuple[int, ...]]:
    """Shapes of the Dict observation's leaves (without a batch axis)."""
    return {key: shape for key, _, _, shape in _layout(config.max_observed_humans, config.obs_steps)}


def _bounds(config: CrowdConfig) -> dict[str, tuple[float, float]]:
    v = float(config.robot_v_pref)
    return {
        "robot_node": (-np.inf, np.inf),
        "temporal_edges": (-v, v),
        "spatial_edges": (-np.inf, np.inf),
        "conformity_scores": (0.0, 1.0),
        "visible_masks": (0.0, 1.0),
        "detected_human_num": (0.0, float(config.max_observed_humans)),
    }


def dict_space(config: CrowdConfig) -> spaces.Dict:
    """The Dict observation space (float32 Boxes; key order as :data:`OBS_KEYS`)."""
    shapes, bounds = obs_shapes(config), _bounds(config)
    return spaces.Dict(
        {key: spaces.Box(bounds[key][0], bounds[key][1], shapes[key], np.float32) for key in OBS_KEYS}
    )


def flat_space(config: CrowdConfig) -> spaces.Box:
    """The flat observation space: Box of shape (10 + N_o(3K + 3),) with the per-key bounds concatenated."""
    shapes, bounds = obs_shapes(config), _bounds(config)
    low = np.concatenate([np.full(math.prod(shapes[k]), bounds[k][0], np.float32) for k in OBS_KEYS])
    high = np.concatenate([np.full(math.prod(shapes[k]), bounds[k][1], np.float32) for k in OBS_KEYS])
    return spaces.Box(low, high, dtype=np.float32)


def flatten_obs(obs: dict[str, np.ndarray], config: CrowdConfig | None = None) -> np.ndarray:
    """Dict observation (leaves optionally with leading batch axes) → flat float32 vector(s), keys in the
    layout's order."""
    if config is not None:
        missing = [k for k in OBS_KEYS if k not in obs]
        if missing:
            raise ValueError(f"observation lacks keys {missing}")
    node = np.asarray(obs["robot_node"])
    lead = node.shape[:-2]
    parts = [np.asarray(obs[k], np.float32).reshape(lead + (-1,)) for k in OBS_KEYS]
    return np.concatenate(parts, axis=-1)


@lru_cache(maxsize=64)
def _layout(n_obs: int, k: int) -> tuple[tuple[str, int, int, tuple[int, ...]], ...]:
    """(key, start, stop, shape) of each Dict leaf in the flat vector."""
    shapes = {
        "robot_node": (1, 7),
        "temporal_edges": (1, 2),
        "spatial_edges": (n_obs, 2 * (k + 1)),
        "conformity_scores": (n_obs, k),
        "visible_masks": (n_obs,),
        "detected_human_num": (1,),
    }
    out, i = [], 0
    for key in OBS_KEYS:
        n = math.prod(shapes[key])
        out.append((key, i, i + n, shapes[key]))
        i += n
    return tuple(out)


def unflatten_obs(flat: np.ndarray, config: CrowdConfig | None = None) -> dict[str, np.ndarray]:
    """Flat vector(s) (..., 10 + N_o(3K + 3)) → Dict observation (views into ``flat``)."""
    n_obs, k = (20, 5) if config is None else (config.max_observed_humans, config.obs_steps)
    flat = np.asarray(flat)
    size = 10 + n_obs * (3 * k + 3)
    if flat.shape[-1] != size:
        raise ValueError(f"flat observation must have {size} values, got {flat.shape[-1]}")
    if flat.ndim == 1:
        return {key: flat[a:b].reshape(shape) for key, a, b, shape in _layout(n_obs, k)}
    lead = flat.shape[:-1]
    return {key: flat[..., a:b].reshape(lead + shape) for key, a, b, shape in _layout(n_obs, k)}


@njit(cache=True)
def fill_observation(
    position, velocity, goal, radius, v_pref, visible, predictions, valid, conf, n_obs, pad, out
):  # pragma: no cover
    """Write the flat observation rows (B, 10 + N_o(3K + 3)) in the dict keys' order (module docstring)."""
    B, A = radius.shape
    N = A - 1
    K = conf.shape[2]
    w = 2 * (K + 1)
    o_se = 9
    o_cs = o_se + n_obs * w
    o_vm = o_cs + n_obs * K
    o_dn = o_vm + n_obs
    dist = np.empty(N)
    order = np.empty(N, np.int64)
    for b in range(B):
        rx = position[b, N, 0]
        ry = position[b, N, 1]
        out[b, 0] = rx
        out[b, 1] = ry
        out[b, 2] = radius[b, N]
        out[b, 3] = goal[b, N, 0]
        out[b, 4] = goal[b, N, 1]
        out[b, 5] = v_pref[b, N]
        out[b, 6] = math.pi / 2.0
        out[b, 7] = velocity[b, N, 0]
        out[b, 8] = velocity[b, N, 1]
        m = 0
        for h in range(N):
            if visible[b, h]:
                dx = position[b, h, 0] - rx
                dy = position[b, h, 1] - ry
                d = math.sqrt(dx * dx + dy * dy)
                # insertion sort by (distance, slot): stable, slots arrive in ascending order
                j = m
                while j > 0 and dist[j - 1] > d:
                    dist[j] = dist[j - 1]
                    order[j] = order[j - 1]
                    j -= 1
                dist[j] = d
                order[j] = h
                m += 1
        rows = min(m, n_obs)
        for r in range(n_obs):
            base = o_se + r * w
            if r < rows:
                h = order[r]
                px = position[b, h, 0]
                py = position[b, h, 1]
                out[b, base] = px - rx
                out[b, base + 1] = py - ry
                for k in range(K):
                    if valid[b, h]:
                        out[b, base + 2 + 2 * k] = predictions[b, h, k, 0] - rx
                        out[b, base + 3 + 2 * k] = predictions[b, h, k, 1] - ry
                        out[b, o_cs + r * K + k] = conf[b, h, k]
                    else:
                        out[b, base + 2 + 2 * k] = px - rx
                        out[b, base + 3 + 2 * k] = py - ry
                        out[b, o_cs + r * K + k] = 0.0
                out[b, o_vm + r] = 1.0
            else:
                for c in range(w):
                    out[b, base + c] = pad
                for k in range(K):
                    out[b, o_cs + r * K + k] = 0.0
                out[b, o_vm + r] = 0.0
        out[b, o_dn] = rows


def flat_observation(state: CrowdState) -> np.ndarray:
    """(B, 10 + N_o(3K + 3)) float32 flat observations of the current state (layout: observation.py).

    The kernel computes in float64 and stores float32 (round to nearest, as ``astype(np.float32)``).
    """
    cfg = state.config
    out = np.empty((state.num_envs, cfg.flat_size), np.float32)
    fill_observation(
        state.position,
        state.velocity,
        state.goal,
        state.radius,
        state.v_pref,
        state.visible,
        state.predictions,
        state.prediction_valid,
        state.conformal_radius,
        cfg.max_observed_humans,
        cfg.padding_value,
        out,
    )
    return out
