"""The Lagrange multiplier of PPO-Lagrangian: settings, validation and update rules (numpy only, no Ray).

Update rules, from J_c, the mean undiscounted episode cost, and the cost limit d:

* ``lambda_optimizer="sgd"``: λ ← λ + η_λ (J_c − d);
* ``"adam"`` (seed, OmniSafe ``common/lagrange.py``): one Adam step (β = 0.9, 0.999, ε = 1e-8) on
  L_λ = −λ (J_c − d), so λ moves by about η_λ per iteration whatever the size of the violation;
* ``pid`` (Stooke, Achiam & Abbeel, ICML 2020, FSRL form): e = J_c − d, I ← max(0, I + e),
  D = max(0, e − e_prev), λ = K_p e + K_i I + K_d D (defaults K = 0.05, 0.0005, 0.1);

then λ ← clip(λ, 0, λ_max). A ``None``/NaN J_c (no episode completed yet) skips the update.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

__all__ = [
    "LAGRANGE_DEFAULTS",
    "EpisodeCostSums",
    "EpisodeCostWindow",
    "LagrangeMultiplier",
    "check_lagrange_keys",
    "lagrange_settings",
]

LAGRANGE_DEFAULTS: dict[str, Any] = {
    "cost_limit": 0.4,  # d: allowed mean episode cost (seed crowd setting)
    "lambda_init": 0.1,  # λ₀
    "lagrange_lr": 1.6e-3,  # η_λ
    "lambda_max": math.inf,  # λ_max (clip)
    "lambda_optimizer": "adam",  # "adam" (seed/OmniSafe) or "sgd" (λ ← λ + η_λ (J_c − d))
    "pid": None,  # None or {"kp": 0.05, "ki": 0.0005, "kd": 0.1} (FSRL defaults) -> PID-Lagrangian
    "cvf_coeff": 0.5,  # cost-critic loss weight: 0.5 (V_c − R_c)² as in the seed
    # cost-critic Adam lr (None: half the policy lr, point by point for an lr schedule, as the seed); the
    # module needs cost_critic_parameters()
    "cost_lr": None,
    "cost_window": 32,  # N_win: episodes in the mean episode cost J_c
    "cost_key": "cost",  # infos key of the per-step cost
    "standardize_cost_adv": False,  # True: standardise Ã_c like the seed (default: centre only, OmniSafe)
    "truncation_as_terminal": False,  # True: no reward *and* cost bootstrap at env truncation (seed)
    # Learner settings of both algorithms (PPO and PPO-Lagrangian), from the preset:
    "value_clip": None,  # ε_v of the seed's clipped value loss (policies/ppo_loss.py); None: RLlib's loss
    "adam_eps": 1e-8,  # Adam ε of every optimizer (the crowd seed: 1e-5)
}


def lagrange_settings(learner_config_dict: dict[str, Any] | None) -> dict[str, Any]:
    """:data:`LAGRANGE_DEFAULTS` overridden by ``learner_config_dict``; ``ValueError`` on bad values."""
    check_lagrange_keys(dict(learner_config_dict or {}))
    cfg = {**LAGRANGE_DEFAULTS, **dict(learner_config_dict or {})}
    if cfg["lambda_optimizer"] not in ("adam", "sgd"):
        raise ValueError(f"lambda_optimizer must be 'adam' or 'sgd', got {cfg['lambda_optimizer']!r}")
    for key in ("lambda_init", "lagrange_lr", "lambda_max", "cvf_coeff"):
        if not float(cfg[key]) >= 0.0:
            raise ValueError(f"{key} must be >= 0, got {cfg[key]!r}")
    if float(cfg["lambda_init"]) > float(cfg["lambda_max"]):
        raise ValueError(f"lambda_init {cfg['lambda_init']} exceeds lambda_max {cfg['lambda_max']}")
    if cfg["value_clip"] is not None and not float(cfg["value_clip"]) > 0.0:
        raise ValueError(f"value_clip must be > 0 or None, got {cfg['value_clip']!r}")
    if not float(cfg["adam_eps"]) > 0.0:
        raise ValueError(f"adam_eps must be > 0, got {cfg['adam_eps']!r}")
    if int(cfg["cost_window"]) < 1:
        raise ValueError(f"cost_window must be >= 1, got {cfg['cost_window']!r}")
    if cfg["pid"] is not None:
        pid = {"kp": 0.05, "ki": 0.0005, "kd": 0.1, **dict(cfg["pid"])}
        unknown = set(pid) - {"kp", "ki", "kd"}
        if unknown:
            raise ValueError(f"pid has unknown keys {sorted(unknown)}; expected kp, ki, kd")
        cfg["pid"] = pid
    return cfg


class LagrangeMultiplier:
    """The multiplier λ ≥ 0 and its optimiser state (SGD, scalar Adam or PID); numpy only, picklable."""

    def __init__(self, settings: dict[str, Any]) -> None:
        self.cost_limit = float(settings["cost_limit"])
        self.lr = float(settings["lagrange_lr"])
        self.lambda_max = float(settings["lambda_max"])
        self.optimizer = settings["lambda_optimizer"]
        self.pid = settings["pid"]
        self.value = float(settings["lambda_init"])
        self.adam_m = 0.0
        self.adam_v = 0.0
        self.adam_t = 0
        self.pid_integral = 0.0
        self.pid_prev_error = 0.0
        self.updates = 0

    def update(self, mean_episode_cost: float | None) -> float:
        """One update from J_c (skipped if ``None``/NaN: no episode completed yet); returns λ."""
        if mean_episode_cost is None or not math.isfinite(float(mean_episode_cost)):
            return self.value
        error = float(mean_episode_cost) - self.cost_limit
        if self.pid is not None:
            self.pid_integral = max(0.0, self.pid_integral + error)
            derivative = max(0.0, error - self.pid_prev_error)
            self.pid_prev_error = error
            lam = self.pid["kp"] * error + self.pid["ki"] * self.pid_integral + self.pid["kd"] * derivative
        elif self.optimizer == "sgd":
            lam = self.value + self.lr * error
        else:  # Adam on L = -λ·error (grad = -error), defaults β = (0.9, 0.999), eps = 1e-8 as torch.
            grad = -error
            self.adam_t += 1
            self.adam_m = 0.9 * self.adam_m + 0.1 * grad
            self.adam_v = 0.999 * self.adam_v + 0.001 * grad * grad
            m_hat = self.adam_m / (1.0 - 0.9**self.adam_t)
            v_hat = self.adam_v / (1.0 - 0.999**self.adam_t)
            lam = self.value - self.lr * m_hat / (math.sqrt(v_hat) + 1e-8)
        self.value = float(min(max(lam, 0.0), self.lambda_max))
        self.updates += 1
        return self.value

    def get_state(self) -> dict[str, float]:
        return {
            "lambda": self.value,
            "adam_m": self.adam_m,
            "adam_v": self.adam_v,
            "adam_t": self.adam_t,
            "pid_integral": self.pid_integral,
            "pid_prev_error": self.pid_prev_error,
            "updates": self.updates,
        }

    def set_state(self, state: dict[str, float]) -> None:
        self.value = float(state["lambda"])
        self.adam_m = float(state.get("adam_m", 0.0))
        self.adam_v = float(state.get("adam_v", 0.0))
        self.adam_t = int(state.get("adam_t", 0))
        self.pid_integral = float(state.get("pid_integral", 0.0))
        self.pid_prev_error = float(state.get("pid_prev_error", 0.0))
        self.updates = int(state.get("updates", 0))


class EpisodeCostSums:
    """Undiscounted cost of each running episode, summed over the chunks it reaches the learner in.

    :meth:`add` adds one chunk to its episode's sum and, for the chunk that ends the episode, returns the
    total and forgets the episode. Nothing else is kept; running sums are not checkpointed.
    """

    def __init__(self) -> None:
        self._running: dict[Any, float] = {}

    def add(self, episode_id: Any, cost: float, done: bool) -> float | None:
        """One chunk of episode ``episode_id`` with undiscounted ``cost``; ``done``: it ends the episode.
        Returns the episode's total cost when it ends, else ``None``."""
        total = self._running.pop(episode_id, 0.0) + float(cost)
        if not done:
            self._running[episode_id] = total
            return None
        return total

    def clear(self) -> None:
        """Forget every running episode."""
        self._running.clear()

    def __len__(self) -> int:
        """Episodes still running."""
        return len(self._running)


class EpisodeCostWindow:
    """J_c: the mean undiscounted cost of the last ``size`` finished episodes (the seed's 32), built from
    episode chunks.

    An episode reaches the learner in chunks (RLlib cuts it at every rollout fragment); :meth:`add` sums the
    chunks of one episode by its id and, when the chunk that ends it arrives, appends the total to the
    window. Episodes still running are kept apart and never enter J_c. The finished totals are checkpointed
    with λ (:meth:`get_state`); running sums are not (a restored run starts its episodes afresh).
    """

    def __init__(self, size: int) -> None:
        if int(size) < 1:
            raise ValueError(f"cost_window must be >= 1, got {size!r}")
        self.size = int(size)
        self.finished: deque[float] = deque(maxlen=self.size)
        self._running = EpisodeCostSums()

    def add(self, episode_id: Any, cost: float, done: bool) -> float | None:
        """One chunk of episode ``episode_id`` with undiscounted ``cost``; ``done``: it ends the episode.
        Returns the episode's total cost when it ends, else ``None``."""
        total = self._running.add(episode_id, cost, done)
        if total is not None:
            self.finished.append(total)
        return total

    def extend(self, costs: Any) -> None:
        """Append the totals of finished episodes, oldest first."""
        self.finished.extend(float(c) for c in costs)

    def mean(self) -> float | None:
        """J_c, or ``None`` before the first finished episode."""
        return sum(self.finished) / len(self.finished) if self.finished else None

    def get_state(self) -> dict[str, Any]:
        return {"size": self.size, "finished": list(self.finished)}

    def set_state(self, state: dict[str, Any]) -> None:
        self.finished = deque((float(c) for c in state.get("finished", [])), maxlen=self.size)
        self._running.clear()


def check_lagrange_keys(overrides: dict[str, Any]) -> None:
    """``ValueError`` naming any key of ``overrides`` that is not a Lagrangian setting."""
    unknown = set(overrides) - set(LAGRANGE_DEFAULTS)
    if unknown:
        raise ValueError(
            f"unknown PPO-Lagrangian setting(s) {sorted(unknown)}; known: {sorted(LAGRANGE_DEFAULTS)}"
        )
