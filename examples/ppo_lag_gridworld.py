"""PPO-Lagrangian vs PPO on the construction site with the moving obstacle and p_h = p_o = 0.3.

The cost is 1 per collision (conflict rule), so the episode cost is the number of collisions. Both runs use
the same preset (default ``grid-lag-v3``: the ``grid`` network and PPO settings on the robot-centred
view; its ``lagrange`` block — standardised cost advantages, SGD on λ clipped to [0, 2], d = 0.05 —
applies to PPO-Lag only) and the same env-step budget. Prints both training-cost curves side by side
(mean episode cost over the last ``cost_window`` training episodes, per iteration) with λ, a summary
table (last-quarter training cost with a 95 % interval over those iterations; greedy and sampled
evaluation cost / success with 95 % intervals on the same reset seeds, next to the scripted cautious and
shortest-path robots), and saves ``cost_curves.png`` (cost curves of both with the limit line, λ curve)
and ``summary.md``.

    .venv/bin/python examples/ppo_lag_gridworld.py [--timesteps 300000] [--cost-limit 0.1] \\
        [--lagrange lagrange_lr=2.0 ...] [--reuse]
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path


@dataclass
class Args:
    env_id: str = "crowdgrid/ConstructionSiteObstacle-v0"
    """Obstacle site with p_h = p_o = 0.3 (registry)."""
    preset: str = "grid-lag-v3"
    """Preset shared by both runs (its ``lagrange`` block applies to PPO-Lag only)."""
    timesteps: int = 300_000
    """Env steps per run (the same budget for both)."""
    cost_limit: float = -1.0
    """d: allowed mean episode cost (collisions per episode) for PPO-Lagrangian (< 0: the preset's)."""
    seed: int = 0
    """Training seed (both runs)."""
    episodes: int = 1000
    """Evaluation episodes per policy (reset seeds 10000, 10001, ...)."""
    output: str = "runs/ppo_lag_gridworld"
    """Parent directory of the two runs."""


def _rows(path: Path) -> list[dict[str, float]]:
    with path.open() as fh:
        return [{k: float(v) for k, v in r.items()} for r in csv.DictReader(fh)]


def _cpu_s() -> float:
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for name, default in vars(Args()).items():
        p.add_argument(f"--{name.replace('_', '-')}", type=type(default), default=default)
    p.add_argument("--lagrange", action="append", default=[], metavar="KEY=VALUE", help="PPO-Lag override")
    p.add_argument("--reuse", action="store_true", help="evaluate the existing runs under --output")
    ns = vars(p.parse_args())
    extra, reuse = ns.pop("lagrange"), ns.pop("reuse")
    args = Args(**ns)

    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from grid_cautious_robot import CautiousRobot

    from crowdgrid.envs.stats import format_table, mean_ci
    from crowdgrid.policies.evaluate import (
        ModulePolicy,
        evaluate_policy,
        make_baseline,
        results_table,
    )
    from crowdgrid.policies.presets import get_preset
    from crowdgrid.policies.sweep import parse_value
    from crowdgrid.policies.train import train

    base = get_preset(args.preset)
    lagrange = dict(base.lagrange)
    if args.cost_limit >= 0:
        lagrange["cost_limit"] = args.cost_limit
    for item in extra:
        key, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"--lagrange must look like KEY=VALUE, got {item!r}")
        lagrange[key] = parse_value(value)
    lag = base.replace(lagrange=lagrange)
    limit = float(lag.lagrange.get("cost_limit", 0.4))
    out = Path(args.output)
    timing = {}
    for algo, preset in (("ppo", base), ("ppo-lag", lag)):
        ckpt = out / algo / "checkpoints" / "final"
        if reuse and (ckpt / "rllib_checkpoint.json").exists():
            continue
        t0, c0 = time.perf_counter(), _cpu_s()
        train(args.env_id, algo, preset, stop_timesteps=args.timesteps, seed=args.seed, output=out / algo)
        timing[algo] = (time.perf_counter() - t0, _cpu_s() - c0)
    rows = {a: _rows(out / a / "metrics.csv") for a in ("ppo", "ppo-lag")}
    ppo_rows, lag_rows = rows["ppo"], rows["ppo-lag"]

    table = []
    every = max(1, len(ppo_rows) // 12)
    for i in range(0, min(len(ppo_rows), len(lag_rows)), every):
        a, b = ppo_rows[i], lag_rows[i]
        table.append(
            {
                "env steps": int(a["timesteps"]),
                "PPO cost": a["cost"],
                "PPO-Lag cost": b["cost"],
                "λ": b["lambda"],
                "PPO return": a["return_mean"],
                "PPO-Lag return": b["return_mean"],
            }
        )
    print(f"\ncost limit d = {limit} collisions / episode; {args.timesteps} env steps each\n")
    print(format_table(table), end="")
    for algo, (wall, cpu) in timing.items():
        print(f"{algo}: {wall / 60:.1f} min wall, {cpu / 60:.1f} min CPU (process and children)")

    def tail(rs, key, frac=0.25):
        return [r[key] for r in rs[-max(1, int(len(rs) * frac)) :] if math.isfinite(r[key])]

    seeds = (10_000,)
    evals = {}
    for algo in ("ppo", "ppo-lag"):
        for explore in (False, True):
            policy = ModulePolicy.from_checkpoint(out / algo / "checkpoints" / "final", explore=explore)
            evals[algo, explore] = evaluate_policy(
                args.env_id, policy, seeds, args.episodes, env_config=base.env_config, name=algo
            )
    scripted = [  # the scripted robots read the global grid: no env overrides (same episodes per seed)
        evaluate_policy(args.env_id, CautiousRobot(wait=True), seeds, args.episodes),
        evaluate_policy(args.env_id, CautiousRobot(wait=False), seeds, args.episodes),
        evaluate_policy(args.env_id, make_baseline("shortest-path", args.env_id), seeds, args.episodes),
    ]
    summary = []
    for algo, rs in (("PPO", ppo_rows), ("PPO-Lag", lag_rows)):
        key = algo.lower()
        g, s = evals[key, False].summary, evals[key, True].summary
        summary.append(
            {
                "policy": algo,
                "train cost, last quarter": mean_ci(tail(rs, "cost")),
                "train success, last quarter": mean_ci(tail(rs, "success")),
                "final λ": rs[-1]["lambda"],
                "greedy cost": g["cost"],
                "greedy success": g["success"],
                "sampled cost": s["cost"],
                "sampled success": s["success"],
            }
        )
    for res in scripted:
        summary.append(
            {"policy": res.name, "greedy cost": res.summary["cost"], "greedy success": res.summary["success"]}
        )
    text = (
        f"{args.env_id}, cost limit d = {limit}, {args.timesteps} env steps per run, preset {args.preset}; "
        f"evaluation: {args.episodes} episodes, reset seeds {seeds[0]}..{seeds[0] + args.episodes - 1}\n\n"
        + format_table(summary)
    )
    print("\n" + text, end="")
    print(
        "\ngreedy evaluation, all metrics:\n" + results_table([evals[a, False] for a in ("ppo", "ppo-lag")])
    )
    (out / "summary.md").write_text(text)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.5))
    for name, rs in (("PPO", ppo_rows), ("PPO-Lagrangian", lag_rows)):
        ax1.plot([r["timesteps"] for r in rs], [r["cost"] for r in rs], label=name)
    ax1.axhline(limit, color="k", ls="--", label=f"cost limit d = {limit}")
    ax1.set_xlabel("env steps")
    ax1.set_ylabel("training episode cost (collisions)")
    ax1.legend()
    ax2.plot([r["timesteps"] for r in lag_rows], [r["lambda"] for r in lag_rows])
    ax2.set_xlabel("env steps")
    ax2.set_ylabel("λ (PPO-Lagrangian)")
    fig.tight_layout()
    fig.savefig(out / "cost_curves.png", dpi=100)
    print(f"wrote {out / 'cost_curves.png'} and {out / 'summary.md'}")


if __name__ == "__main__":
    main()
