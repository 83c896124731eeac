"""Learner connectors of crowdgrid's PPO stack: per-step costs, cost GAE, truncations as terminal.

* :class:`CostGAE` (inserted after RLlib's ``GeneralAdvantageEstimation`` by
  :class:`crowdgrid.policies.ppo_lag_learner.PPOLagLearner`): per-step costs from ``infos["cost"]`` (the
  cost of action *t* is in ``infos[t + 1]``; the phantom bootstrap row of ``AddOneTsToEpisodesAndTruncate``
  gets 0, :func:`row_costs`), cost values under ``no_grad``, then
  δᶜ_t = c_t + γ(1 − term_t)V_c(s_{t+1}) − V_c(s_t), Aᶜ_t = δᶜ_t + γλ(1 − done_t)Aᶜ_{t+1}, R_c = Aᶜ + V_c.
  Cost advantages are only centred (OmniSafe); ``standardize=True`` standardises them (seed). Columns
  :data:`COST_ADVANTAGES` and :data:`COST_VALUE_TARGETS`.
* :class:`TruncationsAsTerminal` (installed by :func:`install_truncations_as_terminal` from the learner
  setting ``truncation_as_terminal``): env-truncated episodes become terminated ones for both the reward and
  the cost GAE (the one truncation-as-terminal mechanism of the stack).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from ray.rllib.connectors.common.numpy_to_tensor import NumpyToTensor
from ray.rllib.connectors.connector_v2 import ConnectorV2
from ray.rllib.connectors.learner import AddOneTsToEpisodesAndTruncate
from ray.rllib.core.columns import Columns
from ray.rllib.utils.numpy import convert_to_numpy
from ray.rllib.utils.postprocessing.value_predictions import compute_value_targets
from ray.rllib.utils.postprocessing.zero_padding import split_and_zero_pad_n_episodes, unpad_data_if_necessary

__all__ = [
    "COST_ADVANTAGES",
    "COST_VALUE_TARGETS",
    "CostGAE",
    "TruncationsAsTerminal",
    "install_truncations_as_terminal",
    "row_costs",
]

COST_ADVANTAGES = "cost_advantages"
COST_VALUE_TARGETS = "cost_value_targets"


def row_costs(infos: list[dict[str, Any]], length: int, cost_key: str = "cost") -> np.ndarray:
    """Per-row costs of an episode chunk of ``length`` rows after ``AddOneTsToEpisodesAndTruncate``.

    ``infos`` has ``length + 1`` entries (entry 0 is the reset/previous-chunk info); the cost of action *t*
    is in ``infos[t + 1]``, and the last (phantom bootstrap) row gets 0.
    """
    if len(infos) != length + 1:
        raise ValueError(f"expected {length + 1} infos for a chunk of {length} rows, got {len(infos)}")
    costs = [float((i or {}).get(cost_key, 0.0)) for i in infos[1:length]] + [0.0]
    return np.asarray(costs, dtype=np.float32)


class TruncationsAsTerminal(ConnectorV2):
    """Learner connector (put it first): env-truncated episodes become terminated ones, so neither the reward
    GAE nor :class:`CostGAE` bootstraps at a time-out — the seed's (CrowdNav++/GenSafeNav) treatment, where a
    robot that runs out the clock loses the value it was still expecting. Chunks cut at a fragment boundary
    are not done and stay bootstrapped. Installed by :func:`install_truncations_as_terminal` (learner setting
    ``truncation_as_terminal``, from ``Preset.truncation_as_terminal``)."""

    def __call__(self, *, rl_module, batch, episodes, shared_data=None, **kwargs):
        for e in self.single_agent_episode_iterator(episodes, agents_that_stepped_only=False):
            if e.is_truncated and not e.is_terminated:
                e.is_terminated = True
                e.is_truncated = False
        return batch


def install_truncations_as_terminal(learner: Any) -> None:
    """Put :class:`TruncationsAsTerminal` before ``AddOneTsToEpisodesAndTruncate`` in ``learner``'s pipeline
    when its ``learner_config_dict["truncation_as_terminal"]`` is set (after that connector every cut chunk
    looks truncated)."""
    if not (learner.config.learner_config_dict or {}).get("truncation_as_terminal"):
        return
    if learner._learner_connector is None or not learner.config.add_default_connectors_to_learner_pipeline:
        raise ValueError("truncation_as_terminal needs RLlib's default learner connectors")
    learner._learner_connector.insert_before(AddOneTsToEpisodesAndTruncate, TruncationsAsTerminal())


class CostGAE(ConnectorV2):
    """Learner connector: cost GAE from ``infos[cost_key]``, after ``GeneralAdvantageEstimation``."""

    def __init__(
        self,
        input_observation_space=None,
        input_action_space=None,
        *,
        gamma: float,
        lambda_: float,
        cost_key: str = "cost",
        standardize: bool = False,
    ) -> None:
        super().__init__(input_observation_space, input_action_space)
        self.gamma = float(gamma)
        self.lambda_ = float(lambda_)
        self.cost_key = cost_key
        self.standardize = bool(standardize)
        self._to_tensor: NumpyToTensor | None = None

    def __call__(self, *, rl_module, episodes, batch, shared_data=None, **kwargs):
        sa_episodes = list(self.single_agent_episode_iterator(episodes, agents_that_stepped_only=False))
        results: dict[str, dict[str, np.ndarray]] = {}
        device = None
        for module_id in list(batch.keys()):
            module = rl_module[module_id]
            inner = module.unwrapped() if hasattr(module, "unwrapped") else module
            if not hasattr(inner, "compute_cost_values"):
                continue
            mod_batch = batch[module_id]
            with torch.no_grad():
                cost_values = inner.compute_cost_values(mod_batch)
            device = cost_values.device
            cost_values = convert_to_numpy(cost_values)
            eps = [e for e in sa_episodes if e.module_id in (None, module_id)]
            lens = [len(e) for e in eps]
            cost_values = unpad_data_if_necessary(lens, cost_values)
            if cost_values.shape[0] != sum(lens):
                raise RuntimeError(
                    f"CostGAE: {cost_values.shape[0]} cost values for episodes of total length {sum(lens)}"
                )
            costs = np.concatenate([row_costs(e.get_infos(), len(e), self.cost_key) for e in eps])
            terminateds = unpad_data_if_necessary(lens, convert_to_numpy(mod_batch[Columns.TERMINATEDS]))
            truncateds = unpad_data_if_necessary(lens, convert_to_numpy(mod_batch[Columns.TRUNCATEDS]))
            terminateds = np.asarray(terminateds, dtype=np.float32)
            truncateds = np.asarray(truncateds, dtype=np.float32)
            targets = compute_value_targets(
                values=cost_values,
                rewards=costs,
                terminateds=terminateds,
                truncateds=truncateds,
                gamma=self.gamma,
                lambda_=self.lambda_,
            )
            advantages = targets - cost_values
            advantages = advantages - advantages.mean()
            if self.standardize:
                advantages = advantages / max(1e-4, float(advantages.std()))
            if inner.is_stateful():
                seq = inner.model_config["max_seq_len"]
                advantages = np.stack(split_and_zero_pad_n_episodes(advantages, lens, seq), axis=0)
                targets = np.stack(split_and_zero_pad_n_episodes(targets, lens, seq), axis=0)
            results[module_id] = {
                COST_ADVANTAGES: advantages.astype(np.float32),
                COST_VALUE_TARGETS: np.asarray(targets, dtype=np.float32),
            }
        if results:
            if self._to_tensor is None:
                self._to_tensor = NumpyToTensor(as_learner_connector=True, device=device)
            tensors = self._to_tensor(rl_module=rl_module, batch=results, episodes=episodes)
            for module_id, cols in tensors.items():
                batch[module_id].update(cols)
        return batch
