"""The one builder of the crowd env's infos, shared by the PettingZoo env and the vector env.

Per step (and at reset, with zeros): ``cost``, ``cost_current``, ``cost_predicted`` [cost units], ``event``
(one of :data:`crowdgrid.envs.sim.EVENTS`) and ``min_distance`` [m] (robot–human edge distance, 0 without
humans). On the step that ends an episode, ``episode`` holds the episode record:

| key | value |
|---|---|
| `outcome` | `"success"`, `"collision"` or `"timeout"` |
| `success`, `collision`, `timeout` | bool |
| `steps` | steps since reset |
| `time` | simulated time [s] (`steps · dt`) |
| `path_length` | robot path length [m] |
| `return` | undiscounted return |
| `cost` | undiscounted episode cost |

The PettingZoo env puts these values (Python scalars) in ``infos["robot_0"]``; the vector env puts (B,)
arrays in its infos dict, with ``episode`` a dict of (B,) arrays and Gymnasium's ``_episode`` mask marking
the sub-envs whose episode ended (``gymnasium.wrappers.vector.DictInfoToList`` turns it into per-env
dicts).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from crowdgrid.envs.sim import EVENT_COLLISION, EVENT_SUCCESS, EVENTS, StepResult
from crowdgrid.envs.state import CrowdState

__all__ = ["EPISODE_KEYS", "STEP_KEYS", "episode_infos", "row", "step_infos", "zero_infos"]

STEP_KEYS = ("cost", "cost_current", "cost_predicted", "event", "min_distance")
EPISODE_KEYS = (
    "outcome",
    "success",
    "collision",
    "timeout",
    "steps",
    "time",
    "path_length",
    "return",
    "cost",
)
_EVENT_NAMES = np.array(EVENTS, dtype=object)


def zero_infos(num_envs: int) -> dict[str, np.ndarray]:
    """Reset infos of ``num_envs`` envs: the per-step keys with zero values (event ``"none"``)."""
    z = np.zeros(num_envs)
    return {
        "cost": z,
        "cost_current": z.copy(),
        "cost_predicted": z.copy(),
        "event": np.full(num_envs, "none", dtype=object),
        "min_distance": z.copy(),
    }


def step_infos(result: StepResult) -> dict[str, np.ndarray]:
    """Per-step infos (B,) of a :func:`crowdgrid.envs.sim.step` result."""
    d = result.min_distance
    return {
        "cost": result.cost,
        "cost_current": result.cost_current,
        "cost_predicted": result.cost_predicted,
        "event": _EVENT_NAMES[result.event],
        "min_distance": np.where(np.isfinite(d), d, 0.0),
    }


def episode_infos(state: CrowdState, result: StepResult) -> dict[str, np.ndarray]:
    """Episode records (B,) from the post-step state (meaningful where the episode just ended)."""
    event = result.event
    success = event == EVENT_SUCCESS
    collision = event == EVENT_COLLISION
    outcome = np.where(success, "success", np.where(collision, "collision", "timeout")).astype(object)
    return {
        "outcome": outcome,
        "success": success,
        "collision": collision,
        "timeout": ~(success | collision),
        "steps": state.step_count.copy(),
        "time": state.step_count * state.config.dt,
        "path_length": state.path_length.copy(),
        "return": state.episode_return.copy(),
        "cost": state.episode_cost.copy(),
    }


def row(infos: dict[str, Any], b: int) -> dict[str, Any]:
    """Env ``b``'s entry of batched infos as Python scalars (nested dicts included)."""
    out: dict[str, Any] = {}
    for key, value in infos.items():
        if isinstance(value, dict):
            out[key] = row(value, b)
        else:
            out[key] = value[b].item() if isinstance(value[b], np.generic) else value[b]
    return out
