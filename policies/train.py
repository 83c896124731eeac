"""Build and run RLlib training for any registered env: masked PPO or PPO-Lagrangian, here or on a cluster.

:func:`build_config` turns (env ID, algorithm, :class:`~crowdgrid.policies.presets.Preset`, seed) into an
``AlgorithmConfig`` on the new API stack: robot-only training by default through the batched VectorEnv
(``gym_env_vectorize_mode="vector_entry_point"``), or — with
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
        _start_reaper()


def _start_reaper() -> None:
    """End this session's Ray processes if the driver dies without ``ray.shutdown`` (e.g. SIGKILL)."""
    try:
        import ray

        session_dir = ray._private.worker.global_worker.node.get_session_dir_path()
    except Exception:  # private API: without it there is no watchdog, training is unaffected
        return
    from crowdgrid.policies.ray_reaper import start

    start(session_dir)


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
        # RLlib must neither unsquash nor clip: the env norm-clips over-long actions itself, and the module's
        # Gaussian acts in m/s. With bounded_actions (Box(-v_pref, v_pref)) RLlib would otherwise rescale
        # [-1, 1] to the box; with Box(-inf, inf) both were the identity. Same training either way.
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


_UNSET: Any = object()


def check_writable(folder: Path) -> None:
    """``ValueError`` unless ``folder`` can be created (or exists) and written: a probe file is created and
    removed in its nearest existing ancestor, so nothing is left behind."""
    import tempfile

    probe = Path(folder).absolute()
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir():
        raise ValueError(f"output {str(folder)!r}: {probe} is not a directory")
    try:
        fd, name = tempfile.mkstemp(prefix=".crowdgrid-probe-", dir=probe)
        os.close(fd)
        os.unlink(name)
    except OSError as exc:
        raise ValueError(f"output {str(folder)!r}: {probe} is not writable ({exc.strerror or exc})") from None


@dataclass
class RunPlan:
    """Everything :func:`train` needs, resolved and checked before Ray starts (see :func:`plan_run`)."""

    env_id: str
    algo: str
    preset: Preset
    seed: int | None
    env_config: dict[str, Any]
    output: Path
    stop: int
    resume: Any = None  # runs.CheckpointInfo | None
    resumed: bool = False
    run: dict[str, Any] = field(default_factory=dict)


def plan_run(
    env_id: str | None,
    algo: str | None = None,
    preset: Preset | str | None = None,
    *,
    stop_timesteps: int | None = None,
    seed: Any = _UNSET,
    output: str | Path | None = None,
    resume: str | Path | None = None,
    env_config: dict[str, Any] | None = None,
    lagrange: dict[str, Any] | None = None,
    overwrite: bool = False,
) -> RunPlan:
    """Resolve a training call without side effects; ``ValueError`` (one line) on any bad or conflicting
    argument. With ``resume`` (a run directory or a checkpoint in one) env ID, algorithm, preset, seed,
    env overrides and output folder come from its ``run.json`` / ``preset.yaml``; an explicit argument that
    differs is refused. The env config is validated by building the env once (no Ray)."""
    from crowdgrid.policies import runs
    from crowdgrid.policies.registration import make_env

    info = None
    run: dict[str, Any] = {}
    if resume is not None:
        run_dir, info = runs.resolve_resume(resume)
        run = runs.load_run(run_dir)
        given = {
            "env_id": env_id,
            "algo": algo,
            "seed": None if seed is _UNSET else seed,
            "env_config": env_config or None,
        }
        for key, value in given.items():
            if value is not None and value != run[key]:
                flag = {"env_id": "env ID", "env_config": "--set"}.get(key, f"--{key}")
                raise ValueError(
                    f"{flag} {value!r} conflicts with the resumed run's {run[key]!r} "
                    f"({run_dir / 'run.json'}); drop it to continue the run as it was"
                )
        if preset is not None:
            name = preset if isinstance(preset, str) else preset.name
            if name != run["preset"]:
                raise ValueError(f"--preset {name!r} conflicts with the resumed run's {run['preset']!r}")
        if lagrange:
            raise ValueError("--lagrange conflicts with --resume: the run's settings are in its preset.yaml")
        if output is not None and Path(output).resolve() != run_dir.resolve():
            raise ValueError(f"--output {str(output)!r} conflicts with the resumed run's folder {run_dir}")
        saved = run_dir / "preset.yaml"
        preset_obj = load_preset(saved) if saved.exists() else get_preset(run["preset"])
        env_id, algo, seed, env_config = run["env_id"], run["algo"], run["seed"], dict(run["env_config"])
        out = run_dir
    else:
        if env_id is None:
            raise ValueError("train needs an env ID (or --resume RUN_DIR)")
        algo = "ppo" if algo is None else algo
        seed = 0 if seed is _UNSET else seed
        preset_obj = (
            get_preset("grid")
            if preset is None
            else get_preset(preset)
            if isinstance(preset, str)
            else preset
        )
        if lagrange:
            preset_obj = preset_obj.replace(lagrange={**preset_obj.lagrange, **lagrange})
        env_config = dict(env_config or {})
        out = Path(output) if output else _default_output(env_id, algo, preset_obj.name, seed)
        if (out / "run.json").exists() and not overwrite:
            raise ValueError(
                f"output {str(out)!r} already holds a run; continue it with --resume {out}, or choose "
                "another --output"
            )
    get_spec(env_id)
    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
    stop = preset_obj.stop_timesteps if stop_timesteps is None else int(stop_timesteps)
    if stop < 0:
        raise ValueError(f"stop_timesteps must be >= 0, got {stop}")
    probe = make_env(env_id, {**preset_obj.env_config, **env_config})  # ValueError naming the field
    probe.close()
    check_writable(out)
    return RunPlan(env_id, algo, preset_obj, seed, env_config, out, stop, info, resume is not None, run)


def train(
    env_id: str | None,
    algo: str | None = None,
    preset: Preset | str | None = None,
    *,
    stop_timesteps: int | None = None,
    seed: Any = _UNSET,
    output: str | Path | None = None,
    resume: str | Path | None = None,
    address: str | None = None,
    num_cpus: int | None = None,
    env_config: dict[str, Any] | None = None,
    stop_seconds: float | None = None,
    progress: TextIO | bool | None = True,
    on_iteration: Callable[[dict[str, float]], None] | None = None,
    checkpoint_every: int | None = None,
    checkpoint_seconds: float | None = 300.0,
    keep_checkpoints: int = 3,
    lagrange: dict[str, Any] | None = None,
    handle_signals: bool = False,
    overwrite: bool = False,
) -> TrainResult:
    """Train to ``stop_timesteps`` env steps in total (or ``stop_seconds`` of wall time); see the module.

    Checkpoints go to ``<output>/checkpoints/iter_NNNNNN`` every ``checkpoint_every`` iterations (default:
    the preset's) and whenever ``checkpoint_seconds`` of wall time passed since the last one, atomically
    (:mod:`crowdgrid.policies.runs`); the newest ``keep_checkpoints`` are kept, and ``final`` at the end.
    ``resume`` continues a run directory (or a checkpoint in one) from its newest complete checkpoint, with
    everything ``run.json`` records; ``metrics.csv`` is cut back to that iteration and continues.
    ``handle_signals``: SIGINT / SIGTERM finish the current iteration, write ``final`` and raise
    :class:`TrainingInterrupted` (the CLI turns it into exit status 130 / 143). An ``output`` that already
    holds a run is refused unless ``overwrite`` (then its checkpoints and metrics are replaced)."""
    from crowdgrid.policies import runs

    if progress is True:  # resolved now, not at import (tests and notebooks swap sys.stdout)
        progress = sys.stdout
    elif progress is False:
        progress = None
    plan = plan_run(
        env_id, algo, preset, stop_timesteps=stop_timesteps, seed=seed, output=output, resume=resume,
        env_config=env_config, lagrange=lagrange, overwrite=overwrite,
    )  # fmt: skip
    if checkpoint_every is not None and (not isinstance(checkpoint_every, int) or checkpoint_every < 0):
        raise ValueError(f"checkpoint_every must be an int >= 0, got {checkpoint_every!r}")
    if keep_checkpoints < 1:
        raise ValueError(f"keep_checkpoints must be >= 1, got {keep_checkpoints!r}")
    every = plan.preset.checkpoint_every if checkpoint_every is None else checkpoint_every
    preset_obj, out = plan.preset, plan.output

    ensure_ray(address, num_cpus)
    from crowdgrid.policies.registration import register_rllib

    register_rllib()
    config = build_config(plan.env_id, plan.algo, preset_obj, plan.seed, plan.env_config)
    import torch

    torch.set_num_threads(preset_obj.torch_threads)
    algorithm = config.build_algo()
    fresh_dir = not out.exists()
    try:
        restored = (
            runs.restore_newest(algorithm.restore_from_path, out / "checkpoints", plan.resume)
            if plan.resumed
            else None
        )
        if not plan.resumed and (out / "run.json").exists():  # overwrite: the old run's outputs go
            import shutil

            for name in ("checkpoints", "tb"):
                shutil.rmtree(out / name, ignore_errors=True)
            for name in ("metrics.csv", "run.json", "preset.yaml"):
                (out / name).unlink(missing_ok=True)
        out.mkdir(parents=True, exist_ok=True)
        save_preset(preset_obj, out / "preset.yaml")
        run = plan.run or {
            "env_id": plan.env_id,
            "algo": plan.algo,
            "preset": preset_obj.name,
            "seed": plan.seed,
            "env_config": plan.env_config,
            "calls": [],
        }
        run["stop_timesteps"] = plan.stop
        run["calls"].append(
            runs.new_call(
                stop_timesteps=plan.stop,
                resumed_from=str(restored.path) if restored else None,
                start_iteration=restored.iteration if restored else 0,
            )
        )
        runs.write_run(out, run)
    except BaseException:
        algorithm.stop()
        if fresh_dir:
            import shutil

            shutil.rmtree(out, ignore_errors=True)  # no partial outputs of a call that never trained
        raise

    csv_path = out / "metrics.csv"
    runs.truncate_metrics(csv_path, restored.iteration if restored else 0, list(METRIC_COLUMNS))
    tb = _TensorBoard(out / "tb")
    rows: list[dict[str, float]] = []
    ckpt_dir = out / "checkpoints"
    t0 = time.perf_counter()
    last_ckpt = t0
    timesteps = _lifetime_steps(algorithm)
    stop_signal: list[int] = []
    previous = _install_signals(stop_signal) if handle_signals else {}

    def checkpoint(name: str, row_it: int) -> Path:
        path = runs.write_checkpoint(algorithm.save_to_path, ckpt_dir, name, row_it, timesteps)
        if name != "final":
            runs.prune_checkpoints(ckpt_dir, keep_checkpoints)
        return path.resolve()

    it = int(restored.iteration) if restored else 0
    try:
        with csv_path.open("a", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(METRIC_COLUMNS))
            while timesteps < plan.stop and not stop_signal:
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
                now = time.perf_counter()
                due_time = checkpoint_seconds is not None and now - last_ckpt >= checkpoint_seconds
                if (every and it % every == 0) or due_time:
                    checkpoint(f"iter_{it:06d}", it)
                    last_ckpt = time.perf_counter()
        final = checkpoint("final", it)
    finally:
        _restore_signals(previous)
        tb.close()
        algorithm.stop()
    if stop_signal:
        raise TrainingInterrupted(stop_signal[0], final)
    return TrainResult(output=out, checkpoint=final, rows=rows, wall_s=time.perf_counter() - t0)


class TrainingInterrupted(Exception):  # noqa: N818 (a stop, not an error)
    """SIGINT / SIGTERM stopped :func:`train`; the final checkpoint was written."""

    def __init__(self, signum: int, checkpoint: Path) -> None:
        super().__init__(f"stopped by signal {signum}; checkpoint written to {checkpoint}")
        self.signum = signum
        self.checkpoint = checkpoint


def _install_signals(flag: list[int]) -> dict[int, Any]:
    import signal

    def handler(signum: int, frame: Any) -> None:
        if flag:  # a second signal: stop now (the newest complete checkpoint stays)
            raise KeyboardInterrupt
        flag.append(signum)
        print(f"crowdgrid: signal {signum}: finishing this iteration, then writing the final checkpoint",
              file=sys.stderr, flush=True)  # fmt: skip

    previous = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        previous[sig] = signal.signal(sig, handler)
    return previous


def _restore_signals(previous: dict[int, Any]) -> None:
    import signal

    for sig, handler in previous.items():
        signal.signal(sig, handler)


def _lifetime_steps(algorithm: Any) -> float:
    from ray.rllib.utils.metrics import ENV_RUNNER_RESULTS, NUM_ENV_STEPS_SAMPLED_LIFETIME

    v = algorithm.metrics.peek((ENV_RUNNER_RESULTS, NUM_ENV_STEPS_SAMPLED_LIFETIME), default=0)
    try:
        return float(v)
    except (TypeError, ValueError):
        return 0.0
