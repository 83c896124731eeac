"""Ray Tune sweep (``crowdgrid.policies.sweep``): 2 tiny trials, swept values reach the runs, results written.

Budget: one ~256-step iteration per trial, ``max_concurrent=1`` (< 60 s on the shared 2-core machine).
"""

from __future__ import annotations

import csv
import math

import pytest

from crowdgrid.policies.presets import get_preset, load_preset
from crowdgrid.policies.sweep import apply_overrides, parse_grid

pytestmark = pytest.mark.rllib

GRID = "crowdgrid/ConstructionSite-v0"


def test_parse_grid_and_routing_of_overrides():
    grid = parse_grid(["lr=0.001,0.002", "p_h=0,0.5", "cost_limit=0.1", "seed=3", "strict_masks=true"])
    assert grid == {
        "lr": [0.001, 0.002],
        "p_h": [0, 0.5],
        "cost_limit": [0.1],
        "seed": [3],
        "strict_masks": [True],
    }
    preset, seed = apply_overrides(
        get_preset("tiny"), {"lr": 0.002, "p_h": 0.5, "cost_limit": 0.1, "seed": 3}
    )
    assert preset.lr == 0.002 and preset.env_config["p_h"] == 0.5 and preset.lagrange["cost_limit"] == 0.1
    assert seed == 3
    with pytest.raises(ValueError, match="KEY=V1"):
        parse_grid(["lr"])


def test_sweep_runs_two_trials_with_the_swept_values(ray_session, tmp_path):
    from crowdgrid.policies.sweep import sweep, sweep_table

    rows = sweep(
        GRID,
        {"p_h": [0.0, 0.5], "lr": [0.002]},
        algo="ppo",
        preset="tiny",
        stop_timesteps=200,
        seed=0,
        output=tmp_path,
        max_concurrent=1,
    )
    assert sorted(r["setting"] for r in rows) == ["p_h=0.0, lr=0.002", "p_h=0.5, lr=0.002"]
    for r in rows:
        assert r["trials"] == 1
        assert math.isfinite(r["return_mean"].mean)  # the trial reported at least one iteration
    presets = sorted(tmp_path.glob("sweep/*/run/preset.yaml"))
    assert len(presets) == 2
    seen = set()
    for path in presets:
        preset = load_preset(path)
        assert preset.lr == 0.002 and preset.num_env_runners == 0
        seen.add(preset.env_config["p_h"])
        with (path.parent / "metrics.csv").open() as fh:
            metrics = list(csv.DictReader(fh))
        assert len(metrics) >= 1 and float(metrics[-1]["timesteps"]) >= 200
        assert (path.parent / "checkpoints" / "final" / "rllib_checkpoint.json").exists()
    assert seen == {0.0, 0.5}
    table = sweep_table(rows)
    assert "p_h=0.5" in table and "return_mean" in table


def test_parse_value_reads_json_lists_and_scalars():
    from crowdgrid.policies.sweep import parse_value

    assert parse_value("[256, 256]") == [256, 256]
    assert parse_value("[0.5,1]") == [0.5, 1]
    assert parse_value("[not json") == "[not json"
    assert parse_value("8") == 8 and parse_value("0.3") == 0.3 and parse_value("true") is True
