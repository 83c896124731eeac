"""Ray Tune sweeps over any field of a run: env fields (``p_h``, ``p_o``, …), PPO-Lagrangian settings
(``cost_limit``, ``lagrange_lr``, …), preset fields (``lr``, ``entropy_coeff``, …) and ``seed``.

Each trial is one :func:`crowdgrid.policies.train.train` call (a function trainable reporting every
iteration with ``ray.tune.report``), with ``num_env_runners`` forced to 0: under Tune the trial already
holds one CPU for its main process: on a 2-core machine, run at most 2 trials.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from crowdgrid.envs.registry import get_spec
from crowdgrid.envs.stats import format_table, mean_ci
from crowdgrid.policies.lagrange import LAGRANGE_DEFAULTS
from crowdgrid.policies.presets import Preset, get_preset

__all__ = ["apply_overrides", "parse_grid", "sweep"]


def parse_value(text: str) -> Any:
    """``"0.3"`` → 0.3, ``"8"`` → 8, ``"true"`` → True, ``"none"`` → None, ``"[64,64]"`` → [64, 64] (JSON),
    else the string."""
    low = text.strip().lower()
    if low.startswith("["):
        import json

        try:
            return json.loads(text)
        except json.JSONDecodeError:
            pass
    if low in ("true", "false"):
        return low == "true"
    if low in ("none", "null"):
        return None
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return text


def parse_grid(items: Sequence[str]) -> dict[str, list[Any]]:
    """``["p_h=0,0.3", "seed=0,1"]`` → ``{"p_h": [0, 0.3], "seed": [0, 1]}``; ``ValueError`` if malformed."""
    grid: dict[str, list[Any]] = {}
    for item in items:
        key, sep, values = item.partition("=")
        if not sep or not key.strip() or not values.strip():
            raise ValueError(f"sweep parameter must look like KEY=V1,V2,..., got {item!r}")
        grid[key.strip()] = [parse_value(v) for v in values.split(",")]
    return grid


def apply_overrides(preset: Preset, overrides: Mapping[str, Any]) -> tuple[Preset, int | None]:
    """Route each override to the preset field, the Lagrangian settings or the env config; returns
    ``(preset, seed)`` (``seed`` None if not overridden)."""
    fields = {f.name for f in dataclasses.fields(Preset)}
    changes: dict[str, Any] = {}
    lagrange = dict(preset.lagrange)
    env_config = dict(preset.env_config)
    seed = None
    for key, value in overrides.items():
        if key == "seed":
            seed = int(value)
        elif key in fields and key not in ("name", "env_config", "lagrange", "model_config"):
            changes[key] = value
        elif key in LAGRANGE_DEFAULTS:
            lagrange[key] = value
        else:
            env_config[key] = value
    return preset.replace(**changes, lagrange=lagrange, env_config=env_config), seed


def _trial(config: dict[str, Any]) -> None:
    from ray import tune

    from crowdgrid.policies.train import train

    base = config["_base"]
    preset, seed = apply_overrides(Preset.from_dict(base["preset"]), config["params"])
    preset = preset.replace(num_env_runners=0)
    trial_dir = Path(tune.get_context().get_trial_dir())
    train(
        base["env_id"],
        base["algo"],
        preset,
        stop_timesteps=base["stop_timesteps"],
        seed=base["seed"] if seed is None else seed,
        output=trial_dir / "run",
        progress=None,
        on_iteration=lambda row: tune.report({k: v for k, v in row.items() if math.isfinite(v)}),
    )


def sweep(
    env_id: str,
    grid: Mapping[str, Sequence[Any]],
    *,
    algo: str = "ppo",
    preset: str | Preset = "grid",
    stop_timesteps: int | None = None,
    seed: int = 0,
    output: str | Path = "runs/sweep",
    address: str | None = None,
    num_cpus: int | None = None,
    max_concurrent: int = 1,
) -> list[dict[str, object]]:
    """Run the full grid (one trial per combination) and return one summary row per combination."""
    from ray import tune

    from crowdgrid.policies.train import ensure_ray

    get_spec(env_id)
    preset_obj = get_preset(preset) if isinstance(preset, str) else preset
    for key in grid:  # fail before starting Ray on a bad field/value
        for value in grid[key]:
            apply_overrides(preset_obj, {key: value})
    stop = preset_obj.stop_timesteps if stop_timesteps is None else int(stop_timesteps)
    ensure_ray(address, num_cpus)
    combos = [dict(zip(grid, values)) for values in itertools.product(*grid.values())] or [{}]
    base = {
        "env_id": env_id,
        "algo": algo,
        "preset": preset_obj.to_dict(),
        "stop_timesteps": stop,
        "seed": seed,
    }
    tuner = tune.Tuner(
        tune.with_resources(_trial, {"cpu": 1}),
        param_space={"_base": base, "params": tune.grid_search(combos)},
        tune_config=tune.TuneConfig(max_concurrent_trials=max_concurrent),
        run_config=tune.RunConfig(storage_path=str(Path(output).resolve()), name="sweep", verbose=0),
    )
    # Ray >= 2.x raises DeprecationWarning when TUNE_RESULT_DIR is set (it is unused: storage_path wins);
    # hide it from Tune for the duration of the fit only.
    saved = os.environ.pop("TUNE_RESULT_DIR", None)
    try:
        results = tuner.fit()
    finally:
        if saved is not None:
            os.environ["TUNE_RESULT_DIR"] = saved
    rows: dict[str, dict[str, list[float]]] = {}
    for res in results:
        params = res.config["params"]
        label = ", ".join(f"{k}={v}" for k, v in params.items() if k != "seed") or "(base)"
        final = res.metrics or {}
        agg = rows.setdefault(label, {"return_mean": [], "success": [], "illegal": [], "cost": []})
        for k in agg:
            agg[k].append(float(final.get(k, math.nan)))
    return [
        {"setting": label, "trials": len(v["return_mean"]), **{k: mean_ci(x) for k, x in v.items()}}
        for label, v in rows.items()
    ]


def sweep_table(rows: Sequence[Mapping[str, object]], fmt: str = "markdown") -> str:
    return format_table(rows, fmt=fmt)
