"""A small learned trajectory predictor, numpy at run time.

The seed (Yao et al., CoRL 2025) uses a Gumbel Social Transformer (Liu et al., ICRA 2023: 5 observed → 5
predicted steps). We train our own small model (≈ 35 k parameters, within a 100 k budget):

* ego encoder: MLP over the last 5 positions relative to the current one (unobserved entries padded with
  the earliest observation) plus the 5-entry observation mask → 64;
* one 4-head attention layer from the ego embedding over the neighbours observed now within 5 m, each
  described by its relative position and relative velocity (MLP → 64);
* MLP decoder → 5 future offsets at Δt = 0.25 s, added to the constant-velocity offsets (a residual over CV,
  so training starts from the CV baseline).

The trained weights ship as ``envs/data/learned_predictor.npz`` (≈ 150 kB) and are evaluated by a
pure-numpy forward pass (:class:`LearnedPredictor`), loaded lazily on first use and batched over all humans
of all envs, so the env needs no torch at run time. Data generation, torch training and the
``crowdgrid train-predictor`` command live in :mod:`crowdgrid.policies.predictor_training`.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from numba import njit

__all__ = [
    "DEFAULT_WEIGHTS",
    "NEIGHBOR_RADIUS",
    "LearnedPredictor",
    "build_inputs",
    "forward_numpy",
    "forward_sparse",
    "pad_history",
]

DEFAULT_WEIGHTS = Path(__file__).with_name("data") / "learned_predictor.npz"
NEIGHBOR_RADIUS = 5.0
"""Neighbours within this centre distance [m] (observed at t) enter the attention layer."""
HIDDEN = 64
HEADS = 4
OBS = 5


# ----------------------------------------------------------------------------------------------------------
# inputs (shared by data generation, training and inference)
def pad_history(hist: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Fill unobserved entries of (..., 5, 2) histories: before the first observation with the earliest
    observation, after it with the last earlier one (forward fill). Rows without observations: unchanged."""
    L = hist.shape[-2]
    idx = np.where(mask, np.arange(L), -1)
    idx = np.maximum.accumulate(idx, axis=-1)
    first = np.argmax(mask, axis=-1)[..., None]
    idx = np.where(idx < 0, first, idx)
    return np.take_along_axis(hist, idx[..., None], axis=-2)


def build_inputs(
    history: np.ndarray, history_mask: np.ndarray, dt: float = 0.25
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Model inputs for every human of every scene.

    Args:
        history: (B, N, 5, 2) [m] world positions t−4..t. history_mask: (B, N, 5) bool.

    Returns:
        ego (B, N, 15): relative history (10, [m]) and mask (5); neighbours (B, N, N, 4): relative position
        [m] and relative velocity [m/s] of every other human; neighbour_mask (B, N, N) bool (observed at t,
        within 5 m, not self); cv (B, N, 5, 2) constant-velocity offsets [m].
    """
    mask = history_mask.astype(bool)
    hist = pad_history(np.asarray(history, dtype=np.float64), mask)
    current = hist[..., -1, :]
    rel = hist - current[..., None, :]
    seen2 = mask[..., -1] & mask[..., -2]
    step = np.where(seen2[..., None], current - hist[..., -2, :], 0.0)  # (B, N, 2) = v·dt
    cv = np.arange(1, OBS + 1, dtype=np.float64)[:, None] * step[..., None, :]
    ego = np.concatenate([rel.reshape(*rel.shape[:-2], -1), mask.astype(np.float64)], axis=-1)
    vel = step / dt
    rel_pos = current[..., None, :, :] - current[..., :, None, :]  # [b, i, j] = p_j − p_i
    rel_vel = vel[..., None, :, :] - vel[..., :, None, :]
    neighbours = np.concatenate([rel_pos, rel_vel], axis=-1)
    N = hist.shape[-3]
    dist2 = np.sum(rel_pos**2, axis=-1)
    nmask = mask[..., None, :, -1] & (dist2 < NEIGHBOR_RADIUS**2) & ~np.eye(N, dtype=bool)
    return ego, neighbours, nmask, cv


# ----------------------------------------------------------------------------------------------------------
# numpy forward pass (run time)
def _relu(x: np.ndarray) -> np.ndarray:
    return np.maximum(x, 0.0)


def forward_numpy(
    params: dict[str, np.ndarray], ego: np.ndarray, neighbours: np.ndarray, nmask: np.ndarray, cv: np.ndarray
) -> np.ndarray:
    """Predicted offsets (..., 5, 2) [m] relative to the current position; same maths as the torch model."""
    p = params
    e = _relu(_relu(ego @ p["ego.0.weight"].T + p["ego.0.bias"]) @ p["ego.2.weight"].T + p["ego.2.bias"])
    n = _relu(neighbours @ p["nb.0.weight"].T + p["nb.0.bias"])
    n = _relu(n @ p["nb.2.weight"].T + p["nb.2.bias"])
    q = e @ p["q.weight"].T + p["q.bias"]  # (..., H)
    k = n @ p["k.weight"].T + p["k.bias"]  # (..., M, H)
    v = n @ p["v.weight"].T + p["v.bias"]
    d = HIDDEN // HEADS
    qh = q.reshape(*q.shape[:-1], HEADS, d)
    kh = k.reshape(*k.shape[:-1], HEADS, d)
    vh = v.reshape(*v.shape[:-1], HEADS, d)
    scores = np.einsum("...hd,...mhd->...hm", qh, kh) / math.sqrt(d)
    m = nmask[..., None, :]
    scores = np.where(m, scores, -1e9)
    scores = scores - scores.max(axis=-1, keepdims=True)
    w = np.exp(scores) * m
    denom = w.sum(axis=-1, keepdims=True)
    w = w / np.where(denom > 0, denom, 1.0)
    att = np.einsum("...hm,...mhd->...hd", w, vh).reshape(*q.shape)
    att = att @ p["o.weight"].T + p["o.bias"]
    h = np.concatenate([e, att], axis=-1)
    h = _relu(h @ p["dec.0.weight"].T + p["dec.0.bias"])
    h = _relu(h @ p["dec.2.weight"].T + p["dec.2.bias"])
    out = h @ p["dec.4.weight"].T + p["dec.4.bias"]
    return cv + out.reshape(*out.shape[:-1], OBS, 2)


@njit(cache=True)
def _linear(x, weight_t, bias, relu):  # pragma: no cover - compiled
    """x (n, i) @ weight_t (i, o) + bias, optionally ReLU'd; plain loops (no BLAS threads: OpenBLAS threading
    on these small matrices is 10× slower on a loaded machine).

    Each output is summed over i in order and the vectorised loop runs over the independent outputs, with
    no fast-math reassociation: the result is the same on every x86-64 CPU (with ``fastmath`` the reduction's
    vector width, hence its rounding, followed the CPU's SIMD width)."""
    n, d_in = x.shape
    d_out = weight_t.shape[1]
    out = np.empty((n, d_out), dtype=x.dtype)
    for r in range(n):
        for o in range(d_out):
            out[r, o] = bias[o]
        for i in range(d_in):
            xi = x[r, i]
            for o in range(d_out):
                out[r, o] += xi * weight_t[i, o]
        if relu:
            for o in range(d_out):
                if not out[r, o] > 0:
                    out[r, o] = 0.0
    return out


def _lin(x: np.ndarray, p: dict[str, np.ndarray], name: str, relu: bool) -> np.ndarray:
    wt = p.get(name + ".weight_t")
    if wt is None:  # params not prepared by LearnedPredictor.params32 (e.g. a test's own dict)
        wt = np.ascontiguousarray(p[name + ".weight"].T)
    return _linear(np.ascontiguousarray(x), wt, p[name + ".bias"], relu)


def forward_sparse(
    params: dict[str, np.ndarray], ego: np.ndarray, neighbours: np.ndarray, nmask: np.ndarray, cv: np.ndarray
) -> np.ndarray:
    """:func:`forward_numpy` evaluating the neighbour MLP only on the unmasked pairs (float32 inside).

    Inputs as :func:`forward_numpy` with a (..., N, N) pair layout; returns float64 offsets (..., 5, 2).
    """
    p = params
    dtype = p["q.weight"].dtype
    lead = ego.shape[:-1]
    e = ego.reshape(-1, ego.shape[-1]).astype(dtype)
    e = _lin(_lin(e, p, "ego.0", True), p, "ego.2", True)
    Q, M = e.shape[0], nmask.shape[-1]
    m = nmask.reshape(Q, M)
    qi, mi = np.nonzero(m)
    pairs = neighbours.reshape(Q, M, -1)[qi, mi].astype(dtype)
    n = _lin(_lin(pairs, p, "nb.0", True), p, "nb.2", True)
    d = HIDDEN // HEADS
    q = _lin(e, p, "q", False).reshape(Q, HEADS, d)
    k = _lin(n, p, "k", False).reshape(-1, HEADS, d)
    v = _lin(n, p, "v", False).reshape(-1, HEADS, d)
    scores = np.full((Q, HEADS, M), -np.inf, dtype=dtype)
    scores[qi, :, mi] = np.einsum("phd,phd->ph", q[qi], k) / np.float32(math.sqrt(d))
    top = scores.max(axis=-1, keepdims=True)
    w = np.exp(scores - np.where(np.isfinite(top), top, 0.0))  # exp(-inf) = 0 for masked pairs
    denom = w.sum(axis=-1, keepdims=True)
    w = w / np.where(denom > 0, denom, 1.0)
    vd = np.zeros((Q, M, HEADS, d), dtype=dtype)
    vd[qi, mi] = v
    att = np.einsum("qhm,qmhd->qhd", w, vd).reshape(Q, HIDDEN)
    att = _lin(att, p, "o", False)
    h = np.concatenate([e, att], axis=-1)
    h = _lin(_lin(h, p, "dec.0", True), p, "dec.2", True)
    out = _lin(h, p, "dec.4", False).astype(np.float64)
    return cv + out.reshape(*lead, OBS, 2)


class LearnedPredictor:
    """Numpy inference of the shipped weights (no torch); lazily loaded; batched over envs and humans.

    ``predict(hist[N,5,2], mask[N,5])`` treats the N humans as one scene (they attend to each other);
    ``predict_batch(hist[B,N,5,2], mask[B,N,5])`` runs B scenes at once.
    """

    def __init__(self, dt: float = 0.25, horizon: int = 5, weights: str | Path | None = None) -> None:
        if horizon != OBS:
            raise ValueError(
                f"the learned predictor predicts {OBS} steps; horizon={horizon} is not supported"
            )
        if abs(dt - 0.25) > 1e-9:
            raise ValueError(f"the learned predictor was trained at dt=0.25 s; got dt={dt}")
        self.dt = float(dt)
        self.horizon = int(horizon)
        self.weights_path = Path(weights) if weights is not None else DEFAULT_WEIGHTS
        self._params: dict[str, np.ndarray] | None = None

    @property
    def params(self) -> dict[str, np.ndarray]:
        if self._params is None:
            if not self.weights_path.exists():
                raise ValueError(
                    f"learned predictor weights not found at {self.weights_path}; "
                    "train them with `crowdgrid train-predictor`"
                )
            with np.load(self.weights_path) as data:
                self._params = {k: data[k].astype(np.float64) for k in data.files if not k.startswith("meta")}
        return self._params

    @property
    def params32(self) -> dict[str, np.ndarray]:
        """float32 copies (the fast inference path)."""
        if getattr(self, "_params32", None) is None:
            p32 = {k: v.astype(np.float32) for k, v in self.params.items()}
            for k in [k for k in p32 if k.endswith(".weight")]:  # _linear reads (in, out) rows
                p32[k + "_t"] = np.ascontiguousarray(p32[k].T)
            self._params32 = p32
        return self._params32

    def predict_batch(self, hist: np.ndarray, mask: np.ndarray) -> np.ndarray:
        hist = np.asarray(hist, dtype=np.float64)
        mask = np.asarray(mask, dtype=bool)
        if hist.ndim != 4 or hist.shape[-2:] != (OBS, 2) or mask.shape != hist.shape[:-1]:
            raise ValueError(f"hist must be (B, N, 5, 2) with mask (B, N, 5); got {hist.shape}, {mask.shape}")
        ego, nb, nmask, cv = build_inputs(hist, mask, self.dt)
        offsets = forward_sparse(self.params32, ego, nb, nmask, cv)
        current = pad_history(hist, mask)[..., -1, :]
        return current[..., None, :] + offsets

    def predict(self, hist: np.ndarray, mask: np.ndarray) -> np.ndarray:
        return self.predict_batch(np.asarray(hist)[None], np.asarray(mask)[None])[0]
