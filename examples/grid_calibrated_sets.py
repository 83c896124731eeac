"""Calibrated action sets on the construction site: coverage on held-out states, and calibrated vs
uncalibrated policies under fixed step budgets (CPNAV's split conformal with the Beta correction).

For each p_h in ``--p-h`` (obstacle site, p_o = ``--p-o``) and each scorer (the heuristic BFS scorer, and
with ``--checkpoint`` a trained PPO's probabilities):

1. draw n calibration states (one per episode, seeds 0 …) and 1000 held-out states (seeds 500000 …);
   print the Beta-corrected threshold q̂ and the held-out coverage for every α and n;
2. play the same 200 episodes (reset seeds 900000 …) with the greedy policy, the tree search with every
   legal action admissible (uncalibrated) and the tree search over the calibrated set (α = ``--alpha``,
   n = 1000): success, SPL, illegal moves, steps to connect, success / SPL within 10, 20, 40 steps.

Usage::

    .venv/bin/python examples/grid_calibrated_sets.py --episodes 200
    .venv/bin/python examples/grid_calibrated_sets.py --checkpoint runs/…/checkpoints/final --egocentric 7
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

import numpy as np

from crowdgrid.gridworld import calibration as cal
from crowdgrid.gridworld.single_agent import ConstructionSiteEnv


@dataclass
class Args:
    p_h: tuple[float, ...] = (0.0, 0.3)
    """Human randomness values to study."""
    p_o: float = 0.3
    """Obstacle randomness (obstacle site)."""
    alphas: tuple[float, ...] = (0.05, 0.1, 0.2)
    """Risk levels α of the coverage table."""
    sizes: tuple[int, ...] = (500, 1000)
    """Calibration set sizes n."""
    delta: float = 0.01
    """Failure probability δ of the Beta correction (CPNAV's 99 % confidence)."""
    alpha: float = 0.1
    """α of the calibrated policy in the comparison."""
    episodes: int = 200
    """Episodes of the comparison."""
    held_out: int = 1000
    """Held-out states of the coverage table."""
    checkpoint: str | None = None
    """A trained grid checkpoint whose action probabilities are a second scorer."""
    egocentric: int = 0
    """The checkpoint's egocentric radius (its preset's env option; 0 = global grid)."""


def main(args: Args) -> None:
    scorers = {"heuristic": (cal.HeuristicScorer(1.0), 0)}
    if args.checkpoint:
        from crowdgrid.policies.calibrated import ModuleScorer

        scorers["PPO"] = (ModuleScorer.from_checkpoint(args.checkpoint), args.egocentric)
    for p_h in args.p_h:
        for name, (scorer, ego) in scorers.items():

            def make(p_h=p_h, ego=ego):
                return ConstructionSiteEnv(obstacle=True, p_h=p_h, p_o=args.p_o, egocentric=ego)

            test = cal.collect_states(
                make, scorer, args.held_out, range(500_000, 600_000), rng=np.random.default_rng(1)
            )
            biggest = cal.collect_states(
                make, scorer, max(args.sizes), range(0, 100_000), rng=np.random.default_rng(0)
            )
            print(f"\n## p_h = {p_h}, p_o = {args.p_o}, scorer {name}\n")
            print(f"| n | α | α̂ | q̂ | held-out coverage ({args.held_out} states) |\n|---|---|---|---|---|")
            for n in args.sizes:
                for alpha in args.alphas:
                    q = cal.calibrate(biggest.nonconformity[:n], alpha, args.delta)
                    covered = cal.coverage(q.threshold, test)
                    print(f"| {n} | {alpha} | {q.alpha_hat:.4f} | {q.threshold:.3f} | {covered:.3f} |")
            q = cal.calibrate(biggest.nonconformity[: max(args.sizes)], args.alpha, args.delta)
            res = cal.compare(make, scorer, q.threshold, range(900_000, 900_000 + args.episodes))
            keys = ["success", "spl", "illegal", "steps_to_connect", "success<=10", "spl<=10", "success<=20",
                    "spl<=20", "backtracks"]  # fmt: skip
            print("\n| policy | " + " | ".join(keys) + " |\n|---|" + "---|" * len(keys))
            for policy, row in res.items():
                print(f"| {policy} | " + " | ".join(row[k].format(3) for k in keys) + " |")


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=Args.episodes)
    p.add_argument("--checkpoint", default=None)
    p.add_argument("--egocentric", type=int, default=0)
    p.add_argument("--alpha", type=float, default=Args.alpha)
    a = p.parse_args()
    main(Args(episodes=a.episodes, checkpoint=a.checkpoint, egocentric=a.egocentric, alpha=a.alpha))
