"""Pure batched core of the crowd env: reset and step B envs at once (numpy + Numba; no PettingZoo/Gym/Ray).

The CrowdNav++ setting (Liu et al., ICRA 2023) as used by GenSafeNav (Yao et al., CoRL 2025). One call of
:func:`step` does, for every env (all tests on the post-step state; kernels in :mod:`.step_kernels`):

1. norm-rescale the robot action to v_pref (NaN/inf or a wrong shape raise ``ValueError``);
2. compute all human velocities synchronously from the state at t (ORCA, social force, groups);
3. integrate p ← p + v·dt, n ← n + 1;
4. test collision (∃h: ‖p_r − p_h‖ − r_r − r_h < 0) and success (‖p_r − g_r‖ < r_r); collision wins;
5. reward (first matching row): collision −20 / success +10 / danger (d_min < 0.25 m: 0 and Φ frozen) /
   otherwise 2(Φ − d), Φ ← d; ``reward="crowdnavpp"`` pays (d_min − 0.25)·10·dt on danger and adds the
   CrowdNav++ predicted-collision term (it pairs the robot position with the predictions of the same
   state, as CrowdNav++'s ``calc_reward`` does, so it is added after step 7);
6. goal changes (every 5 s), then respawns;
7. sense (visibility), update predictions + DtACI (the arrays ``state.uncertainty``, updated by the plan's
   :class:`crowdgrid.envs.uncertainty.UncertaintyPipeline`), cost (:func:`crowdgrid.envs.cost.intrusion_cost`)
   and, with ``metrics=True``, the ITR probe.

terminated = collision ∨ success; truncated = (n ≥ max_steps) ∧ ¬terminated (no timeout penalty).

Envs listed in ``reset_envs`` are reset instead of stepped (Gymnasium's NEXT_STEP auto-reset), so each env is
sensed exactly once per call. Every env draws from its own ``np.random.Generator`` (``rngs[b]``); the
uncertainty pipeline draws for the whole batch from ``uncertainty_rng`` (B = 1: the env's generator).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from crowdgrid.agents.groups import formation_velocities
from crowdgrid.agents.orca import orca_kernel_serial, orca_step_kernel
from crowdgrid.agents.social_force import social_force_group_step, social_force_step
from crowdgrid.envs.config import CrowdConfig
from crowdgrid.envs.cost import intrusion_kernel
from crowdgrid.envs.observation import fill_observation
from crowdgrid.envs.plan import Samplers, StepPlan, build_plan
from crowdgrid.envs.state import CrowdState, allocate_state
from crowdgrid.envs.step_kernels import (
    advance,
    any_arrived,
    combine_cost,
    cost_finish,
    finish,
    future_min_distance,
    integrate_store,
    orca_velocities,
    pref_velocity,
    rollout_orca,
    sense_cost_fill,
    step_orca_advance,
    visibility,
)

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
"""ITR intrusion threshold [m]: r_r + a fixed 0.3 m human radius (the reference's ITR)."""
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
    truth: np.ndarray | None = None  # (B, N, 5, 2) [m] ground-truth futures (metrics / "truth" predictor)
    future_min_distance: np.ndarray | None = None  # (B,) [m] ITR probe min_{h,k}‖p_r − p^GT‖ (metrics=True)


# ----------------------------------------------------------------------------------------------------------
# kernels
def agent_attributes(state: CrowdState) -> tuple:
    """The ``attrs`` argument of the ORCA and advance kernels: (goal, v_pref, rushing, radius, max_speed,
    neighbor_dist, max_neighbors, compute, perceived, group) of every agent (a plain tuple: Numba types it
    as fast as separate arguments, a NamedTuple about twice as slowly)."""
    s = state
    return (s.goal, s.v_pref, s.rushing, s.radius, s.max_speed, s.neighbor_dist, s.max_neighbors, s.compute,
            s.perceived, s.group)  # fmt: skip


def _orca_kernel(plan: StepPlan):
    """The raw ORCA kernel the plan selects (serial, or ``prange`` with ``orca_parallel``)."""
    return orca_step_kernel if plan.orca_parallel else orca_kernel_serial


def _orca(plan: StepPlan, position, velocity, radius, pref, max_speed, neighbor_dist, max_neighbors, compute,
          perceived, yields, group) -> np.ndarray:  # fmt: skip
    """New ORCA velocities (B, A, 2) from preferred velocities (inputs are well-typed by construction)."""
    params, geometry, links, tree = plan.orca_args
    out = np.empty_like(position)
    return _orca_kernel(plan)(
        position, velocity, radius, pref, max_speed, neighbor_dist, max_neighbors, compute, perceived, yields,
        group, params, geometry, links, tree, out,
    )  # fmt: skip


# ----------------------------------------------------------------------------------------------------------
def make_state(
    config: CrowdConfig, num_envs: int = 1, *, samplers: Samplers | None = None, **how
) -> CrowdState:
    """Allocate the state of ``num_envs`` envs (uncertainty arrays included) with its step plan (call
    :func:`reset` next). ``samplers`` (the scenario samplers) and ``how`` (``fused``, ``orca_parallel``: how
    the step runs) go to :func:`crowdgrid.envs.plan.build_plan`."""
    plan = build_plan(config, samplers=samplers, **how)
    state = allocate_state(config, num_envs, plan.uncertainty)
    state.compute[:, : config.num_human_agents] = False
    state.plan = plan
    return state


def plan_of(state: CrowdState) -> StepPlan:
    """``state.plan``, built with the defaults first if the state was allocated without one."""
    if state.plan is None:
        state.plan = build_plan(state.config)
    return state.plan


def set_plan(state: CrowdState, *, fused: bool | None = None, orca_parallel: bool | None = None) -> None:
    """Rebuild ``state.plan`` with other ``fused`` / ``orca_parallel`` choices (same results)."""
    plan = plan_of(state)
    state.plan = build_plan(
        state.config,
        fused=plan.fused if fused is None else fused,
        orca_parallel=plan.orca_parallel if orca_parallel is None else orca_parallel,
        samplers=plan.samplers,
    )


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
    *,
    plan: StepPlan | None = None,
) -> np.ndarray:
    """New velocities (B, A, 2) of all agents from the state at t (rows with ``compute=False`` unchanged).

    ORCA (RVO2 semantics) with groups and rushing humans, or social force (CrowdNav's or Helbing–Molnár's;
    with the Moussaïd group terms for ``group_model="moussaid"``), via the kernels of
    :mod:`crowdgrid.agents.orca` / :mod:`crowdgrid.agents.social_force`. ``plan``: the config's
    :class:`~crowdgrid.envs.plan.StepPlan` (built here when None).
    """
    if plan is None:
        plan = build_plan(config)
    if config.human_model == "orca":
        pref = np.empty_like(position)
        cap = config.human_pref_speed_cap
        pref_velocity(position, goal, v_pref, rushing, -1.0 if cap is None else float(cap),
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
        return _orca(
            plan, position, velocity, radius, pref, max_speed, neighbor_dist, max_neighbors, compute,
            perceived, ~rushing, group,
        )  # fmt: skip
    edges, starts = plan.obstacle_edges, plan.obstacle_starts
    if config.groups and config.group_model == "moussaid":
        return social_force_group_step(
            position, velocity, radius, goal, v_pref, compute, perceived, group, dt=config.dt,
            obstacle_edges=edges, obstacle_starts=starts,
        )  # fmt: skip
    return social_force_step(
        position, velocity, radius, goal, v_pref, compute, perceived, dt=config.dt, model=config.human_model,
        obstacle_edges=edges, obstacle_starts=starts,
    )  # fmt: skip


def _state_velocities(state: CrowdState) -> np.ndarray:
    s = state
    return human_velocities(
        s.config, s.position, s.velocity, s.goal, s.radius, s.v_pref, s.max_speed, s.neighbor_dist,
        s.rushing, s.group, s.formation_offset, s.compute, s.perceived, s.max_neighbors, plan=plan_of(s),
    )  # fmt: skip


def rollout_truth(state: CrowdState, steps: int = ITR_STEPS) -> np.ndarray:
    """Ground-truth future human positions (B, N, steps, 2) [m], rolled out with the active human model.

    From the current (returned) state, with no goal changes or respawns; the robot keeps its current velocity
    (it only matters when ``robot_visible``: otherwise the humans do not perceive it). API-driven humans keep
    their velocity too. Used by the ``truth`` predictor and the ITR metric. ``state`` is unchanged.
    """
    s = state
    N = s.num_humans
    out = np.empty((s.num_envs, N, steps, 2))
    if N == 0 or steps == 0:
        return out
    position = s.position.copy()
    velocity = s.velocity.copy()
    plan = plan_of(s)
    if plan.orca and plan.fused and not plan.orca_parallel:  # the whole rollout in one Numba call
        rollout_orca(position, velocity, agent_attributes(s), plan.orca_args, plan.consts, out)
        return out
    if plan.orca:  # lean loop: preferred velocities + the ORCA kernel, one fused integrate-and-store pass
        pref = np.empty_like(position)
        yields = ~s.rushing
        for k in range(steps):
            pref_velocity(position, s.goal, s.v_pref, s.rushing, plan.cap, plan.rushing_speed, pref)
            velocity = _orca(
                plan, position, velocity, s.radius, pref, s.max_speed, s.neighbor_dist, s.max_neighbors,
                s.compute, s.perceived, yields, s.group,
            )  # fmt: skip
            integrate_store(position, velocity, plan.dt, out, k)
        return out
    max_speed = s.max_speed.copy()
    dt = s.config.dt
    for k in range(steps):
        velocity = human_velocities(
            s.config, position, velocity, s.goal, s.radius, s.v_pref, max_speed, s.neighbor_dist, s.rushing,
            s.group, s.formation_offset, s.compute, s.perceived, s.max_neighbors, plan=plan,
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


def _sense(state: CrowdState, uncertainty_rng: np.random.Generator, need_truth: bool) -> np.ndarray | None:
    """Step 7: visibility, predictions + conformal radii. Returns the ground-truth rollout if computed."""
    cfg = state.config
    plan = plan_of(state)
    visibility(state.position, state.radius, plan.sensor_range, state.visible)
    truth = rollout_truth(state, max(cfg.predict_steps, ITR_STEPS)) if need_truth else None
    u = state.uncertainty  # writes state.predictions, prediction_valid and conformal_radius (its outputs)
    if plan.cv_fast:
        plan.uncertainty.observe_cv(u, np.ascontiguousarray(state.position[:, :-1]), state.visible,
                                    uncertainty_rng)  # fmt: skip
    else:
        t = truth[:, :, : cfg.predict_steps] if cfg.predictor == "truth" else None
        plan.uncertainty.observe(u, state.human_position, state.visible, uncertainty_rng, truth=t)
    return truth


def _cost_depths(state: CrowdState, plan: StepPlan) -> tuple[np.ndarray, np.ndarray]:
    """Intrusion depths [m] (current, predicted), each (B,), from the one cost kernel
    (:func:`crowdgrid.envs.cost.intrusion_kernel`) on the state's slices (well-typed by construction)."""
    B = state.position.shape[0]
    kc = plan.cost_steps
    current = np.empty(B)
    predicted = np.empty(B)
    position, radius = state.position, state.radius
    intrusion_kernel(position[:, -1], radius[:, -1], position[:, :-1], radius[:, :-1], state.visible,
                     state.predictions[:, :, :kc], state.conformal_radius[:, :, :kc], state.prediction_valid,
                     plan.cost_comfort, current, predicted)  # fmt: skip
    return current, predicted


def _cost(
    state: CrowdState, plan: StepPlan, depths: tuple[np.ndarray, np.ndarray] | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step 7 cost (cost, cost_current, cost_predicted), each (B,), of the post-step state (``depths``: the
    result of :func:`_cost_depths`, if already computed)."""
    current, predicted = _cost_depths(state, plan) if depths is None else depths
    B = current.shape[0]
    cost, cost_current, cost_predicted = np.empty(B), np.empty(B), np.empty(B)
    combine_cost(current, predicted, plan.cost_scale, cost, cost_current, cost_predicted)
    return cost, cost_current, cost_predicted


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


def _itr_probe(state: CrowdState, truth: np.ndarray) -> np.ndarray:
    """(B,) ITR probe min_{h,k≤5} ‖p_r − p^GT_{h,k}‖ [m] (inf without humans)."""
    out = np.empty(state.num_envs)
    future_min_distance(state.position, truth, ITR_STEPS, out)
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
    samplers = plan_of(state).samplers
    envs = np.ones(B, bool) if envs is None else np.asarray(envs, bool)
    urng = rngs[0] if uncertainty_rng is None else uncertainty_rng
    for b in np.flatnonzero(envs):
        samplers.reset_env(state, int(b), rngs[b])
    _reset_counters(state, envs)
    plan_of(state).uncertainty.reset(state.uncertainty, urng, envs)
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
    plan_of(state).uncertainty.reset(state.uncertainty, uncertainty_rng)
    d = state.robot_position - state.robot_goal
    state.potential[:] = np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2)
    _sense(state, uncertainty_rng, False)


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
    """Advance every env by one step (steps 1–7 of the module docstring); ``reset_envs`` are reset instead.

    Args:
        state: the batch state, modified in place.
        actions: (B, 2) robot velocity commands [m/s] ((2,) accepted for B = 1); norm-rescaled to v_pref.
        rngs: one generator per env.
        reset_envs: (B,) bool, envs to reset instead of step (NEXT_STEP auto-reset); their result rows are
            the reset ones (zero reward/cost, not terminated/truncated) and their actions are ignored.
        human_actions: (B, k, 2) velocity commands [m/s] of the API-driven humans 0..k-1
            (``num_human_agents = k``), norm-rescaled to their v_pref.
        uncertainty_rng: generator of the uncertainty pipeline's draws for the batch (default ``rngs[0]``).
        obs_out: optional (B, flat_size) float32 array that receives ``flat_observation(state)`` of the new
            state (filled inside the step's last Numba call on the common path).
    """
    cfg = state.config
    plan = plan_of(state)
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
    outs = (reward, event, terminated, truncated, d_min, goal_change, respawn_check)
    if plan.steps_fused:  # 2.-5. in one Numba call
        n_check = step_orca_advance(
            position, state.velocity, *agent_attributes(state), *plan.orca_args, plan.consts, action,
            state.step_count, state.potential, state.path_length, stepping, *outs, *plan.obstacles,
        )  # fmt: skip
    else:
        n_check = _velocities_and_advance(state, plan, action, stepping, human_actions, outs)
    respawned = np.zeros((B, N), bool)
    if plan.tail_fused and not n_check and not any_reset:
        # common case: no goal change, respawn or reset: step 7 (+ the observation) in one Numba call
        cost, cost_current, cost_predicted = np.empty(B), np.empty(B), np.empty(B)
        done = np.empty(B, bool)
        memory, gammas, uniforms, cv_consts = plan.uncertainty.cv_args(state.uncertainty, urng)
        sense_cost_fill(
            position, state.radius, state.visible, *memory, gammas, uniforms, cv_consts, plan.consts, reward,
            terminated, truncated, state.episode_return, state.episode_cost, cost, cost_current,
            cost_predicted, done, state.velocity, state.goal, state.v_pref,
            plan.no_obs if obs_out is None else obs_out,
        )  # fmt: skip
        state.done = done
        return StepResult(reward, terminated, truncated, event, cost, cost_current, cost_predicted, d_min,
                          respawned, np.zeros(B, bool))  # fmt: skip
    # 6. goal changes, then respawns (skipped for envs being reset)
    if n_check:
        for b in np.flatnonzero(respawn_check):
            if goal_change[b]:
                plan.samplers.change_goals(state, int(b), rngs[b])
                # respawn only re-creates humans at their goal (no draws otherwise): skip the call if none is
                if not (plan.groups or any_arrived(position, state.goal, state.radius, b)):
                    continue
            respawned[b] = plan.samplers.respawn(state, int(b), rngs[b])
        if respawned.any():
            plan.uncertainty.respawn(state.uncertainty, respawned)
    # auto-reset envs (their step above is discarded)
    if any_reset:
        for b in np.flatnonzero(resetting):
            plan.samplers.reset_env(state, int(b), rngs[b])
        _reset_counters(state, resetting)
        plan.uncertainty.reset(state.uncertainty, urng, resetting)
    # 7. sense, predict, DtACI, cost, probes
    truth = _sense(state, urng, plan.need_truth)
    if plan.crowdnavpp:
        reward = reward + _crowdnavpp_prediction_penalty(state)
    if plan.fused and not any_reset:  # common case: cost, episode sums and done in one Numba pass
        cost, cost_current, cost_predicted = np.empty(B), np.empty(B), np.empty(B)
        done = np.empty(B, bool)
        sensed = (state.visible, state.predictions, state.conformal_radius, state.prediction_valid)
        cost_finish(
            position, state.radius, sensed, plan.consts, reward, terminated, truncated,
            (state.episode_return, state.episode_cost), (cost, cost_current, cost_predicted, done),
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
        fill_observation(state.position, state.velocity, state.goal, state.radius, state.v_pref,
                          state.visible, state.predictions, state.prediction_valid, state.conformal_radius,
                          plan.n_obs, plan.pad, obs_out)  # fmt: skip
    return res


def _velocities_and_advance(state, plan, action, stepping, human_actions, outs) -> int:
    """Steps 2–5 outside the fused path (social force, groups, API-driven humans, ``prange`` ORCA)."""
    position = state.position
    B = position.shape[0]
    attrs = agent_attributes(state)
    if plan.orca and plan.fused and not plan.orca_parallel:
        new_velocity = np.empty_like(position)
        orca_velocities(position, state.velocity, attrs, plan.orca_args, plan.consts, new_velocity)
    elif plan.orca:
        pref = np.empty_like(position)
        pref_velocity(position, state.goal, state.v_pref, state.rushing, plan.cap, plan.rushing_speed, pref)
        new_velocity = _orca(
            plan, position, state.velocity, state.radius, pref, state.max_speed, state.neighbor_dist,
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
    counters = (state.step_count, state.potential, state.path_length)
    return advance(
        position,
        state.velocity,
        new_velocity,
        action,
        attrs,
        counters,
        stepping,
        plan.consts,
        outs,
        plan.obstacles,
    )


def _finish_slow(state, plan, depths, reward, terminated, truncated, event, d_min, respawned, truth, stepping,
                 resetting) -> StepResult:  # fmt: skip
    """Step 7's cost and the result on steps with auto-resets (or without the fused cost kernel)."""
    cfg = state.config
    B = state.num_envs
    any_reset = resetting is not None
    if depths is not None and not any_reset:
        cost, cost_current, cost_predicted = np.empty(B), np.empty(B), np.empty(B)
        done = np.empty(B, bool)
        sums = (state.episode_return, state.episode_cost)
        outs = (cost, cost_current, cost_predicted, done)
        finish(reward, depths[0], depths[1], plan.cost_scale, terminated, truncated, sums, outs)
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
