"""Training presets: documented, frozen dataclasses, looked up by name and saved as YAML next to each run.

A :class:`Preset` fixes everything a run needs besides the env ID and seed: the env overrides, the RLModule,
PPO's hyper-parameters, the Lagrangian knobs (used with ``--algo ppo-lag``) and the logging cadence.
:func:`get_preset` looks a name up in :data:`PRESETS`; the crowd presets (``rl_no_aci``, ``rl_aci``,
``ours`` and their ``-learned`` variants) live in :mod:`crowdgrid.policies.crowd_presets`, which calls
:func:`register_preset` and is imported lazily on the first lookup. :func:`save_preset` / :func:`load_preset`
round-trip a preset through YAML (``pyyaml``, in the ``rllib`` extra).
"""

from __future__ import annotations

import dataclasses
import importlib
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

__all__ = [
    "PRESETS",
    "Preset",
    "get_preset",
    "load_preset",
    "preset_names",
    "register_preset",
    "save_preset",
]


@dataclass(frozen=True, slots=True)
class Preset:
    """One training setting (PPO / PPO-Lagrangian on RLlib's new API stack)."""

    name: str
    """Look-up key (``--preset NAME``)."""
    description: str = ""
    """One line saying what the preset is for."""
    family: str = "gridworld"
    """Env family it is tuned for: ``"gridworld"`` or ``"crowd"``."""
    env_config: dict[str, Any] = field(default_factory=dict)
    """Env keyword overrides merged over the registry kwargs (e.g. ``{"p_h": 0.3}``)."""
    module: str = "crowdgrid.policies.modules:MaskedGridModule"
    """``module:Class`` of the robot RLModule."""
    model_config: dict[str, Any] = field(default_factory=dict)
    """The module's ``model_config`` (see its docstring)."""
    num_env_runners: int = 0
    """Remote EnvRunner actors (0: sample in the driver, best on 2 cores)."""
    num_envs_per_env_runner: int = 16
    """Sub-envs B of the batched VectorEnv per runner (one vectorised step and module forward for B envs)."""
    train_batch_size: int = 4000
    """Env steps per training iteration (``train_batch_size_per_learner``)."""
    minibatch_size: int = 500
    """SGD minibatch size [env steps]."""
    num_epochs: int = 4
    """SGD passes over each train batch."""
    lr: float | list[list[float]] = 5e-4
    """Adam learning rate of actor and reward critic, or a piecewise-linear schedule
    ``[[env_step, lr], ...]`` (RLlib semantics: first point at step 0, last value held)."""
    gamma: float = 0.99
    """Discount factor (also for the cost GAE)."""
    lambda_: float = 0.95
    """GAE λ (also for the cost GAE)."""
    clip_param: float = 0.2
    """PPO ratio clip ε."""
    entropy_coeff: float | list[list[float]] = 0.01
    """Entropy bonus weight, or a piecewise-linear schedule ``[[env_step, coeff], ...]`` as for ``lr``."""
    vf_loss_coeff: float = 0.5
    """Reward-critic loss weight."""
    vf_clip_param: float = 10.0
    """Clip on the reward critic's squared error (RLlib semantics; unused when ``value_clip`` is set)."""
    value_clip: float | None = None
    """ε_v of the seed's clipped value loss, max((V − R)², (V_old + clip(V − V_old, ±ε_v) − R)²)
    (:mod:`crowdgrid.policies.ppo_loss`); ``None``: RLlib's squared-error clip ``vf_clip_param``."""
    adam_eps: float = 1e-8
    """Adam ε of every optimizer of the run (torch's default; the crowd seed uses 1e-5)."""
    grad_clip: float | None = 0.5
    """Global gradient-norm clip (``None``: none)."""
    use_kl_loss: bool = False
    """Add PPO's adaptive KL penalty."""
    truncation_as_terminal: bool = False
    """Treat env truncations (time-outs) as terminal in the reward and cost GAE (no bootstrap), as the crowd
    seed does; default False: truncations bootstrap (``ppo_lag.TruncationsAsTerminal``)."""
    lagrange: dict[str, Any] = field(default_factory=dict)
    """``learner_config_dict`` overrides for PPO-Lagrangian (keys of
    :data:`crowdgrid.policies.ppo_lag.LAGRANGE_DEFAULTS`); ignored with ``--algo ppo``."""
    stop_timesteps: int = 1_000_000
    """Default training budget [env steps] (``--stop-timesteps`` overrides)."""
    checkpoint_every: int = 20
    """Save a checkpoint every this many iterations (and always at the end); 0: only at the end."""
    evaluation_episodes: int = 0
    """Episodes of the separate greedy evaluation runner every ``evaluation_interval`` iterations (0: off)."""
    evaluation_interval: int = 10
    """Iterations between evaluations when ``evaluation_episodes > 0``."""
    torch_threads: int = 1
    """torch intra-op threads of the training process. 1 is 3x faster than torch's default on a loaded
    2-core machine (tiny MLP ops, thread hand-offs dominate); raise it on a large idle machine."""

    def __post_init__(self) -> None:
        for name in ("env_config", "model_config", "lagrange"):  # tuples -> lists: exact YAML round-trip
            object.__setattr__(self, name, _restore(_plain(dict(getattr(self, name)))))
        if not self.name or not isinstance(self.name, str):
            raise ValueError(f"name must be a non-empty string, got {self.name!r}")
        if self.family not in ("gridworld", "crowd"):
            raise ValueError(f"family must be 'gridworld' or 'crowd', got {self.family!r}")
        if ":" not in self.module:
            raise ValueError(f"module must be 'module:Class', got {self.module!r}")
        for name in ("num_envs_per_env_runner", "train_batch_size", "minibatch_size", "num_epochs"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"{name} must be an int >= 1, got {value!r}")
        for name in ("num_env_runners", "stop_timesteps", "checkpoint_every", "evaluation_episodes"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                raise ValueError(f"{name} must be an int >= 0, got {value!r}")
        if not isinstance(self.torch_threads, int) or self.torch_threads < 1:
            raise ValueError(f"torch_threads must be an int >= 1, got {self.torch_threads!r}")
        if self.evaluation_interval < 1:
            raise ValueError(f"evaluation_interval must be >= 1, got {self.evaluation_interval!r}")
        if self.minibatch_size > self.train_batch_size:
            raise ValueError(
                f"minibatch_size ({self.minibatch_size}) exceeds train_batch_size ({self.train_batch_size})"
            )
        for name in ("lr", "entropy_coeff"):
            value = getattr(self, name)
            if isinstance(value, (list, tuple)):
                object.__setattr__(self, name, _check_schedule(name, value))
            elif not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be a finite number >= 0 or a schedule, got {value!r}")
        for name in (
            "gamma",
            "lambda_",
            "clip_param",
            "vf_loss_coeff",
            "vf_clip_param",
        ):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if not 0.0 <= self.gamma <= 1.0 or not 0.0 <= self.lambda_ <= 1.0:
            raise ValueError(f"gamma and lambda_ must be in [0, 1], got {self.gamma}, {self.lambda_}")
        if self.value_clip is not None and not (
            isinstance(self.value_clip, (int, float))
            and math.isfinite(self.value_clip)
            and self.value_clip > 0
        ):
            raise ValueError(f"value_clip must be a finite number > 0 or None, got {self.value_clip!r}")
        if not isinstance(self.adam_eps, (int, float)) or not 0 < self.adam_eps < 1:
            raise ValueError(f"adam_eps must be a number in (0, 1), got {self.adam_eps!r}")
        if self.grad_clip is not None and not self.grad_clip > 0:
            raise ValueError(f"grad_clip must be > 0 or None, got {self.grad_clip!r}")
        from crowdgrid.policies.lagrange import check_lagrange_keys

        check_lagrange_keys(self.lagrange)

    def replace(self, **changes: Any) -> Preset:
        """A copy with ``changes`` (validated); unknown field names raise ``ValueError``."""
        known = {f.name for f in fields(self)}
        unknown = set(changes) - known
        if unknown:
            raise ValueError(f"unknown preset field(s) {sorted(unknown)}; known: {sorted(known)}")
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Preset:
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown preset field(s) {sorted(unknown)}")
        return cls(**dict(data))


PRESETS: dict[str, Preset] = {}
"""The preset table (name → :class:`Preset`)."""


def register_preset(preset: Preset, *, overwrite: bool = False) -> Preset:
    """Add ``preset`` to :data:`PRESETS`; ``ValueError`` if the name is taken (unless ``overwrite``)."""
    if preset.name in PRESETS and not overwrite and PRESETS[preset.name] != preset:
        raise ValueError(f"preset {preset.name!r} is already registered")
    PRESETS[preset.name] = preset
    return preset


_EXTENSIONS = ("crowdgrid.policies.crowd_presets",)
_loaded_extensions = False


def _load_extensions() -> None:
    global _loaded_extensions
    if _loaded_extensions:
        return
    _loaded_extensions = True
    for name in _EXTENSIONS:
        try:
            importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise


def preset_names() -> list[str]:
    """Every registered preset name (crowd presets included when their module exists)."""
    _load_extensions()
    return sorted(PRESETS)


def get_preset(name: str) -> Preset:
    """The preset called ``name``; ``ValueError`` listing the known names if there is none."""
    _load_extensions()
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown preset {name!r}; known presets: {', '.join(sorted(PRESETS))}") from None


def save_preset(preset: Preset, path: str | Path) -> Path:
    """Write ``preset`` as YAML to ``path`` (returns it)."""
    import yaml

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = _plain(preset.to_dict())
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def load_preset(path: str | Path) -> Preset:
    """Read a preset written by :func:`save_preset`."""
    import yaml

    data = yaml.safe_load(Path(path).read_text())
    if not isinstance(data, dict):
        raise ValueError(f"{path}: not a preset mapping")
    return Preset.from_dict(_restore(data))


def _check_schedule(name: str, value: Any) -> list[list[float]]:
    """Validate a ``[[env_step, value], ...]`` schedule: first step 0, increasing steps, values >= 0."""
    points = [list(p) for p in value]
    if not points or any(len(p) != 2 for p in points):
        raise ValueError(
            f"{name} schedule must be a non-empty list of [env_step, value] pairs, got {value!r}"
        )
    steps = [p[0] for p in points]
    if steps[0] != 0 or any(b <= a for a, b in zip(steps[:-1], steps[1:])):
        raise ValueError(f"{name} schedule must start at env step 0 with increasing steps, got {steps}")
    for _, v in points:
        if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise ValueError(f"{name} schedule values must be finite numbers >= 0, got {v!r}")
    return [[int(step), float(v)] for step, v in points]


def _plain(value: Any) -> Any:
    """YAML-safe copy: tuples → lists, inf → the string 'inf'."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, float) and math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return value


def _restore(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _restore(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_restore(v) for v in value]
    if value in ("inf", "-inf"):
        return float(value)
    return value


# --- grid-world presets ---

register_preset(
    Preset(
        name="grid",
        description="Masked MLP PPO on the construction site (no obstacle): >= 95 % success within 1 M steps",
        model_config={"encoder": "mlp", "hidden": (256, 256), "activation": "tanh"},
        num_envs_per_env_runner=32,
        train_batch_size=4096,
        minibatch_size=512,
        num_epochs=4,
        lr=5e-4,
        checkpoint_every=25,
    )
)
register_preset(
    PRESETS["grid"].replace(
        name="grid-v2",
        description="'grid', entropy bonus annealed to 0 and decaying lr: near-greedy late training",
        lr=[[0, 5e-4], [1_000_000, 5e-5]],
        entropy_coeff=[[0, 0.01], [600_000, 0.0]],
    )
)
register_preset(
    PRESETS["grid-v2"].replace(
        name="grid-v3",
        description="'grid-v2' on the robot-centred view (env option egocentric=7): position-free features",
        # r = 7 covers the 8 x 8 interior from any robot cell; `crowdgrid evaluate` reads it from preset.yaml
        env_config={"egocentric": 7},
    )
)
register_preset(
    Preset(
        name="grid-cnn",
        description="Same as 'grid' with a small CNN encoder over the one-hot grid",
        model_config={"encoder": "cnn", "conv_filters": (32, 32), "hidden": (256,), "activation": "relu"},
    )
)
register_preset(
    PRESETS["grid"].replace(
        name="grid-lag",
        description="PPO-Lagrangian on the obstacle site: cost = collisions, SGD λ (network/PPO as 'grid')",
        lagrange={
            "cost_limit": 0.05,
            "lambda_init": 0.0,
            "lagrange_lr": 0.5,
            "lambda_optimizer": "sgd",
            "lambda_max": 100.0,
            "cost_window": 100,
        },
    )
)
register_preset(
    PRESETS["grid-lag"].replace(
        name="grid-lag-v2",
        description="PPO-Lag on the obstacle site: standardised cost advantages, SGD λ in [0, 2], d = 0.1",
        lagrange={
            # d between the scripted floor (cautious robot: 0.00 collisions / episode) and PPO (~0.2)
            "cost_limit": 0.1,
            "lambda_init": 0.0,
            # SGD: the violation J_c - d can be +0.9 early but only -d below the limit, so a large step
            # and a small cap keep λ from winding up (descends 0.2 per iteration at J_c = 0)
            "lagrange_lr": 2.0,
            "lambda_optimizer": "sgd",
            "lambda_max": 2.0,
            # Ã_c on the same scale as PPO's standardised Ã_r, so λ = 1 weighs cost like reward (the seed)
            "standardize_cost_adv": True,
            "cost_lr": 5e-4,
            "cost_window": 500,  # ~ one iteration's episodes: J_c with a standard error of ~0.015
        },
    )
)
register_preset(
    PRESETS["grid-lag-v2"].replace(
        name="grid-lag-v3",
        description="'grid-lag-v2' on the robot-centred view (egocentric=7) with d = 0.05",
        env_config={"egocentric": 7},
        # d = 0.05: between the scripted floor (0.001) and egocentric PPO (0.13 at 300 k steps)
        lagrange={**PRESETS["grid-lag-v2"].lagrange, "cost_limit": 0.05},
    )
)
register_preset(
    Preset(
        name="tiny",
        description="Smoke tests and CI: 2 envs, 256-step batches, small MLP",
        model_config={"encoder": "mlp", "hidden": (32,), "activation": "tanh"},
        num_envs_per_env_runner=2,
        train_batch_size=256,
        minibatch_size=128,
        num_epochs=1,
        stop_timesteps=512,
        checkpoint_every=0,
    )
)
