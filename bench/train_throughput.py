"""Training throughput of masked PPO on the grid world: env steps/s for B = 1, 8, 64, sampling and learning
measured separately (interleaved, best of ``--repeats``), our batched VectorEnv (``vector_entry_point``)
side by side with Gymnasium's ``SyncVectorEnv`` over B single envs (RLlib's default ``sync`` mode).

Sampling: ``SingleAgentEnvRunner.sample(num_timesteps=N)`` in this process (no Ray, as in training with
``num_env_runners=0``), after a warm-up call. Learning: ``Learner.update`` on those episodes with the
preset's epochs/minibatch (``grid``: 4 epochs, minibatch 1024), steps/s = N / update time. The last column
is the end-to-end rate 1 / (1/sampling + 1/learning).

    .venv/bin/python bench/train_throughput.py [--steps 4096] [--num-envs 1 8 64] [--threads 1]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from dataclasses import dataclass, field


@dataclass
class Args:
    env_id: str = "crowdgrid/ConstructionSite-v0"
    """Env to benchmark."""
    preset: str = "grid"
    """Preset (module, epochs, minibatch)."""
    steps: int = 4096
    """Env steps per measurement."""
    num_envs: list[int] = field(default_factory=lambda: [1, 8, 64])
    """Sub-env counts B."""
    threads: int = 1
    """torch threads."""
    repeats: int = 2
    """Measurements per cell (the best is reported: the machine is shared)."""


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--env-id", default=Args.env_id)
    p.add_argument("--preset", default=Args.preset)
    p.add_argument("--steps", type=int, default=Args.steps)
    p.add_argument("--num-envs", type=int, nargs="+", default=[1, 8, 64])
    p.add_argument("--threads", type=int, default=Args.threads)
    p.add_argument("--repeats", type=int, default=Args.repeats)
    a = p.parse_args()
    args = Args(a.env_id, a.preset, a.steps, a.num_envs, a.threads, a.repeats)

    sandbox = tempfile.mkdtemp(prefix="crowdgrid-bench-")
    os.environ.setdefault("HOME", sandbox)
    os.environ.setdefault("RAY_TMPDIR", sandbox)
    os.environ.setdefault("RAY_AUTH_MODE", "disabled")
    import torch
    from ray.rllib.env.single_agent_env_runner import SingleAgentEnvRunner

    from crowdgrid.envs.stats import format_table
    from crowdgrid.policies.presets import get_preset
    from crowdgrid.policies.train import build_config

    torch.set_num_threads(args.threads)
    preset = get_preset(args.preset)
    rows = []
    for b in args.num_envs:
        minibatch = min(preset.minibatch_size, args.steps)
        cells = {}
        for mode in ("vector_entry_point", "sync"):
            cfg = build_config(args.env_id, "ppo", preset.replace(num_envs_per_env_runner=b), seed=0)
            cfg = cfg.env_runners(gym_env_vectorize_mode=mode).training(
                train_batch_size_per_learner=args.steps, minibatch_size=minibatch
            )
            runner = SingleAgentEnvRunner(config=cfg)
            learner = cfg.build_learner(spaces=runner.get_spaces())
            runner.sample(num_timesteps=min(512, args.steps))  # warm-up (numba, torch)
            cells[mode] = [runner, learner, float("inf"), float("inf"), 0]
        for _ in range(args.repeats):  # interleaved, best of: the machine is shared
            for cell in cells.values():
                runner, learner = cell[0], cell[1]
                t0 = time.perf_counter()
                episodes = runner.sample(num_timesteps=args.steps)
                cell[2] = min(cell[2], time.perf_counter() - t0)
                cell[4] = n = sum(len(e) for e in episodes)
                t0 = time.perf_counter()
                learner.update(
                    episodes=episodes,
                    timesteps={"num_env_steps_sampled_lifetime": n},
                    num_epochs=preset.num_epochs,
                    minibatch_size=minibatch,
                )
                cell[3] = min(cell[3], time.perf_counter() - t0)
        for mode, (runner, _, sample_s, learn_s, n) in cells.items():
            runner.stop()
            s_rate, l_rate = n / sample_s, n / learn_s
            rows.append(
                {
                    "vectorize": mode,
                    "B": b,
                    "sampling steps/s": round(s_rate),
                    "learning steps/s": round(l_rate),
                    "end-to-end steps/s": round(1.0 / (1.0 / s_rate + 1.0 / l_rate)),
                }
            )
            print(rows[-1], flush=True)
    ours = {r["B"]: r for r in rows if r["vectorize"] == "vector_entry_point"}
    for r in rows:
        r["sampling vs ours"] = round(r["sampling steps/s"] / ours[r["B"]]["sampling steps/s"], 2)
    print(
        f"\n{args.env_id}, preset {args.preset}, {args.steps} steps per cell, torch threads {args.threads}\n"
    )
    print(format_table(rows), end="")


if __name__ == "__main__":
    main()
