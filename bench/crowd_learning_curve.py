"""Crowd training runs against the seed's own learning curve: return at fixed budgets, time to competence.

Reads the ``metrics.csv`` of runs written by ``examples/train_crowd.py`` (one folder per run, with its
``preset.yaml``) and the seed's training log (``bench/data/seed_training_curves.csv``: GenSafeNav's
``eprewmean``, the mean return of the last 500 finished episodes). For each run it prints

* the training return at 0.23 M, 0.5 M, 1 M, 2 M, 5 M, 10 M env steps next to the seed's, each as the seed
  computes it: the mean over the last 500 finished episodes (episode-weighted over RLlib's per-iteration
  means);
* training success and episode cost over the same window, and λ;
* **time to competence**: wall-clock seconds of training (the sum of ``iter_s``) until the 500-episode
  training success first reaches ``--competence`` (default 0.9), or "not reached" with the best value;
* env steps per second, and the learner's time per SGD step and per sample (``learn_s`` over the preset's
  ``num_epochs × train_batch_size / minibatch_size`` SGD steps and its ``train_batch_size`` samples).

and draws ``--output`` (PNG): return (with the seed's curves), success, cost and λ against env steps.

    python bench/crowd_learning_curve.py runs/c14s0/ours runs/c14s1/ours runs/c14s1/rl_no_aci \\
        --output docs/results/img/crowd_training.png
"""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path

SEED_CSV = Path(__file__).with_name("data") / "seed_training_curves.csv"
BUDGETS = (230_000, 500_000, 1_000_000, 2_000_000, 5_000_000, 10_000_000)
WINDOW = 500  # the seed's eprewmean window [episodes]


def _f(v: str) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def read_run(path: Path) -> dict:
    """One run: its rows (floats) and its preset (for the SGD-step count)."""
    import yaml

    rows = [{k: _f(v) for k, v in r.items()} for r in csv.DictReader((path / "metrics.csv").open())]
    for r in rows:  # shipped checkpoints keep a compact curve without the timing columns
        for key in ("iter_s", "learn_s", "lambda", "collisions", "cost", "success"):
            r.setdefault(key, math.nan)
    preset_path = path / "preset.yaml"
    preset = yaml.safe_load(preset_path.read_text()) if preset_path.exists() else {}
    return {"name": path.name if path.parent.name in ("", ".") else f"{path.parent.name}/{path.name}",
            "rows": rows, "preset": preset}  # fmt: skip


def episode_window_mean(rows: list[dict], key: str, window: int = WINDOW) -> list[float]:
    """Per row, the mean of ``key`` over the last ``window`` finished episodes.

    Each row holds the mean over the episodes that ended in its iteration and the lifetime episode count;
    rows are weighted by their episode counts, the oldest row in the window partially.
    """
    out = []
    counts = []
    prev = 0.0
    for r in rows:
        n = r["episodes"] - prev if math.isfinite(r["episodes"]) else 0.0
        prev = r["episodes"] if math.isfinite(r["episodes"]) else prev
        counts.append(max(n, 0.0))
    for i in range(len(rows)):
        total = weight = 0.0
        j = i
        while j >= 0 and weight < window:
            v, n = rows[j][key], counts[j]
            if math.isfinite(v) and n > 0:
                take = min(n, window - weight)
                total += take * v
                weight += take
            j -= 1
        out.append(total / weight if weight else math.nan)
    return out


def at_budget(steps: list[float], values: list[float], budget: float) -> float:
    """``values`` linearly interpolated at ``budget`` env steps (NaN outside the run)."""
    pts = [(s, v) for s, v in zip(steps, values) if math.isfinite(v)]
    for (s0, v0), (s1, v1) in zip(pts, pts[1:]):
        if s0 <= budget <= s1:
            return v0 + (v1 - v0) * (budget - s0) / (s1 - s0) if s1 > s0 else v1
    return math.nan


def seed_curves() -> dict[str, tuple[list[float], list[float]]]:
    lines = [ln for ln in SEED_CSV.read_text().splitlines() if not ln.startswith("#")]
    curves: dict[str, tuple[list[float], list[float]]] = {}
    for r in csv.DictReader(lines):
        xs, ys = curves.setdefault(r["run"], ([], []))
        xs.append(float(r["env_steps"]))
        ys.append(float(r["mean_return"]))
    return curves


def summarise(run: dict, competence: float) -> dict:
    rows = run["rows"]
    steps = [r["timesteps"] for r in rows]
    ret = episode_window_mean(rows, "return_mean")
    succ = episode_window_mean(rows, "success")
    cost = episode_window_mean(rows, "cost")
    wall = 0.0
    reached = None
    for r, s in zip(rows, succ):
        wall += r["iter_s"] if math.isfinite(r["iter_s"]) else math.nan
        if reached is None and math.isfinite(s) and s >= competence:
            reached = (wall, r["timesteps"])
    p = run["preset"]
    sgd_steps = (
        p.get("num_epochs", math.nan) * p.get("train_batch_size", math.nan) / p.get("minibatch_size", 1)
    )
    tail = rows[-20:]
    learn = sum(r["learn_s"] for r in tail) / len(tail)
    iter_s = sum(r["iter_s"] for r in tail) / len(tail)
    batch = p.get("train_batch_size", math.nan)
    return {
        "name": run["name"],
        "steps": steps,
        "ret": ret,
        "succ": succ,
        "cost": cost,
        "lam": [r["lambda"] for r in rows],
        "wall": wall,
        "reached": reached,
        "best_succ": max((s for s in succ if math.isfinite(s)), default=math.nan),
        "steps_per_s": batch / iter_s if iter_s else math.nan,
        "sgd_ms": 1e3 * learn / sgd_steps if sgd_steps else math.nan,
        "sample_us": 1e6 * learn / batch if batch else math.nan,
    }


def plot(summaries: list[dict], seeds: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5), sharex=True)
    for name, (xs, ys) in seeds.items():
        label = "seed: GenSafeNav Ours_GST" if name == "Ours_GST" else "seed: CrowdNav++ PPO settings"
        axes[0, 0].plot(xs, ys, "k-" if name == "Ours_GST" else "k:", lw=1.5, label=label)
    panels = (("ret", "training return (last 500 episodes)"),
              ("succ", "training success (last 500 episodes)"),
              ("cost", "episode cost (last 500 episodes)"), ("lam", "Lagrange multiplier λ"))  # fmt: skip
    for s in summaries:
        for ax, (key, title) in zip(axes.flat, panels):
            ys = s[key]
            if any(math.isfinite(y) for y in ys):
                ax.plot(s["steps"], ys, label=s["name"])
            ax.set_title(title)
    axes[1, 0].axhline(0.4, color="k", ls="--", lw=0.8, label="cost limit 0.4")
    xmax = max(max(s["steps"]) for s in summaries)
    for ax in axes.flat:
        ax.set_xlim(0, xmax * 1.02)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    for ax in axes[1]:
        ax.set_xlabel("env steps")
    fig.suptitle("crowdgrid/CrowdNav-v0 training against the seed's own training log")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="run folders (each with metrics.csv)")
    parser.add_argument("--competence", type=float, default=0.9, help="training success that counts")
    parser.add_argument("--output", type=Path, default=None, help="PNG of the curves")
    parser.add_argument(
        "--labels", nargs="+", default=None, help="one name per run for the tables and the legend (default: "
        "<parent>/<run folder>)"
    )  # fmt: skip
    args = parser.parse_args()
    if args.labels is not None and len(args.labels) != len(args.runs):
        parser.error(f"--labels: {len(args.labels)} names for {len(args.runs)} runs (give one per run)")
    for run in args.runs:
        if not (run / "metrics.csv").exists():
            parser.error(f"{run}: no metrics.csv")
    seeds = seed_curves()
    summaries = [summarise(read_run(r), args.competence) for r in args.runs]
    for s, label in zip(summaries, args.labels or ()):
        s["name"] = label
    names = ["seed (Ours_GST)", *(s["name"] for s in summaries)]
    print("training return, mean of the last 500 episodes, at env-step budgets")
    print("| budget | " + " | ".join(names) + " |")
    print("|---" * (len(names) + 1) + "|")
    sx, sy = seeds["Ours_GST"]
    for b in BUDGETS:
        cells = [f"{at_budget(sx, sy, b):.1f}"]
        cells += [f"{at_budget(s['steps'], s['ret'], b):.1f}" for s in summaries]
        print(f"| {b / 1e6:g} M | " + " | ".join(c.replace("nan", "–") for c in cells) + " |")
    print()
    print("| run | env steps | wall h | return | success | cost | λ | time to success "
          f"{args.competence:.0%} | env steps/s | learner ms / SGD step | learner µs / sample |")  # fmt: skip
    print("|---" * 11 + "|")
    for s in summaries:
        reached = (
            f"{s['reached'][0] / 3600:.2f} h ({s['reached'][1] / 1e6:.2f} M steps)"
            if s["reached"]
            else f"not reached (best {s['best_succ']:.2f})"
        )
        lam = s["lam"][-1]
        print(
            f"| {s['name']} | {s['steps'][-1] / 1e6:.2f} M | {s['wall'] / 3600:.2f} | {s['ret'][-1]:.1f} | "
            f"{s['succ'][-1]:.2f} | {s['cost'][-1]:.2f} | "
            f"{'–' if not math.isfinite(lam) else f'{lam:.2f}'} | "
            f"{reached} | {s['steps_per_s']:.0f} | {s['sgd_ms']:.1f} | {s['sample_us']:.0f} |"
        )
    if args.output:
        plot(summaries, seeds, args.output)
        print(f"\nwrote {args.output}")


if __name__ == "__main__":
    main()
