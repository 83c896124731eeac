"""The RLlib examples run end to end at a tiny size (subprocesses, own Ray instance each)."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.rllib

ROOT = Path(__file__).resolve().parents[2]


def _run(script: str, *args: str, tmp_path: Path) -> str:
    ray_tmp = tempfile.mkdtemp(prefix="cg-ray-")  # short: Ray's socket paths must stay < 108 bytes
    env = {**os.environ, "RAY_TMPDIR": ray_tmp, "RAY_AUTH_MODE": "disabled"}
    proc = subprocess.run(
        [sys.executable, str(ROOT / "examples" / script), *args],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stdout


def test_train_gridworld_example_tiny(tmp_path):
    out = _run(
        "train_gridworld.py",
        *("--preset", "tiny", "--timesteps", "256", "--episodes", "3", "--output", str(tmp_path / "run")),
        tmp_path=tmp_path,
    )
    assert "| masked PPO |" in out and "| ShortestPathRobot |" in out


def test_ppo_lag_example_tiny(tmp_path):
    out = _run(
        "ppo_lag_gridworld.py",
        *("--preset", "tiny", "--timesteps", "256", "--episodes", "3", "--output", str(tmp_path / "lag")),
        tmp_path=tmp_path,
    )
    assert "PPO-Lag cost" in out and "| ppo-lag |" in out
    assert (tmp_path / "lag" / "cost_curves.png").exists()


def test_evaluate_crowd_curves_are_trailing_means(tmp_path):
    """The learning-curve PNG smooths each metric with a NaN-skipping trailing mean and draws every run."""
    import importlib.util
    import math

    spec = importlib.util.spec_from_file_location("evaluate_crowd", ROOT / "examples" / "evaluate_crowd.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod._moving_mean([1.0, 3.0, 5.0, 7.0], 2) == [1.0, 2.0, 4.0, 6.0]
    out = mod._moving_mean([math.nan, 2.0, math.nan, 4.0], 3)
    assert math.isnan(out[0]) and out[1:] == [2.0, 2.0, 3.0]
    for name in ("a", "b"):
        run = tmp_path / "runs" / name
        run.mkdir(parents=True)
        rows = ["timesteps,return_mean,success,cost,lambda"]
        rows += [f"{100 * i},{i},{0.01 * i},{3 - 0.01 * i},nan" for i in range(1, 60)]
        (run / "metrics.csv").write_text("\n".join(rows) + "\n")
    png = mod.plot_curves(tmp_path / "runs", tmp_path / "curves.png", window=10)
    assert png is not None and png.stat().st_size > 10_000
    assert mod.plot_curves(tmp_path / "empty", tmp_path / "none.png") is None


def test_ship_pretrained_writes_the_compact_training_curve(tmp_path):
    """Shipped checkpoints carry the run's curve in SHIPPED_COLUMNS: integer counts, 4 significant digits."""
    import csv
    import importlib.util

    spec = importlib.util.spec_from_file_location("ship_pretrained", ROOT / "tools" / "ship_pretrained.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    row = {k: "1.0" for k in mod.SHIPPED_COLUMNS}
    row.update({"timesteps": "1981.0", "return_mean": "-19.91234", "lambda": "nan", "vf_loss": "3.5"})
    mod.write_compact_metrics([row], tmp_path / "m.csv")
    out = list(csv.DictReader((tmp_path / "m.csv").open()))
    assert list(out[0]) == list(mod.SHIPPED_COLUMNS)  # vf_loss and the other columns are dropped
    assert out[0]["timesteps"] == "1981" and out[0]["return_mean"] == "-19.91" and out[0]["lambda"] == "nan"


def _adam_steps(checkpoint: Path) -> tuple[float, dict]:
    """The largest Adam step count over the learner's optimizers in a checkpoint, and the learner state."""
    import pickle

    with (checkpoint / "learner_group" / "learner" / "state.pkl").open("rb") as fh:
        state = pickle.load(fh)
    steps = [
        float(np.asarray(p["step"]).max())
        for opt in state["optimizer"].values()
        for p in opt["state"]["state"].values()
        if "step" in p
    ]
    return max(steps), state


def test_train_crowd_resumes_from_its_full_checkpoint(tmp_path):
    """Save, resume from the layout of earlier versions (one ``checkpoint/`` folder), resume again from the
    marked ``checkpoints/``: iterations, timesteps, λ and the Adam state continue, metrics.csv has each
    iteration once, and only the last ``--keep-checkpoints`` periodic checkpoints stay."""
    import csv
    import shutil

    from crowdgrid.policies import runs

    tiny = [
        *("--presets", "ours", "--output", str(tmp_path / "runs"), "--tag", "tiny"),
        *("--checkpoint-every", "1", "--keep-checkpoints", "1"),
        *("--set", "num_humans=3", "--set", "max_steps=12"),
        *("--override", "num_envs_per_env_runner=2", "--override", "train_batch_size=32"),
        *("--override", "minibatch_size=32", "--override", "num_epochs=1"),
        *("--override", "model.max_seq_len=17", "--override", "model.embed_dim=8"),
        *("--override", "model.gru_hidden=8"),
    ]  # fmt: skip
    run = tmp_path / "runs" / "ours-tiny"
    ckpts = run / "checkpoints"

    def rows() -> list[dict[str, str]]:
        return list(csv.DictReader((run / "metrics.csv").open()))

    _run("train_crowd.py", *tiny, "--stop-timesteps", "64", tmp_path=tmp_path)
    first = rows()
    n1 = len(first)
    recorded = (run / "command.txt").read_text().splitlines()[0]  # replayable: no "--deadline None"
    assert recorded.startswith("python examples/train_crowd.py --presets ours")
    assert "--deadline" not in recorded
    assert sorted(p.name for p in ckpts.iterdir()) == ["final", f"iter_{n1:06d}"]  # keep 1, no temp
    final = runs.is_complete(ckpts / "final")
    assert final is not None and final.iteration == n1 and final.timesteps == float(first[-1]["timesteps"])
    steps1, state1 = _adam_steps(ckpts / "final")
    assert steps1 >= 1 and state1["lagrange"]["updates"] >= 1
    assert float(state1["lagrange"]["lambda"]) == pytest.approx(float(first[-1]["lambda"]), abs=1e-6)

    # the single <run>/checkpoint folder earlier versions wrote (no marker): resumed as well
    shutil.move(str(ckpts / "final"), run / "checkpoint")
    (run / "checkpoint" / runs.MARKER).unlink()
    shutil.rmtree(ckpts)
    _run("train_crowd.py", *tiny, "--stop-timesteps", "128", "--resume", tmp_path=tmp_path)
    second = rows()
    assert second[:n1] == first and len(second) > n1
    assert "from " + str(run / "checkpoint") in (run / "command.txt").read_text()
    # λ continues from the checkpoint's value (not λ₀ again)
    lam_first, lam_next = float(first[-1]["lambda"]), float(second[n1]["lambda"])
    assert abs(lam_next - lam_first) < 0.01 and lam_next != pytest.approx(0.1, abs=1e-7)
    steps2, state2 = _adam_steps(ckpts / "final")
    assert steps2 > 1.5 * steps1  # Adam continued (a fresh one would count only the new iterations)

    _run("train_crowd.py", *tiny, "--stop-timesteps", "192", "--resume", tmp_path=tmp_path)
    third = rows()
    iters = [int(float(r["iteration"])) for r in third]
    steps = [float(r["timesteps"]) for r in third]
    assert iters == list(range(1, len(third) + 1)) and len(third) > len(second)  # no duplicate, none missing
    assert all(b > a for a, b in zip(steps, steps[1:])) and steps[-1] >= 192
    assert third[: len(second)] == second
    assert runs.latest_checkpoint(ckpts).iteration == len(third)
    steps3, state3 = _adam_steps(ckpts / "final")
    assert steps3 > steps2 and state3["lagrange"]["updates"] > state2["lagrange"]["updates"]
    # a run without a checkpoint refuses --resume with one line, before Ray starts
    ray_env = {**os.environ, "RAY_AUTH_MODE": "disabled"}
    proc = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "train_crowd.py"), *tiny, "--tag", "other", "--resume"],
        capture_output=True, text=True, timeout=300, env=ray_env, cwd=tmp_path,
    )  # fmt: skip
    assert proc.returncode == 2 and "no complete checkpoint" in proc.stderr


def test_train_crowd_resume_source_prefers_marked_checkpoints_then_the_old_layout(tmp_path):
    """``--resume`` of ``train_crowd.py`` reads the newest complete ``checkpoints/*``; a run holding only the
    single ``checkpoint/`` folder of earlier versions (or its ``checkpoint.old`` after a kill between two
    renames) resumes from that; a torn write counts as nothing."""
    import importlib.util

    from crowdgrid.policies import runs

    spec = importlib.util.spec_from_file_location("train_crowd", ROOT / "examples" / "train_crowd.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    run = tmp_path / "ours-x"
    assert mod.resume_source(run) is None
    (run / "checkpoint.old").mkdir(parents=True)
    (run / "checkpoint.old" / "rllib_checkpoint.json").write_text("{}")
    assert mod.resume_source(run) == run / "checkpoint" and not (run / "checkpoint.old").exists()
    (run / "checkpoints" / ".tmp-iter_000004").mkdir(parents=True)  # killed mid-write: no marker
    assert mod.resume_source(run) == run / "checkpoint"

    def save(path: str) -> None:
        Path(path).mkdir(parents=True)
        (Path(path) / "rllib_checkpoint.json").write_text("{}")

    runs.write_checkpoint(save, run / "checkpoints", "iter_000003", 3, 96.0)
    assert mod.resume_source(run) == run / "checkpoints" / "iter_000003"


@pytest.mark.parametrize(
    ("value", "message"),
    [("None", "is not a time HH:MM"), ("25:00", "is not a time HH:MM"), ("00:00", "has passed")],
)
def test_train_crowd_rejects_a_bad_deadline_in_one_line(tmp_path, value, message):
    """A bad ``--deadline`` is one usage line naming the flag and the allowed form, exit 2, before Ray starts
    and before any run folder is written. ("00:00" today is in the past from 00:00:00.000001 UTC on.)"""
    proc = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "train_crowd.py"), "--deadline", value, "--output", "out"],
        capture_output=True, text=True, timeout=120, cwd=tmp_path,
    )  # fmt: skip
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert f"argument --deadline: {value!r}" in proc.stderr or f"--deadline: {value} UTC" in proc.stderr
    assert message in proc.stderr and not (tmp_path / "out").exists()
