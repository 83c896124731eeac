"""What a ``crowdgrid ablate`` study is: its settings, validated and expanded before Ray starts (see
:mod:`crowdgrid.policies.ablate` for the command and its outputs)."""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from crowdgrid.envs.registry import get_spec
from crowdgrid.policies.lagrange import LAGRANGE_DEFAULTS, lagrange_settings
from crowdgrid.policies.presets import Preset, get_preset

__all__ = [
    "DEFAULT_PRESET",
    "DEFAULT_SETTINGS",
    "DEFAULT_STOP_TIMESTEPS",
    "EVAL_COLUMNS",
    "EVAL_SEED0",
    "AblationFailed",
    "Study",
    "allowed_fields",
    "plan_study",
    "run_name",
    "setting_label",
    "setting_preset",
    "show_value",
    "trial_label",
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
"""Training budget per trial [env steps] of the default study (its 18 trials took 31 min on 2 cores)."""

EVAL_SEED0 = 10_000
"""First held-out reset seed of the evaluation: every trial plays reset seeds EVAL_SEED0 … + episodes − 1."""

EVAL_COLUMNS = ("seed", "success", "steps", "illegal", "collisions", "masked_moves", "return", "cost")
"""Columns of each trial's ``evaluation.csv`` (one row per greedy episode)."""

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
    ignored: set[str] = set()
    for setting in axes_settings:
        for key, value in setting.items():  # one value at a time: the message names the culprit
            _check_value(env_id, preset_obj, kinds, key, value)
        unused = [k for k in setting if kinds[k] == "lagrange" and setting.get("algo", algo) == "ppo"]
        if unused:  # plain PPO ignores the Lagrangian settings: one PPO setting, not one per value
            kept = {k: v for k, v in setting.items() if k not in unused}
            if not kept or kept in settings:
                skipped.append(f"{setting_label(setting)} ({', '.join(unused)} has no effect with algo ppo)")
                continue
            ignored.update(unused)
            setting = kept
        p = setting_preset(preset_obj, setting)
        notes = _check_env(env_id, p.env_config)
        if notes:
            skipped.append(f"{setting_label(setting)} ({'; '.join(notes)})")
            continue
        settings.append(setting)
    if ignored:
        skipped.append(f"{', '.join(sorted(ignored))} left out of the algo ppo settings (no effect with ppo)")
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
        raise ValueError(f"--grid {key}={show_value(value)}: {msg}") from None


def show_value(value: Any) -> str:
    """A setting's value as the tables, labels and folder names print it (lists and dicts as JSON)."""
    return json.dumps(value) if isinstance(value, (list, dict)) else str(value)


def setting_label(setting: Mapping[str, Any]) -> str:
    """``p_h=0.3, p_o=0`` (``(base)`` for the empty setting)."""
    return ", ".join(f"{k}={show_value(v)}" for k, v in setting.items()) or "(base)"


def trial_label(trial: Mapping[str, Any]) -> str:
    """``p_h=0.3, p_o=0, seed 1`` for a trial ``{"setting": ..., "seed": ...}`` (:meth:`Study.trials`)."""
    return f"{setting_label(trial.get('setting', {}))}, seed {trial.get('seed', '?')}"


def run_name(setting: Mapping[str, Any], seed: int) -> str:
    """Folder name of a trial's run: ``p_h-0.3_p_o-0-seed1`` (a hash replaces over-long names)."""
    text = "_".join(f"{k}-{show_value(v)}" for k, v in setting.items()) or "base"
    text = "".join(c if c.isalnum() or c in "-_.=" else "-" for c in text)
    if len(text) > 120:
        text = text[:100] + "-" + hashlib.sha1(text.encode()).hexdigest()[:10]
    return f"{text}-seed{seed}"
