"""Build and run RLlib training for any registered env: masked PPO or PPO-Lagrangian, here or on a cluster.

:func:`build_config` turns (env ID, algorithm, :class:`~crowdgrid.policies.presets.Preset`, seed) into an
``AlgorithmConfig`` on the new API stack: robot-only training by default through the batched VectorEnv
(``gym_env_vectorize_mode="vector_entry_point"``, spec ``rllib.md`` §13), or — with
``env_config={"multi_agent": True, ...}`` — the PettingZoo ``ParallelEnv`` with ``robot_*`` agents mapped to
module ``robot`` and every other exposed agent to a frozen
:class:`~crowdgrid.policies.modules.RandomMaskedModule`.
:func:`train` runs it with a live progress line per iteration, metrics in ``metrics.csv`` and TensorBoard
(``tb/``), the preset as ``preset.yaml`` and checkpoints every ``preset.checkpoint_every`` iterations and at
the end; ``resume=`` continues a checkpoint (iteration and timestep counts included).

Ray starts on this machine with ``ray.init(num_cpus=..., include_dashboard=False)`` unless ``address`` names
an existing cluster (``"auto"`` or ``"ray://host:10001"``).
"""

from __future__ import annotations

import csv
import json
import math
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from crowdgrid.envs.registry import get_spec
from crowdgrid.policies.presets import Preset, get_preset, load_preset, save_preset

__all__ = [
    "ALGOS",
    "TrainResult",
    "build_config",
    "ensure_ray",
    "flatten_result",
    "format_progress",
    "train",
]

ALGOS = ("ppo", "ppo-lag")

METRIC_COLUMNS = (
    "iteration",
    "timesteps",
    "episodes",
    "return_mean",
    "episode_len_mean",
    "success",
    "illegal",
    "collisions",
    "cost",
    "lambda",
    "cvf_loss",
    "vf_loss",
    "policy_loss",
    "entropy",
    "iter_s",
    "sample_s",
    "learn_s",
    "steps_per_s",
)


def ensure_ray(address: str | None = None, num_cpus: int | None = None) -> None:
    """Connect to the cluster at ``address``, or start Ray here (``num_cpus`` default: min(2, CPUs))."""
    import ray

    if ray.is_initialized():
        return
    if address:
        ray.init(address=address, log_to_driver=False)
    else:
        ray.init(
            num_cpus=num_cpus or min(2, os.cpu_count() or 1),
            include_dashboard=False,
            log_to_driver=False,
        )


def _resolve_class(path: str) -> Any:
    from crowdgrid.policies.registration import resolve

    return resolve(path)


def build_config(
    env_id: str,
    algo: str = "ppo",
    preset: Preset | str = "grid",
    seed: int | None = 0,
    env_config: dict[str, Any] | None = None,
) -> Any:
    """The RLlib ``AlgorithmConfig`` of a run (see the module docstring); ``ValueError`` on bad arguments."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    from crowdgrid.policies.ppo_lag import EpisodeCostCallback, ppo_lag_config
    from crowdgrid.policies.registration import register_rllib

    spec = get_spec(env_id)  # ValueError naming the known IDs
    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
    preset = get_preset(preset) if isinstance(preset, str) else preset
    register_rllib()
    env_cfg = {**preset.env_config, **dict(env_config or {})}
    learner_settings = dict(preset.lagrange)
    if preset.truncation_as_terminal:
        learner_settings["truncation_as_terminal"] = True
    if preset.value_clip is not None:
        learner_settings["value_clip"] = float(preset.value_clip)
    if preset.adam_eps != 1e-8:
        learner_settings["adam_eps"] = float(preset.adam_eps)
    if algo == "ppo-lag":
        config = ppo_lag_config(**learner_settings)
    else:  # the settings only size the callback's episode window for PPO (same curves as PPO-Lag)
        from crowdgrid.policies.fast_learner import FastPPOTorchLearner
        from crowdgrid.policies.lagrange import lagrange_settings

        config = (
            PPOConfig()
            .callbacks(EpisodeCostCallback)
            .learners(
                learner_class=FastPPOTorchLearner, learner_config_dict=lagrange_settings(learner_settings)
            )
        )
    module_class = _resolve_class(preset.module)
    robot_spec = RLModuleSpec(module_class=module_class, model_config=dict(preset.model_config))
    multi_agent = bool(env_cfg.get("multi_agent"))
    config = (
        config.environment(env_id, env_config=env_cfg)
        .env_runners(
            num_env_runners=preset.num_env_runners,
            num_envs_per_env_runner=preset.num_envs_per_env_runner,
            **({} if multi_agent else {"gym_env_vectorize_mode": "vector_entry_point"}),
        )
        .learners(num_learners=0)
        .training(
            train_batch_size_per_learner=preset.train_batch_size,
            minibatch_size=preset.minibatch_size,
            num_epochs=preset.num_epochs,
            lr=preset.lr,
            gamma=preset.gamma,
            lambda_=preset.lambda_,
            clip_param=preset.clip_param,
            entropy_coeff=preset.entropy_coeff,
            vf_loss_coeff=preset.vf_loss_coeff,
            vf_clip_param=preset.vf_clip_param,
            grad_clip=preset.grad_clip,
            use_kl_loss=preset.use_kl_loss,
        )
        .debugging(seed=seed)
        .reporting(metrics_num_episodes_for_smoothing=100)
    )
    if not multi_agent and getattr(module_class, "INFERENCE_WITHOUT_TIME_RANK", False):
        # RLlib's env-to-module pipeline minus AddTimeDimToBatchAndZeroPad, which expands every leaf of
        # every sub-env's observation one by one (and RemoveSingleTsTimeRankFromBatch squeezes them back):
        # the module takes [B, ...] at inference instead.
        config = config.env_runners(
            add_default_connectors_to_env_to_module_pipeline=False,
            env_to_module_connector=env_to_module_without_time_rank,
        )
    if spec.family == "crowd":
        # The crowd action space is Box(-inf, inf): RLlib's unsquash/clip are the identity on it, done per
        # sub-env and action; the env norm-clips over-long actions itself.
        config = config.environment(normalize_actions=False, clip_actions=False)
    if multi_agent:
        from crowdgrid.policies.modules import RandomMaskedModule
        from crowdgrid.policies.registration import make_env

        probe = make_env(env_id, env_cfg)
        others = [a for a in probe.possible_agents if not str(a).startswith("robot")]
        probe.close()
        specs = {"robot": robot_spec}
        if others:
            specs["scripted"] = RLModuleSpec(module_class=RandomMaskedModule)
        config = config.multi_agent(
            policies=set(specs),
            policy_mapping_fn=_policy_mapping,
            policies_to_train=["robot"],
        ).rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs=specs))
    else:
        config = config.rl_module(rl_module_spec=robot_spec)
    if preset.evaluation_episodes > 0:
        from ray.rllib.algorithms.algorithm_config import AlgorithmConfig

        config = config.evaluation(
            evaluation_interval=preset.evaluation_interval,
            evaluation_num_env_runners=0,
            evaluation_duration=preset.evaluation_episodes,
            evaluation_duration_unit="episodes",
            evaluation_config=AlgorithmConfig.overrides(explore=False),
        )
    return config


def env_to_module_without_time_rank(env: Any = None, spaces: Any = None, device: Any = None) -> list[Any]:
    """RLlib's default single-agent env-to-module connectors without the time-rank one (see build_config)."""
    from ray.rllib.connectors.env_to_module import (
        AddObservationsFromEpisodesToBatch,
        AddStatesFromEpisodesToBatch,
        BatchIndividualItems,
        NumpyToTensor,
    )

    return [
        AddObservationsFromEpisodesToBatch(),
        AddStatesFromEpisodesToBatch(),
        BatchIndividualItems(multi_agent=False),
        NumpyToTensor(device=device),
    ]


def _policy_mapping(agent_id: Any, episode: Any = None, **kwargs: Any) -> str:
    return "robot" if str(agent_id).startswith("robot") else "scripted"


def _get(d: Any, *keys: str, default: float = math.nan) -> float:
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return default
        d = d[k]
    try:
        return float(d)
    except (TypeError, ValueError):
        return default


def flatten_result(result: dict[str, Any]) -> dict[str, float]:
    """The :data:`METRIC_COLUMNS` of one ``algo.train()`` result (NaN where absent)."""
    env = result.get("env_runners", {})
    learners = result.get("learners", {})
    module_ids = [m for m in learners if m != "__all_modules__"]
    mod = learners.get("robot") or (learners.get(module_ids[0]) if module_ids else {}) or {}
    timers = result.get("timers", {})
    iter_s = _get(result, "time_this_iter_s")
    row = {
        "iteration": _get(result, "training_iteration"),
        "timesteps": _get(result, "num_env_steps_sampled_lifetime"),
        "episodes": _get(env, "num_episodes_lifetime"),
        "return_mean": _get(env, "episode_return_mean"),
        "episode_len_mean": _get(env, "episode_len_mean"),
        "success": _get(env, "episode_success"),
        "illegal": _get(env, "episode_illegal"),
        "collisions": _get(env, "episode_collisions"),
        "cost": _get(env, "episode_cost"),
        "lambda": _get(learners, "__all_modules__", "lagrange_multiplier"),
        "cvf_loss": _get(mod, "cvf_loss"),
        "vf_loss": _get(mod, "vf_loss"),
        "policy_loss": _get(mod, "policy_loss"),
        "entropy": _get(mod, "entropy"),
        "iter_s": iter_s,
        "sample_s": _get(timers, "env_runner_sampling_timer"),
        "learn_s": _get(timers, "learner_update_timer"),
        "steps_per_s": _get(env, "num_env_steps_sampled") / iter_s if iter_s and iter_s > 0 else math.nan,
    }
    return row


def format_progress(row: dict[str, float]) -> str:
    """One progress line: timesteps, return, success, cost, λ, steps/s (sampling / learning seconds)."""

    def f(v: float, spec: str) -> str:
        return "n/a" if not math.isfinite(v) else format(v, spec)

    return (
        f"iter {int(row['iteration']):4d} | steps {int(row['timesteps']):>9,d} | "
        f"return {f(row['return_mean'], '6.3f')} | success {f(row['success'], '5.3f')} | "
        f"illegal {f(row['illegal'], '5.3f')} | cost {f(row['cost'], '6.3f')} | "
        f"λ {f(row['lambda'], '6.3f')} | "
        f"{f(row['steps_per_s'], ',.0f')} steps/s (sample {f(row['sample_s'], '.2f')} s, "
        f"learn {f(row['learn_s'], '.2f')} s)"
    )


@dataclass
class TrainResult:
    """What :func:`train` leaves behind."""

    output: Path
    """Run directory (``preset.yaml``, ``run.json``, ``metrics.csv``, ``tb/``, ``checkpoints/``)."""
    checkpoint: Path
    """The final checkpoint (``checkpoints/final``)."""
    rows: list[dict[str, float]] = field(default_factory=list)
    """One :func:`flatten_result` row per iteration of this call."""
    wall_s: float = 0.0
    """Wall time of the training loop [s]."""


class _TensorBoard:
    def __init__(self, logdir: Path) -> None:
        try:
            from torch.utils.tensorboard import SummaryWriter

            self.writer: Any = SummaryWriter(str(logdir))
        except ImportError:  # tensorboard is in the rllib extra; stay usable without it
            self.writer = None

    def log(self, row: dict[str, float]) -> None:
        if self.writer is None:
            return
        step = int(row["timesteps"]) if math.isfinite(row["timesteps"]) else int(row["iteration"])
        for k, v in row.items():
            if k not in ("iteration", "timesteps") and math.isfinite(v):
                self.writer.add_scalar(f"crowdgrid/{k}", v, step)
        self.writer.flush()

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


def _default_output(env_id: str, algo: str, preset: str, seed: int | None) -> Path:
    name = env_id.split("/")[-1]
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return Path("runs") / f"{name}-{algo}-{preset}-s{seed}-{stamp}"


def train(
    env_id: str,
    algo: str = "ppo",
    preset: Preset | str | None = None,
    *,
    stop_timesteps: int | None = None,
    seed: int | None = 0,
    output: str | Path | None = None,
    resume: str | Path | None = None,
    address: str | None = None,
    num_cpus: int | None = None,
    env_config: dict[str, Any] | None = None,
    stop_seconds: float | None = None,
    progress: TextIO | bool | None = True,
    on_iteration: Callable[[dict[str, float]], None] | None = None,
) -> TrainResult:
    """Train to ``stop_timesteps`` env steps in total (or ``stop_seconds`` of wall time); see the module."""
    get_spec(env_id)
    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
    if progress is True:  # resolved now, not at import (tests and notebooks swap sys.stdout)
        progress = sys.stdout
    elif progress is False:
        progress = None
    if resume is not None:
        resume = Path(resume)
        if not (resume / "rllib_checkpoint.json").exists():
            raise ValueError(f"resume: {resume} is not an RLlib checkpoint (no rllib_checkpoint.json)")
    if preset is None:  # a resumed run keeps the preset saved next to its checkpoints
        saved = resume.parent.parent / "preset.yaml" if resume is not None else None
        preset_obj = load_preset(saved) if saved is not None and saved.exists() else get_preset("grid")
    else:
        preset_obj = get_preset(preset) if isinstance(preset, str) else preset
    stop = preset_obj.stop_timesteps if stop_timesteps is None else int(stop_timesteps)
    if stop < 0:
        raise ValueError(f"stop_timesteps must be >= 0, got {stop}")
    out = Path(output) if output else _default_output(env_id, algo, preset_obj.name, seed)
    out.mkdir(parents=True, exist_ok=True)
    save_preset(preset_obj, out / "preset.yaml")
    (out / "run.json").write_text(
        json.dumps(
            {
                "env_id": env_id,
                "algo": algo,
                "preset": preset_obj.name,
                "seed": seed,
                "stop_timesteps": stop,
                "env_config": env_config or {},
                "resume": str(resume) if resume else None,
            },
            indent=2,
        )
    )

    ensure_ray(address, num_cpus)
    from crowdgrid.policies.registration import register_rllib

    register_rllib()
    config = build_config(env_id, algo, preset_obj, seed, env_config)
    import torch

    torch.set_num_threads(preset_obj.torch_threads)
    algorithm = config.build_algo()
    if resume is not None:
        algorithm.restore_from_path(str(Path(resume).resolve()))

    csv_path = out / "metrics.csv"
    new_file = resume is None or not csv_path.exists()  # a fresh run starts a fresh CSV
    tb = _TensorBoard(out / "tb")
    rows: list[dict[str, float]] = []
    ckpt_dir = out / "checkpoints"
    t0 = time.perf_counter()
    timesteps = _lifetime_steps(algorithm)
    try:
        with csv_path.open("w" if new_file else "a", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(METRIC_COLUMNS))
            if new_file:
                writer.writeheader()
            while timesteps < stop:
                if stop_seconds is not None and time.perf_counter() - t0 >= stop_seconds:
                    break
                result = algorithm.train()
                row = flatten_result(result)
                timesteps = row["timesteps"]
                rows.append(row)
                writer.writerow(row)
                fh.flush()
                tb.log(row)
                if on_iteration is not None:
                    on_iteration(row)
                if progress is not None:
                    print(format_progress(row), file=progress, flush=True)
                it = int(row["iteration"])
                if preset_obj.checkpoint_every and it % preset_obj.checkpoint_every == 0:
                    algorithm.save_to_path(str((ckpt_dir / f"iter_{it:06d}").resolve()))
        final = (ckpt_dir / "final").resolve()
        algorithm.save_to_path(str(final))
    finally:
        tb.close()
        algorithm.stop()
    return TrainResult(output=out, checkpoint=final, rows=rows, wall_s=time.perf_counter() - t0)


def _lifetime_steps(algorithm: Any) -> float:
    from ray.rllib.utils.metrics import ENV_RUNNER_RESULTS, NUM_ENV_STEPS_SAMPLED_LIFETIME

    v = algorithm.metrics.peek((ENV_RUNNER_RESULTS, NUM_ENV_STEPS_SAMPLED_LIFETIME), default=0)
    try:
        return float(v)
    except (TypeError, ValueError):
        return 0.0
