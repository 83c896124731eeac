"""The seeds' baseline planners (LB-SGD, IGP, mgIGP, non-cooperative GP, reactive, sampling MPC) in
distribution and under the three OOD shifts, on the same episode seeds as the RL policies and the ORCA / SF
robots, next to the seed paper's MPC row.

Every planner runs through :func:`crowdgrid.envs.evaluation.evaluate` (episode ``i`` of test seed ``s`` is
reset with ``SeedSequence([s, i])``, the schedule ``crowdgrid evaluate`` and ``examples/crowd_baselines.py``
use), so rows are paired episode by episode with any other method evaluated on the same seeds. The table
has SR / CR / TR / NT / PL / ITR / SD with 95 % intervals (Wilson for shares, Student-t for means), the
unsafe-run rate, and the planner's decisions per second (CPU time inside ``act`` only; the env step is not
counted). The paper's MPC row (Yao et al., CoRL 2025, Tables I–II) is printed under ours. ``--policy`` adds
RL checkpoints (a path or ``pretrained:NAME``) evaluated on the same seeds.

Usage::

    # the full evaluation: 500 episodes (2 seeds x 250) per planner and setting
    nice -n 19 python examples/crowd_seed_planners.py
    # with the shipped RL policy and the ORCA / SF robots in the same table
    nice -n 19 python examples/crowd_seed_planners.py --planners lbsgd igp mgigp gp-noncoop dwa mpc orca sf \
        --policy pretrained:ours-cv
    # the cooperation assumption: the same planners when the humans see the robot and avoid it
    nice -n 19 python examples/crowd_seed_planners.py --planners igp dwa lbsgd --episodes 100 \
        --settings default --robot-visible
    # reduced check (what fits a shared 2-core machine)
    nice -n 19 python examples/crowd_seed_planners.py --episodes 20 --seeds 0 --settings default
"""

from __future__ import annotations

import argparse
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

from crowdgrid.agents.planners import make_planner
from crowdgrid.envs.evaluation import evaluate
from crowdgrid.envs.metrics import METRIC_COLUMNS, metrics_table

SETTINGS = {
    "default": ("in-dist.", "crowdgrid/CrowdNav-v0"),
    "rushing": ("rushing", "crowdgrid/CrowdNavRushing-v0"),
    "social_force": ("SF humans", "crowdgrid/CrowdNavSF-v0"),
    "groups": ("groups", "crowdgrid/CrowdNavGroups-v0"),
}
PLANNERS = ("lbsgd", "igp", "mgigp", "gp-noncoop", "dwa", "mpc")
# Seed paper (Yao et al., CoRL 2025) Tables I-II, row MPC (1250 episodes; SR, CR, TR, ITR in %).
PAPER_MPC = {
    "default": (73.76, 25.52, 0.72, 19.09, 20.88, 11.91, 0.43),
    "rushing": (49.76, 49.84, 0.40, 18.52, 17.77, 19.70, 0.39),
    "social_force": (89.76, 10.00, 0.24, 17.07, 20.58, 8.58, 0.41),
    "groups": (69.12, 29.76, 1.12, 20.48, 22.78, 24.08, 0.37),
}


@dataclass
class Args:
    """Command-line arguments."""

    episodes: int = 250
    """Episodes per test seed."""
    seeds: list[int] = field(default_factory=lambda: [0, 1])
    """Test seeds (episodes x seeds episodes per setting and planner)."""
    settings: list[str] = field(default_factory=lambda: list(SETTINGS))
    """Scenarios to run."""
    planners: list[str] = field(default_factory=lambda: list(PLANNERS))
    """Registered planner names (``crowdgrid.agents.planners.planner_names()``)."""
    policy: list[str] = field(default_factory=list)
    """RL checkpoints or ``pretrained:NAME`` to evaluate on the same seeds."""
    out: Path = Path("runs/crowd_seed_planners")
    """Output folder (``planners.md`` / ``planners.csv``)."""
    robot_visible: bool = False
    """Let the simulated humans see and avoid the robot (CrowdNav++ and the seed paper hide it)."""


class TimedPlanner:
    """Wraps a planner (or an ``obs -> action`` policy) and accumulates the CPU time spent in ``act``.

    CPU time of the calling thread (``time.thread_time``), not wall time, so that a loaded machine does not
    distort decisions per second; set ``OMP_NUM_THREADS=1`` for a one-core figure.
    """

    def __init__(self, planner, name: str) -> None:
        self.planner = planner
        self.name = name
        self.seconds = 0.0
        self.calls = 0

    def reset(self, seed: int | None = None) -> None:
        reset = getattr(self.planner, "reset", None)
        if callable(reset):
            reset(seed=seed)

    def act(self, observation, world):
        start = time.thread_time()
        if hasattr(self.planner, "act"):
            action = self.planner.act(observation, world)
        else:
            action = self.planner(observation)
        self.seconds += time.thread_time() - start
        self.calls += 1
        return action

    @property
    def decisions_per_second(self) -> float:
        return self.calls / self.seconds if self.seconds > 0 else float("nan")


def build(name: str, env_id: str):
    """(label, policy, env config) for a planner name or an RL checkpoint."""
    if name.startswith("pretrained:") or Path(name).exists():
        from crowdgrid.policies.evaluate import load_policy, training_env_config

        label, policy = load_policy(name, env_id)
        return label, policy, training_env_config(name)
    return name, make_planner(name), {}


def run(args: Args) -> list[dict[str, object]]:
    rows: list[dict[str, object]] = []
    for setting in args.settings:
        label, env_id = SETTINGS[setting]
        label += ", robot visible" if args.robot_visible else ""
        for name in [*args.planners, *args.policy]:
            method, policy, env_config = build(name, env_id)
            if args.robot_visible:
                env_config = {**env_config, "robot_visible": True}
            timed = TimedPlanner(policy, method)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # IGP's low-ESS warnings are counted instead
                res = evaluate(env_id, timed, args.episodes, tuple(args.seeds), name=method, **env_config)
            row = res.row(METRIC_COLUMNS + ("unsafe",), setting=label, method=method)
            row["episodes"] = len(res.records)
            row["decisions/s"] = f"{timed.decisions_per_second:.1f}"
            low_ess = getattr(policy, "low_ess_steps", None)
            if low_ess is not None:
                row["low-ESS steps"] = low_ess
            rows.append(row)
            print(
                f"{label:>10} {method:>11}: SR {res.summary['SR'].mean:5.1f} %  "
                f"CR {res.summary['CR'].mean:5.1f} %"
                f"  {timed.decisions_per_second:7.1f} decisions/s  ({res.wall_time:.0f} s)",
                flush=True,
            )
            if name == "mpc" and setting in PAPER_MPC and not args.robot_visible:
                paper = {"setting": label, "method": "MPC (paper)", "episodes": 1250}
                paper.update({c: f"{v:.2f}" for c, v in zip(METRIC_COLUMNS, PAPER_MPC[setting])})
                rows.append(paper)
    return rows


def main(argv: list[str] | None = None) -> None:
    d = Args()
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=d.episodes)
    p.add_argument("--seeds", type=int, nargs="+", default=d.seeds)
    p.add_argument("--settings", nargs="+", choices=list(SETTINGS), default=d.settings)
    p.add_argument("--planners", nargs="*", default=d.planners)
    p.add_argument("--policy", nargs="*", default=d.policy)
    p.add_argument("--out", type=Path, default=d.out)
    p.add_argument(
        "--robot-visible", action="store_true", help="the simulated humans see and avoid the robot"
    )
    args = Args(**vars(p.parse_args(argv)))
    rows = run(args)
    columns = ["setting", "method", "episodes", *METRIC_COLUMNS, "unsafe", "decisions/s", "low-ESS steps"]
    rows = [{c: r.get(c, "–") for c in columns} for r in rows]
    table = metrics_table(rows)
    print(table)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "planners.md").write_text(table)
    (args.out / "planners.csv").write_text(metrics_table(rows, fmt="csv"))
    print(f"wrote {args.out / 'planners.md'}")


if __name__ == "__main__":
    main()
