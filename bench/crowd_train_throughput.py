"""Training throughput of the crowd presets on this machine: sampling and learning measured separately.

For each B (sub-envs of the batched ``CrowdNavVectorEnv``) this builds the preset's PPO-Lagrangian (or PPO)
algorithm with ``crowdgrid.policies.train.build_config`` (0 remote runners, learner in the driver: the fastest
layout on 2 cores), runs one warm-up iteration, then times ``--iters`` iterations of

* sampling: ``env_runner.sample(num_timesteps=B x 30)`` (env step + module forward + connectors), and
* learning: ``learner_group.update(...)`` on those episodes (cost GAE, ``num_epochs`` x minibatches),

and prints env steps/s for each and for their sum (``sample + learn``), the median over iterations. Before
that it times ``--iters`` whole ``Algorithm.train()`` iterations on the fresh algorithm (sampling,
learning, weight sync, the λ update and RLlib's metrics) and prints their median as ``train()`` — the
training throughput a run sees, and the figure the "vs seed" ratio uses.
Peers measured side by side in the same process: the same preset through Gymnasium's ``SyncVectorEnv`` of
single envs (``--peer-sync``, RLlib's default vectorisation) and, for reference, the seed's published
training throughput (GenSafeNav: ~488 env steps/s on 128 processes with GST on a GPU, from its
training logs).

Usage::

    python bench/crowd_train_throughput.py --preset ours --num-envs 8 64 --iters 5 [--peer-sync] [--threads 1]
    python bench/crowd_train_throughput.py --num-envs 64 --num-learners 0 2   # driver vs 2 DDP learners
    python bench/crowd_train_throughput.py --num-envs 64 --sgd 4x8 5x16 --rounds 2   # SGD steps per sample

``--num-learners 2`` runs the learning side data-parallel in two learner processes of one CPU each (torch DDP
over gloo, each on half of every 240-step minibatch); on this 2-core machine it was slower than the single
learner in the driver (measured at B = 64: learning 886 vs 1,402 steps/s, back to back).

Keep ``--threads 1`` (the presets' ``torch_threads``) on a shared machine: with 2 intra-op threads and another
process on one of the 2 cores, the B = 64 iteration ran 20x slower (OpenMP threads spin at every parallel
region while their partner is descheduled): 470 / 50 / 44 vs 5,731 / 1,031 / 879 steps/s sampling /
learning / total.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

SEED_STEPS_PER_S = 488.0


def measure(
    preset_name: str,
    algo: str,
    num_envs: int,
    iters: int,
    vectorize: str,
    epochs: int | None,
    num_learners: int = 0,
    minibatches: int | None = None,
) -> dict:
    from ray.rllib.utils.metrics import NUM_ENV_STEPS_SAMPLED_LIFETIME

    from crowdgrid.policies.ppo_lag import EPISODE_COST
    from crowdgrid.policies.presets import get_preset
    from crowdgrid.policies.train import build_config

    base = get_preset(preset_name)
    frag = int(base.model_config.get("max_seq_len", 31)) - 1
    batch = num_envs * frag
    preset = base.replace(
        num_envs_per_env_runner=num_envs,
        train_batch_size=batch,
        minibatch_size=batch // minibatches if minibatches else min(base.minibatch_size, batch),
        num_epochs=epochs or base.num_epochs,
    )
    config = build_config("crowdgrid/CrowdNav-v0", algo, preset, seed=0)
    minibatch = preset.minibatch_size
    if num_learners > 1:  # data-parallel (DDP) learners, one CPU each; the same global minibatch
        minibatch = preset.minibatch_size // num_learners
        config = config.learners(num_learners=num_learners, num_cpus_per_learner=1).training(
            train_batch_size_per_learner=batch // num_learners, minibatch_size=minibatch
        )
    if vectorize != "vector_entry_point":
        config = config.env_runners(gym_env_vectorize_mode=vectorize)
    algorithm = config.build_algo()
    runner = algorithm.env_runner
    learners = algorithm.learner_group
    samples, learns, totals = [], [], []
    try:
        algorithm.train()  # warm-up (compilation, allocator)
        trains = []  # the whole Algorithm.train() iteration (adds weight sync, lambda update, metrics)
        for _ in range(iters):
            t0 = time.perf_counter()
            result = algorithm.train()
            sampled = result["env_runners"].get("num_env_steps_sampled", batch)
            trains.append(float(sampled) / (time.perf_counter() - t0))
        for i in range(iters + 1):
            t0 = time.perf_counter()
            episodes = runner.sample(num_timesteps=batch)
            t1 = time.perf_counter()
            steps = sum(len(e) for e in episodes)
            runner.get_metrics()  # drain the runner's metrics each iteration, as Algorithm.train() does
            learners.update(
                episodes=episodes,
                timesteps={NUM_ENV_STEPS_SAMPLED_LIFETIME: (i + 1) * batch, EPISODE_COST: None},
                num_epochs=preset.num_epochs,
                minibatch_size=minibatch,
            )
            t2 = time.perf_counter()
            if i == 0:
                continue  # warm-up (compilation, allocator)
            samples.append(steps / (t1 - t0))
            learns.append(steps / (t2 - t1))
            totals.append(steps / (t2 - t0))
    finally:
        algorithm.stop()
    return {
        "sample": statistics.median(samples),
        "learn": statistics.median(learns),
        "total": statistics.median(totals),
        "train": statistics.median(trains),
        "batch": batch,
        "epochs": preset.num_epochs,
        "minibatch": preset.minibatch_size,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="ours")
    parser.add_argument("--algo", default=None, help="default: the preset's (ours: ppo-lag)")
    parser.add_argument("--num-envs", type=int, nargs="+", default=[8, 64])
    parser.add_argument("--iters", type=int, default=5)
    parser.add_argument("--epochs", type=int, default=None, help="override the preset's num_epochs")
    parser.add_argument(
        "--sgd", nargs="+", default=None, metavar="EPOCHSxMINIBATCHES",
        help="SGD settings to time side by side, e.g. 4x8 5x16 (epochs x minibatches per iteration); "
        "prints the learner's ms per SGD step and µs per sample for each",
    )  # fmt: skip
    parser.add_argument("--rounds", type=int, default=1, help="repeat the settings, interleaved")
    parser.add_argument(
        "--threads", type=int, default=1, help="torch intra-op threads (presets: torch_threads=1)"
    )
    parser.add_argument(
        "--peer-sync", action="store_true", help="also run Gymnasium SyncVectorEnv (B=8 only)"
    )
    parser.add_argument(
        "--num-learners", type=int, nargs="+", default=[0],
        help="learner setups to compare: 0 = learner in the driver (presets), N > 1 = N DDP learner "
        "processes of 1 CPU, minibatch split N ways (same global minibatch)",
    )  # fmt: skip
    args = parser.parse_args()
    os.environ.setdefault("RAY_AUTH_MODE", "disabled")

    import torch

    from crowdgrid.policies.crowd_presets import CROWD_ALGOS
    from crowdgrid.policies.train import ensure_ray

    torch.set_num_threads(args.threads)
    ensure_ray(num_cpus=2)
    algo = args.algo or CROWD_ALGOS.get(args.preset, "ppo-lag")
    print(
        f"preset {args.preset} ({algo}), CV + DtACI, torch threads {args.threads}, "
        f"os.cpu_count={os.cpu_count()}"
    )
    print(
        f"{'setting':34s} {'batch':>6s} {'ep':>3s} {'sample st/s':>12s} {'learn st/s':>11s} "
        f"{'total st/s':>11s} {'train() st/s':>13s} {'vs seed':>8s}"
    )
    rows = [
        (f"batched VectorEnv B={b}" + (f", {n} DDP learners" if n > 1 else ""), "vector_entry_point", b, n)
        for b in args.num_envs
        for n in args.num_learners
    ]
    if args.peer_sync:
        rows.append(("gymnasium SyncVectorEnv B=8 (peer)", "sync", 8, 0))
    if args.sgd:
        _time_sgd_settings(args, algo)
        return
    for label, mode, b, n in rows:
        r = measure(args.preset, algo, b, args.iters, mode, args.epochs, n)
        print(
            f"{label:34s} {r['batch']:6d} {r['epochs']:3d} {r['sample']:12,.0f} {r['learn']:11,.0f} "
            f"{r['total']:11,.0f} {r['train']:13,.0f} {r['train'] / SEED_STEPS_PER_S:7.2f}x",
            flush=True,
        )
    print(f"seed (GenSafeNav, published): ~{SEED_STEPS_PER_S:.0f} env steps/s total on 128 processes + GPU")


def _time_sgd_settings(args: argparse.Namespace, algo: str) -> None:
    """The SGD-steps-per-sample trade-off: each ``EPOCHSxMINIBATCHES`` setting's learner on the same B."""
    settings = []
    for text in args.sgd:
        epochs, _, minibatches = text.lower().partition("x")
        if not (epochs.isdigit() and minibatches.isdigit()) or int(epochs) < 1 or int(minibatches) < 1:
            raise SystemExit(f"--sgd: expected EPOCHSxMINIBATCHES with both >= 1, got {text!r}")
        settings.append((int(epochs), int(minibatches)))
    print(
        f"{'B':>4s} {'SGD':>6s} {'SGD steps':>9s} {'minibatch':>9s} {'learn st/s':>11s} "
        f"{'train() st/s':>13s} {'ms/SGD step':>12s} {'µs/sample':>10s}"
    )
    for _ in range(args.rounds):
        for b in args.num_envs:
            for epochs, minibatches in settings:
                r = measure(args.preset, algo, b, args.iters, "vector_entry_point", epochs, 0, minibatches)
                steps = epochs * minibatches
                learn_s = r["batch"] / r["learn"]
                print(
                    f"{b:4d} {epochs}x{minibatches:<4d} {steps:9d} {r['minibatch']:9d} {r['learn']:11,.0f} "
                    f"{r['train']:13,.0f} {1e3 * learn_s / steps:12.1f} {1e6 * learn_s / r['batch']:10,.0f}",
                    flush=True,
                )


if __name__ == "__main__":
    main()
