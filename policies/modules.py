"""Masked RLModules for the construction-site grid world (new API stack, torch).

:class:`MaskedGridModule` reads the PettingZoo-style Dict observation ``{"observation": (H, W, L) one-hot
grid, "action_mask": (n,) int8}`` (PettingZoo's convention; key ``observation`` singular, never renamed),
encodes the grid with an MLP (default) or a small CNN, and masks the policy logits with ``-1e9`` where the
mask is 0, so a masked action has probability exactly 0 in float32 and is never sampled; ``_forward_train``
sees the stored mask, so PPO's likelihood ratio stays consistent. With an all-zero mask (no legal action)
the logits are left unmasked (uniform over the raw logits) instead of producing NaN.

It implements ``ValueFunctionAPI`` (reward critic) and ``compute_cost_values`` (cost critic for
PPO-Lagrangian, :mod:`crowdgrid.policies.ppo_lag`). Following the seed (GenSafeNav) the
cost critic is a separate network with no shared trunk;
:meth:`MaskedGridModule.cost_critic_parameters` lets the learner give it its own optimiser.

``model_config`` keys (all optional):

============== ====================== =========================================================
key            default                meaning
============== ====================== =========================================================
encoder        ``"mlp"``              ``"mlp"`` over the flattened grid or ``"cnn"`` (3×3 convs)
hidden         ``(256, 256)``         hidden sizes of every MLP trunk
conv_filters   ``(32, 64)``           CNN channels (3×3, stride 1, padding 1), then the MLP
activation     ``"tanh"``             ``"tanh"`` or ``"relu"``
vf_share_layers ``False``             reward critic on the actor trunk's embedding
============== ====================== =========================================================
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from ray.rllib.core.columns import Columns
from ray.rllib.core.rl_module.apis.value_function_api import ValueFunctionAPI
from ray.rllib.core.rl_module.torch.torch_rl_module import TorchRLModule
from torch import nn

__all__ = ["MASK_VALUE", "MaskedGridModule", "RandomMaskedModule", "mask_logits"]

MASK_VALUE = -1e9
"""Logit given to masked actions (``exp(-1e9 - max)`` is exactly 0 in float32)."""

_DEFAULTS: dict[str, Any] = {
    "encoder": "mlp",
    "hidden": (256, 256),
    "conv_filters": (32, 64),
    "activation": "tanh",
    "vf_share_layers": False,
}


def mask_logits(logits: torch.Tensor, action_mask: torch.Tensor) -> torch.Tensor:
    """Set the logits of masked actions (``action_mask == 0``) to :data:`MASK_VALUE`.

    Rows whose mask is all zero are returned unchanged (no legal action: better a defined distribution than
    NaN).
    """
    illegal = action_mask == 0
    empty = illegal.all(dim=-1, keepdim=True)
    return logits.masked_fill(illegal & ~empty, MASK_VALUE)


def _mlp(sizes: list[int], activation: str) -> nn.Sequential:
    act = {"tanh": nn.Tanh, "relu": nn.ReLU}[activation]
    layers: list[nn.Module] = []
    for a, b in zip(sizes[:-1], sizes[1:]):
        layers += [nn.Linear(a, b), act()]
    return nn.Sequential(*layers)


class _GridEncoder(nn.Module):
    """Flattened-grid MLP or a small CNN (channels-last grid → channels-first) followed by an MLP."""

    def __init__(self, grid_shape: tuple[int, ...], cfg: dict[str, Any]) -> None:
        super().__init__()
        hidden = [int(h) for h in cfg["hidden"]]
        self.cnn: nn.Module | None = None
        if cfg["encoder"] == "cnn":
            if len(grid_shape) != 3:
                raise ValueError(f"encoder 'cnn' needs an (H, W, L) grid, got shape {grid_shape}")
            h, w, c = grid_shape
            convs: list[nn.Module] = []
            for out in cfg["conv_filters"]:
                convs += [nn.Conv2d(c, int(out), 3, padding=1), nn.ReLU()]
                c = int(out)
            self.cnn = nn.Sequential(*convs, nn.Flatten())
            flat = c * h * w
        elif cfg["encoder"] == "mlp":
            flat = int(np.prod(grid_shape))
        else:
            raise ValueError(f"model_config['encoder'] must be 'mlp' or 'cnn', got {cfg['encoder']!r}")
        self.mlp = _mlp([flat, *hidden], cfg["activation"])
        self.out_dim = hidden[-1] if hidden else flat

    def forward(self, grid: torch.Tensor) -> torch.Tensor:
        x = grid.float()
        if self.cnn is not None:
            x = self.cnn(x.permute(0, 3, 1, 2))
        else:
            x = x.reshape(x.shape[0], -1)
        return self.mlp(x)


class MaskedGridModule(TorchRLModule, ValueFunctionAPI):
    """Masked actor, reward critic and separate cost critic over the one-hot grid (see module docstring)."""

    def setup(self) -> None:
        cfg = {**_DEFAULTS, **dict(self.model_config or {})}
        space = self.observation_space
        if (
            not hasattr(space, "spaces")
            or "observation" not in space.spaces
            or "action_mask" not in space.spaces
        ):
            raise ValueError(
                "MaskedGridModule needs a Dict observation space with 'observation' and 'action_mask', "
                f"got {space}"
            )
        grid_shape = tuple(space["observation"].shape)
        n_actions = int(self.action_space.n)
        if tuple(space["action_mask"].shape) != (n_actions,):
            raise ValueError(
                f"action_mask shape {space['action_mask'].shape} does not match Discrete({n_actions})"
            )
        self._share = bool(cfg["vf_share_layers"])
        self.actor = _GridEncoder(grid_shape, cfg)
        self.pi = nn.Linear(self.actor.out_dim, n_actions)
        if self._share:
            self.critic = None
            self.vf = nn.Linear(self.actor.out_dim, 1)
        else:
            self.critic = _GridEncoder(grid_shape, cfg)
            self.vf = nn.Linear(self.critic.out_dim, 1)
        self.cost_critic = _GridEncoder(grid_shape, cfg)
        self.cost_vf = nn.Linear(self.cost_critic.out_dim, 1)
        # Small policy-head init (PPO implementation detail: near-uniform initial policy).
        nn.init.orthogonal_(self.pi.weight, 0.01)
        nn.init.zeros_(self.pi.bias)

    def _forward(self, batch: dict[str, Any], **kwargs: Any) -> dict[str, Any]:
        obs = batch[Columns.OBS]
        emb = self.actor(obs["observation"])
        logits = mask_logits(self.pi(emb), obs["action_mask"])
        return {Columns.ACTION_DIST_INPUTS: logits, Columns.EMBEDDINGS: emb}

    def compute_values(self, batch: dict[str, Any], embeddings: Any = None) -> torch.Tensor:
        if self._share:
            if embeddings is None:
                embeddings = self.actor(batch[Columns.OBS]["observation"])
            return self.vf(embeddings).squeeze(-1)
        return self.vf(self.critic(batch[Columns.OBS]["observation"])).squeeze(-1)

    def compute_cost_values(self, batch: dict[str, Any], embeddings: Any = None) -> torch.Tensor:
        """Cost critic ``V_c(s)`` (B,); ``embeddings`` is ignored (the cost critic shares no trunk)."""
        return self.cost_vf(self.cost_critic(batch[Columns.OBS]["observation"])).squeeze(-1)

    def cost_critic_parameters(self) -> list[nn.Parameter]:
        """Parameters of the cost critic (for a separate optimiser in ``PPOLagLearner``)."""
        return [*self.cost_critic.parameters(), *self.cost_vf.parameters()]


class RandomMaskedModule(TorchRLModule):
    """Frozen heuristic for agents exposed through the API but not trained (their module stays frozen).

    Picks a uniformly random legal action from ``obs["action_mask"]`` (the last action, "stay", when none is
    legal); has no parameters and raises in ``_forward_train``.
    """

    def setup(self) -> None:
        self._n = int(self.action_space.n)
        # RLlib 2.60's learners build an Adam for every module of the MultiRLModule, and torch's Adam
        # rejects an empty parameter list: one unused placeholder parameter (never receives a gradient).
        self._placeholder = nn.Parameter(torch.zeros(1), requires_grad=True)

    def _forward(self, batch: dict[str, Any], **kwargs: Any) -> dict[str, Any]:
        mask = batch[Columns.OBS]["action_mask"].float().reshape(-1, self._n)
        empty = mask.sum(-1) == 0
        mask[empty, -1] = 1.0
        actions = torch.multinomial(mask, 1).squeeze(-1)
        return {Columns.ACTIONS: actions}

    def _forward_train(self, batch: dict[str, Any], **kwargs: Any) -> dict[str, Any]:
        raise NotImplementedError("RandomMaskedModule is a frozen heuristic and is never trained")
