"""Prediction + online conformal uncertainty for the crowd env, batched over (env, human, step).

Constant-velocity (or learned) predictions and score-space DtACI radii, one estimator per (human, step k) on
error radii in metres (GenSafeNav, Yao et al., CoRL 2025). Two parts:

* :class:`crowdgrid.envs.state.UncertaintyState` (``CrowdState.uncertainty``): every array the predictor and
  the conformal estimators remember (history, stored predictions, expert radii and weights, outputs);
* :class:`UncertaintyPipeline`: the settings and constants (predictor, expert step sizes γ, α, …) and the
  functions that read and write an :class:`~crowdgrid.envs.state.UncertaintyState` in place. It holds no
  per-env state, so one pipeline (``StepPlan.uncertainty``) serves any state of its config.

The crowd env calls, at step 7 of its step loop (after respawns):

``pipeline.respawn(u, mask)`` → ``pipeline.observe(u, positions, visible, rng)`` → reads ``u.predictions``,
``u.prediction_valid`` and ``u.radius`` (the state's ``predictions``, ``prediction_valid`` and
``conformal_radius``).

``observe`` does, for every (env b, human slot h):

1. score the k-step-old predictions, ε_{h,k}(t) = ‖p_h(t) − p̂_{h,k}(t−k)‖, valid only if h was visible at
   t − k and at t with no respawn (or env reset) in between;
2. update the (h, k) conformal estimator with the valid scores (DtACI: M = 3 experts γ = (0.05, 0.1, 0.2) m,
   σ = 1e-3, η = 2.72; ``"aci"``: the single-expert quantile tracker (Angelopoulos et al., NeurIPS 2023),
   γ = 0.1 m);
3. append p_h(t) to the 5-step history (masked if invisible);
4. predict p̂_{h,k}(t), k = 1..K, for the visible humans, and publish r_{h,k}(t) = clip(δ, 0, 1) m;
5. store prediction and radius for scoring k steps later.

The seed cleared histories only on a global reset; here an env's history and estimators are cleared
on its own reset (auto-reset included) and a human's on its respawn.

``u.scores``, ``u.score_valid`` and ``u.covered`` expose step 1 (``covered``: ε ≤ the radius published with
that prediction at t − k), for coverage diagnostics. The CV + DtACI path is three small Numba kernels (no
per-human Python loops).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from crowdgrid.envs.prediction import HISTORY_LENGTH, PREDICTOR_NAMES, check_dt_horizon, make_predictor
from crowdgrid.envs.state import UncertaintyState

__all__ = ["CV_CONSTS", "UNCERTAINTY_NAMES", "UncertaintyPipeline", "observe_cv_fused"]

UNCERTAINTY_NAMES = ("dtaci", "aci", "none")
_DTACI_GAMMAS = (0.05, 0.1, 0.2)  # [m], GenSafeNav's expert step sizes
_ACI_GAMMAS = (0.1,)  # [m], single expert = quantile tracker (conformal PID's, without the integrator)
_SIGMA = 1e-3
_ETA = 2.72
_CLIP = (0.0, 1.0)  # output radius bounds [m]


CV_CONSTS = np.dtype(
    [
        ("alpha", np.float64),  # target miscoverage
        ("sigma", np.float64),  # DtACI weight floor
        ("eta", np.float64),  # DtACI learning rate
        ("loss_seed", np.bool_),  # the reference's sign of the expert loss
        ("has_uncertainty", np.bool_),  # update the experts and publish radii (False: radii 0)
        ("dt", np.float64),  # [s]
        ("mode_mean", np.bool_),  # weighted-mean radius instead of the sampled expert's
        ("lo", np.float64),  # [m] output radius bounds
        ("hi", np.float64),
    ]
)
"""Record of the pipeline's scalar settings, the ``consts`` argument of its kernels."""


@njit(cache=True)
def _score_update_append(positions, visible, memory, gammas, uniforms, consts):
    """Score the stored predictions against ``positions``, update the experts, append to the history."""
    history, history_mask, past_predictions, past_radius, past_valid, delta, weights, index = memory[:8]
    scores, score_valid, covered = memory[11:]
    c = consts[0]
    alpha, sigma, eta, loss_seed, do_update = c.alpha, c.sigma, c.eta, c.loss_seed, c.has_uncertainty
    B, N, K = past_valid.shape
    M = gammas.shape[0]
    H = history.shape[2]
    loss = np.empty(M)
    for b in range(B):
        for h in range(N):
            vis = visible[b, h]
            px = positions[b, h, 0]
            py = positions[b, h, 1]
            for k in range(K):
                ok = vis and past_valid[b, h, k]
                score_valid[b, h, k] = ok
                if not ok:
                    scores[b, h, k] = 0.0
                    covered[b, h, k] = False
                    continue
                dx = px - past_predictions[b, h, k, k, 0]
                dy = py - past_predictions[b, h, k, k, 1]
                eps = np.sqrt(dx * dx + dy * dy)
                scores[b, h, k] = eps
                covered[b, h, k] = eps <= past_radius[b, h, k, k]
                if not do_update:
                    continue
                wsum = 0.0
                for m in range(M):
                    d = delta[b, h, k, m]
                    u = eps - d
                    pos = u if u > 0.0 else 0.0
                    neg = -u if u < 0.0 else 0.0
                    if loss_seed:
                        loss[m] = alpha * pos + (1.0 - alpha) * neg
                    else:
                        loss[m] = (1.0 - alpha) * pos + alpha * neg
                    err = 1.0 if eps > d else 0.0
                    delta[b, h, k, m] = d + gammas[m] * (err - alpha)
                    w = weights[b, h, k, m] * np.exp(-eta * loss[m])
                    weights[b, h, k, m] = w
                    wsum += w
                total = 0.0
                for m in range(M):
                    w = (1.0 - sigma) * weights[b, h, k, m] / wsum + sigma / M
                    weights[b, h, k, m] = w
                    total += w
                u01 = uniforms[b, h, k]
                acc = 0.0
                j = M - 1
                for m in range(M):
                    acc += weights[b, h, k, m] / total
                    if acc > u01:
                        j = m
                        break
                index[b, h, k] = j
            for s in range(H - 1):
                history[b, h, s, 0] = history[b, h, s + 1, 0]
                history[b, h, s, 1] = history[b, h, s + 1, 1]
                history_mask[b, h, s] = history_mask[b, h, s + 1]
            history[b, h, H - 1, 0] = px
            history[b, h, H - 1, 1] = py
            history_mask[b, h, H - 1] = vis


@njit(cache=True)
def _cv_predict(history, history_mask, dt, out):
    B, N, H = history_mask.shape
    K = out.shape[2]
    for b in range(B):
        for h in range(N):
            cx = history[b, h, H - 1, 0]
            cy = history[b, h, H - 1, 1]
            vx = 0.0
            vy = 0.0
            if history_mask[b, h, H - 1] and history_mask[b, h, H - 2]:
                vx = cx - history[b, h, H - 2, 0]
                vy = cy - history[b, h, H - 2, 1]
            for k in range(K):
                out[b, h, k, 0] = cx + (k + 1) * vx
                out[b, h, k, 1] = cy + (k + 1) * vy


@njit(cache=True)
def _publish_store(memory, consts):
    """Publish this step's radii (0 where invalid) and push predictions and radii onto the past stacks."""
    (
        past_predictions,
        past_radius,
        past_valid,
        delta,
        weights,
        index,
        predictions,
        prediction_valid,
        radius,
    ) = memory[2:11]
    c = consts[0]
    mode_mean, has_uncertainty, lo, hi = c.mode_mean, c.has_uncertainty, c.lo, c.hi
    B, N, K, M = delta.shape
    for b in range(B):
        for h in range(N):
            valid = prediction_valid[b, h]
            for k in range(K):
                r = 0.0
                if has_uncertainty:
                    if mode_mean:
                        wsum = 0.0
                        acc = 0.0
                        for m in range(M):
                            wsum += weights[b, h, k, m]
                            acc += weights[b, h, k, m] * delta[b, h, k, m]
                        r = acc / wsum
                    else:
                        r = delta[b, h, k, index[b, h, k]]
                    r = min(max(r, lo), hi)
                radius[b, h, k] = r if valid else 0.0
            for a in range(K - 1, 0, -1):
                past_valid[b, h, a] = past_valid[b, h, a - 1]
                for k in range(K):
                    past_radius[b, h, a, k] = past_radius[b, h, a - 1, k]
                    past_predictions[b, h, a, k, 0] = past_predictions[b, h, a - 1, k, 0]
                    past_predictions[b, h, a, k, 1] = past_predictions[b, h, a - 1, k, 1]
            if K > 0:
                past_valid[b, h, 0] = valid
                for k in range(K):
                    past_radius[b, h, 0, k] = radius[b, h, k]
                    past_predictions[b, h, 0, k, 0] = predictions[b, h, k, 0]
                    past_predictions[b, h, 0, k, 1] = predictions[b, h, k, 1]


@njit(cache=True)
def observe_cv_fused(positions, visible, memory, gammas, uniforms, consts):
    """The whole CV step in one dispatch (score, update, append, predict, publish, store). ``memory``:
    :meth:`~crowdgrid.envs.state.UncertaintyState.arrays`; ``consts``: the pipeline's ``cv_consts``
    (:data:`CV_CONSTS`)."""
    _score_update_append(positions, visible, memory, gammas, uniforms, consts)
    history, history_mask = memory[0], memory[1]
    predictions, prediction_valid = memory[8], memory[9]
    _cv_predict(history, history_mask, consts[0].dt, predictions)
    prediction_valid[...] = visible
    _publish_store(memory, consts)


@njit(cache=True)
def _clear_rows(sel, index, use_index, init_radius, history_mask, past_valid, prediction_valid, radius,
                predictions, delta, weights, expert_index):  # fmt: skip
    """In-place twin of the boolean-mask assignments of :meth:`UncertaintyPipeline._clear` for the (b, h)
    rows with ``sel[b, h]``; ``expert_index`` ← ``index`` (``use_index``) or 0. Touches only those rows."""
    B, N = sel.shape
    K = delta.shape[2]
    M = delta.shape[3]
    w0 = 1.0 / M
    for b in range(B):
        for h in range(N):
            if not sel[b, h]:
                continue
            history_mask[b, h, :] = False
            past_valid[b, h, :] = False
            prediction_valid[b, h] = False
            for k in range(K):
                radius[b, h, k] = 0.0
                predictions[b, h, k, 0] = 0.0
                predictions[b, h, k, 1] = 0.0
                for m in range(M):
                    delta[b, h, k, m] = init_radius[k]
                    weights[b, h, k, m] = w0
                expert_index[b, h, k] = index[b, h, k] if use_index else 0


class UncertaintyPipeline:
    """Predictor + per-(env, human, step) conformal radii: settings, constants and the update
    functions over an :class:`~crowdgrid.envs.state.UncertaintyState` ``u`` (modified in place).

    The pipeline holds no per-env state: :meth:`allocate` gives the arrays of B envs with N human slots, and
    :meth:`reset`, :meth:`respawn` and :meth:`observe` read and write them. Its attributes are fixed at
    construction.

    Args:
        predictor: ``"cv"`` (default), ``"learned"``, ``"truth"`` (pass ``truth`` to :meth:`observe`) or
            ``"none"`` (K = 0: no predictions, no radii).
        uncertainty: ``"dtaci"`` (default, GenSafeNav's score-space DtACI), ``"aci"`` (single-expert
            quantile tracker, γ = 0.1 m) or ``"none"`` (radii 0).
        dt: step [s]. horizon: K prediction steps. alpha: target miscoverage.
        aci_loss: ``"corrected"`` (1−α pinball, default) or ``"seed"`` (the reference's sign).
        mode: ``"sample"`` (sampled expert, the seed's choice) or ``"mean"`` (weighted mean).
    """

    def __init__(
        self,
        *,
        predictor: str = "cv",
        uncertainty: str = "dtaci",
        dt: float = 0.25,
        horizon: int = 5,
        alpha: float = 0.1,
        aci_loss: str = "corrected",
        mode: str = "sample",
    ) -> None:
        if predictor not in PREDICTOR_NAMES:
            raise ValueError(f"predictor must be one of {PREDICTOR_NAMES}, got {predictor!r}")
        if uncertainty not in UNCERTAINTY_NAMES:
            raise ValueError(f"uncertainty must be one of {UNCERTAINTY_NAMES}, got {uncertainty!r}")
        if aci_loss not in ("corrected", "seed"):
            raise ValueError(f"aci_loss must be 'corrected' or 'seed', got {aci_loss!r}")
        if mode not in ("sample", "mean"):
            raise ValueError(f"mode must be 'sample' or 'mean', got {mode!r}")
        if not 0.0 < alpha < 1.0:
            raise ValueError(f"alpha must be in (0, 1), got {alpha}")
        check_dt_horizon(dt, horizon)
        self.predictor_name = predictor
        self.uncertainty = uncertainty if predictor != "none" else "none"
        self.dt = float(dt)
        self.horizon = 0 if predictor == "none" else int(horizon)
        self.alpha = float(alpha)
        self.aci_loss = aci_loss
        self.mode = mode
        gammas = _ACI_GAMMAS if self.uncertainty == "aci" else _DTACI_GAMMAS
        self.gammas = np.asarray(gammas, dtype=np.float64)
        """(M,) [m] expert step sizes γ_m."""
        self._predictor = None
        if predictor == "learned":
            self._predictor = make_predictor("learned", dt=dt, horizon=self.horizon)
        self.init_radius = 0.1 * np.arange(1, self.horizon + 1, dtype=np.float64)
        """(K,) [m] every expert's radius after a reset or respawn, 0.1·k."""
        self._has_uncertainty = self.uncertainty != "none"
        self._sampled = self._has_uncertainty and mode == "sample"
        self.cv_consts = np.array(
            [
                (
                    self.alpha,
                    _SIGMA,
                    _ETA,
                    aci_loss == "seed",
                    self._has_uncertainty,
                    self.dt,
                    mode == "mean",
                    *_CLIP,
                )
            ],
            CV_CONSTS,
        )
        """(1,) :data:`CV_CONSTS` record of the scalar settings, the kernels' ``consts`` argument."""
        self._no_index = np.zeros((1, 1, 1), np.int64)  # placeholder index for respawns (expert j = 0)

    @property
    def num_experts(self) -> int:
        """M, the conformal experts per (env, human, k)."""
        return self.gammas.size

    def allocate(self, num_envs: int, num_humans: int) -> UncertaintyState:
        """The arrays of ``num_envs`` envs with ``num_humans`` human slots, every estimator at its initial
        radius (no history, no predictions; call :meth:`reset` to draw the initial expert indices)."""
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an int >= 1, got {num_envs!r}")
        if isinstance(num_humans, bool) or not isinstance(num_humans, (int, np.integer)) or num_humans < 0:
            raise ValueError(f"num_humans must be an int >= 0, got {num_humans!r}")
        B, N, K, M = int(num_envs), int(num_humans), self.horizon, self.num_experts
        return UncertaintyState(
            history=np.zeros((B, N, HISTORY_LENGTH, 2)),
            history_mask=np.zeros((B, N, HISTORY_LENGTH), bool),
            past_predictions=np.zeros((B, N, K, K, 2)),
            past_radius=np.zeros((B, N, K, K)),
            past_valid=np.zeros((B, N, K), bool),
            delta=np.broadcast_to(self.init_radius[None, None, :, None], (B, N, K, M)).copy(),
            weights=np.full((B, N, K, M), 1.0 / M),
            index=np.zeros((B, N, K), np.int64),
            predictions=np.zeros((B, N, K, 2)),
            prediction_valid=np.zeros((B, N), bool),
            radius=np.zeros((B, N, K)),
            scores=np.zeros((B, N, K)),
            score_valid=np.zeros((B, N, K), bool),
            covered=np.zeros((B, N, K), bool),
            uniforms=np.zeros((B, N, K)),
        )

    def _check(self, u: UncertaintyState) -> None:
        """``ValueError`` unless ``u`` has this pipeline's K and M (the kernels do not check bounds)."""
        if not isinstance(u, UncertaintyState):
            raise ValueError(f"u must be an UncertaintyState, got {type(u).__name__}")
        if u.horizon != self.horizon or u.num_experts != self.num_experts:
            raise ValueError(
                f"u has K={u.horizon} steps and M={u.num_experts} experts, the pipeline "
                f"K={self.horizon} and M={self.num_experts}"
            )

    # -- lifecycle -----------------------------------------------------------------------------------
    def _clear(self, u: UncertaintyState, sel: np.ndarray, index: np.ndarray) -> None:
        """Clear history, stored predictions and estimators where ``sel`` (B, N) is True."""
        u.history_mask[sel] = False
        u.past_valid[sel] = False
        u.prediction_valid[sel] = False
        u.radius[sel] = 0.0
        u.predictions[sel] = 0.0
        u.delta[sel] = self.init_radius[:, None]
        u.weights[sel] = 1.0 / self.num_experts
        u.index[sel] = index[sel]

    def _clear_fast(self, u: UncertaintyState, sel: np.ndarray, index: np.ndarray, use_index: bool) -> None:
        """:meth:`_clear` in one Numba pass over the selected rows (same results)."""
        if not (
            u.history_mask.flags.c_contiguous
            and u.predictions.flags.writeable
            and u.radius.flags.writeable
            and u.prediction_valid.flags.writeable
        ):  # pragma: no cover - arrays built outside allocate(): keep the numpy path
            self._clear(u, sel, index if use_index else np.zeros_like(u.index))
            return
        _clear_rows(
            np.ascontiguousarray(sel, dtype=np.bool_), index, use_index, self.init_radius, u.history_mask,
            u.past_valid, u.prediction_valid, u.radius, u.predictions, u.delta, u.weights, u.index,
        )  # fmt: skip

    def reset(self, u: UncertaintyState, rng: np.random.Generator, envs: np.ndarray | None = None) -> None:
        """Clear history, stored predictions and conformal state of the given envs ((B,) bool; None = all)."""
        self._check(u)
        B, N, K = u.num_envs, u.num_humans, self.horizon
        if envs is None:
            envs = np.ones(B, bool)
        envs = np.asarray(envs, dtype=bool)
        if envs.shape != (B,):
            raise ValueError(f"envs must be a ({B},) bool mask, got shape {envs.shape}")
        # j uniform (all experts start equal); drawn for every slot so the generator's stream is unchanged
        index = rng.integers(self.num_experts, size=(B, N, K))
        self._clear_fast(u, np.repeat(envs[:, None], N, axis=1), index, True)

    def respawn(self, u: UncertaintyState, mask: np.ndarray) -> None:
        """Humans re-created this step ((B, N) bool): fresh history and estimators (radii back to 0.1·k m).

        All experts start at the same radius, so the initial expert index j is irrelevant; it is set to 0.
        """
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != (u.num_envs, u.num_humans):
            shape = (u.num_envs, u.num_humans)
            raise ValueError(f"respawn mask must have shape {shape}, got {mask.shape}")
        if mask.any():
            self._clear_fast(u, mask, self._no_index, False)

    # -- one step ------------------------------------------------------------------------------------
    def _draw(self, u: UncertaintyState, rng: np.random.Generator) -> np.ndarray:
        """This step's expert-sampling uniforms, drawn into ``u.uniforms`` (no draw unless an expert is
        sampled: mode ``"mean"`` or uncertainty ``"none"`` leave the zeros)."""
        if self._sampled:
            rng.random(out=u.uniforms)
        return u.uniforms

    def observe_cv(
        self, u: UncertaintyState, positions: np.ndarray, visible: np.ndarray, rng: np.random.Generator
    ) -> None:
        """:meth:`observe` for the CV predictor (K ≥ 1) without argument checks or copies, for callers whose
        arrays are well-typed by construction (the crowd env's (B, N, 2) float64 position view, (B, N)
        bool visibility and its own ``state.uncertainty``). Same results."""
        observe_cv_fused(positions, visible, *self.cv_args(u, rng))

    def cv_args(self, u: UncertaintyState, rng: np.random.Generator) -> tuple:
        """The arguments of ``observe_cv_fused`` after (positions, visible): (memory, gammas, uniforms,
        consts), drawing this step's DtACI uniforms from ``rng`` (nothing is drawn in ``"mean"`` mode or
        without uncertainty). For callers that fuse the CV step into a larger Numba kernel (the crowd env's
        step)."""
        return u.arrays(), self.gammas, self._draw(u, rng), self.cv_consts

    def observe(
        self,
        u: UncertaintyState,
        positions: np.ndarray,
        visible: np.ndarray,
        rng: np.random.Generator,
        truth: np.ndarray | None = None,
    ) -> None:
        """Post-step world positions (B, N, 2) [m] and visibility (B, N) bool: score, update, predict."""
        self._check(u)
        B, N, K = u.num_envs, u.num_humans, self.horizon
        if not (
            isinstance(positions, np.ndarray)
            and positions.dtype == np.float64
            and positions.flags.c_contiguous
        ):
            positions = np.ascontiguousarray(positions, dtype=np.float64)
        if not (isinstance(visible, np.ndarray) and visible.dtype == np.bool_ and visible.flags.c_contiguous):
            visible = np.ascontiguousarray(visible, dtype=np.bool_)
        if positions.shape != (B, N, 2):
            raise ValueError(f"positions must have shape {(B, N, 2)}, got {positions.shape}")
        if visible.shape != (B, N):
            raise ValueError(f"visible must have shape {(B, N)}, got {visible.shape}")
        uniforms = self._draw(u, rng)
        memory = u.arrays()
        if K and self.predictor_name == "cv":
            observe_cv_fused(positions, visible, memory, self.gammas, uniforms, self.cv_consts)
            return
        _score_update_append(positions, visible, memory, self.gammas, uniforms, self.cv_consts)
        if K == 0:
            return
        if self.predictor_name == "truth":
            if truth is None:
                raise ValueError("predictor='truth' needs truth=(B, N, K, 2) future positions in observe()")
            truth = np.asarray(truth, dtype=np.float64)
            if truth.shape != (B, N, K, 2):
                raise ValueError(f"truth must have shape {(B, N, K, 2)}, got {truth.shape}")
            u.predictions[...] = truth
        else:
            u.predictions[...] = self._predictor.predict_batch(u.history, u.history_mask)
        u.prediction_valid[...] = visible
        _publish_store(memory, self.cv_consts)
