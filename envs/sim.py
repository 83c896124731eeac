"""Pure batched core of the crowd env: reset and step B envs at once (numpy + Numba; no PettingZoo/Gym/Ray).

Implements ``shared/spec/crowd.md`` §1–§4 for the CrowdNav++ setting (Liu et al., ICRA 2023) as used by
GenSafeNav (Yao et al., CoRL 2025). One call of :func:`step` does, for every env (all tests on the post-step
state):

1. norm-rescale the robot action to v_pref (NaN/inf or a wrong shape raise ``ValueError``);
2. compute all human velocities synchronously from the state at t (ORCA, social force, groups);
3. integrate p ← p + v·dt, n ← n + 1;
4. test collision (∃h: ‖p_r − p_h‖ − r_r − r_h < 0) and success (‖p_r − g_r‖ < r_r); collision wins;
5. reward (first matching row): collision −20 / success +10 / danger (d_min < 0.25 m: 0 and Φ frozen) /
   otherwise 2(Φ − d), Φ ← d; ``reward="crowdnavpp"`` pays (d_min − 0.25)·10·dt on danger and adds the
   CrowdNav++ predicted-collision term (it pairs the robot position with the predictions of the same
   state, as CrowdNav++'s ``calc_reward`` does, so it is added after step 7);
6. goal changes (every 5 s), then respawns;
7. sense (visibility), update predictions + DtACI (:class:`crowdgrid.envs.uncertainty.UncertaintyPipeline`),
   cost (:func:`crowdgrid.envs.cost.intrusion_cost`) and, with ``metrics=True``, the ITR probe.

terminated = collision ∨ success; truncated = (n ≥ max_steps) ∧ ¬terminated (no timeout penalty).

Envs listed in ``reset_envs`` are reset instead of stepped (Gymnasium's NEXT_STEP auto-reset), so each env is
sensed exactly once per call. Every env draws from its own ``np.random.Generator`` (``rngs[b]``); the
uncertainty pipeline (one object for the batch) draws from ``uncertainty_rng`` (B = 1: the env's generator).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np
from numba import njit

from crowdgrid.agents.groups import formation_velocities
from crowdgrid.agents.orca import orca_kernel_serial

try:  # the cost module's kernel, called from the fused Numba step below
    from crowdgrid.envs.cost import _intrusion as _cost_intrusion
except ImportError:  # pragma: no cover - renamed/removed: the step falls back to intrusion_cost
    _cost_intrusion = None
from crowdgrid.envs import scenarios
from crowdgrid.envs.config import CrowdConfig
from crowdgrid.envs.observation import _fill_observation
from crowdgrid.envs.scenarios import obstacle_arrays, obstacle_distance
from crowdgrid.envs.state import CrowdState, allocate_state
from crowdgrid.envs.uncertainty import _observe_cv_fused

__all__ = [
    "EVENTS",
    "ITR_DISTANCE",
    "StepResult",
    "clip_actions",
    "human_velocities",
    "make_state",
    "refresh",
    "reset",
    "rollout_truth",
    "step",
]

EVENTS: tuple[str, ...] = ("none", "danger", "timeout", "success", "collision")
"""``StepResult.event`` codes index this tuple (``infos["robot_0"]["event"]``)."""
EVENT_NONE, EVENT_DANGER, EVENT_TIMEOUT, EVENT_SUCCESS, EVENT_COLLISION = range(5)

ITR_DISTANCE = 0.6
"""ITR intrusion threshold [m]: r_r + a fixed 0.3 m human radius (spec §5, §9 #12)."""
ITR_STEPS = 5
"""Ground-truth horizon of the ITR probe [steps]."""
_CROWDNAVPP_HUMAN_RADIUS = 0.3  # CrowdNav++'s fixed human radius in its predicted-collision term [m]


@dataclass(slots=True)
class StepResult:
    """Per-env outputs of :func:`step` / :func:`reset` (all (B,) unless noted)."""

    reward: np.ndarray  # (B,) float64
    terminated: np.ndarray  # (B,) bool
    truncated: np.ndarray  # (B,) bool
    event: np.ndarray  # (B,) int8, index into EVENTS
    cost: np.ndarray  # (B,) float64
    cost_current: np.ndarray  # (B,) float64
    cost_predicted: np.ndarray  # (B,) float64
    min_distance: np.ndarray  # (B,) [m] min edge distance robot–human (inf without humans)
    respawned: np.ndarray  # (B, N) bool, humans re-created this step
    was_reset: np.ndarray  # (B,) bool, env reset in this call (auto-reset)
    truth: np.ndarray | None = (
        None  # (B, N, 5, 2) [m] ground-truth futures (metrics=True / predictor "truth")
    )
    future_min_distance: np.ndarray | None = None  # (B,) [m] ITR probe min_{h,k}‖p_r − p^GT‖ (metrics=True)


# ----------------------------------------------------------------------------------------------------------
# kernels
_KERNELS: dict[str, object] = {}


def _kernel(name: str):
    """Lazy import of the agents engineer's behaviour kernels (keeps ``import crowdgrid.envs`` light)."""
    fn = _KERNELS.get(name)
    if fn is None:
        if name == "orca":
            from crowdgrid.agents.orca import orca_step as fn
        else:
            from crowdgrid.agents.social_force import social_force_step as fn
        _KERNELS[name] = fn
    return fn


_ORCA_FAST: dict[int, tuple[CrowdConfig, object]] = {}
_ORCA_ARGS: dict[int, tuple[CrowdConfig, tuple | None]] = {}


def _orca_kernel_args(config: CrowdConfig) -> tuple | None:
    """``(params, geometry, links, tree)`` of the raw ORCA kernel for ``config`` (None: not available)."""
    entry = _ORCA_ARGS.get(id(config))
    if entry is not None and entry[0] is config:
        return entry[1]
    try:
        from crowdgrid.agents.orca import orca_params, prepare_obstacles
    except ImportError:  # pragma: no cover - only with a stand-in kernel module
        args = None
    else:
        params = orca_params(
            config.time_horizon, config.time_horizon_obst, config.dt, config.safety_space,
            config.group_safety_space, config.collaboration,
        )  # fmt: skip
        polygons = [np.asarray(p, dtype=np.float64) for p in config.obstacles] or None
        args = (params, *prepare_obstacles(polygons).arrays())
    if len(_ORCA_ARGS) > 64:
        _ORCA_ARGS.clear()
    _ORCA_ARGS[id(config)] = (config, args)
    return args


ORCA_PRANGE = os.environ.get("CROWDGRID_SIM_PRANGE", "0") == "1"
"""Whether :func:`step` may use the ``prange`` ORCA kernel (from ``agents.orca.PARALLEL_MIN_BATCH`` envs on).

Off by default: the env steps every batch with the serial kernel. On the shared 2-core machine (Numba's
default ``omp`` threading layer, load 8-15) the ``prange`` kernel made the B = 256 core step 2x slower in
wall-clock *and* CPU time than the serial one (25-29k vs 6-15k env-steps/s wall; 48k vs 25k per CPU-second);
with ``NUMBA_THREADING_LAYER=workqueue`` the two were level. RLlib env runners are separate processes, so
threads inside each env only oversubscribe. Set ``CROWDGRID_SIM_PRANGE=1`` (read at import) or assign this
attribute to opt in on an idle multi-core machine.
"""
TAIL_FUSED = True
"""Run step 7 (+ the flat observation) of steps without resets or respawns in one Numba call
(``_sense_cost_fill``); False takes the call-by-call path (same results; tests compare the two)."""


def _orca_call(config: CrowdConfig):
    """ORCA with input validation skipped (the env's arrays are finite and well-typed by construction).

    Uses the serial ORCA kernel (``orca_step_kernel``, i.e. ``prange`` from ``PARALLEL_MIN_BATCH`` envs on, if
    :data:`ORCA_PRANGE`) with cached parameters when the agents module provides it, else ``orca_step``.
    """
    entry = _ORCA_FAST.get(id(config))
    if entry is not None and entry[0] is config:
        return entry[1]
    try:
        from crowdgrid.agents.orca import orca_kernel_serial, orca_params, orca_step_kernel, prepare_obstacles
    except ImportError:
        orca = _kernel("orca")

        def fn(*args):
            return orca(
                *args,
                obstacles=[np.asarray(p, dtype=np.float64) for p in config.obstacles] or None,
                time_horizon=config.time_horizon,
                time_horizon_obst=config.time_horizon_obst,
                dt=config.dt,
                safety_space=config.safety_space,
                group_safety_space=config.group_safety_space,
                collaboration=config.collaboration,
            )

    else:
        del orca_params, prepare_obstacles
        params, geometry, links, tree = _orca_kernel_args(config)

        def fn(position, velocity, radius, pref, max_speed, neighbor_dist, max_neighbors, compute, perceived,
               yields, group):  # fmt: skip
            out = np.empty_like(position)
            kernel = orca_step_kernel if ORCA_PRANGE else orca_kernel_serial
            return kernel(
                position, velocity, radius, pref, max_speed, neighbor_dist, max_neighbors, compute, perceived,
                yields, group, params, geometry, links, tree, out,
            )  # fmt: skip

    if len(_ORCA_FAST) > 64:  # bounded: sweeps create many configs
        _ORCA_FAST.clear()
    _ORCA_FAST[id(config)] = (config, fn)
    return fn


def _uncertainty_pipeline(config: CrowdConfig, num_envs: int):
    """The uncertainty engineer's pipeline, or None while ``crowdgrid.envs.uncertainty`` is unavailable."""
    try:
        from crowdgrid.envs.uncertainty import UncertaintyPipeline
    except ImportError:  # pragma: no cover - only before that module landed
        return None
    return UncertaintyPipeline(
        num_envs,
        config.num_humans,
        predictor=config.predictor,
        uncertainty=config.uncertainty,
        dt=config.dt,
        horizon=config.predict_steps,
        alpha=config.aci_alpha,
        aci_loss=config.aci_loss,
        mode=config.aci_mode,
    )


def _intrusion_cost():
    try:
        from crowdgrid.envs.cost import intrusion_cost
    except ImportError:  # pragma: no cover
        return None
    return intrusion_cost


# ----------------------------------------------------------------------------------------------------------
def make_state(config: CrowdConfig, num_envs: int = 1) -> CrowdState:
    """Allocate the state of ``num_envs`` envs with its uncertainty pipeline (call :func:`reset` next)."""
    state = allocate_state(config, num_envs)
    state.compute[:, : config.num_human_agents] = False
    state.uncertainty = _uncertainty_pipeline(config, state.num_envs)
    return state


def clip_actions(actions: np.ndarray, v_pref: np.ndarray, name: str = "robot_0") -> np.ndarray:
    """Validate (B, 2) velocity commands [m/s] and norm-rescale those longer than ``v_pref`` (B,).

    Raises ``ValueError`` naming ``name`` for a wrong shape or non-finite entries.
    """
    a = np.asarray(actions, dtype=np.float64)
    B = v_pref.shape[0]
    if a.shape == (2,) and B == 1:
        a = a.reshape(1, 2)
    if a.shape != (B, 2):
        raise ValueError(f"action of {name} must have shape {(2,) if B == 1 else (B, 2)}, got {a.shape}")
    if B == 1:
        x, y = float(a[0, 0]), float(a[0, 1])
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError(f"action of {name} must be finite, got {a.tolist()}")
        speed1 = math.sqrt(x * x + y * y)
        if speed1 > v_pref[0]:
            f = float(v_pref[0]) / speed1
            return np.array([[x * f, y * f]])
        return a
    if not np.isfinite(a).all():
        raise ValueError(f"action of {name} must be finite, got {a.tolist()}")
    speed = np.sqrt(a[:, 0] ** 2 + a[:, 1] ** 2)
    over = speed > v_pref
    if over.any():
        a = a.copy()
        a[over] *= (v_pref[over] / speed[over])[:, None]
    return a


@njit(cache=True)
def _pref_velocity(position, goal, v_pref, rushing, cap, rush_speed, out):  # pragma: no cover
    """ORCA preferred velocities u_i = unit(g − p)·min(‖g − p‖, cap or v_pref); rushers: min(‖g − p‖, 2).

    ``cap`` <= 0 means no cap (each v_pref).
    """
    B, A = v_pref.shape
    for b in range(B):
        for i in range(A):
            dx = goal[b, i, 0] - position[b, i, 0]
            dy = goal[b, i, 1] - position[b, i, 1]
            d = math.sqrt(dx * dx + dy * dy)
            if rushing[b, i]:
                speed = min(d, rush_speed)
            elif cap > 0.0:
                speed = min(d, cap)
            else:
                speed = min(d, v_pref[b, i])
            if d > 0.0:
                out[b, i, 0] = dx * (speed / d)
                out[b, i, 1] = dy * (speed / d)
            else:
                out[b, i, 0] = 0.0
                out[b, i, 1] = 0.0


@njit(cache=True)
def _orca_velocities(position, velocity, goal, v_pref, rushing, cap, rush_speed, radius, max_speed,
                     neighbor_dist, max_neighbors, compute, perceived, group, params, geometry, links, tree,
                     out):  # pragma: no cover  # fmt: skip
    """:func:`_pref_velocity` then the serial ORCA kernel (yields = ¬rushing) in one dispatch (same results
    as the two calls); fills ``out`` (B, A, 2)."""
    pref = np.empty_like(position)
    _pref_velocity(position, goal, v_pref, rushing, cap, rush_speed, pref)
    orca_kernel_serial(position, velocity, radius, pref, max_speed, neighbor_dist, max_neighbors, compute,
                       perceived, ~rushing, group, params, geometry, links, tree, out)  # fmt: skip


@njit(cache=True)
def _rollout_orca(position, velocity, goal, v_pref, rushing, cap, rush_speed, radius, max_speed,
                  neighbor_dist, max_neighbors, compute, perceived, group, params, geometry, links, tree, dt,
                  out):  # pragma: no cover  # fmt: skip
    """Ground-truth ORCA rollout in one dispatch: ``out.shape[2]`` steps of preferred velocities, ORCA and
    p ← p + v·dt from (``position``, ``velocity``) (both modified), storing the human positions in ``out``
    (B, N, steps, 2). The same arithmetic as the per-step Python loop of :func:`rollout_truth`."""
    nxt = np.empty_like(velocity)
    for k in range(out.shape[2]):
        _orca_velocities(position, velocity, goal, v_pref, rushing, cap, rush_speed, radius, max_speed,
                         neighbor_dist, max_neighbors, compute, perceived, group, params, geometry, links,
                         tree, nxt)  # fmt: skip
        velocity, nxt = nxt, velocity
        _integrate_store(position, velocity, dt, out, k)


@njit(cache=True)
def _step_orca_advance(position, velocity, goal, v_pref, rushing, cap, rush_speed, radius, max_speed,
                       neighbor_dist, max_neighbors, compute, perceived, group, params, geometry, links, tree,
                       robot_action, step_count, potential, path_length, stepping, dt, max_steps,
                       danger_distance, potential_factor, collision_penalty, success_reward, crowdnavpp,
                       discomfort, period, groups, reward, event, terminated, truncated, d_min, goal_change,
                       respawn_check, obstacle_edges, obstacle_starts):  # pragma: no cover  # fmt: skip
    """Steps 2–5 in one dispatch: :func:`_orca_velocities` then :func:`_advance` (same results as the two
    calls; used when no human is API-driven). Returns ``n_check``."""
    new_velocity = np.empty_like(position)
    _orca_velocities(position, velocity, goal, v_pref, rushing, cap, rush_speed, radius, max_speed,
                     neighbor_dist, max_neighbors, compute, perceived, group, params, geometry, links, tree,
                     new_velocity)  # fmt: skip
    return _advance(position, velocity, new_velocity, robot_action, goal, radius, step_count, potential,
                    path_length, stepping, dt, max_steps, danger_distance, potential_factor,
                    collision_penalty, success_reward, crowdnavpp, discomfort, period, groups, reward, event,
                    terminated, truncated, d_min, goal_change, respawn_check, obstacle_edges,
                    obstacle_starts)  # fmt: skip


@njit(cache=True)
def _cost_finish(position, radius, visible, predictions, conformal_radius, prediction_valid, kc, comfort,
                 scale, reward, terminated, truncated, episode_return, episode_cost, cost, cost_current,
                 cost_predicted, done):  # pragma: no cover  # fmt: skip
    """:func:`_cost_depths` (the cost module's kernel on the state's slices) then :func:`_finish`, in one
    dispatch (same results)."""
    B = position.shape[0]
    current = np.empty(B)
    predicted = np.empty(B)
    _cost_intrusion(position[:, -1], radius[:, -1], position[:, :-1], radius[:, :-1], visible,
                    predictions[:, :, :kc], conformal_radius[:, :, :kc], prediction_valid, comfort, current,
                    predicted)  # fmt: skip
    _finish(reward, current, predicted, scale, terminated, truncated, episode_return, episode_cost, cost,
            cost_current, cost_predicted, done)  # fmt: skip


@njit(cache=True)
def _sense_cost_fill(position, radius, sensor_range, visible,
                     past_predictions, past_radius, past_valid, delta, weights, index, gammas, alpha, sigma,
                     eta, loss_seed, do_update, uniforms, history, history_mask, scores, score_valid, covered,
                     dt, predictions, prediction_valid, mode_mean, lo, hi, conformal_radius,
                     kc, comfort, scale, reward, terminated, truncated, episode_return, episode_cost, cost,
                     cost_current, cost_predicted, done, velocity, goal, v_pref, n_obs, pad,
                     obs):  # pragma: no cover  # fmt: skip
    """Step 7 of the common case in one dispatch: :func:`_visibility`, the uncertainty pipeline's CV step
    (``_observe_cv_fused``, arguments from ``UncertaintyPipeline._cv_args``), :func:`_cost_finish` and, when
    ``obs`` has B rows, the flat observation (``observation._fill_observation``). Same results as the calls
    one by one."""
    _visibility(position, radius, sensor_range, visible)
    humans = np.ascontiguousarray(position[:, :-1])
    _observe_cv_fused(humans, visible, past_predictions, past_radius, past_valid, delta, weights, index,
                      gammas, alpha, sigma, eta, loss_seed, do_update, uniforms, history, history_mask,
                      scores, score_valid, covered, dt, predictions, prediction_valid, mode_mean, lo, hi,
                      conformal_radius)  # fmt: skip
    _cost_finish(position, radius, visible, predictions, conformal_radius, prediction_valid, kc, comfort,
                 scale, reward, terminated, truncated, episode_return, episode_cost, cost, cost_current,
                 cost_predicted, done)  # fmt: skip
    if obs.shape[0] == position.shape[0]:
        _fill_observation(position, velocity, goal, radius, v_pref, visible, predictions, prediction_valid,
                          conformal_radius, n_obs, pad, obs)  # fmt: skip


_ONES: dict[int, np.ndarray] = {}


def _all_stepping(B: int) -> np.ndarray:
    """A shared, read-only (B,) True array (``stepping`` when no env resets)."""
    ones = _ONES.get(B)
    if ones is None:
        ones = np.ones(B, bool)
        ones.flags.writeable = False
        if len(_ONES) > 64:
            _ONES.clear()
        _ONES[B] = ones
    return ones


@njit(cache=True)
def _any_arrived(position, goal, radius, b):  # pragma: no cover
    """Some human of env b is within its radius of its goal (the respawn test of :mod:`scenarios`)."""
    for h in range(radius.shape[1] - 1):
        gx = goal[b, h, 0] - position[b, h, 0]
        gy = goal[b, h, 1] - position[b, h, 1]
        if gx * gx + gy * gy < radius[b, h] * radius[b, h]:
            return True
    return False


@njit(cache=True)
def _advance(position, velocity, new_velocity, robot_action, goal, radius, step_count, potential, path_length,
             stepping, dt, max_steps, danger_distance, potential_factor, collision_penalty, success_reward,
             crowdnavpp, discomfort, period, groups, reward, event, terminated, truncated, d_min, goal_change,
             respawn_check, obstacle_edges, obstacle_starts):  # fmt: skip
    """Steps 3–5 for every env in place: integrate, collision/goal tests, reward, potential, event.

    ``new_velocity`` (B, A, 2) are the human velocities; the robot's (slot N) is ``robot_action`` (B, 2).
    Fills the (B,) outputs reward, event, terminated, truncated, d_min, goal_change, respawn_check (allocated
    by the caller: arrays allocated in Numba cost more to return) and returns ``n_check``, the number of envs
    with ``respawn_check``. ``goal_change[b]``: a stepping env at a multiple of the goal-change period;
    ``respawn_check[b]``: a stepping env where some human reached its goal (always for groups: their test is
    on centroids) or whose goals change. ``obstacle_edges`` / ``obstacle_starts``
    (:func:`crowdgrid.envs.scenarios.obstacle_arrays`): the robot colliding with a static obstacle (centre
    inside a polygon or within r_r of an edge) is a collision too; ``d_min`` stays the human edge distance.
    """
    B, A = radius.shape
    N = A - 1
    n_check = 0
    for b in range(B):
        rx0 = position[b, N, 0]
        ry0 = position[b, N, 1]
        new_velocity[b, N, 0] = robot_action[b, 0]
        new_velocity[b, N, 1] = robot_action[b, 1]
        for a in range(A):
            velocity[b, a, 0] = new_velocity[b, a, 0]
            velocity[b, a, 1] = new_velocity[b, a, 1]
            position[b, a, 0] += new_velocity[b, a, 0] * dt
            position[b, a, 1] += new_velocity[b, a, 1] * dt
        step_count[b] += 1
        rx = position[b, N, 0]
        ry = position[b, N, 1]
        path_length[b] += math.sqrt((rx - rx0) ** 2 + (ry - ry0) ** 2)
        dmin = np.inf
        arr = False
        for h in range(N):
            e = (
                math.sqrt((position[b, h, 0] - rx) ** 2 + (position[b, h, 1] - ry) ** 2)
                - radius[b, h]
                - radius[b, N]
            )
            if e < dmin:
                dmin = e
            gx = goal[b, h, 0] - position[b, h, 0]
            gy = goal[b, h, 1] - position[b, h, 1]
            if gx * gx + gy * gy < radius[b, h] * radius[b, h]:
                arr = True
        goal_change[b] = False
        respawn_check[b] = False
        if stepping[b]:
            goal_change[b] = period > 0 and step_count[b] % period == 0
            respawn_check[b] = groups or arr or goal_change[b]
            if respawn_check[b]:
                n_check += 1
        d_min[b] = dmin
        gd = math.sqrt((rx - goal[b, N, 0]) ** 2 + (ry - goal[b, N, 1]) ** 2)
        collision = dmin < 0.0
        if obstacle_edges.shape[0] > 0 and not collision:
            collision = obstacle_distance(rx, ry, obstacle_edges, obstacle_starts) < radius[b, N]
        success = gd < radius[b, N] and not collision
        danger = dmin < danger_distance and not collision and not success
        terminated[b] = collision or success
        truncated[b] = step_count[b] >= max_steps and not terminated[b]
        if collision:
            reward[b] = collision_penalty
            event[b] = 4
        elif success:
            reward[b] = success_reward
            event[b] = 3
        elif danger:
            reward[b] = (dmin - danger_distance) * discomfort * dt if crowdnavpp else 0.0
            event[b] = 2 if truncated[b] else 1
        else:
            reward[b] = potential_factor * (potential[b] - gd)
            potential[b] = gd
            event[b] = 2 if truncated[b] else 0
    return n_check


def human_velocities(
    config: CrowdConfig,
    position: np.ndarray,
    velocity: np.ndarray,
    goal: np.ndarray,
    radius: np.ndarray,
    v_pref: np.ndarray,
    max_speed: np.ndarray,
    neighbor_dist: np.ndarray,
    rushing: np.ndarray,
    group: np.ndarray,
    formation_offset: np.ndarray,
    compute: np.ndarray,
    perceived: np.ndarray,
    max_neighbors: np.ndarray,
) -> np.ndarray:
    """New velocities (B, A, 2) of all agents from the state at t (rows with ``compute=False`` unchanged).

    ORCA (§6.1) with groups (§6.3) and rushing humans (§6.4), or social force (§6.2) (with the Moussaïd
    group terms for ``group_model="moussaid"``), via the kernels of
    :mod:`crowdgrid.agents.orca` / :mod:`crowdgrid.agents.social_force`.
    """
    if config.human_model == "orca":
        pref = np.empty_like(position)
        cap = config.human_pref_speed_cap
        _pref_velocity(position, goal, v_pref, rushing, -1.0 if cap is None else float(cap),
                       float(config.rushing_speed), pref)  # fmt: skip
        if config.groups:
            cap = -1.0 if config.human_pref_speed_cap is None else float(config.human_pref_speed_cap)
            formation_velocities(
                position,
                goal,
                radius,
                group,
                v_pref,
                cap,
                config.group_gain,
                config.group_spacing,
                pref,
                max_speed,
            )
        return _orca_call(config)(
            position, velocity, radius, pref, max_speed, neighbor_dist, max_neighbors, compute, perceived,
            ~rushing, group,
        )  # fmt: skip
    edges, starts = obstacle_arrays(config)
    if config.groups and config.group_model == "moussaid":
        from crowdgrid.agents.social_force import social_force_group_step

        return social_force_group_step(
            position, velocity, radius, goal, v_pref, compute, perceived, group, dt=config.dt,
            obstacle_edges=edges, obstacle_starts=starts,
        )  # fmt: skip
    return _kernel("sf")(
        position, velocity, radius, goal, v_pref, compute, perceived, dt=config.dt, model=config.human_model,
        obstacle_edges=edges, obstacle_starts=starts,
    )  # fmt: skip


def _state_velocities(state: CrowdState) -> np.ndarray:
    s = state
    return human_velocities(
        s.config, s.position, s.velocity, s.goal, s.radius, s.v_pref, s.max_speed, s.neighbor_dist,
        s.rushing, s.group, s.formation_offset, s.compute, s.perceived, s.max_neighbors,
    )  # fmt: skip


@njit(cache=True)
def _integrate_store(position, velocity, dt, out, k):  # pragma: no cover
    """p ← p + v·dt for every agent, then out[:, :, k] = the N human positions (as the numpy statements)."""
    B, A = velocity.shape[0], velocity.shape[1]
    N = out.shape[1]
    for b in range(B):
        for a in range(A):
            position[b, a, 0] += velocity[b, a, 0] * dt
            position[b, a, 1] += velocity[b, a, 1] * dt
            if a < N:
                out[b, a, k, 0] = position[b, a, 0]
                out[b, a, k, 1] = position[b, a, 1]


def rollout_truth(state: CrowdState, steps: int = ITR_STEPS) -> np.ndarray:
    """Ground-truth future human positions (B, N, steps, 2) [m], rolled out with the active human model.

    From the current (returned) state, with no goal changes or respawns; the robot keeps its current velocity
    (it only matters when ``robot_visible``: otherwise the humans do not perceive it). API-driven humans keep
    their velocity too. Used by the ``truth`` predictor and the ITR metric (spec §5). ``state`` is unchanged.
    """
    s = state
    N = s.num_humans
    out = np.empty((s.num_envs, N, steps, 2))
    if N == 0 or steps == 0:
        return out
    position = s.position.copy()
    velocity = s.velocity.copy()
    plan = _plan(s.config)
    args = plan.orca_args
    if plan.orca and args is not None and not ORCA_PRANGE:  # the whole rollout in one Numba call
        _rollout_orca(
            position, velocity, s.goal, s.v_pref, s.rushing, plan.cap, plan.rushing_speed, s.radius,
            s.max_speed, s.neighbor_dist, s.max_neighbors, s.compute, s.perceived, s.group, args[0], args[1],
            args[2], args[3], plan.dt, out,
        )  # fmt: skip
        return out
    if plan.orca:  # lean loop: preferred velocities + the ORCA kernel, one fused integrate-and-store pass
        pref = np.empty_like(position)
        yields = ~s.rushing
        for k in range(steps):
            _pref_velocity(position, s.goal, s.v_pref, s.rushing, plan.cap, plan.rushing_speed, pref)
            velocity = plan.orca_fn(
                position, velocity, s.radius, pref, s.max_speed, s.neighbor_dist, s.max_neighbors, s.compute,
                s.perceived, yields, s.group,
            )  # fmt: skip
            _integrate_store(position, velocity, plan.dt, out, k)
        return out
    max_speed = s.max_speed.copy()
    dt = s.config.dt
    for k in range(steps):
        velocity = human_velocities(
            s.config, position, velocity, s.goal, s.radius, s.v_pref, max_speed, s.neighbor_dist, s.rushing,
            s.group, s.formation_offset, s.compute, s.perceived, s.max_neighbors,
        )  # fmt: skip
        position += velocity * dt
        out[:, :, k] = position[:, :N]
    return out


# ----------------------------------------------------------------------------------------------------------
def _edge_distance(state: CrowdState) -> np.ndarray:
    """(B, N) [m] ‖p_r − p_h‖ − r_r − r_h."""
    rel = state.position[:, :-1] - state.position[:, -1:]
    d = np.sqrt(rel[..., 0] ** 2 + rel[..., 1] ** 2)
    return d - state.radius[:, :-1] - state.radius[:, -1:]


@njit(cache=True)
def _visibility(position, radius, sensor_range, out):  # pragma: no cover
    """out[b, h] = ‖p_h − p_r‖ − r_h − r_r ≤ sensor_range (edge to edge)."""
    B, A = radius.shape
    N = A - 1
    for b in range(B):
        for h in range(N):
            dx = position[b, h, 0] - position[b, N, 0]
            dy = position[b, h, 1] - position[b, N, 1]
            out[b, h] = math.sqrt(dx * dx + dy * dy) - radius[b, h] - radius[b, N] <= sensor_range


def _sense(
    state: CrowdState, uncertainty_rng: np.random.Generator, need_truth: bool, plan: _Plan | None = None
) -> np.ndarray | None:
    """Step 7: visibility, predictions + conformal radii. Returns the ground-truth rollout if computed."""
    cfg = state.config
    if plan is None:
        plan = _plan(cfg)
    _visibility(state.position, state.radius, plan.sensor_range, state.visible)
    truth = rollout_truth(state, max(cfg.predict_steps, ITR_STEPS)) if need_truth else None
    pipe = state.uncertainty
    K = plan.obs_steps
    if pipe is not None:
        if plan.cv_fast:
            pipe._observe_cv(np.ascontiguousarray(state.position[:, :-1]), state.visible, uncertainty_rng)
        else:
            t = truth[:, :, : cfg.predict_steps] if cfg.predictor == "truth" else None
            pipe.observe(state.human_position, state.visible, uncertainty_rng, truth=t)
        if K:  # references, not copies (deepcopy keeps the aliasing with the pipeline's own state)
            state.predictions = pipe.predictions
            state.conformal_radius = pipe.radius
        state.prediction_valid = pipe.prediction_valid
    else:  # fallback while the uncertainty module is missing: predictions = current position, radii 0
        if K:
            state.predictions[...] = state.human_position[:, :, None, :]
            state.conformal_radius[...] = 0.0
        state.prediction_valid[...] = False
    return truth


def _intrusion_kernel():
    """The cost module's Numba kernel (``_intrusion``) for the hot path, or None (use intrusion_cost)."""
    try:
        from crowdgrid.envs.cost import _intrusion
    except ImportError:  # pragma: no cover - renamed/removed: fall back to intrusion_cost
        return None
    return _intrusion


_COST_KERNEL: list = []


def _cost_depths(state: CrowdState, plan: _Plan) -> tuple[np.ndarray, np.ndarray] | None:
    """Intrusion depths [m] (current, predicted), each (B,), from the cost module's kernel called directly
    (the state's arrays are well-typed by construction: no argument checks or contiguous copies); None if
    that kernel is unavailable or the config's cost parameters would fail ``intrusion_cost``'s checks."""
    if not _COST_KERNEL:
        _COST_KERNEL.append(_intrusion_kernel())
    kernel = _COST_KERNEL[0]
    if kernel is None or not (plan.cost_factor >= 0 and plan.dt > 0 and plan.cost_comfort >= 0):
        return None
    B = state.position.shape[0]
    kc = plan.cost_steps
    current = np.empty(B)
    predicted = np.empty(B)
    position, radius = state.position, state.radius
    kernel(position[:, -1], radius[:, -1], position[:, :-1], radius[:, :-1], state.visible,
           state.predictions[:, :, :kc], state.conformal_radius[:, :, :kc], state.prediction_valid,
           plan.cost_comfort, current, predicted)  # fmt: skip
    return current, predicted


@njit(cache=True)
def _finish(reward, current, predicted, scale, terminated, truncated, episode_return, episode_cost, cost,
            cost_current, cost_predicted, done):  # fmt: skip  # pragma: no cover
    """Cost = max(scale·current, scale·predicted) (as ``np.maximum``), episode sums, done (one pass)."""
    for b in range(reward.shape[0]):
        cc = current[b] * scale
        cp = predicted[b] * scale
        cost_current[b] = cc
        cost_predicted[b] = cp
        c = cc if (cc >= cp or cc != cc) else cp
        cost[b] = c
        episode_return[b] += reward[b]
        episode_cost[b] += c
        done[b] = terminated[b] or truncated[b]


def _cost(
    state: CrowdState, plan: _Plan | None = None, depths: tuple[np.ndarray, np.ndarray] | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step 7 cost (cost, cost_current, cost_predicted), each (B,): ``intrusion_cost`` of the post-step
    state, via :func:`_cost_depths` when possible (``depths``: its result, if already computed)."""
    cfg = state.config
    if plan is None:
        plan = _plan(cfg)
    B = state.num_envs
    kc = plan.cost_steps
    if depths is None:
        depths = _cost_depths(state, plan)
    if depths is not None:
        cost_current = depths[0] * plan.cost_scale
        cost_predicted = depths[1] * plan.cost_scale
        return np.maximum(cost_current, cost_predicted), cost_current, cost_predicted
    fn = _intrusion_cost()
    if fn is None:  # pragma: no cover
        z = np.zeros(B)
        return z, z.copy(), z.copy()
    return fn(
        state.robot_position,
        state.robot_radius,
        state.human_position,
        state.human_radius,
        state.visible,
        state.predictions[:, :, :kc],
        state.conformal_radius[:, :, :kc],
        state.prediction_valid,
        comfort=cfg.cost_comfort,
        factor=cfg.cost_factor,
        dt=cfg.dt,
    )


def _crowdnavpp_prediction_penalty(state: CrowdState) -> np.ndarray:
    """CrowdNav++'s term: min over visible h and k of −20/2^{k+1} if ‖p_r − p̂_{h,k}‖ < r_r + 0.3 m."""
    cfg = state.config
    K = cfg.obs_steps
    if K == 0 or state.num_humans == 0:
        return np.zeros(state.num_envs)
    rel = state.predictions - state.robot_position[:, None, None, :]
    hit = (
        np.sqrt(rel[..., 0] ** 2 + rel[..., 1] ** 2)
        < state.robot_radius[:, None, None] + _CROWDNAVPP_HUMAN_RADIUS
    )
    hit &= state.visible[:, :, None]
    penalties = cfg.collision_penalty / 2.0 ** np.arange(2, K + 2)  # (K,)
    return np.min(np.where(hit, penalties, 0.0), axis=(1, 2))


@njit(cache=True)
def _future_min_distance(position, truth, steps, out):  # pragma: no cover
    """out[b] = min over humans h and k < steps of ‖p_r − p^GT_{h,k}‖ [m] (inf without humans)."""
    B, A = position.shape[0], position.shape[1]
    N = A - 1
    K = min(steps, truth.shape[2])
    for b in range(B):
        rx = position[b, N, 0]
        ry = position[b, N, 1]
        m = np.inf
        for h in range(N):
            for k in range(K):
                dx = truth[b, h, k, 0] - rx
                dy = truth[b, h, k, 1] - ry
                d = math.sqrt(dx * dx + dy * dy)
                if d < m:
                    m = d
        out[b] = m


def _itr_probe(state: CrowdState, truth: np.ndarray) -> np.ndarray:
    """(B,) ITR probe min_{h,k≤5} ‖p_r − p^GT_{h,k}‖ [m] (inf without humans)."""
    out = np.empty(state.num_envs)
    _future_min_distance(state.position, truth, ITR_STEPS, out)
    return out


def _reset_counters(state: CrowdState, envs: np.ndarray) -> None:
    s = state
    s.step_count[envs] = 0
    d = s.position[envs, -1] - s.goal[envs, -1]
    s.potential[envs] = np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2)
    s.path_length[envs] = 0.0
    s.episode_return[envs] = 0.0
    s.episode_cost[envs] = 0.0
    s.intrusion_steps[envs] = 0
    s.intrusion_dist_sum[envs] = 0.0
    s.done[envs] = False


def _empty_result(state: CrowdState) -> StepResult:
    B, N = state.num_envs, state.num_humans
    return StepResult(
        reward=np.zeros(B),
        terminated=np.zeros(B, bool),
        truncated=np.zeros(B, bool),
        event=np.zeros(B, np.int8),
        cost=np.zeros(B),
        cost_current=np.zeros(B),
        cost_predicted=np.zeros(B),
        min_distance=np.full(B, np.inf),
        respawned=np.zeros((B, N), bool),
        was_reset=np.zeros(B, bool),
    )


def reset(
    state: CrowdState,
    rngs: list[np.random.Generator],
    envs: np.ndarray | None = None,
    uncertainty_rng: np.random.Generator | None = None,
) -> StepResult:
    """Reset the envs selected by ``envs`` ((B,) bool; None = all) and sense all envs (step 7).

    Only call it with a subset when the other envs have not been sensed since their last step (the
    vector env uses :func:`step` with ``reset_envs`` instead). Reset results carry zero reward and cost.
    """
    B = state.num_envs
    if len(rngs) != B:
        raise ValueError(f"need one generator per env: got {len(rngs)} for {B} envs")
    envs = np.ones(B, bool) if envs is None else np.asarray(envs, bool)
    urng = rngs[0] if uncertainty_rng is None else uncertainty_rng
    for b in np.flatnonzero(envs):
        scenarios.reset_env(state, int(b), rngs[b])
    _reset_counters(state, envs)
    if state.uncertainty is not None:
        state.uncertainty.reset(urng, envs)
    cfg = state.config
    truth = _sense(state, urng, cfg.metrics or cfg.predictor == "truth")
    res = _empty_result(state)
    res.min_distance = _edge_distance(state).min(axis=1, initial=np.inf)
    res.was_reset = envs.copy()
    if cfg.metrics and truth is not None:
        res.truth = truth[:, :, :ITR_STEPS]
        res.future_min_distance = _itr_probe(state, truth)
    return res


def refresh(state: CrowdState, uncertainty_rng: np.random.Generator) -> None:
    """After editing a state by hand: clear the predictor/DtACI history of every env and sense again.

    Also sets the potential Φ to the current goal distance. Used by tests and scripted scene set-ups.
    """
    if state.uncertainty is not None:
        state.uncertainty.reset(uncertainty_rng)
    d = state.robot_position - state.robot_goal
    state.potential[:] = np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2)
    _sense(state, uncertainty_rng, False)


@dataclass(slots=True, frozen=True)
class _Plan:
    """Per-config constants of :func:`step`, resolved once (config properties and imports cost per call)."""

    orca: bool  # ORCA without groups: preferred velocities + the kernel called directly
    orca_fn: object
    orca_args: tuple | None  # (params, geometry, links, tree) of the raw kernel, or None
    fused: bool  # steps 2-5 in one Numba call (ORCA without groups or API-driven humans, serial kernel)
    cost_fused: bool  # cost + episode sums in one Numba call (the cost module's kernel is available)
    cv_fast: bool  # the uncertainty pipeline's unchecked CV path (predictor "cv", K >= 1)
    tail_fused: bool  # step 7 (+ the flat observation) in one Numba call when no env resets or respawns
    cap: float  # preferred-speed cap [m/s] (<= 0: none)
    rushing_speed: float
    sensor_range: float
    dt: float
    max_steps: int
    danger_distance: float
    potential_factor: float
    collision_penalty: float
    success_reward: float
    crowdnavpp: bool
    discomfort: float
    period: int
    groups: bool
    need_truth: bool
    num_human_agents: int
    obs_steps: int
    cost_steps: int
    cost_comfort: float
    cost_scale: float  # factor·dt
    cost_factor: float
    obstacle_edges: np.ndarray  # (E, 4) [m] static obstacle edges (scenarios.obstacle_arrays)
    obstacle_starts: np.ndarray  # (P + 1,) int64 polygon edge ranges
    n_obs: int  # N_o, humans in the observation
    pad: float  # observation padding value
    no_obs: np.ndarray  # (0, flat_size) float32: "no observation requested" for _sense_cost_fill


_PLANS: dict[int, _Plan] = {}


def _plan(config: CrowdConfig) -> _Plan:
    entry = _PLANS.get(id(config))
    if entry is not None and entry[0] is config:
        return entry[1]
    cap = config.human_pref_speed_cap
    orca_args = _orca_kernel_args(config) if config.human_model == "orca" else None
    orca = config.human_model == "orca" and not config.groups
    cv_fast = config.predictor == "cv" and config.obs_steps > 0
    cost_fused = (
        _cost_intrusion is not None and config.cost_factor >= 0 and config.dt > 0 and config.cost_comfort >= 0
    )
    need_truth = bool(config.metrics or config.predictor == "truth")
    plan = _Plan(
        orca=config.human_model == "orca" and not config.groups,
        orca_fn=_orca_call(config) if config.human_model == "orca" else None,
        orca_args=orca_args,
        cv_fast=cv_fast,
        tail_fused=cv_fast and cost_fused and not need_truth and config.reward != "crowdnavpp",
        fused=orca and orca_args is not None and config.num_human_agents == 0,
        cost_fused=cost_fused,
        cap=-1.0 if cap is None else float(cap),
        rushing_speed=float(config.rushing_speed),
        sensor_range=float(config.sensor_range),
        dt=float(config.dt),
        max_steps=int(config.max_steps),
        danger_distance=float(config.danger_distance),
        potential_factor=float(config.potential_factor),
        collision_penalty=float(config.collision_penalty),
        success_reward=float(config.success_reward),
        crowdnavpp=config.reward == "crowdnavpp",
        discomfort=float(config.discomfort_factor),
        period=int(config.goal_change_period),
        groups=bool(config.groups),
        need_truth=need_truth,
        num_human_agents=int(config.num_human_agents),
        obs_steps=int(config.obs_steps),
        cost_steps=min(config.cost_predicted_steps, config.obs_steps),
        cost_comfort=float(config.cost_comfort),
        cost_scale=float(config.cost_factor) * float(config.dt),
        cost_factor=float(config.cost_factor),
        obstacle_edges=obstacle_arrays(config)[0],
        obstacle_starts=obstacle_arrays(config)[1],
        n_obs=int(config.max_observed_humans),
        pad=float(config.padding_value),
        no_obs=np.empty((0, config.flat_size), np.float32),
    )
    if len(_PLANS) > 64:  # bounded: sweeps create many configs
        _PLANS.clear()
    _PLANS[id(config)] = (config, plan)
    return plan


def step(
    state: CrowdState,
    actions: np.ndarray,
    rngs: list[np.random.Generator],
    *,
    reset_envs: np.ndarray | None = None,
    human_actions: np.ndarray | None = None,
    uncertainty_rng: np.random.Generator | None = None,
    obs_out: np.ndarray | None = None,
) -> StepResult:
    """Advance every env by one step (spec §2 order); envs in ``reset_envs`` are reset instead.

    Args:
        state: the batch state, modified in place.
        actions: (B, 2) robot velocity commands [m/s] ((2,) accepted for B = 1); norm-rescaled to v_pref.
        rngs: one generator per env.
        reset_envs: (B,) bool, envs to reset instead of step (NEXT_STEP auto-reset); their result rows are
            the reset ones (zero reward/cost, not terminated/truncated) and their actions are ignored.
        human_actions: (B, k, 2) velocity commands [m/s] of the API-driven humans 0..k-1
            (``num_human_agents = k``), norm-rescaled to their v_pref.
        uncertainty_rng: generator of the shared uncertainty pipeline (default ``rngs[0]``).
        obs_out: optional (B, flat_size) float32 array that receives ``flat_observation(state)`` of the new
            state (filled inside the step's last Numba call on the common path).
    """
    cfg = state.config
    plan = _plan(cfg)
    position = state.position
    B, A = state.radius.shape
    N = A - 1
    if len(rngs) != B:
        raise ValueError(f"need one generator per env: got {len(rngs)} for {B} envs")
    urng = rngs[0] if uncertainty_rng is None else uncertainty_rng
    any_reset = False
    if reset_envs is not None:
        resetting = np.asarray(reset_envs, bool)
        any_reset = bool(resetting.any())
    if any_reset:  # actions of envs being reset are ignored (they may be anything finite or not)
        stepping = ~resetting
        actions = np.array(actions, dtype=np.float64)
        if actions.shape == (B, 2):
            actions[resetting] = 0.0
    else:
        stepping = _all_stepping(B)
    # 1. action
    action = clip_actions(actions, state.robot_v_pref)
    reward, d_min = np.empty(B), np.empty(B)
    event = np.empty(B, np.int8)
    terminated, truncated = np.empty(B, bool), np.empty(B, bool)
    goal_change, respawn_check = np.empty(B, bool), np.empty(B, bool)
    # 2. human velocities from the state at t
    if plan.fused and not ORCA_PRANGE:  # 2.-5. in one Numba call
        a = plan.orca_args
        n_check = _step_orca_advance(
            position, state.velocity, state.goal, state.v_pref, state.rushing, plan.cap, plan.rushing_speed,
            state.radius, state.max_speed, state.neighbor_dist, state.max_neighbors, state.compute,
            state.perceived, state.group, a[0], a[1], a[2], a[3], action, state.step_count, state.potential,
            state.path_length, stepping, plan.dt, plan.max_steps, plan.danger_distance, plan.potential_factor,
            plan.collision_penalty, plan.success_reward, plan.crowdnavpp, plan.discomfort, plan.period,
            plan.groups, reward, event, terminated, truncated, d_min, goal_change, respawn_check,
            plan.obstacle_edges, plan.obstacle_starts,
        )  # fmt: skip
    else:
        n_check = _velocities_and_advance(
            state, plan, action, stepping, human_actions, reward, event, terminated, truncated, d_min,
            goal_change, respawn_check,
        )  # fmt: skip
    respawned = np.zeros((B, N), bool)
    if plan.tail_fused and TAIL_FUSED and not n_check and not any_reset and state.uncertainty is not None:
        # common case: no goal change, respawn or reset: step 7 (+ the observation) in one Numba call
        pipe = state.uncertainty
        cost, cost_current, cost_predicted = np.empty(B), np.empty(B), np.empty(B)
        done = np.empty(B, bool)
        _sense_cost_fill(
            position, state.radius, plan.sensor_range, state.visible, *pipe._cv_args(urng), plan.cost_steps,
            plan.cost_comfort, plan.cost_scale, reward, terminated, truncated, state.episode_return,
            state.episode_cost, cost, cost_current, cost_predicted, done, state.velocity, state.goal,
            state.v_pref, plan.n_obs, plan.pad, plan.no_obs if obs_out is None else obs_out,
        )  # fmt: skip
        state.predictions = pipe.predictions
        state.conformal_radius = pipe.radius
        state.prediction_valid = pipe.prediction_valid
        state.done = done
        return StepResult(reward, terminated, truncated, event, cost, cost_current, cost_predicted, d_min,
                          respawned, np.zeros(B, bool))  # fmt: skip
    # 6. goal changes, then respawns (skipped for envs being reset)
    if n_check:
        for b in np.flatnonzero(respawn_check):
            if goal_change[b]:
                scenarios.change_goals(state, int(b), rngs[b])
                # respawn only re-creates humans at their goal (no draws otherwise): skip the call if none is
                if not (plan.groups or _any_arrived(position, state.goal, state.radius, b)):
                    continue
            respawned[b] = scenarios.respawn(state, int(b), rngs[b])
        if state.uncertainty is not None and respawned.any():
            state.uncertainty.respawn(respawned)
    # auto-reset envs (their step above is discarded)
    if any_reset:
        for b in np.flatnonzero(resetting):
            scenarios.reset_env(state, int(b), rngs[b])
        _reset_counters(state, resetting)
        if state.uncertainty is not None:
            state.uncertainty.reset(urng, resetting)
    # 7. sense, predict, DtACI, cost, probes
    truth = _sense(state, urng, plan.need_truth, plan)
    if plan.crowdnavpp:
        reward = reward + _crowdnavpp_prediction_penalty(state)
    if plan.cost_fused and not any_reset:  # common case: cost, episode sums and done in one Numba pass
        cost, cost_current, cost_predicted = np.empty(B), np.empty(B), np.empty(B)
        done = np.empty(B, bool)
        _cost_finish(
            position, state.radius, state.visible, state.predictions, state.conformal_radius,
            state.prediction_valid, plan.cost_steps, plan.cost_comfort, plan.cost_scale, reward, terminated,
            truncated, state.episode_return, state.episode_cost, cost, cost_current, cost_predicted, done,
        )  # fmt: skip
        state.done = done
        res = StepResult(reward, terminated, truncated, event, cost, cost_current, cost_predicted, d_min,
                         respawned, np.zeros(B, bool))  # fmt: skip
        if truth is not None and cfg.metrics:
            _intrusion_probe(state, res, truth, stepping)
    else:
        depths = _cost_depths(state, plan)
        res = _finish_slow(state, plan, depths, reward, terminated, truncated, event, d_min, respawned, truth,
                           stepping, resetting if any_reset else None)  # fmt: skip
    if obs_out is not None:
        _fill_observation(state.position, state.velocity, state.goal, state.radius, state.v_pref,
                          state.visible, state.predictions, state.prediction_valid, state.conformal_radius,
                          plan.n_obs, plan.pad, obs_out)  # fmt: skip
    return res


def _velocities_and_advance(state, plan, action, stepping, human_actions, reward, event, terminated,
                            truncated, d_min, goal_change, respawn_check) -> int:  # fmt: skip
    """Steps 2–5 outside the fused path (social force, groups, API-driven humans, ``prange`` ORCA)."""
    position = state.position
    B = position.shape[0]
    if plan.orca and plan.orca_args is not None and not ORCA_PRANGE:
        new_velocity = np.empty_like(position)
        a = plan.orca_args
        _orca_velocities(
            position, state.velocity, state.goal, state.v_pref, state.rushing, plan.cap, plan.rushing_speed,
            state.radius, state.max_speed, state.neighbor_dist, state.max_neighbors, state.compute,
            state.perceived, state.group, a[0], a[1], a[2], a[3], new_velocity,
        )  # fmt: skip
    elif plan.orca:
        pref = np.empty_like(position)
        _pref_velocity(position, state.goal, state.v_pref, state.rushing, plan.cap, plan.rushing_speed, pref)
        new_velocity = plan.orca_fn(
            position, state.velocity, state.radius, pref, state.max_speed, state.neighbor_dist,
            state.max_neighbors, state.compute, state.perceived, ~state.rushing, state.group,
        )  # fmt: skip
    else:
        new_velocity = _state_velocities(state)
    k = plan.num_human_agents
    if k:
        if human_actions is None:
            raise ValueError(f"human_actions of shape {(B, k, 2)} is required with num_human_agents={k}")
        ha = np.asarray(human_actions, dtype=np.float64)
        if ha.shape != (B, k, 2):
            raise ValueError(f"human_actions must have shape {(B, k, 2)}, got {ha.shape}")
        if not np.isfinite(ha).all():
            raise ValueError("human actions must be finite")
        sp = np.sqrt(ha[..., 0] ** 2 + ha[..., 1] ** 2)
        vp = state.v_pref[:, :k]
        scale = np.where(sp > vp, vp / np.where(sp > 0, sp, 1.0), 1.0)
        new_velocity[:, :k] = ha * scale[..., None]
    # 3.-5. integrate, tests, reward (one Numba pass; it also sets the robot's new velocity to the action)
    return _advance(
        position, state.velocity, new_velocity, action, state.goal, state.radius, state.step_count,
        state.potential, state.path_length, stepping, plan.dt, plan.max_steps, plan.danger_distance,
        plan.potential_factor, plan.collision_penalty, plan.success_reward, plan.crowdnavpp,
        plan.discomfort, plan.period, plan.groups, reward, event, terminated, truncated, d_min, goal_change,
        respawn_check, plan.obstacle_edges, plan.obstacle_starts,
    )  # fmt: skip


def _finish_slow(state, plan, depths, reward, terminated, truncated, event, d_min, respawned, truth, stepping,
                 resetting) -> StepResult:  # fmt: skip
    """Step 7's cost and the result on steps with auto-resets (or without the fused cost kernel)."""
    cfg = state.config
    B = state.num_envs
    any_reset = resetting is not None
    if depths is not None and not any_reset:
        cost, cost_current, cost_predicted = np.empty(B), np.empty(B), np.empty(B)
        done = np.empty(B, bool)
        _finish(reward, depths[0], depths[1], plan.cost_scale, terminated, truncated, state.episode_return,
                state.episode_cost, cost, cost_current, cost_predicted, done)  # fmt: skip
        state.done = done
        res = StepResult(reward, terminated, truncated, event, cost, cost_current, cost_predicted, d_min,
                         respawned, np.zeros(B, bool))  # fmt: skip
        if truth is not None and cfg.metrics:
            _intrusion_probe(state, res, truth, stepping)
        return res
    cost, cost_current, cost_predicted = _cost(state, plan, depths)
    if any_reset:
        terminated &= stepping
        truncated &= stepping
        reward = np.where(stepping, reward, 0.0)
        event = np.where(stepping, event, EVENT_NONE).astype(np.int8)
        d_min = np.where(stepping, d_min, _edge_distance(state).min(axis=1, initial=np.inf))
        for arr in (cost, cost_current, cost_predicted):
            arr[resetting] = 0.0
    else:
        resetting = np.zeros(B, bool)
    res = StepResult(
        reward=reward,
        terminated=terminated,
        truncated=truncated,
        event=event,
        cost=cost,
        cost_current=cost_current,
        cost_predicted=cost_predicted,
        min_distance=d_min,
        respawned=respawned,
        was_reset=resetting,
    )
    state.episode_return += reward
    state.episode_cost += cost
    state.done = terminated | truncated
    if truth is not None and cfg.metrics:
        _intrusion_probe(state, res, truth, stepping)
    return res


def _intrusion_probe(state: CrowdState, res: StepResult, truth: np.ndarray, stepping: np.ndarray) -> None:
    """ITR bookkeeping (metrics=True): probe distance, intrusion steps and distance sums, result fields."""
    fmd = _itr_probe(state, truth)
    intr = stepping & ~state.done & (fmd < ITR_DISTANCE)
    state.intrusion_steps += intr
    state.intrusion_dist_sum += np.where(intr, fmd, 0.0)
    res.truth = truth[:, :, :ITR_STEPS]
    res.future_min_distance = fmd
