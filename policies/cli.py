"""The ``crowdgrid`` command line: ``train``, ``evaluate``, ``render``, ``sweep``, ``ablate``,
``train-predictor``.

Every command follows one rule. Bad input (unknown env ID or preset, an env field out of its range, a
missing checkpoint, an unwritable output folder, a Ray address with no cluster behind it, a missing extra)
is checked before any expensive work starts and prints one line ``crowdgrid: error: …`` to stderr, exit
status 2. A failure at run time prints one line too, exit status 1. ``--debug`` (anywhere on the line)
shows the traceback instead. Outputs are written to temp names and renamed when complete, so a failed call
leaves no partial files. ``train`` stopped by SIGINT / SIGTERM writes a final checkpoint first (exit 130 /
143); ``train --resume RUN_DIR`` continues it with everything its ``run.json`` records.

Examples::

    crowdgrid train crowdgrid/ConstructionSite-v0 --algo ppo --preset grid --stop-timesteps 1000000
    crowdgrid train crowdgrid/ConstructionSiteObstacle-v0 --algo ppo-lag --preset grid-lag --seed 1
    crowdgrid train --resume runs/… --stop-timesteps 2000000              # continue a run (or a checkpoint)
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


def _seed_range(text: str) -> list[int]:
    """``START:STOP`` -> the reset seeds START..STOP-1."""
    start, sep, stop = text.partition(":")
    if not sep:
        raise argparse.ArgumentTypeError(f"expected START:STOP, got {text!r}")
    first, last = _non_negative_int(start), _non_negative_int(stop)
    if last <= first:
        raise argparse.ArgumentTypeError(f"STOP must exceed START, got {text!r}")
    return list(range(first, last))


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


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="crowdgrid", description="Train and evaluate crowdgrid robot policies with RLlib.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    t = sub.add_parser("train", help="train masked PPO / PPO-Lagrangian on a registered env")
    t.add_argument("env_id", nargs="?", default=None, help="env ID (optional with --resume)")
    t.add_argument(
        "--algo", choices=("ppo", "ppo-lag"), default=None, help="default ppo, or the resumed run's"
    )
    t.add_argument("--preset", default=None, help="preset name (default 'grid', or the resumed run's)")
    t.add_argument("--stop-timesteps", type=_non_negative_int, default=None, help="total env steps")
    t.add_argument("--seed", type=_non_negative_int, default=None, help="default 0, or the resumed run's")
    t.add_argument("--output", default=None, help="run directory (default runs/<env>-<algo>-<preset>-…)")
    t.add_argument(
        "--resume",
        default=None,
        help="run directory (or a checkpoint in it) to continue: algo, preset, env overrides, seed and "
        "folder come from its run.json; a conflicting flag is refused",
    )
    t.add_argument(
        "--checkpoint-every", type=_non_negative_int, default=None, help="iterations (default: the preset's)"
    )
    t.add_argument(
        "--checkpoint-seconds",
        type=_positive_float,
        default=300.0,
        help="also checkpoint when this much wall time passed since the last one (default 300)",
    )
    t.add_argument("--keep-checkpoints", type=_positive_int, default=3, help="periodic checkpoints kept")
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
    e.add_argument(
        "--reset-seeds",
        type=_seed_range,
        default=None,
        metavar="START:STOP",
        help="one episode per reset seed START..STOP-1 instead of --seeds/--episodes",
    )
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

    a = sub.add_parser("ablate", help="grid-world ablation (default: the p_h/p_o study): Tune, CIs, plots")
    a.add_argument("env_id")
    a.add_argument("--grid", action="append", default=[], metavar="FIELD=V1,V2", help="a grid axis")
    a.add_argument("--algo", choices=("ppo", "ppo-lag"), default="ppo")
    a.add_argument("--preset", default="grid-v3")
    a.add_argument("--seeds", type=_positive_int, default=3, help="training seeds 0..N-1 per setting")
    a.add_argument("--stop-timesteps", type=_positive_int, default=None, help="env steps per trial")
    a.add_argument("--eval-episodes", type=_positive_int, default=200, help="greedy episodes per trial")
    a.add_argument("--output", required=True, help="study folder (rerun the same command to resume)")
    a.add_argument("--address", default=None)
    a.add_argument("--num-cpus", type=_positive_int, default=None)
    a.add_argument("--max-concurrent", type=_non_negative_int, default=0, help="0: as many as CPUs")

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

        return int(importlib.import_module("crowdgrid.policies.predictor_training").main(rest) or 0)
    if args.env_id is not None:
        get_spec(args.env_id)  # ValueError listing the known IDs
    _require_extra(args)
    if getattr(args, "address", None):
        check_address(args.address)
    if args.command == "train":
        from crowdgrid.policies.presets import get_preset

        preset = get_preset(args.preset) if args.preset is not None else None
        from crowdgrid.policies.train import _UNSET, TrainingInterrupted, plan_run, train

        kwargs = dict(
            stop_timesteps=args.stop_timesteps,
            seed=_UNSET if args.seed is None else args.seed,
            output=args.output,
            resume=args.resume,
            env_config=_env_overrides(args.set),
            lagrange=_env_overrides(args.lagrange),
        )
        plan_run(args.env_id, args.algo, preset, **kwargs)  # every bad input refused before Ray starts
        try:
            res = train(
                args.env_id,
                args.algo,
                preset,
                address=args.address,
                num_cpus=args.num_cpus,
                checkpoint_every=args.checkpoint_every,
                checkpoint_seconds=args.checkpoint_seconds,
                keep_checkpoints=args.keep_checkpoints,
                handle_signals=True,
                **kwargs,
            )
        except TrainingInterrupted as exc:
            print(f"crowdgrid: {exc}; continue with --resume {exc.checkpoint.parent.parent}", file=sys.stderr)
            return 128 + exc.signum
        print(f"final checkpoint: {res.checkpoint}")
        print(f"metrics: {res.output / 'metrics.csv'} (TensorBoard: {res.output / 'tb'})")
        return 0
    if args.command in ("evaluate", "render"):
        policies = [args.policy] + (list(args.compare) if args.command == "evaluate" else [])
        for p in policies:
            _check_policy_arg(p, args.env_id)
        env_config = _env_overrides(args.set)
        from crowdgrid.policies.registration import make_env
        from crowdgrid.policies.train import check_writable

        probe = make_env(args.env_id, env_config)  # ValueError naming a bad --set field, before any work
        probe.close()
        if args.output:
            check_writable(Path(args.output) if args.command == "evaluate" else Path(args.output).parent)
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
                    args.env_id,
                    policy,
                    args.seeds,
                    args.episodes,
                    env_config=config_for(p),
                    name=name,
                    reset_seeds=args.reset_seeds,
                )
            )
        print(results_table(results), end="")
        if args.output:
            print(f"wrote {write_results(results, args.output)}")
        return 0
    if args.command == "ablate":
        from crowdgrid.policies.ablate import run_command

        return run_command(args)
    if args.command == "sweep":
        from crowdgrid.policies.presets import get_preset
        from crowdgrid.policies.sweep import apply_overrides, parse_grid, sweep, sweep_table
        from crowdgrid.policies.train import check_writable

        grid = parse_grid(args.param)
        preset = get_preset(args.preset)
        for key, values in grid.items():
            for v in values:
                apply_overrides(preset, {key: v})
        check_writable(Path(args.output))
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


_EXTRA_MODULES = {"ray": "rllib", "torch": "rllib", "yaml": "rllib"}


def _require_extra(args: argparse.Namespace) -> None:
    """Bad input (exit 2) when a command needs the ``rllib`` extra and it is not installed."""
    import importlib.util

    if args.command in ("evaluate", "render"):
        from crowdgrid.policies.evaluate import CROWD_BASELINES, GRID_BASELINES

        policies = [args.policy] + list(getattr(args, "compare", []) or [])
        baselines = {*GRID_BASELINES, *CROWD_BASELINES}
        if all(p.lower().replace("_", "-") in baselines for p in policies):
            return  # scripted baselines run without Ray or torch
    for module, extra in _EXTRA_MODULES.items():
        if importlib.util.find_spec(module) is None:
            raise _CLIError(f'`crowdgrid {args.command}` needs {module}: pip install "crowdgrid[{extra}]"')


def check_address(address: str) -> None:
    """Bad input (exit 2) unless a Ray cluster answers at ``address`` (checked in seconds, before Ray
    starts): ``auto`` needs ``RAY_ADDRESS`` or a cluster started with ``ray start`` on this machine,
    ``host:port`` / ``ray://host:port`` a TCP listener there."""
    import os
    import socket
    import tempfile

    target = address
    if address == "auto":
        target = os.environ.get("RAY_ADDRESS", "")
        if not target:
            tmp = os.environ.get("RAY_TMPDIR") or os.path.join(tempfile.gettempdir(), "ray")
            current = Path(tmp) / "ray_current_cluster"
            if not current.is_file() or not current.read_text().strip():
                raise _CLIError(
                    "--address auto: no running Ray cluster found on this machine (start one with "
                    "`ray start --head`, or leave --address out to start Ray here)"
                )
            target = current.read_text().strip()
    hostport = target.split("://", 1)[-1].rstrip("/")
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        raise _CLIError(f"--address {address!r}: expected 'auto', 'host:port' or 'ray://host:port'")
    try:
        with socket.create_connection((host, int(port)), timeout=3.0):
            pass
    except OSError as exc:
        raise _CLIError(
            f"--address {address!r}: no Ray cluster answers at {host}:{port} ({exc.strerror or exc})"
        ) from None


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``crowdgrid`` script; returns the exit status (0 ok, 1 runtime failure, 2 bad
    input, 128 + N stopped by signal N)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    argv = [a for a in argv if a != "--debug"]
    parser = _parser()
    try:
        if argv and argv[0] == "train-predictor":
            args, rest = argparse.Namespace(command="train-predictor"), argv[1:]
        else:
            args, rest = parser.parse_args(argv), []
        return _run(args, rest)
    except (_CLIError, ValueError, FileNotFoundError, ModuleNotFoundError) as exc:
        if debug:
            raise
        msg = " ".join(str(exc).split())
        if isinstance(exc, ModuleNotFoundError):
            msg = f'{msg} (install the extra: pip install "crowdgrid[all]")'
        print(f"crowdgrid: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("crowdgrid: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a failure at run time: one line (the traceback with --debug)
        if debug:
            raise
        msg = " ".join(str(exc).split()) or "(no message)"
        print(f"crowdgrid: error: {type(exc).__name__}: {msg} (rerun with --debug for the traceback)",
              file=sys.stderr)  # fmt: skip
        return 1


if __name__ == "__main__":
    sys.exit(main())
