"""Evaluation harness without Ray: metrics on hand-built episodes, seeding, scripted baselines, CLI errors."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from tiny_grid import TinyGridEnv

from crowdgrid.envs.evaluation import episode_seeds
from crowdgrid.policies.evaluate import results_table, run_episodes, summarize_grid

GRID = "crowdgrid/ConstructionSite-v0"


def test_summarize_grid_on_hand_built_episodes():
    records = [
        {
            "success": True,
            "steps": 10,
            "collisions": 1,
            "masked_moves": 0,
            "illegal": 1,
            "return": 0.8,
            "cost": 1.0,
        },
        {
            "success": True,
            "steps": 20,
            "collisions": 0,
            "masked_moves": 2,
            "illegal": 2,
            "return": 0.7,
            "cost": 0.0,
        },
        {
            "success": False,
            "steps": 40,
            "collisions": 0,
            "masked_moves": 0,
            "illegal": 0,
            "return": -0.4,
            "cost": 0,
        },
        {
            "success": True,
            "steps": 12,
            "collisions": 0,
            "masked_moves": 0,
            "illegal": 0,
            "return": 0.9,
            "cost": 0.0,
        },
    ]
    s = summarize_grid(records)
    assert s["success"].mean == pytest.approx(0.75) and s["success"].n == 4
    assert 0.0 < s["success"].low < 0.75 < s["success"].high <= 1.0  # Wilson interval
    assert s["steps_to_connect"].mean == pytest.approx(14.0) and s["steps_to_connect"].n == 3
    assert s["illegal_per_episode"].mean == pytest.approx(0.75)
    assert s["collisions_per_episode"].mean == pytest.approx(0.25)
    assert s["masked_moves_per_episode"].mean == pytest.approx(0.5)
    assert s["return"].mean == pytest.approx(0.5) and s["cost"].mean == pytest.approx(0.25)
    # illegal derived from its parts when the env does not report it
    no_illegal = [{k: v for k, v in r.items() if k != "illegal"} for r in records]
    assert summarize_grid(no_illegal)["illegal_per_episode"].mean == pytest.approx(0.75)


def test_both_families_use_the_one_episode_seed_schedule(monkeypatch):
    """The grid path of ``evaluate_policy`` resets with the seeds of ``envs.evaluation.episode_seeds``;
    ``reset_seeds=`` replays an explicit list instead."""
    from crowdgrid.policies import evaluate as ev

    played = []
    monkeypatch.setattr(ev, "_make_eval_env", lambda env_id, config: TinyGridEnv())
    monkeypatch.setattr(ev, "run_episodes", lambda env, policy, seeds: played.append(list(seeds)) or [])
    monkeypatch.setattr(ev, "summarize_grid", lambda records: {})
    ev.evaluate_policy("crowdgrid/ConstructionSite-v0", _Greedy(), (0, 100), 3)
    ev.evaluate_policy("crowdgrid/ConstructionSite-v0", _Greedy(), reset_seeds=range(10, 13))
    assert played == [[e for _, e in episode_seeds((0, 100), 3)], [10, 11, 12]]


class _Greedy:
    """Moves toward the object (from the tiny grid's one-hot channels), connects when legal."""

    def reset(self, seed=None):
        pass

    def act(self, obs):
        mask = obs["action_mask"]
        if mask[4]:
            return 4
        (ry, rx), (oy, ox) = (np.argwhere(obs["observation"][:, :, c])[0] for c in (0, 1))
        prefs = ([1] if ox > rx else [0] if ox < rx else []) + ([3] if oy > ry else [2] if oy < ry else [])
        for a in [*prefs, 0, 1, 2, 3]:
            if mask[a]:
                return a
        return 4


def test_run_episodes_same_seeds_same_records_and_table():
    env = TinyGridEnv()
    seeds = [e for _, e in episode_seeds([0], 20)]
    a = run_episodes(env, _Greedy(), seeds)
    b = run_episodes(TinyGridEnv(), _Greedy(), seeds)
    assert a == b
    s = summarize_grid(a)
    assert s["success"].mean == 1.0 and s["illegal_per_episode"].mean == 0.0
    assert all(r["cost"] == pytest.approx(sum([0.0]) + r["cost"]) for r in a)
    from crowdgrid.policies.evaluate import EvalResult

    table = results_table([EvalResult("greedy", "tiny", "gridworld", a, s)])
    assert "| greedy |" in table and "±" in table


def test_shortest_path_baseline_on_the_grid_world():
    from crowdgrid.policies.evaluate import evaluate_policy, make_baseline

    res = evaluate_policy(GRID, make_baseline("shortest-path", GRID), seeds=(0,), episodes=30)
    again = evaluate_policy(GRID, make_baseline("shortest-path", GRID), seeds=(0,), episodes=30)
    assert res.records == again.records
    assert res.summary["success"].mean > 0.9 and res.summary["success"].n == 30
    with pytest.raises(ValueError, match="baseline"):
        make_baseline("teleport", GRID)


@pytest.mark.parametrize(
    "args, needle",
    [
        (["train", "crowdgrid/Nope-v0"], "unknown env id"),
        (["train", GRID, "--stop-timesteps", "-5"], "--stop-timesteps"),
        (["evaluate", "/no/such/checkpoint", GRID, "--episodes", "3"], "does not exist"),
        (["train", GRID, "--resume", "/no/such/checkpoint"], "--resume"),
        (["render", "/no/such/checkpoint", GRID], "does not exist"),
        (["sweep", GRID, "--param", "p_h"], "KEY=V1,V2"),
        (["train", GRID, "--algo", "ppo-lag", "--lagrange", "cost_limt=0.1"], "cost_limt"),
        (["train", GRID, "--preset", "no-such-preset"], "unknown preset"),
    ],
)
def test_cli_bad_arguments_exit_nonzero_with_one_line(args, needle):
    proc = subprocess.run(
        [sys.executable, "-m", "crowdgrid.policies.cli", *args], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("crowdgrid: error:") and needle in lines[0]
    assert "Traceback" not in proc.stderr


def test_training_env_config_comes_from_the_run_preset_and_pretrained_info(tmp_path):
    from crowdgrid.policies.evaluate import training_env_config
    from crowdgrid.policies.presets import get_preset, save_preset

    preset = get_preset("grid-v3")
    assert preset.env_config.get("egocentric") == 7
    final = tmp_path / "run" / "checkpoints" / "final"
    final.mkdir(parents=True)
    save_preset(preset, tmp_path / "run" / "preset.yaml")
    assert training_env_config(str(final)) == dict(preset.env_config)
    assert training_env_config("shortest-path") == {}
    assert training_env_config(str(tmp_path / "missing")) == {}
    assert training_env_config("pretrained:ours-cv")["predictor"] == "cv"
