"""Scripted robots on the construction site: a metrics table (95 % CIs) and a GIF of one episode.

Runs the shortest-path and the random-masked robot on the seed's configurations (no obstacle with
p_h in {0, 0.3}; obstacle with (p_h, p_o) in {0, 0.3}^2) and the transport task through the behaviour tree
(Connect -> MoveCompound), then renders one obstacle episode of the shortest-path robot.

    python examples/gridworld_scripted.py --episodes 200 --out runs/gridworld_scripted
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

from crowdgrid.envs.stats import format_table, mean_ci, proportion_ci
from crowdgrid.gridworld.baselines import RandomMaskedRobot, ShortestPathRobot
from crowdgrid.gridworld.behaviour_tree import run_transport_episode
from crowdgrid.gridworld.single_agent import ConstructionSiteEnv
from crowdgrid.gridworld.viewer import render_rgb, save_gif


@dataclass
class Args:
    episodes: int = 200
    """episodes per (robot, configuration) cell"""
    seed: int = 0
    """first episode seed (episode k uses seed + k)"""
    out: str = "runs/gridworld_scripted"
    """output folder for the GIF and the table"""


CONFIGS = {
    "p_h=0": dict(p_h=0.0),
    "p_h=0.3": dict(p_h=0.3),
    "obstacle p_h=0 p_o=0": dict(obstacle=True, p_h=0.0, p_o=0.0),
    "obstacle p_h=0.3 p_o=0": dict(obstacle=True, p_h=0.3, p_o=0.0),
    "obstacle p_h=0 p_o=0.3": dict(obstacle=True, p_h=0.0, p_o=0.3),
    "obstacle p_h=0.3 p_o=0.3": dict(obstacle=True, p_h=0.3, p_o=0.3),
}


def run(env: ConstructionSiteEnv, robot, seed: int) -> dict:
    obs, _ = env.reset(seed=seed)
    robot.reset(seed)
    while True:
        obs, _, terminated, truncated, info = env.step(robot.act(obs))
        if terminated or truncated:
            return info["episode"]


def summarise(name: str, config: str, episodes: list[dict]) -> dict:
    n = len(episodes)
    return {
        "robot": name,
        "config": config,
        "success": proportion_ci(sum(e["success"] for e in episodes), n),
        "steps": mean_ci([e["steps"] for e in episodes]),
        "collisions": mean_ci([e["collisions"] for e in episodes]),
        "masked": mean_ci([e["masked_moves"] for e in episodes]),
        "return": mean_ci([e["return"] for e in episodes]),
    }


def main(args: Args) -> str:
    rows = []
    for config_name, config in CONFIGS.items():
        env = ConstructionSiteEnv(**config)
        for name, robot in (
            ("shortest-path", ShortestPathRobot()),
            ("random-masked", RandomMaskedRobot(args.seed)),
        ):
            episodes = [run(env, robot, args.seed + k) for k in range(args.episodes)]
            rows.append(summarise(name, config_name, episodes))
    env = ConstructionSiteEnv(task="transport", p_h=0.3)
    bt = []
    for k in range(args.episodes):
        _, context = run_transport_episode(env, ShortestPathRobot(), seed=args.seed + k)
        bt.append(context.info["episode"])
    rows.append(summarise("BT(shortest-path)", "transport p_h=0.3", bt))
    table = format_table(rows)

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    env = ConstructionSiteEnv(obstacle=True, p_h=0.3, p_o=0.3)
    robot = ShortestPathRobot()
    obs, _ = env.reset(seed=args.seed)
    frames = [render_rgb(env.grid_state)]
    done = False
    while not done:
        obs, _, terminated, truncated, _ = env.step(robot.act(obs))
        frames.append(render_rgb(env.grid_state))
        done = terminated or truncated
    gif = save_gif(frames, out / "shortest_path_obstacle.gif", fps=3)
    (out / "metrics.md").write_text(table + "\n")
    print(table)
    print(f"\nGIF: {gif}  table: {out / 'metrics.md'}")
    return table


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    defaults = Args()
    parser.add_argument("--episodes", type=int, default=defaults.episodes)
    parser.add_argument("--seed", type=int, default=defaults.seed)
    parser.add_argument("--out", default=defaults.out)
    main(Args(**vars(parser.parse_args())))
