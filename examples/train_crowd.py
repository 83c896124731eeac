"""Train crowd-navigation robots with the seed paper's presets, several side by side in one process.

Each preset (``ours`` → PPO-Lagrangian, ``rl_no_aci`` / ``rl_aci`` → PPO; see
:mod:`crowdgrid.policies.crowd_presets`) gets its own RLlib algorithm built by
:func:`crowdgrid.policies.train.build_config`; the loop alternates one iteration of each, so all runs get the
same share of a small machine and every one stops at the same step budget or wall-clock deadline. Per run it
writes ``<output>/<preset>/metrics.csv`` (return, success, cost, λ, timings per iteration), the preset YAML,
and the robot RLModule alone (``module/``, small: what ``crowdgrid evaluate`` and the ``pretrained:`` loader
read) every ``--save-every`` iterations and at the end (also on Ctrl-C and SIGTERM).

Full checkpoints (weights, both Adam states, λ and its cost window, counters) use the same machinery as
``crowdgrid train`` (:mod:`crowdgrid.policies.runs`): ``<output>/<run>/checkpoints/iter_NNNNNN`` every
``--checkpoint-every`` iterations and ``--checkpoint-seconds`` of wall time, and ``checkpoints/final`` at
the end, each written to a temp folder with its completeness marker last, then renamed; the newest
``--keep-checkpoints`` periodic ones are kept. ``--resume`` continues every run from its newest complete
checkpoint (a damaged one is skipped for the previous one); a run holding only the single
``<run>/checkpoint`` folder that earlier versions of this script wrote is resumed from that.

The shipped checkpoints (``crowdgrid/policies/pretrained/``) came from several calls like the one below,
each continuing the previous with ``--init-from``; every call is recorded in the checkpoint's ``info.json``::

    python examples/train_crowd.py --presets ours rl_no_aci --seed 0 --stop-timesteps 2000000 \\
        --deadline 09:20 --output runs/crowd

Variants of a preset take ``--set`` (env fields) / ``--lagrange`` (PPO-Lagrangian settings) and a ``--tag``
that names the run ``<preset>-<tag>``; e.g. the λ-capped and the standardised-cost-advantage probes::

    python examples/train_crowd.py --presets ours --lagrange lambda_max=2 --tag cap2 ...
    python examples/train_crowd.py --presets ours --lagrange standardize_cost_adv=true --tag std ...

For one run with the standard CLI instead (checkpoints, CSV, TensorBoard)::

    crowdgrid train crowdgrid/CrowdNav-v0 --algo ppo-lag --preset ours --stop-timesteps 2000000
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import datetime as dt
import json
import math
import os
import signal
import time
from pathlib import Path

OFFSET_FILE = "train_crowd_offset.json"
"""In each checkpoint: the iteration and timestep offset (from ``--init-from``) added to the logged rows."""


def resume_source(run_dir: Path) -> Path | None:
    """What ``--resume`` continues ``run_dir`` from: its newest complete checkpoint under ``checkpoints/``,
    else the single ``checkpoint/`` folder earlier versions of this script wrote (``checkpoint.old`` is
    renamed back if a kill fell between that version's two renames); None if there is neither."""
    from crowdgrid.policies import runs as run_dirs

    latest = run_dirs.latest_checkpoint(run_dir / "checkpoints")
    if latest is not None:
        return latest.path
    legacy, old = run_dir / "checkpoint", run_dir / "checkpoint.old"
    if not legacy.exists() and (old / "rllib_checkpoint.json").exists():
        old.rename(legacy)
    return legacy if (legacy / "rllib_checkpoint.json").exists() else None


def _deadline(text: str) -> float:
    """``HH:MM`` (UTC, today) → a ``time.time()`` stamp; an argparse type, so bad input is one usage line."""
    try:
        hh, mm = (int(x) for x in text.split(":"))
        now = dt.datetime.now(dt.timezone.utc)
        when = now.replace(hour=hh, minute=mm, second=0, microsecond=0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a time HH:MM (UTC, 00:00 to 23:59)") from None
    if when < now:
        raise argparse.ArgumentTypeError(f"{text} UTC has passed (it must be later today)")
    return when.timestamp()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", nargs="+", default=["ours", "rl_no_aci"])
    parser.add_argument("--env-id", default="crowdgrid/CrowdNav-v0")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--stop-timesteps", type=int, default=2_000_000, help="env steps per run")
    parser.add_argument("--deadline", type=_deadline, default=None, help="stop every run at HH:MM UTC")
    parser.add_argument("--output", default="runs/crowd")
    parser.add_argument("--save-every", type=int, default=10, help="iterations between module saves")
    parser.add_argument(
        "--checkpoint-every", type=int, default=25,
        help="iterations between full checkpoints (<run>/checkpoints/iter_NNNNNN: weights, both Adam "
        "states, λ and its cost window, counters; written atomically with a completeness marker); 0: off",
    )  # fmt: skip
    parser.add_argument(
        "--checkpoint-seconds", type=float, default=300.0,
        help="also checkpoint when this much wall time passed since a run's last checkpoint; 0: off",
    )  # fmt: skip
    parser.add_argument(
        "--keep-checkpoints", type=int, default=3, help="periodic checkpoints kept per run (and final)"
    )
    parser.add_argument(
        "--resume", action="store_true",
        help="continue every run from its newest complete checkpoint (same flags as the first call; "
        "also reads the single <run>/checkpoint folder of earlier versions); metrics.csv is cut back to "
        "the checkpoint's iteration and continues",
    )  # fmt: skip
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override env field")
    parser.add_argument(
        "--lagrange", action="append", default=[], metavar="KEY=VALUE",
        help="override a PPO-Lagrangian setting (e.g. standardize_cost_adv=true, lambda_max=2)",
    )  # fmt: skip
    parser.add_argument(
        "--override", action="append", default=[], metavar="KEY=VALUE",
        help="override a preset field (e.g. vf_loss_coeff=0.25, truncation_as_terminal=true) or, as "
        "model.KEY=VALUE, a model_config entry (e.g. model.learn_log_std=false)",
    )  # fmt: skip
    parser.add_argument(
        "--tag", default=None,
        help="run name suffix: runs are <output>/<preset>-<tag> (needed with --set/--lagrange/--override); "
        "--init-from reads <init-from>/<preset>-<tag>, else <init-from>/<preset>",
    )  # fmt: skip
    parser.add_argument(
        "--init-from", default=None,
        help="runs root of an earlier call: continue each preset from <dir>/<preset>/module (weights; λ from "
        "its metrics.csv; curves continue its step count). Optimiser state is not carried over.",
    )  # fmt: skip
    args = parser.parse_args()
    if (args.set or args.lagrange or args.override) and not args.tag:
        parser.error("--set/--lagrange/--override change the preset: name the variant with --tag")
    if args.checkpoint_every < 0 or args.checkpoint_seconds < 0 or args.keep_checkpoints < 1:
        parser.error("--checkpoint-every and --checkpoint-seconds must be >= 0, --keep-checkpoints >= 1")
    if args.resume and args.init_from:
        parser.error("--resume and --init-from exclude each other")
    if args.resume:  # before Ray starts: every run must hold a checkpoint to continue
        for preset_name in args.presets:
            run_dir = Path(args.output) / (f"{preset_name}-{args.tag}" if args.tag else preset_name)
            if resume_source(run_dir) is None:
                parser.error(f"--resume: {run_dir} holds no complete checkpoint")
    os.environ.setdefault("RAY_AUTH_MODE", "disabled")

    import torch
    from ray.rllib.core import DEFAULT_MODULE_ID

    from crowdgrid.policies import runs as run_dirs
    from crowdgrid.policies.cli import _env_overrides
    from crowdgrid.policies.crowd_presets import CROWD_ALGOS
    from crowdgrid.policies.presets import Preset, get_preset, save_preset
    from crowdgrid.policies.train import (
        METRIC_COLUMNS,
        build_config,
        ensure_ray,
        flatten_result,
        format_progress,
    )

    torch.set_num_threads(args.threads)
    deadline = args.deadline
    deadline_text = time.strftime("%H:%M", time.gmtime(deadline)) if deadline is not None else None
    ensure_ray(num_cpus=2)
    runs = {}
    env_overrides = _env_overrides(args.set)
    lagrange_overrides = _env_overrides(args.lagrange)
    overrides = _env_overrides(args.override)
    model_overrides = {k[len("model.") :]: v for k, v in overrides.items() if k.startswith("model.")}
    field_overrides = {k: v for k, v in overrides.items() if not k.startswith("model.")}
    bad = set(field_overrides) & {"name", "env_config", "lagrange", "model_config", "family", "module"}
    unknown = set(field_overrides) - {f.name for f in dataclasses.fields(Preset)}
    if bad or unknown:
        parser.error(
            f"--override cannot set {sorted(bad | unknown)} (preset fields; --set / --lagrange / model.KEY)"
        )
    extra = "".join(f" --set {x}" for x in args.set) + "".join(f" --lagrange {x}" for x in args.lagrange)
    extra += "".join(f" --override {x}" for x in args.override)
    extra += f" --tag {args.tag}" if args.tag else ""
    extra += f" --deadline {deadline_text}" if deadline_text else ""
    extra += " --resume" if args.resume else ""
    for preset_name in args.presets:
        preset = get_preset(preset_name)
        algo_name = CROWD_ALGOS.get(preset_name, "ppo")
        name = f"{preset_name}-{args.tag}" if args.tag else preset_name
        if env_overrides:
            preset = preset.replace(env_config={**preset.env_config, **env_overrides})
        if lagrange_overrides:
            if not preset.lagrange:
                parser.error(f"--lagrange: preset {preset_name!r} trains with plain PPO (no Lagrangian)")
            preset = preset.replace(lagrange={**preset.lagrange, **lagrange_overrides})
        if model_overrides:
            preset = preset.replace(model_config={**preset.model_config, **model_overrides})
        preset = preset.replace(name=name, **field_overrides)
        out = Path(args.output) / name
        out.mkdir(parents=True, exist_ok=True)
        save_preset(preset, out / "preset.yaml")
        with (out / "command.txt").open("a" if args.resume else "w") as cmd:
            cmd.write(
                f"python examples/train_crowd.py --presets {' '.join(args.presets)} --seed {args.seed} "
                f"--stop-timesteps {args.stop_timesteps} --output {args.output}"
                + (f" --init-from {args.init_from}" if args.init_from else "")
                + extra
                + "\n"
                f"algo={algo_name} env={args.env_id}\n"
            )
        prev_rows: list[dict] = []
        if args.init_from:
            prev = Path(args.init_from) / name
            if not prev.is_dir():
                prev = Path(args.init_from) / preset_name
            prev_rows = list(csv.DictReader((prev / "metrics.csv").open()))
            lam = prev_rows[-1].get("lambda", "nan")
            if preset.lagrange and lam not in ("", "nan"):
                lam = min(float(lam), float(preset.lagrange.get("lambda_max", math.inf)))
                preset = preset.replace(lagrange={**preset.lagrange, "lambda_init": lam})
        algorithm = build_config(args.env_id, algo_name, preset, seed=args.seed).build_algo()
        offset = {"iteration": 0.0, "timesteps": 0.0}
        done = {"iteration": 0.0, "timesteps": 0.0}  # as logged in metrics.csv (offset included)
        if args.resume:
            restored = run_dirs.restore_newest(algorithm.restore_from_path, out / "checkpoints")
            if restored is not None:
                source = restored.path
                done = {"iteration": float(restored.iteration), "timesteps": restored.timesteps}
                offset_file = restored.path / OFFSET_FILE
                if offset_file.exists():
                    offset = {k: float(v) for k, v in json.loads(offset_file.read_text()).items()}
            else:  # the single folder of earlier versions: no marker, no offset (they kept none)
                source = resume_source(out)
                algorithm.restore_from_path(str(source.resolve()))
                done = {"iteration": float(algorithm.iteration), "timesteps": math.nan}
            with (out / "command.txt").open("a") as cmd:
                cmd.write(f"resumed at iteration {done['iteration']:.0f} from {source}\n")
        if args.init_from:
            from ray.rllib.core.rl_module.rl_module import RLModule

            weights = RLModule.from_checkpoint(str((prev / "module").resolve())).get_state()
            algorithm.learner_group.foreach_learner(
                lambda learner, w=weights: learner.module[DEFAULT_MODULE_ID].set_state(w)
            )
            algorithm.env_runner_group.sync_weights(
                from_worker_or_learner_group=algorithm.learner_group, inference_only=True
            )
            offset = {k: float(prev_rows[-1][k]) for k in offset}
            (out / "command.txt").write_text(
                (prev / "command.txt").read_text() + (out / "command.txt").read_text()
            )
        csv_path = out / "metrics.csv"
        if args.resume:  # rows after the checkpoint are redone; a torn last line is dropped
            kept = run_dirs.truncate_metrics(csv_path, int(done["iteration"]), list(METRIC_COLUMNS))
            if math.isnan(done["timesteps"]):
                rows = list(csv.DictReader(csv_path.open())) if kept else []
                done["timesteps"] = float(rows[-1]["timesteps"]) if rows else 0.0
        else:
            with csv_path.open("w", newline="") as fresh:
                header = csv.DictWriter(fresh, fieldnames=list(METRIC_COLUMNS))
                header.writeheader()
                header.writerows(prev_rows)
        fh = csv_path.open("a", newline="")
        writer = csv.DictWriter(fh, fieldnames=list(METRIC_COLUMNS))
        runs[name] = {"algo": algorithm, "out": out, "fh": fh, "writer": writer, "it": 0, "offset": offset,
                      "done": done, "steps": done["timesteps"] - offset["timesteps"],
                      "last_ckpt": time.monotonic()}  # fmt: skip

    def save(run: dict) -> None:
        module = run["algo"].get_module()
        tmp = run["out"] / "module.tmp"
        module.save_to_path(str(tmp.resolve()))
        final = run["out"] / "module"
        if final.exists():
            import shutil

            shutil.rmtree(final)
        tmp.rename(final)

    def checkpoint(run: dict, name: str | None = None) -> None:
        """Full algorithm state to <run>/checkpoints/<name> (default: iter_NNNNNN), atomically with its
        completeness marker; the offset of the logged counters goes with it, for a later --resume."""
        it, steps = int(run["done"]["iteration"]), run["done"]["timesteps"]

        def save_to(path: str) -> None:
            run["algo"].save_to_path(path)
            (Path(path) / OFFSET_FILE).write_text(json.dumps(run["offset"]))

        folder = run["out"] / "checkpoints"
        run_dirs.write_checkpoint(save_to, folder, name or f"iter_{it:06d}", it, steps)
        if name is None:
            run_dirs.prune_checkpoints(folder, args.keep_checkpoints)
        run["last_ckpt"] = time.monotonic()

    def _stop(signum, frame):  # SIGTERM (cluster preemption, `kill`): leave through the finally below
        raise SystemExit(f"stopped by signal {signum}")

    signal.signal(signal.SIGTERM, _stop)
    t0 = time.time()
    try:
        while True:
            active = [n for n, r in runs.items() if r["steps"] < args.stop_timesteps]
            if not active or (deadline is not None and time.time() >= deadline):
                break
            for name in active:
                run = runs[name]
                row = flatten_result(run["algo"].train())
                run["steps"], run["it"] = row["timesteps"], run["it"] + 1
                for key, value in run["offset"].items():
                    row[key] += value
                run["done"] = {"iteration": row["iteration"], "timesteps": row["timesteps"]}
                run["writer"].writerow(row)
                run["fh"].flush()
                print(f"[{name:10s} {time.time() - t0:7.0f}s] {format_progress(row)}", flush=True)
                if run["it"] % args.save_every == 0:
                    save(run)
                due_time = (
                    args.checkpoint_seconds and time.monotonic() - run["last_ckpt"] >= args.checkpoint_seconds
                )
                if (args.checkpoint_every and run["it"] % args.checkpoint_every == 0) or due_time:
                    checkpoint(run)
    finally:
        for run in runs.values():
            save(run)
            checkpoint(run, "final")
            run["fh"].close()
            run["algo"].stop()
    print(
        f"done after {time.time() - t0:.0f} s: "
        + ", ".join(f"{n} {r['steps']:.0f} steps" for n, r in runs.items())
    )


if __name__ == "__main__":
    main()
