"""Hand-made world views and observations for the seed-baseline planner tests."""

from __future__ import annotations

import numpy as np

from crowdgrid.agents.protocols import WorldView


def world(
    humans=(),
    velocities=None,
    *,
    robot=(-3.0, 0.0),
    goal=(3.0, 0.0),
    robot_velocity=(0.0, 0.0),
    radius=0.3,
    v_pref=1.0,
    dt=0.25,
    visible=None,
):
    """A WorldView with humans at ``humans`` (n, 2) moving at ``velocities`` (default 0)."""
    hp = np.asarray(humans, dtype=float).reshape(-1, 2)
    hv = np.zeros_like(hp) if velocities is None else np.asarray(velocities, dtype=float).reshape(-1, 2)
    n = hp.shape[0]
    return WorldView(
        robot_position=np.array(robot, dtype=float),
        robot_velocity=np.array(robot_velocity, dtype=float),
        robot_radius=0.3,
        robot_goal=np.array(goal, dtype=float),
        robot_v_pref=v_pref,
        human_position=hp,
        human_velocity=hv,
        human_radius=np.full(n, radius),
        human_visible=np.ones(n, dtype=bool) if visible is None else np.asarray(visible, dtype=bool),
        dt=dt,
    )


def observation(w: WorldView, k: int = 5, max_humans: int = 20, conformal: float = 0.1):
    """The env's Dict observation for ``w``: CV predictions and radii ``conformal·k`` (visible humans)."""
    rp = np.asarray(w.robot_position)
    idx = np.flatnonzero(w.human_visible)
    order = idx[np.argsort(np.hypot(*(w.human_position[idx] - rp).T), kind="stable")][:max_humans]
    edges = np.full((max_humans, 2 * (k + 1)), 15.0, dtype=np.float32)
    scores = np.zeros((max_humans, k), dtype=np.float32)
    mask = np.zeros(max_humans, dtype=np.float32)
    steps = w.dt * np.arange(k + 1)
    for row, h in enumerate(order):
        traj = w.human_position[h] + steps[:, None] * w.human_velocity[h] - rp
        edges[row] = traj.reshape(-1)
        scores[row] = np.minimum(conformal * np.arange(1, k + 1), 1.0)
        mask[row] = 1.0
    return {
        "robot_node": np.array([[*rp, w.robot_radius, *w.robot_goal, w.robot_v_pref, np.pi / 2]], np.float32),
        "temporal_edges": np.asarray(w.robot_velocity, np.float32)[None],
        "spatial_edges": edges,
        "conformity_scores": scores,
        "visible_masks": mask,
        "detected_human_num": np.array([len(order)], np.float32),
    }


def rollout(planner, w: WorldView, steps: int, *, with_obs: bool = False):
    """Integrate the robot under ``planner`` (humans at constant velocity); returns the robot positions."""
    planner.reset(seed=0)
    path = [np.asarray(w.robot_position, float).copy()]
    for _ in range(steps):
        obs = observation(w) if with_obs else {}
        v = planner.act(obs, w)
        w = w._replace(
            robot_position=w.robot_position + v * w.dt,
            robot_velocity=np.asarray(v, float),
            human_position=w.human_position + w.human_velocity * w.dt,
        )
        path.append(w.robot_position.copy())
    return np.array(path), w
