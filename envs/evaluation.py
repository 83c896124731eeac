"""Evaluation helper: run any robot policy on the crowd env over fixed seeds and tabulate the paper's metrics.

:func:`evaluate` runs a scripted :class:`~crowdgrid.agents.protocols.RobotPlanner` (``act(obs, world_view)``)
or any callable ``obs -> action`` (e.g. a deterministic RL policy) for ``episodes`` episodes per test seed and
returns an :class:`EvaluationResult` with the per-episode :class:`~crowdgrid.envs.metrics.EpisodeRecord` list
and the SR / CR / TR / NT / PL / ITR / SD summary (95 % intervals; definitions in
:mod:`crowdgrid.envs.metrics`).

Protocol (the seed paper's): deterministic policy, 5 test seeds × 250 episodes (``protocol="paper"``).
Episode ``i`` of test seed ``s`` is reset with the seed ``SeedSequence([s, i])`` derives
(:func:`episode_seeds`), so every episode is reproducible on its own and results do not depend on the order
of evaluation. The policy is reset with the same seed before each episode.

The crowd env with ``metrics=True`` records each episode itself (same :class:`EpisodeRecorder`) and hands
the record over in ``infos["robot_0"]["episode_record"]``; that record is used when present. Otherwise
(``use_env_record=False`` or another env) the data sources per step (post-step state) are: the env's
``world_view()`` for robot and human positions and velocities (path length, crowd density, unsafe runs),
``infos["robot_0"]["event"]`` for the outcome, ``infos["robot_0"]["cost"]`` and the reward for the episode
sums, and for ITR/SD the env's probe ``infos["robot_0"]["future_min_distance"]`` [m] if present, else the
ground-truth future human positions ``infos["robot_0"]["truth"]`` (``(N, K, 2)`` [m]); both come with
``metrics=True``. Without them ITR
and SD print as ``n/a``. Registry IDs are built with ``metrics=True``.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from crowdgrid.agents.protocols import RobotPlanner
from crowdgrid.envs.metrics import (
    METRIC_COLUMNS,
    OUTCOMES,
    EpisodeRecord,
    EpisodeRecorder,
    metrics_table,
    summarize,
    summary_row,
    unsafe_by_density,
)
from crowdgrid.envs.stats import Estimate

__all__ = ["PAPER_PROTOCOL", "EvaluationResult", "episode_seeds", "evaluate", "make_crowd_env"]

ROBOT = "robot_0"
PAPER_PROTOCOL: Mapping[str, Any] = {"seeds": (0, 1, 2, 3, 4), "episodes": 250}
"""The seed paper's test protocol: 5 test seeds × 250 episodes = 1250 episodes."""
TRUTH_KEY = "truth"
"""``infos["robot_0"]`` key of the ground-truth future human positions ``(N, K, 2)`` [m] (with metrics)."""
RECORD_KEY = "episode_record"
"""``infos["robot_0"]`` key of the env's own :class:`EpisodeRecord` at episode end (``metrics=True``)."""
DISTANCE_KEY = "future_min_distance"
"""``infos["robot_0"]`` key of the env's ITR probe ``min_{h,k} ‖p_r − p^GT_{h,k}‖`` [m] (used over truth)."""


def episode_seeds(seeds: Sequence[int], episodes: int) -> list[tuple[int, int]]:
    """``(test seed, episode seed)`` for ``episodes`` episodes of each test seed, in evaluation order."""
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if len(seeds) == 0:
        raise ValueError("seeds is empty")
    out = []
    for s in seeds:
        if isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 0:
            raise ValueError(f"seeds must be non-negative ints, got {s!r}")
        for i in range(episodes):
            out.append((int(s), int(np.random.SeedSequence([int(s), i]).generate_state(1)[0])))
    return out


def make_crowd_env(env_id: str, **config: Any) -> Any:
    """Build the PettingZoo ParallelEnv of a registry ID with its preset kwargs and ``config`` on top."""
    from crowdgrid.envs.registry import get_spec

    spec = get_spec(env_id)
    if spec.family != "crowd":
        raise ValueError(f"env_id {env_id!r} is not a crowd env (family {spec.family!r})")
    module, attr = spec.parallel.split(":")
    factory = getattr(importlib.import_module(module), attr)
    return factory(**{**spec.kwargs, **config})


@dataclass(frozen=True)
class EvaluationResult:
    """Per-episode records and their summary for one (env, policy) pair."""

    env: str
    """Env ID (or a description of the env factory)."""
    policy: str
    """Policy label."""
    records: tuple[EpisodeRecord, ...]
    """One record per episode, in evaluation order."""
    test_seeds: tuple[int, ...]
    """The test seed of each record (parallel to ``records``)."""
    config: dict[str, Any] = field(default_factory=dict)
    """The extra env configuration used."""
    wall_time: float = math.nan
    """Wall-clock seconds of the evaluation."""
    env_steps: int = 0
    """Env steps taken."""
    nominal_density: float = math.nan
    """``N / 64 m²`` for the ``dense`` layout (reported next to the measured ρ̄), NaN otherwise [p/m²]."""

    @property
    def summary(self) -> dict[str, Estimate]:
        """:func:`crowdgrid.envs.metrics.summarize` over all episodes."""
        return summarize(self.records)

    def by_seed(self) -> dict[int, dict[str, Estimate]]:
        """Summary per test seed."""
        out: dict[int, list[EpisodeRecord]] = {}
        for s, r in zip(self.test_seeds, self.records):
            out.setdefault(s, []).append(r)
        return {s: summarize(rs) for s, rs in out.items()}

    def row(self, columns: Sequence[str] = METRIC_COLUMNS, **labels: object) -> dict[str, object]:
        """A table row: ``labels`` (default ``env``, ``method``) then the metric columns."""
        labels = labels or {"env": self.env, "method": self.policy}
        return summary_row(self.summary, columns, **labels)

    def table(self, fmt: str = "markdown", columns: Sequence[str] = METRIC_COLUMNS) -> str:
        """The one-row metric table (markdown or CSV)."""
        return metrics_table([self.row(columns)], fmt=fmt)

    def unsafe_by_density(self, bin_width: float = 0.1) -> list[dict[str, object]]:
        """IGP's unsafe-run rate per crowd-density bin."""
        return unsafe_by_density(self.records, bin_width)


def _make_env(env: Any, config: Mapping[str, Any], metrics: bool) -> tuple[Any, str]:
    if isinstance(env, str):
        return make_crowd_env(env, metrics=metrics, **config), env
    if not isinstance(env, type) and hasattr(env, "reset") and hasattr(env, "step"):
        if config:
            raise ValueError("config keywords need an env id or factory, not a constructed env")
        return env, type(env).__name__
    if callable(env):
        return env(**config), getattr(env, "__name__", type(env).__name__)
    raise ValueError(f"env must be a registry id, an env factory or an env, got {env!r}")


def _env_timing(env: Any) -> tuple[float, float]:
    """``(dt, time limit)`` from the env's ``config`` (CrowdConfig)."""
    for obj in (env, getattr(env, "unwrapped", None)):
        cfg = getattr(obj, "config", None)
        if cfg is not None and hasattr(cfg, "dt") and hasattr(cfg, "max_steps"):
            return float(cfg.dt), float(cfg.max_steps) * float(cfg.dt)
    raise ValueError("env exposes no config with dt and max_steps (expected a crowdgrid crowd env)")


def _nominal_density(env: Any) -> float:
    from crowdgrid.envs.config import DENSE_AREA

    for obj in (env, getattr(env, "unwrapped", None)):
        cfg = getattr(obj, "config", None)
        if cfg is not None and getattr(cfg, "layout", None) == "dense":
            return float(cfg.num_humans) / DENSE_AREA
    return math.nan


def _policy_label(policy: Any) -> str:
    return getattr(policy, "name", None) or getattr(policy, "__name__", None) or type(policy).__name__


def evaluate(
    env: str | Callable[..., Any] | Any,
    policy: RobotPlanner | Callable[[dict[str, np.ndarray]], np.ndarray],
    episodes: int = 100,
    seeds: Sequence[int] = (0,),
    *,
    protocol: str | None = None,
    name: str | None = None,
    metrics: bool = True,
    use_env_record: bool = True,
    progress: bool = False,
    **config: Any,
) -> EvaluationResult:
    """Run ``policy`` for ``episodes`` episodes per test seed and collect the paper's metrics.

    Args:
        env: a crowd registry ID (e.g. ``"crowdgrid/CrowdNav-v0"``; built with ``metrics=metrics`` and
            ``config``), a factory ``(**config) -> ParallelEnv``, or a constructed crowd ``ParallelEnv``.
        policy: a :class:`~crowdgrid.agents.protocols.RobotPlanner` (``act(obs, world_view)``; ``reset(seed)``
            is called before each episode) or a callable ``obs -> action`` on the robot's observation (its
            ``reset(seed)`` is called too if it has one). It should be deterministic (mean action).
        episodes: episodes per test seed.
        seeds: test seeds.
        protocol: ``"paper"`` for 5 seeds × 250 episodes (overrides ``episodes`` and ``seeds``).
        name: policy label in tables (default: the policy's ``name`` or class name).
        metrics: ask registry-ID envs for the ITR ground-truth probes.
        use_env_record: take the env's own ``infos["robot_0"]["episode_record"]`` at episode end when it
            supplies one (the crowd env does with ``metrics=True``; it uses the same
            :class:`~crowdgrid.envs.metrics.EpisodeRecorder`), else record from ``world_view()`` here.
        progress: print a progress line to stderr every 50 episodes.
        **config: extra :class:`~crowdgrid.envs.config.CrowdConfig` fields (e.g. ``faithful=True``).

    Returns:
        An :class:`EvaluationResult` (``.summary``, ``.table()``, ``.records``).
    """
    if protocol is not None:
        if protocol != "paper":
            raise ValueError(f"protocol must be None or 'paper', got {protocol!r}")
        episodes, seeds = int(PAPER_PROTOCOL["episodes"]), tuple(PAPER_PROTOCOL["seeds"])
    schedule = episode_seeds(seeds, episodes)
    is_planner = isinstance(policy, RobotPlanner)
    if not is_planner and not callable(policy):
        raise ValueError(f"policy must be a RobotPlanner or a callable obs -> action, got {policy!r}")
    reset_policy = getattr(policy, "reset", None)

    the_env, env_label = _make_env(env, config, metrics)
    dt, time_limit = _env_timing(the_env)
    recorder = EpisodeRecorder(dt=dt, time_limit=time_limit)
    records: list[EpisodeRecord] = []
    steps_total = 0
    env_records = False  # set once the env has supplied its own EpisodeRecord (then ours is not computed)
    start = time.perf_counter()
    for ep, (_, seed) in enumerate(schedule):
        observations, _ = the_env.reset(seed=seed)
        if callable(reset_policy):
            reset_policy(seed=seed)
        own = not env_records
        world = the_env.world_view() if (is_planner or own) else None
        if own:
            recorder.reset(world.robot_position, seed=seed)
        outcome = None
        while outcome is None:
            obs = observations[ROBOT]
            action = policy.act(obs, world) if is_planner else policy(obs)
            observations, rewards, terminations, truncations, infos = the_env.step({ROBOT: action})
            info = infos[ROBOT]
            if is_planner or own:
                world = the_env.world_view()
            if own:
                fmd = info.get(DISTANCE_KEY)
                truth = info.get(TRUTH_KEY) if fmd is None else None
                recorder.step(
                    world.robot_position,
                    world.robot_velocity,
                    world.human_position,
                    world.human_velocity,
                    truth=truth,
                    min_future_distance=None if fmd is None else float(fmd),
                    reward=float(rewards[ROBOT]),
                    cost=float(info.get("cost", 0.0)),
                )
            steps_total += 1
            if terminations[ROBOT] or truncations[ROBOT]:
                event = info.get("event")
                if event in OUTCOMES:
                    outcome = event
                elif truncations[ROBOT] and not terminations[ROBOT]:
                    outcome = "timeout"
                else:
                    raise ValueError(f"episode terminated with event {event!r}, expected one of {OUTCOMES}")
        supplied = info.get(RECORD_KEY) if use_env_record else None
        if isinstance(supplied, EpisodeRecord):
            record = supplied if supplied.seed == seed else dataclasses.replace(supplied, seed=seed)
            env_records = True
        elif own:
            record = recorder.finish(outcome)
        else:
            raise ValueError(f"the env stopped supplying infos[{ROBOT!r}][{RECORD_KEY!r}] at episode {ep}")
        records.append(record)
        if progress and (ep + 1) % 50 == 0:
            print(
                f"  {env_label} / {name or _policy_label(policy)}: {ep + 1}/{len(schedule)}", file=sys.stderr
            )
    wall = time.perf_counter() - start
    close = getattr(the_env, "close", None)
    if callable(close) and the_env is not env:  # close only what we built
        close()
    return EvaluationResult(
        env=env_label,
        policy=name or _policy_label(policy),
        records=tuple(records),
        test_seeds=tuple(s for s, _ in schedule),
        config=dict(config),
        wall_time=wall,
        env_steps=steps_total,
        nominal_density=_nominal_density(the_env),
    )
