"""``crowdgrid ablate``: a grid-world ablation as one Ray Tune experiment, evaluated, tabulated and plotted.

The study is a list of *settings* (values of env fields, preset fields, PPO-Lagrangian settings or ``algo``)
times ``seeds`` training seeds; each (setting, seed) is one Tune trial that runs
:func:`crowdgrid.policies.train.train` and then a greedy evaluation of its final checkpoint
(:func:`crowdgrid.policies.evaluate.evaluate_policy`) on the same held-out reset seeds for every trial
(``EVAL_SEED0 …``, ``eval_episodes`` of them). Without ``--grid`` the settings are the six of the
construction-site paper's results section (Figs 4–7): the site without the obstacle with p_h ∈ {0, 0.3},
and the site with the waypoint obstacle with (p_h, p_o) ∈ {0, 0.3}²; 40-step limit, rewards +1 / −0.01 /
−0.05 (the env defaults). ``--grid`` axes are crossed (Cartesian product); combinations in which a field
has no effect (``p_o`` without the obstacle) are dropped with a note.

Outputs in ``DIR``:

* ``results.csv`` / ``results.md``: one row per setting (its field values as columns) with success, illegal
  moves, collisions, cost, return and steps to connect. ``±``: the 95 % Student-t interval over the seeds'
  means (each mean from ``eval_episodes`` greedy episodes); ``[low, high]``: the 95 % interval over the
  pooled episodes (Wilson for success), which only reflects evaluation noise.
* ``curves.png``: mean episode reward and illegal moves per episode against env steps (training
  metrics, RLlib's mean over the last 100 episodes), one colour per setting, mean ± 95 % t-interval over
  seeds, reward left and illegal moves right as in the paper; one row with the full range, one with
  outliers ignored in the chart scaling (Tukey's fences, 1.5 IQR), per obstacle value when it varies.
* ``study.json`` (what was asked), ``runs/<setting>-seed<S>/`` (each trial's run folder: ``run.json``,
  ``preset.yaml``, ``metrics.csv``, ``checkpoints/``, ``evaluation.csv`` with one row per episode,
  ``trial.json`` naming the Ray node and process that ran it) and
  ``tune/`` (Tune's experiment state).

**Resume.** Running the same command again with the same ``DIR`` restores the experiment with
``Tuner.restore``: finished trials are kept, unfinished and failed ones rerun, and a rerun trial continues
from its run folder's newest checkpoint. A different study in the same ``DIR`` is refused.

**Clusters.** ``--address`` connects to a running Ray cluster; each trial asks for one CPU, so trials spread
over the nodes. Trials write their run folders straight into ``DIR``, and the Tune driver writes the
experiment state there (Ray Tune ≥ 2.7 copies no trial folders between nodes), so ``DIR`` must be storage
that every node reads and writes at the same path: one machine, or a shared file system such as NFS.
Ray checks this when the experiment starts (a marker file written by the driver must be visible to each
trial) and fails the trial otherwise. The driver then reads every trial's ``metrics.csv`` and
``evaluation.csv`` from ``DIR``.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import itertools
import json
import math
import os
import sys
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from crowdgrid.envs.atomic import atomic_path, write_text_atomic
from crowdgrid.envs.registry import get_spec
from crowdgrid.envs.stats import Estimate, mean_ci, proportion_ci
from crowdgrid.policies.lagrange import LAGRANGE_DEFAULTS, lagrange_settings
from crowdgrid.policies.presets import Preset, get_preset

__all__ = [
    "DEFAULT_PRESET",
    "DEFAULT_SETTINGS",
    "DEFAULT_STOP_TIMESTEPS",
    "EVAL_SEED0",
    "AblationFailed",
    "Study",
    "ablate",
    "allowed_fields",
    "plan_study",
    "summarize",
]

DEFAULT_SETTINGS: tuple[dict[str, Any], ...] = (
    {"obstacle": False, "p_h": 0.0, "p_o": 0.0},
    {"obstacle": False, "p_h": 0.3, "p_o": 0.0},
    {"obstacle": True, "p_h": 0.0, "p_o": 0.0},
    {"obstacle": True, "p_h": 0.0, "p_o": 0.3},
    {"obstacle": True, "p_h": 0.3, "p_o": 0.0},
    {"obstacle": True, "p_h": 0.3, "p_o": 0.3},
)
"""The construction-site paper's six settings (its Figs 4–5: no obstacle; Figs 6–7: moving obstacle)."""

DEFAULT_PRESET = "grid-v3"
"""Masked PPO on the robot-centred view: the grid preset that learns the local avoidance rule fastest
(``docs/results/grid-training.md``)."""

DEFAULT_STOP_TIMESTEPS = 300_000
"""Training budget per trial [env steps] of the default study (18 trials fit 45 min on 2 free cores)."""

EVAL_SEED0 = 10_000
"""First held-out reset seed of the evaluation: every trial plays reset seeds EVAL_SEED0 … + episodes − 1."""

EVAL_COLUMNS = ("seed", "success", "steps", "illegal", "collisions", "masked_moves", "return", "cost")
"""Columns of each trial's ``evaluation.csv`` (one row per greedy episode)."""

_METRICS = (
    ("success", "success"),
    ("illegal", "illegal / episode"),
    ("collisions", "collisions / episode"),
    ("cost", "cost / episode"),
    ("return", "return"),
    ("steps_to_connect", "steps to connect"),
)
_PRESET_AXES_EXCLUDED = frozenset(
    {"name", "description", "family", "module", "env_config", "model_config", "lagrange", "stop_timesteps"}
)


class AblationFailed(RuntimeError):  # noqa: N818 (a study outcome, named like TrainingInterrupted)
    """Some trials failed; ``lines`` holds one ``setting: first error line`` per failed trial."""

    def __init__(self, lines: Sequence[str]) -> None:
        super().__init__(f"{len(lines)} trial(s) failed")
        self.lines = list(lines)


@dataclass(frozen=True)
class Study:
    """A planned ablation: everything the trials need, validated (see :func:`plan_study`)."""

    env_id: str
    algo: str
    preset: Preset
    settings: list[dict[str, Any]]
    seeds: int
    stop_timesteps: int
    eval_episodes: int
    output: Path
    skipped: list[str] = field(default_factory=list)
    """Notes on grid combinations dropped because a field has no effect in them."""

    def trials(self) -> list[dict[str, Any]]:
        """One ``{"setting": ..., "seed": ...}`` per trial, setting-major."""
        return [{"setting": dict(s), "seed": seed} for s in self.settings for seed in range(self.seeds)]

    def spec(self) -> dict[str, Any]:
        """What identifies the study (``study.json``): a rerun with another spec is refused."""
        return {
            "env_id": self.env_id,
            "algo": self.algo,
            "preset": _plain(self.preset.to_dict()),
            "settings": _plain(self.settings),
            "seeds": self.seeds,
            "stop_timesteps": self.stop_timesteps,
            "eval_episodes": self.eval_episodes,
            "eval_seed0": EVAL_SEED0,
        }


def _plain(value: Any) -> Any:
    return json.loads(json.dumps(value, default=str))


def allowed_fields(env_id: str) -> dict[str, str]:
    """Every name a ``--grid`` axis may take for ``env_id``: name → ``"env"``, ``"preset"``,
    ``"lagrange"`` or ``"algo"``."""
    family = get_spec(env_id).family
    if family == "gridworld":
        from crowdgrid.gridworld.config import GridConfig as Config
    else:
        from crowdgrid.envs.config import CrowdConfig as Config
    names: dict[str, str] = {f.name: "env" for f in dataclasses.fields(Config) if f.name != "render_mode"}
    for f in dataclasses.fields(Preset):
        if f.name not in _PRESET_AXES_EXCLUDED and f.name not in ("num_env_runners",):
            names.setdefault(f.name, "preset")
    for key in LAGRANGE_DEFAULTS:
        names.setdefault(key, "lagrange")
    names["algo"] = "algo"
    return names


def setting_preset(preset: Preset, setting: Mapping[str, Any]) -> Preset:
    """``preset`` with ``setting`` routed to its own fields, its Lagrangian settings and its env config, as
    ``crowdgrid sweep`` routes overrides (:func:`crowdgrid.policies.sweep.apply_overrides`); ``algo`` is
    not a preset field and is left out."""
    from crowdgrid.policies.sweep import apply_overrides

    return apply_overrides(preset, {k: v for k, v in setting.items() if k != "algo"})[0]


def _check_env(env_id: str, env_config: Mapping[str, Any]) -> list[str]:
    """Build the env once (``ValueError`` naming a bad field); return its "has no effect" warnings."""
    from crowdgrid.policies.registration import make_env

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        make_env(env_id, dict(env_config)).close()
    return [str(w.message) for w in caught if "has no effect" in str(w.message)]


def plan_study(
    env_id: str,
    grid: Mapping[str, Sequence[Any]] | None = None,
    *,
    algo: str = "ppo",
    preset: str | Preset = DEFAULT_PRESET,
    seeds: int = 3,
    stop_timesteps: int | None = None,
    eval_episodes: int = 200,
    output: str | Path = "runs/ablate",
) -> Study:
    """Validate every name and value and expand the grid, without starting Ray; ``ValueError`` (one line,
    naming the field and what it allows) on bad input. ``grid=None`` or ``{}``: :data:`DEFAULT_SETTINGS`."""
    from crowdgrid.policies.train import ALGOS, check_writable

    spec = get_spec(env_id)
    if algo not in ALGOS:
        raise ValueError(f"--algo must be one of {', '.join(ALGOS)}, got {algo!r}")
    preset_obj = get_preset(preset) if isinstance(preset, str) else preset
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
        raise ValueError(f"--seeds must be an int >= 1, got {seeds!r}")
    if isinstance(eval_episodes, bool) or not isinstance(eval_episodes, int) or eval_episodes < 1:
        raise ValueError(f"--eval-episodes must be an int >= 1, got {eval_episodes!r}")
    stop = DEFAULT_STOP_TIMESTEPS if stop_timesteps is None else int(stop_timesteps)
    if stop < 1:
        raise ValueError(f"--stop-timesteps must be >= 1, got {stop}")
    kinds = allowed_fields(env_id)
    if not grid:
        if spec.family != "gridworld":
            raise ValueError(
                "the default grid is the grid world's p_h/p_o study: give --grid for a crowd env"
            )
        axes_settings = [dict(s) for s in DEFAULT_SETTINGS]
    else:
        for key, values in grid.items():
            if key not in kinds:
                groups = {
                    k: sorted(n for n, v in kinds.items() if v == k) for k in ("env", "preset", "lagrange")
                }
                raise ValueError(
                    f"--grid {key}: unknown field; allowed: env fields {', '.join(groups['env'])}; preset "
                    f"fields {', '.join(groups['preset'])}; PPO-Lagrangian settings "
                    f"{', '.join(groups['lagrange'])}; algo"
                )
            if not values:
                raise ValueError(f"--grid {key}: give at least one value")
            if len(set(map(repr, values))) != len(values):
                raise ValueError(f"--grid {key}: repeated value in {list(values)}")
        axes_settings = [dict(zip(grid, combo)) for combo in itertools.product(*grid.values())]
    settings: list[dict[str, Any]] = []
    skipped: list[str] = []
    for setting in axes_settings:
        for key, value in setting.items():  # one value at a time: the message names the culprit
            _check_value(env_id, preset_obj, kinds, key, value)
        p = setting_preset(preset_obj, setting)
        notes = _check_env(env_id, p.env_config)
        if notes:
            skipped.append(f"{_label(setting)} ({'; '.join(notes)})")
            continue
        settings.append(setting)
    if not settings:
        raise ValueError("every --grid combination has a field without effect: " + "; ".join(skipped))
    out = Path(output)
    check_writable(out)
    return Study(env_id, algo, preset_obj, settings, seeds, stop, eval_episodes, out, skipped)


def _check_value(env_id: str, preset: Preset, kinds: Mapping[str, str], key: str, value: Any) -> None:
    from crowdgrid.policies.train import ALGOS

    kind = kinds[key]
    try:
        if kind == "algo":
            if value not in ALGOS:
                raise ValueError(f"algo must be one of {', '.join(ALGOS)}")
        elif kind == "lagrange":
            from crowdgrid.policies.lagrange import LagrangeMultiplier

            LagrangeMultiplier(lagrange_settings({**preset.lagrange, key: value}))
        elif kind == "preset":
            preset.replace(**{key: value})
        else:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                from crowdgrid.policies.registration import make_env

                make_env(env_id, {**preset.env_config, key: value}).close()
    except (ValueError, TypeError) as exc:
        msg = " ".join(str(exc).split())
        raise ValueError(f"--grid {key}={_show(value)}: {msg}") from None


def _show(value: Any) -> str:
    return json.dumps(value) if isinstance(value, (list, dict)) else str(value)


def _label(setting: Mapping[str, Any]) -> str:
    return ", ".join(f"{k}={_show(v)}" for k, v in setting.items()) or "(base)"


def run_name(setting: Mapping[str, Any], seed: int) -> str:
    """Folder name of a trial's run: ``p_h-0.3_p_o-0-seed1`` (a hash replaces over-long names)."""
    text = "_".join(f"{k}-{_show(v)}" for k, v in setting.items()) or "base"
    text = "".join(c if c.isalnum() or c in "-_.=" else "-" for c in text)
    if len(text) > 120:
        text = text[:100] + "-" + hashlib.sha1(text.encode()).hexdigest()[:10]
    return f"{text}-seed{seed}"


# --- the trial (runs in a Ray worker) ---


def _trial(config: dict[str, Any]) -> None:
    from ray import tune

    from crowdgrid.policies.evaluate import ModulePolicy, evaluate_policy
    from crowdgrid.policies.train import train

    base, setting, seed = config["_base"], dict(config["trial"]["setting"]), int(config["trial"]["seed"])
    preset = setting_preset(Preset.from_dict(base["preset"]), setting).replace(num_env_runners=0)
    algo = setting.get("algo", base["algo"])
    run_dir = Path(base["output"]) / "runs" / run_name(setting, seed)
    last: dict[str, float] = {}

    def report(row: dict[str, float]) -> None:
        last.clear()
        last.update({k: v for k, v in row.items() if math.isfinite(v)})
        tune.report(dict(last))

    if (run_dir / "trial.json").is_file() and (run_dir / "evaluation.csv").is_file():
        # finished before the driver was stopped (Tune had not recorded it yet): report, do not redo
        from crowdgrid.policies.evaluate import summarize_grid

        episodes = _read_csv(run_dir / "evaluation.csv")
        metrics = _read_csv(run_dir / "metrics.csv") if (run_dir / "metrics.csv").is_file() else [{}]
        summary = {f"eval_{k}": float(v.mean) for k, v in summarize_grid(episodes).items()}
        final = {k: v for k, v in (metrics[-1] if metrics else {}).items() if math.isfinite(v)}
        tune.report({**final, **{k: v for k, v in summary.items() if math.isfinite(v)}, "evaluated": 1})
        return
    common = dict(stop_timesteps=base["stop_timesteps"], progress=None, on_iteration=report)
    if (run_dir / "run.json").is_file():  # a rerun trial: continue from the run's newest checkpoint
        res = train(None, resume=run_dir, **common)
    else:
        res = train(base["env_id"], algo, preset, seed=seed, output=run_dir, overwrite=True, **common)
    import resource
    import socket
    import time

    import ray

    t0 = time.perf_counter()
    policy = ModulePolicy.from_checkpoint(res.checkpoint)
    seeds = range(EVAL_SEED0, EVAL_SEED0 + int(base["eval_episodes"]))
    ev = evaluate_policy(base["env_id"], policy, env_config=preset.env_config, reset_seeds=seeds)
    usage = resource.getrusage(resource.RUSAGE_SELF)
    record = {
        "node_id": ray.get_runtime_context().get_node_id(),
        "hostname": socket.gethostname(),
        "pid": os.getpid(),
        "setting": setting,
        "seed": seed,
        "train_wall_s": res.wall_s,
        "eval_wall_s": time.perf_counter() - t0,
        "process_cpu_s": usage.ru_utime + usage.ru_stime,  # the trial's process, start-up included
    }  # written last: marks the trial as complete
    _write_csv(
        run_dir / "evaluation.csv", [{k: float(r.get(k, math.nan)) for k in EVAL_COLUMNS} for r in ev.records]
    )
    write_text_atomic(run_dir / "trial.json", json.dumps(record) + "\n")
    summary = {f"eval_{k}": float(v.mean) for k, v in ev.summary.items() if math.isfinite(v.mean)}
    tune.report({**last, **summary, "evaluated": 1})


def _write_csv(path: Path, rows: Sequence[Mapping[str, Any]], columns: Sequence[str] | None = None) -> None:
    columns = list(columns or (rows[0].keys() if rows else EVAL_COLUMNS))
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: r.get(k, "") for k in columns})
    write_text_atomic(path, buf.getvalue())


# --- the driver ---


def _first_error_line(error: BaseException | None) -> str:
    """``Type: first line of the message`` of the innermost cause of a trial's error."""
    if error is None:
        return "(no error recorded)"
    seen = set()
    while id(error) not in seen:
        seen.add(id(error))
        inner = getattr(error, "cause", None) or error.__cause__
        if not isinstance(inner, BaseException):
            break
        error = inner
    lines = [ln.strip() for ln in str(error).splitlines() if ln.strip()]
    name = type(error).__name__
    if lines and lines[0].startswith("ray::"):  # a RayTaskError text: its last line is the exception
        return lines[-1]
    return f"{name}: {lines[0]}" if lines else name


def failed_trials(results: Any) -> list[str]:
    """``setting, seed N: <first error line>`` for each trial of a Tune ``ResultGrid`` that errored."""
    out = []
    for res in results:
        if res.error is None:
            continue
        trial = (res.config or {}).get("trial", {})
        label = f"{_label(trial.get('setting', {}))}, seed {trial.get('seed', '?')}"
        out.append(f"{label}: {_first_error_line(res.error)}")
    return out


def _progress_callback(total: int) -> Any:
    from ray import tune

    class Progress(tune.Callback):
        """One line per finished or failed trial (no state besides ``total``: the callback is pickled)."""

        def _count(self, trials: list[Any], trial: Any) -> int:
            """Trials finished so far, this one included (its status is set after the callback)."""
            return 1 + sum(t.status in ("TERMINATED", "ERROR") for t in trials if t is not trial)

        def _label(self, trial: Any) -> str:
            t = trial.config.get("trial", {})
            return f"{_label(t.get('setting', {}))}, seed {t.get('seed', '?')}"

        def on_trial_complete(self, iteration: int, trials: list[Any], trial: Any, **info: Any) -> None:
            r = trial.last_result or {}
            nan = math.nan
            print(
                f"[{self._count(trials, trial)}/{total}] {self._label(trial)}: "
                f"{int(r.get('timesteps', 0)):,} steps "
                f"in {r.get('time_total_s', nan):.0f} s; greedy eval success "
                f"{r.get('eval_success', nan):.3f}, "
                f"illegal {r.get('eval_illegal_per_episode', nan):.3f} / episode, "
                f"cost {r.get('eval_cost', nan):.3f}",
                flush=True,
            )  # fmt: skip

        def on_trial_error(self, iteration: int, trials: list[Any], trial: Any, **info: Any) -> None:
            try:
                error = trial.get_error()
            except Exception:  # the error file could not be read: say so, the trial still counts
                error = None
            done = self._count(trials, trial)
            print(f"[{done}/{total}] {self._label(trial)}: FAILED: {_first_error_line(error)}", flush=True)

    return Progress()


def _check_study_file(study: Study) -> bool:
    """Write ``study.json`` (first run) or check it matches (rerun); returns whether it existed."""
    path = study.output / "study.json"
    spec = study.spec()
    if path.is_file():
        old = json.loads(path.read_text())
        if old != spec:
            diff = sorted(k for k in set(old) | set(spec) if old.get(k) != spec.get(k))
            raise ValueError(
                f"output {str(study.output)!r} holds another study (it differs in {', '.join(diff)}); "
                "rerun it as it was to resume, or choose another --output"
            )
        return True
    study.output.mkdir(parents=True, exist_ok=True)
    write_text_atomic(path, json.dumps(spec, indent=1) + "\n")
    return False


def ablate(
    study: Study,
    *,
    address: str | None = None,
    num_cpus: int | None = None,
    max_concurrent: int = 0,
    command: str = "",
) -> dict[str, Path]:
    """Run (or resume) ``study`` as a Tune experiment, then write ``results.csv``, ``results.md`` and
    ``curves.png``; returns their paths. :class:`AblationFailed` if a trial failed (no results written)."""
    from ray import tune

    from crowdgrid.policies.train import ensure_ray

    out = study.output.resolve()
    resumed = _check_study_file(study)
    ensure_ray(address, num_cpus)
    trials = study.trials()
    trainable = tune.with_resources(_trial, {"cpu": 1})
    exp = out / "tune"
    saved = os.environ.pop("TUNE_RESULT_DIR", None)  # unused (storage_path wins), but Tune warns about it
    try:
        if resumed and tune.Tuner.can_restore(str(exp)):
            done = sum(
                (out / "runs" / run_name(t["setting"], t["seed"]) / "evaluation.csv").is_file()
                for t in trials
            )
            print(f"resuming the study in {out} ({done} of {len(trials)} trials evaluated)", flush=True)
            tuner = tune.Tuner.restore(str(exp), trainable, resume_unfinished=True, restart_errored=True)
        else:
            base = {
                "env_id": study.env_id,
                "algo": study.algo,
                "preset": study.preset.to_dict(),
                "stop_timesteps": study.stop_timesteps,
                "eval_episodes": study.eval_episodes,
                "output": str(out),
            }
            tuner = tune.Tuner(
                trainable,
                param_space={"_base": base, "trial": tune.grid_search(trials)},
                tune_config=tune.TuneConfig(max_concurrent_trials=max_concurrent or None),
                run_config=tune.RunConfig(
                    storage_path=str(out),
                    name="tune",
                    verbose=0,
                    callbacks=[_progress_callback(len(trials))],
                    failure_config=tune.FailureConfig(max_failures=0),
                ),
            )
        results = tuner.fit()
    finally:
        if saved is not None:
            os.environ["TUNE_RESULT_DIR"] = saved
    failures = failed_trials(results)
    if failures:
        raise AblationFailed(failures)
    return write_outputs(study, command)


# --- summaries, tables, plots ---


def _read_csv(path: Path) -> list[dict[str, float]]:
    with path.open(newline="") as fh:
        return [{k: _float(v) for k, v in row.items()} for row in csv.DictReader(fh)]


def _float(text: str | None) -> float:
    try:
        return float(text) if text not in (None, "") else math.nan
    except ValueError:
        return math.nan


def _trial_data(study: Study) -> list[dict[str, Any]]:
    data = []
    for t in study.trials():
        run = study.output / "runs" / run_name(t["setting"], t["seed"])
        path = run / "evaluation.csv"
        if not path.is_file():
            raise AblationFailed([f"{_label(t['setting'])}, seed {t['seed']}: no evaluation in {run}"])
        metrics = _read_csv(run / "metrics.csv") if (run / "metrics.csv").is_file() else []
        data.append({**t, "episodes": _read_csv(path), "metrics": metrics})
    return data


def _episode_values(episodes: Sequence[Mapping[str, float]], metric: str) -> list[float]:
    if metric == "steps_to_connect":
        return [e["steps"] for e in episodes if e["success"] > 0.5]
    return [e[metric] for e in episodes]


def summarize(study: Study) -> list[dict[str, Any]]:
    """One row per setting: its fields, seeds, episodes and per metric an ``(seed CI, episode CI)`` pair of
    :class:`~crowdgrid.envs.stats.Estimate` (seed CI: t over the seeds' means; episode CI: pooled)."""
    data = _trial_data(study)
    rows = []
    for setting in study.settings:
        trials = [d for d in data if d["setting"] == setting]
        row: dict[str, Any] = {"setting": setting, "seeds": len(trials)}
        row["episodes"] = sum(len(d["episodes"]) for d in trials)
        for metric, _ in _METRICS:
            per_seed = [mean_ci(_episode_values(d["episodes"], metric)).mean for d in trials]
            pooled = [v for d in trials for v in _episode_values(d["episodes"], metric)]
            seed_ci = mean_ci(per_seed) if len(trials) > 1 else Estimate(math.nan, math.nan, math.nan, 1)
            if metric == "success":
                episode_ci = proportion_ci(sum(pooled), len(pooled))
                if seed_ci.n > 1:
                    seed_ci = Estimate(seed_ci.mean, max(0.0, seed_ci.low), min(1.0, seed_ci.high), seed_ci.n)
            else:
                episode_ci = mean_ci(pooled)
            row[metric] = (seed_ci, episode_ci)
        rows.append(row)
    return rows


def _axes(study: Study) -> list[str]:
    keys: list[str] = []
    for s in study.settings:
        keys += [k for k in s if k not in keys]
    return keys


def results_csv(study: Study, rows: Sequence[Mapping[str, Any]]) -> str:
    """CSV: the setting's fields, ``algo``, seeds, episodes, then per metric ``m, m_low, m_high`` (t over
    seeds; empty with one seed) and ``m_episodes_low, m_episodes_high`` (pooled episodes)."""
    axes = _axes(study)
    columns = [*axes, *([] if "algo" in axes else ["algo"]), "seeds", "episodes"]
    for metric, _ in _METRICS:
        columns += [
            metric,
            f"{metric}_low",
            f"{metric}_high",
            f"{metric}_episodes_low",
            f"{metric}_episodes_high",
        ]
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)

    def num(x: float) -> str:
        return "" if not math.isfinite(x) else f"{x:.6g}"

    for r in rows:
        s = r["setting"]
        cells = [_show(s.get(k, "")) for k in axes]
        if "algo" not in axes:
            cells.append(study.algo)
        cells += [str(r["seeds"]), str(r["episodes"])]
        for metric, _ in _METRICS:
            seed_ci, ep = r[metric]
            cells += [num(ep.mean), num(seed_ci.low), num(seed_ci.high), num(ep.low), num(ep.high)]
        writer.writerow(cells)
    return buf.getvalue()


def results_markdown(study: Study, rows: Sequence[Mapping[str, Any]], command: str = "") -> str:
    """The markdown table of :func:`results_csv` with a header saying what the numbers are."""
    axes = _axes(study)
    head = [*axes, "seeds", "episodes", *(name for _, name in _METRICS)]
    lines = [
        f"# Ablation on `{study.env_id}`",
        "",
        f"{'`' + command + '`' if command else ''}".strip(),
        "",
        f"Algorithm `{study.algo}`, preset `{study.preset.name}`, {study.stop_timesteps:,} env steps per "
        f"trial, {study.seeds} training seed(s) per setting. Greedy evaluation of each trial's final "
        f"checkpoint on the reset seeds {EVAL_SEED0}…{EVAL_SEED0 + study.eval_episodes - 1} "
        f"({study.eval_episodes} episodes per trial). Cells: mean ± the 95 % Student-t half-width over the "
        "seeds' means (training variance; none with one seed), then in brackets the 95 % interval over the "
        "pooled episodes (evaluation noise only; Wilson for success).",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for r in rows:
        s = r["setting"]
        cells = [_show(s.get(k, "")) for k in axes] + [str(r["seeds"]), str(r["episodes"])]
        for metric, _ in _METRICS:
            seed_ci, ep = r[metric]
            if not math.isfinite(ep.mean):
                cells.append("n/a")
                continue
            main = f"{ep.mean:.3f}" + (f" ± {seed_ci.half_width:.3f}" if seed_ci.n > 1 else "")
            cells.append(f"{main} [{ep.low:.3f}, {ep.high:.3f}]")
        lines.append("| " + " | ".join(cells) + " |")
    if study.skipped:
        lines += ["", "Dropped combinations: " + "; ".join(study.skipped)]
    return "\n".join(lines).replace("\n\n\n", "\n\n") + "\n"


def curve_band(runs: Sequence[Sequence[Mapping[str, float]]], metric: str) -> tuple[Any, Any, Any, Any]:
    """``(steps, mean, low, high)`` of ``metric`` over the seeds' runs, interpolated on the first run's
    steps up to the shortest run's end; low = high = mean with one seed (95 % t-interval otherwise)."""
    import numpy as np
    from scipy import stats

    curves = []
    for rows in runs:
        pts = [
            (r["timesteps"], r[metric])
            for r in rows
            if math.isfinite(r["timesteps"]) and math.isfinite(r[metric])
        ]
        if pts:
            curves.append(np.array(pts))
    if not curves:
        return (np.array([]),) * 4
    end = min(c[-1, 0] for c in curves)
    x = curves[0][:, 0]
    x = x[x <= end]
    y = np.stack([np.interp(x, c[:, 0], c[:, 1]) for c in curves])
    mean = y.mean(0)
    if len(curves) < 2:
        return x, mean, mean, mean
    half = stats.t.ppf(0.975, len(curves) - 1) * y.std(0, ddof=1) / math.sqrt(len(curves))
    return x, mean, mean - half, mean + half


def tukey_limits(values: Any) -> tuple[float, float]:
    """y-limits ignoring outliers: the data range clipped to Tukey's fences [Q1 − 1.5 IQR, Q3 + 1.5 IQR]."""
    import numpy as np

    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return 0.0, 1.0
    q1, q3 = np.percentile(v, [25, 75])
    lo, hi = max(v.min(), q1 - 1.5 * (q3 - q1)), min(v.max(), q3 + 1.5 * (q3 - q1))
    pad = 0.05 * (hi - lo) if hi > lo else 0.05 * max(abs(hi), 1e-3)
    return float(lo - pad), float(hi + pad)


def plot_curves(study: Study, path: Path) -> Path:
    """Write ``curves.png`` (see the module docstring)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = _trial_data(study)
    groups: list[tuple[str, list[dict[str, Any]]]] = []
    obstacle_values = {s.get("obstacle") for s in study.settings}
    if len(obstacle_values) > 1:
        for value in sorted(obstacle_values, key=str):
            title = "moving obstacle" if value else "no obstacle"
            groups.append((title, [s for s in study.settings if s.get("obstacle") == value]))
    else:
        groups.append(("", list(study.settings)))
    panels = [("return_mean", "average episode reward"), ("illegal", "illegal moves / episode")]
    fig, axes = plt.subplots(2 * len(groups), 2, figsize=(11, 3.6 * 2 * len(groups)), squeeze=False)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for g, (title, settings) in enumerate(groups):
        for col, (metric, ylabel) in enumerate(panels):
            values = []
            for row, scaled in ((2 * g, False), (2 * g + 1, True)):
                ax = axes[row][col]
                for s in settings:
                    runs = [d["metrics"] for d in data if d["setting"] == s]
                    x, mean, low, high = curve_band(runs, metric)
                    if not len(x):
                        continue
                    c = colours[study.settings.index(s) % len(colours)]
                    shown = {k: v for k, v in s.items() if k != "obstacle" or len(groups) == 1}
                    ax.plot(
                        x,
                        mean,
                        color=c,
                        label=_label(shown),
                        lw=1.4,
                        marker="o" if len(x) <= 20 else None,
                        ms=3,
                    )
                    ax.fill_between(x, low, high, color=c, alpha=0.2, lw=0)
                    if not scaled:
                        values += [*mean, *low, *high]
                if scaled:
                    ax.set_ylim(*tukey_limits(values))
                ax.set_xlabel("env steps")
                ax.set_ylabel(ylabel)
                scale = "outliers ignored in scaling" if scaled else "full range"
                ax.set_title(", ".join(t for t in (title, scale) if t), fontsize=10)
                ax.grid(alpha=0.3)
                if col == 0:
                    ax.legend(fontsize=8)
    fig.suptitle(
        f"{study.env_id}, {study.algo}, preset {study.preset.name}: "
        f"mean ± 95 % CI over {study.seeds} seed(s)",
        fontsize=11,
    )
    fig.tight_layout()
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=110)
    finally:
        plt.close(fig)
    return path


def write_outputs(study: Study, command: str = "") -> dict[str, Path]:
    """Write ``results.csv``, ``results.md`` and ``curves.png`` from the trials' files in ``study.output``."""
    out = study.output
    rows = summarize(study)
    paths = {"csv": out / "results.csv", "md": out / "results.md", "png": out / "curves.png"}
    plot_curves(study, paths["png"])
    write_text_atomic(paths["csv"], results_csv(study, rows))
    write_text_atomic(paths["md"], results_markdown(study, rows, command))
    return paths


# --- command line ---


def parse_grid(items: Sequence[str]) -> dict[str, list[Any]]:
    """``["p_h=0,0.3", "p_o=0"]`` → ``{"p_h": [0, 0.3], "p_o": [0]}``; a field given twice is refused."""
    from crowdgrid.policies.sweep import parse_grid as parse_one

    grid: dict[str, list[Any]] = {}
    for item in items:
        for key, values in parse_one([item]).items():
            if key in grid:
                raise ValueError(f"--grid {key}: given twice; list its values once, comma-separated")
            grid[key] = values
    return grid


def run_command(args: Any) -> int:
    """``crowdgrid ablate`` (called by :mod:`crowdgrid.policies.cli`): bad input raises ``ValueError``
    before Ray starts; failed trials print one line each and return 1."""
    try:
        grid = parse_grid(args.grid)
    except ValueError as exc:
        raise ValueError(str(exc).replace("sweep parameter", "--grid")) from None
    study = plan_study(
        args.env_id,
        grid,
        algo=args.algo,
        preset=args.preset,
        seeds=args.seeds,
        stop_timesteps=args.stop_timesteps,
        eval_episodes=args.eval_episodes,
        output=args.output,
    )
    for note in study.skipped:
        print(f"skipped: {note}")
    n = len(study.trials())
    print(
        f"{len(study.settings)} setting(s) x {study.seeds} seed(s) = {n} trials, "
        f"{study.stop_timesteps:,} env steps each, preset {study.preset.name}, output {study.output}"
    )
    command = _command_line(args)
    try:
        paths = ablate(
            study,
            address=args.address,
            num_cpus=args.num_cpus,
            max_concurrent=args.max_concurrent,
            command=command,
        )
    except AblationFailed as exc:
        for line in exc.lines:
            print(f"crowdgrid: error: trial failed: {line}", file=sys.stderr)
        print(f"crowdgrid: error: {len(exc.lines)} of {n} trials failed; no results written. Rerun the same "
              "command to retry them (finished trials are kept).", file=sys.stderr)  # fmt: skip
        return 1
    print((study.output / "results.md").read_text(), end="")
    for key in ("csv", "md", "png"):
        print(f"wrote {paths[key]}")
    return 0


def _command_line(args: Any) -> str:
    """The canonical ``crowdgrid ablate …`` line of ``args`` (recorded in ``results.md``)."""
    import shlex

    parts = ["crowdgrid", "ablate", args.env_id]
    for item in args.grid:
        parts += ["--grid", item]
    parts += ["--algo", args.algo, "--preset", args.preset, "--seeds", str(args.seeds)]
    if args.stop_timesteps is not None:
        parts += ["--stop-timesteps", str(args.stop_timesteps)]
    if args.eval_episodes != 200:
        parts += ["--eval-episodes", str(args.eval_episodes)]
    if args.address:
        parts += ["--address", args.address]
    parts += ["--output", str(args.output)]
    return " ".join(shlex.quote(p) for p in parts)
