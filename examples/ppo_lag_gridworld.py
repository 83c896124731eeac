"""PPO-Lagrangian vs PPO on the construction site with the moving obstacle and p_h = p_o = 0.3.

The cost is 1 per collision (conflict rule), so the episode cost is the number of collisions. Both runs use
the same preset (``grid-lag``: the ``grid`` network and PPO settings, SGD on λ); PPO-Lagrangian gets a cost
limit below the episode cost unconstrained PPO settles at. Prints both cost curves (mean training episode
cost over the last 100 episodes) side by side, the λ trajectory, a greedy evaluation of both final
policies, and saves ``cost_curves.png``.

    .venv/bin/python examples/ppo_lag_gridworld.py [--timesteps 300000] [--cost-limit 0.05]
"""

from __future__ import annotations

import argparse
import csv
from dataclasses import dataclass
from pathlib import Path


@dataclass
class Args:
    env_id: str = "crowdgrid/ConstructionSiteObstacle-v0"
    """Obstacle site with p_h = p_o = 0.3 (registry)."""
    preset: str = "grid-lag"
    """Preset shared by both runs (its ``lagrange`` block applies to PPO-Lag only)."""
    timesteps: int = 300_000
    """Env steps per run."""
    cost_limit: float = 0.05
    """d: allowed mean episode cost (collisions per episode) for PPO-Lagrangian."""
    lagrange_lr: float = 0.5
    """SGD step on λ per iteration and unit of violation."""
    seed: int = 0
    """Training seed (both runs)."""
    episodes: int = 500
    """Greedy evaluation episodes per policy."""
    output: str = "runs/ppo_lag_gridworld"
    """Parent directory of the two runs."""


def _rows(path: Path) -> list[dict[str, float]]:
    with path.open() as fh:
        return [{k: float(v) for k, v in r.items()} for r in csv.DictReader(fh)]


def main() -> None:
    p = argparse.ArgumentParser()
    for name, default in vars(Args()).items():
        p.add_argument(f"--{name.replace('_', '-')}", type=type(default), default=default)
    args = Args(**vars(p.parse_args()))

    from crowdgrid.envs.stats import format_table
    from crowdgrid.policies.evaluate import ModulePolicy, evaluate_policy, results_table
    from crowdgrid.policies.presets import get_preset
    from crowdgrid.policies.train import train

    base = get_preset(args.preset)
    lag = base.replace(
        lagrange={**base.lagrange, "cost_limit": args.cost_limit, "lagrange_lr": args.lagrange_lr}
    )
    out = Path(args.output)
    runs = {}
    for algo, preset in (("ppo", base), ("ppo-lag", lag)):
        res = train(
            args.env_id, algo, preset, stop_timesteps=args.timesteps, seed=args.seed, output=out / algo
        )
        runs[algo] = (res, _rows(out / algo / "metrics.csv"))

    ppo_rows, lag_rows = runs["ppo"][1], runs["ppo-lag"][1]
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
    print(f"\ncost limit d = {args.cost_limit} collisions / episode\n")
    print(format_table(table), end="")

    def tail_mean(rows, key, frac=0.25):
        tail = rows[-max(1, int(len(rows) * frac)) :]
        return sum(r[key] for r in tail) / len(tail)

    print(
        f"\nlast-quarter mean episode cost: PPO {tail_mean(ppo_rows, 'cost'):.3f}, "
        f"PPO-Lag {tail_mean(lag_rows, 'cost'):.3f} (limit {args.cost_limit}); "
        f"final λ {lag_rows[-1]['lambda']:.3f}\n"
    )
    seeds = (10_000,)
    results = [
        evaluate_policy(
            args.env_id, ModulePolicy.from_checkpoint(runs[a][0].checkpoint), seeds, args.episodes, name=a
        )
        for a in ("ppo", "ppo-lag")
    ]
    print(results_table(results), end="")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.5))
    for name, rows in (("PPO", ppo_rows), ("PPO-Lagrangian", lag_rows)):
        ax1.plot([r["timesteps"] for r in rows], [r["cost"] for r in rows], label=name)
    ax1.axhline(args.cost_limit, color="k", ls="--", label="cost limit")
    ax1.set_xlabel("env steps")
    ax1.set_ylabel("episode cost (collisions)")
    ax1.legend()
    ax2.plot([r["timesteps"] for r in lag_rows], [r["lambda"] for r in lag_rows])
    ax2.set_xlabel("env steps")
    ax2.set_ylabel("λ")
    fig.tight_layout()
    fig.savefig(out / "cost_curves.png", dpi=100)
    print(f"wrote {out / 'cost_curves.png'}")


if __name__ == "__main__":
    main()
