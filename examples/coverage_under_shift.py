"""Coverage over time under a distribution shift: online conformal (ACI / DtACI) vs a fixed split-conformal
radius calibrated offline. Writes a PNG with two panels.

(a) Synthetic residuals |N(0, 1)| whose scale triples every ``period`` steps: rolling coverage of level-space
    ACI (γ = 0.005), DtACI and a split-conformal threshold calibrated on the first ``period`` steps.
(b) The crowd env (CV predictor, score-space DtACI, the defaults): ``steps`` steps of in-distribution episodes
    (``scenario="default"``), then ``steps`` steps of ``scenario="rushing"`` episodes. Per step, the coverage
    of the k-step prediction by the published DtACI radius and by a fixed radius per k calibrated by split
    conformal on the in-distribution part.

Usage: ``python examples/coverage_under_shift.py [--steps 300] [--num-envs 16] [--out runs/coverage.png]``
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from crowdgrid.envs import sim
from crowdgrid.envs.config import CrowdConfig
from crowdgrid.envs.conformal import ACI, DtACI, SplitConformal


@dataclass
class Args:
    steps: int = 300
    """Env steps per phase (in distribution, then rushing)."""
    num_envs: int = 16
    """Batched crowd envs."""
    ks: str = "1,5"
    """Prediction steps k shown in panel (b), comma-separated (1..5)."""
    stream_length: int = 12_000
    """Length of the synthetic stream of panel (a)."""
    period: int = 2000
    """Scale switch period of the synthetic stream."""
    window: int = 400
    """Rolling-mean window of panel (a) [steps]."""
    seed: int = 0
    out: Path = Path("runs/coverage_under_shift.png")


def parse() -> Args:
    a = Args()
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    for name, val in vars(a).items():
        ap.add_argument(f"--{name.replace('_', '-')}", type=type(val), default=val)
    return Args(**vars(ap.parse_args()))


def rolling(x: np.ndarray, w: int) -> np.ndarray:
    c = np.cumsum(np.insert(x.astype(float), 0, 0.0))
    w = max(1, min(w, x.size))
    return (c[w:] - c[:-w]) / w


def crowd_phase(scenario: str, args: Args, seed: int):
    """Per-step DtACI coverage counts (T, K), valid counts (T, K) and the valid scores per step and k."""
    cfg = CrowdConfig.preset(scenario)
    state = sim.make_state(cfg, args.num_envs)
    rngs = [np.random.default_rng([seed, b]) for b in range(args.num_envs)]
    sim.reset(state, rngs)
    u = state.uncertainty
    hits, counts, scores = [], [], []
    for _ in range(args.steps):
        d = state.robot_goal - state.robot_position
        action = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
        sim.step(state, action, rngs, reset_envs=state.done.copy())
        v = u.score_valid
        hits.append((u.covered & v).sum(axis=(0, 1)))
        counts.append(v.sum(axis=(0, 1)))
        scores.append([u.scores[..., k][v[..., k]] for k in range(v.shape[-1])])
    return np.array(hits), np.array(counts), scores


def main() -> None:
    args = parse()
    rng = np.random.default_rng(args.seed)
    # (a) synthetic stream
    T = args.stream_length
    scale = np.where((np.arange(T) // args.period) % 2 == 0, 1.0, 3.0)
    stream = np.abs(rng.normal(size=T)) * scale
    aci_err, _ = ACI(alpha=0.1, gamma=0.005).run(stream)
    dt_err, _ = DtACI(alpha=0.1, mode="mean").run(stream, rng)
    split = SplitConformal().fit(stream[: args.period], 0.1)
    split_err = ~split.covers(stream)
    # (b) crowd env, in distribution then rushing
    h_in, n_in, s_in = crowd_phase("default", args, args.seed)
    h_sh, n_sh, s_sh = crowd_phase("rushing", args, args.seed + 1)
    K = h_in.shape[1]
    radius = np.array(
        [SplitConformal().fit(np.concatenate([s[k] for s in s_in]), 0.1).threshold for k in range(K)]
    )
    hits = np.concatenate([h_in, h_sh])
    counts = np.concatenate([n_in, n_sh])
    split_hits = np.array([[int((s[k] <= radius[k]).sum()) for k in range(K)] for s in s_in + s_sh])
    ks = [int(k) for k in args.ks.split(",")]
    print(
        f"synthetic: miscoverage ACI {aci_err.mean():.4f}, DtACI {dt_err.mean():.4f}, "
        f"split {split_err.mean():.4f}"
    )
    for name, sl in (("default", slice(0, args.steps)), ("rushing", slice(args.steps, None))):
        n = counts[sl].sum(axis=0)
        for k in range(K):
            print(f"crowd {name}: k={k + 1} coverage DtACI {hits[sl, k].sum() / n[k]:.4f}, fixed radius "
                  f"{radius[k]:.3f} m {split_hits[sl, k].sum() / n[k]:.4f} over {n[k]} samples")  # fmt: skip

    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:  # pragma: no cover
        raise ImportError('the plot needs matplotlib: pip install "crowdgrid[viz]"') from exc
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4))
    w = args.window
    t = np.arange(w, T + 1)
    ax1.plot(t, 1 - rolling(aci_err, w), label="ACI (γ=0.005)")
    ax1.plot(t, 1 - rolling(dt_err, w), label="DtACI (mean)")
    ax1.plot(t, 1 - rolling(split_err, w), label="split conformal (first period)")
    ax1.axhline(0.9, color="k", lw=0.8, ls="--")
    ax1.set(xlabel="t", ylabel=f"rolling coverage ({w} steps)", title="(a) |N(0,1)| × {1, 3} every "
            f"{args.period} steps", ylim=(0.5, 1.02))  # fmt: skip
    ax1.legend(loc="lower left")
    cw = max(5, args.steps // 15)
    tt = np.arange(cw, hits.shape[0] + 1)
    for i, k in enumerate(ks):
        den = np.maximum(rolling(counts[:, k - 1], cw), 1e-9)
        color = f"C{i}"
        ax2.plot(tt, rolling(hits[:, k - 1], cw) / den, color=color, label=f"k={k}: DtACI radius (online)")
        ax2.plot(tt, rolling(split_hits[:, k - 1], cw) / den, color=color, ls=":",
                 label=f"k={k}: fixed {radius[k - 1]:.2f} m (split, in-dist.)")  # fmt: skip
    ax2.axvline(args.steps, color="grey", lw=1)
    ax2.axhline(0.9, color="k", lw=0.8, ls="--")
    ax2.set(xlabel="env step (default | rushing)", ylabel=f"coverage ({cw}-step mean)",
            title=f"(b) crowd env, CV predictor, {args.num_envs} envs", ylim=(0.5, 1.02))  # fmt: skip
    ax2.legend(loc="lower left")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
