"""``kill -9`` at random points of a grid PPO-Lagrangian training, then ``--resume``: each resume continues
from the newest complete checkpoint (iteration, timestep counter, λ and Adam state as saved), metrics.csv
stays strictly increasing with no duplicate or missing iteration, run.json keeps the history, and no Ray
process of the killed driver is left.

CI runs one training killed at two random points; the ``slow`` variant (``CROWDGRID_LONG_TESTS=1``) runs
20 kills
(``CROWDGRID_KILL_TRIALS`` overrides the count).
"""

from __future__ import annotations

import csv
import json
import os
import pickle
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from crowdgrid.policies import runs

LONG = pytest.mark.skipif(
    os.environ.get("CROWDGRID_LONG_TESTS") != "1",
    reason="long soak / kill / fuzz variant: set CROWDGRID_LONG_TESTS=1 (the suite runs the short one)",
)

pytestmark = pytest.mark.rllib
pytest.importorskip("ray.rllib")

ENV = "crowdgrid/ConstructionSiteObstacle-v0"
STEPS_PER_ITER = 256  # preset tiny


def _env(ray_tmp: str) -> dict[str, str]:
    env = dict(os.environ)
    env.update(RAY_TMPDIR=ray_tmp, RAY_raylet_start_wait_time_s="180", PYTHONUNBUFFERED="1")
    return env


def _cmd(out: Path, resume: bool, stop_iters: int) -> list[str]:
    cmd = [sys.executable, "-m", "crowdgrid.policies.cli", "train"]
    if resume:
        cmd += ["--resume", str(out)]
    else:
        cmd += [ENV, "--algo", "ppo-lag", "--preset", "tiny", "--output", str(out)]
        cmd += ["--lagrange", "cost_limit=0.0", "--lagrange", "lagrange_lr=0.5"]
    return cmd + ["--stop-timesteps", str(stop_iters * STEPS_PER_ITER), "--checkpoint-every", "1",
                  "--keep-checkpoints", "2", "--num-cpus", "1"]  # fmt: skip


def _iterations(out: Path) -> list[int]:
    if not (out / "metrics.csv").exists():
        return []
    with (out / "metrics.csv").open() as fh:
        return [int(float(r["iteration"])) for r in csv.DictReader(fh) if r.get("iteration")]


def _rows(out: Path) -> dict[int, dict[str, str]]:
    with (out / "metrics.csv").open() as fh:
        return {int(float(r["iteration"])): r for r in csv.DictReader(fh)}


def ray_processes(marker: str) -> list[str]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and int(entry.name) != os.getpid():
            try:
                cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            except OSError:
                continue
            if marker in cmd and "pytest" not in cmd:
                found.append(f"{entry.name}: {cmd[:120]}")
    return found


def _wait_gone(marker: str, timeout: float = 60.0) -> list[str]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        left = ray_processes(marker)
        if not left:
            return []
        time.sleep(0.5)
    return ray_processes(marker)


def _learner_state(ckpt: Path) -> dict:
    """λ and the Adam step counts pickled in a checkpoint (RLlib's learner state)."""
    state_file = ckpt / "learner_group" / "learner" / "state.pkl"
    with state_file.open("rb") as fh:
        return pickle.load(fh)


def run_trials(n_kills: int, seed: int, total_iters: int) -> dict[str, float]:
    rng = random.Random(seed)
    ray_tmp = tempfile.mkdtemp(prefix="rk", dir="/tmp")  # short: Ray's socket paths are length-limited
    work = Path(tempfile.mkdtemp(prefix="crowdgrid-kill-"))
    out = work / "run"
    env = _env(ray_tmp)
    kills = resumes_checked = 0
    try:
        for trial in range(n_kills + 1):
            resume = (out / "run.json").exists()  # a kill before the run folder exists: start afresh
            before = runs.latest_checkpoint(out / "checkpoints") if resume else None
            n_calls = len(json.loads((out / "run.json").read_text())["calls"]) if resume else 0
            log = (work / f"trial{trial}.log").open("w")  # a file: a full pipe would stall the driver
            proc = subprocess.Popen(_cmd(out, resume, total_iters), env=env, stdout=log, stderr=log)
            if trial < n_kills:
                start_rows = len(_iterations(out))
                target = start_rows + rng.randint(1, 2)
                deadline = time.monotonic() + 1800
                while proc.poll() is None and len(_iterations(out)) < target and time.monotonic() < deadline:
                    time.sleep(0.05)
                time.sleep(rng.uniform(0.0, 1.5))  # anywhere in the next iteration or checkpoint write
                if proc.poll() is None:
                    os.kill(proc.pid, signal.SIGKILL)
                    kills += 1
                proc.wait()
                left = _wait_gone(ray_tmp)
                assert not left, f"Ray processes outlived the killed driver: {left}"
            else:
                proc.wait(timeout=3600)
                assert proc.returncode == 0, (work / f"trial{trial}.log").read_text()[-2000:]
            log.close()
            its = _iterations(out)
            assert its == sorted(set(its)), f"metrics.csv not strictly increasing: {its}"
            run = json.loads((out / "run.json").read_text()) if (out / "run.json").exists() else {"calls": []}
            if resume and len(run["calls"]) > n_calls:  # this call got as far as restoring
                call = run["calls"][-1]
                expected = before.iteration if before else 0
                assert call["start_iteration"] == expected, (call, before)
                # rows up to the restored checkpoint are kept, the rest redone: 1..N without holes
                assert its == list(range(1, len(its) + 1)), its
                resumes_checked += 1
            latest = runs.latest_checkpoint(out / "checkpoints")
            if latest is not None and latest.iteration in _rows(out):
                state = _learner_state(latest.path)
                row = _rows(out)[latest.iteration]
                lam = state["lagrange"]["lambda"]  # λ as logged for the checkpoint's iteration
                assert float(lam) == pytest.approx(float(row["lambda"]), rel=1e-5, abs=1e-6)
                assert 0 < state["lagrange"]["updates"] <= latest.iteration
                optim = state.get("optimizer") or {}  # Adam of actor + critic, and of the cost critic
                assert len(optim) >= 2, f"the checkpoint holds no optimizer state: {sorted(state)}"
                assert float(row["timesteps"]) == pytest.approx(latest.timesteps)
        final = _iterations(out)
        assert final == list(range(1, total_iters + 1)), final
        run = json.loads((out / "run.json").read_text())
        assert 1 <= len(run["calls"]) <= n_kills + 1 and run["algo"] == "ppo-lag" and run["preset"] == "tiny"
        assert not _wait_gone(ray_tmp), "Ray processes outlived the finished run"
        return {"kills": kills, "resumes_checked": resumes_checked, "iterations": len(final)}
    finally:
        if os.environ.get("CROWDGRID_KEEP_KILL_DIR") != "1":  # keep the run for a post-mortem
            shutil.rmtree(work, ignore_errors=True)
        shutil.rmtree(ray_tmp, ignore_errors=True)


def test_kill_and_resume_ci():
    res = run_trials(n_kills=2, seed=0, total_iters=6)
    assert res["kills"] >= 1


@pytest.mark.slow
@LONG
def test_kill_and_resume_twenty_trials():
    n = int(os.environ.get("CROWDGRID_KILL_TRIALS", "20"))
    # a call runs 1-2 iterations plus up to 1.5 s (a few more, each with its checkpoint) before its kill:
    # 6 per kill leaves room, so the run is not finished before the last kill lands
    res = run_trials(n_kills=n, seed=1, total_iters=6 * n + 4)
    print(f"kill -9 trials: {res}")  # the figures the reliability page reports (pytest -s)
    assert res["kills"] == n


if __name__ == "__main__":
    print(
        run_trials(
            int(sys.argv[1]) if len(sys.argv) > 1 else 3,
            seed=2,
            total_iters=int(sys.argv[2]) if len(sys.argv) > 2 else 10,
        )
    )
