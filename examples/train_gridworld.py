"""Train masked PPO on the construction-site grid world (no obstacle, p_h = 0) and evaluate it greedily
against the shortest-path robot on the same seeds — the issue's "≥ 95 % success, ≤ 0.05 illegal actions
per episode within 1 M env steps and 15 minutes" experiment.

    .venv/bin/python examples/train_gridworld.py                       # the full 1 M-step run
    .venv/bin/python examples/train_gridworld.py --timesteps 8192      # a quick check

Prints the progress line per iteration, the first env step count at which the training success (last 32
episodes) reached 95 %, and the evaluation table (95 % intervals).
"""

from __future__ import annotations

import argparse
import csv
from dataclasses import dataclass
from pathlib import Path


@dataclass
class Args:
    env_id: str = "crowdgrid/ConstructionSite-v0"
    """Env ID (the registry's no-obstacle, p_h = 0 site)."""
    preset: str = "grid"
    """Training preset."""
    timesteps: int = 1_000_000
    """Env-step budget."""
    seconds: float = 15 * 60
    """Wall-time budget [s]."""
    seed: int = 0
    """Training seed."""
    episodes: int = 500
    """Evaluation episodes per policy (reset seeds 10000 ...)."""
    output: str = "runs/train_gridworld"
    """Run directory."""


def main() -> None:
    p = argparse.ArgumentParser()
    for name, default in vars(Args()).items():
        p.add_argument(f"--{name.replace('_', '-')}", type=type(default), default=default)
    args = Args(**vars(p.parse_args()))

    from crowdgrid.policies.evaluate import ModulePolicy, evaluate_policy, make_baseline, results_table
    from crowdgrid.policies.train import train

    res = train(
        args.env_id,
        "ppo",
        args.preset,
        stop_timesteps=args.timesteps,
        stop_seconds=args.seconds,
        seed=args.seed,
        output=args.output,
    )
    with (Path(args.output) / "metrics.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    reached = next((r for r in rows if float(r["success"]) >= 0.95), None)
    print(f"trained {rows[-1]['timesteps']} env steps in {res.wall_s:.0f} s")
    if reached:
        print(f"training success >= 95 % first at {float(reached['timesteps']):,.0f} steps")
    policy = ModulePolicy.from_checkpoint(res.checkpoint)
    seeds = (10_000,)
    results = [
        evaluate_policy(args.env_id, policy, seeds, args.episodes, name="masked PPO"),
        evaluate_policy(args.env_id, make_baseline("shortest-path", args.env_id), seeds, args.episodes),
    ]
    print(results_table(results), end="")


if __name__ == "__main__":
    main()
