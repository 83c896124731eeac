"""Numba kernels of the crowd step (:mod:`crowdgrid.envs.sim` composes them; no Python objects inside).

The per-step kernels of the readable path (preferred velocities, integration and events, visibility, the
cost combine, the ITR probe) and the fused kernels built from them for the common case:
:func:`step_orca_advance` (steps 2–5 in one call), :func:`cost_finish` and :func:`sense_cost_fill` (step 7
and the flat observation in one call). Each fused kernel calls the readable kernels in the same order, so both
paths give bit-identical results (``tests/golden``'s parity test runs every golden case both ways).

Arguments come in groups: the step's scalars as one ``consts`` record (``StepPlan.consts``,
:data:`crowdgrid.envs.plan.STEP_CONSTS`) and related arrays as plain tuples unpacked at the top of each kernel
(``attrs`` of the agents, ``counters``, ``outs``, ``sums``, ``obstacles``, the pipeline's ``memory``).
Between jitted functions a tuple costs nothing; at the Python boundary Numba dispatches a tuple of arrays
about 1.5–2× as slowly as the same arrays passed one by one (a NamedTuple slower still), while a record array
costs what one array does. So the two kernels Python calls on every step of the common case,
:func:`step_orca_advance` and :func:`sense_cost_fill`, take their arrays one by one plus the ``consts``
record, and form the groups inside.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from crowdgrid.agents.orca import orca_kernel_serial
from crowdgrid.envs.cost import intrusion_kernel
from crowdgrid.envs.observation import fill_observation
from crowdgrid.envs.scenarios import obstacle_distance
from crowdgrid.envs.uncertainty import observe_cv_fused

__all__ = [
    "advance",
    "any_arrived",
    "combine_cost",
    "cost_finish",
    "finish",
    "future_min_distance",
    "integrate_store",
    "orca_velocities",
    "pref_velocity",
    "rollout_orca",
    "sense_cost_fill",
    "step_orca_advance",
    "visibility",
]


@njit(cache=True)
def pref_velocity(position, goal, v_pref, rushing, cap, rush_speed, out):  # pragma: no cover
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
def orca_velocities(position, velocity, attrs, orca, consts, out):  # pragma: no cover
    """:func:`pref_velocity` then the serial ORCA kernel (yields = ¬rushing) in one dispatch (same results
    as the two calls); fills ``out`` (B, A, 2).

    ``attrs``: the agents' (goal, v_pref, rushing, radius, max_speed, neighbor_dist, max_neighbors, compute,
    perceived, group) state arrays; ``orca``: the plan's ``orca_args`` (params, geometry, links, tree);
    ``consts``: the plan's :data:`~crowdgrid.envs.plan.STEP_CONSTS` record.
    """
    goal, v_pref, rushing, radius, max_speed, neighbor_dist, max_neighbors, compute, perceived, group = attrs
    params, geometry, links, tree = orca
    c = consts[0]
    pref = np.empty_like(position)
    pref_velocity(position, goal, v_pref, rushing, c.cap, c.rushing_speed, pref)
    orca_kernel_serial(position, velocity, radius, pref, max_speed, neighbor_dist, max_neighbors, compute,
                       perceived, ~rushing, group, params, geometry, links, tree, out)  # fmt: skip


@njit(cache=True)
def rollout_orca(position, velocity, attrs, orca, consts, out):  # pragma: no cover
    """Ground-truth ORCA rollout in one dispatch: ``out.shape[2]`` steps of preferred velocities, ORCA and
    p ← p + v·dt from (``position``, ``velocity``) (both modified), storing the human positions in ``out``
    (B, N, steps, 2). The same arithmetic as the per-step Python loop of :func:`rollout_truth`. Arguments as
    in :func:`orca_velocities`."""
    dt = consts[0].dt
    nxt = np.empty_like(velocity)
    for k in range(out.shape[2]):
        orca_velocities(position, velocity, attrs, orca, consts, nxt)
        velocity, nxt = nxt, velocity
        integrate_store(position, velocity, dt, out, k)


@njit(cache=True)
def step_orca_advance(position, velocity, goal, v_pref, rushing, radius, max_speed, neighbor_dist,
                      max_neighbors, compute, perceived, group, params, geometry, links, tree, consts,
                      robot_action, step_count, potential, path_length, stepping, reward, event, terminated,
                      truncated, d_min, goal_change, respawn_check, obstacle_edges,
                      obstacle_starts):  # pragma: no cover  # fmt: skip
    """Steps 2–5 in one dispatch: :func:`orca_velocities` then :func:`advance` (same results as the two
    calls; used when no human is API-driven). Returns ``n_check``. An entry point called from Python every
    step, so its arrays are separate arguments (Numba dispatches a tuple of arrays about twice as slowly as
    the same arrays one by one); the groups are formed here for the helpers."""
    attrs = (
        goal,
        v_pref,
        rushing,
        radius,
        max_speed,
        neighbor_dist,
        max_neighbors,
        compute,
        perceived,
        group,
    )
    new_velocity = np.empty_like(position)
    orca_velocities(position, velocity, attrs, (params, geometry, links, tree), consts, new_velocity)
    counters = (step_count, potential, path_length)
    outs = (reward, event, terminated, truncated, d_min, goal_change, respawn_check)
    obstacles = (obstacle_edges, obstacle_starts)
    return advance(
        position, velocity, new_velocity, robot_action, attrs, counters, stepping, consts, outs, obstacles
    )


@njit(cache=True)
def cost_finish(
    position, radius, sensed, consts, reward, terminated, truncated, sums, outs
):  # pragma: no cover
    """The cost module's kernel on the state's slices, then :func:`finish`, in one dispatch (same results).

    ``sensed``: (visible, predictions, conformal_radius, prediction_valid); ``sums``: (episode_return,
    episode_cost), updated; ``outs``: the (cost, cost_current, cost_predicted, done) outputs.
    """
    visible, predictions, conformal_radius, prediction_valid = sensed
    c = consts[0]
    kc = c.cost_steps
    B = position.shape[0]
    current = np.empty(B)
    predicted = np.empty(B)
    intrusion_kernel(position[:, -1], radius[:, -1], position[:, :-1], radius[:, :-1], visible,
                     predictions[:, :, :kc], conformal_radius[:, :, :kc], prediction_valid, c.cost_comfort,
                     current, predicted)  # fmt: skip
    finish(reward, current, predicted, c.cost_scale, terminated, truncated, sums, outs)


@njit(cache=True)
def sense_cost_fill(position, radius, visible, history, history_mask, past_predictions, past_radius,
                    past_valid, delta, weights, index, predictions, prediction_valid, conformal_radius,
                    scores, score_valid, covered, gammas, uniforms, cv_consts, consts, reward, terminated,
                    truncated, episode_return, episode_cost, cost, cost_current, cost_predicted, done,
                    velocity, goal, v_pref, obs):  # pragma: no cover  # fmt: skip
    """Step 7 of the common case in one dispatch: :func:`visibility`, the uncertainty pipeline's CV step
    (``observe_cv_fused``; the arrays of ``state.uncertainty`` in
    :meth:`~crowdgrid.envs.state.UncertaintyState.arrays` order, then ``UncertaintyPipeline.cv_args``'
    gammas, uniforms and consts), :func:`cost_finish` and, when ``obs`` has
    B rows, the flat observation (``observation.fill_observation``). Same results as the calls one by one.
    An entry point called from Python every step: separate array arguments, as :func:`step_orca_advance`."""
    memory = (history, history_mask, past_predictions, past_radius, past_valid, delta, weights, index,
              predictions, prediction_valid, conformal_radius, scores, score_valid, covered)  # fmt: skip
    c = consts[0]
    visibility(position, radius, c.sensor_range, visible)
    humans = np.ascontiguousarray(position[:, :-1])
    observe_cv_fused(humans, visible, memory, gammas, uniforms, cv_consts)
    sensed = (visible, predictions, conformal_radius, prediction_valid)
    sums = (episode_return, episode_cost)
    outs = (cost, cost_current, cost_predicted, done)
    cost_finish(position, radius, sensed, consts, reward, terminated, truncated, sums, outs)
    if obs.shape[0] == position.shape[0]:
        fill_observation(position, velocity, goal, radius, v_pref, visible, predictions, prediction_valid,
                         conformal_radius, c.n_obs, c.pad, obs)  # fmt: skip


@njit(cache=True)
def any_arrived(position, goal, radius, b):  # pragma: no cover
    """Some human of env b is within its radius of its goal (the respawn test of :mod:`scenarios`)."""
    for h in range(radius.shape[1] - 1):
        gx = goal[b, h, 0] - position[b, h, 0]
        gy = goal[b, h, 1] - position[b, h, 1]
        if gx * gx + gy * gy < radius[b, h] * radius[b, h]:
            return True
    return False


@njit(cache=True)
def advance(
    position, velocity, new_velocity, robot_action, attrs, counters, stepping, consts, outs, obstacles
):
    """Steps 3–5 for every env in place: integrate, collision/goal tests, reward, potential, event.

    ``new_velocity`` (B, A, 2) are the human velocities; the robot's (slot N) is ``robot_action`` (B, 2);
    ``attrs`` as in :func:`orca_velocities` (goal and radius are read).
    ``counters`` = (step_count, potential, path_length), updated. ``outs`` = the (B,) outputs (reward, event,
    terminated, truncated, d_min, goal_change, respawn_check), filled (allocated by the caller: arrays
    allocated in Numba cost more to return); returns ``n_check``, the number of envs with ``respawn_check``.
    ``goal_change[b]``: a stepping env at a multiple of the goal-change period; ``respawn_check[b]``: a
    stepping env where some human reached its goal (always for groups: their test is on centroids) or whose
    goals change. ``obstacles`` = (edges, starts) (:func:`crowdgrid.envs.scenarios.obstacle_arrays`): the
    robot colliding with a static obstacle (centre inside a polygon or within r_r of an edge) is a collision
    too; ``d_min`` stays the human edge distance. ``consts``: the plan's
    :data:`~crowdgrid.envs.plan.STEP_CONSTS` record.
    """
    goal, radius = attrs[0], attrs[3]
    step_count, potential, path_length = counters
    reward, event, terminated, truncated, d_min, goal_change, respawn_check = outs
    obstacle_edges, obstacle_starts = obstacles
    c = consts[0]
    dt, max_steps, danger_distance, potential_factor = (
        c.dt,
        c.max_steps,
        c.danger_distance,
        c.potential_factor,
    )
    collision_penalty, success_reward, crowdnavpp = c.collision_penalty, c.success_reward, c.crowdnavpp
    discomfort, period, groups = c.discomfort, c.period, c.groups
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


@njit(cache=True)
def integrate_store(position, velocity, dt, out, k):  # pragma: no cover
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


@njit(cache=True)
def visibility(position, radius, sensor_range, out):  # pragma: no cover
    """out[b, h] = ‖p_h − p_r‖ − r_h − r_r ≤ sensor_range (edge to edge)."""
    B, A = radius.shape
    N = A - 1
    for b in range(B):
        for h in range(N):
            dx = position[b, h, 0] - position[b, N, 0]
            dy = position[b, h, 1] - position[b, N, 1]
            out[b, h] = math.sqrt(dx * dx + dy * dy) - radius[b, h] - radius[b, N] <= sensor_range


@njit(cache=True)
def combine_cost(current, predicted, scale, cost, cost_current, cost_predicted):  # pragma: no cover
    """The step cost of every path: cost = max(scale·current, scale·predicted) (as ``np.maximum``)."""
    for b in range(current.shape[0]):
        cc = current[b] * scale
        cp = predicted[b] * scale
        cost_current[b] = cc
        cost_predicted[b] = cp
        cost[b] = cc if (cc >= cp or cc != cc) else cp


@njit(cache=True)
def finish(reward, current, predicted, scale, terminated, truncated, sums, outs):  # pragma: no cover
    """:func:`combine_cost`, then the episode sums and done (one pass). ``sums`` = (episode_return,
    episode_cost), updated; ``outs`` = the (cost, cost_current, cost_predicted, done) outputs."""
    episode_return, episode_cost = sums
    cost, cost_current, cost_predicted, done = outs
    combine_cost(current, predicted, scale, cost, cost_current, cost_predicted)
    for b in range(reward.shape[0]):
        episode_return[b] += reward[b]
        episode_cost[b] += cost[b]
        done[b] = terminated[b] or truncated[b]


@njit(cache=True)
def future_min_distance(position, truth, steps, out):  # pragma: no cover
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
