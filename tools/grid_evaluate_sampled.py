"""Greedy and sampled (stochastic) evaluation of a grid checkpoint with the ``crowdgrid evaluate`` harness.

``crowdgrid evaluate`` reports the greedy policy (argmax of the masked logits); this adds the sampled policy
(``ModulePolicy(explore=True)``, its torch generator reseeded with each episode's reset seed) on the same
reset seeds, in one table with 95 % intervals.

    .venv/bin/python tools/grid_evaluate_sampled.py runs/grid-v3-s0/checkpoints/final \\
        --episodes 1000 --seeds 10000 --set egocentric=7
"""

from __future__ import annotations

import argparse


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("checkpoint")
    p.add_argument("--env", default="crowdgrid/ConstructionSite-v0")
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--seeds", type=int, nargs="+", default=[10000])
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="env override")
    p.add_argument("--output", default=None)
    args = p.parse_args(argv)

    from crowdgrid.policies.evaluate import ModulePolicy, evaluate_policy, results_table, write_results
    from crowdgrid.policies.sweep import parse_value

    env_config = {k: parse_value(v) for k, _, v in (s.partition("=") for s in args.set)}
    results = [
        evaluate_policy(
            args.env,
            ModulePolicy.from_checkpoint(args.checkpoint, explore=explore),
            args.seeds,
            args.episodes,
            env_config=env_config,
            name="sampled" if explore else "greedy",
        )
        for explore in (False, True)
    ]
    print(results_table(results), end="")
    if args.output:
        print("wrote", write_results(results, args.output, stem="greedy_and_sampled"))


if __name__ == "__main__":
    main()
