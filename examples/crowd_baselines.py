"""Scripted crowd baselines (ORCA robot, social-force robot) next to the seed paper's rows.

Runs :func:`crowdgrid.agents.planners.make_planner` ``"orca"`` and ``"sf"`` for ``episodes`` episodes in
distribution and under each OOD preset (``rushing``, ``social_force``, ``groups``) with
:func:`crowdgrid.envs.evaluation.evaluate`, prints SR / CR / TR / NT / PL / ITR / SD with 95 % intervals next
to the paper's rows (Yao et al., CoRL 2025, Tables I-II), and writes
``runs/crowd_baselines/baselines{_faithful}{_reference}.md`` and ``.csv``.

``--reference`` builds the planners with :data:`crowdgrid.agents.planners.REFERENCE_OPTIONS` (the
CrowdNav++ robots on ``last_human_states``, ORCA with frozen simulator radii). The ``PL+jump`` column adds,
per episode, the distance from the robot's final position to the next episode's start (the last episode
wraps to the first): CrowdNav++'s ``test.py`` sums ``‖last_pos − obs.robot_node[:2]‖`` after every step of
an auto-resetting vector env, so its final term is that jump; compare the paper's PL with ``PL+jump``
(see ``tools/crowd_baseline_hypotheses.py``). The parity table checks |ours − paper| ≤ 4 points
on SR / CR / TR for the ORCA and SF robots.

Usage::

    python examples/crowd_baselines.py                      # 500 episodes per setting (2 seeds x 250)
    python examples/crowd_baselines.py --faithful           # the reference's start noise U(0, 2)^2
    python examples/crowd_baselines.py --protocol paper     # 5 seeds x 250 = 1250 episodes
    python examples/crowd_baselines.py --protocol paper --faithful --reference   # the reference robots
    python examples/crowd_baselines.py --episodes 20 --seeds 0 --settings default   # quick look
    python examples/crowd_baselines.py --itr-horizons --episodes 100 --seeds 0   # ITR/SD vs horizon k
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from crowdgrid.envs.evaluation import EvaluationResult, evaluate
from crowdgrid.envs.metrics import METRIC_COLUMNS, metrics_table
from crowdgrid.envs.stats import mean_ci

SETTINGS = {
    "default": ("in-dist.", "crowdgrid/CrowdNav-v0"),
    "rushing": ("rushing", "crowdgrid/CrowdNavRushing-v0"),
    "social_force": ("SF humans", "crowdgrid/CrowdNavSF-v0"),
    "groups": ("groups", "crowdgrid/CrowdNavGroups-v0"),
}
# Seed paper, Tables I-II (1250 episodes; ITR in %): SR, CR, TR, NT, PL, ITR, SD. None = not legible.
PAPER = {
    ("default", "orca"): (67.84, 27.52, 4.64, 22.80, 19.74, 1.10, 0.50),
    ("default", "sf"): (15.60, 21.44, 62.96, 30.23, 34.64, 3.78, 0.42),
    ("rushing", "orca"): (60.32, 34.96, 4.72, 23.41, 19.84, 2.95, None),
    ("rushing", "sf"): (12.24, 19.12, 68.64, 32.06, 36.15, 5.31, 0.40),
    ("social_force", "orca"): (92.56, 4.88, 2.56, 22.36, 21.91, 0.72, 0.48),
    ("social_force", "sf"): (12.08, 6.72, 81.20, 29.76, 40.56, 1.60, 0.45),
    ("groups", "orca"): (49.44, 46.72, 3.84, 22.98, 19.37, 20.46, 0.39),
    ("groups", "sf"): (2.56, 97.44, 0.00, 9.41, 9.91, 23.59, 0.35),
}
METHODS = {"orca": "ORCA", "sf": "SF"}


@dataclass
class Args:
    """Command-line arguments."""

    episodes: int = 250
    """Episodes per test seed."""
    seeds: list[int] = field(default_factory=lambda: [0, 1])
    """Test seeds (episodes x seeds episodes per setting and method)."""
    protocol: str | None = None
    """``"paper"``: 5 seeds x 250 episodes."""
    settings: list[str] = field(default_factory=lambda: list(SETTINGS))
    """Scenarios to run."""
    methods: list[str] = field(default_factory=lambda: list(METHODS))
    """Planners to run."""
    faithful: bool = False
    """Restore the reference's positive-only start noise (``CrowdConfig.faithful``)."""
    reference: bool = False
    """Planners with :data:`crowdgrid.agents.planners.REFERENCE_OPTIONS`."""
    itr_horizons: bool = False
    """Diagnostic instead of the table: ITR/SD when only the k-th ground-truth step counts (k = 1..5)."""
    out: Path = Path("runs/crowd_baselines")
    """Output folder."""


def parse_args(argv: list[str] | None = None) -> Args:
    d = Args()
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=d.episodes)
    p.add_argument("--seeds", type=int, nargs="+", default=d.seeds)
    p.add_argument("--protocol", choices=["paper"], default=None)
    p.add_argument("--settings", nargs="+", choices=list(SETTINGS), default=d.settings)
    p.add_argument("--methods", nargs="+", choices=list(METHODS), default=d.methods)
    p.add_argument("--faithful", action="store_true")
    p.add_argument("--reference", action="store_true")
    p.add_argument("--itr-horizons", action="store_true")
    p.add_argument("--out", type=Path, default=d.out)
    return Args(**vars(p.parse_args(argv)))


class PathTracker:
    """Wraps a planner and records each episode's start and final robot positions (for ``PL+jump``).

    The final position is the last seen position plus the last command × dt (the command is already
    within v_pref, so the env applies it unchanged up to float32 rounding).
    """

    def __init__(self, planner) -> None:
        self.planner = planner
        self.starts: list[np.ndarray] = []
        self.ends: list[np.ndarray] = []

    def reset(self, seed: int | None = None) -> None:
        self.planner.reset(seed=seed)
        self._new = True

    def act(self, observation, world):
        action = self.planner.act(observation, world)
        if self._new:
            self.starts.append(np.asarray(world.robot_position, dtype=np.float64).copy())
            self.ends.append(self.starts[-1].copy())
            self._new = False
        self.ends[-1] = np.asarray(world.robot_position, dtype=np.float64) + np.asarray(action) * world.dt
        return action

    def jumps(self) -> np.ndarray:
        """(episodes,) distance [m] from each episode's final position to the next episode's start."""
        return np.linalg.norm(np.array(self.ends) - np.roll(np.array(self.starts), -1, axis=0), axis=1)


def parity_row(setting: str, method: str, res: EvaluationResult) -> dict[str, object]:
    """Parity with the paper: |ours − paper| ≤ 4 points on SR, CR and TR."""
    summary = res.summary
    row: dict[str, object] = {"setting": SETTINGS[setting][0], "method": METHODS[method]}
    ok = True
    for i, c in enumerate(("SR", "CR", "TR")):
        delta = summary[c].mean - PAPER[(setting, method)][i]  # summary rates are in %
        row[f"Δ{c}"] = f"{delta:+.2f}"
        ok &= abs(delta) <= 4.0
    row["within ±4"] = "yes" if ok else "no"
    return row


def paper_row(setting: str, method: str) -> dict[str, object]:
    values = PAPER[(setting, method)]
    row: dict[str, object] = {"setting": SETTINGS[setting][0], "method": f"{METHODS[method]} (paper)"}
    for c, v in zip(METRIC_COLUMNS, values):
        row[c] = "–" if v is None else f"{v:.2f}"
        if c == "PL":
            row["PL+jump"] = "–"
    return row


def itr_by_horizon(args: Args) -> None:
    """ITR [%] and SD [m] per single horizon step k (and for any k = 1..5, the paper's definition).

    Same episodes and seeds as :func:`evaluate`; the paper's rule (non-final steps, 0.6 m) with only the k-th
    ground-truth future position of each human. Shows how strongly ITR depends on the horizon.
    """
    import numpy as np

    from crowdgrid.agents.planners import make_planner
    from crowdgrid.envs.evaluation import episode_seeds, make_crowd_env

    rows = []
    for setting in args.settings:
        label, env_id = SETTINGS[setting]
        env = make_crowd_env(env_id, metrics=True, faithful=args.faithful)
        for method in args.methods:
            planner = make_planner(method)
            hits, dist, steps = np.zeros(6), [[] for _ in range(6)], 0
            for _, seed in episode_seeds(args.seeds, args.episodes):
                obs, _ = env.reset(seed=seed)
                planner.reset(seed=seed)
                done = False
                while not done:
                    obs, _, term, trunc, infos = env.step(
                        {"robot_0": planner.act(obs["robot_0"], env.world_view())}
                    )
                    done = term["robot_0"] or trunc["robot_0"]
                    steps += 1
                    if done:
                        break  # the final step is scored as the outcome
                    d = np.linalg.norm(infos["robot_0"]["truth"] - env.world_view().robot_position, axis=-1)
                    per_k = np.append(d.min(axis=0), d.min())  # (K + 1,): each k, then any k
                    for j, v in enumerate(per_k):
                        if v < 0.6:
                            hits[j] += 1
                            dist[j].append(v)
            row: dict[str, object] = {"setting": label, "method": METHODS[method]}
            for j, name in enumerate(["k=1", "k=2", "k=3", "k=4", "k=5", "any k"]):
                sd = float(np.mean(dist[j])) if dist[j] else float("nan")
                row[name] = f"{100 * hits[j] / steps:.2f} / {sd:.2f}"
            rows.append(row)
    print("ITR [%] / SD [m] counting only the k-th ground-truth step (pooled over steps):\n")
    print(metrics_table(rows))


def main(argv: list[str] | None = None) -> list[EvaluationResult]:
    from crowdgrid.agents.planners import REFERENCE_OPTIONS, make_planner

    args = parse_args(argv)
    if args.itr_horizons:
        itr_by_horizon(args)
        return []
    results: list[EvaluationResult] = []
    rows: list[dict[str, object]] = []
    csv_rows: list[dict[str, object]] = []
    suffix = (", faithful" if args.faithful else "") + (", reference planner" if args.reference else "")
    parity: list[dict[str, object]] = []
    for setting in args.settings:
        label, env_id = SETTINGS[setting]
        for method in args.methods:
            t0, c0 = time.perf_counter(), os.times()
            tracker = PathTracker(
                make_planner(method, **(REFERENCE_OPTIONS[method] if args.reference else {}))
            )
            res = evaluate(
                env_id,
                tracker,
                episodes=args.episodes,
                seeds=args.seeds,
                protocol=args.protocol,
                name=METHODS[method],
                faithful=args.faithful,
            )
            results.append(res)
            wall = time.perf_counter() - t0
            c1 = os.times()
            cpu = (c1.user + c1.system + c1.children_user + c1.children_system) - (
                c0.user + c0.system + c0.children_user + c0.children_system
            )
            print(
                f"{label:10s} {METHODS[method]:5s}: {len(res.records)} episodes, {res.env_steps} steps "
                f"in {wall:.1f} s wall, {cpu:.1f} s CPU; load average {os.getloadavg()[0]:.1f}",
                file=sys.stderr,
            )
            ours = res.row(setting=label, method=f"{METHODS[method]} (ours{suffix})")
            paths = np.array([r.path_length for r in res.records])
            ours["PL+jump"] = mean_ci(paths + tracker.jumps()).format(2)
            rows += [ours, paper_row(setting, method)]
            parity.append(parity_row(setting, method, res))
            csv_rows.append(
                {**ours, "episodes": len(res.records), "faithful": args.faithful, "reference": args.reference}
            )
    table = metrics_table(rows)
    n_eps = len(results[0].records) if results else 0
    header = (
        f"Crowd baselines, {n_eps} episodes per row (ours: mean ± 95 % CI half-width; paper: 1250 episodes). "
        "SR/CR/TR/ITR in %, NT in s, PL and SD in m. PL+jump: PL as the reference's test loop sums it "
        "(compare with the paper's PL).\n\n"
    )
    table += "\nParity with the paper (ours − paper, points; target ±4):\n\n" + metrics_table(parity)
    extra_rows = [
        {"env": r.env, "method": r.policy, "density": r.summary["density"], "unsafe": r.summary["unsafe"]}
        for r in results
    ]
    extra = (
        "\nCrowd density ρ̄ [p/m²] around the robot and IGP's unsafe-run rate [%] "
        "(a collision, or a human within 1 m with a non-opening gap):\n\n" + metrics_table(extra_rows)
    )
    print(header + table + extra)
    args.out.mkdir(parents=True, exist_ok=True)
    stem = "baselines" + ("_faithful" if args.faithful else "") + ("_reference" if args.reference else "")
    (args.out / f"{stem}.md").write_text(header + table + extra)
    (args.out / f"{stem}.csv").write_text(metrics_table(csv_rows, fmt="csv"))
    print(f"wrote {args.out / stem}.md and .csv", file=sys.stderr)
    return results


if __name__ == "__main__":
    main()
