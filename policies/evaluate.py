"""Evaluation harness shared by learned policies and scripted baselines: same seeds, same metrics, 95 % CIs.

A *policy* is anything with ``reset(seed=None)`` and ``act(observation)`` (grid world, e.g.
:class:`crowdgrid.gridworld.baselines.ShortestPathRobot`) or ``act(observation, world)`` (crowd planners,
:class:`crowdgrid.agents.protocols.RobotPlanner`). :class:`ModulePolicy` wraps the robot's RLModule loaded
alone from a checkpoint (``RLModule.from_checkpoint``) and acts greedily (argmax of the masked logits; the
deterministic mean, rescaled to the Box bounds, for continuous actions); stateful modules carry their state.

Episode ``k`` of base seed ``s`` is reset with the seed :func:`crowdgrid.envs.evaluation.episode_seeds`
derives from ``SeedSequence([s, k])`` (the one episode-seed schedule of both env families), so every policy
sees the same episodes; ``reset_seeds=`` gives the reset seeds explicitly instead.

* Grid world: per episode the env's final ``info["episode"]`` (success, steps, collisions, masked_moves,
  illegal, return) plus the summed ``info["cost"]``; summary: success (Wilson interval), steps to connect
  (successful episodes), illegal / collisions / masked moves / return / cost per episode (Student-t).
* Crowd: delegated to :func:`crowdgrid.envs.evaluation.evaluate` (its own seed schedule, the paper's
  SR, CR, TR, NT, PL, ITR, SD via :mod:`crowdgrid.envs.metrics`).

Tables go through :func:`crowdgrid.envs.stats.format_table` (markdown or CSV).
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from crowdgrid.envs.atomic import atomic_path, write_text_atomic
from crowdgrid.envs.evaluation import episode_seeds
from crowdgrid.envs.registry import get_spec
from crowdgrid.envs.stats import Estimate, format_table, mean_ci, proportion_ci
from crowdgrid.policies.pretrained import info as pretrained_info
from crowdgrid.policies.pretrained import resolve as resolve_pretrained

__all__ = [
    "EvalResult",
    "ModulePolicy",
    "evaluate_policy",
    "find_module_dir",
    "load_policy",
    "load_pretrained",
    "make_baseline",
    "render_episodes",
    "results_table",
    "run_episodes",
    "summarize_grid",
    "write_results",
]

GRID_BASELINES = ("shortest-path", "random")
CROWD_BASELINES = ("orca", "sf", "lbsgd", "igp", "mgigp", "gp-noncoop", "dwa", "mpc")


# --- policies ---


def find_module_dir(checkpoint: str | Path, module_id: str | None = None) -> Path:
    """The robot module's directory inside an Algorithm checkpoint (or a run dir, or a module dir itself).

    Looks for ``module_id`` or else ``robot`` then ``default_policy`` under
    ``learner_group/learner/rl_module/``; ``ValueError`` if there is no such checkpoint.
    """
    path = Path(checkpoint)
    if (path / "checkpoints" / "final").is_dir():
        path = path / "checkpoints" / "final"
    if not path.exists():
        raise ValueError(f"checkpoint {str(checkpoint)!r} does not exist")
    root = path / "learner_group" / "learner" / "rl_module"
    if not root.is_dir():
        if (path / "class_and_ctor_args.pkl").exists() and (path / "module_state.pkl").exists():
            return path
        raise ValueError(f"{str(checkpoint)!r} is not an RLlib Algorithm or RLModule checkpoint")
    candidates = [module_id] if module_id else ["robot", "default_policy"]
    for mid in candidates:
        if (root / mid).is_dir():
            return root / mid
    found = sorted(p.name for p in root.iterdir() if p.is_dir())
    if module_id is None and len(found) == 1:
        return root / found[0]
    raise ValueError(f"no module {candidates} in {root}; found {found}")


def _to_tensor(x: Any, time_dim: bool) -> Any:
    import torch

    if isinstance(x, Mapping):
        return {k: _to_tensor(v, time_dim) for k, v in x.items()}
    t = torch.as_tensor(np.asarray(x))[None]
    return t[None] if time_dim else t


class ModulePolicy:
    """Greedy (or sampling, ``explore=True``) actions from an RLModule; see the module docstring."""

    def __init__(
        self, module: Any, *, explore: bool = False, seed: int | None = None, normalize_actions: bool = False
    ) -> None:
        import torch

        self.module = module
        self.normalize_actions = normalize_actions
        """Map continuous actions from [-1, 1] to the action box, as RLlib's ``normalize_actions=True``
        does; off by default, as every crowdgrid preset trains with the env's own norm-clipping."""
        self.explore = explore
        self._torch = torch
        self._generator = torch.Generator().manual_seed(0 if seed is None else int(seed))
        self._stateful = bool(module.is_stateful())
        self._state: Any = None
        self.reset()

    @classmethod
    def from_checkpoint(cls, checkpoint: str | Path, module_id: str | None = None, **kw: Any) -> ModulePolicy:
        from ray.rllib.core.rl_module.rl_module import RLModule

        module = RLModule.from_checkpoint(str(find_module_dir(checkpoint, module_id).resolve()))
        module.eval()
        return cls(module, **kw)

    def reset(self, seed: int | None = None) -> None:
        if seed is not None:
            self._generator.manual_seed(int(seed))
        if self._stateful:
            self._state = _to_tensor(self.module.get_initial_state(), time_dim=False)

    def __call__(self, observation: Any) -> Any:
        return self.act(observation)

    def act(self, observation: Any, world: Any = None) -> Any:
        from ray.rllib.core.columns import Columns

        torch = self._torch
        batch = {Columns.OBS: _to_tensor(observation, time_dim=self._stateful)}
        if self._stateful:
            batch[Columns.STATE_IN] = self._state
        with torch.no_grad():
            out = self.module.forward_inference(batch)
        if self._stateful:
            self._state = out[Columns.STATE_OUT]
        inputs = out[Columns.ACTION_DIST_INPUTS]
        inputs = inputs.reshape(-1, inputs.shape[-1])[0:1]
        space = self.module.action_space
        if hasattr(space, "n"):
            if self.explore:
                probs = torch.softmax(inputs[0].double(), -1)
                return int(torch.multinomial(probs, 1, generator=self._generator).item())
            return int(torch.argmax(inputs[0]).item())
        dist = self.module.get_inference_action_dist_cls().from_logits(inputs)
        action = (dist.sample() if self.explore else dist.to_deterministic().sample())[0].numpy()
        if self.normalize_actions:  # RLlib's normalize_actions=True (the crowd presets train without it)
            low, high = np.asarray(space.low, np.float64), np.asarray(space.high, np.float64)
            action = low + (np.clip(action, -1.0, 1.0) + 1.0) * 0.5 * (high - low)
        return action.astype(space.dtype)


def make_baseline(name: str, env_id: str) -> Any:
    """A scripted baseline by name: grid ``shortest-path`` / ``random``; crowd ``orca`` / ``sf``."""
    family = get_spec(env_id).family
    key = name.lower().replace("_", "-")
    if family == "gridworld":
        from crowdgrid.gridworld import baselines

        if key in ("shortest-path", "shortestpath", "bfs"):
            return baselines.ShortestPathRobot()
        if key == "random":
            return baselines.RandomMaskedRobot()
        raise ValueError(f"unknown grid-world baseline {name!r}; known: {', '.join(GRID_BASELINES)}")
    from crowdgrid.agents.planners import make_planner

    return make_planner(key)


def training_env_config(checkpoint_or_baseline: str) -> dict[str, Any]:
    """The env configuration a checkpoint was trained with, ``{}`` for baselines or when none is recorded.

    A run directory of ``crowdgrid train`` holds ``preset.yaml`` next to ``checkpoints/``; the nearest one
    above the checkpoint path (up to 4 levels) gives ``preset.env_config``. A ``pretrained:NAME`` policy uses
    its ``info.json``. Evaluation starts from this configuration (e.g. ``egocentric=7`` for a policy trained
    on the robot-centred view, whose observations have another shape) and applies ``--set`` on top.
    """
    if checkpoint_or_baseline.startswith("pretrained:"):
        try:
            return dict(pretrained_info(checkpoint_or_baseline.split(":", 1)[1]).get("env_config") or {})
        except (KeyError, ValueError, FileNotFoundError):
            return {}
    path = Path(checkpoint_or_baseline)
    if not path.exists():
        return {}
    from crowdgrid.policies.presets import load_preset

    for parent in [path, *path.resolve().parents][:5]:
        candidate = parent / "preset.yaml"
        if candidate.is_file():
            config = dict(load_preset(candidate).env_config or {})
            try:  # the run's --set overrides, recorded in its run.json
                import json

                config.update(json.loads((parent / "run.json").read_text()).get("env_config") or {})
            except (OSError, ValueError, AttributeError):
                pass
            return config
    return {}


def load_pretrained(name: str, **kwargs: Any) -> ModulePolicy:
    """A greedy :class:`ModulePolicy` of the shipped checkpoint ``pretrained:<name>`` (or bare ``<name>``)."""
    return ModulePolicy.from_checkpoint(resolve_pretrained(name), **kwargs)


def load_policy(checkpoint_or_baseline: str, env_id: str, **kw: Any) -> tuple[str, Any]:
    """``(name, policy)`` for a checkpoint path or a baseline name; ``ValueError`` if it is neither."""
    family = get_spec(env_id).family
    names = GRID_BASELINES if family == "gridworld" else CROWD_BASELINES
    if checkpoint_or_baseline.lower().replace("_", "-") in names:
        return checkpoint_or_baseline, make_baseline(checkpoint_or_baseline, env_id)
    if checkpoint_or_baseline.startswith("pretrained:"):
        return checkpoint_or_baseline, load_pretrained(checkpoint_or_baseline, **kw)
    if not Path(checkpoint_or_baseline).exists():
        raise ValueError(
            f"{checkpoint_or_baseline!r} is neither an existing checkpoint nor a baseline "
            f"({', '.join(names)})"
        )
    return Path(checkpoint_or_baseline).name, ModulePolicy.from_checkpoint(checkpoint_or_baseline, **kw)


# --- running episodes ---


def _needs_world(policy: Any) -> bool:
    try:
        params = inspect.signature(policy.act).parameters
    except (TypeError, ValueError):
        return False
    return len([p for p in params.values() if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]) >= 2


def _reset_policy(policy: Any, seed: int) -> None:
    reset = getattr(policy, "reset", None)
    if reset is None:
        return
    try:
        reset(seed=seed)
    except TypeError:
        reset()


def run_episodes(env: Any, policy: Any, seeds: Sequence[int], *, max_steps: int = 100_000) -> list[dict]:
    """Play one episode per reset seed; each record has ``seed``, ``cost`` (summed), ``return``, ``steps``,
    ``terminated`` and the final ``info["episode"]`` entries (or ``"record"`` if it is not a dict)."""
    records = []
    world_view = _needs_world(policy) and not isinstance(policy, ModulePolicy)
    base = getattr(env, "unwrapped", env)
    for seed in seeds:
        obs, info = env.reset(seed=int(seed))
        _reset_policy(policy, int(seed))
        total_cost, total_return, steps, terminated, truncated = 0.0, 0.0, 0, False, False
        while not (terminated or truncated) and steps < max_steps:
            action = policy.act(obs, base.world_view()) if world_view else policy.act(obs)
            obs, reward, terminated, truncated, info = env.step(action)
            total_cost += float(info.get("cost", 0.0))
            total_return += float(reward)
            steps += 1
        record: dict[str, Any] = {
            "seed": int(seed),
            "cost": total_cost,
            "return": total_return,
            "steps": steps,
            "terminated": bool(terminated),
        }
        ep = info.get("episode")
        if isinstance(ep, Mapping):
            record.update({k: v for k, v in ep.items()})
        elif ep is not None:
            record["record"] = ep
        records.append(record)
    return records


def summarize_grid(records: Sequence[Mapping[str, Any]]) -> dict[str, Estimate]:
    """Grid-world summary of :func:`run_episodes` records (see the module docstring)."""
    n = len(records)
    success = np.array([float(r.get("success", r.get("terminated", False))) for r in records])

    def col(key: str) -> np.ndarray:
        return np.array([float(r[key]) if key in r else math.nan for r in records])

    illegal = col("illegal")
    if np.isnan(illegal).any() and "collisions" in (records[0] if records else {}):
        illegal = col("collisions") + col("masked_moves")
    steps = col("steps")
    return {
        "success": proportion_ci(float(success.sum()), n),
        "steps_to_connect": mean_ci(steps[success > 0.5]),
        "illegal_per_episode": mean_ci(illegal),
        "collisions_per_episode": mean_ci(col("collisions")),
        "masked_moves_per_episode": mean_ci(col("masked_moves")),
        "return": mean_ci(col("return")),
        "cost": mean_ci(col("cost")),
    }


@dataclass
class EvalResult:
    """Evaluation of one policy on one env ID."""

    name: str
    env_id: str
    family: str
    records: list[dict[str, Any]] = field(default_factory=list)
    summary: dict[str, Estimate] = field(default_factory=dict)

    def row(self) -> dict[str, object]:
        return {"policy": self.name, "env": self.env_id, "episodes": len(self.records), **self.summary}


def _make_eval_env(env_id: str, env_config: Mapping[str, Any] | None, render_mode: str | None = None) -> Any:
    from crowdgrid.policies.registration import env_kwargs, resolve

    spec = get_spec(env_id)
    kwargs = env_kwargs(spec, env_config)
    if render_mode is not None:
        kwargs["render_mode"] = render_mode
    return resolve(spec.gym)(**kwargs)


def evaluate_policy(
    env_id: str,
    policy: Any,
    seeds: Sequence[int] = (0,),
    episodes: int = 100,
    *,
    env_config: Mapping[str, Any] | None = None,
    name: str | None = None,
    env_factory: Callable[[], Any] | None = None,
    reset_seeds: Sequence[int] | None = None,
) -> EvalResult:
    """Run ``episodes`` episodes per base seed and summarise them for the env's family.

    ``reset_seeds``: play exactly one episode per listed reset seed instead (``seeds`` and ``episodes`` are
    then ignored), e.g. to replay results recorded with another seed schedule.
    """
    spec = get_spec(env_id)
    label = name or getattr(policy, "name", None) or type(policy).__name__
    if spec.family == "crowd" and env_factory is None and reset_seeds is None:
        from crowdgrid.envs.evaluation import evaluate as crowd_evaluate

        res = crowd_evaluate(env_id, policy, episodes, tuple(seeds), name=label, **dict(env_config or {}))
        return EvalResult(label, env_id, spec.family, records=list(res.records), summary=dict(res.summary))
    env = env_factory() if env_factory is not None else _make_eval_env(env_id, env_config)
    try:
        if reset_seeds is None:
            reset_seeds = [seed for _, seed in episode_seeds(tuple(seeds), episodes)]
        records = run_episodes(env, policy, [int(s) for s in reset_seeds])
    finally:
        env.close()
    if spec.family == "crowd":
        from crowdgrid.envs import metrics

        summary = metrics.summarize([r["record"] for r in records if "record" in r])
    else:
        summary = summarize_grid(records)
    return EvalResult(label, env_id, spec.family, records=records, summary=summary)


def results_table(results: Sequence[EvalResult], fmt: str = "markdown") -> str:
    """One row per result (policy, env, episodes, every summary metric with its 95 % CI)."""
    return format_table([r.row() for r in results], fmt=fmt)


def write_results(results: Sequence[EvalResult], directory: str | Path, stem: str = "evaluation") -> Path:
    """Write ``<stem>.md`` and ``<stem>.csv`` under ``directory``; returns the markdown path."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    md = directory / f"{stem}.md"
    for path, fmt in ((directory / f"{stem}.csv", "csv"), (md, "markdown")):
        write_text_atomic(path, results_table(results, fmt))
    return md


def render_episodes(
    env_id: str,
    policy: Any,
    path: str | Path,
    seeds: Sequence[int] = (0,),
    *,
    env_config: Mapping[str, Any] | None = None,
    fps: int = 4,
    max_steps: int = 1000,
) -> Path:
    """Play one episode per seed with ``render_mode="rgb_array"`` and write the frames as a GIF."""
    env = _make_eval_env(env_id, env_config, render_mode="rgb_array")
    base = getattr(env, "unwrapped", env)
    world_view = _needs_world(policy) and not isinstance(policy, ModulePolicy)
    frames = []
    try:
        for seed in seeds:
            obs, _ = env.reset(seed=int(seed))
            _reset_policy(policy, int(seed))
            frames.append(env.render())
            done, steps = False, 0
            while not done and steps < max_steps:
                action = policy.act(obs, base.world_view()) if world_view else policy.act(obs)
                obs, _, terminated, truncated, _ = env.step(action)
                frames.append(env.render())
                done, steps = terminated or truncated, steps + 1
    finally:
        env.close()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        import imageio.v2 as imageio
    except ImportError as exc:
        raise ImportError('writing GIFs needs imageio: pip install "crowdgrid[viz]"') from exc
    with atomic_path(path) as tmp:
        imageio.mimsave(str(tmp), [np.asarray(f, dtype=np.uint8) for f in frames], duration=1.0 / fps, loop=0)
    return path
