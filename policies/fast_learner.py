"""Fused gradient post-processing for RLlib's torch learners (same updates, fewer small kernels).

RLlib 2.60's ``TorchLearner`` handles gradients one parameter tensor at a time: a norm per tensor for the
global-norm clip, a ``torch.isfinite(grad).all()`` per tensor before setting it and again before stepping
each optimizer, and single-tensor Adam. For the crowd module (~50 small tensors, two optimizers) that is
~300 tiny ops per SGD step, about 3 ms of a ~27 ms step on one CPU core. :class:`FusedGradientsMixin`
does the same work with PyTorch's multi-tensor (``foreach``) ops:

* global-norm clipping: one ``torch._foreach_norm`` and one ``torch._foreach_mul_`` (same formula as
  ``ray.rllib.utils.torch_utils.clip_gradients``, including its ``nan_to_num`` of the norms);
* ``apply_gradients``: one fused finiteness check; only when a gradient is not finite does it fall back to
  RLlib's per-tensor path (its warnings, ``nan_to_num`` and skip rules), and likewise whenever torch LR
  schedulers, grad scalers or ``torch_skip_nan_gradients`` are configured;
* :func:`adam` builds ``torch.optim.Adam(..., foreach=True)`` (the multi-tensor implementation of the same
  algorithm);
* ``_set_optimizer_lr`` stores the learning rate in the param groups as a Python float. RLlib's ``Scheduler``
  hands a 0-d tensor to the optimizer when an lr *schedule* is registered (``Learner.register_optimizer``),
  and multi-tensor Adam rejects a tensor lr unless ``capturable=True`` ("lr as a Tensor is not supported
  for capturable=False and foreach=True"); the value is the same, so single-tensor Adam's update is too.

Used by :class:`crowdgrid.policies.ppo_lag.PPOLagLearner` and :class:`FastPPOTorchLearner` (plain PPO).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import torch
from ray.rllib.algorithms.ppo.torch.ppo_torch_learner import PPOTorchLearner
from ray.rllib.utils.torch_utils import clip_gradients

from crowdgrid.policies.ppo_loss import SeedValueClipMixin, install_old_values

__all__ = ["FastPPOTorchLearner", "FusedGradientsMixin", "adam", "fused_clip_gradients"]

_BIG = 10e8  # RLlib's nan_to_num bound for norms


def adam(params: Iterable[torch.nn.Parameter], eps: float = 1e-8) -> torch.optim.Adam:
    """Multi-tensor Adam (``foreach=True``); RLlib sets the learning rate when registering it. ``eps`` is
    the learner setting ``adam_eps`` (torch's 1e-8 by default; the crowd seed uses 1e-5)."""
    return torch.optim.Adam(list(params), eps=float(eps), foreach=True)


def fused_clip_gradients(
    gradients_dict: dict[Any, torch.Tensor | None],
    *,
    grad_clip: float | None = None,
    grad_clip_by: str = "value",
) -> torch.Tensor | None:
    """``clip_gradients`` with the global-norm case on foreach ops (other modes: RLlib's function)."""
    if grad_clip is None or grad_clip_by != "global_norm":
        return clip_gradients(gradients_dict, grad_clip=grad_clip, grad_clip_by=grad_clip_by)
    grads = [g.detach() for g in gradients_dict.values() if g is not None]
    if not grads:
        return torch.tensor(0.0)
    norms = torch.stack(torch._foreach_norm(grads, 2.0)).nan_to_num(neginf=-_BIG, posinf=_BIG)
    total = torch.linalg.vector_norm(norms, 2.0).nan_to_num(neginf=-_BIG, posinf=_BIG)
    coeff = torch.clamp(grad_clip / torch.clamp(total + 1e-6, min=grad_clip), max=1.0)
    torch._foreach_mul_(grads, coeff)
    return total


class FusedGradientsMixin:
    """Put before an RLlib ``TorchLearner`` subclass in the bases (see the module docstring)."""

    def _get_clip_function(self):  # RLlib hook used by postprocess_gradients_for_module
        return fused_clip_gradients

    @staticmethod
    def _set_optimizer_lr(optimizer: torch.optim.Optimizer, lr: float | torch.Tensor) -> None:
        """RLlib hook (registration and every lr-schedule update): the lr as a float (module docstring)."""
        for group in optimizer.param_groups:
            group["lr"] = float(lr)

    def apply_gradients(self, gradients_dict: dict[Any, torch.Tensor]) -> None:
        general = (
            self._grad_scalers is not None
            or self._lr_scheduler_classes is not None
            or self.config.torch_skip_nan_gradients
        )
        grads = [g for g in gradients_dict.values() if g is not None]
        if general or len(grads) != len(gradients_dict):
            return super().apply_gradients(gradients_dict)
        if grads and not bool(torch.isfinite(torch.stack(torch._foreach_norm(grads, 2.0))).all()):
            return super().apply_gradients(gradients_dict)  # RLlib's warnings and nan_to_num
        for pid, grad in gradients_dict.items():
            self._params[pid].grad = grad
        for module_id, names in self._module_optimizers.items():
            for name in names:
                self.get_optimizer(module_id, name).step()
        return None


class FastPPOTorchLearner(FusedGradientsMixin, SeedValueClipMixin, PPOTorchLearner):
    """RLlib's PPO torch learner with fused gradient post-processing and multi-tensor Adam, plus the learner
    settings ``truncation_as_terminal`` (``cost_connectors.install_truncations_as_terminal``), ``value_clip``
    (:mod:`crowdgrid.policies.ppo_loss`) and ``adam_eps``."""

    def build(self) -> None:
        super().build()
        from crowdgrid.policies.cost_connectors import install_truncations_as_terminal

        install_truncations_as_terminal(self)
        install_old_values(self)

    def configure_optimizers_for_module(self, module_id, config=None) -> None:
        module = self._module[module_id]
        params = self.get_parameters(module)
        if not params:
            return super().configure_optimizers_for_module(module_id, config)
        self.register_optimizer(
            module_id=module_id,
            optimizer=adam(params, (config.learner_config_dict or {}).get("adam_eps", 1e-8)),
            params=params,
            lr_or_lr_schedule=config.lr,
        )
        return None
