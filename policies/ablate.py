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
* ``final.png`` (when a numeric field has ≥ 3 grid values, e.g. ``--grid p_h=0,0.1,…,0.5``): the greedy
  evaluation's success, illegal moves and return against that field, one line per combination of the
  other varying fields, with 95 % error bars over the seeds.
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
import io
import json
import math
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from crowdgrid.envs.atomic import write_text_atomic
from crowdgrid.policies.ablate_plan import (
    DEFAULT_PRESET,
    DEFAULT_SETTINGS,
    DEFAULT_STOP_TIMESTEPS,
    EVAL_COLUMNS,
    EVAL_SEED0,
    AblationFailed,
    Study,
    allowed_fields,
    plan_study,
    run_name,
    setting_preset,
    trial_label,
)
from crowdgrid.policies.ablate_report import (
    curve_band,
    final_series,
    plot_curves,
    plot_final,
    read_csv,
    results_csv,
    results_markdown,
    summarize,
    sweep_axis,
    tukey_limits,
    write_outputs,
)
from crowdgrid.policies.presets import Preset

__all__ = [
    "DEFAULT_PRESET",
    "DEFAULT_SETTINGS",
    "DEFAULT_STOP_TIMESTEPS",
    "EVAL_COLUMNS",
    "EVAL_SEED0",
    "AblationFailed",
    "Study",
    "ablate",
    "allowed_fields",
    "curve_band",
    "final_series",
    "plan_study",
    "plot_curves",
    "plot_final",
    "results_csv",
    "results_markdown",
    "run_name",
    "setting_preset",
    "summarize",
    "sweep_axis",
    "tukey_limits",
    "write_outputs",
]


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

        episodes = read_csv(run_dir / "evaluation.csv")
        metrics = read_csv(run_dir / "metrics.csv") if (run_dir / "metrics.csv").is_file() else [{}]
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
        out.append(f"{trial_label(trial)}: {_first_error_line(res.error)}")
    return out


def _progress_callback(total: int) -> Any:
    from ray import tune

    class Progress(tune.Callback):
        """One line per finished or failed trial (no state besides ``total``: the callback is pickled)."""

        def _count(self, trials: list[Any], trial: Any) -> int:
            """Trials finished so far, this one included (its status is set after the callback)."""
            return 1 + sum(t.status in ("TERMINATED", "ERROR") for t in trials if t is not trial)

        def _label(self, trial: Any) -> str:
            return trial_label(trial.config.get("trial", {}))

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
    for path in paths.values():
        print(f"wrote {path}")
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
