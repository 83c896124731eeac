"""Action scores of a trained grid policy for the calibration layer (:mod:`crowdgrid.gridworld.calibration`).

:class:`ModuleScorer` turns the robot's RLModule (loaded alone from a checkpoint, as ``crowdgrid evaluate``
does) into ``scores(observation) -> (5,)``: the policy's action probabilities π(a | x), the softmax of
its masked logits, so masked actions score 0.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["ModuleScorer"]


class ModuleScorer:
    """π(a | x) of a checkpoint's robot module (see the module docstring)."""

    def __init__(self, module: Any) -> None:
        import torch

        self.module = module
        self._torch = torch

    @classmethod
    def from_checkpoint(cls, checkpoint: str | Path) -> ModuleScorer:
        from crowdgrid.policies.evaluate import ModulePolicy

        return cls(ModulePolicy.from_checkpoint(checkpoint).module)

    def scores(self, observation: dict) -> np.ndarray:
        from ray.rllib.core.columns import Columns

        from crowdgrid.policies.evaluate import _to_tensor

        torch = self._torch
        with torch.no_grad():
            out = self.module.forward_inference({Columns.OBS: _to_tensor(observation, time_dim=False)})
        logits = out[Columns.ACTION_DIST_INPUTS].reshape(-1)[:5].double()
        p = torch.softmax(logits, -1).numpy()
        p = np.where(np.asarray(observation["action_mask"]) > 0, p, 0.0)
        total = p.sum()
        return p / total if total > 0 else np.full(5, 0.2)
