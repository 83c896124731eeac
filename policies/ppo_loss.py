"""PPO's loss with the seed's clipped value loss, for both crowdgrid learners.

RLlib's PPO value term is ``vf_loss_coeff · mean(min((V − R)², vf_clip_param))``: it clips the *squared
error*, so once the critic is far off its gradient vanishes. The crowd seed (GenSafeNav,
``rl/ppo/ppo_lag.py``, as CrowdNav++ and the PPO code it descends from) clips the *change of the value*
instead, relative to the value at sampling time V_old, with the policy's clip ε:

    L_V = max((V − R)², (V_old + clip(V − V_old, −ε_v, ε_v) − R)²)

and the total loss ``−surrogate + vf_loss_coeff · L_V − entropy_coeff · H (+ KL)``, every term a (masked)
mean over the minibatch. The seed's ``0.5 · value_loss_coef · …`` with ``value_loss_coef=0.5`` is
``vf_loss_coeff=0.25`` here. Within each update the clip binds after a few SGD steps, so the value gradient
stops swamping the policy gradient in the shared trunk (measured: the policy's share of the trunk update
rises from ≈ 0.1 % to a few tens of %).

Enabled by the learner setting ``value_clip`` (ε_v; ``Preset.value_clip``, ``None``: RLlib's loss as is).
:class:`AddOldValues` stores V_old (column :data:`OLD_VALUES`) right after RLlib's GAE connector, in the same
padded layout as the value targets.
"""

from __future__ import annotations

from typing import Any

import torch
from ray.rllib.algorithms.ppo.ppo import (
    LEARNER_RESULTS_KL_KEY,
    LEARNER_RESULTS_VF_EXPLAINED_VAR_KEY,
    LEARNER_RESULTS_VF_LOSS_UNCLIPPED_KEY,
)
from ray.rllib.connectors.connector_v2 import ConnectorV2
from ray.rllib.connectors.learner import GeneralAdvantageEstimation
from ray.rllib.core.columns import Columns
from ray.rllib.core.learner.learner import ENTROPY_KEY, POLICY_LOSS_KEY, VF_LOSS_KEY
from ray.rllib.core.rl_module.apis.value_function_api import ValueFunctionAPI
from ray.rllib.evaluation.postprocessing import Postprocessing
from ray.rllib.utils.torch_utils import explained_variance

__all__ = ["OLD_VALUES", "AddOldValues", "SeedValueClipMixin", "clipped_value_loss", "install_old_values"]

OLD_VALUES = "old_value_preds"
"""Batch column: V(s_t) under the weights that sampled the batch."""


def clipped_value_loss(
    values: torch.Tensor, old_values: torch.Tensor, targets: torch.Tensor, clip: float
) -> torch.Tensor:
    """Per-sample max((V − R)², (V_old + clip(V − V_old, ±clip) − R)²) (see the module docstring)."""
    clipped = old_values + torch.clamp(values - old_values, -clip, clip)
    return torch.maximum((values - targets) ** 2, (clipped - targets) ** 2)


class AddOldValues(ConnectorV2):
    """Learner connector after ``GeneralAdvantageEstimation``: column :data:`OLD_VALUES` = V(s_t) of every
    module with ``ValueFunctionAPI`` (no gradient; same shape as ``VALUE_TARGETS``)."""

    def __call__(self, *, rl_module, batch, episodes, **kwargs):
        for module_id in list(batch.keys()):
            module = rl_module[module_id]
            if (
                not isinstance(module, ValueFunctionAPI)
                or Postprocessing.VALUE_TARGETS not in batch[module_id]
            ):
                continue
            with torch.no_grad():
                values = module.compute_values(batch[module_id])
            batch[module_id][OLD_VALUES] = values.detach()
        return batch


def install_old_values(learner: Any) -> None:
    """Insert :class:`AddOldValues` after GAE when the learner setting ``value_clip`` is set."""
    if (learner.config.learner_config_dict or {}).get("value_clip") is None:
        return
    if learner._learner_connector is None or not learner.config.add_default_connectors_to_learner_pipeline:
        raise ValueError("value_clip needs RLlib's default learner connectors")
    learner._learner_connector.insert_after(GeneralAdvantageEstimation, AddOldValues())


class SeedValueClipMixin:
    """Put before ``PPOTorchLearner`` in the bases: with ``value_clip`` set, the PPO loss of the module
    docstring (same logged keys as RLlib's); otherwise RLlib's loss."""

    def compute_loss_for_module(self, *, module_id, config, batch, fwd_out):
        clip = (self.config.learner_config_dict or {}).get("value_clip")
        if clip is None or OLD_VALUES not in batch or not config.use_critic:
            return super().compute_loss_for_module(
                module_id=module_id, config=config, batch=batch, fwd_out=fwd_out
            )
        module = self.module[module_id].unwrapped()
        if Columns.LOSS_MASK in batch:
            mask = batch[Columns.LOSS_MASK]
            num_valid = torch.sum(mask)

            def mean(x: torch.Tensor) -> torch.Tensor:
                return torch.sum(x[mask]) / num_valid

        else:
            mean = torch.mean
        dist = module.get_train_action_dist_cls().from_logits(fwd_out[Columns.ACTION_DIST_INPUTS])
        ratio = torch.exp(dist.logp(batch[Columns.ACTIONS]) - batch[Columns.ACTION_LOGP])
        adv = batch[Postprocessing.ADVANTAGES]
        surrogate = torch.min(
            adv * ratio, adv * torch.clamp(ratio, 1 - config.clip_param, 1 + config.clip_param)
        )
        entropy = dist.entropy()
        values = module.compute_values(batch, embeddings=fwd_out.get(Columns.EMBEDDINGS))
        targets = batch[Postprocessing.VALUE_TARGETS]
        vf_loss = clipped_value_loss(values, batch[OLD_VALUES], targets, float(clip))
        entropy_coeff = self.entropy_coeff_schedulers_per_module[module_id].get_current_value()
        total = mean(-surrogate + config.vf_loss_coeff * vf_loss - entropy_coeff * entropy)
        if config.use_kl_loss:
            prev = module.get_exploration_action_dist_cls().from_logits(batch[Columns.ACTION_DIST_INPUTS])
            kl = mean(prev.kl(dist))
            total = total + self.curr_kl_coeffs_per_module[module_id] * kl
        else:
            kl = torch.tensor(0.0, device=ratio.device)
        self.metrics.log_dict(
            {
                POLICY_LOSS_KEY: -mean(surrogate),
                VF_LOSS_KEY: mean(vf_loss),
                LEARNER_RESULTS_VF_LOSS_UNCLIPPED_KEY: mean((values - targets) ** 2),
                LEARNER_RESULTS_VF_EXPLAINED_VAR_KEY: explained_variance(targets, values),
                ENTROPY_KEY: mean(entropy),
                LEARNER_RESULTS_KL_KEY: kl,
            },
            key=module_id,
            window=1,
        )
        return total
