"""Interacting Gaussian processes (IGP, mgIGP) and the non-cooperative GP planner (the ``igp``, ``mgigp`` and
``gp-noncoop`` planners).

Reference: Trautman, Ma, Murray and Krause, *Robot Navigation in Dense Human Crowds: the Case for
Cooperation*, ICRA 2013 (§III: the IGP density, eq. (1)–(3), its multiple-goal extension mgIGP, and §V-B.1
the non-cooperative planner "mgGP").

**GP model** (:mod:`crowdgrid.agents.gp`): one GP per agent and coordinate over τ, relative to the agent's
current position, fed with its last H = 8 positions (kept here from the world views; a human's history is
cleared when it respawns, detected as a jump > ``respawn_jump`` in one step, and positions seen while the
human was not visible are missing). The robot also gets a goal pseudo-observation g − p_r at
τ_g = ‖g − p_r‖/v_pref with noise ``robot_goal_noise`` = 0.1 m. Posteriors on τ_k = kΔt, k = 1..K_p = 8.
Missing history entries are encoded as huge-noise observations so that every agent's posterior comes from
one batched LAPACK call (instead of one factorisation per history pattern).

**Interaction potential** ψ = Π_{a<b} Π_τ (1 − α exp(−‖f_a(τ) − f_b(τ)‖²/(2h²))) over the robot and the
humans within ``neighbor_dist`` (``squared=False``: the seed's printed, unsquared distance). Terms with
α e^{−q} < e^{−20} (far-apart pairs) are skipped; the log-weight error this makes is below 3·10⁻⁹ per term.

**IGP** (:class:`IGPPlanner`): N = 500 joint samples F = μ + Lε, log w_l = Σ_{a<b,τ} log(1 − α e^{−d²/(2h²)})
(a compiled loop over samples instead of numpy chunks of 100), w = softmax(log w), l* = argmax w
(``select="weighted_mean"``: Σ_l w_l F[l, robot]), a :class:`LowESSWarning` if 1/Σw² < 10, and the command
v = (F[l*, robot, τ_1] − p_r)/Δt clipped to v_pref.

**mgIGP** (:class:`MultiGoalIGPPlanner`, ``goal_mixture=True``): each human first draws, per sample, a goal
component: "no goal" (the plain GP) or its spawn antipode −p_spawn (the circle-crossing goal; p_spawn is the
position at reset or respawn, privileged information from the world view), as a goal pseudo-observation at
τ_g = ‖goal − p_h‖/speed (speed from its history, at least 0.1 m/s) with noise ``human_goal_noise``. The
component weights are ∝ prior × p(observations | component) = p(z, z_g)/p(z_g) under the GP. The seed's
"stochastic movement duration" is not modelled.

**Non-cooperative GP** (:class:`NonCooperativeGPPlanner`): N_h = 100 human samples that are never reweighted
by the robot's plan and N_r = 500 robot samples; the robot sample maximising
log mean_m Π_{h,τ}(1 − α exp(−‖F_r[l,τ] − F_h[m,h,τ]‖²/(2h²))) is executed. As in the seed ("mgGP") its
humans use the goal mixture by default (``goal_mixture=True``).

Budget: ≤ 50 ms per call on one core at 20 humans (``bench/planner_timing.py`` measures it).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from numba import njit

from crowdgrid.agents.gp import HUMAN_GP, ROBOT_GP, GPHyperparameters, gp_posterior_batch
from crowdgrid.agents.protocols import WorldView

__all__ = [
    "GPCrowdModel",
    "IGPPlanner",
    "LowESSWarning",
    "MultiGoalIGPPlanner",
    "NonCooperativeGPPlanner",
    "interaction_log_weights",
    "noncooperative_scores",
]

MISSING_NOISE = 1e8
"""Noise variance [m²] that encodes a missing observation (no influence on the posterior)."""
LOG_TERM_CUTOFF = 20.0
"""A pair-step term is skipped when α e^{−q} < e^{−LOG_TERM_CUTOFF} (its log is then > −2·10⁻⁹)."""


class LowESSWarning(RuntimeWarning):
    """IGP's importance weights collapsed: effective sample size 1/Σw² below the threshold."""


@njit(cache=True)
def _log_term(d2: float, alpha: float, inv_2h2: float, squared: bool, cutoff: float) -> float:
    q = (d2 if squared else math.sqrt(d2)) * inv_2h2
    if q >= cutoff:
        return 0.0
    return math.log1p(-alpha * math.exp(-q))


@njit(cache=True)
def _pair_log_weights(samples, alpha, inv_2h2, squared, cutoff):  # pragma: no cover - compiled
    n_samples, n_agents, n_steps, _ = samples.shape
    out = np.zeros(n_samples)
    for sample in range(n_samples):
        total = 0.0
        for a in range(n_agents):
            for b in range(a + 1, n_agents):
                for k in range(n_steps):
                    dx = samples[sample, a, k, 0] - samples[sample, b, k, 0]
                    dy = samples[sample, a, k, 1] - samples[sample, b, k, 1]
                    total += _log_term(dx * dx + dy * dy, alpha, inv_2h2, squared, cutoff)
        out[sample] = total
    return out


@njit(cache=True)
def _noncoop_scores(robot, humans, alpha, inv_2h2, squared, cutoff):  # pragma: no cover - compiled
    # humans: (n, K, N_h, 2), sample axis innermost. A (human, step) whose human samples all lie farther
    # from the robot sample than the cutoff distance (bounding circle test) contributes 0 and is skipped.
    n_robot, n_steps, _ = robot.shape
    n_humans, n_human_samples = humans.shape[0], humans.shape[2]
    centre = np.zeros((n_humans, n_steps, 2))
    spread = np.zeros((n_humans, n_steps))
    for h in range(n_humans):
        for k in range(n_steps):
            cx = 0.0
            cy = 0.0
            for m in range(n_human_samples):
                cx += humans[h, k, m, 0]
                cy += humans[h, k, m, 1]
            cx /= n_human_samples
            cy /= n_human_samples
            far = 0.0
            for m in range(n_human_samples):
                d = math.hypot(humans[h, k, m, 0] - cx, humans[h, k, m, 1] - cy)
                far = max(far, d)
            centre[h, k, 0] = cx
            centre[h, k, 1] = cy
            spread[h, k] = far
    reach = math.sqrt(cutoff / inv_2h2) if squared else cutoff / inv_2h2  # distance where q = cutoff
    out = np.empty(n_robot)
    values = np.empty(n_human_samples)
    product = np.empty(n_human_samples)  # Π of the factors not yet moved into ``values`` (no log per term)
    for sample in range(n_robot):
        values[:] = 0.0
        product[:] = 1.0
        for h in range(n_humans):
            for k in range(n_steps):
                rx = robot[sample, k, 0]
                ry = robot[sample, k, 1]
                if math.hypot(rx - centre[h, k, 0], ry - centre[h, k, 1]) - spread[h, k] >= reach:
                    continue
                for m in range(n_human_samples):
                    dx = rx - humans[h, k, m, 0]
                    dy = ry - humans[h, k, m, 1]
                    d2 = dx * dx + dy * dy
                    q = (d2 if squared else math.sqrt(d2)) * inv_2h2
                    if q < cutoff:
                        product[m] *= 1.0 - alpha * math.exp(-q)
            for m in range(n_human_samples):  # underflow guard, once per human: factors >= (1 - α)^K
                if product[m] < 1e-200:
                    values[m] += math.log(product[m])
                    product[m] = 1.0
        for m in range(n_human_samples):
            values[m] += math.log(product[m])
        top = values.max()
        out[sample] = top + math.log(np.mean(np.exp(values - top)))
    return out


def _cutoff(alpha: float) -> float:
    return math.log(alpha) + LOG_TERM_CUTOFF if alpha > 0.0 else -math.inf


def interaction_log_weights(
    samples: np.ndarray, alpha: float = 0.8, h: float = 0.5, *, squared: bool = True
) -> np.ndarray:
    """log ψ of each joint sample: Σ_{a<b,τ} log(1 − α exp(−‖f_a(τ) − f_b(τ)‖²/(2h²))), shape (N,).

    Args:
        samples: (N, A, K, 2) joint trajectories [m] (agent 0 is the robot, but all pairs count).
        alpha: interaction strength α ∈ [0, 1).
        h: safety distance [m].
        squared: use the squared distance (False: the seed's printed, unsquared form).
    """
    _check_interaction(alpha, h)
    samples = np.ascontiguousarray(samples, dtype=np.float64)
    if alpha == 0.0:
        return np.zeros(samples.shape[0])
    return _pair_log_weights(samples, float(alpha), 1.0 / (2.0 * h * h), bool(squared), _cutoff(alpha))


def noncooperative_scores(
    robot: np.ndarray, humans: np.ndarray, alpha: float = 0.8, h: float = 0.5, *, squared: bool = True
) -> np.ndarray:
    """log mean_m Π_{h,τ}(1 − α exp(−‖F_r[l,τ] − F_h[m,h,τ]‖²/(2h²))) per robot sample l, shape (N_r,).

    ``robot`` is (N_r, K, 2) and ``humans`` (N_h, n, K, 2) [m].
    """
    _check_interaction(alpha, h)
    robot = np.ascontiguousarray(robot, dtype=np.float64)
    if alpha == 0.0 or humans.shape[1] == 0:
        return np.zeros(robot.shape[0])
    humans = np.ascontiguousarray(np.transpose(humans, (1, 2, 0, 3)), dtype=np.float64)  # (n, K, N_h, 2)
    return _noncoop_scores(robot, humans, float(alpha), 1.0 / (2.0 * h * h), bool(squared), _cutoff(alpha))


def _check_interaction(alpha: float, h: float) -> None:
    if not 0.0 <= alpha < 1.0:
        raise ValueError(f"alpha must be in [0, 1), got {alpha}")
    if not h > 0.0:
        raise ValueError(f"h must be > 0, got {h}")


class GPCrowdModel:
    """Per-episode GP trajectory model of the robot and the nearby humans (see the module docstring).

    ``update(world)`` appends the world view to the histories (once per env step); ``posteriors(world)``
    returns the selected humans' slots and the per-component means and covariance factors.
    """

    def __init__(
        self,
        *,
        history: int = 8,
        horizon: int = 8,
        human_gp: GPHyperparameters = HUMAN_GP,
        robot_gp: GPHyperparameters = ROBOT_GP,
        robot_goal_noise: float = 0.1,
        human_goal_noise: float = 0.5,
        goal_mixture: bool = False,
        goal_prior: float = 0.5,
        neighbor_dist: float = 5.0,
        respawn_jump: float = 1.0,
    ) -> None:
        if history < 1 or horizon < 1:
            raise ValueError(f"history and horizon must be >= 1, got {history}, {horizon}")
        if not 0.0 < goal_prior < 1.0:
            raise ValueError(f"goal_prior must be in (0, 1), got {goal_prior}")
        self.history = int(history)
        self.horizon = int(horizon)
        self.human_gp = human_gp
        self.robot_gp = robot_gp
        self.robot_goal_noise = float(robot_goal_noise)
        self.human_goal_noise = float(human_goal_noise)
        self.goal_mixture = bool(goal_mixture)
        self.goal_prior = float(goal_prior)
        self.neighbor_dist = float(neighbor_dist)
        self.respawn_jump = float(respawn_jump)
        self.reset()

    def reset(self) -> None:
        """Forget all histories (a new episode)."""
        self._robot: np.ndarray | None = None  # (H, 2) [m], row 0 = now
        self._robot_valid: np.ndarray | None = None  # (H,)
        self._humans: np.ndarray | None = None  # (H, N, 2) [m]
        self._humans_valid: np.ndarray | None = None  # (H, N)
        self._spawn: np.ndarray | None = None  # (N, 2) [m]

    def update(self, world: WorldView) -> None:
        """Append the current positions (row 0) and drop the oldest."""
        rp = np.asarray(world.robot_position, dtype=np.float64).reshape(2)
        hp = np.asarray(world.human_position, dtype=np.float64).reshape(-1, 2)
        visible = np.asarray(world.human_visible, dtype=bool).reshape(-1)
        n, big = hp.shape[0], self.history
        if self._humans is None or self._humans.shape[1] != n:
            self._robot = np.zeros((big, 2))
            self._robot_valid = np.zeros(big, dtype=bool)
            self._humans = np.zeros((big, n, 2))
            self._humans_valid = np.zeros((big, n), dtype=bool)
            self._spawn = hp.copy()
            previous = hp
        else:
            previous = self._humans[0]
        jumped = np.hypot(*(hp - previous).T) > self.respawn_jump if n else np.zeros(0, dtype=bool)
        self._robot = np.roll(self._robot, 1, axis=0)
        self._robot_valid = np.roll(self._robot_valid, 1)
        self._humans = np.roll(self._humans, 1, axis=0)
        self._humans_valid = np.roll(self._humans_valid, 1, axis=0)
        self._robot[0], self._robot_valid[0] = rp, True
        self._humans_valid[:, jumped] = False
        self._spawn[jumped] = hp[jumped]
        self._humans[0], self._humans_valid[0] = hp, visible

    def selected(self, world: WorldView) -> np.ndarray:
        """Slots of the visible humans within ``neighbor_dist`` (centre distance) of the robot."""
        hp = np.asarray(world.human_position, dtype=np.float64).reshape(-1, 2)
        visible = np.asarray(world.human_visible, dtype=bool).reshape(-1)
        dist = np.hypot(*(hp - np.asarray(world.robot_position, dtype=np.float64)).T)
        return np.flatnonzero(visible & (dist <= self.neighbor_dist))

    def _observations(self, positions: np.ndarray, valid: np.ndarray, dt: float):
        """(A, H) times, (A, H, 2) relative values, (A, H) noise variances of histories (H, A, 2)."""
        big = self.history
        tau = -dt * np.arange(big, dtype=np.float64)
        rel = np.swapaxes(positions - positions[:1], 0, 1)  # (A, H, 2), relative to now
        ok = np.swapaxes(valid, 0, 1)
        rel = np.where(ok[..., None], rel, 0.0)
        return np.broadcast_to(tau, ok.shape).copy(), rel, ok

    def posteriors(self, world: WorldView):
        """Posterior of the robot (agent 0) and the selected humans.

        Returns:
            ``(idx, mean, chol, weights)``: the human slots (n,), means (A, C, K, 2) [m] in the world frame,
            Cholesky factors (A, C, K, K) of the covariances, and component probabilities (A, C) (C = 1
            without the goal mixture; the robot's second component, if any, has weight 0).
        """
        if self._humans is None:
            raise RuntimeError("call update(world) before posteriors(world)")
        dt = float(world.dt)
        tau_test = dt * np.arange(1, self.horizon + 1, dtype=np.float64)
        idx = self.selected(world)
        rp = self._robot[0]
        goal = np.asarray(world.robot_goal, dtype=np.float64)
        # robot: history + goal pseudo-observation
        tau_r, z_r, ok_r = self._observations(self._robot[:, None, :], self._robot_valid[:, None], dt)
        noise_r = np.where(ok_r, self.robot_gp.sigma_n**2, MISSING_NOISE)
        v_pref = max(float(world.robot_v_pref), 1e-6)
        tau_g = max(float(np.hypot(*(goal - rp))) / v_pref, dt)
        tau_r = np.concatenate([tau_r, [[tau_g]]], axis=1)
        z_r = np.concatenate([z_r, (goal - rp)[None, None, :]], axis=1)
        noise_r = np.concatenate([noise_r, [[self.robot_goal_noise**2]]], axis=1)
        mean_r, cov_r, _ = gp_posterior_batch(tau_r, z_r, noise_r, tau_test, self.robot_gp)
        components = 2 if self.goal_mixture else 1
        n = idx.size
        mean = np.zeros((n + 1, components, self.horizon, 2))
        cov = np.zeros((n + 1, components, self.horizon, self.horizon))
        weights = np.zeros((n + 1, components))
        mean[0, :], cov[0, :], weights[0, 0] = mean_r[0] + rp, cov_r[0], 1.0
        if n:
            hist = self._humans[:, idx]
            tau_h, z_h, ok_h = self._observations(hist, self._humans_valid[:, idx], dt)
            noise_h = np.where(ok_h, self.human_gp.sigma_n**2, MISSING_NOISE)
            now = hist[0]
            if not self.goal_mixture:
                m_h, c_h, _ = gp_posterior_batch(tau_h, z_h, noise_h, tau_test, self.human_gp)
                mean[1:, 0], cov[1:, 0], weights[1:, 0] = m_h + now[:, None, :], c_h, 1.0
            else:
                goal_h = -self._spawn[idx]
                speed = self._history_speed(z_h, ok_h, dt)
                tau_gh = np.maximum(np.hypot(*(goal_h - now).T) / speed, dt)
                both_tau = np.concatenate(
                    [np.repeat(tau_h, 2, axis=0), np.repeat(tau_gh, 2)[:, None]], axis=1
                )
                z_goal = np.zeros((2 * n, 1, 2))
                z_goal[1::2, 0] = goal_h - now  # odd rows: with the goal; even rows: "no goal"
                noise_goal = np.tile([MISSING_NOISE, self.human_goal_noise**2], n)[:, None]
                both_z = np.concatenate([np.repeat(z_h, 2, axis=0), z_goal], axis=1)
                both_noise = np.concatenate([np.repeat(noise_h, 2, axis=0), noise_goal], axis=1)
                m_h, c_h, loglik = gp_posterior_batch(both_tau, both_z, both_noise, tau_test, self.human_gp)
                # p(z | component) = p(z, z_g) / p(z_g), with z_g's prior marginal N(0, k(τ_g, τ_g) + noise)
                prior_var = (
                    self.human_gp.sigma_m**2
                    + self.human_gp.sigma_l**2 * np.repeat(tau_gh, 2) ** 2
                    + noise_goal[:, 0]
                )
                goal_sq = np.sum(both_z[:, -1] ** 2, axis=1)
                log_goal = -0.5 * goal_sq / prior_var - np.log(2.0 * math.pi * prior_var)
                log_post = (loglik - log_goal).reshape(n, 2)
                log_post += np.log([1.0 - self.goal_prior, self.goal_prior])
                log_post -= log_post.max(axis=1, keepdims=True)
                w = np.exp(log_post)
                weights[1:] = w / w.sum(axis=1, keepdims=True)
                mean[1:] = m_h.reshape(n, 2, self.horizon, 2) + now[:, None, None, :]
                cov[1:] = c_h.reshape(n, 2, self.horizon, self.horizon)
        eye = np.eye(self.horizon)
        chol = np.linalg.cholesky(cov + 1e-6 * eye)
        return idx, mean, chol, weights

    @staticmethod
    def _history_speed(z: np.ndarray, ok: np.ndarray, dt: float) -> np.ndarray:
        """(A,) speed [m/s] from the oldest valid history entry (at least 0.1; 1.0 without history)."""
        steps = np.arange(ok.shape[1])
        oldest = np.where(ok, steps[None, :], -1).max(axis=1)
        speed = np.full(z.shape[0], 1.0)
        has = oldest > 0
        far = z[np.arange(z.shape[0]), np.maximum(oldest, 0)]
        speed[has] = np.hypot(*far[has].T) / (oldest[has] * dt)
        return np.maximum(speed, 0.1)


def sample_trajectories(
    mean: np.ndarray, chol: np.ndarray, weights: np.ndarray, count: int, rng: np.random.Generator
) -> np.ndarray:
    """(count, A, K, 2) samples: per agent a component c ~ weights[a], then μ_c + L_c ε."""
    n_agents, components, horizon, _ = mean.shape
    if n_agents == 0:
        return np.zeros((count, 0, horizon, 2))
    eps = rng.standard_normal((n_agents, horizon, count * 2))  # one batched matmul per component
    out = None
    comp = None
    if components > 1:
        cum = np.cumsum(weights, axis=1)
        u = rng.random((count, n_agents))
        comp = np.minimum((u[..., None] > cum[None]).sum(axis=-1), components - 1)  # (count, A)
    for c in range(components):
        if comp is not None and not np.any(comp == c):
            continue
        draw = np.matmul(chol[:, c], eps).reshape(n_agents, horizon, count, 2)
        draw = np.transpose(draw, (2, 0, 1, 3)) + mean[None, :, c]  # (count, A, K, 2)
        if comp is None:
            return draw
        out = draw if out is None else np.where((comp == c)[..., None, None], draw, out)
    return out


class IGPPlanner:
    """IGP: MAP inference on the interacting-GP density by importance sampling (module docstring).

    Args:
        samples: joint samples N.
        alpha: interaction strength α ∈ [0, 1).
        h: safety distance [m] (tuned in {0.3, 0.5, 0.8}).
        squared: squared distance in ψ (False: the seed's printed reading).
        select: ``"map"`` (the argmax sample) or ``"weighted_mean"``.
        ess_threshold: warn (:class:`LowESSWarning`) when 1/Σw² falls below it.
        goal_mixture: mgIGP's goal components for the humans.
        seed: RNG seed used when ``reset`` gets none.
        **model: :class:`GPCrowdModel` options (history, horizon, human_gp, robot_gp, neighbor_dist, ...).
    """

    name = "igp"

    def __init__(
        self,
        *,
        samples: int = 500,
        alpha: float = 0.8,
        h: float = 0.5,
        squared: bool = True,
        select: str = "map",
        ess_threshold: float = 10.0,
        goal_mixture: bool = False,
        seed: int = 0,
        **model,
    ) -> None:
        _check_interaction(alpha, h)
        if select not in ("map", "weighted_mean"):
            raise ValueError(f"select must be 'map' or 'weighted_mean', got {select!r}")
        if samples < 1:
            raise ValueError(f"samples must be >= 1, got {samples}")
        self.samples = int(samples)
        self.alpha = float(alpha)
        self.h = float(h)
        self.squared = bool(squared)
        self.select = select
        self.ess_threshold = float(ess_threshold)
        self.seed = int(seed)
        self.model = GPCrowdModel(goal_mixture=goal_mixture, **model)
        self.last_ess = math.nan
        self.low_ess_steps = 0  # steps with a LowESSWarning since construction (kept across episodes)
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        """Forget the histories and reseed the sampler."""
        self.model.reset()
        self.rng = np.random.default_rng(self.seed if seed is None else seed)

    def plan(self, world: WorldView) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(samples (N, A, K, 2), normalised weights (N,), selected robot trajectory (K, 2)) for ``world``."""
        self.model.update(world)
        _, mean, chol, comp = self.model.posteriors(world)
        samples = sample_trajectories(mean, chol, comp, self.samples, self.rng)
        logw = interaction_log_weights(samples, self.alpha, self.h, squared=self.squared)
        w = np.exp(logw - logw.max())
        w /= w.sum()
        self.last_ess = float(1.0 / np.sum(w * w))
        if self.last_ess < self.ess_threshold:
            self.low_ess_steps += 1
            warnings.warn(
                f"IGP effective sample size {self.last_ess:.1f} < {self.ess_threshold:g}",
                LowESSWarning,
                stacklevel=3,
            )
        if self.select == "map":
            chosen = samples[int(np.argmax(logw)), 0]
        else:
            chosen = np.einsum("l,lkd->kd", w, samples[:, 0])
        return samples, w, chosen

    def act(self, observation: dict[str, np.ndarray], world: WorldView) -> np.ndarray:
        """Velocity command (2,) [m/s], ‖·‖ ≤ v_pref."""
        _, _, chosen = self.plan(world)
        return _command(chosen[0], world)


class MultiGoalIGPPlanner(IGPPlanner):
    """mgIGP: :class:`IGPPlanner` with the humans' goal mixture on (``goal_mixture=True``)."""

    name = "mgigp"

    def __init__(self, **kwargs) -> None:
        kwargs.setdefault("goal_mixture", True)
        super().__init__(**kwargs)


class NonCooperativeGPPlanner:
    """Non-cooperative GP planner (the seed's "mgGP"; module docstring).

    Args:
        robot_samples: N_r.
        human_samples: N_h.
        alpha, h, squared: as :class:`IGPPlanner`.
        goal_mixture: the humans' goal mixture (the seed's planner keeps it).
        seed: RNG seed used when ``reset`` gets none.
        **model: :class:`GPCrowdModel` options.
    """

    name = "gp-noncoop"

    def __init__(
        self,
        *,
        robot_samples: int = 500,
        human_samples: int = 100,
        alpha: float = 0.8,
        h: float = 0.5,
        squared: bool = True,
        goal_mixture: bool = True,
        seed: int = 0,
        **model,
    ) -> None:
        _check_interaction(alpha, h)
        if robot_samples < 1 or human_samples < 1:
            raise ValueError(f"sample counts must be >= 1, got {robot_samples}, {human_samples}")
        self.robot_samples = int(robot_samples)
        self.human_samples = int(human_samples)
        self.alpha = float(alpha)
        self.h = float(h)
        self.squared = bool(squared)
        self.seed = int(seed)
        self.model = GPCrowdModel(goal_mixture=goal_mixture, **model)
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        """Forget the histories and reseed the sampler."""
        self.model.reset()
        self.rng = np.random.default_rng(self.seed if seed is None else seed)

    def plan(self, world: WorldView) -> tuple[np.ndarray, np.ndarray]:
        """(robot samples (N_r, K, 2), their scores (N_r,)) for ``world``."""
        self.model.update(world)
        _, mean, chol, comp = self.model.posteriors(world)
        robot = sample_trajectories(mean[:1], chol[:1], comp[:1], self.robot_samples, self.rng)[:, 0]
        humans = sample_trajectories(mean[1:], chol[1:], comp[1:], self.human_samples, self.rng)
        return robot, noncooperative_scores(robot, humans, self.alpha, self.h, squared=self.squared)

    def act(self, observation: dict[str, np.ndarray], world: WorldView) -> np.ndarray:
        """Velocity command (2,) [m/s], ‖·‖ ≤ v_pref."""
        robot, scores = self.plan(world)
        return _command(robot[int(np.argmax(scores)), 0], world)


def _command(next_position: np.ndarray, world: WorldView) -> np.ndarray:
    """(next position − p_r)/Δt, norm-clipped to v_pref."""
    v = np.asarray(next_position, dtype=np.float64) - np.asarray(world.robot_position, dtype=np.float64)
    v = v / float(world.dt)
    speed, v_pref = float(np.hypot(*v)), float(world.robot_v_pref)
    if speed > v_pref:
        v *= v_pref / speed if speed > 0.0 else 0.0
    return v
