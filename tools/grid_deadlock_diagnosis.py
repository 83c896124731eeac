"""Diagnose the greedy grid policy's deadlocks: which states repeat, and what the policy's probabilities are.

Runs the robot's RLModule from a checkpoint greedily on ``crowdgrid/ConstructionSite-v0`` (no obstacle,
``p_h = 0`` by default: the human is deterministic, so a repeated state under a greedy robot repeats
forever), reset seeds ``seed0 … seed0 + episodes - 1`` (the evaluation seeds of the README), and prints

* how many episodes have a repeated (robot, human) state, their collisions / masked moves / success;
* for the first few deadlocked episodes: the ASCII grid at the repeated state, the mask, the policy's
  action probabilities there, and what the human does.

Usage::

    .venv/bin/python tools/grid_deadlock_diagnosis.py runs/grid-1m/checkpoints/final --episodes 1000
"""

from __future__ import annotations

import argparse
from collections import Counter

import numpy as np

ACTIONS = ("left", "right", "up", "down", "connect")


def ascii_grid(obs: np.ndarray) -> str:
    """Rows of the one-hot grid: # wall, R robot, H human, O obstacle, X object, . empty."""
    H, W, _ = obs.shape
    rows = []
    for y in range(H):
        row = ""
        for x in range(W):
            c = obs[y, x]
            row += "#" if c[1] else "R" if c[2] else "H" if c[3] else "O" if c[4] else "X" if c[5] else "."
        rows.append(row)
    return "\n".join(rows)


def probabilities(module, obs: dict) -> np.ndarray:
    import torch
    from ray.rllib.core.columns import Columns

    batch = {Columns.OBS: {k: torch.as_tensor(v)[None] for k, v in obs.items()}}
    with torch.no_grad():
        logits = module.forward_inference(batch)[Columns.ACTION_DIST_INPUTS][0]
    return torch.softmax(logits.double(), -1).numpy()


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("checkpoint")
    p.add_argument("--env", default="crowdgrid/ConstructionSite-v0")
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--seed0", type=int, default=10000)
    p.add_argument("--show", type=int, default=5, help="deadlocked episodes to print in detail")
    p.add_argument("--set", nargs="*", default=[], help="env overrides KEY=VALUE (e.g. p_h=0)")
    args = p.parse_args(argv)

    from crowdgrid.policies.evaluate import ModulePolicy, _make_eval_env
    from crowdgrid.policies.sweep import parse_value

    overrides = {k: parse_value(v) for k, _, v in (s.partition("=") for s in args.set)}
    env = _make_eval_env(args.env, overrides)
    policy = ModulePolicy.from_checkpoint(args.checkpoint)
    stats = Counter()
    shown = 0
    max_prob = []
    for k in range(args.episodes):
        seed = args.seed0 + k
        obs, info = env.reset(seed=seed)
        seen: dict[bytes, int] = {}
        repeat_at = None
        done = False
        t = 0
        while not done:
            key = obs["observation"].tobytes()
            if key in seen and repeat_at is None:
                repeat_at = (t, obs, seen[key])
            seen[key] = t
            a = policy.act(obs)
            obs, _, term, trunc, info = env.step(a)
            done = term or trunc
            t += 1
        ep = info["episode"]
        stats["episodes"] += 1
        stats["illegal"] += ep["illegal"]
        stats["collisions"] += ep["collisions"]
        if repeat_at is not None:
            stats["repeated_state"] += 1
            stats["repeated_state_illegal"] += ep["illegal"]
            stats["repeated_state_success"] += int(ep["success"])
            pr = probabilities(policy.module, repeat_at[1])
            max_prob.append(pr.max())
            if shown < args.show:
                shown += 1
                mask = repeat_at[1]["action_mask"]
                print(f"--- seed {seed}: state at t={repeat_at[2]} repeats at t={repeat_at[0]}; episode {ep}")
                print(ascii_grid(repeat_at[1]["observation"]))
                print("mask  ", dict(zip(ACTIONS, mask.tolist())))
                print("probs ", {a: round(float(q), 3) for a, q in zip(ACTIONS, pr)})
        elif ep["illegal"]:
            stats["illegal_without_repeat"] += ep["illegal"]
    n = stats["episodes"]
    print(
        f"\n{n} greedy episodes ({args.env}, seeds {args.seed0}..{args.seed0 + n - 1}): "
        f"illegal/episode {stats['illegal'] / n:.3f}, collisions/episode {stats['collisions'] / n:.3f}"
    )
    print(
        f"episodes with a repeated state: {stats['repeated_state']} "
        f"(their illegal actions: {stats['repeated_state_illegal']}, "
        f"successes: {stats['repeated_state_success']}); "
        f"illegal actions in episodes without a repeat: {stats['illegal_without_repeat']}"
    )
    if max_prob:
        print(
            f"greedy action probability at the repeated states: median {np.median(max_prob):.3f}, "
            f"min {np.min(max_prob):.3f}, max {np.max(max_prob):.3f}"
        )


if __name__ == "__main__":
    main()
