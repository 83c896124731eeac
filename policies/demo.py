"""``make demo``: train the grid-world robot with masked PPO for a few minutes, compare it with the scripted
shortest-path robot on the same seeds, write a GIF and a learning curve, print the tables.

Outputs under ``runs/demo/``: ``train/`` (preset, metrics.csv, TensorBoard, checkpoints), ``evaluation.md`` /
``evaluation.csv``, ``episodes.gif``, ``learning_curve.png``; and, when the crowd env and its ORCA /
social-force robot planners are installed, a short crowd baseline table (``crowd_baselines.md``).

    python -m crowdgrid.policies.demo [--seconds 200] [--episodes 200] [--output runs/demo]
"""

from __future__ import annotations

import argparse
import csv
import importlib.util
import os
import sys
import time
from pathlib import Path

GRID = "crowdgrid/ConstructionSite-v0"
CROWD = "crowdgrid/CrowdNav-v0"
PRESET = "grid-v3"
"""Masked PPO on the robot-centred view (``egocentric=7``): the preset that meets the grid targets with 1 M
steps (README, *Training with RLlib*); the demo trains it for ``--seconds`` only."""


def plot_learning_curve(metrics_csv: Path, path: Path) -> Path:
    """Episode return, success and illegal actions per episode against env steps (from ``metrics.csv``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with metrics_csv.open() as fh:
        rows = list(csv.DictReader(fh))
    steps = [float(r["timesteps"]) for r in rows]
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.2))
    for ax, key, label in zip(
        axes,
        ("return_mean", "success", "illegal"),
        ("episode return", "success rate", "illegal actions / episode"),
    ):
        ax.plot(steps, [float(r[key]) for r in rows])
        ax.set_xlabel("env steps")
        ax.set_title(label)
        ax.grid(alpha=0.3)
    fig.suptitle(f"masked PPO, {GRID} (training episodes, last 32)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def crowd_baselines(out: Path, episodes: int) -> str | None:
    """ORCA and social-force robot planners on the crowd env (skipped if the crowd stack is absent)."""
    needed = ("crowdgrid.envs.evaluation", "crowdgrid.agents.planners", "crowdgrid.envs.crowd_nav_v0")
    if any(importlib.util.find_spec(m) is None for m in needed):
        return None
    from crowdgrid.agents.planners import make_planner
    from crowdgrid.envs.evaluation import evaluate
    from crowdgrid.envs.stats import format_table

    rows = []
    for name in ("orca", "sf"):
        res = evaluate(CROWD, make_planner(name), episodes=episodes, seeds=(0,), name=name)
        rows.append(res.row())
    table = format_table(rows)
    (out / "crowd_baselines.md").write_text(table)
    return table


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        description="crowdgrid demo: masked PPO on the grid world vs a scripted robot"
    )
    p.add_argument("--seconds", type=float, default=200.0, help="training wall-time budget [s]")
    p.add_argument("--timesteps", type=int, default=1_000_000, help="training step budget")
    p.add_argument("--episodes", type=int, default=200, help="evaluation episodes per policy")
    p.add_argument("--crowd-episodes", type=int, default=10, help="crowd baseline episodes (0: skip)")
    p.add_argument("--output", default="runs/demo")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)

    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("RAY_AUTH_MODE", "disabled")
    t_start = time.perf_counter()

    from crowdgrid.policies.evaluate import (
        ModulePolicy,
        evaluate_policy,
        make_baseline,
        render_episodes,
        results_table,
        write_results,
    )
    from crowdgrid.policies.presets import get_preset
    from crowdgrid.policies.train import train

    print(
        f"== training masked PPO on {GRID} for up to {args.seconds:.0f} s / {args.timesteps:,} steps",
        flush=True,
    )
    res = train(
        GRID,
        "ppo",
        PRESET,
        stop_timesteps=args.timesteps,
        stop_seconds=args.seconds,
        seed=args.seed,
        output=out / "train",
        overwrite=True,  # the demo's own scratch folder
    )
    steps = int(res.rows[-1]["timesteps"]) if res.rows else 0
    print(f"trained {steps:,} env steps in {res.wall_s:.0f} s; checkpoint {res.checkpoint}", flush=True)
    import ray

    ray.shutdown()

    print(f"== evaluating on {args.episodes} episodes (seeds 10000..), greedy policy vs shortest-path robot")
    learned = ModulePolicy.from_checkpoint(res.checkpoint)
    seeds = (10_000,)
    # the learned policy sees the preset's robot-centred view; the scripted robots read the full grid
    view = dict(get_preset(PRESET).env_config)
    results = [
        evaluate_policy(GRID, learned, seeds, args.episodes, env_config=view, name=f"masked PPO ({PRESET})"),
        evaluate_policy(
            GRID, make_baseline("shortest-path", GRID), seeds, args.episodes, name="shortest-path"
        ),
        evaluate_policy(GRID, make_baseline("random", GRID), seeds, args.episodes, name="random masked"),
    ]
    print(results_table(results), end="")
    write_results(results, out)
    gif = render_episodes(
        GRID, learned, out / "episodes.gif", seeds=(10_000, 10_001, 10_002), env_config=view
    )
    png = plot_learning_curve(res.output / "metrics.csv", out / "learning_curve.png")
    print(f"wrote {gif}, {png}, {out / 'evaluation.md'}")

    if args.crowd_episodes > 0:
        try:
            table = crowd_baselines(out, args.crowd_episodes)
        except Exception as exc:  # the crowd stack is optional for the grid demo: report, do not fail
            print(f"(crowd baselines skipped: {type(exc).__name__}: {exc})")
            table = None
        if table:
            print(f"== crowd baselines on {CROWD} ({args.crowd_episodes} episodes each)")
            print(table, end="")
    print(f"demo finished in {time.perf_counter() - t_start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
