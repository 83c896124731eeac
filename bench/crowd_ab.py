"""A/B throughput of two crowdgrid checkouts on the same (shared, loaded) machine, interleaved round by round.

On a machine shared with other jobs single benchmark runs swing by ±15 %, so before/after claims come from
this script: each round runs the ``bench/crowd_hotpath.py`` blocks (PettingZoo env, ``metrics=True``,
batched core at B = 1, 64, 256; ``reset:<scenario>`` / ``respawn:<scenario>`` / ``attributes:<scenario>``:
calls per second of one scenario sampler, e.g. ``reset:square``) once in a subprocess importing checkout A,
then once importing checkout B (B first in every second round), and it reports the median over rounds of the
per-CPU-second rates (``time.process_time``) and the wall rates, and the median and range over rounds of each
round's B/A ratio.

A checkout is a directory whose ``crowdgrid`` entry is the package root (the repo root is the package root,
so make one with ``git worktree add /tmp/ab/base <rev> && mkdir /tmp/ab/basepkg &&
ln -s /tmp/ab/base /tmp/ab/basepkg/crowdgrid``). ``--a`` / ``--b`` default to the current checkout.

Usage: ``python bench/crowd_ab.py --a /tmp/ab/basepkg [--b DIR] [--rounds 3] [--modes pz pzm b1 b64 b256]``
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

_CHILD = r"""
import json, os, sys
sys.path.insert(0, {bench!r})
from crowd_hotpath import core_block, measure, pettingzoo_block, sampler_block
import crowdgrid.envs.sim as sim
out = {{"file": sim.__file__}}
for mode in {modes!r}:
    if mode == "pz":
        block = pettingzoo_block()
    elif mode == "pzm":
        block = pettingzoo_block(metrics=True)
    elif ":" in mode:
        block = sampler_block(*reversed(mode.split(":")))
    else:
        block = core_block(int(mode[1:]))
    out[mode] = measure(block, {runs}, {seconds})
out["load"] = os.getloadavg()[0]
print(json.dumps(out))
"""


def _run(path: str | None, modes: list[str], runs: int, seconds: float) -> dict:
    bench = str(Path(__file__).resolve().parent)
    env = dict(os.environ)
    if path:
        env["PYTHONPATH"] = path + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    code = _CHILD.format(bench=bench, modes=modes, runs=runs, seconds=seconds)
    res = subprocess.run([sys.executable, "-c", code], env=env, cwd="/", capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(res.stderr[-2000:])
    return json.loads(res.stdout.strip().splitlines()[-1])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--a", default=None, help="directory holding checkout A's crowdgrid (default: current)")
    p.add_argument("--b", default=None, help="directory holding checkout B's crowdgrid (default: current)")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--seconds", type=float, default=1.0)
    p.add_argument("--modes", nargs="+", default=["pz", "pzm", "b1", "b64", "b256"])
    args = p.parse_args()
    results: dict[str, list[dict]] = {"A": [], "B": []}
    for path in (args.a, args.b):  # unmeasured: fills each checkout's Numba cache, so no round compiles
        _run(path, args.modes, 1, 0.1)
    pair = (("A", args.a), ("B", args.b))
    for r in range(args.rounds):  # A B, B A, A B, ...: a drift during a round hits both arms alike
        for name, path in pair if r % 2 == 0 else pair[::-1]:
            res = _run(path, args.modes, args.runs, args.seconds)
            results[name].append(res)
            print(f"round {r + 1} {name}: load {res['load']:.1f} ({res['file']})", flush=True)
    print(f"\nmedian over {args.rounds} interleaved rounds ({args.runs} x {args.seconds} s runs each); B/A "
          "per round: the ratio of the two arms of each round (median, and min-max over rounds)")  # fmt: skip
    head = f"{'A wall':>10s}{'A per CPU-s':>14s}{'B wall':>10s}{'B per CPU-s':>14s}{'B/A CPU':>9s}"
    head += f"{'B/A per round':>22s}"
    print(f"{'mode':16s}{head}")
    for m in args.modes:
        aw = statistics.median(x[m][0] for x in results["A"])
        ac = statistics.median(x[m][1] for x in results["A"])
        bw = statistics.median(x[m][0] for x in results["B"])
        bc = statistics.median(x[m][1] for x in results["B"])
        paired = [b[m][1] / a[m][1] for a, b in zip(results["A"], results["B"])]
        spread = f"{statistics.median(paired):.2f} [{min(paired):.2f}, {max(paired):.2f}]"
        print(f"{m:16s}{aw:>10,.0f}{ac:>14,.0f}{bw:>10,.0f}{bc:>14,.0f}{bc / ac:>9.2f}{spread:>22s}")


if __name__ == "__main__":
    main()
