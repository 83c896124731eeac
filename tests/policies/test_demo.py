"""``make demo`` end to end in its short mode: the same command, preset, learner, evaluation, GIF and plots.

Runs ``python -m crowdgrid.policies.demo --seconds 15`` in a subprocess (its own Ray session, as a user's
``make demo``; ``HOME`` / ``RAY_TMPDIR`` point at the suite's temp dir) and checks that every output exists
and is well formed. About a minute on 2 cores, most of it Ray's start and the first training iteration.
"""

from __future__ import annotations

import csv
import math
import os
import subprocess
import sys

import pytest

from crowdgrid.policies.demo import PRESET
from crowdgrid.policies.presets import get_preset, load_preset

pytestmark = pytest.mark.rllib

EPISODES = 40
CROWD_EPISODES = 2


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    cmd = [
        sys.executable,
        "-m",
        "crowdgrid.policies.demo",
        "--seconds",
        "15",
        "--episodes",
        str(EPISODES),
        "--crowd-episodes",
        str(CROWD_EPISODES),
        "--output",
        str(out),
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=dict(os.environ))
    tail = f"{proc.stdout[-4000:]}\n{proc.stderr[-4000:]}"
    assert proc.returncode == 0, f"demo failed with exit code {proc.returncode}:\n{tail}"
    return out, proc.stdout


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_demo_trains_the_preset_and_checkpoints(demo_run):
    from crowdgrid.policies.train import METRIC_COLUMNS

    out, stdout = demo_run
    train = out / "train"
    assert load_preset(train / "preset.yaml") == get_preset(PRESET)
    rows = _rows(train / "metrics.csv")
    assert rows and list(rows[0]) == list(METRIC_COLUMNS)
    for row in rows:
        for key in ("timesteps", "return_mean", "policy_loss", "vf_loss", "entropy"):
            assert math.isfinite(float(row[key])), (key, row)
    assert float(rows[-1]["timesteps"]) > 0
    assert (train / "checkpoints" / "final" / "rllib_checkpoint.json").exists()
    progress = [line for line in stdout.splitlines() if line.startswith("iter ")]
    assert len(progress) == len(rows)
    assert "demo finished in" in stdout


def test_demo_evaluation_tables(demo_run):
    out, stdout = demo_run
    rows = _rows(out / "evaluation.csv")
    assert [r["policy"] for r in rows] == [f"masked PPO ({PRESET})", "shortest-path", "random masked"]
    for row in rows:
        assert int(row["episodes"]) == EPISODES
        assert 0.0 <= float(row["success"]) <= 1.0
        assert math.isfinite(float(row["return"]))
    assert float(rows[1]["success"]) >= 0.9  # the scripted shortest-path robot nearly always connects
    md = (out / "evaluation.md").read_text().splitlines()
    assert md[0].startswith("| policy |") and len(md) == 2 + len(rows)
    crowd = (out / "crowd_baselines.md").read_text().splitlines()
    assert len(crowd) == 4 and "| orca |" in crowd[2] and "| sf |" in crowd[3]
    assert "crowd baselines skipped" not in stdout


def test_demo_gif_and_learning_curve(demo_run):
    import imageio.v3 as iio
    import matplotlib.image

    out, _ = demo_run
    frames = iio.imread(out / "episodes.gif", index=None)
    assert frames.ndim == 4 and frames.shape[0] > 3 and frames.shape[-1] in (3, 4)  # (T, H, W, C)
    assert frames.shape[1] >= 32 and frames.shape[2] >= 32
    assert frames.std() > 0  # not a blank image
    png = out / "learning_curve.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    image = matplotlib.image.imread(png)
    assert image.shape[0] >= 200 and image.shape[1] >= 600 and image.std() > 0
