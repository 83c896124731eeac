"""The results of a ``crowdgrid ablate`` study: per-setting summaries with confidence intervals,
``results.csv`` / ``results.md``, ``curves.png`` and, for a sweep over a numeric field, ``final.png``, read
from the trials' files in the study folder."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from crowdgrid.envs.atomic import atomic_path, write_text_atomic
from crowdgrid.envs.stats import Estimate, error_bars, mean_ci, proportion_ci
from crowdgrid.policies.ablate_plan import (
    EVAL_SEED0,
    AblationFailed,
    Study,
    run_name,
    setting_label,
    show_value,
    trial_label,
)

_METRICS = (
    ("success", "success"),
    ("illegal", "illegal / episode"),
    ("collisions", "collisions / episode"),
    ("cost", "cost / episode"),
    ("return", "return"),
    ("steps_to_connect", "steps to connect"),
)

__all__ = [
    "read_csv",
    "curve_band",
    "final_series",
    "plot_curves",
    "plot_final",
    "results_csv",
    "results_markdown",
    "summarize",
    "sweep_axis",
    "tukey_limits",
    "write_outputs",
]


def read_csv(path: Path) -> list[dict[str, float]]:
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
            raise AblationFailed([f"{trial_label(t)}: no evaluation in {run}"])
        metrics = read_csv(run / "metrics.csv") if (run / "metrics.csv").is_file() else []
        data.append({**t, "episodes": read_csv(path), "metrics": metrics})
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
        cells = [show_value(s.get(k, "")) for k in axes]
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
        cells = [show_value(s.get(k, "")) for k in axes] + [str(r["seeds"]), str(r["episodes"])]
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
                        label=setting_label(shown),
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
    return _save(fig, path)


def _save(fig: Any, path: Path) -> Path:
    """Lay out, write atomically and close a figure."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=110)
    finally:
        plt.close(fig)
    return path


def sweep_axis(study: Study) -> str | None:
    """The numeric grid field with the most distinct values, if it has at least 3 (``final.png`` plots the
    final metrics against it); ``None`` otherwise. Booleans are not numeric here."""
    best, count = None, 2
    for key in _axes(study):
        values = [s[key] for s in study.settings if key in s]
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
            continue
        if len(set(values)) > count:
            best, count = key, len(set(values))
    return best


def final_series(
    study: Study, rows: Sequence[Mapping[str, Any]], axis: str, metric: str
) -> list[tuple[dict[str, Any], list[float], list[Estimate]]]:
    """``metric`` of the :func:`summarize` rows against ``axis``: one ``(other fields, x, estimates)`` per
    combination of the other fields that vary, x ascending. Each estimate has the pooled episodes' mean and
    the seeds' 95 % t-interval (the episodes' interval with one seed)."""

    def varies(key: str) -> bool:
        return len({show_value(s.get(key)) for s in study.settings}) > 1

    varying = [k for k in _axes(study) if k != axis and varies(k)]
    series: dict[tuple[str, ...], tuple[dict[str, Any], list[tuple[float, Estimate]]]] = {}
    for r in rows:
        s = r["setting"]
        if axis not in s:
            continue
        others = {k: s[k] for k in varying if k in s}
        key = tuple(show_value(others.get(k, "")) for k in varying)
        seed_ci, ep = r[metric]
        if seed_ci.n > 1 and math.isfinite(seed_ci.low):
            est = Estimate(ep.mean, seed_ci.low, seed_ci.high, seed_ci.n)
        else:
            est = ep
        series.setdefault(key, (others, []))[1].append((float(s[axis]), est))
    out = []
    for others, points in series.values():
        points.sort(key=lambda p: p[0])
        out.append((others, [x for x, _ in points], [e for _, e in points]))
    return out


def plot_final(study: Study, rows: Sequence[Mapping[str, Any]], axis: str, path: Path) -> Path:
    """Write ``final.png``: success, illegal moves and return of the greedy evaluation against ``axis``, one
    line per combination of the other varying fields, with 95 % error bars (over seeds; over episodes with
    one seed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [("success", "success"), ("illegal", "illegal moves / episode"), ("return", "return")]
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.6), squeeze=False)
    for ax, (metric, ylabel) in zip(axes[0], panels, strict=True):
        series = final_series(study, rows, axis, metric)
        for others, x, est in series:
            mean = [e.mean for e in est]
            err = error_bars(est)
            label = setting_label(others) if others else None
            ax.errorbar(x, mean, yerr=err, marker="o", ms=4, capsize=3, lw=1.4, label=label)
        ax.set_xlabel(axis)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        if ax is axes[0][0] and len(series) > 1:
            ax.legend(fontsize=8)
    ci = f"95 % CI over {study.seeds} seeds" if study.seeds > 1 else "95 % CI over the episodes (one seed)"
    fig.suptitle(
        f"{study.env_id}, {study.algo}, {study.stop_timesteps:,} env steps: greedy evaluation of the final "
        f"checkpoints ({study.eval_episodes} episodes per trial), mean ± {ci}",
        fontsize=10,
    )
    return _save(fig, path)


def write_outputs(study: Study, command: str = "") -> dict[str, Path]:
    """Write ``results.csv``, ``results.md``, ``curves.png`` and, when :func:`sweep_axis` finds a numeric
    field with ≥ 3 values, ``final.png`` (key ``"final"``) from the trials' files in ``study.output``."""
    out = study.output
    rows = summarize(study)
    paths = {"csv": out / "results.csv", "md": out / "results.md", "png": out / "curves.png"}
    plot_curves(study, paths["png"])
    axis = sweep_axis(study)
    if axis is not None:
        paths["final"] = plot_final(study, rows, axis, out / "final.png")
    write_text_atomic(paths["csv"], results_csv(study, rows))
    write_text_atomic(paths["md"], results_markdown(study, rows, command))
    return paths
