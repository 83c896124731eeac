"""Copy the robot modules of ``examples/train_crowd.py`` runs into ``crowdgrid/policies/pretrained/``.

Usage::

    python tools/ship_pretrained.py --runs runs/crowd --presets ours rl_no_aci --suffix=-cv

Each ``<runs>/<preset>/module`` becomes ``pretrained/<preset><suffix>/`` with an ``info.json`` recording the
preset, algorithm, seed, env steps trained (last row of ``metrics.csv``), the env configuration the policy
expects and the training command (``command.txt``), and the whole training curve as a compact
``metrics.csv`` (:data:`SHIPPED_COLUMNS`, 4 significant digits).
"""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path

SHIPPED_COLUMNS = (
    "iteration", "timesteps", "episodes", "return_mean", "episode_len_mean", "success", "cost", "lambda",
    "entropy", "steps_per_s",
)  # fmt: skip
"""The columns of a run's ``metrics.csv`` kept in a shipped checkpoint."""


def write_compact_metrics(rows: list[dict[str, str]], path: Path) -> None:
    """Write ``rows`` (a run's ``metrics.csv``) as :data:`SHIPPED_COLUMNS`: counts as integers, the rest
    ``%.4g``."""
    counts = {"iteration", "timesteps", "episodes"}

    def cell(key: str, value: str) -> str:
        x = float(value) if value else math.nan
        return str(int(x)) if key in counts else ("nan" if math.isnan(x) else f"{x:.4g}")

    with path.open("w", newline="") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(SHIPPED_COLUMNS)
        writer.writerows([cell(k, r[k]) for k in SHIPPED_COLUMNS] for r in rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", default="runs/crowd")
    parser.add_argument("--presets", nargs="+", default=["ours", "rl_no_aci"])
    parser.add_argument("--suffix", default="-cv")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--names", nargs="+", default=None,
        help="ship each run as this name instead of <preset><suffix> (one per --presets entry), e.g. the "
        "variant run rl_no_aci-trunc as rl_no_aci-cv",
    )  # fmt: skip
    args = parser.parse_args()
    if args.names is not None and len(args.names) != len(args.presets):
        parser.error(f"--names needs one name per preset ({len(args.presets)}), got {len(args.names)}")

    from crowdgrid.policies.crowd_presets import CROWD_ALGOS
    from crowdgrid.policies.presets import PRESETS, get_preset, load_preset
    from crowdgrid.policies.pretrained import ship

    for i, name in enumerate(args.presets):
        run = Path(args.runs) / name
        rows = list(csv.DictReader((run / "metrics.csv").open()))
        last = rows[-1]
        preset = load_preset(run / "preset.yaml")
        command = (run / "command.txt").read_text().strip()
        # a variant run <preset>-<tag> (train_crowd --tag) records its base preset and what it changed
        base_name = max((p for p in PRESETS if name == p or name.startswith(p + "-")), key=len, default=name)
        changed = {}
        if base_name != name:
            base = get_preset(base_name).to_dict()
            changed = {k: v for k, v in preset.to_dict().items() if k != "name" and base.get(k) != v}
        meta = {
            "preset": base_name,
            "run": name,
            "preset_overrides": changed,
            "algo": CROWD_ALGOS.get(base_name, "ppo" if not preset.lagrange else "ppo-lag"),
            "seed": args.seed,
            "env_id": "crowdgrid/CrowdNav-v0",
            "env_config": dict(preset.env_config),
            "timesteps": int(float(last["timesteps"])),
            "iterations": int(float(last["iteration"])),
            "train_return_mean": float(last["return_mean"]),
            "train_success": float(last["success"]),
            "train_episode_cost": float(last["cost"]),
            "lambda": float(last["lambda"]) if last["lambda"] not in ("", "nan") else None,
            "command": command,
        }
        dst = ship(run / "module", args.names[i] if args.names else name + args.suffix, meta)
        write_compact_metrics(rows, dst / "metrics.csv")
        print(f"{dst}: {meta['timesteps']} steps, success {meta['train_success']:.3f}")


if __name__ == "__main__":
    main()
