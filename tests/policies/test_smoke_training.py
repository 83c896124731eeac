"""Smoke training on the real grid world (2 tiny iterations each), checkpoints, resume and restored inference.

Shares one Ray session (``ray_session``); presets ``tiny`` (2 envs, 256-step batches).
"""

from __future__ import annotations

import csv
import math

import pytest

from crowdgrid.policies.presets import get_preset, load_preset

pytestmark = pytest.mark.rllib

GRID = "crowdgrid/ConstructionSite-v0"
OBSTACLE = "crowdgrid/ConstructionSiteObstacle-v0"


def _rows(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


def test_masked_ppo_two_iterations(ray_session, tmp_path, capsys):
    from crowdgrid.policies.train import train

    res = train(GRID, "ppo", "tiny", stop_timesteps=512, seed=0, output=tmp_path / "run")
    assert len(res.rows) == 2
    last = res.rows[-1]
    assert last["iteration"] == 2 and last["timesteps"] >= 512
    for key in ("return_mean", "vf_loss", "policy_loss", "entropy", "sample_s", "learn_s", "steps_per_s"):
        assert math.isfinite(last[key]), key
    assert math.isnan(last["lambda"]) and math.isnan(last["cvf_loss"])  # plain PPO has no λ
    assert len(_rows(res.output / "metrics.csv")) == 2
    assert load_preset(res.output / "preset.yaml") == get_preset("tiny")
    assert (res.checkpoint / "rllib_checkpoint.json").exists()
    out = capsys.readouterr().out.splitlines()
    progress = [line for line in out if line.startswith("iter ")]
    assert len(progress) == 2 and "steps/s" in progress[-1] and "success" in progress[-1]


def test_ppo_lagrangian_two_iterations_lambda_checkpoint_and_resume(ray_session, tmp_path):
    from ray.rllib.algorithms.algorithm import Algorithm

    from crowdgrid.policies.train import train

    preset = get_preset("tiny").replace(
        lagrange={"cost_limit": 0.0, "lambda_init": 0.5, "lagrange_lr": 0.5, "lambda_optimizer": "sgd"}
    )
    res = train(OBSTACLE, "ppo-lag", preset, stop_timesteps=512, seed=0, output=tmp_path / "lag")
    assert len(res.rows) == 2
    for row in res.rows:
        assert math.isfinite(row["lambda"]) and row["lambda"] >= 0.0
        assert math.isfinite(row["cvf_loss"]) and row["cvf_loss"] >= 0.0
        assert math.isfinite(row["cost"]) or math.isnan(row["cost"])
    # cost limit 0: λ can only rise (or stay when no cost was seen)
    assert res.rows[-1]["lambda"] >= 0.5
    algo = Algorithm.from_checkpoint(str(res.checkpoint))
    try:
        assert algo.learner_group._learner.lagrange.value == pytest.approx(res.rows[-1]["lambda"])
        assert algo.iteration == 2
    finally:
        algo.stop()
    # resume continues the iteration and timestep counts
    more = train(OBSTACLE, "ppo-lag", stop_timesteps=768, resume=res.checkpoint, output=tmp_path / "lag")
    assert len(more.rows) == 1
    assert more.rows[0]["iteration"] == 3
    assert more.rows[0]["timesteps"] > res.rows[-1]["timesteps"]
    assert len(_rows(tmp_path / "lag" / "metrics.csv")) == 3


def test_restored_checkpoint_evaluates_like_the_live_policy(ray_session, tmp_path):
    from crowdgrid.policies.evaluate import ModulePolicy, evaluate_policy, find_module_dir
    from crowdgrid.policies.train import build_config

    algo = build_config(GRID, "ppo", "tiny", seed=0).build_algo()
    try:
        algo.train()
        path = tmp_path / "ckpt"
        algo.save_to_path(str(path))
        live = ModulePolicy(algo.get_module())
        live_res = evaluate_policy(GRID, live, seeds=(3,), episodes=8)
    finally:
        algo.stop()
    assert find_module_dir(path).name == "default_policy"
    restored = ModulePolicy.from_checkpoint(path)
    assert evaluate_policy(GRID, restored, seeds=(3,), episodes=8).records == live_res.records


def test_multi_agent_mapping_trains_only_the_robot(ray_session):
    from crowdgrid.policies.train import build_config, flatten_result

    preset = get_preset("tiny").replace(env_config={"multi_agent": True, "expose_human": True})
    config = build_config(GRID, "ppo-lag", preset, seed=0)
    assert config.policies_to_train == ["robot"] or set(config.policies_to_train) == {"robot"}
    algo = config.build_algo()
    try:
        result = algo.train()
    finally:
        algo.stop()
    learners = result["learners"]
    assert "policy_loss" in learners["robot"]
    assert "policy_loss" not in learners.get("scripted", {})  # frozen: listed by RLlib, never trained
    row = flatten_result(result)
    assert math.isfinite(row["cvf_loss"]) and math.isfinite(row["lambda"])
