"""The ``crowdgrid`` command line: ``train``, ``evaluate``, ``render``, ``sweep``, ``train-predictor``.

Arguments are validated before Ray or torch is imported; a bad argument (unknown env ID or preset, negative
timesteps, missing checkpoint, …) prints one line ``crowdgrid: error: …`` to stderr and exits with status 2,
without a traceback.

Examples::

    crowdgrid train crowdgrid/ConstructionSite-v0 --algo ppo --preset grid --stop-timesteps 1000000
    crowdgrid train crowdgrid/ConstructionSiteObstacle-v0 --algo ppo-lag --preset grid-lag --seed 1
    crowdgrid train crowdgrid/ConstructionSite-v0 --resume runs/…/checkpoints/final --stop-timesteps 2000000
    crowdgrid train crowdgrid/ConstructionSite-v0 --address auto          # an existing Ray cluster
    crowdgrid evaluate runs/…/checkpoints/final crowdgrid/ConstructionSite-v0 --episodes 200 --seeds 0 1
    crowdgrid evaluate shortest-path crowdgrid/ConstructionSite-v0 --episodes 200
    crowdgrid render runs/…/checkpoints/final crowdgrid/ConstructionSite-v0 --seeds 0 1 2 --output ep.gif
    crowdgrid sweep crowdgrid/ConstructionSiteObstacle-v0 --algo ppo-lag --param cost_limit=0.05,0.2 \\
        --param seed=0,1 --stop-timesteps 200000
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

__all__ = ["main"]


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, no usage dump
        raise _CLIError(message)


class _CLIError(Exception):
    pass


def _non_negative_int(text: str) -> int:
    try:
        value = int(text.replace("_", ""))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def _positive_int(text: str) -> int:
    value = _non_negative_int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="crowdgrid", description="Train and evaluate crowdgrid robot policies with RLlib.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    t = sub.add_parser("train", help="train masked PPO / PPO-Lagrangian on a registered env")
    t.add_argument("env_id")
    t.add_argument("--algo", choices=("ppo", "ppo-lag"), default="ppo")
    t.add_argument("--preset", default=None, help="preset name (default 'grid', or the resumed run's)")
    t.add_argument("--stop-timesteps", type=_non_negative_int, default=None, help="total env steps")
    t.add_argument("--seed", type=_non_negative_int, default=0)
    t.add_argument("--output", default=None, help="run directory (default runs/<env>-<algo>-<preset>-…)")
    t.add_argument("--resume", default=None, help="checkpoint to continue from")
    t.add_argument("--address", default=None, help="existing Ray cluster ('auto', 'ray://host:10001')")
    t.add_argument("--num-cpus", type=_positive_int, default=None, help="local Ray CPUs (default 2)")
    t.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override an env field")
    t.add_argument(
        "--lagrange",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a PPO-Lagrangian setting",
    )

    e = sub.add_parser("evaluate", help="evaluate a checkpoint or scripted baseline with 95 %% CIs")
    e.add_argument(
        "policy",
        help="checkpoint path or baseline name (shortest-path, random; orca, sf, lbsgd, igp, "
        "mgigp, gp-noncoop, dwa, mpc)",
    )
    e.add_argument("env_id")
    e.add_argument("--episodes", type=_positive_int, default=100, help="episodes per seed")
    e.add_argument("--seeds", type=_non_negative_int, nargs="+", default=[0])
    e.add_argument("--compare", nargs="*", default=[], help="more checkpoints/baselines in the same table")
    e.add_argument("--output", default=None, help="directory for evaluation.md / evaluation.csv")
    e.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override an env field")

    r = sub.add_parser("render", help="write a GIF of episodes of a checkpoint or baseline")
    r.add_argument("policy")
    r.add_argument("env_id")
    r.add_argument("--seeds", type=_non_negative_int, nargs="+", default=[0])
    r.add_argument("--output", default="episode.gif")
    r.add_argument("--fps", type=_positive_int, default=4)
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override an env field")

    s = sub.add_parser("sweep", help="Ray Tune grid over config fields (p_h, cost_limit, lr, seed, …)")
    s.add_argument("env_id")
    s.add_argument("--param", action="append", default=[], metavar="KEY=V1,V2", required=True)
    s.add_argument("--algo", choices=("ppo", "ppo-lag"), default="ppo")
    s.add_argument("--preset", default="grid")
    s.add_argument("--stop-timesteps", type=_non_negative_int, default=None)
    s.add_argument("--seed", type=_non_negative_int, default=0)
    s.add_argument("--output", default="runs/sweep")
    s.add_argument("--address", default=None)
    s.add_argument("--num-cpus", type=_positive_int, default=None)
    s.add_argument("--max-concurrent", type=_positive_int, default=1)

    sub.add_parser(
        "train-predictor", help="train the learned trajectory predictor (crowd env)", add_help=False
    )
    return p


def _env_overrides(items: Sequence[str]) -> dict:
    from crowdgrid.policies.sweep import parse_value

    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--set/--lagrange expect KEY=VALUE, got {item!r}")
        out[key] = parse_value(value)
    return out


def _check_policy_arg(policy: str, env_id: str) -> None:
    from crowdgrid.envs.registry import get_spec
    from crowdgrid.policies.evaluate import CROWD_BASELINES, GRID_BASELINES

    names = GRID_BASELINES if get_spec(env_id).family == "gridworld" else CROWD_BASELINES
    if policy.lower().replace("_", "-") in names:
        return
    if policy.startswith("pretrained:"):
        from crowdgrid.policies.pretrained import resolve

        resolve(policy)  # ValueError listing the shipped checkpoints
        return
    path = Path(policy)
    if not path.exists():
        raise ValueError(f"checkpoint {policy!r} does not exist (and is not a baseline: {', '.join(names)})")
    from crowdgrid.policies.evaluate import find_module_dir

    find_module_dir(path)


def _run(args: argparse.Namespace, rest: list[str]) -> int:
    from crowdgrid.envs.registry import get_spec

    if args.command == "train-predictor":
        import importlib

        return int(importlib.import_module("crowdgrid.envs.learned_predictor").main(rest) or 0)
    get_spec(args.env_id)  # ValueError listing the known IDs
    if args.command == "train":
        from crowdgrid.policies.presets import get_preset

        preset = get_preset(args.preset) if args.preset is not None else None
        if args.lagrange:
            preset = preset or get_preset("grid")
            preset = preset.replace(lagrange={**preset.lagrange, **_env_overrides(args.lagrange)})
        if args.resume is not None and not (Path(args.resume) / "rllib_checkpoint.json").exists():
            raise ValueError(f"--resume {args.resume!r} is not an RLlib checkpoint")
        env_config = _env_overrides(args.set)
        from crowdgrid.policies.train import train

        res = train(
            args.env_id,
            args.algo,
            preset,
            stop_timesteps=args.stop_timesteps,
            seed=args.seed,
            output=args.output,
            resume=args.resume,
            address=args.address,
            num_cpus=args.num_cpus,
            env_config=env_config,
        )
        print(f"final checkpoint: {res.checkpoint}")
        print(f"metrics: {res.output / 'metrics.csv'} (TensorBoard: {res.output / 'tb'})")
        return 0
    if args.command in ("evaluate", "render"):
        policies = [args.policy] + (list(args.compare) if args.command == "evaluate" else [])
        for p in policies:
            _check_policy_arg(p, args.env_id)
        env_config = _env_overrides(args.set)
        from crowdgrid.policies.evaluate import (
            evaluate_policy,
            load_policy,
            render_episodes,
            results_table,
            training_env_config,
            write_results,
        )

        def config_for(policy_arg: str) -> dict:
            trained = training_env_config(policy_arg)
            if trained:
                print(f"{policy_arg}: env config from its run {trained} (--set on top)")
            return {**trained, **env_config}

        if args.command == "render":
            _, policy = load_policy(args.policy, args.env_id)
            path = render_episodes(
                args.env_id, policy, args.output, args.seeds, env_config=config_for(args.policy), fps=args.fps
            )
            print(f"wrote {path}")
            return 0
        results = []
        for p in policies:
            name, policy = load_policy(p, args.env_id)
            results.append(
                evaluate_policy(
                    args.env_id, policy, args.seeds, args.episodes, env_config=config_for(p), name=name
                )
            )
        print(results_table(results), end="")
        if args.output:
            print(f"wrote {write_results(results, args.output)}")
        return 0
    if args.command == "sweep":
        from crowdgrid.policies.presets import get_preset
        from crowdgrid.policies.sweep import apply_overrides, parse_grid, sweep, sweep_table

        grid = parse_grid(args.param)
        preset = get_preset(args.preset)
        for key, values in grid.items():
            for v in values:
                apply_overrides(preset, {key: v})
        rows = sweep(
            args.env_id,
            grid,
            algo=args.algo,
            preset=preset,
            stop_timesteps=args.stop_timesteps,
            seed=args.seed,
            output=args.output,
            address=args.address,
            num_cpus=args.num_cpus,
            max_concurrent=args.max_concurrent,
        )
        print(sweep_table(rows), end="")
        return 0
    raise _CLIError(f"unknown command {args.command!r}")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``crowdgrid`` script; returns the exit status (0 ok, 2 bad arguments)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = _parser()
    try:
        if argv and argv[0] == "train-predictor":
            args, rest = argparse.Namespace(command="train-predictor"), argv[1:]
        else:
            args, rest = parser.parse_args(argv), []
        return _run(args, rest)
    except (_CLIError, ValueError, FileNotFoundError) as exc:
        msg = " ".join(str(exc).split())
        print(f"crowdgrid: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("crowdgrid: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
