"""Dense-crowd study after Trautman et al., ICRA 2013 (Figs 5–6): unsafe-run rate and time to goal against
crowd density, for the seed baseline planners and RL policies.

For each density ρ in ``--densities`` (default 0.1, 0.2, …, 1.0 people/m²) it evaluates every method in
``crowdgrid/CrowdNavDense-v0`` (``scenario="dense"``: round(64ρ) humans wandering in [−4, 4]², robot
(−3, 0) → (3, 0), humans see the robot) with :func:`crowdgrid.envs.evaluation.evaluate` on the same episode
seeds for every method, and reports

* the unsafe-run rate [%] (IGP's measure: a collision, or a step with a human closer
  than 1 m while nobody opens the gap; Wilson 95 % interval);
* the unsafe-step share [%]: the share of an episode's steps that meet that rule, averaged over episodes
  (Student-t). The run-level rate saturates near 100 % once close passes are routine; the share still
  ranks the methods there;
* the time to goal NT [s] over successful runs (Student-t 95 % interval; the time limit when none succeeds);
* SR / CR / TR [%], the measured local density ρ̄ [p/m²] and the planner's decisions per second (CPU time).

Each (method, density) evaluation is stored as it finishes, as ``episodes/<method>_rho<ρ>.json`` under
``--out`` (the episode records, the episode seeds and the decision rate). A rerun with the same ``--out``
loads what is stored instead of evaluating it again, so a killed study resumes where it stopped, and
methods can run in separate processes (one ``--planners`` / ``--policy`` subset each, same ``--out``); a
last call naming every method then writes the joint table and plot. A stored evaluation with other
episode counts or seeds is evaluated again.

It writes ``dense_study.md`` / ``dense_study.csv`` (one row per method and density) and ``dense_study.png``
(unsafe-run rate, unsafe-step share, collision rate and time to goal against density, one line per method
with 95 % error bars) under ``--out``. What the seed reports, to compare with: the reactive planner stalls
above ≈ 0.55 p/m² (no run completed there), and mgIGP is ≈ 3× safer than the non-cooperative planner
(unsafe 0.19 vs 0.63 overall; Fig. 5a).

Usage::

    # the full sweep: 10 densities x 100 episodes per method (needs matplotlib: crowdgrid[viz])
    nice -n 19 python examples/dense_crowd_study.py --policy pretrained:ours-cv
    # a costly planner on fewer episodes, in a second process writing to the same folder
    nice -n 19 python examples/dense_crowd_study.py --planners gp-noncoop --method-episodes gp-noncoop=40
    # reduced check
    nice -n 19 python examples/dense_crowd_study.py --densities 0.2 0.5 0.8 --episodes 3
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import sys
import warnings
from dataclasses import dataclass, field
from pathlib import Path

from crowdgrid.envs.atomic import write_text_atomic
from crowdgrid.envs.evaluation import evaluate
from crowdgrid.envs.metrics import EpisodeRecord, metrics_table, summarize
from crowdgrid.envs.stats import error_bars

sys.path.insert(0, str(Path(__file__).resolve().parent))
from crowd_seed_planners import PLANNERS, TimedPlanner, build  # noqa: E402

ENV_ID = "crowdgrid/CrowdNavDense-v0"


@dataclass
class Args:
    """Command-line arguments."""

    densities: list[float] = field(default_factory=lambda: [round(0.1 * k, 1) for k in range(1, 11)])
    """Crowd densities ρ [people/m²]."""
    episodes: int = 100
    """Episodes per density, test seed and method."""
    method_episodes: dict[str, int] = field(default_factory=dict)
    """Per-method exceptions to ``episodes`` (``--method-episodes gp-noncoop=40``), for costly planners."""
    seeds: list[int] = field(default_factory=lambda: [0])
    """Test seeds."""
    planners: list[str] = field(default_factory=lambda: list(PLANNERS))
    """Registered planner names."""
    policy: list[str] = field(default_factory=list)
    """RL checkpoints or ``pretrained:NAME``."""
    out: Path = Path("runs/dense_crowd_study")
    """Output folder."""


def stored_path(out: Path, method: str, rho: float) -> Path:
    """Where the evaluation of ``method`` at density ``rho`` is stored under ``out``."""
    return out / "episodes" / f"{re.sub(r'[^A-Za-z0-9_.-]+', '_', method)}_rho{rho:.2f}.json"


def evaluate_stored(name: str, rho: float, args: Args) -> tuple[str, list[EpisodeRecord], float]:
    """(method label, episode records, decisions/s) of ``name`` at ``rho``: loaded from ``--out`` if stored
    with the same episodes and seeds, else evaluated and stored."""
    method, policy, env_config = build(name, ENV_ID)
    episodes = args.method_episodes.get(name, args.episodes)
    path = stored_path(args.out, method, rho)
    if path.is_file():
        stored = json.loads(path.read_text())
        if stored["episodes"] == episodes and stored["seeds"] == list(args.seeds):
            records = [EpisodeRecord(**{**r, "intrusion_distances": tuple(r["intrusion_distances"])})
                       for r in stored["records"]]  # fmt: skip
            print(f"{method:>11} rho {rho:.2f}: loaded {path}", flush=True)
            return method, records, stored["decisions_per_second"]
    timed = TimedPlanner(policy, method)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = evaluate(ENV_ID, timed, episodes, tuple(args.seeds), name=method,
                       **{**env_config, "density": rho})  # fmt: skip
    s = res.summary
    print(f"{method:>11} rho {rho:.2f}: unsafe {s['unsafe'].mean:5.1f} %  unsafe steps "
          f"{s['unsafe_steps'].mean:5.1f} %  SR {s['SR'].mean:5.1f} %  NT {s['NT'].mean:5.1f} s  "
          f"({res.wall_time:.0f} s)", flush=True)  # fmt: skip
    path.parent.mkdir(parents=True, exist_ok=True)
    stored = {"method": method, "density": rho, "episodes": episodes, "seeds": list(args.seeds),
              "decisions_per_second": timed.decisions_per_second, "wall_time": res.wall_time,
              "records": [dataclasses.asdict(r) for r in res.records]}  # fmt: skip
    write_text_atomic(path, json.dumps(stored))  # whole or absent: a killed run leaves no torn evaluation
    return method, list(res.records), timed.decisions_per_second


def run(args: Args) -> list[dict[str, object]]:
    rows = []
    for name in [*args.planners, *args.policy]:
        for rho in args.densities:
            method, records, rate = evaluate_stored(name, rho, args)
            s = summarize(records)
            rows.append({
                "method": method, "density": f"{rho:.2f}", "episodes": len(records),
                "unsafe": s["unsafe"], "unsafe_steps": s["unsafe_steps"], "NT": s["NT"], "SR": s["SR"],
                "CR": s["CR"], "TR": s["TR"], "rho_bar": s["density"], "decisions/s": f"{rate:.1f}",
            })  # fmt: skip
    return rows


def plot(rows: list[dict[str, object]], path: Path) -> None:
    """Four panels (unsafe-run rate, unsafe-step share, collision rate, time to goal) against density, one
    line per method with 95 % bars."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise ImportError('plotting needs matplotlib: pip install "crowdgrid[viz]"') from exc
    panels = (
        ("unsafe", "unsafe runs [%]", "Unsafe runs (cf. IGP Fig. 5)"),
        ("unsafe_steps", "unsafe steps [% of the run]", "Share of steps under the unsafe rule"),
        ("CR", "collisions [% of runs]", "Collisions"),
        ("NT", "time to goal [s] (successful runs)", "Efficiency (cf. IGP Fig. 6)"),
    )
    fig, axes = plt.subplots(2, 2, figsize=(11, 8))
    axes = axes.ravel()
    for method in dict.fromkeys(r["method"] for r in rows):
        mine = [r for r in rows if r["method"] == method]
        x = [float(r["density"]) for r in mine]
        for ax, (key, _, _) in zip(axes, panels):
            est = [r[key] for r in mine]
            ax.errorbar(x, [e.mean for e in est], yerr=error_bars(est), marker="o", capsize=3, label=method)
    for ax, (_, ylabel, title) in zip(axes, panels):
        ax.set(xlabel="crowd density ρ [people/m²]", ylabel=ylabel, title=title)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    d = Args()
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--densities", type=float, nargs="+", default=d.densities)
    p.add_argument("--episodes", type=int, default=d.episodes)
    p.add_argument("--method-episodes", nargs="*", default=[], metavar="NAME=N",
                   help="episodes per density and seed for one method (default: --episodes)")  # fmt: skip
    p.add_argument("--seeds", type=int, nargs="+", default=d.seeds)
    p.add_argument("--planners", nargs="*", default=d.planners)
    p.add_argument("--policy", nargs="*", default=d.policy)
    p.add_argument("--out", type=Path, default=d.out)
    ns = p.parse_args(argv)
    method_episodes = {}
    for item in ns.method_episodes:
        name, _, count = item.partition("=")
        if not count.isdigit() or int(count) < 1:
            p.error(f"--method-episodes: {item!r} must be NAME=N with an integer N >= 1")
        method_episodes[name] = int(count)
    args = Args(**{**vars(ns), "method_episodes": method_episodes})
    rows = run(args)
    args.out.mkdir(parents=True, exist_ok=True)
    table = metrics_table(rows)
    print(table)
    (args.out / "dense_study.md").write_text(table)
    (args.out / "dense_study.csv").write_text(metrics_table(rows, fmt="csv"))
    plot(rows, args.out / "dense_study.png")
    print(f"wrote {args.out / 'dense_study.md'} and {args.out / 'dense_study.png'}")


if __name__ == "__main__":
    main()
