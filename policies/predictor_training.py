"""Training of the learned trajectory predictor (:mod:`crowdgrid.envs.learned_predictor`): data, torch, CLI.

Data (:func:`generate_windows`): ORCA rollouts of crowdgrid's own simulator (:mod:`crowdgrid.envs.sim`) with
the env's human settings and the robot invisible; windows of 5 + 5 steps that never cross a respawn or an env
reset, split 80/10/10 by episode. Training: L2 displacement loss (mean Euclidean error), Adam 1e-3,
batch 64 (torch, the ``rllib`` extra). The numpy inference that the env runs stays in
:mod:`crowdgrid.envs.learned_predictor`, which imports no torch.

Command: ``crowdgrid train-predictor`` (= :func:`main`, also
``python -m crowdgrid.policies.predictor_training``) trains, reports ADE/FDE against CV on held-out
in-distribution, social-force and rushing rollouts, and writes the weights.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from crowdgrid.envs import sim
from crowdgrid.envs.config import CrowdConfig
from crowdgrid.envs.learned_predictor import (
    DEFAULT_WEIGHTS,
    HEADS,
    HIDDEN,
    OBS,
    build_inputs,
    forward_numpy,
    pad_history,
)
from crowdgrid.envs.stats import format_table

__all__ = [
    "ade_fde",
    "evaluate",
    "generate_windows",
    "main",
    "make_model",
    "mask_augment",
    "split_by_episode",
    "train",
]

_TORCH_HINT = 'training the learned predictor needs torch: pip install "crowdgrid[rllib]"'


# ----------------------------------------------------------------------------------------------------------
# data
def generate_windows(
    scenario: str = "default",
    num_windows: int = 250_000,
    *,
    seed: int = 0,
    num_envs: int = 32,
    max_neighbors: int | None = None,
) -> dict[str, np.ndarray]:
    """Roll out the crowd simulator (robot invisible and still) and cut 5 + 5-step windows.

    Windows never cross a respawn or an env reset. Returns float32 arrays ``ego`` (W, 15), ``nb`` (W, N, 4),
    ``nmask`` (W, N), ``cv`` (W, 5, 2), ``future`` (W, 5, 2) (offsets from the current position [m]) and the
    int64 ``episode`` id of each window (for splitting by episode).
    """
    cfg = CrowdConfig.preset(scenario, predictor="none", uncertainty="none", robot_visible=False)
    state = sim.make_state(cfg, num_envs)
    rngs = [np.random.default_rng([seed, b]) for b in range(num_envs)]
    sim.reset(state, rngs)
    B, N = num_envs, cfg.num_humans
    life = np.zeros((B, N), np.int64)
    episode = np.arange(B, dtype=np.int64)
    next_episode = B
    pos_log, life_log, ep_log = [state.human_position.copy()], [life.copy()], [episode.copy()]
    chunks: list[dict[str, np.ndarray]] = []
    total = 0
    span = 2 * OBS  # t-4 .. t+5
    t = 0
    while total < num_windows:
        done = state.done.copy()
        res = sim.step(state, np.zeros((B, 2)), rngs, reset_envs=done)
        if done.any():
            life[done] += 1
            episode[done] = next_episode + np.arange(int(done.sum()))
            next_episode += int(done.sum())
        life += res.respawned
        pos_log.append(state.human_position.copy())
        life_log.append(life.copy())
        ep_log.append(episode.copy())
        t += 1
        if len(pos_log) >= span:
            pos = np.stack(pos_log[-span:])  # (10, B, N, 2)
            lf = np.stack(life_log[-span:])
            valid = (lf[0] == lf[-1]) & (lf[0] >= 0)  # (B, N): one life over the window
            # same episode id over the window is implied by the life counter (it increments on reset)
            if valid.any():
                hist = np.moveaxis(pos[:OBS], 0, 2)  # (B, N, 5, 2)
                fut = np.moveaxis(pos[OBS:], 0, 2)
                ego, nb, nmask, cv = build_inputs(hist, np.ones((B, N, OBS), bool), cfg.dt)
                cur = hist[..., -1, :]
                b_idx, h_idx = np.nonzero(valid)
                chunks.append(
                    {
                        "ego": ego[b_idx, h_idx].astype(np.float32),
                        "nb": nb[b_idx, h_idx].astype(np.float32),
                        "nmask": nmask[b_idx, h_idx],
                        "cv": cv[b_idx, h_idx].astype(np.float32),
                        "future": (fut - cur[..., None, :])[b_idx, h_idx].astype(np.float32),
                        "episode": ep_log[-span][b_idx],
                    }
                )
                total += b_idx.size
            pos_log.pop(0)
            life_log.pop(0)
            ep_log.pop(0)
    data = {k: np.concatenate([c[k] for c in chunks])[:num_windows] for k in chunks[0]}
    if max_neighbors is not None:
        data["nb"] = data["nb"][:, :max_neighbors]
        data["nmask"] = data["nmask"][:, :max_neighbors]
    return data


def split_by_episode(episode: np.ndarray, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Boolean train/val/test masks, 80/10/10 over episode ids."""
    ids = np.unique(episode)
    rng = np.random.default_rng(seed)
    u = dict(zip(ids.tolist(), rng.random(ids.size).tolist()))
    r = np.array([u[e] for e in episode.tolist()])
    return r < 0.8, (r >= 0.8) & (r < 0.9), r >= 0.9


def ade_fde(pred: np.ndarray, future: np.ndarray) -> tuple[float, float]:
    """Average and final (k = 5) displacement errors [m] of (W, 5, 2) predictions."""
    err = np.sqrt(np.sum((pred - future) ** 2, axis=-1))
    return float(err.mean()), float(err[:, -1].mean())


def mask_augment(
    ego: np.ndarray, cv: np.ndarray, rng: np.random.Generator, prob: float = 0.2
) -> tuple[np.ndarray, np.ndarray]:
    """Hide the first 1..4 observations of a fraction ``prob`` of windows (as after a respawn), padding them
    with the earliest remaining observation; returns new (ego, cv) arrays (CV velocity 0 if t−1 is hidden)."""
    ego = ego.copy()
    W = ego.shape[0]
    hide = rng.integers(1, OBS, size=W) * (rng.random(W) < prob)
    rel = ego[:, : 2 * OBS].reshape(W, OBS, 2)
    mask = np.arange(OBS)[None, :] >= hide[:, None]
    rel = pad_history(rel, mask)
    ego[:, : 2 * OBS] = rel.reshape(W, -1)
    ego[:, 2 * OBS :] = mask
    step = np.where(mask[:, -2:-1], -rel[:, -2], 0.0)  # p(t) − p(t−1), the current offset being 0
    cv = (np.arange(1, OBS + 1, dtype=cv.dtype)[:, None] * step[:, None, :]).astype(cv.dtype)
    return ego, cv


# ----------------------------------------------------------------------------------------------------------
# torch model and training
def _torch():
    try:
        import torch
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(_TORCH_HINT) from exc
    return torch


def make_model():
    """The torch module; parameter names match :func:`forward_numpy`."""
    torch = _torch()
    nn = torch.nn

    class TrajectoryNet(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.ego = nn.Sequential(
                nn.Linear(3 * OBS, HIDDEN), nn.ReLU(), nn.Linear(HIDDEN, HIDDEN), nn.ReLU()
            )
            self.nb = nn.Sequential(nn.Linear(4, HIDDEN), nn.ReLU(), nn.Linear(HIDDEN, HIDDEN), nn.ReLU())
            self.q = nn.Linear(HIDDEN, HIDDEN)
            self.k = nn.Linear(HIDDEN, HIDDEN)
            self.v = nn.Linear(HIDDEN, HIDDEN)
            self.o = nn.Linear(HIDDEN, HIDDEN)
            self.dec = nn.Sequential(
                nn.Linear(2 * HIDDEN, HIDDEN), nn.ReLU(), nn.Linear(HIDDEN, HIDDEN), nn.ReLU(),
                nn.Linear(HIDDEN, 2 * OBS),
            )  # fmt: skip
            nn.init.zeros_(self.dec[4].weight)
            nn.init.zeros_(self.dec[4].bias)

        def forward(self, ego, nb, nmask, cv):
            e = self.ego(ego)
            n = self.nb(nb)
            d = HIDDEN // HEADS
            q = self.q(e).view(*e.shape[:-1], HEADS, d)
            k = self.k(n).view(*n.shape[:-1], HEADS, d)
            v = self.v(n).view(*n.shape[:-1], HEADS, d)
            scores = torch.einsum("bhd,bmhd->bhm", q, k) / math.sqrt(d)
            m = nmask[:, None, :]
            scores = scores.masked_fill(~m, -1e9)
            w = torch.softmax(scores, dim=-1) * m
            w = w / w.sum(-1, keepdim=True).clamp_min(1e-30) * (w.sum(-1, keepdim=True) > 0)
            att = self.o(torch.einsum("bhm,bmhd->bhd", w, v).reshape(e.shape))
            out = self.dec(torch.cat([e, att], dim=-1))
            return cv + out.view(-1, OBS, 2)

    return TrajectoryNet()


def train(
    data: dict[str, np.ndarray],
    *,
    epochs: int = 6,
    batch_size: int = 64,
    lr: float = 1e-3,
    seed: int = 0,
    time_limit: float | None = None,
    log=print,
) -> tuple[dict[str, np.ndarray], dict[str, float]]:
    """Train on the 80 % split (L2 displacement loss, Adam); returns (numpy params, metrics on val/test)."""
    torch = _torch()
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    tr, va, te = split_by_episode(data["episode"], seed)
    model = make_model()
    opt = torch.optim.Adam(model.parameters(), lr=lr)

    def tensors(sel, ego=None, cv=None):
        return (
            torch.as_tensor(data["ego"][sel] if ego is None else ego, dtype=torch.float32),
            torch.as_tensor(data["nb"][sel], dtype=torch.float32),
            torch.as_tensor(data["nmask"][sel], dtype=torch.bool),
            torch.as_tensor(data["cv"][sel] if cv is None else cv, dtype=torch.float32),
            torch.as_tensor(data["future"][sel], dtype=torch.float32),
        )

    train_idx = np.flatnonzero(tr)
    val = tensors(va)
    start = time.time()
    best, best_state = math.inf, None
    for epoch in range(epochs):
        ego_aug, cv_aug = mask_augment(data["ego"][train_idx], data["cv"][train_idx], rng)
        t_ego, t_nb, t_m, t_cv, t_fut = tensors(train_idx, ego_aug, cv_aug)
        perm = torch.as_tensor(rng.permutation(train_idx.size))
        model.train()
        total = 0.0
        for i in range(0, perm.numel(), batch_size):
            j = perm[i : i + batch_size]
            pred = model(t_ego[j], t_nb[j], t_m[j], t_cv[j])
            # L2 displacement loss: mean Euclidean error (= ADE; robust to the heavy tail of goal changes)
            loss = torch.sqrt(((pred - t_fut[j]) ** 2).sum(-1) + 1e-8).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * j.numel()
        model.eval()
        with torch.no_grad():
            vpred = model(*val[:4])
            vade = float(torch.sqrt(((vpred - val[4]) ** 2).sum(-1)).mean())
        if vade < best:
            best, best_state = vade, {k: v.clone() for k, v in model.state_dict().items()}
        log(f"epoch {epoch + 1}: train ADE {total / perm.numel():.4f} m  val ADE {vade:.4f} m")
        if time_limit is not None and time.time() - start > time_limit:
            log(f"time limit {time_limit:.0f} s reached")
            break
    params = {k: v.detach().numpy().astype(np.float32) for k, v in best_state.items()}
    return params, {
        "val_ade": best,
        "n_train": int(tr.sum()),
        "n_val": int(va.sum()),
        "n_test": int(te.sum()),
    }


def evaluate(
    params: dict[str, np.ndarray], data: dict[str, np.ndarray], sel: np.ndarray | None = None
) -> dict:
    """ADE/FDE [m] of the numpy model and of CV on the selected windows."""
    sel = np.ones(data["ego"].shape[0], bool) if sel is None else sel
    p64 = {k: v.astype(np.float64) for k, v in params.items()}
    pred = forward_numpy(p64, data["ego"][sel].astype(np.float64), data["nb"][sel].astype(np.float64),
                         data["nmask"][sel], data["cv"][sel].astype(np.float64))  # fmt: skip
    fut = data["future"][sel].astype(np.float64)
    ade, fde = ade_fde(pred, fut)
    cv_ade, cv_fde = ade_fde(data["cv"][sel].astype(np.float64), fut)
    return {"windows": int(sel.sum()), "ade": ade, "fde": fde, "cv_ade": cv_ade, "cv_fde": cv_fde}


def main(argv: list[str] | None = None) -> int:
    """``crowdgrid train-predictor``: generate ORCA windows, train, report ADE/FDE vs CV, save weights."""
    ap = argparse.ArgumentParser(prog="crowdgrid train-predictor", description=__doc__.split("\n\n")[0])
    ap.add_argument("--windows", type=int, default=250_000, help="in-distribution windows (split 80/10/10)")
    ap.add_argument("--ood-windows", type=int, default=30_000, help="social-force / rushing windows for OOD")
    ap.add_argument("--epochs", type=int, default=6)
    ap.add_argument("--batch-size", type=int, default=64)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--time-limit", type=float, default=480.0, help="stop training after this many seconds")
    ap.add_argument("--output", type=Path, default=DEFAULT_WEIGHTS, help="weights file (.npz)")
    args = ap.parse_args(argv)
    if args.windows < 1000:
        raise ValueError(f"--windows must be >= 1000, got {args.windows}")
    torch = _torch()
    torch.set_num_threads(1)
    t0 = time.time()
    data = generate_windows("default", args.windows, seed=args.seed)
    print(f"generated {data['ego'].shape[0]} windows in {time.time() - t0:.1f} s")
    t1 = time.time()
    params, info = train(data, epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, seed=args.seed,
                         time_limit=args.time_limit)  # fmt: skip
    print(f"trained in {time.time() - t1:.1f} s; {sum(v.size for v in params.values())} parameters")
    _, _, te = split_by_episode(data["episode"], args.seed)
    rows = [{"rollouts": "default (held-out test)", **evaluate(params, data, te)}]
    for scenario in ("social_force", "rushing"):
        ood = generate_windows(scenario, args.ood_windows, seed=args.seed + 1000)
        rows.append({"rollouts": scenario, **evaluate(params, ood)})
    table = [
        {k: (f"{v:.4f}" if isinstance(v, float) else v) for k, v in r.items()} for r in rows
    ]  # fmt: skip
    print(format_table(table))
    args.output.parent.mkdir(parents=True, exist_ok=True)
    meta = json.dumps({"metrics": rows, "train": info, "args": {k: str(v) for k, v in vars(args).items()}})
    np.savez_compressed(args.output, **params, meta=np.frombuffer(meta.encode(), dtype=np.uint8))
    print(f"wrote {args.output} ({args.output.stat().st_size / 1024:.0f} kB)")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
