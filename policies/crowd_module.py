"""Crowd-navigation RLModule in the CrowdNav++ structure (attention + GRU), with a separate cost critic.

Structure (Liu et al., *Intention Aware Robot Crowd Navigation with Attention-Based Interaction Graph*,
ICRA 2023, "CrowdNav++"; used with conformal inputs by Yao et al., CoRL 2025, "GenSafeNav", Fig. 1):

1. **Human rows.** Row i of ``spatial_edges`` holds p_h - p_r and p̂_{h,k} - p_r for k = 1..K;
   with ``use_radii`` the K DtACI radii of ``conformity_scores`` are appended (``rl_aci`` / ``ours``), and
   with ``use_predictions=False`` only the current relative position is kept. Each row goes through an MLP
   (``human_hiddens`` then ``embed_dim``, ReLU).
2. **Human-human self-attention** (multi-head, scaled dot product, residual), keys masked by
   ``visible_masks``: padded rows are zeroed before and after, and masked keys get weight exactly 0.
3. **Robot-human attention**: the query is the robot embedding, an MLP of the robot node
   ``[p_x, p_y, r, g_x, g_y, v_pref, θ]``, the goal offset ``g - p`` and the velocity ``temporal_edges``;
   keys and values are the attended human rows (masked). With no visible human its output is the zero vector.
4. **GRU** over time on ``concat(robot embedding, robot-human attention output)`` (hidden ``gru_hidden``).
5. **Heads** on the GRU output: the actor (a diagonal Gaussian over (v_x, v_y): mean from an MLP, log-std a
   state-independent parameter, fixed by default as in the seed: std 1) and the reward critic share the trunk,
   as in GenSafeNav.
6. **Cost critic** (``cost_critic="separate"``, default; the seed's: a separate network, no shared
   trunk): its own human-row MLP, robot MLP and robot-human attention (stateless: the intrusion cost is a
   function of the current rows), then an MLP to a scalar. ``cost_critic="shared"`` puts a head on the GRU
   output instead (cheaper, not the seed's structure).

Default sizes (``CROWD_MODULE_DEFAULTS``): ``human_hiddens=(64,)``, ``embed_dim=64``, ``num_heads=2``,
``robot_hiddens=(64,)``, ``gru_hidden=128``, ``head_hiddens=(128,)``, ``cost_embed_dim=32``,
``cost_hiddens=(64,)``. With K = 5 and radii (``ours``), that is **187,524 parameters** (trunk + actor +
reward critic 176,003, separate cost critic 11,521; without radii 187,044); see :func:`count_parameters`.
They are smaller than the seed's (GRU 128 with 256-wide edge embeddings), for CPU training throughput.

Observations arrive as a dict of float32 tensors with a leading ``[B, T]`` in training, and ``[B, T]`` or
just ``[B]`` at inference (outputs follow: ``build_config`` skips RLlib's per-item time-rank connectors on
the env runner for this module, see ``INFERENCE_WITHOUT_TIME_RANK``). Training minibatches are RLlib's
zero-padded sequences; the encoders run on the real rows only (``_encode``). The module is stateful in
RLlib's sense: ``get_initial_state()`` returns ``{"h": zeros(gru_hidden)}``, ``_forward`` reads
``Columns.STATE_IN`` and writes ``Columns.STATE_OUT``; ``model_config["max_seq_len"]`` sets the training
chunk length; keep it ≥ the rollout fragment + 1 (default 31 for the seed's 30-step rollouts: RLlib appends
a bootstrap row to every chunk, and a 31-row chunk with ``max_seq_len=30`` would be split into two padded
sequences, doubling the learner's work).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from ray.rllib.core.columns import Columns
from ray.rllib.core.distribution.torch.torch_distribution import TorchDiagGaussian
from ray.rllib.core.rl_module.apis.value_function_api import ValueFunctionAPI
from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
from ray.rllib.core.rl_module.torch import TorchRLModule
from torch import nn
from torch.nn import functional

__all__ = [
    "CROWD_MODULE_DEFAULTS",
    "CrowdAttentionGRUModule",
    "count_parameters",
    "masked_attention",
    "reference_masked_attention",
]

OBS_KEYS = (
    "robot_node",
    "temporal_edges",
    "spatial_edges",
    "conformity_scores",
    "visible_masks",
    "detected_human_num",
)

CROWD_MODULE_DEFAULTS: dict[str, Any] = {
    "use_predictions": True,  # feed the K predicted relative positions (else only the current one)
    "use_radii": True,  # append the K conformal radii to each human row
    "human_hiddens": (64,),  # human-row MLP hidden layers
    "embed_dim": 64,  # human / robot embedding width (attention model dim)
    "num_heads": 2,  # attention heads (embed_dim must be divisible)
    "robot_hiddens": (64,),  # robot-node MLP hidden layers
    "gru_hidden": 128,  # GRU state size
    "head_hiddens": (128,),  # actor and reward-critic MLP hidden layers (tanh)
    "cost_critic": "separate",  # "separate" (own encoder, seed) or "shared" (head on the GRU output)
    "cost_embed_dim": 32,  # separate cost critic: embedding width
    "cost_hiddens": (64,),  # cost-critic MLP hidden layers
    "actor_init": "seed",  # actor output layer: "seed" (orthogonal, gain 1, bias 0) or "small" (x 0.01)
    "head_init": "default",  # actor / critic hidden layers: "default" (torch) or "orthogonal" (seed, gain √2)
    "log_std_init": 0.0,  # initial log std of the Gaussian [log(m/s)]
    "learn_log_std": False,  # seed: std fixed at 1
    "num_rows": 20,  # N_o, only needed to split a flat observation (obs_mode="flat")
    "max_seq_len": 31,  # RLlib training chunk length: rollout fragment (seed: 30) + 1 bootstrap row
}

_ROBOT_FEATURES = 7 + 2 + 2  # robot node, goal offset, velocity


def _mlp(sizes: Sequence[int], act: type[nn.Module] = nn.ReLU, last_act: bool = True) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2 or last_act:
            layers.append(act())
    return nn.Sequential(*layers)


def masked_attention(
    q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, key_mask: torch.Tensor, num_heads: int
) -> torch.Tensor:
    """Multi-head scaled dot-product attention whose masked keys get weight exactly 0.

    q: (N, Lq, D); k, v: (N, Lk, D); key_mask: (N, Lk) bool (True = real key). A query with no real key
    returns the zero vector (instead of the NaN of a fully masked softmax).

    Runs on PyTorch's fused ``scaled_dot_product_attention`` with an additive -1e9 bias on masked keys
    (exp underflows to exactly 0 in float32 whenever one key is real); the fully masked case is zeroed
    afterwards. Same result as :func:`reference_masked_attention` to float32 rounding (tested with
    gradients in ``tests/policies``); fewer, fused kernels in forward and backward.
    """
    n, lq, d = q.shape
    lk = k.shape[1]
    dh = d // num_heads
    qh = q.reshape(n, lq, num_heads, dh).transpose(1, 2)  # (N, h, Lq, dh)
    kh = k.reshape(n, lk, num_heads, dh).transpose(1, 2)
    vh = v.reshape(n, lk, num_heads, dh).transpose(1, 2)
    bias = torch.zeros((n, 1, 1, lk), dtype=q.dtype, device=q.device).masked_fill(
        ~key_mask[:, None, None, :], -1e9
    )
    out = functional.scaled_dot_product_attention(qh, kh, vh, attn_mask=bias)
    out = out * key_mask.any(dim=-1).to(q.dtype)[:, None, None, None]  # all-masked queries -> 0
    return out.transpose(1, 2).reshape(n, lq, d)


def reference_masked_attention(
    q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, key_mask: torch.Tensor, num_heads: int
) -> torch.Tensor:
    """Explicit form of :func:`masked_attention` (softmax of masked scores, weights x mask), for tests."""
    n, lq, d = q.shape
    lk = k.shape[1]
    dh = d // num_heads
    qh = q.reshape(n, lq, num_heads, dh).transpose(1, 2)
    kh = k.reshape(n, lk, num_heads, dh).transpose(1, 2)
    vh = v.reshape(n, lk, num_heads, dh).transpose(1, 2)
    scores = qh @ kh.transpose(-1, -2) / math.sqrt(dh)  # (N, h, Lq, Lk)
    m = key_mask[:, None, None, :]
    scores = scores.masked_fill(~m, -1e9)
    w = torch.softmax(scores, dim=-1) * m.to(scores.dtype)
    return (w @ vh).transpose(1, 2).reshape(n, lq, d)


class _RobotHumanEncoder(nn.Module):
    """Human-row MLP (+ optional H-H self-attention) + robot MLP + robot-human attention."""

    def __init__(
        self,
        row_dim: int,
        human_hiddens: Sequence[int],
        robot_hiddens: Sequence[int],
        embed_dim: int,
        num_heads: int,
        self_attention: bool,
    ) -> None:
        super().__init__()
        self.num_heads = num_heads
        self.human_mlp = _mlp([row_dim, *human_hiddens, embed_dim])
        self.robot_mlp = _mlp([_ROBOT_FEATURES, *robot_hiddens, embed_dim])
        self.self_attention = self_attention
        if self_attention:
            self.hh_qkv = nn.Linear(embed_dim, 3 * embed_dim)
            self.hh_out = nn.Linear(embed_dim, embed_dim)
        self.rh_q = nn.Linear(embed_dim, embed_dim)
        self.rh_kv = nn.Linear(embed_dim, 2 * embed_dim)
        self.rh_out = nn.Linear(embed_dim, embed_dim)
        self.out_dim = 2 * embed_dim

    def forward(self, robot: torch.Tensor, rows: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """robot (N, 11), rows (N, L, row_dim), mask (N, L) bool -> (N, 2 * embed_dim)."""
        mf = mask.unsqueeze(-1).to(rows.dtype)
        # Padded rows are zeroed on input too, so their padding value (15.0) never reaches an activation.
        e = self.human_mlp(rows * mf) * mf
        if self.self_attention:
            q, k, v = self.hh_qkv(e).chunk(3, dim=-1)
            e = (e + self.hh_out(masked_attention(q, k, v, mask, self.num_heads))) * mf
        r = self.robot_mlp(robot)
        k, v = self.rh_kv(e).chunk(2, dim=-1)
        a = masked_attention(self.rh_q(r).unsqueeze(1), k, v, mask, self.num_heads).squeeze(1)
        any_visible = mask.any(dim=-1, keepdim=True).to(a.dtype)
        a = self.rh_out(a) * any_visible
        return torch.cat([r, a], dim=-1)


def _dict_space_from_flat(size: int, n_rows: int) -> gym.spaces.Dict:
    """The Dict layout of a flat crowd observation of ``size`` = 10 + N_o(3K + 3) values (keys in order)."""
    k3 = (size - 10) / n_rows - 3
    if size <= 10 or k3 < 0 or k3 != int(k3) or int(k3) % 3:
        raise ValueError(f"flat observation size {size} is not 10 + {n_rows}(3K + 3) for an integer K")
    K = int(k3) // 3
    shapes = {
        "robot_node": (1, 7),
        "temporal_edges": (1, 2),
        "spatial_edges": (n_rows, 2 * (K + 1)),
        "conformity_scores": (n_rows, K),
        "visible_masks": (n_rows,),
        "detected_human_num": (1,),
    }
    return gym.spaces.Dict({k: gym.spaces.Box(-np.inf, np.inf, shapes[k], np.float32) for k in OBS_KEYS})


def _robot_features(obs: Mapping[str, torch.Tensor]) -> torch.Tensor:
    node = obs["robot_node"][..., 0, :]  # (..., 7)
    goal = node[..., 3:5] - node[..., 0:2]
    vel = obs["temporal_edges"][..., 0, :]
    return torch.cat([node, goal, vel], dim=-1)


class CrowdAttentionGRUModule(TorchRLModule, ValueFunctionAPI):
    """CrowdNav++-structured robot policy: human rows → MLP → H-H attention → R-H attention → GRU → heads.

    ``model_config`` keys and defaults: :data:`CROWD_MODULE_DEFAULTS` (module docstring). Implements
    ``compute_values`` (reward critic) and ``compute_cost_values(batch, embeddings=None)`` (cost critic)
    for ``crowdgrid.policies.ppo_lag``.
    """

    INFERENCE_WITHOUT_TIME_RANK = True
    """Observations may come without the time axis ([B, ...]: one step per sub-env); outputs then have none
    either. ``crowdgrid.policies.train.build_config`` uses this to drop RLlib's per-item time-rank
    connectors from the env runner (the batch enters the module as ``[B, ...]``)."""

    def setup(self) -> None:
        cfg = {**CROWD_MODULE_DEFAULTS, **(self.model_config or {})}
        # RLlib may merge its DefaultModelConfig keys in; anything else is a typo of ours.
        unknown = (
            set(cfg) - set(CROWD_MODULE_DEFAULTS) - {f.name for f in dataclasses.fields(DefaultModelConfig)}
        )
        if unknown:
            raise ValueError(f"model_config: unknown crowd-module keys {sorted(unknown)}")
        self._cfg = cfg
        space = self.observation_space
        self._flat_shapes: dict[str, tuple[int, ...]] | None = None
        if isinstance(space, gym.spaces.Box) and len(space.shape) == 1:
            space = _dict_space_from_flat(space.shape[0], int(cfg["num_rows"]))
            self._flat_shapes = {k: space[k].shape for k in OBS_KEYS}
        if not isinstance(space, gym.spaces.Dict):
            raise ValueError(
                "observation_space must be the crowd env's Dict (obs_mode='dict') or its flat Box "
                f"(obs_mode='flat'), got {space}"
            )
        missing = [
            k
            for k in ("robot_node", "temporal_edges", "spatial_edges", "visible_masks")
            if k not in space.spaces
        ]
        if missing:
            raise ValueError(f"observation_space lacks crowd keys {missing}")
        n_rows, width = space["spatial_edges"].shape
        if width % 2 or width < 2:
            raise ValueError(f"spatial_edges width must be 2(K+1), got {width}")
        self.K = width // 2 - 1
        self.n_rows = n_rows
        self.use_predictions = bool(cfg["use_predictions"])
        self.use_radii = bool(cfg["use_radii"])
        if self.use_radii:
            if self.K == 0 or "conformity_scores" not in space.spaces:
                raise ValueError("use_radii=True needs K > 0 predictions and the conformity_scores key")
            if space["conformity_scores"].shape != (n_rows, self.K):
                raise ValueError(
                    f"conformity_scores shape {space['conformity_scores'].shape} != ({n_rows}, {self.K})"
                )
        self.pos_cols = width if self.use_predictions else 2
        row_dim = self.pos_cols + (self.K if self.use_radii else 0)
        embed, heads = int(cfg["embed_dim"]), int(cfg["num_heads"])
        if embed % heads:
            raise ValueError(f"embed_dim={embed} must be divisible by num_heads={heads}")
        if cfg["cost_critic"] not in ("separate", "shared"):
            raise ValueError(f"cost_critic must be 'separate' or 'shared', got {cfg['cost_critic']!r}")
        if not isinstance(self.action_space, gym.spaces.Box) or self.action_space.shape != (2,):
            raise ValueError(f"action_space must be Box (2,), got {self.action_space}")

        self.encoder = _RobotHumanEncoder(
            row_dim, cfg["human_hiddens"], cfg["robot_hiddens"], embed, heads, self_attention=True
        )
        self.gru_hidden = int(cfg["gru_hidden"])
        self.gru = nn.GRU(self.encoder.out_dim, self.gru_hidden, batch_first=True)
        hh = list(cfg["head_hiddens"])
        self.actor = _mlp([self.gru_hidden, *hh, 2], act=nn.Tanh, last_act=False)
        self.critic = _mlp([self.gru_hidden, *hh, 1], act=nn.Tanh, last_act=False)
        log_std = torch.full((2,), float(cfg["log_std_init"]))
        if cfg["learn_log_std"]:
            self.log_std = nn.Parameter(log_std)
        else:
            self.register_buffer("log_std", log_std)
        if cfg["cost_critic"] == "separate":
            ce = int(cfg["cost_embed_dim"])
            self.cost_encoder = _RobotHumanEncoder(
                row_dim, (ce,), (ce,), ce, 1 if ce % heads else heads, self_attention=False
            )
            self.cost_head = _mlp(
                [self.cost_encoder.out_dim, *cfg["cost_hiddens"], 1], act=nn.Tanh, last_act=False
            )
        else:
            self.cost_head = _mlp([self.gru_hidden, *hh, 1], act=nn.Tanh, last_act=False)
        self._init_heads(cfg["actor_init"], cfg["head_init"])
        self.action_dist_cls = TorchDiagGaussian

    def _init_heads(self, actor_init: str, head_init: str) -> None:
        """Initialise the actor and reward-critic heads.

        ``actor_init="seed"``: the Gaussian mean layer orthogonal with gain 1 and bias 0, as the seed's
        ``DiagGaussian`` (GenSafeNav ``rl/networks/distributions.py``; the 0.01 gain there belongs to its
        Categorical head). ``"small"`` scales torch's default init by 0.01 (initial mean ≈ 0): the policy
        gradient then reaches the shared trunk ≈ 100× weaker than the value gradient and the policy hardly
        trains it. ``head_init="orthogonal"``: hidden layers orthogonal with gain √2, the critic's output
        with gain 1, biases 0 (the seed's ``init_`` of its actor / critic MLPs).
        """
        if actor_init not in ("seed", "small"):
            raise ValueError(f"actor_init must be 'seed' or 'small', got {actor_init!r}")
        if head_init not in ("default", "orthogonal"):
            raise ValueError(f"head_init must be 'default' or 'orthogonal', got {head_init!r}")
        with torch.no_grad():
            if head_init == "orthogonal":
                for head in (self.actor, self.critic):
                    linears = [m for m in head if isinstance(m, nn.Linear)]
                    for layer in linears:
                        gain = 1.0 if layer is linears[-1] else math.sqrt(2.0)
                        nn.init.orthogonal_(layer.weight, gain=gain)
                        nn.init.zeros_(layer.bias)
            out = self.actor[-1]
            if actor_init == "seed":
                nn.init.orthogonal_(out.weight, gain=1.0)
            else:
                out.weight.mul_(0.01)
            out.bias.zero_()

    # ----------------------------------------------------------------------------------------------
    def get_initial_state(self) -> dict[str, np.ndarray]:
        return {"h": np.zeros((self.gru_hidden,), dtype=np.float32)}

    def _obs(self, batch: Mapping[str, Any]) -> Mapping[str, torch.Tensor]:
        obs = batch[Columns.OBS]
        if self._flat_shapes is None:
            return obs
        out, i = {}, 0
        for key, shape in self._flat_shapes.items():
            n = math.prod(shape)
            out[key] = obs[..., i : i + n].reshape(*obs.shape[:-1], *shape)
            i += n
        return out

    def _rows(self, obs: Mapping[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        rows = obs["spatial_edges"][..., : self.pos_cols]
        if self.use_radii:
            rows = torch.cat([rows, obs["conformity_scores"]], dim=-1)
        mask = obs["visible_masks"] > 0.5
        return rows, mask

    def _encode(self, encoder: _RobotHumanEncoder, obs: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """Flatten the leading axes, run the encoder on the real rows, restore them: (..., out_dim).

        RLlib zero-pads every training sequence to ``max_seq_len`` after its last real time step (an episode
        boundary inside a 30-step fragment gives two padded chunks: about half of the rows of a training
        minibatch were padding). Padded rows are recognised by their all-zero robot node (a real one has
        radius > 0) and skipped: the encoder runs on the real rows only and padded rows get the zero
        vector. The GRU runs forward in time, so the outputs at real steps are unchanged.
        """
        rows, mask = self._rows(obs)
        lead = rows.shape[:-2]
        robot = _robot_features(obs).reshape(-1, _ROBOT_FEATURES)
        rows = rows.reshape(-1, *rows.shape[-2:])
        mask = mask.reshape(-1, mask.shape[-1])
        real = (obs["robot_node"] != 0).reshape(robot.shape[0], -1).any(dim=-1)
        if bool(real.all()):
            out = encoder(robot, rows, mask)
        else:
            idx = real.nonzero().squeeze(1)
            part = encoder(robot[idx], rows[idx], mask[idx])
            out = part.new_zeros((robot.shape[0], part.shape[-1])).index_copy(0, idx, part)
        return out.reshape(*lead, out.shape[-1])

    def _trunk(self, batch: Mapping[str, Any]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        obs = self._obs(batch)
        x = self._encode(self.encoder, obs)  # (B, T, F)
        no_time = x.dim() == 2  # inference without a time axis (see INFERENCE_WITHOUT_TIME_RANK)
        h0 = batch[Columns.STATE_IN]["h"].unsqueeze(0)
        y, h = self.gru(x.unsqueeze(1) if no_time else x, h0)
        return (y.squeeze(1) if no_time else y), {"h": h.squeeze(0)}

    def _dist_inputs(self, emb: torch.Tensor) -> torch.Tensor:
        mean = self.actor(emb)
        return torch.cat([mean, self.log_std.expand_as(mean)], dim=-1)

    def forward_exploration(self, batch: dict[str, Any], **kwargs: Any) -> dict[str, Any]:
        """RLlib's, minus its ``eval()`` / ``train()`` toggles around every env-runner step (each walks all
        ~45 submodules): no layer here behaves differently in the two modes (no dropout, no batch norm)."""
        return self._forward_exploration(batch, **kwargs)

    def forward_inference(self, batch: dict[str, Any], **kwargs: Any) -> dict[str, Any]:
        """As :meth:`forward_exploration` (the result does not depend on train/eval mode)."""
        return self._forward_inference(batch, **kwargs)

    def _forward(self, batch: dict[str, Any], **kwargs: Any) -> dict[str, Any]:
        emb, state_out = self._trunk(batch)
        return {Columns.ACTION_DIST_INPUTS: self._dist_inputs(emb), Columns.STATE_OUT: state_out}

    def _forward_train(self, batch: dict[str, Any], **kwargs: Any) -> dict[str, Any]:
        emb, state_out = self._trunk(batch)
        return {
            Columns.ACTION_DIST_INPUTS: self._dist_inputs(emb),
            Columns.STATE_OUT: state_out,
            Columns.EMBEDDINGS: emb,
        }

    def compute_values(self, batch: dict[str, Any], embeddings: Any = None) -> torch.Tensor:
        """Reward-critic values [B, T]. Without ``embeddings`` (RLlib's GAE connector: value targets) the
        trunk runs under ``no_grad``; the PPO loss passes the training forward's embeddings."""
        if embeddings is None:
            with torch.no_grad():
                embeddings, _ = self._trunk(batch)
                return self.critic(embeddings).squeeze(-1)
        return self.critic(embeddings).squeeze(-1)

    def cost_critic_parameters(self) -> list[nn.Parameter]:
        """The cost critic's parameters (own Adam in :class:`crowdgrid.policies.ppo_lag.PPOLagLearner`)."""
        if self._cfg["cost_critic"] == "shared":
            return list(self.cost_head.parameters())
        return [*self.cost_encoder.parameters(), *self.cost_head.parameters()]

    def compute_cost_values(self, batch: dict[str, Any], embeddings: Any = None) -> torch.Tensor:
        """Cost-critic values V_c, shaped like ``compute_values`` ([B, T], or [B] without a time axis)."""
        if self._cfg["cost_critic"] == "shared":
            if embeddings is None:
                embeddings, _ = self._trunk(batch)
            return self.cost_head(embeddings).squeeze(-1)
        return self.cost_head(self._encode(self.cost_encoder, self._obs(batch))).squeeze(-1)


def count_parameters(module: nn.Module) -> dict[str, int]:
    """Parameter counts: ``total``, ``cost_critic`` (separate encoder + head) and ``policy`` (the rest)."""
    total = sum(p.numel() for p in module.parameters())
    cost = sum(p.numel() for n, p in module.named_parameters() if n.startswith(("cost_encoder", "cost_head")))
    return {"total": total, "cost_critic": cost, "policy": total - cost}
