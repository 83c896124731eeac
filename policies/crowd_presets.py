"""Crowd presets: the seed paper's variants (Yao et al., CoRL 2025, GenSafeNav, Tables I–II) on the crowd env.

Registered into :data:`crowdgrid.policies.presets.PRESETS` on import (``get_preset`` imports this module
lazily). All use :class:`crowdgrid.policies.crowd_module.CrowdAttentionGRUModule` and robot-only training
through the batched ``CrowdNavVectorEnv`` (``gym_env_vectorize_mode="vector_entry_point"``):

=================== ========= ===================== ====================== ======================
preset              predictor policy sees radii     algorithm              paper row
=================== ========= ===================== ====================== ======================
``rl_no_aci``       CV        no (predictions only) ``--algo ppo``         RL w/o ACI
``rl_aci``          CV        yes (DtACI radii)     ``--algo ppo``         RL w/ ACI
``ours``            CV        yes                   ``--algo ppo-lag``,    Ours w/ CV
                                                    cost limit 0.4
``*-learned``       learned   as above              as above               (Ours w/ GST analogue)
=================== ========= ===================== ====================== ======================

The algorithm is chosen on the command line (``crowdgrid train crowdgrid/CrowdNav-v0 --algo ppo-lag
--preset ours``); :data:`CROWD_ALGOS` records which one each preset is meant for. Every preset keeps the
env's DtACI on (``uncertainty="dtaci"``) so that the logged intrusion cost is the same quantity for all
variants; ``rl_no_aci`` just does not feed the radii to the policy.

**The seed's PPO settings** (GenSafeNav ``arguments.py`` / ``config.py``): 128 envs × 30 steps, 5 epochs ×
32 minibatches, Adam lr 3e-5 (ε 1e-5), clip 0.08 with the value change clipped at the same 0.08, value
coefficient 0.5 · 0.5 · MSE, entropy 0, grad norm 0.5, std fixed at 1, γ 0.99, GAE λ 0.95, both advantages
standardised, time-outs terminal, a Gaussian mean layer with orthogonal init (gain 1), 2·10⁷ steps.
:func:`seed_preset` registers them unchanged as ``rl_no_aci-seed``, ``rl_aci-seed`` and ``ours-seed``
(module widths :data:`SEED_MODULE`: 1.20 M parameters with radii against the seed's 2.50 M per network).

**The scaled presets** (``rl_no_aci``, ``rl_aci``, ``ours``) keep every choice that shapes the update and
change only what two CPU cores limit:

* B = 64 sub-envs × 30-step fragments = 1,920 env steps per iteration (``max_seq_len`` 31 = fragment +
  RLlib's bootstrap row, so each fragment is one training sequence);
* the seed's SGD steps per sample: 5 epochs × 16 minibatches of 120 steps (whole 30-step sequences, 4
  per minibatch), i.e. 80 SGD steps per 1,920 env steps as the seed's 160 per 3,840; lr 2.5e-4 and clip
  0.1 (the seed's value clip follows: ``value_clip=0.1``). With 4 × 8 minibatches of 240 (32 SGD steps)
  the return curve fell behind the seed's after ≈ 0.3 M steps (−6.1 against its 1.5 at 0.5 M); with 80 it
  follows it to 1 M steps on two seeds (8.4 and 10.7 against 9.3), at ≈ 1.5× the wall-clock per
  iteration;
* a smaller module (:data:`SMALL_MODULE`: 54,404 parameters with radii, 9,409 of them the cost critic);
* the seed's actor init (``actor_init="seed"``) and clipped value loss
  (:mod:`crowdgrid.policies.ppo_loss`). Without them the policy gradient reaches the shared trunk ≈ 100×
  weaker than the value gradient and the early curve is several times slower per sample than the seed's;
* PPO-Lagrangian: d = 0.4 per episode, λ₀ = 0.1, Adam on λ at 8e-4 per iteration (the seed's 1.6e-3 per
  3,840 steps, per sample), J_c over the last 32 finished episodes, standardised cost advantages, cost
  critic with its own Adam at half the policy lr;
* everything else as the seed: entropy 0, grad norm 0.5, γ 0.99, GAE λ 0.95, value coefficient 0.25,
  time-outs terminal (``truncation_as_terminal``), std fixed at 1 (``learn_log_std=False``);
* default budget 2·10⁶ env steps (the seed's is 2·10⁷).

The shipped checkpoints (``pretrained:ours-cv``, ``pretrained:rl_aci-cv``, ``pretrained:rl_no_aci-cv``)
were trained with these defaults, ``ours-cv`` with a tenth of the learning rate for its last 1 M of 7 M
steps (a late, lower rate lifts its greedy success from ≈ 88 % to 93 %); each ``info.json`` records its
commands.
"""

from __future__ import annotations

from typing import Any

from crowdgrid.policies.presets import Preset, register_preset

__all__ = [
    "CROWD_ALGOS",
    "CROWD_MODULE",
    "CROWD_PRESET_NAMES",
    "crowd_preset",
    "seed_preset",
    "smoke_preset",
]

CROWD_MODULE = "crowdgrid.policies.crowd_module:CrowdAttentionGRUModule"

NUM_ENVS = 64
FRAGMENT = 30
SMALL_MODULE: dict[str, Any] = {
    "embed_dim": 32,
    "num_heads": 2,
    "human_hiddens": [32],
    "robot_hiddens": [32],
    "gru_hidden": 64,
    "head_hiddens": [64],
    "cost_embed_dim": 32,
    "cost_hiddens": [32],
}
"""Module sizes of the crowd presets (smaller than the class defaults; see the module docstring)."""
SEED_LAGRANGE: dict[str, Any] = {
    "cost_limit": 0.4,
    "lambda_init": 0.1,
    "lagrange_lr": 1.6e-3,
    "lambda_optimizer": "adam",
    "cost_window": 32,
    "cvf_coeff": 0.5,
}

FAST_LAGRANGE: dict[str, Any] = {
    **SEED_LAGRANGE,
    # one λ step per 1,920 env steps: half the seed's lr keeps its rate per sample (1.6e-3 per 3,840)
    "lagrange_lr": 8e-4,
    "standardize_cost_adv": True,
}
"""PPO-Lagrangian settings of the scaled ``ours`` preset (the seed's, per sample)."""

SEED_MODULE: dict[str, Any] = {
    "embed_dim": 256,
    "num_heads": 2,
    "human_hiddens": [128],
    "robot_hiddens": [256],
    "gru_hidden": 128,
    "head_hiddens": [256, 256],
    "head_init": "orthogonal",
    "cost_embed_dim": 64,
    "cost_hiddens": [256, 256],
}
"""Module sizes of the ``*-seed`` presets: the seed's widths where our structure has the same part (human
embedding MLP 128 wide, robot embedding 256, GRU 128, actor and critic 2 × 256 tanh with orthogonal init).
The seed's attention runs at 512 wide and its cost critic is a second copy of the whole network
(≈ 2.5 M parameters each, from the layer shapes of GenSafeNav ``rl/networks/selfAttn_srnn_temp_node.py``);
here the attention is 256 wide and the cost critic has its own smaller encoder."""

_VARIANTS = {
    # name: (uses radii, algorithm, description)
    "rl_no_aci": (False, "ppo", "RL w/o ACI: predictions but no conformal radii in the policy input, PPO"),
    "rl_aci": (True, "ppo", "RL w/ ACI: predictions + DtACI radii in the policy input, PPO"),
    "ours": (
        True,
        "ppo-lag",
        "Ours: predictions + DtACI radii, PPO-Lagrangian on the intrusion cost (d = 0.4)",
    ),
}

CROWD_ALGOS: dict[str, str] = {}
"""Preset name → the ``--algo`` it is meant for (``ppo`` or ``ppo-lag``)."""


def crowd_preset(variant: str, predictor: str = "cv") -> Preset:
    """The :class:`Preset` of ``variant`` (``rl_no_aci``, ``rl_aci``, ``ours``) with ``predictor``."""
    if variant not in _VARIANTS:
        raise ValueError(f"variant must be one of {sorted(_VARIANTS)}, got {variant!r}")
    if predictor not in ("cv", "learned"):
        raise ValueError(f"predictor must be 'cv' or 'learned', got {predictor!r}")
    radii, algo, text = _VARIANTS[variant]
    name = variant if predictor == "cv" else f"{variant}-learned"
    return Preset(
        name=name,
        description=f"{text}; {predictor.upper() if predictor == 'cv' else 'learned'} predictor "
        f"(train with --algo {algo})",
        family="crowd",
        env_config={"predictor": predictor, "uncertainty": "dtaci", "obs_mode": "dict"},
        module=CROWD_MODULE,
        model_config={
            "use_radii": radii,
            "max_seq_len": FRAGMENT + 1,
            "learn_log_std": False,
            "actor_init": "seed",
            **SMALL_MODULE,
        },
        num_env_runners=0,
        num_envs_per_env_runner=NUM_ENVS,
        train_batch_size=NUM_ENVS * FRAGMENT,
        minibatch_size=NUM_ENVS * FRAGMENT // 16,
        num_epochs=5,
        lr=2.5e-4,
        gamma=0.99,
        lambda_=0.95,
        clip_param=0.1,
        entropy_coeff=0.0,
        vf_loss_coeff=0.25,
        vf_clip_param=1e4,
        value_clip=0.1,
        grad_clip=0.5,
        truncation_as_terminal=True,
        lagrange=dict(FAST_LAGRANGE) if algo == "ppo-lag" else {},
        stop_timesteps=2_000_000,
        checkpoint_every=100,
    )


def seed_preset(variant: str) -> Preset:
    """The seed's PPO settings unchanged (GenSafeNav ``arguments.py`` / ``config.py``), CV predictor.

    128 envs × 30 steps = 3,840 env steps per update; 5 epochs × 32 minibatches of 120 (160 SGD steps per
    update); Adam lr 3e-5, ε 1e-5; clip 0.08 with the seed's value clip at 0.08; value coefficient
    0.5 · 0.5 · MSE; entropy 0; grad norm 0.5; std 1; γ 0.99, GAE 0.95; both advantages standardised;
    λ by Adam at 1.6e-3 per update; cost critic at lr/2; :data:`SEED_MODULE` sizes.
    """
    base = crowd_preset(variant)
    return base.replace(
        name=f"{variant}-seed",
        description=f"{base.description.split(';')[0]}; the seed's PPO settings and widths, unscaled",
        model_config={
            "use_radii": base.model_config["use_radii"],
            "max_seq_len": FRAGMENT + 1,
            "learn_log_std": False,
            "actor_init": "seed",
            **SEED_MODULE,
        },
        num_envs_per_env_runner=128,
        train_batch_size=128 * FRAGMENT,
        minibatch_size=120,
        num_epochs=5,
        lr=3e-5,
        adam_eps=1e-5,
        clip_param=0.08,
        value_clip=0.08,
        lagrange={**SEED_LAGRANGE, "standardize_cost_adv": True} if base.lagrange else {},
        checkpoint_every=50,
    )


def smoke_preset(variant: str = "ours", num_envs: int = 2, fragment: int = 16) -> Preset:
    """A tiny copy of a crowd preset for smoke tests (small module, ``num_envs × fragment`` steps/iter)."""
    base = crowd_preset(variant)
    return base.replace(
        name=f"{base.name}-smoke",
        model_config={
            **base.model_config,
            "max_seq_len": fragment + 1,
            "embed_dim": 16,
            "human_hiddens": [16],
            "robot_hiddens": [16],
            "gru_hidden": 16,
            "head_hiddens": [16],
            "cost_embed_dim": 8,
            "cost_hiddens": [8],
        },
        num_envs_per_env_runner=num_envs,
        train_batch_size=num_envs * fragment,
        minibatch_size=num_envs * fragment,
        num_epochs=1,
        stop_timesteps=2 * num_envs * fragment,
        checkpoint_every=0,
    )


CROWD_PRESET_NAMES: list[str] = []
for _variant, (_radii, _algo, _text) in _VARIANTS.items():
    for _pred in ("cv", "learned"):
        _p = register_preset(crowd_preset(_variant, _pred), overwrite=True)
        CROWD_ALGOS[_p.name] = _algo
        CROWD_PRESET_NAMES.append(_p.name)
    _p = register_preset(seed_preset(_variant), overwrite=True)
    CROWD_ALGOS[_p.name] = _algo
    CROWD_PRESET_NAMES.append(_p.name)
