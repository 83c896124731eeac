"""Evaluate crowd robots (shipped checkpoints, baselines) in distribution and under OOD presets; plot curves.

Runs :func:`crowdgrid.policies.evaluate.evaluate_policy` (the harness: same episode seeds for every policy,
SR/CR/TR/NT/PL/ITR/SD with 95 % CIs) for every (env, policy) pair, prints and writes one table
(``<output>/evaluation.md`` / ``.csv``) next to the seed paper's Table I/II rows (Yao et al., CoRL 2025),
and, with ``--curves``, draws the learning curves (return, success, cost, λ against env steps) of the
training runs written by ``examples/train_crowd.py`` to ``<output>/learning_curves.png``.

Example (the shipped results)::

    python examples/evaluate_crowd.py --policies pretrained:ours-cv pretrained:rl_aci-cv \\
        pretrained:rl_no_aci-cv orca sf --episodes 500 --curves runs/crowd --output runs/crowd/eval
"""

from __future__ import annotations

import argparse
import csv
import math
import time
from pathlib import Path

ENVS = {
    "crowdgrid/CrowdNav-v0": "in-dist.",
    "crowdgrid/CrowdNavRushing-v0": "rushing",
    "crowdgrid/CrowdNavSF-v0": "SF humans",
    "crowdgrid/CrowdNavGroups-v0": "groups",
}

# Seed paper (Yao et al., CoRL 2025) Tables I-II, 1250 episodes, SR mean over 3 seeds.
PAPER = {
    "in-dist.": {"Ours w/ CV": (96.03, 3.73, 0.24, 17.88, 24.51, 2.40, 0.45),
                 "RL w/o ACI": (92.67, 7.33, 0.00, 12.89, 19.42, 10.62, 0.39),
                 "ORCA": (67.84, 27.52, 4.64, 22.80, 19.74, 1.10, 0.50),
                 "SF": (15.60, 21.44, 62.96, 30.23, 34.64, 3.78, 0.42)},
    "rushing": {"Ours w/ CV": (87.07, 12.75, 0.19, 18.74, 24.57, 5.29, 0.40),
                "RL w/o ACI": (74.19, 25.81, 0.00, 13.31, 18.20, 18.23, 0.37),
                "ORCA": (60.32, 34.96, 4.72, 23.41, 19.84, 2.95, math.nan),
                "SF": (12.24, 19.12, 68.64, 32.06, 36.15, 5.31, 0.40)},
    "SF humans": {"Ours w/ CV": (98.48, 1.39, 0.13, 19.02, 25.84, 2.04, 0.43),
                  "RL w/o ACI": (95.68, 4.32, 0.00, 12.35, 18.99, 9.98, 0.39),
                  "ORCA": (92.56, 4.88, 2.56, 22.36, 21.91, 0.72, 0.48),
                  "SF": (12.08, 6.72, 81.20, 29.76, 40.56, 1.60, 0.45)},
    "groups": {"Ours w/ CV": (94.51, 5.41, 0.08, 21.16, 30.61, 3.00, 0.43),
               "RL w/o ACI": (71.07, 28.93, 0.00, 14.87, 21.35, 20.17, 0.36),
               "ORCA": (49.44, 46.72, 3.84, 22.98, 19.37, 20.46, 0.39),
               "SF": (2.56, 97.44, 0.00, 9.41, 9.91, 23.59, 0.35)},
}  # fmt: skip
PAPER_COLUMNS = ("SR", "CR", "TR", "NT", "PL", "ITR", "SD")


def batched_records(
    module_dir: Path,
    env_id: str,
    episodes: int,
    num_envs: int = 50,
    seed: int = 0,
    env_config: dict | None = None,
) -> list:
    """Greedy episodes of an RLModule on the batched core (``num_envs`` envs, one module forward per step).

    Same metrics as the harness (:class:`crowdgrid.envs.metrics.EpisodeRecord` → ``summarize``): outcome,
    NT, PL and, from the core's ``metrics=True`` ITR probe (min_{h,k} ‖p_r − p^GT_{h,k}‖ on every non-final
    step), ITR and SD. Sub-env i is seeded with ``seed + i`` and runs ``episodes / num_envs`` consecutive
    episodes (auto-reset draws from its own generator), so the episode set is fixed but differs from the
    harness's seed schedule. IGP density/unsafe are not computed (NaN / collision only).
    """
    import numpy as np
    import torch
    from gymnasium.utils import seeding
    from ray.rllib.core.columns import Columns
    from ray.rllib.core.rl_module.rl_module import RLModule

    from crowdgrid.envs import sim
    from crowdgrid.envs.env import make_config
    from crowdgrid.envs.metrics import EpisodeRecord
    from crowdgrid.envs.observation import flat_observation, unflatten_obs
    from crowdgrid.envs.registry import get_spec

    if episodes % num_envs:
        raise ValueError(f"episodes ({episodes}) must be a multiple of num_envs ({num_envs})")
    module = RLModule.from_checkpoint(str(Path(module_dir).resolve()))
    module.eval()
    cfg = make_config(None, **{**get_spec(env_id).kwargs, **dict(env_config or {}), "metrics": True})
    state = sim.make_state(cfg, num_envs)
    rngs = [seeding.np_random(seed + i)[0] for i in range(num_envs)]
    urng = np.random.default_rng([seed, 2])
    sim.reset(state, rngs, uncertainty_rng=urng)
    h = torch.zeros(num_envs, module.gru_hidden)
    quota = episodes // num_envs
    count = np.zeros(num_envs, int)
    intr: list[list[float]] = [[] for _ in range(num_envs)]
    reset_next = np.zeros(num_envs, bool)
    records = []
    while count.min() < quota:
        obs = unflatten_obs(flat_observation(state), cfg)
        with torch.no_grad():
            out = module.forward_inference(
                {
                    Columns.OBS: {k: torch.as_tensor(v[:, None]) for k, v in obs.items()},
                    Columns.STATE_IN: {"h": h},
                }
            )
        actions = out[Columns.ACTION_DIST_INPUTS][:, 0, :2].double().numpy()  # deterministic: the mean
        h = out[Columns.STATE_OUT]["h"]
        res = sim.step(state, actions, rngs, reset_envs=reset_next, uncertainty_rng=urng)
        h[torch.as_tensor(reset_next)] = 0.0  # reset envs now show their first observation
        done = res.terminated | res.truncated
        fmd = res.future_min_distance
        for i in range(num_envs):
            if reset_next[i]:
                intr[i] = []
                continue
            if not done[i]:
                if fmd is not None and fmd[i] < 0.6:
                    intr[i].append(float(fmd[i]))
                continue
            if count[i] < quota:
                outcome = sim.EVENTS[res.event[i]]
                records.append(
                    EpisodeRecord(
                        outcome=outcome if outcome in ("success", "collision") else "timeout",
                        steps=int(state.step_count[i]),
                        dt=cfg.dt,
                        time_limit=cfg.max_steps * cfg.dt,
                        path_length=float(state.path_length[i]),
                        intrusion_steps=len(intr[i]),
                        intrusion_distances=tuple(intr[i]),
                        itr_available=fmd is not None,
                        density=math.nan,
                        unsafe=outcome == "collision",
                        seed=seed + i,
                        episode_return=float(state.episode_return[i]),
                        episode_cost=float(state.episode_cost[i]),
                    )
                )
                count[i] += 1
        reset_next = done.copy()
    return records


def _moving_mean(ys: list[float], window: int) -> list[float]:
    """Trailing mean over the last ``window`` finite values (NaN until the first one)."""
    out, buf = [], []
    for y in ys:
        if math.isfinite(y):
            buf.append(y)
            if len(buf) > window:
                buf.pop(0)
        out.append(sum(buf) / len(buf) if buf else math.nan)
    return out


def plot_curves(run_root: Path, path: Path, window: int = 50) -> Path | None:
    """2×2 learning curves (return, success, cost, λ vs env steps) of every ``<run_root>/*/metrics.csv``,
    each a trailing mean over ``window`` training iterations."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = sorted(p for p in run_root.glob("*/metrics.csv"))
    if not runs:
        return None
    fig, axes = plt.subplots(2, 2, figsize=(10, 7), sharex=True)
    panels = (("return_mean", "episode return"), ("success", "success rate"), ("cost", "episode cost"),
              ("lambda", "Lagrange multiplier λ"))  # fmt: skip
    for csv_path in runs:
        rows = list(csv.DictReader(csv_path.open()))
        steps = [float(r["timesteps"]) for r in rows]
        for ax, (key, title) in zip(axes.flat, panels):
            ys = [float(r[key]) if r[key] not in ("", "nan") else math.nan for r in rows]
            if any(math.isfinite(y) for y in ys):
                ax.plot(steps, _moving_mean(ys, window), label=csv_path.parent.name)
            ax.set_title(title)
    axes[1, 0].axhline(0.4, color="k", ls="--", lw=0.8, label="cost limit 0.4")
    for ax in axes[1]:
        ax.set_xlabel("env steps")
    for ax in axes.flat:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(
        f"crowdgrid/CrowdNav-v0 training curves (RLlib running means per iteration, "
        f"then a {window}-iteration trailing mean)"
    )
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--policies",
        nargs="+",
        default=["pretrained:ours-cv", "pretrained:rl_aci-cv", "pretrained:rl_no_aci-cv"],
    )
    parser.add_argument("--envs", nargs="+", default=list(ENVS))
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--curves", default=None, help="directory of training runs (*/metrics.csv)")
    parser.add_argument("--output", default="runs/crowd/eval")
    parser.add_argument(
        "--batched", type=int, default=0, metavar="B",
        help="evaluate module checkpoints on the batched core with B envs (baselines still use the harness)",
    )  # fmt: skip
    args = parser.parse_args()

    from crowdgrid.envs.stats import format_table
    from crowdgrid.policies.evaluate import evaluate_policy, load_policy, write_results

    out = Path(args.output)
    if args.curves:
        png = plot_curves(Path(args.curves), out / "learning_curves.png")
        print(f"learning curves: {png}")
    results, rows = [], []
    for env_id in args.envs:
        for spec in args.policies:
            t0 = time.perf_counter()
            if args.batched and (spec.startswith("pretrained:") or Path(spec).exists()):
                from crowdgrid.envs.metrics import summarize
                from crowdgrid.policies.evaluate import find_module_dir
                from crowdgrid.policies.pretrained import info, is_pretrained, resolve

                mdir = resolve(spec) if is_pretrained(spec) else find_module_dir(spec)
                env_config = info(spec).get("env_config", {}) if is_pretrained(spec) else {}
                recs = batched_records(mdir, env_id, args.episodes, args.batched, args.seeds[0], env_config)
                summary, name, mode = summarize(recs), spec, f"batched B={args.batched}"
            else:
                name, policy = load_policy(spec, env_id)
                res = evaluate_policy(env_id, policy, args.seeds, args.episodes, name=name)
                results.append(res)
                summary, mode = res.summary, "harness"
            keep = ("SR", "CR", "TR", "NT", "PL", "ITR", "SD", "return", "cost")
            metrics = {k: summary[k] for k in keep if k in summary}
            label = ENVS.get(env_id, env_id)
            rows.append(
                {"setting": label, "policy": name, "eval": mode, "episodes": summary["SR"].n, **metrics}
            )
            print(
                f"{env_id:30s} {name:26s} SR {summary['SR']} ({time.perf_counter() - t0:.0f} s)", flush=True
            )
            out.mkdir(parents=True, exist_ok=True)
            (out / "evaluation.md").write_text(format_table(rows, "markdown"))  # partial results survive
            (out / "evaluation.csv").write_text(format_table(rows, "csv"))
    if results:
        write_results(results, out, stem="harness")
    print((out / "evaluation.md").read_text())
    paper_rows = [
        {"setting": setting, "method": method, **dict(zip(PAPER_COLUMNS, values))}
        for setting, methods in PAPER.items()
        for method, values in methods.items()
    ]
    paper = format_table(paper_rows, fmt="markdown")
    (out / "paper_rows.md").write_text(paper)
    print("Seed paper (Tables I-II, 1250 episodes):")
    print(paper)


if __name__ == "__main__":
    main()
