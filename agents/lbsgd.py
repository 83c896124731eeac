"""LB-SGD log-barrier controller, a crowd-env robot baseline (the ``lbsgd`` planner).

Reference: Usmanova, Krause and Kamgarpour, *Log Barriers for Safe Black-box Optimization with Application
to Safe Reinforcement Learning*, JMLR 2024 (LB-SGD, Algorithm 1 and the step size of its Lemma on the
barrier's local smoothness); applied to a mobile robot among humans in "Safe Navigation of Mobile Robots in
Crowded Uncertain Environments Utilizing Reinforcement Learning" (the seed that used LB-SGD as a
controller, with a 2 m safety distance).

Problem solved once per env step, over the robot's next position x (start x₀ = p_r):

* objective f⁰(x) = ‖g − x‖ (distance to the goal);
* constraints fⁱ(x) = d_safe,i − ‖x − q_i‖ ≤ 0 for up to ``max_constraints`` nearest visible humans within
  ``neighbor_dist`` (centre distance), with q_i = p_i + v_i Δt the constant-velocity one-step prediction
  and d_safe,i = r_r + r_i + ``comfort`` (optionally + the conformal radius r_{i,1} of the observation);
* barrier B_η(x) = f⁰(x) − η Σ log(−fⁱ(x)), gradient g_t = ∇f⁰ + η Σ ∇fⁱ/(−fⁱ) with analytic unit-vector
  gradients ∇f⁰ = (x − g)/‖x − g‖ and ∇fⁱ = −(x − q_i)/‖x − q_i‖;
* per iteration, with the noise terms σ, σ̂, b̂ of the paper (all 0 in simulation by default):
  α̲ⁱ = −fⁱ − σ√(ln 1/δ) (slack lower bound), θ̂ⁱ = |⟨∇fⁱ, g_t/‖g_t‖⟩| + b̂ + σ̂√(ln 1/δ),
  M̂₂ = M₀ + 2η Σ Mᵢ/α̲ⁱ + 4η Σ (θ̂ⁱ/α̲ⁱ)², Mᵢ = 1/‖x − q_i‖, M₀ = 1/max(‖x − g‖, 0.1), and
  **γ_t = min{(1/‖g_t‖) minᵢ α̲ⁱ/(2θ̂ⁱ + √(α̲ⁱMᵢ)), 1/M̂₂}**, x ← x − γ_t g_t;
* up to ``iterations`` iterations, stopping once ‖x − x₀‖ reaches v_pref Δt; command (x − x₀)/Δt, norm-clipped
  to v_pref.

If some constraint is violated at x₀ (fⁱ(x₀) ≥ 0) the barrier is undefined: the robot moves at v_pref along
−Σ_{violated} ∇fⁱ (away from the violated humans' predicted positions) instead.

Deviations and additions (all documented, none changes the rule above when it already holds):

* **Exact slack check.** The first term of γ_t is meant to keep fⁱ(x_{t+1}) ≤ fⁱ(x_t)/2; it relies on Mᵢ as a
  smoothness constant, which for the norm holds only locally. After each step the new slacks are checked
  exactly and γ_t is halved (up to 30 times) until every slack is ≥ half its old value.
* **Env-step guard** (``step_guard=True``): the inner loop stops before an iteration that would bring a slack
  below half its value at x₀, so the property also holds per env step (five iterations could otherwise
  compound to 1/32).
* Static obstacles (``WorldView.obstacles``) are not constraints of this controller.

Honesty note: the theory assumes fixed functions with known, bounded noise; the humans move and
ignore the robot, so this is a log-barrier *heuristic* with no real safety guarantee.
"""

from __future__ import annotations

import math

import numpy as np

from crowdgrid.agents.protocols import WorldView

__all__ = ["LBSGDController", "lbsgd_iterations", "lbsgd_step_size"]


def lbsgd_step_size(
    grad: np.ndarray,
    slack: np.ndarray,
    constraint_grads: np.ndarray,
    smoothness: np.ndarray,
    m0: float,
    eta: float,
    *,
    sigma: float = 0.0,
    sigma_grad: float = 0.0,
    bias: float = 0.0,
    n: int = 1,
    delta: float = 0.01,
) -> float:
    """LB-SGD's γ_t for barrier gradient ``grad`` (2,), slacks −fⁱ (m,), ∇fⁱ (m, 2) and Mᵢ (m,).

    Returns 0 when ``grad`` is zero or a slack lower bound is not positive.
    """
    gnorm = float(np.hypot(*grad))
    if gnorm == 0.0:
        return 0.0
    conf = math.sqrt(math.log(1.0 / delta))
    if slack.size == 0:
        return 1.0 / m0
    alpha = slack - sigma / math.sqrt(n) * conf
    if np.any(alpha <= 0.0):
        return 0.0
    theta = np.abs(constraint_grads @ (grad / gnorm)) + bias + sigma_grad / math.sqrt(n) * conf
    m2 = m0 + 2.0 * eta * float(np.sum(smoothness / alpha)) + 4.0 * eta * float(np.sum((theta / alpha) ** 2))
    first = float(np.min(alpha / (2.0 * theta + np.sqrt(alpha * smoothness)))) / gnorm
    return min(first, 1.0 / m2)


def _terms(x: np.ndarray, goal: np.ndarray, centres: np.ndarray, d_safe: np.ndarray):
    """(f⁰ gradient, M₀, slacks, ∇fⁱ, Mᵢ) at x."""
    to_goal = x - goal
    dg = float(np.hypot(*to_goal))
    grad0 = to_goal / dg if dg > 0.0 else np.zeros(2)
    m0 = 1.0 / max(dg, 0.1)
    rel = x[None, :] - centres  # (m, 2)
    dist = np.hypot(rel[:, 0], rel[:, 1])
    safe_dist = np.maximum(dist, 1e-12)
    slack = dist - d_safe  # −fⁱ
    cgrad = -rel / safe_dist[:, None]  # ∇fⁱ
    return grad0, m0, slack, cgrad, 1.0 / safe_dist


def lbsgd_iterations(
    x0: np.ndarray,
    goal: np.ndarray,
    centres: np.ndarray,
    d_safe: np.ndarray,
    *,
    eta: float = 0.1,
    iterations: int = 5,
    max_step: float = math.inf,
    step_guard: bool = True,
    sigma: float = 0.0,
    sigma_grad: float = 0.0,
    bias: float = 0.0,
    n: int = 1,
    delta: float = 0.01,
) -> tuple[np.ndarray, list[np.ndarray]]:
    """Run LB-SGD from a strictly feasible ``x0`` (2,) against circles ``centres`` (m, 2), radii ``d_safe``.

    Returns the final point and the list of iterates (x₀ first). Stops after ``iterations`` steps, once
    ‖x − x₀‖ ≥ ``max_step`` (the last step is shortened to land on that distance, which keeps the slack
    property: the smoothness bound is monotone in γ), or when γ_t = 0.
    """
    x = np.asarray(x0, dtype=np.float64).copy()
    goal = np.asarray(goal, dtype=np.float64)
    centres = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
    d_safe = np.asarray(d_safe, dtype=np.float64).reshape(-1)
    path = [x.copy()]
    slack0 = _terms(x, goal, centres, d_safe)[2]
    for _ in range(iterations):
        grad0, m0, slack, cgrad, smooth = _terms(x, goal, centres, d_safe)
        if np.any(slack <= 0.0):
            break
        grad = grad0 + eta * np.sum(cgrad / slack[:, None], axis=0)
        gamma = lbsgd_step_size(
            grad, slack, cgrad, smooth, m0, eta,
            sigma=sigma, sigma_grad=sigma_grad, bias=bias, n=n, delta=delta,
        )  # fmt: skip
        if not gamma > 0.0 or not math.isfinite(gamma):
            break
        step = -gamma * grad
        moved = x + step - path[0]
        travelled = float(np.hypot(*moved))
        if travelled > max_step:  # shorten to land on the ‖x − x₀‖ = max_step circle
            d = step
            base = x - path[0]
            a, b, c = float(d @ d), 2.0 * float(base @ d), float(base @ base) - max_step**2
            disc = max(b * b - 4.0 * a * c, 0.0)
            s = (-b + math.sqrt(disc)) / (2.0 * a) if a > 0.0 else 0.0
            step = d * min(max(s, 0.0), 1.0)
        floor = np.maximum(0.5 * slack, 0.5 * slack0) if step_guard else 0.5 * slack
        for _halving in range(30):  # exact check of fⁱ(x + step) ≤ fⁱ(x)/2 (and the env-step guard)
            if np.all(np.hypot(*(x + step - centres).T) - d_safe >= floor):
                break
            step = 0.5 * step
        else:
            break
        x = x + step
        path.append(x.copy())
        if float(np.hypot(*(x - path[0]))) >= max_step * (1.0 - 1e-9):
            break
    return x, path


class LBSGDController:
    """The LB-SGD controller of the module docstring.

    Args:
        eta: barrier weight η.
        iterations: LB-SGD iterations per env step.
        max_constraints: nearest visible humans used as constraints.
        neighbor_dist: only humans within this centre distance [m] are constraints.
        comfort: d_safe,i = r_r + r_i + comfort [m] (seed 003 used a 2 m safety distance in all, i.e.
            ``comfort`` ≈ 1.2 m for 0.3–0.5 m radii).
        use_conformal: add the observation's conformal radius r_{i,1} to d_safe,i (needs the env's
            ``conformity_scores``; humans are matched to observation rows by position).
        sigma: value-noise standard deviation σ [m] (0 in simulation, 0.02 with sensor noise).
        sigma_grad: gradient-noise standard deviation σ̂.
        bias: gradient bias bound b̂.
        delta: per-step confidence δ.
        step_guard: keep every slack ≥ half its value at the start of the env step (see the module docstring).
    """

    name = "lbsgd"

    def __init__(
        self,
        *,
        eta: float = 0.1,
        iterations: int = 5,
        max_constraints: int = 10,
        neighbor_dist: float = 5.0,
        comfort: float = 0.25,
        use_conformal: bool = False,
        sigma: float = 0.0,
        sigma_grad: float = 0.0,
        bias: float = 0.0,
        delta: float = 0.01,
        step_guard: bool = True,
    ) -> None:
        if not eta > 0.0:
            raise ValueError(f"eta must be > 0, got {eta}")
        if iterations < 1:
            raise ValueError(f"iterations must be >= 1, got {iterations}")
        if max_constraints < 0:
            raise ValueError(f"max_constraints must be >= 0, got {max_constraints}")
        if not 0.0 < delta < 1.0:
            raise ValueError(f"delta must be in (0, 1), got {delta}")
        self.eta = float(eta)
        self.iterations = int(iterations)
        self.max_constraints = int(max_constraints)
        self.neighbor_dist = float(neighbor_dist)
        self.comfort = float(comfort)
        self.use_conformal = bool(use_conformal)
        self.sigma = float(sigma)
        self.sigma_grad = float(sigma_grad)
        self.bias = float(bias)
        self.delta = float(delta)
        self.step_guard = bool(step_guard)

    def reset(self, seed: int | None = None) -> None:
        """Stateless; nothing to forget."""

    def constraints(
        self, observation: dict[str, np.ndarray], world: WorldView
    ) -> tuple[np.ndarray, np.ndarray]:
        """(m, 2) predicted centres q_i [m] and (m,) safety distances d_safe,i [m] of the constraints."""
        from crowdgrid.agents.crowd_view import observed_radii

        rp = np.asarray(world.robot_position, dtype=np.float64)
        hp = np.asarray(world.human_position, dtype=np.float64).reshape(-1, 2)
        hv = np.asarray(world.human_velocity, dtype=np.float64).reshape(-1, 2)
        hr = np.asarray(world.human_radius, dtype=np.float64).reshape(-1)
        idx = np.flatnonzero(np.asarray(world.human_visible, dtype=bool).reshape(-1))
        dist = np.hypot(*(hp[idx] - rp).T) if idx.size else np.zeros(0)
        idx = idx[dist <= self.neighbor_dist]
        dist = dist[dist <= self.neighbor_dist]
        idx = idx[np.argsort(dist, kind="stable")][: self.max_constraints]
        centres = hp[idx] + hv[idx] * float(world.dt)
        d_safe = float(world.robot_radius) + hr[idx] + self.comfort
        if self.use_conformal and idx.size:
            d_safe = d_safe + observed_radii(observation, world, idx)[:, 0]
        return centres, d_safe

    def act(self, observation: dict[str, np.ndarray], world: WorldView) -> np.ndarray:
        """Velocity command (2,) [m/s], ‖·‖ ≤ v_pref."""
        x0 = np.asarray(world.robot_position, dtype=np.float64)
        goal = np.asarray(world.robot_goal, dtype=np.float64)
        v_pref, dt = float(world.robot_v_pref), float(world.dt)
        centres, d_safe = self.constraints(observation, world)
        slack = np.hypot(*(x0 - centres).T) - d_safe if len(centres) else np.zeros(0)
        violated = slack <= 0.0
        if np.any(violated):
            rel = x0 - centres[violated]
            away = np.sum(rel / np.maximum(np.hypot(*rel.T), 1e-12)[:, None], axis=0)  # −Σ ∇fⁱ
            norm = float(np.hypot(*away))
            if norm < 1e-12:  # symmetric violation: back away from the goal direction
                away, norm = x0 - goal, float(np.hypot(*(x0 - goal)))
            return away / norm * v_pref if norm > 0.0 else np.zeros(2)
        x, _ = lbsgd_iterations(
            x0, goal, centres, d_safe,
            eta=self.eta, iterations=self.iterations, max_step=v_pref * dt, step_guard=self.step_guard,
            sigma=self.sigma, sigma_grad=self.sigma_grad, bias=self.bias, delta=self.delta,
        )  # fmt: skip
        command = (x - x0) / dt
        speed = float(np.hypot(*command))
        if speed > v_pref:
            command *= v_pref / speed
        return command
