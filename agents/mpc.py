"""Sampling model-predictive control with conformal radii as soft constraints (the ``mpc`` planner).

Reference: the "MPC" row of Yao et al., *Towards Generalizable Safety in Crowd Navigation via Conformal
Uncertainty Handling*, CoRL 2025, Tables I–II (73.76 % SR in distribution), "a cost function similar to
[24, 15], which uses uncertainty as a reference in the cost formulation". The seed gives no further detail;
this is our sampling (cross-entropy) variant of that idea.

**Predictions.** The env's observation gives, for each visible human (up to 20 nearest), the predictor's
positions p̂_{h,k} (constant velocity by default) and the DtACI radii r_{h,k}, k = 1..5. For the
``horizon`` H = 8 steps they are extended by constant velocity from the last two predictions,
p̂_{h,k} = p̂_{h,5} + (k − 5)(p̂_{h,5} − p̂_{h,4}), with radii grown in proportion,
r_{h,k} = min(r_{h,5} k/5, 1) m.
Human radii come from the world view (rows matched by position; 0.5 m if unmatched).

**Samples.** N = ``samples`` velocity sequences (N, H, 2), each step norm-clipped to v_pref: the previous plan
shifted by one step, "stop", "straight to the goal at v_pref", 16 headings × 3 speeds held constant, and
Gaussian perturbations of the previous plan. ``iterations`` rounds of the cross-entropy method refit the
Gaussian to the ``elite`` best samples. Every round evaluates all its samples as one batched rollout
p_k = p_r + Δt Σ_{j≤k} v_j (numpy arrays (N, H, n)), never a Python loop per sample. The first step of the
best sample is executed.

**Cost of a sample** (all terms summed over k = 1..H):

* goal: ``w_goal`` · ‖p_k − g‖/H (progress over the horizon) + ``w_terminal`` · ‖p_H − g‖;
* soft safety constraint: ``w_safety`` · Σ_h max(0, R_{h,k} − ‖p_k − p̂_{h,k}‖)², with
  R_{h,k} = r_r + r_h + r_{h,k} + ``margin`` (the conformal circle of the seed's cost, eq. 7–10, plus a
  margin);
* collision: ``w_collision`` · #{h: ‖p_k − p̂_{h,k}‖ < r_r + r_h} (a near-hard constraint on the predicted
  centres);
* smoothness: ``w_smooth`` · ‖v_k − v_{k−1}‖² (v_0 = the robot's current velocity).

Each safety and collision term is discounted by ``discount``^(k−1), trusting near predictions more.
"""

from __future__ import annotations

import numpy as np

from crowdgrid.agents.crowd_view import match_rows
from crowdgrid.agents.protocols import WorldView

__all__ = ["SamplingMPC", "extend_predictions"]


def extend_predictions(
    predictions: np.ndarray, radii: np.ndarray, horizon: int
) -> tuple[np.ndarray, np.ndarray]:
    """Extend (n, K, 2) predictions [m] and (n, K) radii [m] to ``horizon`` steps (module docstring)."""
    n, k, _ = predictions.shape
    if horizon <= k:
        return predictions[:, :horizon], radii[:, :horizon]
    last = predictions[:, -1]
    slope = predictions[:, -1] - predictions[:, -2] if k >= 2 else np.zeros((n, 2))
    extra = np.arange(1, horizon - k + 1, dtype=np.float64)
    pred = np.concatenate([predictions, last[:, None] + extra[None, :, None] * slope[:, None]], axis=1)
    grow = np.minimum(radii[:, -1:] * (k + extra[None, :]) / k, 1.0)
    return pred, np.concatenate([radii, grow], axis=1)


class SamplingMPC:
    """The sampling MPC of the module docstring.

    Args:
        horizon: H [steps].
        samples: samples per CEM round.
        iterations: CEM rounds.
        elite: elite samples the Gaussian is refitted to.
        noise: initial standard deviation of the velocity perturbations, as a fraction of v_pref.
        w_goal, w_terminal, w_safety, w_collision, w_smooth: cost weights (module docstring).
        margin: extra clearance in the soft constraint [m].
        discount: per-step discount of the safety terms.
        seed: RNG seed used when ``reset`` gets none.
    """

    name = "mpc"

    def __init__(
        self,
        *,
        horizon: int = 8,
        samples: int = 256,
        iterations: int = 3,
        elite: int = 25,
        noise: float = 0.5,
        w_goal: float = 1.0,
        w_terminal: float = 2.0,
        w_safety: float = 100.0,
        w_collision: float = 1000.0,
        w_smooth: float = 0.1,
        margin: float = 0.05,
        discount: float = 0.9,
        seed: int = 0,
    ) -> None:
        if horizon < 1 or samples < 60 or iterations < 1 or not 1 <= elite <= samples:
            raise ValueError("need horizon >= 1, samples >= 60, iterations >= 1 and 1 <= elite <= samples")
        self.horizon = int(horizon)
        self.samples = int(samples)
        self.iterations = int(iterations)
        self.elite = int(elite)
        self.noise = float(noise)
        self.w_goal, self.w_terminal = float(w_goal), float(w_terminal)
        self.w_safety, self.w_collision, self.w_smooth = float(w_safety), float(w_collision), float(w_smooth)
        self.margin = float(margin)
        self.discount = float(discount)
        self.seed = int(seed)
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        """Forget the previous plan and reseed the sampler."""
        self.rng = np.random.default_rng(self.seed if seed is None else seed)
        self._plan: np.ndarray | None = None  # (H, 2) [m/s]
        self.last_cost = np.nan

    def humans(self, observation: dict[str, np.ndarray], world: WorldView):
        """(n, H, 2) predicted centres [m], (n, H) radii R_{h,k} − margin without it, (n,) r_r + r_h [m]."""
        edges = np.asarray(observation["spatial_edges"], dtype=np.float64)
        edges = edges.reshape(edges.shape[-2], edges.shape[-1])
        mask = np.asarray(observation["visible_masks"], dtype=np.float64).reshape(-1) > 0.5
        k = edges.shape[1] // 2 - 1
        scores = np.asarray(observation["conformity_scores"], dtype=np.float64).reshape(edges.shape[0], -1)
        rp = np.asarray(world.robot_position, dtype=np.float64)
        rel = edges[mask]
        pred = rel[:, 2:].reshape(-1, k, 2) + rp
        radii = scores[mask][:, :k]
        # human radii by matching rows to the world's visible humans
        hr = np.asarray(world.human_radius, dtype=np.float64).reshape(-1)
        idx = np.flatnonzero(np.asarray(world.human_visible, dtype=bool).reshape(-1))
        rows = match_rows(observation, world, idx)
        body = np.full(pred.shape[0], 0.5)
        body[rows[rows >= 0]] = hr[idx[rows >= 0]]
        pred, radii = extend_predictions(pred, radii, self.horizon)
        return pred, radii, float(world.robot_radius) + body

    def rollout_cost(
        self,
        velocities: np.ndarray,
        world: WorldView,
        centres: np.ndarray,
        radii: np.ndarray,
        bodies: np.ndarray,
    ) -> np.ndarray:
        """(N,) cost of velocity sequences (N, H, 2) [m/s] against the humans (one batched rollout)."""
        rp = np.asarray(world.robot_position, dtype=np.float64)
        goal = np.asarray(world.robot_goal, dtype=np.float64)
        dt = float(world.dt)
        horizon = velocities.shape[1]
        path = rp + dt * np.cumsum(velocities, axis=1)  # (N, H, 2)
        to_goal = np.linalg.norm(path - goal, axis=-1)  # (N, H)
        cost = self.w_goal * to_goal.mean(axis=1) + self.w_terminal * to_goal[:, -1]
        previous = np.concatenate(
            [
                np.broadcast_to(np.asarray(world.robot_velocity, float), (velocities.shape[0], 1, 2)),
                velocities[:, :-1],
            ],
            axis=1,
        )
        cost += self.w_smooth * np.sum((velocities - previous) ** 2, axis=(1, 2))
        if centres.shape[0]:
            gap = np.linalg.norm(path[:, :, None, :] - np.swapaxes(centres, 0, 1)[None], axis=-1)  # (N, H, n)
            soft = bodies[None, None, :] + radii.T[None] + self.margin
            weight = self.discount ** np.arange(horizon, dtype=np.float64)[None, :, None]
            intrusion = np.maximum(soft - gap, 0.0)
            cost += self.w_safety * np.sum(weight * intrusion**2, axis=(1, 2))
            cost += self.w_collision * np.sum(weight * (gap < bodies[None, None, :]), axis=(1, 2))
        return cost

    def _candidates(self, world: WorldView, mean: np.ndarray, std: float, count: int) -> np.ndarray:
        v_pref = float(world.robot_v_pref)
        rp = np.asarray(world.robot_position, dtype=np.float64)
        to_goal = np.asarray(world.robot_goal, dtype=np.float64) - rp
        dist = float(np.hypot(*to_goal))
        direct = to_goal / dist * min(v_pref, dist / float(world.dt)) if dist > 0.0 else np.zeros(2)
        angles = np.linspace(0.0, 2.0 * np.pi, 16, endpoint=False)
        heads = np.stack([np.cos(angles), np.sin(angles)], axis=1)
        fixed = [np.zeros((1, 2)), direct[None], mean[0:1]]
        fixed += [(heads * s * v_pref) for s in (0.3, 0.6, 1.0)]
        const = np.concatenate(fixed, axis=0)  # (M, 2) held for the whole horizon
        structured = np.repeat(const[:, None, :], self.horizon, axis=1)
        structured = np.concatenate([mean[None], structured], axis=0)
        rest = max(count - structured.shape[0], 0)
        noisy = mean[None] + std * v_pref * self.rng.standard_normal((rest, self.horizon, 2))
        return _clip_speed(np.concatenate([structured, noisy], axis=0), v_pref)

    def act(self, observation: dict[str, np.ndarray], world: WorldView) -> np.ndarray:
        """Velocity command (2,) [m/s], ‖·‖ ≤ v_pref."""
        centres, radii, bodies = self.humans(observation, world)
        v_pref = float(world.robot_v_pref)
        if self._plan is None:
            mean = np.zeros((self.horizon, 2))
        else:
            mean = np.concatenate([self._plan[1:], self._plan[-1:]], axis=0)
        std = self.noise
        best, best_cost = mean, np.inf
        std_field = np.full((self.horizon, 2), std * v_pref)
        for round_ in range(self.iterations):
            if round_ == 0:
                candidates = self._candidates(world, mean, std, self.samples)
            else:
                candidates = _clip_speed(
                    mean[None] + std_field[None] * self.rng.standard_normal((self.samples, self.horizon, 2)),
                    v_pref,
                )
            costs = self.rollout_cost(candidates, world, centres, radii, bodies)
            order = np.argsort(costs, kind="stable")
            if costs[order[0]] < best_cost:
                best, best_cost = candidates[order[0]].copy(), float(costs[order[0]])
            elites = candidates[order[: self.elite]]
            mean = elites.mean(axis=0)
            std_field = elites.std(axis=0) + 0.02 * v_pref
        self._plan = best
        self.last_cost = best_cost
        return _clip_speed(best[None, :1], v_pref)[0, 0].copy()


def _clip_speed(velocities: np.ndarray, v_pref: float) -> np.ndarray:
    speed = np.linalg.norm(velocities, axis=-1, keepdims=True)
    scale = np.where(speed > v_pref, v_pref / np.maximum(speed, 1e-12), 1.0)
    return velocities * scale
