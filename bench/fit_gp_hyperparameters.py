"""Fit the IGP planners' GP hyperparameters offline on simulated ORCA tracks (marginal likelihood, L-BFGS).

Runs ``crowdgrid/CrowdNav-v0`` episodes with the ORCA reference robot, cuts every human track at respawns
and episode ends, and takes windows of ``history + horizon`` = 16 consecutive positions (8 observed, 8 to
predict, Δt = 0.25 s) every ``stride`` steps, relative to the position at the last observed step (τ = 0).
The robot's windows come from the ORCA robot's own tracks (the reference planner). For each agent class it
maximises the GP marginal likelihood over (ℓ, σ_m, σ_l, σ_n) with scipy's L-BFGS-B
(:func:`crowdgrid.agents.gp.fit_hyperparameters`), with σ_n bounded below by ``noise_floor`` (the simulator
is noiseless, so the unconstrained optimum drives σ_n to the bound anyway), and reports, on held-out windows
(the last 20 % of episodes), the 8-step ADE/FDE of the GP posterior mean from the 8 observed positions next
to constant velocity.

Output of the default run (30 episodes, 378 s on the loaded 2-core machine, mostly simulation)::

    HUMAN_GP: 5585 training windows, fit in 1.8 s, mean log-likelihood 67.17 nats/window
      HUMAN_GP = GPHyperparameters(length=2.436, sigma_m=0.335, sigma_l=0.4866, sigma_n=0.01)
      held out (1313 windows): GP mean ADE 0.140 m FDE 0.324 m; CV ADE 0.111 m FDE 0.257 m
    ROBOT_GP: 289 training windows, fit in 0.5 s, mean log-likelihood 60.86 nats/window
      ROBOT_GP = GPHyperparameters(length=2.35, sigma_m=0.4799, sigma_l=0.5232, sigma_n=0.01)
      held out (66 windows): GP mean ADE 0.319 m FDE 0.698 m; CV ADE 0.287 m FDE 0.636 m

The values it prints are stored as :data:`crowdgrid.agents.gp.HUMAN_GP` and
:data:`~crowdgrid.agents.gp.ROBOT_GP`.

Usage::

    nice -n 19 python bench/fit_gp_hyperparameters.py                 # 30 episodes (the stored values)
    nice -n 19 python bench/fit_gp_hyperparameters.py --episodes 10    # quick look
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass

import numpy as np

from crowdgrid.agents.gp import GPHyperparameters, fit_hyperparameters, gp_posterior
from crowdgrid.agents.planners import make_planner
from crowdgrid.envs.evaluation import episode_seeds, make_crowd_env


@dataclass
class Args:
    """Command-line arguments."""

    episodes: int = 30
    """Episodes of the ORCA robot in crowdgrid/CrowdNav-v0."""
    seed: int = 100
    """Test seed of the episode schedule (not one of the evaluation seeds 0-4)."""
    history: int = 8
    """Observed positions per window."""
    horizon: int = 8
    """Predicted positions per window."""
    stride: int = 4
    """Steps between window starts on a track."""
    noise_floor: float = 0.01
    """Lower bound on σ_n [m]."""


def collect_tracks(args: Args) -> tuple[list[list[np.ndarray]], list[list[np.ndarray]], float]:
    """Per episode: the human tracks (each (T, 2)) and the robot track, cut at respawns; and dt."""
    env = make_crowd_env("crowdgrid/CrowdNav-v0", metrics=False)
    planner = make_planner("orca")
    humans_by_ep, robot_by_ep = [], []
    dt = float(env.config.dt)
    for _, seed in episode_seeds([args.seed], args.episodes):
        obs, _ = env.reset(seed=seed)
        planner.reset(seed=seed)
        world = env.world_view()
        robot, humans = [world.robot_position.copy()], [world.human_position.copy()]
        done = False
        while not done:
            action = planner.act(obs["robot_0"], world)
            obs, _, term, trunc, _ = env.step({"robot_0": action})
            world = env.world_view()
            robot.append(world.robot_position.copy())
            humans.append(world.human_position.copy())
            done = term["robot_0"] or trunc["robot_0"]
        traj = np.stack(humans)  # (T, N, 2)
        tracks = []
        for h in range(traj.shape[1]):
            path = traj[:, h]
            cuts = np.flatnonzero(np.hypot(*np.diff(path, axis=0).T) > 1.0) + 1
            tracks += [seg for seg in np.split(path, cuts) if len(seg) > 1]
        humans_by_ep.append(tracks)
        robot_by_ep.append([np.stack(robot)])
    env.close()
    return humans_by_ep, robot_by_ep, dt


def windows(tracks: list[np.ndarray], args: Args) -> np.ndarray:
    """(W, history + horizon, 2) windows relative to the last observed position."""
    span = args.history + args.horizon
    out = []
    for track in tracks:
        for start in range(0, len(track) - span + 1, args.stride):
            w = track[start : start + span]
            out.append(w - w[args.history - 1])
    return np.array(out).reshape(-1, span, 2)


def held_out_error(tau: np.ndarray, data: np.ndarray, hp: GPHyperparameters, history: int, dt: float):
    """(ADE, FDE) [m] of the GP mean and of constant velocity over the predicted part of held-out windows."""
    obs_tau, test_tau = tau[:history], tau[history:]
    mean, _ = gp_posterior(obs_tau, data[:, :history], test_tau, hp)
    truth = data[:, history:]
    velocity = (data[:, history - 1] - data[:, history - 2]) / dt
    cv = velocity[:, None, :] * test_tau[None, :, None]
    err_gp = np.linalg.norm(mean - truth, axis=-1)
    err_cv = np.linalg.norm(cv - truth, axis=-1)
    return (err_gp.mean(), err_gp[:, -1].mean()), (err_cv.mean(), err_cv[:, -1].mean())


def main(argv: list[str] | None = None) -> None:
    d = Args()
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for name in ("episodes", "seed", "history", "horizon", "stride"):
        p.add_argument(f"--{name.replace('_', '-')}", type=int, default=getattr(d, name))
    p.add_argument("--noise-floor", type=float, default=d.noise_floor)
    args = Args(**vars(p.parse_args(argv)))
    start = time.perf_counter()
    humans, robot, dt = collect_tracks(args)
    split = max(1, int(round(0.8 * args.episodes)))
    tau = dt * (np.arange(args.history + args.horizon) - (args.history - 1))
    print(f"simulated {args.episodes} episodes in {time.perf_counter() - start:.1f} s (dt = {dt} s)")
    for label, by_ep in (("HUMAN_GP", humans), ("ROBOT_GP", robot)):
        train = windows([t for ep in by_ep[:split] for t in ep], args)
        test = windows([t for ep in by_ep[split:] for t in ep], args)
        t0 = time.perf_counter()
        hp, ll = fit_hyperparameters(tau, train, noise_floor=args.noise_floor)
        print(
            f"{label}: {train.shape[0]} training windows, fit in {time.perf_counter() - t0:.1f} s, "
            f"mean log-likelihood {ll:.2f} nats/window"
        )
        print(
            f"  {label} = GPHyperparameters(length={hp.length:.4g}, sigma_m={hp.sigma_m:.4g}, "
            f"sigma_l={hp.sigma_l:.4g}, sigma_n={hp.sigma_n:.4g})"
        )
        if test.shape[0]:
            (ade, fde), (ade_cv, fde_cv) = held_out_error(tau, test, hp, args.history, dt)
            print(
                f"  held out ({test.shape[0]} windows): GP mean ADE {ade:.3f} m FDE {fde:.3f} m; "
                f"CV ADE {ade_cv:.3f} m FDE {fde_cv:.3f} m"
            )


if __name__ == "__main__":
    main()
