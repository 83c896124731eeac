"""The PPO-Lagrangian torch learner: cost critic, cost GAE and the Lagrange multiplier λ.

Advantages Â = (Ã_r − λ·Ã_c)/(1 + λ) with λ detached, PPO's clipped loss, plus
``cvf_coeff · masked_mean((V_c − R_c)²)``; logs ``cvf_loss`` and ``lagrange_multiplier``. λ lives in the
learner state (``get_state()["lagrange"]``, so it survives checkpoints) and is updated in
``before_gradient_based_update`` from J_c, the mean episode cost over the last ``cost_window`` finished
episodes (see :mod:`crowdgrid.policies.ppo_lag` for the update rules and
:mod:`crowdgrid.policies.lagrange` for λ itself).
"""

from __future__ import annotations

from typing import Any

import torch
from ray.rllib.algorithms.ppo.torch.ppo_torch_learner import PPOTorchLearner
from ray.rllib.connectors.learner import GeneralAdvantageEstimation
from ray.rllib.core import ALL_MODULES
from ray.rllib.core.columns import Columns
from ray.rllib.evaluation.postprocessing import Postprocessing

from crowdgrid.policies.cost_connectors import (
    COST_ADVANTAGES,
    COST_VALUE_TARGETS,
    CostGAE,
    install_truncations_as_terminal,
)
from crowdgrid.policies.fast_learner import FusedGradientsMixin, adam
from crowdgrid.policies.lagrange import EpisodeCostWindow, LagrangeMultiplier, lagrange_settings
from crowdgrid.policies.ppo_loss import SeedValueClipMixin, install_old_values

__all__ = ["EPISODE_COST", "FINISHED_EPISODE_COSTS", "PPOLagLearner"]

EPISODE_COST = "episode_cost"
"""``timesteps`` key of a learner update: J_c computed by the caller (used when
:data:`FINISHED_EPISODE_COSTS` is absent)."""
FINISHED_EPISODE_COSTS = "finished_episode_costs"
"""``timesteps`` key of a learner update: the costs of the episodes that ended in the batch (oldest first)."""


def half_lr(lr: float | list[list[float]]) -> float | list[list[float]]:
    """The cost critic's default learning rate: half the policy's (seed), point by point for a schedule."""
    if isinstance(lr, (list, tuple)):
        return [[int(step), 0.5 * float(value)] for step, value in lr]
    return 0.5 * float(lr)


class PPOLagLearner(FusedGradientsMixin, SeedValueClipMixin, PPOTorchLearner):
    """PPO torch learner with a cost critic, cost GAE and the Lagrange multiplier (see module docstring)."""

    def build(self) -> None:
        self.lagrange_settings = lagrange_settings(self.config.learner_config_dict)
        self.lagrange = LagrangeMultiplier(self.lagrange_settings)
        self.cost_window = EpisodeCostWindow(self.lagrange_settings["cost_window"])
        super().build()
        if self._learner_connector is not None and self.config.add_default_connectors_to_learner_pipeline:
            self._learner_connector.insert_after(
                GeneralAdvantageEstimation,
                CostGAE(
                    gamma=self.config.gamma,
                    lambda_=self.config.lambda_,
                    cost_key=self.lagrange_settings["cost_key"],
                    standardize=self.lagrange_settings["standardize_cost_adv"],
                ),
            )
        install_truncations_as_terminal(self)
        install_old_values(self)

    def configure_optimizers_for_module(self, module_id, config=None) -> None:
        module = self._module[module_id]
        inner = module.unwrapped() if hasattr(module, "unwrapped") else module
        if not hasattr(inner, "cost_critic_parameters") or not any(True for _ in inner.parameters()):
            return super().configure_optimizers_for_module(module_id, config)
        cost_ids = {id(p) for p in inner.cost_critic_parameters()}
        params = self.get_parameters(module)
        main = [p for p in params if id(p) not in cost_ids]
        cost = [p for p in params if id(p) in cost_ids]
        eps = self.lagrange_settings["adam_eps"]
        self.register_optimizer(
            module_id=module_id, optimizer=adam(main, eps), params=main, lr_or_lr_schedule=config.lr
        )
        cost_lr = self.lagrange_settings["cost_lr"]
        self.register_optimizer(
            module_id=module_id,
            optimizer_name="cost_critic",
            optimizer=adam(cost, eps),
            params=cost,
            lr_or_lr_schedule=half_lr(config.lr) if cost_lr is None else float(cost_lr),
        )

    def before_gradient_based_update(self, *, timesteps: dict[str, Any]) -> None:
        super().before_gradient_based_update(timesteps=timesteps)
        if FINISHED_EPISODE_COSTS in timesteps:  # PPOLag: J_c over the last cost_window episodes
            self.cost_window.extend(timesteps[FINISHED_EPISODE_COSTS])
            jc = self.cost_window.mean()
        else:  # a caller that computes J_c itself
            jc = timesteps.get(EPISODE_COST)
        lam = self.lagrange.update(jc)
        self.metrics.log_value((ALL_MODULES, "lagrange_multiplier"), lam, window=1)
        if jc is not None:
            self.metrics.log_value((ALL_MODULES, "cost_window_mean"), float(jc), window=1)

    def compute_loss_for_module(self, *, module_id, config, batch, fwd_out):
        if COST_ADVANTAGES not in batch:
            return super().compute_loss_for_module(
                module_id=module_id, config=config, batch=batch, fwd_out=fwd_out
            )
        lam = float(self.lagrange.value)
        batch = dict(batch)
        batch[Postprocessing.ADVANTAGES] = (
            batch[Postprocessing.ADVANTAGES] - lam * batch[COST_ADVANTAGES]
        ) / (1.0 + lam)
        total = super().compute_loss_for_module(
            module_id=module_id, config=config, batch=batch, fwd_out=fwd_out
        )
        module = self.module[module_id].unwrapped()
        cost_values = module.compute_cost_values(batch, embeddings=fwd_out.get(Columns.EMBEDDINGS))
        sq = torch.pow(cost_values - batch[COST_VALUE_TARGETS], 2.0)
        if Columns.LOSS_MASK in batch:
            mask = batch[Columns.LOSS_MASK]
            cvf_loss = torch.sum(sq[mask]) / torch.clamp(torch.sum(mask), min=1)
        else:
            cvf_loss = torch.mean(sq)
        total = total + float(self.lagrange_settings["cvf_coeff"]) * cvf_loss
        self.metrics.log_value((module_id, "cvf_loss"), cvf_loss, window=1)
        self.metrics.log_value((module_id, "lagrange_multiplier"), lam, window=1)
        return total

    def get_state(self, components=None, *, not_components=None, **kwargs):
        state = super().get_state(components, not_components=not_components, **kwargs)
        state["lagrange"] = self.lagrange.get_state()
        state["cost_window"] = self.cost_window.get_state()
        return state

    def set_state(self, state) -> None:
        super().set_state(state)
        if "lagrange" in state:
            self.lagrange.set_state(state["lagrange"])
        if "cost_window" in state:
            self.cost_window.set_state(state["cost_window"])
